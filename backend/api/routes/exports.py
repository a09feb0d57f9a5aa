"""Exports: the study's trials and answers as tables, and the analysis bundle (zip).

The tables come from ``backend.study_data`` (one assembly of a study's data for every
caller); the bundle is built by ``backend.analysis.export.export_bundle`` from its
``StudyData``.
"""

from __future__ import annotations

import io
from typing import Any

import yaml
from fastapi import APIRouter, Query
from fastapi.responses import FileResponse, StreamingResponse

from backend.api.deps import ExperimenterDep, SessionDep, SettingsDep
from backend.api.routes.studies import get_study
from backend.audit import audit
from backend.db import utcnow
from backend.errors import ConflictError
from backend.study_data import answer_rows, study_data, trial_rows

router = APIRouter(prefix="/studies", tags=["exports"])


def _csv(rows: list[dict[str, Any]], filename: str) -> StreamingResponse:
    import pandas as pd

    buffer = io.StringIO()
    pd.DataFrame(rows).to_csv(buffer, index=False)
    return StreamingResponse(
        iter([buffer.getvalue()]),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


@router.get("/{study_id}/trials.csv")
def trials_csv(study_id: int, who: ExperimenterDep, db: SessionDep) -> StreamingResponse:
    """The trials table (``file`` relative to the data dir)."""
    return _csv(trial_rows(get_study(db, study_id)), f"study{study_id}_trials.csv")


@router.get("/{study_id}/answers.csv")
def answers_csv(study_id: int, who: ExperimenterDep, db: SessionDep) -> StreamingResponse:
    """Every raw questionnaire answer, one row per item."""
    return _csv(answer_rows(db, get_study(db, study_id)), f"study{study_id}_answers.csv")


@router.post("/{study_id}/export")
def export(
    study_id: int,
    who: ExperimenterDep,
    db: SessionDep,
    settings: SettingsDep,
    figures: bool = Query(default=False),
    window_start: float = Query(default=10.0, ge=0.0, description="analysis window start [s]"),
    window_end: float = Query(default=150.0, gt=0.0, description="analysis window end [s]"),
    tlc_cap: float = Query(default=20.0, gt=0.0, description="cap of infinite TLC [s]"),
) -> FileResponse:
    """Build the analysis bundle (zip) with ``backend.analysis.export.export_bundle``,
    over the given analysis window (the statistics page passes its filter)."""
    from backend.analysis.export import AnalysisSettings, export_bundle

    if not window_start < window_end:
        raise ValueError(
            f"the analysis window needs window_start < window_end, got {window_start}..{window_end}"
        )
    analysis = AnalysisSettings(window=(window_start, window_end), tlc_cap=tlc_cap)

    study = get_study(db, study_id)
    stamp = utcnow().strftime("%Y%m%dT%H%M%SZ")
    path = settings.data_dir / "exports" / f"study{study.id}_{stamp}.zip"
    protocol_file = path.with_suffix(".protocol.yaml")  # the snapshot the study ran
    try:
        data = study_data(db, study, settings.data_dir, protocol_file, who.username)
    except ValueError as error:
        raise ConflictError(str(error)) from error
    protocol_file.parent.mkdir(parents=True, exist_ok=True)
    protocol_file.write_text(yaml.safe_dump(study.protocol_snapshot, sort_keys=False))
    try:
        export_bundle(data, path, settings=analysis, figures=figures)
    except ValueError as error:
        raise ConflictError(f"the analysis cannot run on this data yet: {error}") from error
    audit(db, who.actor, "study.export", f"study:{study.id}", file=path.name)
    db.commit()
    return FileResponse(path, media_type="application/zip", filename=path.name)
