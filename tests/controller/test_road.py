"""Road geometry: the paper's layout, exact round trips, and agreement with brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import cumulative_trapezoid

from controller.road import ROAD_DIR, Road, RoadSpec, load_road, road_names


@pytest.fixture(scope="module")
def road() -> Road:
    return load_road("oudshoorn2018")


def test_paper_road_layout(road):
    lengths = np.diff(road.starts)
    radii = 1.0 / np.abs(road.curvatures[road.curvatures != 0.0])
    assert road.length == pytest.approx(10_800.0, abs=1e-9)
    np.testing.assert_allclose(radii, 500.0)
    arcs = lengths[road.curvatures != 0.0]
    np.testing.assert_allclose(arcs, 218.0)
    sections = road.section_lengths()
    assert sections["curve"] == pytest.approx(8 * 218.0)
    assert sections["winding"] == pytest.approx(16 * 218.0)
    straights = set(lengths[road.curvatures == 0.0].round(6))
    assert {150.0, 220.0} <= straights
    assert max(straights) > 2000.0  # the long straight
    # winding sections are four alternating curves in a row
    codes = road.section_codes
    for i in np.flatnonzero(codes == 2)[::4]:
        signs = np.sign(road.curvatures[i : i + 4])
        assert list(codes[i : i + 4]) == [2, 2, 2, 2]
        assert signs[0] == -signs[1] == signs[2] == -signs[3]
    # the road keeps its overall direction
    assert road.heading_at(road.length) == pytest.approx(0.0, abs=1e-12)


def test_positions_match_brute_force_integration(road):
    """x, y of the centre line = ∫(cos h, sin h) ds with h = ∫κ ds (fine quadrature)."""
    s = np.union1d(np.linspace(0.0, road.length, 1_080_001), road.starts)
    midpoints = 0.5 * (s[1:] + s[:-1])
    heading = np.concatenate([[0.0], np.cumsum(road.curvature_at(midpoints) * np.diff(s))])
    x = cumulative_trapezoid(np.cos(heading), s, initial=0.0)
    y = cumulative_trapezoid(np.sin(heading), s, initial=0.0)
    pick = slice(None, None, 997)
    px, py = road.position(s[pick])
    np.testing.assert_allclose(px, x[pick], atol=1e-6)
    np.testing.assert_allclose(py, y[pick], atol=1e-6)
    np.testing.assert_allclose(road.heading_at(s[pick]), heading[pick], atol=1e-9)


def test_round_trip_exact_vectorised(road):
    rng = np.random.default_rng(3)
    s = rng.uniform(-20.0, road.length + 20.0, 50_000)
    r = rng.uniform(-3.0, 3.0, s.size)
    back_s, back_r = road.local_coordinates(*road.position(s, r))
    np.testing.assert_allclose(back_s, s, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back_r, r, rtol=0, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(s=st.floats(0.0, 10_800.0), r=st.floats(-4.0, 4.0))
def test_round_trip_exact_scalar(road, s, r):
    x, y = road.position(s, r)
    back_s, back_r = road.local_coordinates(x, y)
    assert abs(back_s - s) < 1e-9
    assert abs(back_r - r) < 1e-9


def test_continuity_across_joins(road):
    """Points straddling every join map continuously to lane coordinates."""
    for join in road.starts[1:-1]:
        s = join + np.linspace(-1e-3, 1e-3, 21)
        for r in (-2.0, 0.0, 2.0):
            x, y = road.position(s, r)
            back_s, back_r = road.local_coordinates(x, y)
            np.testing.assert_allclose(back_s, s, atol=1e-9)
            np.testing.assert_allclose(back_r, r, atol=1e-9)
            assert np.all(np.diff(back_s) > 0)
        # heading is continuous at the join
        assert road.heading_at(join - 1e-9) == pytest.approx(road.heading_at(join), abs=1e-9)


def test_lateral_offset_is_distance_to_centre_line(road):
    """|r| equals the distance to the nearest centre-line sample (independent check)."""
    rng = np.random.default_rng(5)
    s = rng.uniform(100.0, 5000.0, 50)
    r = rng.uniform(-2.5, 2.5, 50)
    x, y = road.position(s, r)
    for si, xi, yi, ri in zip(s, x, y, r, strict=True):
        xc, yc = road.position(si + np.linspace(-10.0, 10.0, 20_001), 0.0)  # every mm
        distance = np.min(np.hypot(xc - xi, yc - yi))
        assert distance == pytest.approx(abs(ri), abs=1e-5)
    s_dense, _, _, _ = road.centreline(step=1.0)
    assert s_dense[0] == 0.0 and s_dense[-1] == pytest.approx(road.length)
    assert set(road.starts) <= set(s_dense)


def test_queries_at_s(road):
    assert road.section_at(0.0) == "straight"
    assert road.section_at(600.0) == "curve"
    assert road.curvature_at(600.0) == pytest.approx(1 / 500)
    assert road.curvature_at(500.0 + 218.0 + 150.0 + 1.0) == pytest.approx(-1 / 500)
    assert road.section_at(500.0 + 218.0 + 150.0 + 218.0 + 220.0 + 1.0) == "winding"
    assert road.segment_index(-5.0) == 0
    assert road.segment_index(road.length + 5.0) == road.n_segments - 1
    np.testing.assert_array_equal(road.segment_index([0.0, 500.0, 717.9]), [0, 1, 1])
    # left curve: the heading grows at rate κ
    assert road.heading_at(600.0) - road.heading_at(500.0) == pytest.approx(100.0 / 500.0)


def test_beyond_the_ends_continues_the_end_segments(road):
    x, y = road.position(-10.0, 0.0)
    assert (x, y) == pytest.approx((-10.0, 0.0))
    x_end, y_end = road.position(road.length, 0.0)
    x_more, y_more = road.position(road.length + 10.0, 0.0)
    assert math.hypot(x_more - x_end, y_more - y_end) == pytest.approx(10.0)


def test_short_test_road():
    short = load_road("test_short")
    assert short.length == pytest.approx(1286.0)
    assert set(short.section_lengths()) == {"straight", "curve", "winding"}


def test_arc_without_radius_rejected():
    with pytest.raises(ValueError, match="radius"):
        RoadSpec.model_validate(
            {"name": "bad", "segments": [{"type": "arc", "length": 10.0, "direction": "left"}]}
        )


def test_straight_with_radius_rejected():
    with pytest.raises(ValueError, match="straight"):
        RoadSpec.model_validate(
            {"name": "bad", "segments": [{"type": "straight", "length": 10.0, "radius": 5.0}]}
        )


def test_unknown_road_rejected():
    with pytest.raises(ValueError, match="no such road") as error:
        load_road("no_such_road")
    assert "no_such_road" not in str(error.value)


@pytest.mark.parametrize(
    "name", ["../../etc/secret", "/etc/secret.yaml", "secret.yaml", "Road", "a b", "", "x" * 65]
)
def test_a_road_is_named_never_a_path_and_the_error_does_not_echo_it(name):
    with pytest.raises(ValueError, match="named by") as error:
        load_road(name)
    assert name not in str(error.value) or not name


def test_roads_from_a_configured_directory_and_invalid_files_without_their_content(tmp_path):
    (tmp_path / "lab_loop.yaml").write_text((ROAD_DIR / "test_short.yaml").read_text())
    assert load_road("lab_loop", tmp_path).length == load_road("test_short").length
    (tmp_path / "bad.yaml").write_text(
        "name: bad\nsegments:\n  - {type: straight, length: -3, password: hunter2}\n"
    )
    with pytest.raises(ValueError, match="invalid") as error:
        load_road("bad", tmp_path)
    assert "hunter2" not in str(error.value) and "-3" not in str(error.value)
    assert road_names(tmp_path) == ["bad", "lab_loop"]


def test_centreline_step_must_be_positive(road):
    with pytest.raises(ValueError, match="step"):
        road.centreline(step=0.0)
