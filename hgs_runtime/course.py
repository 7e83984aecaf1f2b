"""Course (target trajectory) of the haptic guidance system.

The *reference line* is the centreline of the ego lane: the target trajectory of the
guidance law (thesis sec. 2.3.2, 4.3.1.3).  A :class:`Course` is built either from a
list of geometric segments (straight, arc, clothoid) or from a polyline exported by a
driving simulator (CSV with ``x_m,y_m`` columns).  Everything inside is SI and follows
:mod:`hgs_runtime.conventions` (x forward, y left, heading CCW positive, curvature
positive for a left bend, lateral offset positive to the LEFT of the reference line).

Real-time use
-------------
``Course.project(x, y, hint)`` is called every control step (120 Hz).  With ``hint``
(the station returned by the previous call) it walks a few pieces from the piece that
contains the hint, so a call is O(1) and pure Python (a few microseconds).  Without a
hint it searches the whole course (first call, or a hint that lies far away).
Running off either end, or far away from the course, is reported in
:attr:`Projection.status`, never raised.

* ``station`` is the arc length along the reference line.  Before the start and past
  the end the point is projected onto the straight extension of the end tangent;
  ``station`` is then negative, or larger than ``length``, and ``offset`` is the
  signed distance from that extension (still left positive).  ``curvature`` is 0
  there (the extension is straight) and ``heading`` is the end tangent heading.
* ``status`` is ``FAR`` when ``|offset| > max_offset`` (default 50 m); ``FAR`` takes
  precedence over ``BEFORE_START``/``PAST_END``.
* Headings returned by ``pose_at``/``project`` are wrapped to (-pi, pi];
  ``sample()`` returns a continuous (unwrapped) heading for plots.

Geometry
--------
* straight: constant heading.
* arc: constant curvature, evaluated exactly.
* clothoid: curvature varies linearly from the end curvature of the previous segment
  (0 at the course start) to the clothoid's own end curvature.  Heading is exact
  (quadratic in s); the position is integrated at build time (5-point Gauss-Legendre on
  steps of at most 0.5 m) and evaluated between table nodes with a 3-point
  Gauss-Legendre rule from the nearest node, so it agrees with a fine numerical
  integration to well below 1 um.
* Arcs and clothoids are split internally into pieces that turn at most 45 degrees;
  this is invisible from outside (stations, ``sections()``).
* polyline: station is the cumulative chord length.  Vertex headings come from the
  central difference ``P[i+1] - P[i-1]`` (exact on a uniformly sampled circle); the
  end vertices use the circle property ``h0 = 2*chord_heading - h1``.  Curvature is
  the heading difference over a window of ``curvature_window`` metres (default 5 m)
  centred on each vertex.  Between vertices the position is the chord, the normal is
  the linear interpolation of the vertex normals and the curvature is interpolated
  linearly; projecting along that interpolated normal makes ``station`` and
  ``offset`` continuous across vertices (no gaps or jumps at kinks), and
  ``pose_at(station)`` plus ``offset`` times the normal gives back the point.

Sections, parts and lanes
-------------------------
``sections()`` lists ``Section(kind, start_s, end_s, curvature)``: ``"straight"``,
``"curve"`` (arc) or ``"transition"`` (clothoid); consecutive straights, and
consecutive arcs of equal curvature, are merged.  For a polyline, vertices with a
radius above ``straight_min_radius`` are straight, the others curve (split by sign);
at the ends of a curve run, the stretch whose |curvature| is below 90 % of the run's
median is a transition; runs shorter than ``min_section`` join their neighbour.
``parts`` (optional, from the file) name stretches such as study III's part 1..6.
``boundary_offsets()`` gives the offsets of the ego-lane markings, the outer lane
markings and the shoulder edges; ``lane_at(offset)`` / ``lane_center_offset(lane)``
convert between offsets and 1-based lane numbers (counted from the left edge).

Course file (YAML)
------------------
Lengths are metres, angles degrees (``heading_deg``, ``angle_deg``: the only place
where degrees are accepted), speed km/h.  Unknown keys are errors, duplicate keys
too.  ::

    name: chapter4               # optional, default: file stem
    description: >-              # optional free text; state the assumptions here
      ...
    lane_width_m: 3.6            # required, > 0
    lanes: 2                     # optional int >= 1, default 1
    ego_lane: 1                  # optional, 1-based from the LEFT road edge, default 1
    shoulder_left_m: 0.0         # optional paved shoulder outside the left lane edge
    shoulder_right_m: 0.0        # optional, same on the right
    speed_kmh: 60                # optional nominal speed (simulator defaults)
    max_offset_m: 50             # optional, |offset| above this -> status FAR
    start: {x_m: 0, y_m: 0, heading_deg: 0}   # optional, each key defaults to 0
    segments:                    # the reference line (ego-lane centreline)
      - {type: straight, length_m: 1000}
      - {type: clothoid, length_m: 50, radius_end_m: 200, turn: left}
      - {type: arc, length_m: 314, radius_m: 200, turn: left}    # or angle_deg: 90
      - {type: clothoid, length_m: 50, radius_end_m: .inf}     # or straight_end: true
      - {type: straight, length_m: 500, note: "free text"}     # note: any segment
    parts:                       # optional named parts, strictly increasing start_m
      - {name: part1, start_m: 0}          # a part ends where the next one starts
      - {name: part2, start_m: 4000}

Instead of ``segments`` a file may give ``polyline: track.csv`` (path relative to the
YAML file; ``start`` is then not allowed) plus the optional polyline settings
``curvature_window_m`` (5), ``straight_min_radius_m`` (2000: sections with a larger
radius count as straight) and ``min_section_m`` (10: shorter runs are merged into
their neighbour).  ``turn`` is ``left`` or ``right``; a clothoid needs ``turn`` when
its end radius is finite and must not have it when it ends straight.

``load_course("track.csv")`` reads a polyline directly; lane settings come from a
sibling ``track.yaml`` whose ``polyline`` names that CSV (other sibling files are
ignored), and keyword arguments override them.  CSV: a header row naming at least the
columns ``x_m`` and ``y_m`` (others are ignored), then one point per row; consecutive
duplicate points are dropped.

Every problem raises :class:`CourseError` (a ``ValueError``) whose message names the
file, the key path (``segments[3].radius_m``, ``line 7, column y_m``) and what was
expected, e.g. ``study1.yaml: segments[3].radius_m: expected a positive number, got -5``.
"""

from __future__ import annotations

import csv
import math
import numbers
from bisect import bisect_right
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any, Final, Iterable, NamedTuple, Sequence

import numpy as np
import yaml  # type: ignore[import-untyped]
from mypy_extensions import mypyc_attr

from .conventions import deg_to_rad, kmh_to_mps, wrap_angle

_tnew: Final = tuple.__new__  # hot-path named tuples without their interpreted __new__ (see guidance.py)

__all__ = [
    "Arc",
    "Boundaries",
    "Clothoid",
    "Course",
    "CourseError",
    "CourseStatus",
    "Part",
    "Pose",
    "Projection",
    "Section",
    "Straight",
    "curvature_from_radius",
    "load_course",
]

# ---------------------------------------------------------------------------
# Public small types
# ---------------------------------------------------------------------------


class CourseError(ValueError):
    """A course definition or file is invalid.

    ``file`` (str or None) and ``key`` (key path or None) are also attributes.
    """

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None):
        parts = [p for p in (file, key) if p]
        super().__init__(": ".join(parts + [message]))
        self.file = file
        self.key = key
        self.detail = message


class CourseStatus(IntEnum):
    ON_COURSE = 0
    BEFORE_START = 1
    PAST_END = 2
    FAR = 3


class Projection(NamedTuple):
    """Result of :meth:`Course.project` (SI, ISO 8855 signs)."""

    station: float  # m along the reference line (extrapolated off the ends)
    offset: float  # m, + when the point is LEFT of the reference line
    heading: float  # rad, tangent heading of the reference line at ``station``
    curvature: float  # 1/m, + for a left bend (0 on the end extensions)
    status: CourseStatus


class Pose(NamedTuple):
    x: float
    y: float
    heading: float
    curvature: float


class Section(NamedTuple):
    """A stretch of one kind: ``"straight"``, ``"curve"`` (arc) or ``"transition"``.

    ``curvature`` is 0 for a straight, the (signed) arc curvature for a curve, and for a
    transition the end curvature of larger magnitude (the curve it leads into/out of).
    """

    kind: str
    start_s: float
    end_s: float
    curvature: float

    @property
    def length(self) -> float:
        return self.end_s - self.start_s


class Part(NamedTuple):
    """A named part of a course (e.g. study III's parts 1..6)."""

    name: str
    start_s: float
    end_s: float


class Boundaries(NamedTuple):
    """Offsets (m, left positive) relative to the reference line."""

    lane_left: float  # left marking of the ego lane (> 0)
    lane_right: float  # right marking of the ego lane (< 0)
    road_left: float  # outermost left lane marking
    road_right: float  # outermost right lane marking
    shoulder_left: float  # outer edge of the left shoulder (== road_left if none)
    shoulder_right: float


@dataclass(frozen=True, slots=True)
class Straight:
    length: float


@dataclass(frozen=True, slots=True)
class Arc:
    length: float
    curvature: float  # signed, 1/m, + left


@dataclass(frozen=True, slots=True)
class Clothoid:
    length: float
    end_curvature: float  # signed, 1/m; the start curvature is the previous end curvature


def curvature_from_radius(radius: float, turn: str) -> float:
    """Signed curvature of a bend of ``radius`` metres turning ``"left"``/``"right"``."""
    if turn not in ("left", "right"):
        raise CourseError(f"expected 'left' or 'right', got {turn!r}", key="turn")
    if math.isinf(radius):
        return 0.0
    if not radius > 0.0:
        raise CourseError(f"expected a positive number, got {radius!r}", key="radius")
    return (1.0 if turn == "left" else -1.0) / radius


# ---------------------------------------------------------------------------
# Geometric pieces (internal).  ``local`` returns (t, offset, heading, curvature) with
# t the signed distance along the piece: t < 0 means "before this piece", t > length
# "after it"; heading/curvature are only meaningful for 0 <= t <= length.
# ---------------------------------------------------------------------------

_MAX_PIECE_TURN: Final = math.pi / 4.0
_CLOTHOID_STEP: Final = 0.5  # m, node spacing of the clothoid position table
_EPS_T: Final = 1e-9  # m, tolerance when deciding whether a foot point lies on a piece
_MAX_WALK: Final = 48  # pieces visited by a hinted search before falling back to global

_G3 = math.sqrt(0.6)
_GL3 = ((0.5 - 0.5 * _G3, 5.0 / 18.0), (0.5, 8.0 / 18.0), (0.5 + 0.5 * _G3, 5.0 / 18.0))
_G5a = math.sqrt(5.0 - 2.0 * math.sqrt(10.0 / 7.0)) / 3.0
_G5b = math.sqrt(5.0 + 2.0 * math.sqrt(10.0 / 7.0)) / 3.0
_W5a = (322.0 + 13.0 * math.sqrt(70.0)) / 900.0
_W5b = (322.0 - 13.0 * math.sqrt(70.0)) / 900.0
_GL5 = tuple(
    (0.5 + 0.5 * u, 0.5 * w)
    for u, w in ((-_G5b, _W5b), (-_G5a, _W5a), (0.0, 128.0 / 225.0), (_G5a, _W5a), (_G5b, _W5b))
)


class _Piece:
    __slots__ = ("s0", "length", "x0", "y0", "h0", "x1", "y1", "h1", "k0", "k1")
    s0: float  # station of the piece's start, m
    length: float  # m
    x0: float  # start point and heading (rad)
    y0: float
    h0: float
    x1: float  # end point and heading
    y1: float
    h1: float
    k0: float  # curvature at the start and the end, 1/m
    k1: float

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        raise NotImplementedError

    def frame(self, t: float) -> tuple[float, float, float, float]:
        raise NotImplementedError

    def _set_end(self) -> None:
        self.x1, self.y1, self.h1, _ = self.frame(self.length)


class _StraightPiece(_Piece):
    __slots__ = ("c", "s")

    def __init__(self, s0: float, length: float, x0: float, y0: float, h0: float):
        self.s0, self.length = s0, length
        self.x0, self.y0, self.h0 = x0, y0, h0
        self.k0 = self.k1 = 0.0
        self.c, self.s = math.cos(h0), math.sin(h0)
        self._set_end()

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        dx = px - self.x0
        dy = py - self.y0
        c = self.c
        s = self.s
        return dx * c + dy * s, dy * c - dx * s, self.h0, 0.0

    def frame(self, t: float) -> tuple[float, float, float, float]:
        return self.x0 + t * self.c, self.y0 + t * self.s, self.h0, 0.0


class _ArcPiece(_Piece):
    __slots__ = ("k", "cx", "cy", "mx", "my", "half")

    def __init__(self, s0: float, length: float, x0: float, y0: float, h0: float, k: float):
        self.s0, self.length = s0, length
        self.x0, self.y0, self.h0 = x0, y0, h0
        self.k0 = self.k1 = self.k = k
        self.cx = x0 - math.sin(h0) / k
        self.cy = y0 + math.cos(h0) / k
        hm = h0 + 0.5 * k * length
        sg = 1.0 if k > 0.0 else -1.0
        # unit vector from the centre to the middle of the piece
        self.mx, self.my = sg * math.sin(hm), -sg * math.cos(hm)
        self.half = 0.5 * length
        self._set_end()

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        rx = px - self.cx
        ry = py - self.cy
        mx = self.mx
        my = self.my
        k = self.k
        t = self.half + math.atan2(mx * ry - my * rx, mx * rx + my * ry) / k
        off = (1.0 - abs(k) * math.sqrt(rx * rx + ry * ry)) / k
        return t, off, self.h0 + k * t, k

    def frame(self, t: float) -> tuple[float, float, float, float]:
        k = self.k
        h = self.h0 + k * t
        return self.cx + math.sin(h) / k, self.cy - math.cos(h) / k, h, k


class _ClothoidPiece(_Piece):
    __slots__ = ("rate", "n", "step", "xs", "ys", "c0", "s0h", "c1", "s1h")

    def __init__(self, s0: float, length: float, x0: float, y0: float, h0: float, k0: float, k1: float):
        self.s0, self.length = s0, length
        self.x0, self.y0, self.h0 = x0, y0, h0
        self.k0, self.k1 = k0, k1
        self.rate = (k1 - k0) / length
        n = max(1, math.ceil(length / _CLOTHOID_STEP))
        self.n = n
        self.step = step = length / n
        xs = [x0]
        ys = [y0]
        x, y = x0, y0
        for j in range(n):
            a = j * step
            sx = sy = 0.0
            for u, w in _GL5:
                h = self._heading(a + u * step)
                sx += w * math.cos(h)
                sy += w * math.sin(h)
            x += step * sx
            y += step * sy
            xs.append(x)
            ys.append(y)
        self.xs, self.ys = xs, ys
        self._set_end()
        self.c0, self.s0h = math.cos(h0), math.sin(h0)
        self.c1, self.s1h = math.cos(self.h1), math.sin(self.h1)

    def _heading(self, t: float) -> float:
        return self.h0 + t * (self.k0 + 0.5 * self.rate * t)

    def frame(self, t: float) -> tuple[float, float, float, float]:
        step = self.step
        j = int(t / step + 0.5)
        if j < 0:
            j = 0
        elif j > self.n:
            j = self.n
        a = j * step
        d = t - a
        x = self.xs[j]
        y = self.ys[j]
        h0 = self.h0
        k0 = self.k0
        hr = 0.5 * self.rate
        if d != 0.0:
            sx = sy = 0.0
            for u, w in _GL3:
                v = a + u * d
                h = h0 + v * (k0 + hr * v)
                sx += w * math.cos(h)
                sy += w * math.sin(h)
            x += d * sx
            y += d * sy
        return x, y, h0 + t * (k0 + hr * t), k0 + self.rate * t

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        dx = px - self.x0
        dy = py - self.y0
        a0 = dx * self.c0 + dy * self.s0h
        if a0 < 0.0:
            return a0, dy * self.c0 - dx * self.s0h, self.h0, self.k0
        ex = px - self.x1
        ey = py - self.y1
        ae = ex * self.c1 + ey * self.s1h
        if ae > 0.0:
            return self.length + ae, ey * self.c1 - ex * self.s1h, self.h1, self.k1
        # The foot point is bracketed: f(t) = (p - P(t)).T(t) goes from a0 >= 0 to ae <= 0.
        lo, hi = 0.0, self.length
        t = self.length * a0 / (a0 - ae) if a0 - ae > 0.0 else 0.5 * self.length
        frame = self.frame
        for _ in range(60):
            x, y, h, k = frame(t)
            c = math.cos(h)
            s = math.sin(h)
            qx = px - x
            qy = py - y
            f = qx * c + qy * s
            off = qy * c - qx * s
            if -1e-11 < f < 1e-11 or hi - lo < 1e-12:
                return t, off, h, k
            if f > 0.0:
                lo = t
            else:
                hi = t
            den = 1.0 - k * off
            tn = t + f / den if den > 0.0 else -1.0
            if not lo < tn < hi:
                tn = 0.5 * (lo + hi)
            t = tn
        return t, off, h, k


class _EdgePiece(_Piece):
    """One polyline edge: chord position, linearly interpolated normal and curvature."""

    __slots__ = ("ex", "ey", "n0x", "n0y", "dnx", "dny", "dk", "cb")

    def __init__(self, s0, length, x0, y0, x1, y1, h0, h1, k0, k1):
        self.s0, self.length = s0, length
        self.x0, self.y0, self.x1, self.y1 = x0, y0, x1, y1
        self.h0, self.h1, self.k0, self.k1 = h0, h1, k0, k1
        self.ex, self.ey = x1 - x0, y1 - y0
        self.n0x, self.n0y = -math.sin(h0), math.cos(h0)
        self.dnx, self.dny = -math.sin(h1) - self.n0x, math.cos(h1) - self.n0y
        self.dk = k1 - k0
        self.cb = self.ex * self.n0y - self.ey * self.n0x  # cross(E, n0)

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        qx = px - self.x0
        qy = py - self.y0
        ex = self.ex
        ey = self.ey
        n0x = self.n0x
        n0y = self.n0y
        dnx = self.dnx
        dny = self.dny
        # (q - u E) parallel to n0 + u dn:  a u^2 + b u + c = 0
        c = qx * n0y - qy * n0x
        b = (qx * dny - qy * dnx) - self.cb
        a = dnx * ey - dny * ex
        u = -c / b if b != 0.0 else 0.0
        if a != 0.0:
            disc = b * b - 4.0 * a * c
            if disc >= 0.0:
                qq = -0.5 * (b + math.copysign(math.sqrt(disc), b))
                if qq != 0.0:
                    u1 = c / qq
                    u2 = qq / a
                    u = u1 if abs(u1 - u) <= abs(u2 - u) else u2
        nx = n0x + u * dnx
        ny = n0y + u * dny
        nn = math.hypot(nx, ny)
        off = ((qx - u * ex) * nx + (qy - u * ey) * ny) / nn
        return u * self.length, off, math.atan2(-nx, ny), self.k0 + u * self.dk

    def frame(self, t: float) -> tuple[float, float, float, float]:
        u = t / self.length
        nx = self.n0x + u * self.dnx
        ny = self.n0y + u * self.dny
        return (
            self.x0 + u * self.ex,
            self.y0 + u * self.ey,
            math.atan2(-nx, ny),
            self.k0 + u * self.dk,
        )


# ---------------------------------------------------------------------------
# Validation helpers shared by the Python API and the file loader
# ---------------------------------------------------------------------------


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _describe(v: Any) -> str:
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, (dict, list)):
        return f"a {'mapping' if isinstance(v, dict) else 'list'}"
    if v is None:
        return "nothing (null)"
    return repr(v)


def _num(v: Any, key: str, file: str | None, *, kind: str = "number", allow_inf: bool = False) -> float:
    """Check a number; kind is 'number', 'positive' or 'nonnegative'."""
    label = {"number": "a number", "positive": "a positive number", "nonnegative": "a non-negative number"}[kind]
    if allow_inf:
        label += " or .inf"
    if not _is_number(v):
        raise CourseError(f"expected {label}, got {_describe(v)}", file=file, key=key)
    x = float(v)
    if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0.0)):
        raise CourseError(f"expected {label}, got {_describe(v)}", file=file, key=key)
    if (kind == "positive" and not x > 0.0) or (kind == "nonnegative" and x < 0.0):
        raise CourseError(f"expected {label}, got {_describe(v)}", file=file, key=key)
    return x


def _int(v: Any, key: str, file: str | None, lo: int, hi: int | None = None) -> int:
    rng = f"an integer >= {lo}" if hi is None else f"an integer from {lo} to {hi}"
    if not isinstance(v, numbers.Integral) or isinstance(v, bool) or int(v) < lo or (hi is not None and int(v) > hi):
        raise CourseError(f"expected {rng}, got {_describe(v)}", file=file, key=key)
    return int(v)


def _str(v: Any, key: str, file: str | None) -> str:
    if not isinstance(v, str):
        raise CourseError(f"expected a string, got {_describe(v)}", file=file, key=key)
    return v


# ---------------------------------------------------------------------------
# Course
# ---------------------------------------------------------------------------


_ON_COURSE: Final = CourseStatus.ON_COURSE
_FAR_STATUS: Final = CourseStatus.FAR
STATUS_BY_CODE: Final = (CourseStatus.ON_COURSE, CourseStatus.BEFORE_START, CourseStatus.PAST_END,
                         CourseStatus.FAR)  # CourseStatus by its value, without the enum's call
_C_ON: Final = 0
_C_BEFORE: Final = 1
_C_PAST: Final = 2
_C_FAR: Final = 3
_NAN: Final = math.nan

# A search result: (found, station, offset, heading, curvature, status value). A tuple of
# fixed types, so that the compiled build passes it unboxed: the lane errors' searches make
# no object at all.
Found = tuple[bool, float, float, float, float, int]


class Locator:
    """The hinted local search of :meth:`Course.project`, on the pieces of one course.

    A class of its own so that the compiled build makes it native (typed fields, direct
    calls into the pieces) while :class:`Course` stays an ordinary class.
    """

    def __init__(self, pieces: list[_Piece], max_offset: float) -> None:
        self.pieces = pieces
        self.max_offset = max_offset
        self.starts = [p.s0 for p in pieces]
        self.last = len(pieces) - 1
        first = pieces[0]
        last = pieces[-1]
        self.length = last.s0 + last.length
        self.sx, self.sy, self.sh = first.x0, first.y0, wrap_angle(first.h0)
        self.sc, self.ss = math.cos(first.h0), math.sin(first.h0)
        self.ex, self.ey, self.eh = last.x1, last.y1, wrap_angle(last.h1)
        self.ec, self.es = math.cos(last.h1), math.sin(last.h1)

    def search(self, x: float, y: float, hint: float) -> Found:
        """The local search from the piece holding station ``hint``, the status FAR beyond
        ``max_offset``; not found when it gives up or a coordinate is NaN (ask the course)."""
        if x != x or y != y:
            return False, _NAN, _NAN, _NAN, _NAN, _C_FAR
        # bisect_right(starts, hint) - 1, in native comparisons
        starts = self.starts
        lo = 0
        hi = len(starts)
        while lo < hi:
            mid = (lo + hi) >> 1
            if hint < starts[mid]:
                hi = mid
            else:
                lo = mid + 1
        found, st, off, h, k, code = self.walk(x, y, lo - 1 if lo > 1 else 0, _MAX_WALK)
        mo = self.max_offset
        if found and not -mo <= off <= mo:
            code = _C_FAR
        return found, st, off, h, k, code

    def project(self, x: float, y: float, hint: float) -> Projection | None:
        """:meth:`Course.project` by :meth:`search`; None when that finds nothing."""
        found, st, off, h, k, code = self.search(x, y, hint)
        if not found:
            return None
        return _tnew(Projection, (st, off, h, k, STATUS_BY_CODE[code]))

    def before(self, x: float, y: float) -> Found:
        dx = x - self.sx
        dy = y - self.sy
        c = self.sc
        s = self.ss
        return True, dx * c + dy * s, dy * c - dx * s, self.sh, 0.0, _C_BEFORE

    def after(self, x: float, y: float) -> Found:
        dx = x - self.ex
        dy = y - self.ey
        c = self.ec
        s = self.es
        return True, self.length + dx * c + dy * s, dy * c - dx * s, self.eh, 0.0, _C_PAST

    def walk(self, x: float, y: float, i: int, budget: int) -> Found:
        pieces = self.pieces
        last = self.last
        if i > last:
            i = last
        came = 0
        for _ in range(budget):
            p = pieces[i]
            t, off, h, k = p.local(x, y)
            length = p.length
            if t < -_EPS_T:
                if i == 0:
                    return self.before(x, y)
                if came == 1:
                    return self.junction(x, y, i)
                i -= 1
                came = -1
                continue
            if t > length + _EPS_T:
                if i == last:
                    return self.after(x, y)
                if came == -1:
                    return self.junction(x, y, i + 1)
                i += 1
                came = 1
                continue
            if t < 0.0 or t > length:
                t = 0.0 if t < 0.0 else length
            return True, p.s0 + t, off, wrap_angle(h), k, _C_ON
        return False, _NAN, _NAN, _NAN, _NAN, _C_FAR

    def junction(self, x: float, y: float, i: int) -> Found:
        """The point lies in the gap outside the joint between pieces i-1 and i."""
        p = self.pieces[i]
        px, py, h, k = p.frame(0.0)
        c = math.cos(h)
        s = math.sin(h)
        dx = x - px
        dy = y - py
        off = dy * c - dx * s
        return True, p.s0, off, wrap_angle(h), k, _C_ON


def _as_result(r: Found) -> tuple[float, float, float, float, CourseStatus] | None:
    """A search result as Course's internal search gives it (None: not found)."""
    found, st, off, h, k, code = r
    return (st, off, h, k, STATUS_BY_CODE[code]) if found else None


# An ordinary Python class also when compiled: from_polyline builds one without __init__,
# and tests instrument its search; the pieces it calls are the compiled part.
@mypyc_attr(native_class=False)
class Course:
    """Reference line (ego-lane centreline) with lane layout, sections and parts.

    Build with ``Course(segments, ...)`` (a list of :class:`Straight`, :class:`Arc`,
    :class:`Clothoid`), :meth:`Course.from_polyline`, :meth:`Course.from_csv` or
    :func:`load_course`.
    """

    def __init__(
        self,
        segments: Sequence[Straight | Arc | Clothoid],
        *,
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
        name: str = "course",
        description: str = "",
        lane_width: float = 3.6,
        lanes: int = 1,
        ego_lane: int = 1,
        shoulder_left: float = 0.0,
        shoulder_right: float = 0.0,
        speed: float | None = None,
        parts: Iterable[tuple[str, float]] = (),
        max_offset: float = 50.0,
        source: str | None = None,
    ):
        """``start`` is (x m, y m, heading rad); ``speed`` nominal speed in m/s."""
        if not isinstance(segments, (list, tuple)) or not segments:
            raise CourseError("expected a non-empty list of segments", file=source, key="segments")
        if len(start) != 3:
            raise CourseError("expected (x, y, heading)", file=source, key="start")
        x, y, h = (_num(v, f"start[{i}]", source) for i, v in enumerate(start))
        pieces: list[_Piece] = []
        raw_sections: list[Section] = []
        s = 0.0
        k_prev = 0.0
        for i, seg in enumerate(segments):
            key = f"segments[{i}]"
            if isinstance(seg, Straight):
                L = _num(seg.length, key + ".length", source, kind="positive")
                new: list[_Piece] = [_StraightPiece(s, L, x, y, h)]
                raw_sections.append(Section("straight", s, s + L, 0.0))
                k_end = 0.0
            elif isinstance(seg, Arc):
                L = _num(seg.length, key + ".length", source, kind="positive")
                k = _num(seg.curvature, key + ".curvature", source)
                if k == 0.0:
                    raise CourseError("expected a non-zero curvature (use Straight)", file=source, key=key + ".curvature")
                new = _split(L, abs(k), _arc_maker(k), s, x, y, h)
                raw_sections.append(Section("curve", s, s + L, k))
                k_end = k
            elif isinstance(seg, Clothoid):
                L = _num(seg.length, key + ".length", source, kind="positive")
                k1 = _num(seg.end_curvature, key + ".end_curvature", source)
                k0 = k_prev
                rate = (k1 - k0) / L
                new = _split(L, max(abs(k0), abs(k1)), _clothoid_maker(k0, rate), s, x, y, h)
                kc = k1 if abs(k1) >= abs(k0) else k0
                raw_sections.append(Section("transition", s, s + L, kc))
                k_end = k1
            else:
                raise CourseError(
                    f"expected a Straight, Arc or Clothoid, got {type(seg).__name__}", file=source, key=key
                )
            pieces.extend(new)
            last = new[-1]
            x, y, h = last.x1, last.y1, last.h1
            s += L
            k_prev = k_end
        self.segments: tuple = tuple(segments)
        self._setup(
            pieces,
            _merge_sections(raw_sections),
            name=name,
            description=description,
            lane_width=lane_width,
            lanes=lanes,
            ego_lane=ego_lane,
            shoulder_left=shoulder_left,
            shoulder_right=shoulder_right,
            speed=speed,
            parts=parts,
            max_offset=max_offset,
            source=source,
        )
        self._vx: np.ndarray | None = None
        self._vy: np.ndarray | None = None

    # -- alternative constructors ------------------------------------------------

    @classmethod
    def from_polyline(
        cls,
        x: Sequence[float],
        y: Sequence[float],
        *,
        name: str = "polyline",
        description: str = "",
        lane_width: float = 3.6,
        lanes: int = 1,
        ego_lane: int = 1,
        shoulder_left: float = 0.0,
        shoulder_right: float = 0.0,
        speed: float | None = None,
        parts: Iterable[tuple[str, float]] = (),
        max_offset: float = 50.0,
        curvature_window: float = 5.0,
        straight_min_radius: float = 2000.0,
        min_section: float = 10.0,
        source: str | None = None,
    ) -> "Course":
        """Course from reference-line points (m).  See the module docstring."""
        xs = [float(v) for v in x]
        ys = [float(v) for v in y]
        if len(xs) != len(ys):
            raise CourseError(f"expected x and y of equal length, got {len(xs)} and {len(ys)}", file=source)
        for i, (a, b) in enumerate(zip(xs, ys)):
            if not (math.isfinite(a) and math.isfinite(b)):
                raise CourseError(f"expected finite coordinates, got ({a}, {b})", file=source, key=f"point {i}")
        curvature_window = _num(curvature_window, "curvature_window", source, kind="positive")
        straight_min_radius = _num(straight_min_radius, "straight_min_radius", source, kind="positive", allow_inf=True)
        min_section = _num(min_section, "min_section", source, kind="nonnegative")
        px: list[float] = []
        py: list[float] = []
        for a, b in zip(xs, ys):
            if px and math.hypot(a - px[-1], b - py[-1]) < 1e-6:
                continue
            px.append(a)
            py.append(b)
        n = len(px)
        if n < 2:
            raise CourseError(f"expected at least 2 distinct points, got {n}", file=source)
        X = np.asarray(px)
        Y = np.asarray(py)
        dx = np.diff(X)
        dy = np.diff(Y)
        chord = np.hypot(dx, dy)
        st = np.concatenate(([0.0], np.cumsum(chord)))
        d = np.unwrap(np.arctan2(dy, dx))  # edge directions
        hv = np.empty(n)
        if n == 2:
            hv[:] = d[0]
        else:
            mid = np.arctan2(Y[2:] - Y[:-2], X[2:] - X[:-2])
            # keep the vertex headings continuous with the adjacent edge directions
            hv[1:-1] = d[:-1] + (np.mod(mid - d[:-1] + np.pi, 2 * np.pi) - np.pi)
            hv[0] = 2.0 * d[0] - hv[1]
            hv[-1] = 2.0 * d[-1] - hv[-2]
        half = 0.5 * curvature_window
        lo = np.clip(st - half, 0.0, st[-1])
        hi = np.clip(st + half, 0.0, st[-1])
        kv = (np.interp(hi, st, hv) - np.interp(lo, st, hv)) / np.maximum(hi - lo, 1e-12)
        if n == 2:
            kv[:] = 0.0
        pieces: list[_Piece] = []
        stl = st.tolist()
        hvl = hv.tolist()
        kvl = kv.tolist()
        for i in range(n - 1):
            pieces.append(
                _EdgePiece(stl[i], stl[i + 1] - stl[i], px[i], py[i], px[i + 1], py[i + 1], hvl[i], hvl[i + 1], kvl[i], kvl[i + 1])
            )
        self = cls.__new__(cls)
        self.segments = ()
        self._setup(
            pieces,
            _classify_polyline(st, kv, 1.0 / straight_min_radius, min_section),
            name=name,
            description=description,
            lane_width=lane_width,
            lanes=lanes,
            ego_lane=ego_lane,
            shoulder_left=shoulder_left,
            shoulder_right=shoulder_right,
            speed=speed,
            parts=parts,
            max_offset=max_offset,
            source=source,
        )
        self._vx, self._vy = X, Y
        return self

    @classmethod
    def from_csv(cls, path: str | Path, **kwargs: Any) -> "Course":
        """Polyline course from a CSV file with ``x_m,y_m`` columns (keywords as
        :meth:`from_polyline`; ``name`` defaults to the file stem)."""
        p = Path(path)
        x, y = _read_csv(p)
        kwargs.setdefault("name", p.stem)
        kwargs.setdefault("source", str(p))
        return cls.from_polyline(x, y, **kwargs)

    # -- shared set-up ------------------------------------------------------------

    def _setup(
        self,
        pieces: list[_Piece],
        sections: list[Section],
        *,
        name,
        description,
        lane_width,
        lanes,
        ego_lane,
        shoulder_left,
        shoulder_right,
        speed,
        parts,
        max_offset,
        source,
    ) -> None:
        self.source = source
        self.name = _str(name, "name", source)
        self.description = _str(description, "description", source)
        self.lane_width = _num(lane_width, "lane_width", source, kind="positive")
        self.lanes = _int(lanes, "lanes", source, 1)
        self.ego_lane = _int(ego_lane, "ego_lane", source, 1, self.lanes)
        self.shoulder_left = _num(shoulder_left, "shoulder_left", source, kind="nonnegative")
        self.shoulder_right = _num(shoulder_right, "shoulder_right", source, kind="nonnegative")
        self.speed = None if speed is None else _num(speed, "speed", source, kind="positive")
        self.max_offset = _num(max_offset, "max_offset", source, kind="positive", allow_inf=True)
        self._pieces = pieces
        # the compiled local search; project() is the way in, the lane errors call it directly
        self.locator = Locator(pieces, self.max_offset)
        self._starts = self.locator.starts
        self._last = len(pieces) - 1
        last = pieces[-1]
        self.length = last.s0 + last.length
        first = pieces[0]
        self._sx, self._sy, self._sh = first.x0, first.y0, wrap_angle(first.h0)
        self._sc, self._ss = math.cos(first.h0), math.sin(first.h0)
        self._ex, self._ey, self._eh = last.x1, last.y1, wrap_angle(last.h1)
        self._ec, self._es = math.cos(last.h1), math.sin(last.h1)
        self._sections = sections
        plist: list[Part] = []
        raw = list(parts)
        for i, item in enumerate(raw):
            try:
                pname, pstart = item
            except (TypeError, ValueError):
                raise CourseError("expected (name, start station)", file=source, key=f"parts[{i}]") from None
            pname = _str(pname, f"parts[{i}].name", source)
            pstart = _num(pstart, f"parts[{i}].start", source, kind="nonnegative")
            if pstart >= self.length:
                raise CourseError(
                    f"expected a station below the course length {self.length:g} m, got {pstart:g}",
                    file=source,
                    key=f"parts[{i}].start",
                )
            if plist and pstart <= plist[-1].start_s:
                raise CourseError(
                    f"expected a start after the previous part's ({plist[-1].start_s:g} m), got {pstart:g}",
                    file=source,
                    key=f"parts[{i}].start",
                )
            if any(pp.name == pname for pp in plist):
                raise CourseError(f"expected a unique part name, got {pname!r} twice", file=source, key=f"parts[{i}].name")
            plist.append(Part(pname, pstart, self.length))
        for i in range(len(plist) - 1):
            plist[i] = plist[i]._replace(end_s=plist[i + 1].start_s)
        self.parts: tuple[Part, ...] = tuple(plist)

    def __repr__(self) -> str:
        return f"Course(name={self.name!r}, length={self.length:.1f} m, lanes={self.lanes}, ego_lane={self.ego_lane})"

    # -- queries --------------------------------------------------------------------

    def pose_at(self, s: float, *, extrapolate: bool = False) -> Pose:
        """Pose of the reference line at station ``s`` (clamped to [0, length] unless
        ``extrapolate``, which continues along the end tangents with zero curvature)."""
        if s != s:
            return Pose(math.nan, math.nan, math.nan, math.nan)
        if s <= 0.0:
            if extrapolate and s < 0.0:
                return Pose(self._sx + s * self._sc, self._sy + s * self._ss, self._sh, 0.0)
            s = 0.0
        elif s >= self.length:
            if extrapolate and s > self.length:
                d = s - self.length
                return Pose(self._ex + d * self._ec, self._ey + d * self._es, self._eh, 0.0)
            s = self.length
        i = bisect_right(self._starts, s) - 1
        p = self._pieces[i]
        x, y, h, k = p.frame(s - p.s0)
        return _tnew(Pose, (x, y, wrap_angle(h), k))

    def project(self, x: float, y: float, hint: float | None = None) -> Projection:
        """Project a point onto the reference line.  Pass the previous ``station`` as
        ``hint`` for the O(1) local search; without it the whole course is searched.
        A NaN coordinate gives NaN fields with status FAR."""
        if x != x or y != y:
            return _tnew(Projection, (math.nan, math.nan, math.nan, math.nan, _FAR_STATUS))
        if hint is not None:
            pr = self.locator.project(x, y, hint)
            if pr is not None:
                return pr
        st, off, h, k, status = self._global(x, y)
        mo = self.max_offset
        if not -mo <= off <= mo:
            status = _FAR_STATUS
        return _tnew(Projection, (st, off, h, k, status))

    # internal search (the local one is the locator's) ----------------------------------

    def _before(self, x: float, y: float):
        return _as_result(self.locator.before(x, y))

    def _after(self, x: float, y: float):
        return _as_result(self.locator.after(x, y))

    def _walk(self, x: float, y: float, i: int, budget: int):
        return _as_result(self.locator.walk(x, y, i, budget))

    def _global(self, x: float, y: float):
        if self._vx is not None and self._vy is not None:  # polyline: start at the nearest chord
            X, Y = self._vx, self._vy
            ax, ay = X[:-1], Y[:-1]
            ex, ey = X[1:] - ax, Y[1:] - ay
            u = np.clip(((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
            d2 = (ax + u * ex - x) ** 2 + (ay + u * ey - y) ** 2
            i = int(np.argmin(d2))
            r = self._walk(x, y, i, 4 * _MAX_WALK)
            if r is not None:
                return r
            p = self._pieces[i]
            t = float(u[i]) * p.length
            px, py, h, k = p.frame(t)
            off = (y - py) * math.cos(h) - (x - px) * math.sin(h)
            return p.s0 + t, off, wrap_angle(h), k, CourseStatus.ON_COURSE
        best = None
        best_abs = math.inf
        fallback = None
        fallback_d = math.inf
        last = self._last
        for i, p in enumerate(self._pieces):
            t, off, h, k = p.local(x, y)
            if t < -_EPS_T:
                if i == 0:
                    cand = self._before(x, y)
                else:
                    cand = None
            elif t > p.length + _EPS_T:
                cand = self._after(x, y) if i == last else None
            else:
                tc = min(max(t, 0.0), p.length)
                cand = (p.s0 + tc, off, wrap_angle(h), k, CourseStatus.ON_COURSE)
            if cand is not None:
                if abs(cand[1]) < best_abs:
                    best_abs = abs(cand[1])
                    best = cand
            elif best is None:
                tc = min(max(t, 0.0), p.length)
                fx, fy, fh, fk = p.frame(tc)
                dd = math.hypot(x - fx, y - fy)
                if dd < fallback_d:
                    off2 = (y - fy) * math.cos(fh) - (x - fx) * math.sin(fh)
                    fallback_d = dd
                    fallback = (p.s0 + tc, off2, wrap_angle(fh), fk, CourseStatus.ON_COURSE)
        return best if best is not None else fallback

    # -- layout -----------------------------------------------------------------------

    def sections(self) -> list[Section]:
        """Straight / curve / transition stretches in station order."""
        return list(self._sections)

    def section_at(self, s: float) -> Section:
        secs = self._sections
        s = min(max(s, 0.0), self.length)
        i = bisect_right([sec.start_s for sec in secs], s) - 1
        return secs[max(i, 0)]

    def part(self, name: str) -> Part:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(f"course {self.name!r} has no part {name!r} (parts: {[p.name for p in self.parts]})")

    def part_at(self, s: float) -> Part | None:
        found = None
        for p in self.parts:
            if s >= p.start_s:
                found = p
        return found

    def boundary_offsets(self) -> Boundaries:
        """Offsets of the ego-lane markings and of the road edges (left positive)."""
        w = self.lane_width
        left = (self.ego_lane - 0.5) * w
        right = -(self.lanes - self.ego_lane + 0.5) * w
        return Boundaries(0.5 * w, -0.5 * w, left, right, left + self.shoulder_left, right - self.shoulder_right)

    def lane_lines(self) -> list[float]:
        """Offsets of every lane marking, from the left road edge to the right one."""
        w = self.lane_width
        left = (self.ego_lane - 0.5) * w
        return [left - i * w for i in range(self.lanes + 1)]

    def lane_center_offset(self, lane: int) -> float:
        """Offset of the centreline of ``lane`` (1-based from the left edge)."""
        return (self.ego_lane - lane) * self.lane_width

    def lane_at(self, offset: float) -> int:
        """Lane (1-based from the left) containing ``offset``; 0 left of the road,
        ``lanes + 1`` right of it."""
        left = (self.ego_lane - 0.5) * self.lane_width
        if offset > left:
            return 0
        return min(int((left - offset) // self.lane_width) + 1, self.lanes + 1)

    def sample(self, ds: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Reference line sampled every ``ds`` m (plus the end): (s, x, y, heading) with a
        continuous heading.  For plots, not for the control loop."""
        ds = _num(ds, "ds", None, kind="positive")
        n = int(math.floor(self.length / ds))
        s = np.arange(n + 1) * ds
        if self.length - s[-1] > 1e-9:
            s = np.append(s, self.length)
        out = np.array([self.pose_at(float(v))[:3] for v in s])
        return s, out[:, 0], out[:, 1], np.unwrap(out[:, 2])


def _arc_maker(k: float):
    """Piece factory for _split: arc pieces of curvature ``k``."""
    def make(s0, l, x0, y0, h0, a):
        return _ArcPiece(s0, l, x0, y0, h0, k)
    return make


def _clothoid_maker(k0: float, rate: float):
    """Piece factory for _split: clothoid pieces whose curvature starts at ``k0`` and changes at ``rate``."""
    def make(s0, l, x0, y0, h0, a):
        return _ClothoidPiece(s0, l, x0, y0, h0, k0 + rate * a, k0 + rate * (a + l))
    return make


def _split(L, kmax, make, s, x, y, h) -> list[_Piece]:
    """Pieces turning at most _MAX_PIECE_TURN each, chained from (s, x, y, h)."""
    n = max(1, math.ceil(kmax * L / _MAX_PIECE_TURN - 1e-9))
    out: list[_Piece] = []
    for j in range(n):
        a = L * j / n
        l = L * (j + 1) / n - a
        p = make(s + a, l, x, y, h, a)
        out.append(p)
        x, y, h = p.x1, p.y1, p.h1
    return out


def _merge_sections(raw: list[Section]) -> list[Section]:
    out: list[Section] = []
    for sec in raw:
        if out and sec.kind != "transition" and out[-1].kind == sec.kind and out[-1].curvature == sec.curvature:
            out[-1] = out[-1]._replace(end_s=sec.end_s)
        else:
            out.append(sec)
    return out


def _classify_polyline(st: np.ndarray, k: np.ndarray, k_straight: float, min_len: float) -> list[Section]:
    """Split a polyline into straight / curve / transition sections by curvature."""
    n = len(st)
    length = float(st[-1])
    lab = np.where(np.abs(k) < k_straight, 0, np.sign(k)).astype(int)
    # runs of equal label: [start vertex, end vertex) ; boundaries at vertex stations
    runs: list[list[int]] = []  # [label, i0, i1]
    i0 = 0
    for i in range(1, n + 1):
        if i == n or lab[i] != lab[i0]:
            runs.append([int(lab[i0]), i0, i])
            i0 = i

    def run_len(r):
        a = float(st[r[1]])
        b = float(st[r[2]]) if r[2] < n else length
        return b - a

    # merge short runs into a neighbour (repeat until stable)
    changed = True
    while changed and len(runs) > 1:
        changed = False
        for j, r in enumerate(runs):
            if run_len(r) < min_len:
                if j > 0:
                    runs[j - 1][2] = r[2]
                else:
                    runs[1][1] = r[1]
                del runs[j]
                changed = True
                break
        # join neighbours that now share a label
        j = 1
        while j < len(runs):
            if runs[j][0] == runs[j - 1][0]:
                runs[j - 1][2] = runs[j][2]
                del runs[j]
                changed = True
            else:
                j += 1
    out: list[Section] = []

    def station(i):
        return float(st[i]) if i < n else length

    for label, a, b in runs:
        if label == 0:
            out.append(Section("straight", station(a), station(b), 0.0))
            continue
        kk = k[a:b]
        plateau = float(np.median(kk))
        strong = np.nonzero(np.abs(kk) >= 0.9 * abs(plateau))[0]
        ia = a + int(strong[0]) if len(strong) else a
        ib = a + int(strong[-1]) + 1 if len(strong) else b
        s_a, s_ia, s_ib, s_b = station(a), station(ia), station(ib), station(b)
        if s_ia - s_a < min_len:
            s_ia = s_a
        if s_b - s_ib < min_len:
            s_ib = s_b
        if s_ia > s_a:
            out.append(Section("transition", s_a, s_ia, plateau))
        out.append(Section("curve", s_ia, s_ib, plateau))
        if s_b > s_ib:
            out.append(Section("transition", s_ib, s_b, plateau))
    return out


# ---------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------


# SafeLoader that refuses duplicate mapping keys; made with type() so that mypyc, compiling
# this module, leaves this subclass of a Python class to Python
_StrictLoader: Any = type("_StrictLoader", (yaml.SafeLoader,), {"__doc__": "SafeLoader that refuses duplicate mapping keys."})


def _construct_mapping(loader: Any, node: Any, deep: bool = False):
    loader.flatten_mapping(node)
    out = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)

_TOP_KEYS = {
    "name", "description", "lane_width_m", "lanes", "ego_lane", "shoulder_left_m",
    "shoulder_right_m", "speed_kmh", "max_offset_m", "start", "segments", "polyline",
    "curvature_window_m", "straight_min_radius_m", "min_section_m", "parts",
}
_POLY_KEYS = {"curvature_window_m", "straight_min_radius_m", "min_section_m"}
_SEG_KEYS = {
    "straight": {"type", "length_m", "note"},
    "arc": {"type", "length_m", "angle_deg", "radius_m", "turn", "note"},
    "clothoid": {"type", "length_m", "radius_end_m", "straight_end", "turn", "note"},
}


def _check_keys(d: dict, allowed: set[str], key: str, file: str) -> None:
    for k in d:
        if k not in allowed:
            where = f"{key}.{k}" if key else str(k)
            raise CourseError(f"unknown key (expected one of: {', '.join(sorted(allowed))})", file=file, key=where)


def _require(d: dict, name: str, key: str, file: str) -> Any:
    if name not in d:
        where = f"{key}.{name}" if key else name
        raise CourseError("missing required key", file=file, key=where)
    return d[name]


def _turn(d: dict, key: str, file: str) -> float:
    v = _require(d, "turn", key, file)
    if v not in ("left", "right"):
        raise CourseError(f"expected 'left' or 'right', got {_describe(v)}", file=file, key=f"{key}.turn")
    return 1.0 if v == "left" else -1.0


def _parse_segment(d: Any, key: str, file: str) -> Straight | Arc | Clothoid:
    if not isinstance(d, dict):
        raise CourseError(f"expected a mapping, got {_describe(d)}", file=file, key=key)
    typ = _require(d, "type", key, file)
    if typ not in _SEG_KEYS:
        raise CourseError(
            f"expected one of {', '.join(sorted(_SEG_KEYS))}, got {_describe(typ)}", file=file, key=f"{key}.type"
        )
    _check_keys(d, _SEG_KEYS[typ], key, file)
    if "note" in d:
        _str(d["note"], f"{key}.note", file)
    if typ == "straight":
        return Straight(_num(_require(d, "length_m", key, file), f"{key}.length_m", file, kind="positive"))
    if typ == "arc":
        radius = _num(_require(d, "radius_m", key, file), f"{key}.radius_m", file, kind="positive")
        sign = _turn(d, key, file)
        if ("length_m" in d) == ("angle_deg" in d):
            raise CourseError("expected exactly one of length_m or angle_deg", file=file, key=key)
        if "length_m" in d:
            length = _num(d["length_m"], f"{key}.length_m", file, kind="positive")
        else:
            length = radius * deg_to_rad(_num(d["angle_deg"], f"{key}.angle_deg", file, kind="positive"))
        return Arc(length, sign / radius)
    # clothoid
    length = _num(_require(d, "length_m", key, file), f"{key}.length_m", file, kind="positive")
    if ("radius_end_m" in d) == ("straight_end" in d):
        raise CourseError("expected exactly one of radius_end_m or straight_end", file=file, key=key)
    if "straight_end" in d:
        if d["straight_end"] is not True:
            raise CourseError(f"expected true, got {_describe(d['straight_end'])}", file=file, key=f"{key}.straight_end")
        radius = math.inf
    else:
        radius = _num(d["radius_end_m"], f"{key}.radius_end_m", file, kind="positive", allow_inf=True)
    if math.isinf(radius):
        if "turn" in d:
            raise CourseError("not allowed when the clothoid ends straight", file=file, key=f"{key}.turn")
        return Clothoid(length, 0.0)
    return Clothoid(length, _turn(d, key, file) / radius)


def _read_yaml(path: Path) -> dict:
    file = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CourseError("file not found", file=file) from None
    except OSError as e:
        raise CourseError(f"cannot read file ({e.strerror})", file=file) from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e)
        where = f"line {mark.line + 1}" if mark is not None else None
        raise CourseError(f"invalid YAML: {problem}", file=file, key=where) from None
    if not isinstance(data, dict):
        raise CourseError(f"expected a mapping at the top level, got {_describe(data)}", file=file)
    _check_keys(data, _TOP_KEYS, "", file)
    return data


def _common_kwargs(data: dict, file: str, stem: str) -> dict:
    kw: dict[str, Any] = {"source": file}
    kw["name"] = _str(data.get("name", stem), "name", file)
    kw["description"] = _str(data.get("description", ""), "description", file)
    kw["lane_width"] = _num(_require(data, "lane_width_m", "", file), "lane_width_m", file, kind="positive")
    lanes = _int(data.get("lanes", 1), "lanes", file, 1)
    kw["lanes"] = lanes
    kw["ego_lane"] = _int(data.get("ego_lane", 1), "ego_lane", file, 1, lanes)
    kw["shoulder_left"] = _num(data.get("shoulder_left_m", 0.0), "shoulder_left_m", file, kind="nonnegative")
    kw["shoulder_right"] = _num(data.get("shoulder_right_m", 0.0), "shoulder_right_m", file, kind="nonnegative")
    if "speed_kmh" in data:
        kw["speed"] = kmh_to_mps(_num(data["speed_kmh"], "speed_kmh", file, kind="positive"))
    if "max_offset_m" in data:
        kw["max_offset"] = _num(data["max_offset_m"], "max_offset_m", file, kind="positive", allow_inf=True)
    parts = data.get("parts", [])
    if not isinstance(parts, list):
        raise CourseError(f"expected a list, got {_describe(parts)}", file=file, key="parts")
    plist = []
    for i, p in enumerate(parts):
        key = f"parts[{i}]"
        if not isinstance(p, dict):
            raise CourseError(f"expected a mapping, got {_describe(p)}", file=file, key=key)
        _check_keys(p, {"name", "start_m"}, key, file)
        pname = _str(_require(p, "name", key, file), f"{key}.name", file)
        start = _num(_require(p, "start_m", key, file), f"{key}.start_m", file, kind="nonnegative")
        plist.append((pname, start))
    kw["parts"] = plist
    return kw


def _rename_part_errors(e: CourseError) -> CourseError:
    # Course reports part keys as parts[i].start; the file spells them start_m.
    if e.key and e.key.startswith("parts[") and e.key.endswith(".start"):
        return CourseError(e.detail, file=e.file, key=e.key + "_m")
    return e


def _course_from_yaml(path: Path, overrides: dict) -> Course:
    file = str(path)
    data = _read_yaml(path)
    kw = _common_kwargs(data, file, path.stem)
    has_seg, has_poly = "segments" in data, "polyline" in data
    if has_seg == has_poly:
        raise CourseError("expected exactly one of the keys segments or polyline", file=file)
    if has_poly:
        if "start" in data:
            raise CourseError("not allowed with polyline (the CSV gives absolute points)", file=file, key="start")
        csv_name = _str(data["polyline"], "polyline", file)
        csv_path = (path.parent / csv_name) if not Path(csv_name).is_absolute() else Path(csv_name)
        if "curvature_window_m" in data:
            kw["curvature_window"] = _num(data["curvature_window_m"], "curvature_window_m", file, kind="positive")
        if "straight_min_radius_m" in data:
            kw["straight_min_radius"] = _num(
                data["straight_min_radius_m"], "straight_min_radius_m", file, kind="positive", allow_inf=True
            )
        if "min_section_m" in data:
            kw["min_section"] = _num(data["min_section_m"], "min_section_m", file, kind="nonnegative")
        kw.update(overrides)
        x, y = _read_csv(csv_path)
        try:
            return Course.from_polyline(x, y, **kw)
        except CourseError as e:
            raise _rename_part_errors(e) from None
    for k in _POLY_KEYS:
        if k in data:
            raise CourseError("only allowed with polyline", file=file, key=k)
    segs = data["segments"]
    if not isinstance(segs, list) or not segs:
        raise CourseError(f"expected a non-empty list of segments, got {_describe(segs)}", file=file, key="segments")
    segments = [_parse_segment(d, f"segments[{i}]", file) for i, d in enumerate(segs)]
    start = data.get("start", {})
    if not isinstance(start, dict):
        raise CourseError(f"expected a mapping, got {_describe(start)}", file=file, key="start")
    _check_keys(start, {"x_m", "y_m", "heading_deg"}, "start", file)
    sx = _num(start.get("x_m", 0.0), "start.x_m", file)
    sy = _num(start.get("y_m", 0.0), "start.y_m", file)
    sh = deg_to_rad(_num(start.get("heading_deg", 0.0), "start.heading_deg", file))
    kw.update(overrides)
    try:
        return Course(segments, start=(sx, sy, sh), **kw)
    except CourseError as e:
        raise _rename_part_errors(e) from None


def _read_csv(path: Path) -> tuple[list[float], list[float]]:
    file = str(path)
    try:
        fh = path.open(newline="", encoding="utf-8")
    except FileNotFoundError:
        raise CourseError("file not found", file=file) from None
    except OSError as e:
        raise CourseError(f"cannot read file ({e.strerror})", file=file) from None
    with fh:
        rows = csv.reader(fh)
        header = None
        line = 0
        for row in rows:
            line = rows.line_num
            if row and any(c.strip() for c in row):
                header = [c.strip() for c in row]
                break
        if header is None:
            raise CourseError("expected a header row with columns x_m,y_m, got an empty file", file=file)
        if "x_m" not in header or "y_m" not in header:
            raise CourseError(
                f"expected columns x_m and y_m, got {','.join(header)!r}", file=file, key=f"line {line} (header)"
            )
        ix, iy = header.index("x_m"), header.index("y_m")
        xs: list[float] = []
        ys: list[float] = []
        for row in rows:
            if not row or not any(c.strip() for c in row):
                continue
            line = rows.line_num
            vals = []
            for col, idx in (("x_m", ix), ("y_m", iy)):
                if idx >= len(row):
                    raise CourseError("expected a number, got a missing value", file=file, key=f"line {line}, column {col}")
                txt = row[idx].strip()
                try:
                    v = float(txt)
                except ValueError:
                    raise CourseError(f"expected a number, got {txt!r}", file=file, key=f"line {line}, column {col}") from None
                if not math.isfinite(v):
                    raise CourseError(f"expected a finite number, got {txt!r}", file=file, key=f"line {line}, column {col}")
                vals.append(v)
            xs.append(vals[0])
            ys.append(vals[1])
    distinct = 0
    for i in range(len(xs)):
        if i == 0 or math.hypot(xs[i] - xs[i - 1], ys[i] - ys[i - 1]) >= 1e-6:
            distinct += 1
    if distinct < 2:
        raise CourseError(f"expected at least 2 distinct points, got {distinct}", file=file)
    return xs, ys


def load_course(path: str | Path, **overrides: Any) -> Course:
    """Load a course from a ``.yaml``/``.yml`` file or a ``.csv`` polyline.

    ``overrides`` are :class:`Course` keyword arguments in SI (``lane_width``,
    ``lanes``, ``ego_lane``, ``name``, ``speed`` m/s, ``max_offset``, ...); they take
    precedence over the file.  Raises :class:`CourseError` for every problem.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return _course_from_yaml(p, overrides)
    if suffix == ".csv":
        if not p.is_file():
            raise CourseError("file not found", file=str(p))
        for sib in (p.with_suffix(".yaml"), p.with_suffix(".yml")):
            if not sib.is_file():
                continue
            try:
                data = yaml.safe_load(sib.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, yaml.YAMLError):
                data = None  # an unreadable sibling is ignored: it may belong to something else
            ref = data.get("polyline") if isinstance(data, dict) else None
            if isinstance(ref, str) and (sib.parent / ref).resolve() == p.resolve():
                return _course_from_yaml(sib, overrides)
        kw: dict[str, Any] = {"name": p.stem, "source": str(p)}
        kw.update(overrides)
        x, y = _read_csv(p)
        return Course.from_polyline(x, y, **kw)
    if not p.exists():
        raise CourseError("file not found", file=str(p))
    raise CourseError(f"expected a .yaml, .yml or .csv file, got {p.suffix or 'no suffix'!r}", file=str(p))

