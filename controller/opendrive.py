"""Roads as ASAM OpenDRIVE (``.xodr``): export a steerlab road, import lines, arcs and spirals.

Export (:func:`road_to_xodr`) writes one OpenDRIVE road whose reference line is the lane
centre: each segment becomes one ``<geometry>`` of the plan view (``<line/>``,
``<arc curvature>``, ``<spiral curvStart curvEnd>``) with its start ``s, x, y, hdg`` and
``length`` written with every digit (``repr``), so the geometry is exact. The lane is one
right-hand driving lane (id −1) of the given width; a ``<laneOffset>`` of half the width
moves the centre lane (id 0) to the lane's left edge, so that the lane's centre stays on the
reference line. Each geometry carries a ``<userData code="steerlab:section">`` with its
section kind (straight, curve, winding), which other tools ignore.

Import (:func:`xodr_to_road_spec`) reads the plan view of one road (the first, or the one
with the given id) into a :class:`controller.road.RoadSpec`: ``<line>`` → straight,
``<arc>`` → arc, ``<spiral>`` → clothoid. Other geometries (``poly3``, ``paramPoly3``) are
refused with a clear error. The geometries must join: each must start where the previous
ended (within ``tolerance`` metres and ``tolerance`` radians) — steerlab's roads are one
continuous chain. The reference line becomes steerlab's lane centre; the width of the
road's driving lanes at s = 0 is reported beside the spec (in steerlab the lane width is a
trial parameter, not part of the road).

References
----------
ASAM OpenDRIVE 1.6 / 1.8, sections "Geometry" (line, spiral, arc) and "Lanes" (lane offset,
lane width). XML is parsed with lxml without entity resolution or network access.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.road import SECTIONS, Road, RoadSpec, SegmentSpec

OPENDRIVE_REVISION = (1, 6)
"""The OpenDRIVE revision written (revMajor, revMinor): lines, arcs and spirals as in 1.4+."""
SECTION_CODE = "steerlab:section"
"""``<userData code>`` of a geometry's section kind."""
DEFAULT_TOLERANCE = 1e-6
"""Largest gap [m] and heading jump [rad] accepted between consecutive geometries."""
MAX_FILE_BYTES = 64 * 1024 * 1024
"""Largest ``.xodr`` file read [bytes]."""


def _number(value: float) -> str:
    """Every digit of a float (round-trips exactly)."""
    return repr(float(value))


def road_to_xodr(road: Road, lane_width: float = 3.0, *, date: str = "") -> str:
    """The OpenDRIVE text of ``road`` with one driving lane of ``lane_width`` [m]."""
    from lxml import etree

    if not (math.isfinite(lane_width) and lane_width > 0.0):
        raise ValueError(f"lane width must be > 0 m, got {lane_width}")
    root = etree.Element("OpenDRIVE")
    xs, ys, _ = road.pose(road.starts, 0.0)
    etree.SubElement(
        root,
        "header",
        revMajor=str(OPENDRIVE_REVISION[0]),
        revMinor=str(OPENDRIVE_REVISION[1]),
        name=road.name,
        version="1",
        date=date,
        north=_number(np.max(ys)),
        south=_number(np.min(ys)),
        east=_number(np.max(xs)),
        west=_number(np.min(xs)),
        vendor="steerlab",
    )
    element = etree.SubElement(
        root, "road", name=road.name, length=_number(road.length), id="1", junction="-1"
    )
    etree.SubElement(element, "link")
    plan = etree.SubElement(element, "planView")
    for i in range(road.n_segments):
        length = road.starts[i + 1] - road.starts[i]
        geometry = etree.SubElement(
            plan,
            "geometry",
            s=_number(road.starts[i]),
            x=_number(road.start_x[i]),
            y=_number(road.start_y[i]),
            hdg=_number(road.start_heading[i]),
            length=_number(length),
        )
        curvature, rate = float(road.curvatures[i]), float(road.curvature_rates[i])
        if rate != 0.0:
            etree.SubElement(
                geometry,
                "spiral",
                curvStart=_number(curvature),
                curvEnd=_number(curvature + rate * length),
            )
        elif curvature != 0.0:
            etree.SubElement(geometry, "arc", curvature=_number(curvature))
        else:
            etree.SubElement(geometry, "line")
        etree.SubElement(
            geometry, "userData", code=SECTION_CODE, value=SECTIONS[road.section_codes[i]]
        )
    lanes = etree.SubElement(element, "lanes")
    etree.SubElement(
        lanes, "laneOffset", s="0.0", a=_number(lane_width / 2), b="0.0", c="0.0", d="0.0"
    )
    section = etree.SubElement(lanes, "laneSection", s="0.0")
    centre = etree.SubElement(
        etree.SubElement(section, "center"), "lane", id="0", type="none", level="false"
    )
    _road_mark(centre)
    lane = etree.SubElement(
        etree.SubElement(section, "right"), "lane", id="-1", type="driving", level="false"
    )
    etree.SubElement(lane, "link")
    etree.SubElement(lane, "width", sOffset="0.0", a=_number(lane_width), b="0.0", c="0.0", d="0.0")
    _road_mark(lane)
    return etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="UTF-8").decode()


def _road_mark(lane) -> None:
    from lxml import etree

    etree.SubElement(
        lane, "roadMark", sOffset="0.0", type="solid", weight="standard", color="standard",
        width="0.15", laneChange="none",
    )  # fmt: skip


def export_xodr(road: Road, path: str | os.PathLike, lane_width: float = 3.0) -> Path:
    """Write ``road`` as an OpenDRIVE file (see :func:`road_to_xodr`)."""
    import datetime

    target = Path(path)
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    target.write_text(road_to_xodr(road, lane_width, date=stamp), encoding="utf-8")
    return target


@dataclass(frozen=True)
class ImportedRoad:
    """A road read from OpenDRIVE: steerlab's spec and what else the file said."""

    spec: RoadSpec
    lane_widths: tuple[float, ...]
    """Widths [m] of the road's driving lanes at s = 0 (right lanes first, then left)."""
    road_id: str
    """The OpenDRIVE road's id."""


def _float(element, name: str) -> float:
    text = element.get(name)
    if text is None:
        raise ValueError(
            f"<{element.tag}> (line {element.sourceline}) lacks the attribute {name!r}"
        )
    try:
        value = float(text)
    except ValueError:
        raise ValueError(
            f"<{element.tag}> (line {element.sourceline}): {name} is not a number"
        ) from None
    if not math.isfinite(value):
        raise ValueError(f"<{element.tag}> (line {element.sourceline}): {name} is not finite")
    return value


def _parse(text: bytes):
    from lxml import etree

    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, huge_tree=False, remove_comments=True
    )
    try:
        return etree.fromstring(text, parser)
    except etree.XMLSyntaxError as error:
        raise ValueError(f"not well-formed XML: {error}") from None


def xodr_to_road_spec(
    text: bytes | str,
    *,
    name: str | None = None,
    road_id: str | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> ImportedRoad:
    """Read one road of an OpenDRIVE document into a :class:`RoadSpec` (module docstring)."""
    data = text.encode() if isinstance(text, str) else text
    if len(data) > MAX_FILE_BYTES:
        raise ValueError(f"the file is larger than {MAX_FILE_BYTES} bytes")
    root = _parse(data)
    if root.tag != "OpenDRIVE":
        raise ValueError(f"the root element is <{root.tag}>, not <OpenDRIVE>")
    roads = root.findall("road")
    if not roads:
        raise ValueError("the file has no <road>")
    if road_id is None:
        element = roads[0]
    else:
        matches = [r for r in roads if r.get("id") == road_id]
        if not matches:
            raise ValueError(f"no road with id {road_id!r}; ids: {[r.get('id') for r in roads]}")
        element = matches[0]
    geometries = element.findall("planView/geometry")
    if not geometries:
        raise ValueError("the road has no <planView> geometries")
    geometries.sort(key=lambda g: _float(g, "s"))
    segments = []
    first = geometries[0]
    x, y, heading = _float(first, "x"), _float(first, "y"), _float(first, "hdg")
    start = (x, y, heading)
    expected_s = _float(first, "s")
    for geometry in geometries:
        s = _float(geometry, "s")
        length = _float(geometry, "length")
        gx, gy, ghdg = _float(geometry, "x"), _float(geometry, "y"), _float(geometry, "hdg")
        gap = math.hypot(gx - x, gy - y)
        turn = math.remainder(ghdg - heading, 2.0 * math.pi)
        if gap > tolerance or abs(turn) > tolerance or abs(s - expected_s) > tolerance:
            raise ValueError(
                f"the geometry at s = {s:g} m (line {geometry.sourceline}) does not start where "
                f"the previous one ends (gap {gap:.3g} m, heading {turn:.3g} rad, "
                f"s {s - expected_s:.3g} m); steerlab roads are one continuous chain"
            )
        if length <= 0.0:
            if length == 0.0:
                continue  # zero-length geometries appear in exported networks: nothing to drive
            raise ValueError(f"the geometry at s = {s:g} m has a negative length")
        segment = _segment(geometry, length)
        segments.append(segment)
        spec = RoadSpec(
            name="piece", start_x=gx, start_y=gy, start_heading=ghdg, segments=[segment]
        )
        piece = Road.from_spec(spec)
        x, y, heading = piece.pose(length, 0.0)
        expected_s = s + length
    road_name = name or element.get("name") or f"road{element.get('id', '')}"
    spec = RoadSpec(
        name=road_name,
        description=f"imported from OpenDRIVE road id {element.get('id')!r}",
        start_x=start[0],
        start_y=start[1],
        start_heading=start[2],
        segments=segments,
    )
    return ImportedRoad(spec, _lane_widths(element), str(element.get("id")))


def _segment(geometry, length: float) -> SegmentSpec:
    kinds = [
        child for child in geometry if child.tag in ("line", "arc", "spiral", "poly3", "paramPoly3")
    ]
    if len(kinds) != 1:
        raise ValueError(f"the geometry at line {geometry.sourceline} has no single shape element")
    shape = kinds[0]
    section = None
    for user in geometry.findall("userData"):
        if user.get("code") == SECTION_CODE and user.get("value") in SECTIONS:
            section = user.get("value")
    if shape.tag == "line":
        return _segment_of_constant(0.0, length, section)
    if shape.tag == "arc":
        return _segment_of_constant(_float(shape, "curvature"), length, section)
    if shape.tag == "spiral":
        start, end = _float(shape, "curvStart"), _float(shape, "curvEnd")
        if start == end:
            return _segment_of_constant(start, length, section)
        return SegmentSpec(
            type="clothoid",
            length=length,
            curvature_start=start,
            curvature_end=end,
            section=section,
        )
    raise ValueError(
        f"<{shape.tag}> at line {shape.sourceline} is not supported: steerlab roads are made of "
        "lines, arcs and spirals"
    )


def _segment_of_constant(curvature: float, length: float, section: str | None) -> SegmentSpec:
    if curvature == 0.0:
        return SegmentSpec(type="straight", length=length, section=section)
    return SegmentSpec(
        type="arc",
        length=length,
        radius=1.0 / abs(curvature),
        direction="left" if curvature > 0.0 else "right",
        section=section,
    )


def _lane_widths(road) -> tuple[float, ...]:
    section = road.find("lanes/laneSection")
    if section is None:
        return ()
    widths = []
    for side in ("right", "left"):
        for lane in section.findall(f"{side}/lane"):
            width = lane.find("width")
            if lane.get("type") == "driving" and width is not None:
                widths.append(_float(width, "a"))
    return tuple(widths)


def import_xodr(
    path: str | os.PathLike, *, name: str | None = None, road_id: str | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> ImportedRoad:  # fmt: skip
    """Read an OpenDRIVE file (see :func:`xodr_to_road_spec`)."""
    source = Path(path)
    if source.stat().st_size > MAX_FILE_BYTES:
        raise ValueError(f"{source.name} is larger than {MAX_FILE_BYTES} bytes")
    return xodr_to_road_spec(source.read_bytes(), name=name, road_id=road_id, tolerance=tolerance)


def road_spec_yaml(spec: RoadSpec) -> str:
    """A road file (``data/roads/<name>.yaml``) of ``spec``, every digit kept."""
    import yaml

    segments = []
    for segment in spec.segments:
        row = {"type": segment.type, "length": segment.length}
        if segment.type == "arc":
            row.update(radius=segment.radius, direction=segment.direction)
        elif segment.type == "clothoid":
            row.update(curvature_start=segment.curvature_start, curvature_end=segment.curvature_end)
        if segment.section is not None:
            row["section"] = segment.section
        segments.append(row)
    data = {
        "name": spec.name,
        "description": spec.description,
        "start_x": spec.start_x,
        "start_y": spec.start_y,
        "start_heading": spec.start_heading,
        "segments": segments,
    }
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
