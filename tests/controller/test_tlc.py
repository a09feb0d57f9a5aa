"""TLC against a brute-force forward simulation, hand-derived values, the paper's closed
forms and geometric properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.tlc import (
    time_to_lane_crossing,
    tlc_curved_road_curved_path,
    tlc_curved_road_straight_path,
    tlc_straight_road_curved_path,
    tlc_straight_road_straight_path,
)

SPEED = 130 / 3.6


# --- An independent brute force: integrate the rigid body, watch the wheels -----------


def _lateral_offset_world(x, y, road_curvature):
    """Lateral offset of world points from a lane centre through the origin along +x."""
    if road_curvature == 0.0:
        return y
    radius = 1.0 / road_curvature
    return radius - np.sign(radius) * np.hypot(x, y - radius)


FRONT_AXLE = 1.47  # CG to front axle [m]: where the brute force puts the centre of gravity


def brute_force_tlc(states, horizon=8.0, dt=1e-3):
    """First time a front wheel is on or beyond a boundary, by RK4 steps of the rigid body.

    ``states`` holds arrays lateral_offset, course_error, speed, path_curvature,
    road_curvature (one for the batch), lane_width, vehicle_width and sideslip, all of the
    front-axle centre F. The body is set up from them and then integrated on its own: body
    heading ψ = course − sideslip, body-frame velocity of F (V·cos β, V·sin β), yaw rate
    r = κ·V; the centre of gravity sits FRONT_AXLE behind F and moves with constant
    body-frame velocity (u, v_F − a·r); the wheels sit at (a, ±w/2) in the body frame.
    Returns times (inf if none within ``horizon``) and the crossing slope |d margin/dt| to
    spot grazing cases.
    """
    lateral_offset, course, speed, path_curvature, road_curvature, lane_width, width, slip = states
    a = FRONT_AXLE
    yaw = (course - slip).astype(float)
    u = speed * np.cos(slip)
    yaw_rate = path_curvature * speed
    v_cg = speed * np.sin(slip) - a * yaw_rate
    x = -a * np.cos(yaw)
    y = lateral_offset - a * np.sin(yaw)

    def margins(x, y, yaw):
        out = []
        for q in (0.5 * width, -0.5 * width):
            wx = x + a * np.cos(yaw) - q * np.sin(yaw)
            wy = y + a * np.sin(yaw) + q * np.cos(yaw)
            r = _lateral_offset_world(wx, wy, road_curvature)
            out.append(0.5 * lane_width - r)
            out.append(r + 0.5 * lane_width)
        return np.min(out, axis=0)

    def derivative(yaw):
        c, s = np.cos(yaw), np.sin(yaw)
        return u * c - v_cg * s, u * s + v_cg * c, yaw_rate

    found = np.full(n := lateral_offset.size, np.inf)
    slope = np.full(n, np.nan)
    previous = margins(x, y, yaw)
    found[previous <= 0.0] = 0.0
    for step in range(1, round(horizon / dt) + 1):
        k1 = derivative(yaw)
        k2 = derivative(yaw + 0.5 * dt * k1[2])
        k3 = derivative(yaw + 0.5 * dt * k2[2])
        k4 = derivative(yaw + dt * k3[2])
        x = x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        y = y + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        yaw = yaw + dt * yaw_rate
        current = margins(x, y, yaw)
        crossed = np.isinf(found) & (current <= 0.0)
        if crossed.any():
            fraction = previous[crossed] / (previous[crossed] - current[crossed])
            found[crossed] = (step - 1 + fraction) * dt
            slope[crossed] = (previous[crossed] - current[crossed]) / dt
        previous = current
    return found, slope


def random_states(rng, n, *, road_curved, path_curved):
    lane_width = rng.choice([3.0, 5.0], n)
    width = rng.choice([0.0, 1.62, 1.8], n)
    room = 0.5 * (lane_width - width)
    lateral_offset = rng.uniform(-1.05, 1.05, n) * room  # a few start over the line
    course = rng.normal(0.0, 0.04, n) + rng.choice([0.0, 0.3], n, p=[0.9, 0.1]) * rng.normal(size=n)
    # Front-axle sideslip: ~0.4° at speed in curves, large in a few (slow, steered) cases.
    sideslip = rng.normal(0.0, 0.01, n) + rng.choice([0.0, 0.2], n, p=[0.9, 0.1]) * rng.normal(
        size=n
    )
    speed = rng.uniform(5.0, 40.0, n)
    path_curvature = rng.uniform(-0.012, 0.012, n) if path_curved else np.zeros(n)
    road_radius = rng.uniform(200.0, 2000.0) * rng.choice([-1.0, 1.0])
    road_curvature = 1.0 / road_radius if road_curved else 0.0
    return (
        lateral_offset,
        course,
        speed,
        path_curvature,
        road_curvature,
        lane_width,
        width,
        sideslip,
    )


@pytest.mark.parametrize("road_curved", [False, True], ids=["straight_road", "curved_road"])
@pytest.mark.parametrize("path_curved", [False, True], ids=["straight_path", "curved_path"])
def test_matches_brute_force_simulation(road_curved, path_curved):
    rng = np.random.default_rng(1000 + 2 * road_curved + path_curved)
    for _batch in range(3):  # a new road radius per batch
        states = random_states(rng, 400, road_curved=road_curved, path_curved=path_curved)
        horizon = 8.0
        expected, slope = brute_force_tlc(states, horizon=horizon)
        *args, sideslip = states
        got = time_to_lane_crossing(*args, sideslip=sideslip)
        # Grazing paths (touching the line at a near-zero closing speed) are ill-posed for
        # a stepped search; everything else must agree to well within 1 ms.
        grazing = np.isfinite(expected) & (expected > 0) & (slope < 1e-3)
        within = expected < horizon
        check = ~grazing
        assert np.all(np.isfinite(got) | np.isposinf(got))
        np.testing.assert_allclose(got[check & within], expected[check & within], atol=1e-3)
        assert np.all(got[check & ~within] >= horizon - 1e-3)
        assert grazing.mean() < 0.02
        assert (expected == 0).any() and np.isfinite(expected[expected > 0]).any()


def test_the_path_starts_along_the_course_not_the_heading():
    # Body parallel to the road, but the front axle travels 0.4° to the right (sideslip):
    # a straight path on a straight road crosses the right line; wheels on the body normal.
    lateral, sideslip = 0.1, math.radians(-0.4)
    margin = 1.5 + lateral - 0.81  # right wheel at y = lateral − 0.81 (heading 0)
    expected = margin / (SPEED * math.sin(-sideslip))
    got = time_to_lane_crossing(lateral, sideslip, SPEED, 0.0, 0.0, 3.0, 1.62, sideslip=sideslip)
    assert got == pytest.approx(expected, rel=1e-12)
    assert time_to_lane_crossing(lateral, 0.0, SPEED, 0.0, 0.0, 3.0, 1.62) == math.inf


# --- Hand-derived values ---------------------------------------------------------------


def test_straight_road_straight_path_by_hand():
    # A point (zero width) 1.5 − 0.2 = 1.3 m from the left line, heading 0.02 rad left.
    expected = 1.3 / (SPEED * math.sin(0.02))
    got = time_to_lane_crossing(0.2, 0.02, SPEED, 0.0, 0.0, 3.0, 0.0)
    assert isinstance(got, float)
    assert got == pytest.approx(expected, rel=1e-12)


def test_rigid_body_wheel_offset_counts_heading():
    # With a heading ψ the left wheel sits at y = d + (w/2)·cos ψ, not d + w/2.
    heading = 0.3
    margin = 1.5 - (0.2 + 0.9 * math.cos(heading))
    expected = margin / (SPEED * math.sin(heading))
    assert time_to_lane_crossing(0.2, heading, SPEED, 0.0, 0.0, 3.0, 1.8) == pytest.approx(
        expected, rel=1e-12
    )


def test_parallel_on_straight_road_never_crosses():
    assert time_to_lane_crossing(0.3, 0.0, SPEED, 0.0, 0.0, 3.0, 1.8) == math.inf


def test_path_following_the_curve_never_crosses():
    for curvature in (0.002, -0.002):
        assert time_to_lane_crossing(0.1, 0.0, SPEED, curvature, curvature, 3.0, 1.8) == math.inf


def test_already_over_the_line_is_zero():
    assert time_to_lane_crossing(0.7, 0.0, SPEED, 0.0, 0.0, 3.0, 1.8) == 0.0
    assert time_to_lane_crossing(-0.65, -0.1, SPEED, 0.001, 0.002, 3.0, 1.8) == 0.0
    # On exactly the line counts as reached.
    assert time_to_lane_crossing(0.6, 0.0, SPEED, 0.0, 0.0, 3.0, 1.8) == 0.0


def test_circle_on_straight_road_by_hand():
    # Zero heading, path curvature κ to the left: the left wheel (curvature k = κ/(1 − κ·w/2))
    # reaches the line after turning θ = arccos(1 − k·margin); time θ/(κ·v).
    kappa, margin = 0.004, 0.6
    k = kappa / (1 - kappa * 0.9)
    expected = math.acos(1 - k * margin) / (kappa * SPEED)
    assert time_to_lane_crossing(0.0, 0.0, SPEED, kappa, 0.0, 3.0, 1.8) == pytest.approx(
        expected, rel=1e-12
    )


def test_straight_path_in_left_curve_drifts_out_by_hand():
    # Straight path tangent to the lane centre of radius R: the right wheel (outer side)
    # at radius R + w/2 meets the outer boundary R + W/2 after sqrt((R+W/2)² − (R+w/2)²).
    radius = 500.0
    distance = math.sqrt((radius + 1.5) ** 2 - (radius + 0.9) ** 2)
    got = time_to_lane_crossing(0.0, 0.0, SPEED, 0.0, 1 / radius, 3.0, 1.8)
    assert got == pytest.approx(distance / SPEED, rel=1e-12)


@pytest.mark.parametrize("curvature", [1e-300, 1e-14, -1e-14, 1e-9, -1e-9])
def test_tiny_path_curvature_is_continuous(curvature):
    # The exact answer moves with the curvature: the left wheel at q = 0.9 m runs on a
    # path of curvature k = κ/(1 − κ·q), which bends it by k·σ²/2 towards the line.
    margin = 1.5 - 0.1 - 0.9 * math.cos(0.01)
    sigma = margin / math.sin(0.01)  # straight-path distance
    k = curvature / (1 - curvature * 0.9)
    expected = (sigma - k * sigma**2 / 2 / math.tan(0.01)) / (SPEED * (1 - curvature * 0.9))
    got = time_to_lane_crossing(0.1, 0.01, SPEED, curvature, 0.0, 3.0, 1.8)
    assert got == pytest.approx(expected, rel=1e-9)


def test_side_restricts_the_boundary():
    both = time_to_lane_crossing(0.2, 0.02, SPEED, 0.0, 0.0, 3.0, 1.8)
    assert time_to_lane_crossing(0.2, 0.02, SPEED, 0.0, 0.0, 3.0, 1.8, side="left") == both
    assert time_to_lane_crossing(0.2, 0.02, SPEED, 0.0, 0.0, 3.0, 1.8, side="right") == math.inf
    with pytest.raises(ValueError, match="side"):
        time_to_lane_crossing(0.2, 0.02, SPEED, 0.0, 0.0, 3.0, 1.8, side="up")


def test_broadcasting_and_types():
    offsets = np.linspace(-0.5, 0.5, 4)
    headings = np.array([[-0.01], [0.0], [0.01]])
    got = time_to_lane_crossing(offsets, headings, SPEED, 0.0, 0.0, 3.0, 1.8)
    assert got.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            assert got[i, j] == time_to_lane_crossing(
                float(offsets[j]), float(headings[i, 0]), SPEED, 0.0, 0.0, 3.0, 1.8
            )
    assert isinstance(time_to_lane_crossing(0.0, 0.0, SPEED, 0.0, 0.0, 3.0, 1.8), float)


def test_degenerate_finite_inputs_give_no_nan():
    grid = np.array([0.0, -0.0, 1e-300, 1e-12, 0.5, -3.0, 1e3, 1e12])
    args = np.meshgrid(grid, grid, np.array([0.0, 1.0, 36.0]), grid, grid, indexing="ij")
    got = time_to_lane_crossing(*args, 3.0, 1.8)
    assert not np.isnan(got).any()
    assert (got >= 0).all()
    assert np.isnan(time_to_lane_crossing(math.nan, 0.0, SPEED, 0.0, 0.0, 3.0, 1.8))


# --- The paper's closed forms agree with the general computation (a point: width 0) ----


def test_closed_form_straight_road_straight_path():
    rng = np.random.default_rng(1)
    d = rng.uniform(-1.4, 1.4, 500)
    heading = rng.uniform(0.001, 1.0, 500)
    expected = tlc_straight_road_straight_path(1.5 - d, heading, SPEED)
    got = time_to_lane_crossing(d, heading, SPEED, 0.0, 0.0, 3.0, 0.0, side="left")
    np.testing.assert_allclose(got, expected, rtol=1e-9)


def test_closed_form_straight_road_curved_path():
    rng = np.random.default_rng(2)
    d = rng.uniform(-1.4, 1.4, 500)
    heading = rng.uniform(-0.3, 0.3, 500)
    kappa = rng.uniform(-0.01, 0.01, 500)
    expected = tlc_straight_road_curved_path(1.5 - d, heading, SPEED, kappa)
    got = time_to_lane_crossing(d, heading, SPEED, kappa, 0.0, 3.0, 0.0, side="left")
    np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-9)
    assert np.isinf(expected).any() and np.isfinite(expected).any()


@pytest.mark.parametrize("side", ["left", "right"])
def test_closed_form_curved_road_straight_path(side):
    rng = np.random.default_rng(3)
    radius = 500.0  # road bends left: the left boundary is the inner one
    d = rng.uniform(-1.4, 1.4, 500)
    heading = rng.uniform(-0.2, 0.2, 500)
    boundary_radius = radius - 1.5 if side == "left" else radius + 1.5
    beta = np.arccos(-np.sin(heading))  # the outward radial direction is −y here
    expected = tlc_curved_road_straight_path(radius - d, boundary_radius, beta, SPEED)
    got = time_to_lane_crossing(d, heading, SPEED, 0.0, 1 / radius, 3.0, 0.0, side=side)
    np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-9)
    assert np.isfinite(expected).any()


@pytest.mark.parametrize("side", ["left", "right"])
def test_closed_form_curved_road_curved_path(side):
    rng = np.random.default_rng(4)
    road_radius = -700.0  # a right-hand curve this time
    d = rng.uniform(-1.4, 1.4, 500)
    heading = rng.uniform(-0.2, 0.2, 500)
    kappa = rng.uniform(-0.01, 0.01, 500)
    kappa[np.abs(kappa) < 1e-5] = 1e-5
    point = np.stack([np.zeros_like(d), d])
    normal = np.stack([-np.sin(heading), np.cos(heading)])
    path_centre = point + normal / kappa
    road_centre = np.array([[0.0], [road_radius]])
    to_road = road_centre - path_centre
    to_point = point - path_centre
    gamma0 = np.arctan2(to_point[1], to_point[0]) - np.arctan2(to_road[1], to_road[0])
    boundary = abs(road_radius) + (1.5 if side == "left" else -1.5)  # left is outer here
    expected = tlc_curved_road_curved_path(
        1 / np.abs(kappa), np.hypot(*to_road), boundary, gamma0, np.sign(kappa), SPEED
    )
    got = time_to_lane_crossing(d, heading, SPEED, kappa, 1 / road_radius, 3.0, 0.0, side=side)
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6)
    assert np.isfinite(expected).any()


# --- Properties ------------------------------------------------------------------------

finite_state = st.tuples(
    st.floats(-3.0, 3.0),  # lateral offset
    st.floats(-math.pi, math.pi),  # heading error
    st.floats(0.0, 60.0),  # speed
    st.floats(-0.05, 0.05),  # path curvature
    st.floats(-0.01, 0.01),  # road curvature
    st.floats(2.0, 6.0),  # lane width
    st.floats(0.0, 2.0),  # vehicle width
)


@settings(max_examples=300, deadline=None)
@given(finite_state)
def test_tlc_is_never_negative_or_nan(state):
    value = time_to_lane_crossing(*state)
    assert value >= 0.0


@settings(max_examples=300, deadline=None)
@given(finite_state)
def test_mirror_symmetry(state):
    d, heading, speed, kappa, road, lane, width = state
    mirrored = time_to_lane_crossing(-d, -heading, speed, -kappa, -road, lane, width)
    assert mirrored == pytest.approx(time_to_lane_crossing(*state), rel=1e-9, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(finite_state, st.floats(0.0, 2.0))
def test_monotone_in_margin(state, extra):
    d, heading, speed, kappa, road, lane, width = state
    narrow = time_to_lane_crossing(d, heading, speed, kappa, road, lane, width)
    wide = time_to_lane_crossing(d, heading, speed, kappa, road, lane + extra, width)
    assert wide >= narrow or wide == pytest.approx(narrow, rel=1e-9)
