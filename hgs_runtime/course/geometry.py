"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The reference line of a course: its pieces, lane layout, sections and parts.

The *reference line* is the centreline of the ego lane: the target trajectory of the
guidance law (thesis sec. 2.3.2, 4.3.1.3).  A :class:`Course` is built either from a
list of geometric segments (:class:`Straight`, :class:`Arc`, :class:`Clothoid`) or from a
polyline exported by a driving simulator (:meth:`Course.from_polyline`).  Everything
inside is SI and follows :mod:`hgs_runtime.core.conventions` (x forward, y left, heading CCW
positive, curvature positive for a left bend, lateral offset positive to the LEFT of the
reference line).  Projections go through the course's :class:`~.locator.Locator`.

* A clothoid's curvature varies linearly from the end curvature of the previous segment
  (0 at the course start) to its own end curvature (see :mod:`.pieces` for the geometry).
* A polyline's station is the cumulative chord length.  Vertex headings come from the
  central difference ``P[i+1] - P[i-1]`` (exact on a uniformly sampled circle); the end
  vertices use the circle property ``h0 = 2*chord_heading - h1``.  Curvature is the
  heading difference over a window of ``curvature_window`` metres (default 5 m) centred on
  each vertex; ``pose_at(station)`` plus ``offset`` times the normal gives back the point.
* Headings returned by ``pose_at``/``project`` are wrapped to (-pi, pi]; ``sample()``
  returns a continuous (unwrapped) heading for plots.

Sections, parts and lanes
-------------------------
``sections()`` lists ``Section(kind, start_s, end_s, curvature)``: ``"straight"``,
``"curve"`` (arc) or ``"transition"`` (clothoid); consecutive straights, and
consecutive arcs of equal curvature, are merged.  For a polyline, vertices with a
radius above ``straight_min_radius`` are straight, the others curve (split by sign);
at the ends of a curve run, the stretch whose |curvature| is below 90 % of the run's
median is a transition; runs shorter than ``min_section`` join their neighbour.
``parts`` name stretches such as study III's part 1..6.
``boundary_offsets()`` gives the offsets of the ego-lane markings, the outer lane
markings and the shoulder edges; ``lane_at(offset)`` / ``lane_center_offset(lane)``
convert between offsets and 1-based lane numbers (counted from the left edge).

Bad arguments raise :class:`~.checks.CourseError` naming the argument
(``segments[1].length: expected a positive number, got -1``).

This module is compiled with mypyc in the compiled build; :class:`Course` stays an
ordinary Python class there (the pieces and the locator are the native part).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import Any, Iterable, NamedTuple, Sequence

import numpy as np
from mypy_extensions import mypyc_attr

from ..core.conventions import wrap_angle
from ..values import Description
from .validation import CourseError, check_int, check_number, check_str
from .locator import MAX_WALK, STATUS_BY_CODE, CourseStatus, Found, Locator, Projection
from .pieces import EPS_T, EdgePiece, Piece, StraightPiece, arc_maker, clothoid_maker, split_into_pieces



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
        raise CourseError(None, "turn", "'left' or 'right'", turn)
    if math.isinf(radius):
        return 0.0
    if not radius > 0.0:
        raise CourseError(None, "radius", "a positive number", radius)
    return (1.0 if turn == "left" else -1.0) / radius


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
    :class:`Clothoid`), :meth:`Course.from_polyline` or
    :func:`~hgs_runtime.configuration.course_file.load_course` (a ``.yaml`` course or a ``.csv`` polyline).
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
            raise CourseError(source, "segments", "a non-empty list of segments", segments)
        if len(start) != 3:
            raise CourseError(source, "start", "(x, y, heading)", start)
        x, y, h = (check_number(v, f"start[{i}]", source) for i, v in enumerate(start))
        pieces: list[Piece] = []
        raw_sections: list[Section] = []
        s = 0.0
        k_prev = 0.0
        for i, seg in enumerate(segments):
            new, section, k_prev = _segment_pieces(seg, f"segments[{i}]", source, s, x, y, h, k_prev)
            pieces.extend(new)
            raw_sections.append(section)
            last = new[-1]
            x, y, h = last.x1, last.y1, last.h1
            s = section.end_s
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
        curvature_window = check_number(curvature_window, "curvature_window", source, kind="positive")
        straight_min_radius = check_number(straight_min_radius, "straight_min_radius", source, kind="positive",
                                           allow_inf=True)
        min_section = check_number(min_section, "min_section", source, kind="nonnegative")
        px, py = _distinct_points(x, y, source)
        X, Y, st, hv, kv = _vertex_frames(px, py, curvature_window)
        stl = st.tolist()
        hvl = hv.tolist()
        kvl = kv.tolist()
        pieces: list[Piece] = [
            EdgePiece(stl[i], stl[i + 1] - stl[i], px[i], py[i], px[i + 1], py[i + 1], hvl[i], hvl[i + 1], kvl[i],
                      kvl[i + 1])
            for i in range(len(px) - 1)
        ]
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

    # -- shared set-up ------------------------------------------------------------

    def _setup(
        self,
        pieces: list[Piece],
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
        self.name = check_str(name, "name", source)
        self.description = check_str(description, "description", source)
        self.lane_width = check_number(lane_width, "lane_width", source, kind="positive")
        self.lanes = check_int(lanes, "lanes", source, 1)
        self.ego_lane = check_int(ego_lane, "ego_lane", source, 1, self.lanes)
        self.shoulder_left = check_number(shoulder_left, "shoulder_left", source, kind="nonnegative")
        self.shoulder_right = check_number(shoulder_right, "shoulder_right", source, kind="nonnegative")
        self.speed = None if speed is None else check_number(speed, "speed", source, kind="positive")
        self.max_offset = check_number(max_offset, "max_offset", source, kind="positive", allow_inf=True)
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
        self.parts: tuple[Part, ...] = _parts(parts, self.length, source)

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
        return Pose(x=x, y=y, heading=wrap_angle(h), curvature=k)

    def project(self, x: float, y: float, hint: float | None = None) -> Projection:
        """Project a point onto the reference line.  Pass the previous ``station`` as
        ``hint`` for the O(1) local search; without it the whole course is searched.
        A NaN coordinate gives NaN fields with status FAR."""
        if x != x or y != y:
            return Projection(station=math.nan, offset=math.nan, heading=math.nan, curvature=math.nan,
                              status=CourseStatus.FAR)
        if hint is not None:
            pr = self.locator.project(x, y, hint)
            if pr is not None:
                return pr
        st, off, h, k, status = self._global(x, y)
        mo = self.max_offset
        if not -mo <= off <= mo:
            status = CourseStatus.FAR
        return Projection(station=st, offset=off, heading=h, curvature=k, status=status)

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
            r = self._walk(x, y, i, 4 * MAX_WALK)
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
            if t < -EPS_T:
                if i == 0:
                    cand = self._before(x, y)
                else:
                    cand = None
            elif t > p.length + EPS_T:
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
        ds = check_number(ds, "ds", None, kind="positive")
        n = int(math.floor(self.length / ds))
        s = np.arange(n + 1) * ds
        if self.length - s[-1] > 1e-9:
            s = np.append(s, self.length)
        out = np.array([self.pose_at(float(v))[:3] for v in s])
        return s, out[:, 0], out[:, 1], np.unwrap(out[:, 2])


def _segment_pieces(seg: Any, key: str, source: str | None, s: float, x: float, y: float, h: float,
                    k_prev: float) -> tuple[list[Piece], Section, float]:
    """The pieces of one segment starting at station ``s``, pose (x, y, h) and curvature
    ``k_prev``; its section; its end curvature."""
    if not isinstance(seg, (Straight, Arc, Clothoid)):
        raise CourseError(source, key, "a Straight, Arc or Clothoid", Description(f"a {type(seg).__name__}"))
    L = check_number(seg.length, key + ".length", source, kind="positive")
    if isinstance(seg, Straight):
        return [StraightPiece(s, L, x, y, h)], Section("straight", s, s + L, 0.0), 0.0
    if isinstance(seg, Arc):
        k = check_number(seg.curvature, key + ".curvature", source)
        if k == 0.0:
            raise CourseError(source, key + ".curvature", "a non-zero curvature (use Straight)", k)
        return split_into_pieces(L, abs(k), arc_maker(k), s, x, y, h), Section("curve", s, s + L, k), k
    k1 = check_number(seg.end_curvature, key + ".end_curvature", source)
    k0 = k_prev
    rate = (k1 - k0) / L
    new = split_into_pieces(L, max(abs(k0), abs(k1)), clothoid_maker(k0, rate), s, x, y, h)
    kc = k1 if abs(k1) >= abs(k0) else k0
    return new, Section("transition", s, s + L, kc), k1


def _distinct_points(x: Sequence[float], y: Sequence[float], source: str | None) -> tuple[list[float], list[float]]:
    """The polyline's points as floats, consecutive duplicates (closer than 1 um) dropped."""
    xs = [float(v) for v in x]
    ys = [float(v) for v in y]
    if len(xs) != len(ys):
        raise CourseError(source, "", "x and y of equal length", Description(f"{len(xs)} and {len(ys)}"))
    for i, (a, b) in enumerate(zip(xs, ys)):
        if not (math.isfinite(a) and math.isfinite(b)):
            raise CourseError(source, f"point {i}", "finite coordinates", Description(f"({a}, {b})"))
    px: list[float] = []
    py: list[float] = []
    for a, b in zip(xs, ys):
        if px and math.hypot(a - px[-1], b - py[-1]) < 1e-6:
            continue
        px.append(a)
        py.append(b)
    if len(px) < 2:
        raise CourseError(source, "", "at least 2 distinct points", len(px))
    return px, py


def _vertex_frames(px: list[float], py: list[float], curvature_window: float):
    """(X, Y, station, heading, curvature) at the polyline's vertices, as arrays."""
    n = len(px)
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
    return X, Y, st, hv, kv


def _parts(parts: Iterable[tuple[str, float]], length: float, source: str | None) -> tuple[Part, ...]:
    """The named parts from (name, start station) pairs: stations strictly increasing and
    below ``length``, names unique; each part ends where the next one starts."""
    plist: list[Part] = []
    for i, item in enumerate(list(parts)):
        try:
            pname, pstart = item
        except (TypeError, ValueError):
            raise CourseError(source, f"parts[{i}]", "(name, start station)", item) from None
        pname = check_str(pname, f"parts[{i}].name", source)
        pstart = check_number(pstart, f"parts[{i}].start", source, kind="nonnegative")
        if pstart >= length:
            raise CourseError(source, f"parts[{i}].start", f"a station below the course length ({length:g} m)",
                              pstart)
        if plist and pstart <= plist[-1].start_s:
            raise CourseError(source, f"parts[{i}].start",
                              f"a start after the previous part's ({plist[-1].start_s:g} m)", pstart)
        if any(pp.name == pname for pp in plist):
            raise CourseError(source, f"parts[{i}].name", "a unique part name",
                              Description(f"{pname!r} twice"))
        plist.append(Part(pname, pstart, length))
    for i in range(len(plist) - 1):
        plist[i] = plist[i]._replace(end_s=plist[i + 1].start_s)
    return tuple(plist)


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
    stations = [float(v) for v in st]  # stations[i] of vertex i; a run ending at n ends at the length
    stations.append(stations[-1])
    lab = np.where(np.abs(k) < k_straight, 0, np.sign(k)).astype(int)
    runs = _merge_short_runs(_label_runs(lab), stations, min_len)
    out: list[Section] = []
    for label, a, b in runs:
        if label == 0:
            out.append(Section("straight", stations[a], stations[b], 0.0))
        else:
            out.extend(_curve_run_sections(k[a:b], a, b, stations, min_len))
    return out


def _label_runs(lab: np.ndarray) -> list[list[int]]:
    """Runs of equal label as [label, first vertex, end vertex (exclusive)]."""
    n = len(lab)
    runs: list[list[int]] = []
    i0 = 0
    for i in range(1, n + 1):
        if i == n or lab[i] != lab[i0]:
            runs.append([int(lab[i0]), i0, i])
            i0 = i
    return runs


def _merge_short_runs(runs: list[list[int]], stations: list[float], min_len: float) -> list[list[int]]:
    """Runs shorter than ``min_len`` merged into a neighbour, and neighbours that then share a
    label joined, until nothing changes."""
    changed = True
    while changed and len(runs) > 1:
        changed = False
        for j, r in enumerate(runs):
            if stations[r[2]] - stations[r[1]] < min_len:
                if j > 0:
                    runs[j - 1][2] = r[2]
                else:
                    runs[1][1] = r[1]
                del runs[j]
                changed = True
                break
        j = 1
        while j < len(runs):
            if runs[j][0] == runs[j - 1][0]:
                runs[j - 1][2] = runs[j][2]
                del runs[j]
                changed = True
            else:
                j += 1
    return runs


def _curve_run_sections(kk: np.ndarray, a: int, b: int, stations: list[float], min_len: float) -> list[Section]:
    """A curve run from vertex ``a`` to ``b`` (curvatures ``kk``): the stretch at 90 % of its
    median curvature or more is the curve, the ends below it (if ``min_len`` long) transitions."""
    plateau = float(np.median(kk))
    strong = np.nonzero(np.abs(kk) >= 0.9 * abs(plateau))[0]
    ia = a + int(strong[0]) if len(strong) else a
    ib = a + int(strong[-1]) + 1 if len(strong) else b
    s_a, s_ia, s_ib, s_b = stations[a], stations[ia], stations[ib], stations[b]
    if s_ia - s_a < min_len:
        s_ia = s_a
    if s_b - s_ib < min_len:
        s_ib = s_b
    out: list[Section] = []
    if s_ia > s_a:
        out.append(Section("transition", s_a, s_ia, plateau))
    out.append(Section("curve", s_ia, s_ib, plateau))
    if s_b > s_ib:
        out.append(Section("transition", s_ib, s_b, plateau))
    return out
