"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Where a point is relative to the reference line: the hinted O(1) projection.

``Course.project(x, y, hint)`` and the lane errors (every control step, 120 Hz) go through
:class:`Locator`. With ``hint`` (the station of the previous call) it walks a few pieces from
the piece that holds the hint, so a call costs the same wherever the vehicle is on the
course; the walk is compiled with mypyc in the compiled build (docs/development.md, "Compiled build":
typed fields, direct calls into the pieces, ``math.f(x)`` primitives only). Without a hint,
or when the walk gives up (:data:`MAX_WALK` pieces), the course searches globally.
Running off either end, or far away from the course, is reported in
:attr:`Projection.status`, never raised.

* ``station`` is the arc length along the reference line.  Before the start and past
  the end the point is projected onto the straight extension of the end tangent;
  ``station`` is then negative, or larger than the length, and ``offset`` is the
  signed distance from that extension (still left positive).  ``curvature`` is 0
  there (the extension is straight) and ``heading`` is the end tangent heading.
* ``status`` is ``FAR`` when ``|offset| > max_offset`` (default 50 m); ``FAR`` takes
  precedence over ``BEFORE_START``/``PAST_END``.
* Headings are wrapped to (-pi, pi].
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Final, NamedTuple

from ..core.conventions import wrap_angle
from .pieces import EPS_T, Piece


MAX_WALK: Final = 48  # pieces visited by a hinted search before falling back to the global one


class CourseStatus(IntEnum):
    """Where a projected point is: on the course, before its start, past its end, or far off."""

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

    def __init__(self, pieces: list[Piece], max_offset: float) -> None:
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
        found, st, off, h, k, code = self.walk(x, y, lo - 1 if lo > 1 else 0, MAX_WALK)
        mo = self.max_offset
        if found and not -mo <= off <= mo:
            code = _C_FAR
        return found, st, off, h, k, code

    def project(self, x: float, y: float, hint: float) -> Projection | None:
        """:meth:`Course.project` by :meth:`search`; None when that finds nothing."""
        found, st, off, h, k, code = self.search(x, y, hint)
        if not found:
            return None
        return Projection(station=st, offset=off, heading=h, curvature=k, status=STATUS_BY_CODE[code])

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
            if t < -EPS_T:
                if i == 0:
                    return self.before(x, y)
                if came == 1:
                    return self.junction(x, y, i)
                i -= 1
                came = -1
                continue
            if t > length + EPS_T:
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

