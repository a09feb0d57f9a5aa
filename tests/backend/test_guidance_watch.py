"""The live guidance alarm (`backend.guidance_watch`), fed statuses like the sim's at 4 Hz."""

from __future__ import annotations

import pytest

from backend.guidance_watch import GuidanceWatch
from controller.messages import TrialStatus

PERIOD = 0.25
"""The sim's status period while running [s]."""


def feed(watch: GuidanceWatch, unguided_rate: float, forced_rate: float, seconds: float):
    """Statuses of a drive that loses guidance at these rates [s/s]; returns (now, alarms)."""
    alarms = []
    for k in range(round(seconds / PERIOD) + 1):
        now = k * PERIOD
        status = TrialStatus(
            "T",
            "running",
            t=now,
            unguided_time=unguided_rate * now,
            forced_zero_time=forced_rate * now,
        )
        watch.observe(now, status)
        alarms.append(watch.alarm(now))
    return alarms


def test_a_stalled_controller_raises_the_alarm_within_a_second():
    alarms = feed(GuidanceWatch(), 1.0, 0.0, 3.0)
    assert alarms[0] is None  # one status says nothing about a rate
    first = next(k for k, a in enumerate(alarms) if a is not None)
    assert first * PERIOD <= 1.0
    assert alarms[-1].cause == "controller" and alarms[-1].lost == pytest.approx(1.0)
    assert "press Stop" in alarms[-1].message


def test_the_safety_layer_forcing_zero_is_told_apart():
    alarm = feed(GuidanceWatch(), 0.0, 1.0, 2.0)[-1]
    assert alarm.cause == "safety" and "safety layer" in alarm.message


def test_a_short_gap_and_a_healthy_drive_raise_nothing():
    assert all(a is None for a in feed(GuidanceWatch(), 0.05, 0.0, 5.0))
    assert all(a is None for a in feed(GuidanceWatch(), 0.0, 0.0, 5.0))


def test_statuses_that_stop_coming_end_the_alarm():
    watch = GuidanceWatch()
    feed(watch, 1.0, 0.0, 2.0)
    assert watch.alarm(2.0) is not None
    assert watch.alarm(3.5) is None  # nothing heard for over a second: not this alarm's call


def test_bad_thresholds_are_refused():
    with pytest.raises(ValueError, match="threshold"):
        GuidanceWatch(window=1.0, threshold=1.0)
