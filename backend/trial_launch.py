"""Launching a trial, as a pure function: everything a run needs, decided from its inputs.

``plan_launch`` takes the protocol, the participant's trial, the attempt number and the
random parts (passed in, so the plan is reproducible in a test) and returns a
:class:`Launch`: the rig's trial id, the noise seed, the drive spec
(``controller.drive.DriveSpec``, the one value the rig gets), the telemetry file's place
and metadata, and the start command. ``backend.lab.Lab`` is the shell that stores it, opens
the recording and sends the command.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from controller.drive import DriveSpec
from controller.guidance import DEFAULT_VEHICLE_WIDTH
from controller.messages import TrialCommand

__all__ = ["Launch", "plan_launch"]


@dataclass(frozen=True)
class Launch:
    """What starting one run of a trial means."""

    rig_trial_id: str
    """The id sent in the start command and echoed in the rig's status."""
    seed: int
    """Seed of the simulated driver's noise [-]."""
    drive: DriveSpec
    """The drive the rig is sent."""
    duration: float | None
    """Trial length [s]; None = the whole road."""
    telemetry_path: str
    """The recording's place, relative to the data dir (without suffix)."""
    metadata: dict[str, Any]
    """The telemetry file's metadata."""
    command: TrialCommand
    """The start command."""


def plan_launch(
    protocol,
    trial,
    attempt: int,
    *,
    duration: float | None,
    run_token: str,
    id_suffix: str,
    software: dict[str, Any],
) -> Launch:
    """The launch of run ``attempt`` (1-based) of ``trial`` (a ``backend.models.Trial``).

    ``duration`` [s] (None: the whole road), ``run_token`` and ``id_suffix`` (random, from
    the caller), ``software``: the version and environment recorded in the file.
    """
    participant = trial.session.participant
    seed = (participant.id * 1000 + trial.index * 10 + attempt) % (2**31)
    rig_trial_id = f"{participant.code}-{trial.index + 1:02d}-{id_suffix}"
    drive = protocol.drive(
        trial.condition, trial.kind, trial.lane_width, seed=seed, run_token=run_token
    )
    path = (
        f"telemetry/study{participant.study_id}/{participant.code}/"
        f"trial{trial.index + 1:02d}_run{attempt}_{rig_trial_id}"
    )
    metadata = {
        "participant": participant.code,
        "condition": trial.condition,
        "law": drive.law,
        "lane_width": drive.lane_width,
        "kind": drive.kind,
        "protocol": protocol.name,
        "study": participant.study.name,
        "sequence_index": participant.sequence_index,
        "trial_index": trial.index,
        "block": trial.block,
        "run": attempt,
        "rig_trial_id": rig_trial_id,
        "seed": seed,
        "duration": duration,
        "road": drive.road,
        "vehicle_width": DEFAULT_VEHICLE_WIDTH,
        "drive": drive.to_dict(),
        **software,
    }
    command = TrialCommand(
        action="start",
        trial_id=rig_trial_id,
        participant=participant.code,
        drive=drive,
        duration=duration,
    )
    return Launch(rig_trial_id, seed, drive, duration, path, metadata, command)
