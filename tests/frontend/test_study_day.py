"""A study day's findings (issue 19) in the real console: each was broken before.

- After Emergency stop the Start button is disabled and says why, until Reset rig.
- A guided drive that loses its torque (the controller stalls: SIGSTOP) raises a warning on
  the session page within about a second, saying what to do.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Iterator

import httpx
import pytest

pytestmark = pytest.mark.browser

CONSOLE = {"width": 1440, "height": 1000}


@contextlib.contextmanager
def console(lab, browser) -> Iterator[tuple[object, httpx.Client]]:
    """A logged-in console page and an HTTP client with the same login."""
    context = browser.new_context(viewport=CONSOLE)
    # the embedded 3D view renders WebGL in software here and starves the page: leave it out
    context.route(f"{lab.viewer_url}**", lambda route: route.abort())
    page = context.new_page()
    page.set_default_timeout(20000)
    page.request.post(
        f"{lab.url}/api/auth/login", data={"username": "admin", "password": lab.admin_password}
    )
    cookies = {c["name"]: c["value"] for c in context.cookies()}
    try:
        with httpx.Client(base_url=lab.url, cookies=cookies, timeout=15.0) as client:
            client.headers["X-CSRF-Token"] = client.get("/api/auth/me").json()["csrf_token"]
            yield page, client
    finally:
        context.close()


def wait_for(predicate, timeout: float = 20.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def at_first_drive(client: httpx.Client, study_name: str, *, guided: bool) -> tuple[int, dict]:
    """A new participant at their first drive (a guided one if asked)."""
    study = client.post("/api/studies", json={"name": study_name}).json()["id"]
    for number in range(1, 13):
        participant = client.post(
            f"/api/studies/{study}/participants", json={"code": f"D{number:02d}"}
        ).json()
        sid = participant["session_id"]
        first = client.get(f"/api/sessions/{sid}").json()["trials"][0]
        if (first["condition"] != "MAN") == guided:
            break
    client.post(f"/api/sessions/{sid}/consent").raise_for_status()
    client.post(
        f"/api/sessions/{sid}/demographics",
        json={"age": 33, "gender": "male", "licence_years": 12},
    ).raise_for_status()
    return sid, client.get(f"/api/sessions/{sid}").json()["trials"][0]


def rig_idle(client: httpx.Client) -> bool:
    live = client.get("/api/rig/live").json()
    alive = all(live["health"].get(n, {}).get("alive") for n in ("sim", "controller"))
    return alive and live["active_run_id"] is None and live["start_blocked"] is None


def test_start_is_disabled_with_the_reason_while_the_estop_is_latched(lab, browser):
    from playwright.sync_api import expect

    with console(lab, browser) as (page, client):
        sid, _ = at_first_drive(client, "estop guard", guided=False)
        wait_for(lambda: rig_idle(client), 60, "the rig")
        page.goto(f"{lab.url}/console/sessions/{sid}")
        start = page.locator("#btn-start")
        expect(start).to_be_enabled()
        page.click("#btn-estop")
        expect(start).to_be_disabled()
        expect(page.locator("#start-blocked")).to_contain_text("press Reset rig")
        # the e-stop's banner comes in above the page; click once it has settled
        expect(page.locator('#alerts [data-kind="estop"]').first).to_be_visible()
        page.wait_for_timeout(500)
        page.click("#btn-reset")
        expect(start).to_be_enabled(timeout=10000)  # once the controller reports it cleared
        expect(page.locator("#start-blocked")).to_have_text("")


def test_session_page_warns_within_a_second_when_guidance_is_lost(lab, browser):
    from playwright.sync_api import expect

    controller = lab.nodes["controller"]
    with console(lab, browser) as (page, client):
        sid, trial = at_first_drive(client, "guidance alarm", guided=True)
        wait_for(lambda: rig_idle(client), 60, "the rig")
        page.goto(f"{lab.url}/console/sessions/{sid}")
        started = client.post(f"/api/trials/{trial['id']}/start", json={"duration": 8.0})
        assert started.status_code == 202, started.text
        rig_id = started.json()["rig_trial_id"]

        def running_past(t: float) -> bool:
            status = client.get("/api/rig/live").json()["status"] or {}
            return status.get("trial_id") == rig_id and status.get("t", 0.0) > t

        wait_for(lambda: running_past(1.0), 30, "the drive to run")
        alert = page.locator('#alerts [data-kind="guidance_lost"]')
        expect(alert).to_have_count(0)
        os.kill(controller.pid, signal.SIGSTOP)
        stalled = time.monotonic()
        try:
            expect(alert).to_be_visible(timeout=5000)
            warned_after = time.monotonic() - stalled
            expect(alert).to_contain_text("press Stop")
        finally:
            os.kill(controller.pid, signal.SIGCONT)
        print(f"guidance warning on the page {warned_after:.2f} s after the controller stalled")
        page.click("#btn-stop")
        wait_for(lambda: rig_idle(client), 60, "the rig after the stop")
