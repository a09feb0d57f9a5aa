"""The participant screens, as the experimenter console controls them.

The screens are served by the viewer process (:mod:`backend.viewer.display`); this router
is the only way a browser changes them: a logged-in experimenter (with the CSRF header)
asks, and the server passes the change on with the lab's control token, which never
leaves the server. ``GET`` also gives the screens' links (with the view token) to open
on the projectors' browsers.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from typing import Any, Literal

from fastapi import APIRouter, HTTPException, status
from pydantic import BaseModel

from backend.api.deps import ExperimenterDep, SessionDep, SettingsDep
from backend.audit import audit
from backend.viewer.access import lab_tokens

router = APIRouter(prefix="/display", tags=["display"])

TIMEOUT = 3.0
"""How long to wait for the viewer process [s]."""


class DisplayChange(BaseModel):
    """What the participant screens should show; omitted fields stay as they are."""

    show: Literal["road", "blank"] | None = None
    """The driver's view of the road, or a dark screen (between drives, questionnaires)."""
    light: Literal["day", "dusk"] | None = None
    """Day light, or dusk for a darkened simulator room."""


def _base(settings) -> str:
    viewer = settings.viewer
    if not viewer.enabled or viewer.display_port is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "the participant screens are switched off")
    host = viewer.host if viewer.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
    host = f"[{host}]" if ":" in host else host
    return f"http://{host}:{viewer.display_port}"


def _ask_viewer(settings, method: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
    request = urllib.request.Request(
        f"{_base(settings)}/display/control",
        method=method,
        data=json.dumps(body).encode() if body is not None else None,
        headers={
            "Authorization": f"Bearer {lab_tokens(settings).control}",
            "Content-Type": "application/json",
        },
    )
    try:
        with urllib.request.urlopen(request, timeout=TIMEOUT) as response:
            return json.loads(response.read())
    except urllib.error.HTTPError as error:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"the 3D view refused the change (HTTP {error.code})"
        ) from None
    except (urllib.error.URLError, OSError, ValueError):
        raise HTTPException(
            status.HTTP_409_CONFLICT, "the 3D view (participant screens) does not answer"
        ) from None


@router.get("")
def display_state(who: ExperimenterDep, settings: SettingsDep) -> dict[str, Any]:
    """What the participant screens show, and each screen's page (path with its view token)
    on the viewer's ``port``."""
    state = _ask_viewer(settings, "GET")
    view = lab_tokens(settings).view
    state["port"] = settings.viewer.display_port
    state["paths"] = {
        screen["name"]: f"/display?screen={screen['name']}&token={view}"
        for screen in state.get("screens", [])
    }
    return state


@router.put("")
def change_display(
    change: DisplayChange, who: ExperimenterDep, db: SessionDep, settings: SettingsDep
) -> dict[str, Any]:
    """Change what the participant screens show (road or blank) and their light."""
    body = change.model_dump(exclude_none=True)
    state = _ask_viewer(settings, "PUT", body)
    audit(db, who.actor, "display.change", "", **body)
    db.commit()
    return state
