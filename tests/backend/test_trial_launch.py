"""Launching a trial is a pure plan: the drive of the trial's condition, the seed, the file
and the start command follow from the protocol, the trial and the random parts given."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from backend.trial_launch import plan_launch
from controller.messages import TrialCommand
from protocols import load_protocol

PROTOCOL = load_protocol(Path(__file__).parents[1] / "protocols" / "four_laws.yaml")


def a_trial(condition: str, index: int = 3):
    study = SimpleNamespace(name="four")
    participant = SimpleNamespace(id=2, code="P02", study_id=7, study=study, sequence_index=0)
    session = SimpleNamespace(participant=participant)
    return SimpleNamespace(
        session=session, index=index, block=index, condition=condition, kind="test",
        lane_width=3.0,
    )  # fmt: skip


def test_the_plan_carries_the_condition_s_drive_whole():
    launch = plan_launch(
        PROTOCOL, a_trial("TLC2"), 2, duration=12.0, run_token="tok", id_suffix="abcd1234",
        software={"software_version": "x"},
    )  # fmt: skip
    assert launch.rig_trial_id == "P02-04-abcd1234"
    assert launch.seed == 2 * 1000 + 3 * 10 + 2
    assert launch.drive == PROTOCOL.drive("TLC2", "test", 3.0, seed=launch.seed, run_token="tok")
    assert launch.telemetry_path == "telemetry/study7/P02/trial04_run2_P02-04-abcd1234"
    assert launch.metadata["condition"] == "TLC2" and launch.metadata["law"] == "tlc"
    assert launch.metadata["drive"]["parameters"] == {"gain": 0.6}
    assert launch.metadata["software_version"] == "x"
    back = TrialCommand.from_bytes(launch.command.to_bytes())
    assert back.drive == launch.drive and back.duration == 12.0 and back.run_token == "tok"


def test_the_same_inputs_give_the_same_plan():
    args = dict(duration=None, run_token="t", id_suffix="s", software={})
    assert plan_launch(PROTOCOL, a_trial("MAN"), 1, **args) == plan_launch(
        PROTOCOL, a_trial("MAN"), 1, **args
    )
