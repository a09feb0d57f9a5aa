"""Exports: the study's trials and answers as tables, and the analysis bundle (zip).

The tables come from ``backend.study_data`` (one assembly of a study's data for every
caller); the bundle is built by ``backend.analysis.export.export_bundle`` from its
``StudyData``.

A bundle's files under ``<data_dir>/exports`` are deleted once it is downloaded, and any
left over (a broken download) after ``server.export_keep_days``. Every download of data
is audited.
"""

from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Any

import yaml
from fastapi import APIRouter, Query
from fastapi.responses import FileResponse, StreamingResponse
from starlette.background import BackgroundTask

from backend.api.deps import ReaderDep, SessionDep, SettingsDep
from backend.api.routes.studies import get_study
from backend.audit import audit
from backend.db import utcnow
from backend.errors import ConflictError, InputError
from backend.study_data import answer_rows, study_data, trial_rows

router = APIRouter(prefix="/studies", tags=["exports"])

EXPORTS_DIR = "exports"
"""Under the data dir: bundles being built or downloaded."""


def remove_old_exports(data_dir: Path, keep_days: float) -> int:
    """Delete export files older than ``keep_days`` days; returns how many."""
    folder = data_dir / EXPORTS_DIR
    if not folder.is_dir():
        return 0
    cutoff = time.time() - keep_days * 86_400.0
    removed = 0
    for path in folder.iterdir():
        try:
            if path.is_file() and path.stat().st_mtime < cutoff:
                path.unlink()
                removed += 1
        except FileNotFoundError:
            pass  # removed by a finished download meanwhile
    return removed


def _remove(*paths: Path) -> None:
    for path in paths:
        path.unlink(missing_ok=True)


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
def trials_csv(study_id: int, who: ReaderDep, db: SessionDep) -> StreamingResponse:
    """The trials table (``file`` relative to the data dir)."""
    rows = trial_rows(get_study(db, study_id))
    audit(db, who.actor, "data.download", f"study:{study_id}", file="trials.csv")
    db.commit()
    return _csv(rows, f"study{study_id}_trials.csv")


@router.get("/{study_id}/answers.csv")
def answers_csv(study_id: int, who: ReaderDep, db: SessionDep) -> StreamingResponse:
    """Every raw questionnaire answer, one row per item."""
    rows = answer_rows(db, get_study(db, study_id))
    audit(db, who.actor, "data.download", f"study:{study_id}", file="answers.csv")
    db.commit()
    return _csv(rows, f"study{study_id}_answers.csv")


@router.post("/{study_id}/export")
def export(
    study_id: int,
    who: ReaderDep,
    db: SessionDep,
    settings: SettingsDep,
    figures: bool = Query(default=False),
    window_start: float = Query(default=10.0, ge=0.0, description="analysis window start [s]"),
    window_end: float = Query(default=150.0, gt=0.0, description="analysis window end [s]"),
    tlc_cap: float = Query(default=20.0, gt=0.0, description="cap of infinite TLC [s]"),
) -> FileResponse:
    """Build the analysis bundle (zip) with ``backend.analysis.export.export_bundle``,
    over the given analysis window (the statistics page passes its filter). The server
    keeps no copy once it is downloaded."""
    from backend.analysis.export import AnalysisSettings, export_bundle

    if not window_start < window_end:
        raise InputError("the analysis window needs window_start < window_end")
    analysis = AnalysisSettings(window=(window_start, window_end), tlc_cap=tlc_cap)

    study = get_study(db, study_id)
    stamp = utcnow().strftime("%Y%m%dT%H%M%SZ")
    path = settings.data_dir / EXPORTS_DIR / f"study{study.id}_{stamp}.zip"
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
        _remove(path, protocol_file)
        raise ConflictError(f"the analysis cannot run on this data yet: {error}") from error
    except BaseException:
        _remove(path, protocol_file)
        raise
    audit(db, who.actor, "study.export", f"study:{study.id}", file=path.name)
    db.commit()
    return FileResponse(
        path,
        media_type="application/zip",
        filename=path.name,
        background=BackgroundTask(_remove, path, protocol_file),
    )
