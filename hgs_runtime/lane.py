"""Lane errors at the near and far look-ahead points.

Both points are predicted along the vehicle's movement direction ``chi`` (yaw, or
yaw plus sideslip when the simulator sends it), ``t_near`` and ``t_far`` seconds
ahead at the current speed:

    P_near = (x, y) + v·t_near·(cos chi, sin chi)
    P_far  = (x, y) + v·t_far ·(cos chi, sin chi)

* ``e_y``: signed distance from ``P_near`` to the centreline (positive when the
  centreline lies to the left), i.e. minus the lateral offset of ``P_near``.
* ``e_theta``: tangent direction of the centreline at the projection of ``P_far``
  minus ``chi``, wrapped to (-pi, pi]. (The thesis' "angle between the movement
  direction and the target trajectory at the far point", read as the tangent, not
  the line of sight, which destabilises the slow-reacting driver.)

Each projection keeps its own station hint, so a cycle costs three O(1) lookups.
"""

from __future__ import annotations

import math
from typing import Final, NamedTuple

from .conventions import heading_error, lateral_error_from_offset
from .course import STATUS_BY_CODE, Course, CourseStatus, Locator

_tnew: Final = tuple.__new__  # hot-path named tuples without their interpreted __new__ (see guidance.py)


class LaneHints(NamedTuple):
    vehicle: float | None = None
    near: float | None = None
    far: float | None = None


class LaneErrors(NamedTuple):
    e_y: float
    e_theta: float
    station: float  # vehicle centre
    lateral_offset: float  # vehicle centre, + left of the centreline
    path_heading: float  # centreline tangent at the vehicle
    curvature: float  # centreline curvature at the vehicle
    status: CourseStatus  # of the vehicle centre (worst of the three); an enum member, never a bare int
    hints: LaneHints


_FAR: Final = 3  # CourseStatus.FAR
_NAN: Final = math.nan


def _point(course: Course, loc: Locator, x: float, y: float,
           hint: float | None) -> tuple[float, float, float, float, int]:
    """(station, offset, heading, curvature, status value) of a point: the hinted local search,
    or the course's global one without a hint, when that finds nothing, or when the local
    result is FAR (the vehicle jumped, e.g. a simulator reset) -- as ``course.project``."""
    if hint is not None:
        found, st, off, h, k, code = loc.search(x, y, hint)
        if found and code != _FAR:
            return st, off, h, k, code
    pr = course.project(x, y, None)
    return pr.station, pr.offset, pr.heading, pr.curvature, int(pr.status)


def lane_errors(course: Course, x: float, y: float, chi: float, speed: float,
                t_near: float, t_far: float, hints: LaneHints) -> LaneErrors:
    hv, hn, hf = hints
    e_y, e_theta, sv, ov, headv, kv, code, sn, sf = lane_error_values(
        course, x, y, chi, speed, t_near, t_far,
        hv if hv is not None else _NAN, hn if hn is not None else _NAN, hf if hf is not None else _NAN)
    return _tnew(LaneErrors, (e_y, e_theta, sv, ov, headv, kv, STATUS_BY_CODE[code],
                              _tnew(LaneHints, (sv, sn, sf))))


def lane_error_values(course: Course, x: float, y: float, chi: float, speed: float, t_near: float,
                      t_far: float, hint_vehicle: float, hint_near: float, hint_far: float
                      ) -> tuple[float, float, float, float, float, float, int, float, float]:
    """:func:`lane_errors` as plain values, hints NaN for none: ``(e_y, e_theta, station,
    lateral_offset, path_heading, curvature, status value, near station, far station)``;
    the vehicle's station is its next vehicle hint. (One tuple of fixed types: the compiled
    build returns it unboxed, so the step and the driver make no objects for it.)"""
    loc: Locator = course.locator
    c, s = math.cos(chi), math.sin(chi)
    sv, ov, hv, kv, cv = _point(course, loc, x, y, hint_vehicle if hint_vehicle == hint_vehicle else None)
    dn = speed * t_near
    sn, on, _, _, cn = _point(course, loc, x + dn * c, y + dn * s, hint_near if hint_near == hint_near else sv)
    df = speed * t_far
    sf, _, hf, _, cf = _point(course, loc, x + df * c, y + df * s, hint_far if hint_far == hint_far else sn)
    code = cv or cn or cf  # the first that is not ON_COURSE (0)
    return lateral_error_from_offset(on), heading_error(hf, chi), sv, ov, hv, kv, code, sn, sf
