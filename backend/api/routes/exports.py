"""Exports: the study's trials and answers as tables, and the analysis bundle (zip).

The bundle is built by the analysis engineer's ``backend.analysis.export.export_bundle``
from a ``StudyData`` assembled here from the database: every trial with a kept run (the
finished one, or the accepted partial one), the raw answers in long format, the protocol.
"""

from __future__ import annotations

import io
from typing import Any

import yaml
from fastapi import APIRouter, Query
from fastapi.responses import FileResponse, StreamingResponse

from backend import sessions
from backend.api.deps import ExperimenterDep, SessionDep, SettingsDep
from backend.api.routes.studies import get_study
from backend.audit import audit
from backend.db import utcnow
from backend.errors import ConflictError
from backend.models import QuestionnaireResponse, Study

router = APIRouter(prefix="/studies", tags=["exports"])


def trial_rows(study: Study) -> list[dict[str, Any]]:
    """One row per trial with a kept run: participant, condition, lane_width, kind, file,
    law (the drive the run was sent), …"""
    laws = sessions.study_protocol(study).laws
    rows = []
    for participant in sorted(study.participants, key=lambda p: p.id):
        ps = participant.session
        for trial in ps.trials:
            kept = [r for r in trial.runs if r.status == "finished"]
            if not kept and trial.status == "ended_early":
                kept = [r for r in trial.runs if r.status == "ended_early"]
            if not kept or kept[-1].telemetry_path is None:
                continue
            run = kept[-1]
            rows.append(
                {
                    "participant": participant.code,
                    "condition": trial.condition,
                    "lane_width": trial.lane_width,
                    "kind": trial.kind,
                    "file": run.telemetry_path,
                    "law": (run.drive or {}).get("law", laws[trial.condition]),
                    "sequence": participant.sequence_index,
                    "block": trial.block,
                    "trial": trial.index,
                    "ended_early": run.status != "finished",
                    "rows": run.rows,
                    "session_state": ps.state,
                }
            )
    return rows


def answer_rows(db, study: Study) -> list[dict[str, Any]]:
    """Raw answers, one row per item (the analysis' long format)."""
    rows = []
    for participant in sorted(study.participants, key=lambda p: p.id):
        ps = participant.session
        trials = {t.id: t for t in ps.trials}
        responses = (
            db.query(QuestionnaireResponse)
            .filter(QuestionnaireResponse.session_id == ps.id)
            .order_by(QuestionnaireResponse.id)
        )
        for response in responses:
            trial = trials[response.trial_id]
            for item, value in response.answers.items():
                rows.append(
                    {
                        "participant": participant.code,
                        "condition": trial.condition,
                        "lane_width": trial.lane_width,
                        "kind": trial.kind,
                        "trial": trial.index,
                        "questionnaire": response.questionnaire,
                        "item": item,
                        "value": value,
                        "submitted_at": response.submitted_at.isoformat(),
                    }
                )
    return rows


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
    import pandas as pd

    from backend.analysis.export import AnalysisSettings, StudyData, export_bundle

    if not window_start < window_end:
        raise ValueError(
            f"the analysis window needs window_start < window_end, got {window_start}..{window_end}"
        )
    analysis = AnalysisSettings(window=(window_start, window_end), tlc_cap=tlc_cap)

    study = get_study(db, study_id)
    trials = trial_rows(study)
    if not trials:
        raise ConflictError("the study has no recorded trials to export yet")
    participants = pd.DataFrame(
        [
            {
                "participant": p.code,
                "sequence": p.sequence_index,
                "age": p.age,
                "gender": p.gender,
                "licence_years": p.licence_years,
                "state": p.session.state,
                "stop_reason": p.session.stop_reason,
            }
            for p in sorted(study.participants, key=lambda p: p.id)
        ]
    )
    answers = answer_rows(db, study)
    stamp = utcnow().strftime("%Y%m%dT%H%M%SZ")
    path = settings.data_dir / "exports" / f"study{study.id}_{stamp}.zip"
    protocol_file = path.with_suffix(".protocol.yaml")  # the snapshot the study ran
    protocol_file.parent.mkdir(parents=True, exist_ok=True)
    protocol_file.write_text(yaml.safe_dump(study.protocol_snapshot, sort_keys=False))
    data = StudyData(
        trials=pd.DataFrame(trials),
        telemetry_dir=settings.data_dir,
        participants=participants,
        questionnaires=pd.DataFrame(answers) if answers else None,
        protocol=protocol_file,
        name=f"study{study.id}",
        metadata={"study": study.name, "exported_by": who.username},
    )
    try:
        export_bundle(data, path, settings=analysis, figures=figures)
    except ValueError as error:
        raise ConflictError(f"the analysis cannot run on this data yet: {error}") from error
    audit(db, who.actor, "study.export", f"study:{study.id}", file=path.name)
    db.commit()
    return FileResponse(path, media_type="application/zip", filename=path.name)
