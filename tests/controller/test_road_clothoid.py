"""Clothoid segments: positions against scipy (Fresnel integrals, adaptive quadrature), exact
round trips of the lane coordinates, linear curvature, and the simulation on such a road."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.integrate import quad
from scipy.special import fresnel
from tests_road_shapes import SPIRAL_ROAD

from controller.road import Road, RoadSpec, SegmentSpec


@pytest.fixture(scope="module")
def road() -> Road:
    return Road.from_spec(SPIRAL_ROAD)


def test_clothoid_from_zero_curvature_matches_fresnel_integrals():
    """A clothoid κ = c·s from the origin: x = √(π/c)·C(s√(c/π)), y = √(π/c)·S(s√(c/π))."""
    rate = 1.0 / (200.0 * 60.0)
    road = Road.from_spec(
        RoadSpec(
            name="one",
            segments=[{"type": "clothoid", "length": 60.0, "curvature_start": 0.0,
                       "curvature_end": 1 / 200}],
        )
    )  # fmt: skip
    s = np.linspace(0.0, 60.0, 241)
    S, C = fresnel(s * math.sqrt(rate / math.pi))
    scale = math.sqrt(math.pi / rate)
    x, y = road.position(s)
    np.testing.assert_allclose(x, scale * C, atol=1e-10, rtol=0)
    np.testing.assert_allclose(y, scale * S, atol=1e-10, rtol=0)
    np.testing.assert_allclose(road.heading_at(s), 0.5 * rate * s**2, atol=1e-14, rtol=0)


def test_positions_match_adaptive_quadrature(road):
    """Every segment's end and interior against scipy.integrate.quad of (cos h, sin h)."""
    s = np.linspace(-10.0, road.length + 10.0, 157)

    def heading(t: float) -> float:
        i = road.segment_index(t)
        u = t - road.starts[i]
        return (
            road.start_heading[i] + road.curvatures[i] * u + 0.5 * road.curvature_rates[i] * u * u
        )

    x0, y0 = 12.0, -3.0
    for value, px, py in zip(s, *road.position(s), strict=True):
        points = [p for p in road.starts if min(0.0, value) < p < max(0.0, value)]
        ix = quad(lambda t: math.cos(heading(t)), 0.0, value, points=points or None,
                  epsabs=1e-12, epsrel=1e-13, limit=200)[0]  # fmt: skip
        iy = quad(lambda t: math.sin(heading(t)), 0.0, value, points=points or None,
                  epsabs=1e-12, epsrel=1e-13, limit=200)[0]  # fmt: skip
        assert px == pytest.approx(x0 + ix, abs=1e-9)
        assert py == pytest.approx(y0 + iy, abs=1e-9)


def test_heading_and_position_continuous_at_joins(road):
    for join in road.starts[1:-1]:
        before = road.pose(join - 1e-9)
        after = road.pose(join + 1e-9)
        assert after[0] == pytest.approx(before[0], abs=1e-7)
        assert after[1] == pytest.approx(before[1], abs=1e-7)
        assert after[2] == pytest.approx(before[2], abs=1e-9)


def test_curvature_is_linear_on_clothoids(road):
    start = road.starts[1]
    assert road.curvature_at(start + 30.0) == pytest.approx(0.5 / 200, rel=1e-12)
    assert road.curvature_at(road.starts[2] - 1e-9) == pytest.approx(1 / 200, rel=1e-6)
    middle = road.starts[6] + 40.0  # the S-curve clothoid, -1/300 .. +1/300
    assert road.curvature_at(middle) == pytest.approx(0.0, abs=1e-15)
    # the kernels' curvature agrees with the road's
    from controller.road import curvature_of

    s = np.linspace(0.0, road.length, 999)
    direct = [curvature_of(v, road.starts, road.curvature_table) for v in s]
    np.testing.assert_allclose(direct, road.curvature_at(s), atol=1e-15, rtol=0)


def test_lane_coordinates_round_trip_on_clothoids(road):
    rng = np.random.default_rng(7)
    s = rng.uniform(0.0, road.length, 4000)
    r = rng.uniform(-3.0, 3.0, s.size)
    back_s, back_r = road.local_coordinates(*road.position(s, r))
    np.testing.assert_allclose(back_s, s, atol=1e-8, rtol=0)
    np.testing.assert_allclose(back_r, r, atol=1e-8)


def test_clothoid_fields_are_checked():
    with pytest.raises(ValidationError, match="curvature_start and curvature_end"):
        SegmentSpec(type="clothoid", length=10.0, curvature_start=0.0)
    with pytest.raises(ValidationError, match="no radius"):
        SegmentSpec(type="clothoid", length=10.0, curvature_start=0.0, curvature_end=0.01,
                    radius=100.0)  # fmt: skip
    with pytest.raises(ValidationError):
        SegmentSpec(type="straight", length=10.0, curvature_end=0.01)
    with pytest.raises(ValidationError):
        SegmentSpec(type="clothoid", length=10.0, curvature_start=math.inf, curvature_end=0.0)


def test_simulation_drives_a_road_with_clothoids(road):
    """The vectorised simulation reads the clothoids' linear curvature and stays on the road."""
    from controller.drive import DriveSpec
    from controller.simulation import TrialSpec, simulate_batch

    drive = DriveSpec(law="tlc", lane_width=3.0, kind="test", seed=1, road="spirals")
    spec = TrialSpec("P01", drive, condition="TLC")
    (frame,) = simulate_batch([spec], road, duration=30.0)
    np.testing.assert_allclose(
        frame["road_curvature"], road.curvature_at(frame["s"]), atol=1e-12, rtol=0
    )
    on_clothoid = road.curvature_rates[frame["segment"].to_numpy()] != 0.0
    assert on_clothoid.sum() > 100  # it drove through the spirals
    s_back, lateral_back = road.local_coordinates(frame["x"].to_numpy(), frame["y"].to_numpy())
    np.testing.assert_allclose(s_back, frame["s"], atol=1e-7, rtol=0)
    np.testing.assert_allclose(lateral_back, frame["lateral_offset"], atol=1e-7)
    assert frame["lateral_offset"].abs().max() < 1.5
