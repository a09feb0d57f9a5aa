"""Guidance, TLC and drivers on the front axle's course (not the body heading), checked on
the project's own vehicle model, on simulated drives and against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.drive import DriveSpec
from controller.driver import DriverParams
from controller.guidance import guidance_torque
from controller.road import Road, RoadSpec, load_road
from controller.simulation import TrialSpec, simulate_batch
from controller.tlc import time_to_lane_crossing
from controller.vehicle import VehicleParams, VehicleState, step_vehicle

PARAMS = VehicleParams()
SPEED = 130 / 3.6
SHORT = load_road("test_short")


def steady_cornering(radius: float):
    """Steady state of the vehicle model whose front-axle centre circles ``radius`` m
    (+ left) at 130 km/h: (v_y, r, δ), found by stepping the model at a fixed wheel angle
    and rescaling the angle until the front axle's radius V_F/r is the one asked for."""
    a = PARAMS.front_axle_distance
    delta = PARAMS.steady_state_steer(SPEED, radius)
    state = VehicleState(speed=SPEED)
    for _ in range(4):
        for _ in range(8000):  # 8 s at 1 kHz: the yaw mode settles in well under 2 s
            state = step_vehicle(state, delta, 1e-3, PARAMS)
        lateral = state.lateral_velocity + a * state.yaw_rate
        axle_radius = math.hypot(SPEED, lateral) / state.yaw_rate
        delta *= axle_radius / radius
    return state.lateral_velocity, state.yaw_rate, delta


@pytest.mark.parametrize("radius", [500.0, -500.0], ids=["left", "right"])
def test_steady_cornering_on_the_lane_centre_is_left_alone(radius):
    vy, r, _ = steady_cornering(radius)
    a = PARAMS.front_axle_distance
    # Independent of controller.vehicle's helpers: the front-axle centre's velocity.
    lateral = vy + a * r
    sideslip = math.atan2(lateral, SPEED)
    axle_speed = math.hypot(SPEED, lateral)
    curvature = r / axle_speed
    assert curvature == pytest.approx(1.0 / radius, rel=1e-6)
    # The body points inwards of the direction of travel: about 0.4° (outwards travel).
    assert 0.2 < math.degrees(abs(sideslip)) < 0.8 and sideslip * radius < 0.0
    # On the lane centre, travelling along it: course error 0, heading error −β_F.
    course = 0.0
    for width in (3.0, 5.0):
        state = (0.0, course, axle_speed, curvature, 1.0 / radius, width)
        track = PARAMS.front_track
        tlc = time_to_lane_crossing(*state, track, sideslip=sideslip)
        assert tlc >= 20.0  # never (or beyond any cap)
        for law in ("ref", "tlc"):
            torque = guidance_torque(law, *state, track, sideslip=sideslip)
            assert abs(torque) < 0.01
        # The body heading instead of the course would see a crossing in a few seconds.
        wrong = time_to_lane_crossing(0.0, -sideslip, SPEED, r / SPEED, 1 / radius, width, track)
        assert wrong < 10.0


def _long_curve(direction: str) -> Road:
    return Road.from_spec(
        RoadSpec(
            name=f"long_{direction}",
            segments=[
                {"type": "straight", "length": 400.0},
                {"type": "arc", "length": 1600.0, "radius": 500.0, "direction": direction},
                {"type": "straight", "length": 400.0},
            ],
        )
    )


def test_noise_free_driver_without_band_holds_the_centre_of_a_curve():
    driver = DriverParams(motor_noise=0.0, tolerance=0.0, preferred_offset=0.0)
    for direction in ("left", "right"):
        specs = [
            TrialSpec("P01", DriveSpec(law=law, lane_width=3.0, kind="test", seed=1), driver=driver)
            for law in ("man", "ref", "tlc")
        ]
        frames = simulate_batch(specs, _long_curve(direction), duration=60.0)
        for spec, frame in zip(specs, frames, strict=True):
            # Deep in the curve (from 20 s after its entry), at the cruise speed.
            steady = frame[frame["s"] > 400.0 + 20.0 * SPEED]
            assert len(steady) > 500 and (steady["speed"] > 0.999 * SPEED).all()
            assert steady["lateral_offset"].abs().max() < 0.02, (direction, spec.drive.law)


@pytest.fixture(scope="module")
def guided_drive():
    """A TLC-guided drive of the default driver on the short road (3 m)."""
    spec = TrialSpec(
        "P01", DriveSpec(law="tlc", lane_width=3.0, kind="test", seed=5, road="test_short")
    )
    return simulate_batch([spec], SHORT)[0]


def test_course_error_is_the_direction_of_the_recorded_front_axle_positions(guided_drive):
    frame = guided_drive
    x, y = frame["x"].to_numpy(), frame["y"].to_numpy()
    inner = np.arange(1, len(frame) - 1)
    moving = inner[frame["speed"].to_numpy()[inner] > 5.0]
    direction = np.arctan2(y[moving + 1] - y[moving - 1], x[moving + 1] - x[moving - 1])
    tangent = SHORT.heading_at(frame["s"].to_numpy()[moving])
    measured = np.angle(np.exp(1j * (direction - tangent)))
    recorded = frame["course_error"].to_numpy()[moving]
    assert np.degrees(np.abs(measured - recorded)).max() < 0.01
    # ... which is not the body heading: in the curves they differ by the sideslip.
    curved = frame["road_curvature"].to_numpy()[moving] != 0.0
    gap = np.degrees(np.abs(recorded - frame["heading_error"].to_numpy()[moving]))[curved]
    assert np.median(gap) > 0.2


def brute_force_rigid_body_tlc(rows, road: Road, track: float, a: float, horizon=8.0, dt=1e-3):
    """First time a front wheel reaches a boundary of the current segment's lane, by RK4
    integration of the rigid body from recorded telemetry rows (world frame).

    The body starts at the recorded pose (front-axle centre x, y; body yaw) and moves with
    the recorded yaw rate and constant body-frame velocity, the front-axle centre along
    the recorded course at V_F = u / cos(course − heading); the centre of gravity sits a
    behind it; the wheels at (a, ±track/2) in the body frame. The boundaries are those of
    the segment the car is on (the lane centre's circle or line through the recorded s).
    """
    s = rows["s"].to_numpy()
    yaw = rows["yaw"].to_numpy()
    slip = (rows["course_error"] - rows["heading_error"]).to_numpy()
    v_axle = rows["speed"].to_numpy() / np.cos(slip)
    r = rows["yaw_rate"].to_numpy()
    u = v_axle * np.cos(slip)
    v_cg = v_axle * np.sin(slip) - a * r
    x = rows["x"].to_numpy() - a * np.cos(yaw)
    y = rows["y"].to_numpy() - a * np.sin(yaw)
    kr = rows["road_curvature"].to_numpy()
    px, py, ph = road.pose(s, 0.0)
    half = 0.5 * rows["lane_width"].to_numpy()

    def margin(x, y, yaw):
        worst = np.full(x.shape, np.inf)
        for q in (0.5 * track, -0.5 * track):
            wx = x + a * np.cos(yaw) - q * np.sin(yaw) - px
            wy = y + a * np.sin(yaw) + q * np.cos(yaw) - py
            lx = wx * np.cos(ph) + wy * np.sin(ph)  # in the lane centre's frame at s
            ly = -wx * np.sin(ph) + wy * np.cos(ph)
            with np.errstate(divide="ignore", invalid="ignore"):
                radius = 1.0 / kr
                curved = radius - np.sign(radius) * np.hypot(lx, ly - radius)
            offset = np.where(kr == 0.0, ly, curved)
            worst = np.minimum(worst, half - np.abs(offset))
        return worst

    def rates(yaw):
        c, sn = np.cos(yaw), np.sin(yaw)
        return u * c - v_cg * sn, u * sn + v_cg * c

    found = np.full(s.shape, np.inf)
    previous = margin(x, y, yaw)
    for step in range(1, round(horizon / dt) + 1):
        k1 = rates(yaw)
        k2 = rates(yaw + 0.5 * dt * r)
        k4 = rates(yaw + dt * r)
        x = x + dt / 6 * (k1[0] + 4 * k2[0] + k4[0])  # k3 = k2: the rates depend on yaw only
        y = y + dt / 6 * (k1[1] + 4 * k2[1] + k4[1])
        yaw = yaw + dt * r
        current = margin(x, y, yaw)
        crossed = np.isinf(found) & (current <= 0.0)
        fraction = previous[crossed] / (previous[crossed] - current[crossed])
        found[crossed] = (step - 1 + fraction) * dt
        previous = current
    return found


def test_recorded_tlc_agrees_with_a_brute_force_rigid_body(guided_drive):
    frame = guided_drive
    candidates = frame[
        (frame["speed"] > 30.0) & (frame["tlc"] > 0.0) & np.isfinite(frame["tlc"])
    ].index.to_numpy()
    rows = frame.loc[candidates[:: max(1, len(candidates) // 150)]]
    assert len(rows) > 100 and (rows["road_curvature"] != 0.0).mean() > 0.2
    horizon = 6.0
    expected = brute_force_rigid_body_tlc(
        rows, SHORT, PARAMS.front_track, PARAMS.front_axle_distance, horizon=horizon
    )
    recorded = rows["tlc"].to_numpy()
    within = recorded < horizon - 0.1
    assert within.mean() > 0.5
    np.testing.assert_allclose(recorded[within], expected[within], rtol=0.01, atol=0.01)
    assert np.all(expected[~within] >= horizon - 0.2)


def test_tlc_sees_the_current_segment_only_before_a_curve_entry(guided_drive):
    """Our decision (docs/science.md): the road ahead is not seen. On the straight before
    the first curve the recorded TLC is that of the straight's boundary lines, even when
    the car already turns in (the short TLC the curve-entry artefact is made of)."""
    frame = guided_drive
    entry = float(SHORT.starts[1])
    before = frame[(frame["s"] > entry - 40.0) & (frame["s"] < entry)]
    assert len(before) > 50 and (before["road_curvature"] == 0.0).all()
    slip = (before["course_error"] - before["heading_error"]).to_numpy()
    v_axle = before["speed"].to_numpy() / np.cos(slip)
    straight = time_to_lane_crossing(
        before["lateral_offset"].to_numpy(),
        before["course_error"].to_numpy(),
        v_axle,
        before["yaw_rate"].to_numpy() / v_axle,
        0.0,
        3.0,
        PARAMS.front_track,
        sideslip=slip,
    )
    np.testing.assert_allclose(before["tlc"], straight, rtol=1e-9)
    # A driver already on the curve's circle 20 m before it gets about 0.7 s, not "never".
    anticipating = time_to_lane_crossing(0.0, 0.0, SPEED, 1 / 500, 0.0, 3.0, PARAMS.front_track)
    assert (
        anticipating == pytest.approx(math.sqrt(2 * 0.69 * 500) / SPEED, rel=0.05)
        and anticipating < 1.0
    )
