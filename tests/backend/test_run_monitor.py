"""Monitoring a run is a pure state machine: statuses and clock values in, decisions out."""

from __future__ import annotations

from backend.run_monitor import NODE_TIMEOUT, RunMonitor
from controller.messages import TrialStatus


def monitor(**fields) -> RunMonitor:
    return RunMonitor(1, "R1", 2, started_monotonic=100.0, **fields)


def test_confirmation_then_the_end():
    run = monitor(guided=True)
    assert run.on_status(TrialStatus("other", "running")) is None
    assert run.on_status(TrialStatus("R1", "running", t=0.1)) == "confirmed"
    assert run.on_status(TrialStatus("R1", "running", t=0.2)) is None
    end = TrialStatus("R1", "finished", t=9.0, message="duration 9 s reached")
    assert run.on_status(end) == "ended" and run.ending
    assert run.outcome(end, unguided_limit=1.0) == ("finished", "duration 9 s reached")
    assert run.on_status(end) is None  # once


def test_what_an_end_means():
    silent = TrialStatus("R1", "finished", t=9.0, message="m", unguided_time=2.5)
    assert monitor(guided=True).outcome(silent, 1.0)[0] == "controller_lost"
    assert monitor(guided=False).outcome(silent, 1.0)[0] == "finished"  # manual stands
    zeroed = TrialStatus("R1", "finished", t=9.0, forced_zero_time=3.0)
    assert monitor(guided=True).outcome(zeroed, 1.0)[0] == "guidance_zeroed"
    aborted = TrialStatus("R1", "aborted", message="emergency stop")
    assert monitor(requested="estop").outcome(aborted, 1.0) == ("emergency_stop", "emergency stop")


def test_an_unconfirmed_start_times_out_once():
    run = monitor()
    assert not run.start_overdue(104.0, timeout=5.0)
    assert run.start_overdue(105.5, timeout=5.0) and run.ending
    assert not run.start_overdue(106.0, timeout=5.0)


def test_lost_nodes_and_a_lost_sim_ends_the_run():
    run = monitor(confirmed=True)
    late = 100.0 + NODE_TIMEOUT + 0.5
    assert run.lost_nodes(late, {"sim": late - 0.5, "controller": late - 0.5}, 3.0) == []
    assert run.lost_nodes(late, {"sim": late - 0.5}, 3.0) == ["controller"]
    assert run.lost == {"controller": 3.0} and not run.ending
    assert run.lost_nodes(late + 5, {"sim": late - 0.5}, 8.0) == ["sim"]
    assert run.ending and run.lost["sim"] == 8.0
