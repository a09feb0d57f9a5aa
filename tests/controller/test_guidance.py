"""The REF and TLC guidance laws: hand values, an independent prediction, signs, bounds and
the shape of the paper's Figure 3."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.guidance import (
    DEFAULT_VEHICLE_WIDTH,
    PAPER_SPEED,
    TLC_PARAMS,
    ReferenceGuidanceParams,
    TlcGuidanceParams,
    criticality,
    figure3_data,
    guidance_torque,
    reference_torque,
    tlc_torque,
)

SPEED = PAPER_SPEED


def _predict_by_integration(d, heading, speed, path_curvature, road_curvature, horizon):
    """Deviations after ``horizon`` by 1000 RK4 steps and world-frame road geometry."""
    x, y, yaw = 0.0, d, heading
    dt = horizon / 1000
    yaw_rate = path_curvature * speed
    for _ in range(1000):
        k1 = (math.cos(yaw), math.sin(yaw))
        k2 = (math.cos(yaw + 0.5 * dt * yaw_rate), math.sin(yaw + 0.5 * dt * yaw_rate))
        k4 = (math.cos(yaw + dt * yaw_rate), math.sin(yaw + dt * yaw_rate))
        x += speed * dt / 6 * (k1[0] + 4 * k2[0] + k4[0])
        y += speed * dt / 6 * (k1[1] + 4 * k2[1] + k4[1])
        yaw += yaw_rate * dt
    if road_curvature == 0.0:
        return y, yaw
    radius = 1.0 / road_curvature
    lateral = radius - math.copysign(math.hypot(x, y - radius), radius)
    # Tangent of a circle about (0, R): the radial angle turned by a quarter turn.
    tangent = math.atan2(y - radius, x) + math.copysign(math.pi / 2, radius)
    error = yaw - tangent
    return lateral, math.atan2(math.sin(error), math.cos(error))


def test_reference_torque_by_hand_on_straight_road():
    # Straight path on a straight road: e_lat = d + v·t·sin ψ, e_head = ψ.
    d, heading = 0.3, 0.01
    e_lat = d + SPEED * 0.7 * math.sin(heading)
    e_head_deg = math.degrees(heading)
    expected = -(e_lat * 0.9 + e_head_deg * 0.08) * 2.0
    torque, info = reference_torque(d, heading, SPEED, 0.0, 0.0, details=True)
    assert torque == pytest.approx(expected, rel=1e-12)
    assert info["predicted_lateral_deviation"] == pytest.approx(e_lat, rel=1e-12)
    assert info["predicted_heading_deviation"] == pytest.approx(heading, rel=1e-12)


@pytest.mark.parametrize(
    ("path_curvature", "road_curvature"),
    [(0.0, 0.002), (0.003, 0.0), (0.0021, 0.002), (-0.001, -0.0025), (1e-13, 0.0)],
)
def test_reference_prediction_matches_integration(path_curvature, road_curvature):
    for d, heading in [(0.2, 0.0), (-0.4, 0.02), (0.1, -0.03)]:
        lateral, head = _predict_by_integration(
            d, heading, SPEED, path_curvature, road_curvature, 0.7
        )
        _, info = reference_torque(d, heading, SPEED, path_curvature, road_curvature, details=True)
        assert info["predicted_lateral_deviation"] == pytest.approx(lateral, abs=1e-9)
        assert info["predicted_heading_deviation"] == pytest.approx(head, abs=1e-9)


def test_reference_heading_gain_is_per_degree():
    only_heading = ReferenceGuidanceParams(lateral_gain=0.0, look_ahead_time=0.0)
    torque = reference_torque(0.0, math.radians(1.0), SPEED, 0.0, 0.0, only_heading)
    assert torque == pytest.approx(-0.08 * 2.0)


def test_criticality_limits_and_formula():
    assert criticality(0.0) == pytest.approx(10.0)
    assert criticality(math.inf) == 0.01
    tlc = 1.7
    assert criticality(tlc) == pytest.approx((tlc * 0.1 + 10) / (tlc * 0.1 / 0.01 + 1))  # (21)
    values = criticality(np.linspace(0, 100, 50))
    assert np.all(np.diff(values) < 0)


def test_tlc_torque_by_hand():
    # Straight road, zero heading and yaw rate: the κ ± λ circles reach the lines after
    # θ = arccos(1 − k·margin), k = λ/(1 − λ·w/2) for the outer wheel; TLC = θ/(λ·v).
    d, lam = 0.3, 0.004
    k = lam / (1 - lam * 0.9)
    left = math.acos(1 - k * (1.5 - d - 0.9)) / (lam * SPEED)
    right = math.acos(1 - k * (1.5 + d - 0.9)) / (lam * SPEED)

    def crit(t):
        return (t * 0.1 + 10) / (t * 0.1 / 0.01 + 1)

    expected = -0.3 * (crit(left) - crit(right))  # code = −(Eq. 24)
    torque, info = tlc_torque(d, 0.0, SPEED, 0.0, 0.0, 3.0, 1.8, details=True)
    assert info["tlc_left"] == pytest.approx(left, rel=1e-12)
    assert info["tlc_right"] == pytest.approx(right, rel=1e-12)
    assert torque == pytest.approx(expected, rel=1e-12)
    assert tlc_torque(d, 0.0, SPEED, 0.0, 0.0, 3.0, 1.8) == pytest.approx(expected, rel=1e-12)


def test_signs_left_of_centre_gets_rightward_torque():
    for law in ("REF", "TLC"):
        assert guidance_torque(law, 0.4, 0.0, SPEED, 0.0, 0.0, 3.0) < 0
        assert guidance_torque(law, -0.4, 0.0, SPEED, 0.0, 0.0, 3.0) > 0
        assert guidance_torque(law, 0.0, 0.0, SPEED, 0.0, 0.0, 3.0) == pytest.approx(0, abs=1e-12)
    assert guidance_torque("man", 0.4, 0.0, SPEED, 0.0, 0.0, 3.0) == 0.0
    manual = guidance_torque("MAN", np.ones(3), 0.0, SPEED, 0.0, 0.0, 3.0)
    assert np.array_equal(manual, np.zeros(3))
    with pytest.raises(ValueError, match="condition"):
        guidance_torque("XYZ", 0.0, 0.0, SPEED, 0.0, 0.0, 3.0)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-2.5, 2.5),
    st.floats(-0.5, 0.5),
    st.floats(0.0, 60.0),
    st.floats(-0.05, 0.05),
    st.floats(-0.01, 0.01),
    st.floats(2.0, 6.0),
)
def test_tlc_torque_is_bounded_and_mirror_symmetric(d, heading, speed, kappa, road, lane):
    torque = tlc_torque(d, heading, speed, kappa, road, lane)
    assert abs(torque) <= TLC_PARAMS.max_torque + 1e-12
    mirrored = tlc_torque(-d, -heading, speed, -kappa, -road, lane)
    assert mirrored == pytest.approx(-torque, abs=1e-9)


def test_details_agree_with_fast_path_on_arrays():
    rng = np.random.default_rng(5)
    n = 2000
    args = (
        rng.uniform(-0.7, 0.7, n),
        rng.normal(0, 0.03, n),
        rng.uniform(20, 40, n),
        rng.normal(0, 0.003, n),
        rng.choice([0.0, 0.002, -0.002], n),
        rng.choice([3.0, 5.0], n),
    )
    fast = tlc_torque(*args)
    torque, info = tlc_torque(*args, details=True)
    np.testing.assert_array_equal(fast, torque)
    assert set(info) == {"tlc_left", "tlc_right", "criticality_left", "criticality_right"}
    custom = TlcGuidanceParams(gain=0.6)
    np.testing.assert_allclose(tlc_torque(*args, DEFAULT_VEHICLE_WIDTH, custom), 2 * fast)


def test_nan_state_gives_nan_not_an_exception():
    assert math.isnan(tlc_torque(math.nan, 0.0, SPEED, 0.0, 0.0, 3.0))
    assert math.isnan(reference_torque(0.0, math.nan, SPEED, 0.0, 0.0))


def test_figure3_shape():
    data = figure3_data(points=201)
    assert set(data.columns) >= {"lane_width", "lateral_offset", "law", "torque"}
    ref3 = data[(data.law == "REF") & (data.lane_width == 3.0)]
    ref5 = data[(data.law == "REF") & (data.lane_width == 5.0)]
    # REF is linear in the offset and does not depend on the road width.
    slope = np.polyfit(ref3.lateral_offset, ref3.torque, 1)[0]
    assert slope == pytest.approx(-0.9 * 2.0)
    np.testing.assert_allclose(
        np.interp(ref3.lateral_offset, ref5.lateral_offset, ref5.torque), ref3.torque, atol=1e-12
    )

    def flat_width(lane_width):
        tlc = data[(data.law == "TLC") & (data.lane_width == lane_width)]
        small = tlc[tlc.torque_magnitude < 0.1]
        return small.lateral_offset.max() - small.lateral_offset.min()

    tlc3 = data[(data.law == "TLC") & (data.lane_width == 3.0)]
    # Near zero over much of the lane, steep only near the boundary, flatter on 5 m.
    assert flat_width(5.0) > flat_width(3.0) > 0.1
    assert tlc3.torque_magnitude.max() > 2.0
