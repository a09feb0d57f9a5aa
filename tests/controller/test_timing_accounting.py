"""The rig's timing bookkeeping without processes: the sim's round-trip accounting, the
controller's tick schedule, and `steerlab rig-health`'s scheduler warning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.commands.rig_health import autogroup_enabled, timing_warnings
from controller.controller_node import ControllerCore, ControllerOptions
from controller.messages import VehicleState
from controller.motors import make_motor
from controller.safety import SafetyLimits
from controller.sim_node import RoundTrips


def test_round_trips_match_a_brute_force_count():
    rate, after = 1000.0, 0.050
    rng = np.random.default_rng(4)
    n = 3000
    sent = np.arange(n) / rate
    # a 0.2 s stall, then the sim's catch-up burst: 100 states within 1 ms
    sent[1000:1100] = 1.2 + np.arange(100) * 1e-5
    sent[1100:] += 0.2
    # answers: most within a few ms, some after the verdict, some never
    delay = rng.exponential(0.002, n)
    delay[rng.choice(n, 40, replace=False)] = 0.2  # late
    lost = rng.choice(n, 25, replace=False)
    delay[lost] = np.inf
    events = [(t, 0, seq) for seq, t in enumerate(sent)]
    events += [(sent[s] + delay[s], 1, s) for s in range(n) if np.isfinite(delay[s])]
    trips = RoundTrips(rate, after)
    for t, kind, seq in sorted(events):
        (trips.answered if kind else trips.sent)(seq, t)
    report = trips.window()
    # a state is judged when the first state sent `after` or more after it goes out
    judge = np.searchsorted(sent - after, sent, side="left")
    judged = judge < n  # the last ones have no verdict yet
    verdict_time = np.where(judged, sent[np.minimum(judge, n - 1)], np.inf)
    unanswered = judged & ~(sent + delay < verdict_time)
    late = unanswered & np.isfinite(delay)
    on_time = ~unanswered & np.isfinite(delay) & (sent + delay < verdict_time)
    assert report["unanswered_states"] == unanswered.sum()
    assert report["late_answers"] == late.sum()
    never = judged & ~np.isfinite(delay)
    assert report["unanswered_states"] - report["late_answers"] == never.sum()
    on_time_delays = np.sort(delay[on_time | (~judged & np.isfinite(delay))]) * 1e3
    assert report["round_trip_max_ms"] == pytest.approx(on_time_delays[-1], abs=1e-6)
    assert report["round_trip_p50_ms"] == pytest.approx(np.percentile(on_time_delays, 50), abs=0.05)


def test_a_catch_up_burst_is_judged_by_time_not_by_steps():
    """After a stall the sim publishes the missed steps at once; each is answered 5 ms
    after it went out, so none is unanswered (counting 50 steps, the rule of before, judged
    each burst state when the state 50 steps later went out, microseconds after it)."""
    trips = RoundTrips(1000.0)
    events = []
    for seq in range(300):
        t = seq * 0.001 if seq < 100 else 0.2 + seq * 1e-6 if seq < 200 else seq * 0.001 + 0.1
        events += [(t, 0, seq), (t + 0.005, 1, seq)]
    for t, kind, seq in sorted(events):
        (trips.answered if kind else trips.sent)(seq, t)
    report = trips.window()
    assert report["unanswered_states"] == 0 and report["late_answers"] == 0
    assert report["round_trip_max_ms"] == pytest.approx(5.0)


def test_round_trips_restart_ignores_answers_to_the_previous_trial():
    trips = RoundTrips(1000.0)
    for seq in range(10):
        trips.sent(seq, seq * 0.001)
    trips.restart()
    trips.answered(5, 0.02)  # an answer to the old trial's state 5
    report = trips.window()
    assert math.isnan(report["round_trip_max_ms"]) and report["unanswered_states"] == 0


def test_controller_ticks_only_when_the_watchdog_could_trip():
    limits = SafetyLimits(watchdog_timeout=0.020)
    core = ControllerCore(
        ControllerOptions(law="ref", limits=limits, tick_period=0.001),
        make_motor("sim"),
        0.0,
    )
    assert core.next_tick(0.0) == 0.001  # no state yet: the watchdog ticks
    state = VehicleState(
        seq=0,
        t=0.0,
        s=0.0,
        lateral_offset=0.1,
        heading_error=0.0,
        speed=30.0,
        yaw_rate=0.0,
        road_curvature=0.0,
        lane_width=3.0,
        steering_wheel_angle=0.0,
        lateral_velocity=0.0,
        course_error=0.0,
    )
    core.handle_state(state.to_bytes(), 1.0)
    assert core.next_tick(1.0) == 1.020  # states flow: sleep until it could trip
    assert core.next_tick(1.030) == 1.031  # stale: tick through the ramp
    core.safety._output = 1.0  # a torque to ramp down after the trip
    core.tick(1.031)
    assert core.safety.watchdog_active and core.next_tick(1.031) == pytest.approx(1.032)
    now = 1.031
    for _ in range(100):  # 1 N·m at 30 N·m/s: 34 ticks
        now = core.next_tick(now)
        core.tick(now)
        if core.safety.output == 0.0:
            break
    assert core.next_tick(1.2) == math.inf  # zero torque: nothing to do until a state comes
    core.handle_state(state.to_bytes(), 1.3)
    assert core.next_tick(1.3) == pytest.approx(1.320)


def test_rig_health_warns_about_a_tail_on_the_normal_scheduler_only():
    tail = {"steps_window": 1000, "late_steps_window": 20, "unanswered_window": 0}
    quiet = {"steps_window": 1000, "late_steps_window": 1, "round_trip_p99_ms": 1.2}
    [warning] = timing_warnings({"sim": {**tail, "realtime_priority": 0}, "controller": {}})
    assert "20 of 1000 sim steps late" in warning and "--realtime-priority" in warning
    # where the scheduler shares the CPU between sessions first, the cure without rights
    assert ("steerlab background -- firefox" in warning) == autogroup_enabled()
    assert timing_warnings({"sim": {**quiet, "realtime_priority": 0}}) == []
    on_fifo = {"sim": {**tail, "realtime_priority": 10}, "controller": {"realtime_priority": 10}}
    assert timing_warnings(on_fifo) == []
    only_sim = {"sim": {"unanswered_window": 3, "realtime_priority": 10}}
    assert timing_warnings(only_sim) == []  # the sim has its priority, no controller reported
    [warning] = timing_warnings(
        {"sim": {"unanswered_window": 3, "realtime_priority": 10}, "controller": {}}
    )
    assert "controller on the normal scheduler" in warning and "3 states unanswered" in warning
    assert "Pause button" in warning
    # a tail of a drive that has ended: the last window is quiet, the totals are not
    ended = {**quiet, "steps": 300_000, "late_steps": 6000, "unanswered_states": 12}
    [warning] = timing_warnings({"sim": {**ended, "realtime_priority": 0}})
    assert "12 states unanswered since it started" in warning
    assert "6000 of 300000 sim steps late since it started" in warning
    assert timing_warnings({"sim": {**quiet, "steps": 300_000, "late_steps": 100}}) == []
