"""Roads as geometry: a chain of straights and circular arcs with exact, vectorised queries.

A road is a declarative list of segments (a straight of length L, or an arc of length L
and radius R bending left or right) joined with continuous position and heading, read from
``data/roads/<name>.yaml`` by :func:`load_road` and validated. The lane width is not part of
the road: it is a parameter of the trial (3 m normal, 5 m wide in the paper).

Lane coordinates (science.md): ``s`` [m] along the lane centre and ``lateral_offset`` [m]
from it, positive to the left; curvatures are positive when the road bends left. Every
query takes and returns numpy arrays (plain floats work too) and is exact up to rounding:
``local_coordinates(*position(s, r))`` gives back ``(s, r)`` to about 1e-12 m.

Before the start and after the end of the road, the first and the last segment are
continued (a straight stays straight, an arc stays on its circle), so that a vehicle that
rolls a little beyond the end still has lane coordinates.

The scalar kernels (``centre_pose``, ``curvature_of``) are numba-compiled so that the
simulation's hot loop can call them; the ``Road`` methods are thin vectorised wrappers of
the same functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from controller.kernels import scalar_or_array
from controller.vocabulary import is_road_name

SECTIONS = ("straight", "curve", "winding")
"""Kinds of road section (science.md names): index 0, 1, 2 in :attr:`Road.section_codes`."""

ROAD_DIR = Path(__file__).resolve().parent.parent / "data" / "roads"
"""Where the shipped road definitions live."""


class SegmentSpec(BaseModel):
    """One segment of a road file."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    type: Literal["straight", "arc"]
    length: float = Field(gt=0.0)
    """Length along the lane centre [m]."""
    radius: float | None = Field(default=None, gt=0.0)
    """Radius of the lane centre [m] (arcs only)."""
    direction: Literal["left", "right"] | None = None
    """Which way an arc bends (arcs only)."""
    section: Literal["straight", "curve", "winding"] | None = None
    """Section kind; default "straight" for straights and "curve" for arcs."""

    @model_validator(mode="after")
    def _arc_fields(self) -> SegmentSpec:
        if self.type == "arc" and (self.radius is None or self.direction is None):
            raise ValueError("an arc needs both radius and direction")
        if self.type == "straight" and (self.radius is not None or self.direction is not None):
            raise ValueError("a straight has no radius or direction")
        return self

    @property
    def curvature(self) -> float:
        """Signed curvature [1/m], + left."""
        if self.type == "straight":
            return 0.0
        sign = 1.0 if self.direction == "left" else -1.0
        return sign / float(self.radius)

    @property
    def section_name(self) -> str:
        if self.section is not None:
            return self.section
        return "straight" if self.type == "straight" else "curve"


class RoadSpec(BaseModel):
    """A road file: a name, a description and its segments in driving order."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    start_x: float = 0.0
    """World x of the start of the lane centre [m]."""
    start_y: float = 0.0
    """World y of the start of the lane centre [m]."""
    start_heading: float = 0.0
    """Heading of the lane centre at the start [rad], + counter-clockwise from world x."""
    segments: list[SegmentSpec] = Field(min_length=1)


# --- scalar kernels (numba) -----------------------------------------------------------


@njit(cache=True)
def segment_of(s, starts):
    """Index of the segment that holds ``s`` (clipped to the first and last segment)."""
    n = starts.shape[0] - 1
    index = np.searchsorted(starts, s, side="right") - 1
    if index < 0:
        return 0
    if index > n - 1:
        return n - 1
    return index


@njit(cache=True)
def segment_near(s, hint, starts):
    """:func:`segment_of` that first tries segment ``hint`` (cheap when s moves little)."""
    if 0 <= hint < starts.shape[0] - 1 and starts[hint] <= s < starts[hint + 1]:
        return hint
    return segment_of(s, starts)


@njit(cache=True)
def curvature_of(s, starts, curvatures):
    """Road curvature [1/m] at ``s`` [m]: piecewise constant over segments."""
    return curvatures[segment_of(s, starts)]


@njit(cache=True)
def centre_pose(s, lateral_offset, starts, curvatures, x0, y0, h0):
    """World ``(x, y, heading)`` of the point ``lateral_offset`` [m] left of the centre at ``s``.

    Along a segment that starts at (x0, y0) with heading h0 and has curvature k, the centre
    point at distance u is the chord of length 2·sin(k·u/2)/k at angle h0 + k·u/2 (exact,
    and well conditioned as k → 0, where it becomes the straight line).
    """
    i = segment_of(s, starts)
    u = s - starts[i]
    k = curvatures[i]
    turn = k * u
    heading = h0[i] + turn
    chord = u if turn == 0.0 else 2.0 * math.sin(0.5 * turn) / k
    mid = h0[i] + 0.5 * turn
    x = x0[i] + chord * math.cos(mid) - lateral_offset * math.sin(heading)
    y = y0[i] + chord * math.sin(mid) + lateral_offset * math.cos(heading)
    return x, y, heading


@njit(cache=True)
def _poses(s, lateral_offset, starts, curvatures, x0, y0, h0):
    n = s.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    hs = np.empty(n)
    for j in range(n):
        xs[j], ys[j], hs[j] = centre_pose(s[j], lateral_offset[j], starts, curvatures, x0, y0, h0)
    return xs, ys, hs


@njit(cache=True)
def _project(px, py, i, starts, curvatures, x0, y0, h0):
    """Lane coordinates (u within segment i [m], lateral offset [m]) of a world point."""
    k = curvatures[i]
    ch = math.cos(h0[i])
    sh = math.sin(h0[i])
    dx = px - x0[i]
    dy = py - y0[i]
    if k == 0.0:
        return dx * ch + dy * sh, -dx * sh + dy * ch
    radius = 1.0 / k
    # Centre of the circle and the point relative to it.
    cx = -radius * sh
    cy = radius * ch
    rx = dx - cx
    ry = dy - cy
    rho = math.hypot(rx, ry)
    # The point is c + (1/k − r)·(sin h, −cos h) with h its centre-line heading.
    if k > 0.0:
        heading = math.atan2(ry, rx) + 0.5 * math.pi
        lateral = radius - rho
    else:
        heading = math.atan2(ry, rx) - 0.5 * math.pi
        lateral = rho + radius
    turn = heading - h0[i]
    turn = math.atan2(math.sin(turn), math.cos(turn))
    return turn / k, lateral


@njit(cache=True)
def _local(px, py, starts, curvatures, x0, y0, h0):
    """For each point, the nearest projection among segments it falls beside."""
    n_points = px.shape[0]
    n_seg = starts.shape[0] - 1
    s_out = np.full(n_points, np.nan)
    r_out = np.full(n_points, np.nan)
    for j in range(n_points):
        best = math.inf
        for i in range(n_seg):
            u, r = _project(px[j], py[j], i, starts, curvatures, x0, y0, h0)
            length = starts[i + 1] - starts[i]
            tol = 1e-9 * (1.0 + length)
            inside = (u >= -tol or i == 0) and (u <= length + tol or i == n_seg - 1)
            if curvatures[i] != 0.0 and abs(r) >= abs(1.0 / curvatures[i]):
                inside = False  # beyond the arc's centre: not beside this segment
            if inside and abs(r) < best:
                best = abs(r)
                s_out[j] = starts[i] + u
                r_out[j] = r
    return s_out, r_out


# --- the road -------------------------------------------------------------------------


@dataclass(frozen=True)
class Road:
    """A chain of straights and arcs; build with :meth:`from_spec` or :func:`load_road`."""

    name: str
    starts: np.ndarray = field(repr=False)
    """Arc length at the start of each segment, plus the road length at the end [m]."""
    curvatures: np.ndarray = field(repr=False)
    """Signed curvature of each segment [1/m], + left."""
    start_x: np.ndarray = field(repr=False)
    """World x of each segment's start [m]."""
    start_y: np.ndarray = field(repr=False)
    """World y of each segment's start [m]."""
    start_heading: np.ndarray = field(repr=False)
    """Heading of each segment's start [rad]."""
    section_codes: np.ndarray = field(repr=False)
    """Index into :data:`SECTIONS` of each segment."""
    description: str = ""

    @classmethod
    def from_spec(cls, spec: RoadSpec) -> Road:
        """Chain the segments of a validated road file."""
        n = len(spec.segments)
        starts = np.zeros(n + 1)
        curvatures = np.zeros(n)
        xs, ys, hs = np.zeros(n), np.zeros(n), np.zeros(n)
        codes = np.zeros(n, dtype=np.int64)
        x, y, heading = spec.start_x, spec.start_y, spec.start_heading
        for i, segment in enumerate(spec.segments):
            k = segment.curvature
            starts[i + 1] = starts[i] + segment.length
            curvatures[i] = k
            xs[i], ys[i], hs[i] = x, y, heading
            codes[i] = SECTIONS.index(segment.section_name)
            turn = k * segment.length
            chord = segment.length if turn == 0.0 else 2.0 * math.sin(0.5 * turn) / k
            x += chord * math.cos(heading + 0.5 * turn)
            y += chord * math.sin(heading + 0.5 * turn)
            heading += turn
        for array in (starts, curvatures, xs, ys, hs, codes):
            array.setflags(write=False)
        return cls(spec.name, starts, curvatures, xs, ys, hs, codes, spec.description)

    @property
    def length(self) -> float:
        """Length of the lane centre [m]."""
        return float(self.starts[-1])

    @property
    def n_segments(self) -> int:
        return int(self.curvatures.shape[0])

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """``(starts, curvatures, start_x, start_y, start_heading)`` for the numba kernels."""
        return self.starts, self.curvatures, self.start_x, self.start_y, self.start_heading

    def segment_index(self, s):
        """Index of the segment at ``s`` [m] (int or int array; clipped at the ends)."""
        s_arr = np.asarray(s, dtype=float)
        index = np.clip(
            np.searchsorted(self.starts, s_arr, side="right") - 1, 0, self.n_segments - 1
        )
        return int(index) if index.ndim == 0 else index

    def curvature_at(self, s):
        """Road curvature [1/m] at ``s`` [m], + left."""
        return scalar_or_array(self.curvatures[self.segment_index(s)])

    def section_at(self, s):
        """Section kind ("straight", "curve", "winding") at ``s``: str or object array."""
        codes = self.section_codes[self.segment_index(s)]
        names = np.asarray(SECTIONS, dtype=object)[codes]
        return str(names) if np.ndim(names) == 0 else names

    def pose(self, s, lateral_offset=0.0):
        """World ``(x, y, heading)`` [m, m, rad] of the point at lane coordinates (s, r)."""
        s_arr, r_arr = np.broadcast_arrays(
            np.asarray(s, dtype=float), np.asarray(lateral_offset, dtype=float)
        )
        shape = s_arr.shape
        x, y, h = _poses(
            np.ascontiguousarray(s_arr.ravel()),
            np.ascontiguousarray(r_arr.ravel()),
            *self.kernel_arrays,
        )
        return tuple(scalar_or_array(a.reshape(shape)) for a in (x, y, h))

    def position(self, s, lateral_offset=0.0):
        """World ``(x, y)`` [m] of the point at lane coordinates (s, lateral_offset)."""
        x, y, _ = self.pose(s, lateral_offset)
        return x, y

    def heading_at(self, s):
        """Heading of the lane centre [rad] at ``s``, + counter-clockwise from world x."""
        return self.pose(s, 0.0)[2]

    def local_coordinates(self, x, y):
        """Lane coordinates ``(s, lateral_offset)`` [m] of world points (inverse of position).

        The nearest segment beside which the point lies wins, so the result is continuous
        across segment joins (where the tangents of neighbours coincide). Points farther
        from the lane centre than a curve's radius are outside the road's use and give nan.
        """
        x_arr, y_arr = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x_arr.shape
        s, r = _local(
            np.ascontiguousarray(x_arr.ravel()),
            np.ascontiguousarray(y_arr.ravel()),
            *self.kernel_arrays,
        )
        return scalar_or_array(s.reshape(shape)), scalar_or_array(r.reshape(shape))

    def centreline(self, step: float = 1.0):
        """Samples ``(s, x, y, heading)`` of the lane centre every ``step`` m, ends included."""
        if not step > 0.0:
            raise ValueError(f"step must be > 0 m, got {step}")
        s = np.unique(np.concatenate([np.arange(0.0, self.length, step), self.starts]))
        x, y, h = self.pose(s, 0.0)
        return s, x, y, h

    def section_lengths(self) -> dict[str, float]:
        """Total length [m] of each section kind."""
        lengths = np.diff(self.starts)
        return {
            name: float(lengths[self.section_codes == i].sum()) for i, name in enumerate(SECTIONS)
        }


def road_names(directory: str | Path | None = None) -> list[str]:
    """The roads of ``directory`` (default: the shipped roads), sorted."""
    folder = Path(directory) if directory is not None else ROAD_DIR
    return sorted(p.stem for p in folder.glob("*.yaml") if is_road_name(p.stem))


def load_road(name: str = "oudshoorn2018", directory: str | Path | None = None) -> Road:
    """Load and validate the road ``<directory>/<name>.yaml`` (default: ``data/roads/``).

    ``name`` must be a road name (:func:`is_road_name`), never a path. Errors name neither
    the offending input nor the file's content (they end up in trial statuses and logs).
    """
    import yaml

    if not is_road_name(name):
        raise ValueError("a road is named by letters a-z, digits, '_' and '-' (not a path)")
    folder = Path(directory) if directory is not None else ROAD_DIR
    path = folder / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"no such road; the roads here are {road_names(folder)}")
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
        spec = RoadSpec.model_validate(raw)
    except yaml.YAMLError as exc:
        raise ValueError(f"road file {name}.yaml is invalid YAML") from exc
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(part) for part in error['loc'])}: {error['msg']}"
            for error in exc.errors(include_input=False, include_url=False)
        )
        raise ValueError(f"road file {name}.yaml is invalid: {problems}") from exc
    return Road.from_spec(spec)
