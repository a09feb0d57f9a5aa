"""The demo study of `make run`: the paper's protocol with an in-silico cohort, analysed.

With `STEERLAB_SERVER__DEMO=true` (`steerlab run` sets it unless `--no-demo`) the server,
on its first start, creates the study `DEMO_STUDY_NAME`, simulates `DEMO_PARTICIPANTS`
participants (one per counterbalanced sequence) in a child process running
`steerlab simulate` under `<data_dir>/demo/cohort`, and registers them in the study:
each participant gets the sequence the protocol's assignment gives (the same rule the
simulation used), their trials are completed with the simulated telemetry as the recorded
run, and their sessions are done; the study is then archived (read-only). The statistics
pages show Table 1 and the figures.
Questionnaires are not simulated, so the demo's questionnaire tables stay empty until a
live trial is answered on a tablet. A start that finds the study with its participants
does nothing; one that finds it empty (an interrupted first start) simulates again.
"""

from __future__ import annotations

import logging
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pandas as pd
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from backend.audit import audit
from backend.core.config import Settings
from backend.db import session_scope, utcnow
from backend.models import Study, TrialRun
from backend.sessions import create_participant, session_steps
from protocols import load_protocol

log = logging.getLogger(__name__)

DEMO_STUDY_NAME = "Demo: in-silico cohort"
DEMO_PARTICIPANTS = 12
DEMO_SEED = 2018
DEMO_ACTOR = "demo"
_PREPARING = "Simulating the in-silico cohort (about a minute on an idle machine)…"
_READY = (
    "{n} simulated participants on the paper's protocol (steerlab simulate, seed {seed}); "
    "questionnaires are not simulated. Read-only (archived): create a study of your own to run "
    "participants."
)


def cohort_dir(settings: Settings) -> Path:
    return settings.data_dir / "demo" / "cohort"


def demo_needed(factory: sessionmaker[Session]) -> bool:
    """True unless the demo study exists with its participants."""
    with session_scope(factory) as db:
        study = db.scalar(select(Study).where(Study.name == DEMO_STUDY_NAME))
        return study is None or not study.participants


def _ensure_study(db: Session) -> Study:
    study = db.scalar(select(Study).where(Study.name == DEMO_STUDY_NAME))
    if study is None:
        protocol = load_protocol("oudshoorn2018")
        study = Study(
            name=DEMO_STUDY_NAME,
            protocol_name=protocol.name,
            protocol_snapshot=protocol.model_dump(mode="json"),
            description=_PREPARING,
            created_by=DEMO_ACTOR,
        )
        db.add(study)
        db.flush()
        audit(db, DEMO_ACTOR, "study.create", f"study:{study.id}", protocol=protocol.name)
    return study


def simulate_cohort(
    settings: Settings, participants: int = DEMO_PARTICIPANTS, road: str | None = None
) -> Path:
    """Run `steerlab simulate` in a child process (never forked from the server)."""
    out = cohort_dir(settings)
    if out.exists():
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "backend.cli", "simulate", "--participants", str(participants)]
    argv += ["--out", str(out), "--seed", str(DEMO_SEED), "--no-progress"]
    if road is not None:
        argv += ["--road", road]
    completed = subprocess.run(
        argv, capture_output=True, text=True, check=False, preexec_fn=_die_with_parent
    )
    if completed.returncode != 0:
        raise RuntimeError(f"demo simulation failed: {completed.stderr.strip()[-2000:]}")
    return out


def _die_with_parent() -> None:
    """Linux: the simulation ends when the server does (PR_SET_PDEATHSIG)."""
    import contextlib
    import ctypes
    import signal

    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)


def import_cohort(settings: Settings, db: Session, folder: Path) -> Study:
    """Register a `steerlab simulate` output folder as the demo study's participants."""
    import pyarrow.parquet as pq

    trials = pd.read_csv(folder / "trials.csv")
    study = _ensure_study(db)
    protocol = load_protocol(study.protocol_name)
    for code, rows in trials.groupby("participant", sort=True):
        participant = create_participant(db, study, str(code), DEMO_ACTOR)
        if participant.sequence_index != int(rows["sequence"].iloc[0]):
            raise ValueError(
                f"{code}: the study assigned sequence {participant.sequence_index} but the "
                f"simulation drove sequence {int(rows['sequence'].iloc[0])}"
            )
        session = participant.session
        by_index = {int(row.trial_index): row for row in rows.itertuples()}
        for trial in session.trials:
            row = by_index.get(trial.index)
            planned = (trial.condition, trial.kind, float(trial.lane_width))
            if row is None or planned != (row.condition, row.kind, float(row.lane_width)):
                raise ValueError(f"{code}: simulated trials do not match the protocol")
            path = folder / "telemetry" / row.file
            telemetry_path = path.resolve().relative_to(settings.data_dir.resolve())
            trial.status = "completed"
            trial.runs.append(
                TrialRun(
                    rig_trial_id=f"demo-{study.id}-{code}-{trial.index}",
                    rig="in-silico",
                    seed=int(row.seed) % 2**31,
                    status="finished",
                    end_state="finished",
                    telemetry_path=telemetry_path.as_posix(),
                    rows=pq.ParquetFile(path).metadata.num_rows,
                    started_by=DEMO_ACTOR,
                )
            )
        steps = session_steps(protocol, participant.sequence_index)
        session.step = len(steps) - 1  # the final "done" step
        session.state = "done"
        session.consent_at = session.ended_at = utcnow()
    study.description = _READY.format(n=trials["participant"].nunique(), seed=DEMO_SEED)
    study.archived_at = utcnow()  # simulated data: read-only, never mixed with a real session
    audit(db, DEMO_ACTOR, "study.demo_imported", f"study:{study.id}", trials=len(trials))
    return study


def prepare_demo(settings: Settings, factory: sessionmaker[Session]) -> None:
    """Create the demo study, simulate its cohort and import it (blocking)."""
    if not demo_needed(factory):
        return
    with session_scope(factory) as db:
        _ensure_study(db)
    log.info("demo: simulating %d participants", DEMO_PARTICIPANTS)
    try:
        folder = simulate_cohort(settings)
        with session_scope(factory) as db:
            import_cohort(settings, db, folder)
    except Exception as error:
        log.exception("demo: preparation failed")
        with session_scope(factory) as db:
            study = db.scalar(select(Study).where(Study.name == DEMO_STUDY_NAME))
            study.description = f"The demo could not be prepared: {error}"
        return
    log.info("demo: ready")


def start_demo(settings: Settings, factory: sessionmaker[Session]) -> threading.Thread | None:
    """Prepare the demo in a background thread when it is enabled and still needed."""
    if not settings.server.demo or not demo_needed(factory):
        return None
    thread = threading.Thread(
        target=prepare_demo, args=(settings, factory), name="demo", daemon=True
    )
    thread.start()
    return thread
