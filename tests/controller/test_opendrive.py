"""Roads as OpenDRIVE: export → import round trips, and the exported file read by an
independent OpenDRIVE reader (pyxodr), which computes the reference line and the lane from
the file's own geometry and lane records."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyxodr.road_objects.network import RoadNetwork
from tests_road_shapes import SPIRAL_ROAD

from backend.cli import main as cli_main
from controller.opendrive import export_xodr, import_xodr, road_to_xodr, xodr_to_road_spec
from controller.road import Road, load_road

RESOLUTION = 0.5
"""pyxodr's sampling step [m]; its polyline (resampled to about that step) deviates from a
curve by about step²·|κ|/8: the checks allow twice that."""


@pytest.fixture(scope="module")
def paper() -> Road:
    return load_road("oudshoorn2018")


def _positions_agree(a: Road, b: Road, atol: float) -> None:
    s = np.linspace(0.0, a.length, 20_001)
    ax, ay, ah = a.pose(s)
    bx, by, bh = b.pose(s)
    np.testing.assert_allclose(bx, ax, atol=atol, rtol=0)
    np.testing.assert_allclose(by, ay, atol=atol, rtol=0)
    np.testing.assert_allclose(bh, ah, atol=1e-9, rtol=0)


def test_paper_road_round_trips_to_a_micrometre(paper, tmp_path):
    path = export_xodr(paper, tmp_path / "paper.xodr", lane_width=3.0)
    imported = import_xodr(path)
    back = Road.from_spec(imported.spec)
    assert back.length == pytest.approx(paper.length, abs=1e-9)
    np.testing.assert_array_equal(back.curvatures, paper.curvatures)
    np.testing.assert_array_equal(back.section_codes, paper.section_codes)
    _positions_agree(paper, back, atol=1e-6)
    assert imported.lane_widths == (3.0,)


def test_clothoids_round_trip_as_spirals(tmp_path):
    road = Road.from_spec(SPIRAL_ROAD)
    text = road_to_xodr(road, 5.0)
    assert text.count("<spiral ") == 5 and text.count("<arc ") == 1 and text.count("<line/>") == 3
    back = Road.from_spec(xodr_to_road_spec(text).spec)
    np.testing.assert_allclose(back.curvature_rates, road.curvature_rates, rtol=1e-12, atol=0)
    _positions_agree(road, back, atol=1e-6)


@pytest.mark.parametrize("lane_width", [3.0, 5.0])
def test_pyxodr_reads_the_road_and_its_lane(paper, tmp_path, lane_width):
    path = export_xodr(paper, tmp_path / "paper.xodr", lane_width=lane_width)
    (road,) = RoadNetwork(str(path), resolution=RESOLUTION).get_roads()
    sagitta = 2 * RESOLUTION**2 * np.abs(paper.curvatures).max() / 8 + 1e-9
    reference = road.reference_line
    s, lateral = paper.local_coordinates(reference[:, 0], reference[:, 1])
    assert np.abs(lateral).max() <= sagitta
    assert s.min() == pytest.approx(0.0, abs=1e-6) and s.max() == pytest.approx(paper.length)
    (section,) = road.lane_sections
    assert section.left_lanes == []
    (lane,) = section.right_lanes
    assert lane.type == "driving"
    _, centre = paper.local_coordinates(lane.centre_line[:, 0], lane.centre_line[:, 1])
    assert np.abs(centre).max() <= sagitta  # the lane's centre is steerlab's lane centre
    _, edge = paper.local_coordinates(lane.boundary_line[:, 0], lane.boundary_line[:, 1])
    np.testing.assert_allclose(edge, -lane_width / 2, atol=sagitta + 1e-6)


def test_pyxodr_reads_spirals_like_steerlab(tmp_path):
    road = Road.from_spec(SPIRAL_ROAD)
    path = export_xodr(road, tmp_path / "spirals.xodr")
    (read,) = RoadNetwork(str(path), resolution=RESOLUTION).get_roads()
    reference = read.reference_line
    _, lateral = road.local_coordinates(reference[:, 0], reference[:, 1])
    bound = 2 * RESOLUTION**2 * max(np.abs(road.curvatures).max(), 1 / 200) / 8 + 1e-6
    assert np.abs(lateral).max() <= bound


def _document(geometries: str, extra: str = "") -> str:
    return (
        f'<?xml version="1.0"?>{extra}<OpenDRIVE><header revMajor="1" revMinor="6"/>'
        f'<road id="7" length="100" junction="-1"><planView>{geometries}</planView></road>'
        "</OpenDRIVE>"
    )


def test_import_refuses_what_steerlab_cannot_drive():
    poly = (
        '<geometry s="0" x="0" y="0" hdg="0" length="10">'
        '<poly3 a="0" b="0" c="0" d="0"/></geometry>'
    )
    with pytest.raises(ValueError, match=r"poly3.*not supported"):
        xodr_to_road_spec(_document(poly))
    gap = (
        '<geometry s="0" x="0" y="0" hdg="0" length="10"><line/></geometry>'
        '<geometry s="10" x="10.5" y="0" hdg="0" length="10"><line/></geometry>'
    )
    with pytest.raises(ValueError, match="does not start where the previous one ends"):
        xodr_to_road_spec(_document(gap))
    with pytest.raises(ValueError, match="not <OpenDRIVE>"):
        xodr_to_road_spec("<svg/>")
    with pytest.raises(ValueError, match="not well-formed"):
        xodr_to_road_spec("<OpenDRIVE>")
    bad = '<geometry s="0" x="nan" y="0" hdg="0" length="10"><line/></geometry>'
    with pytest.raises(ValueError, match="x is not finite"):
        xodr_to_road_spec(_document(bad))
    with pytest.raises(ValueError, match="no road with id"):
        xodr_to_road_spec(_document(gap), road_id="3")


def test_import_resolves_no_entities(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("do not read")
    doctype = f'<!DOCTYPE OpenDRIVE [<!ENTITY leak SYSTEM "file://{secret}">]>'
    line = '<geometry s="0" x="0" y="0" hdg="0" length="10"><line/></geometry>'
    text = _document(line, doctype).replace('id="7"', 'id="7" name="&leak;"')
    with pytest.raises(ValueError, match="external entity") as refused:
        xodr_to_road_spec(text, name="safe")
    assert "do not read" not in str(refused.value)


def test_road_commands_export_and_import(tmp_path, capsys):
    xodr = tmp_path / "short.xodr"
    assert cli_main(["road", "export", "test_short", "--xodr", str(xodr), "--lane-width", "5"]) == 0
    out = tmp_path / "short_back.yaml"
    args = ["road", "import", str(xodr), "--name", "short_back", "--out", str(out)]
    assert cli_main(args) == 0
    assert "lane widths in the file: 5 m" in capsys.readouterr().out
    back = load_road("short_back", tmp_path)
    _positions_agree(load_road("test_short"), back, atol=1e-6)
    assert cli_main(args) == 2  # no overwrite without --force
    assert "exists" in capsys.readouterr().err
    assert cli_main([*args, "--force"]) == 0
    assert cli_main(["road", "import", str(tmp_path / "missing.xodr"), "--out", str(out)]) == 2
    assert math.isfinite(back.length)
