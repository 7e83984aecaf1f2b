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
from .course import Course, CourseStatus, Projection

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


def _project(course: Course, x: float, y: float, hint: float | None) -> Projection:
    """Hinted projection; a FAR result with a hint (the vehicle jumped, e.g. a simulator reset)
    is checked once by a global search."""
    if hint is not None:
        pr = course.locator.project(x, y, hint)  # the compiled local search, without the method call
        if pr is None:
            pr = course.project(x, y, hint)
        if pr.status == _FAR:
            pr = course.project(x, y, None)
        return pr
    return course.project(x, y, None)


def lane_errors(course: Course, x: float, y: float, chi: float, speed: float,
                t_near: float, t_far: float, hints: LaneHints) -> LaneErrors:
    c, s = math.cos(chi), math.sin(chi)
    pv = _project(course, x, y, hints.vehicle)
    dn = speed * t_near
    pn = _project(course, x + dn * c, y + dn * s, hints.near if hints.near is not None else pv.station)
    df = speed * t_far
    pf = _project(course, x + df * c, y + df * s, hints.far if hints.far is not None else pn.station)
    status: CourseStatus = pv.status or pn.status or pf.status  # the first that is not ON_COURSE (0)
    return _tnew(LaneErrors, (
        lateral_error_from_offset(pn.offset),
        heading_error(pf.heading, chi),
        pv.station,
        pv.offset,
        pv.heading,
        pv.curvature,
        status,
        _tnew(LaneHints, (pv.station, pn.station, pf.station)),
    ))
