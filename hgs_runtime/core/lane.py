"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Lane errors at the near and far look-ahead points.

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

:func:`track_lane` is the step's lane phase: on each new vehicle sample it computes the
lane errors and their filtered derivatives (:mod:`hgs_runtime.core.guidance`); between samples
they are held.
"""

from __future__ import annotations

import math
from typing import Final

from .conventions import heading_error, lateral_error_from_offset
from ..course import STATUS_BY_CODE, Course, CourseStatus, Locator
from .feeds import VehicleSample
from .guidance import Differentiator, differentiate

_FAR: Final = 3  # CourseStatus.FAR


class LaneHints:
    """The stations of the last projections (None: none yet), where the next ones start."""

    def __init__(self, *, vehicle: float | None = None, near: float | None = None,
                 far: float | None = None) -> None:
        self.vehicle: Final = vehicle
        self.near: Final = near
        self.far: Final = far


class LaneErrors:
    """The lane errors of one vehicle sample, and where the vehicle is on the course."""

    def __init__(self, *, e_y: float, e_theta: float, station: float, lateral_offset: float,
                 path_heading: float, curvature: float, status: CourseStatus, hints: LaneHints) -> None:
        self.e_y: Final = e_y  # m, + when the centreline is to the left of the near point
        self.e_theta: Final = e_theta  # rad, far-point tangent minus chi
        self.station: Final = station  # m, vehicle centre along the centreline
        self.lateral_offset: Final = lateral_offset  # m, vehicle centre, + left of the centreline
        self.path_heading: Final = path_heading  # rad, centreline tangent at the vehicle
        self.curvature: Final = curvature  # 1/m, at the vehicle
        self.status: Final = status  # of the worst of the three points (an enum member, never a bare int)
        self.hints: Final = hints  # for the next sample's projections


NO_LANE_ERRORS: Final = LaneErrors(e_y=0.0, e_theta=0.0, station=0.0, lateral_offset=0.0, path_heading=0.0,
                                   curvature=0.0, status=CourseStatus.ON_COURSE, hints=LaneHints())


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


def lane_errors(course: Course, x: float, y: float, chi: float, speed: float, t_near: float, t_far: float,
                hints: LaneHints) -> LaneErrors:
    """The lane errors of a vehicle at (x, y) moving along ``chi`` at ``speed``."""
    loc: Locator = course.locator
    c, s = math.cos(chi), math.sin(chi)
    sv, ov, hv, kv, cv = _point(course, loc, x, y, hints.vehicle)
    dn = speed * t_near
    near_hint = hints.near if hints.near is not None else sv
    sn, on, _, _, cn = _point(course, loc, x + dn * c, y + dn * s, near_hint)
    df = speed * t_far
    far_hint = hints.far if hints.far is not None else sn
    sf, _, hf, _, cf = _point(course, loc, x + df * c, y + df * s, far_hint)
    code = cv or cn or cf  # the first that is not ON_COURSE (0)
    return LaneErrors(e_y=lateral_error_from_offset(on), e_theta=heading_error(hf, chi), station=sv,
                      lateral_offset=ov, path_heading=hv, curvature=kv, status=STATUS_BY_CODE[code],
                      hints=LaneHints(vehicle=sv, near=sn, far=sf))


# ---------------------------------------------------------------------------
# the step's lane phase


class LaneConfig:
    """The lane phase's tunables (config ``lane_errors`` and ``guidance``)."""

    def __init__(self, *, t_near: float, t_far: float, use_sideslip: bool, diff_tau: float,
                 diff_max_dt: float) -> None:
        self.t_near: Final = t_near  # s
        self.t_far: Final = t_far  # s
        self.use_sideslip: Final = use_sideslip  # chi = yaw + sideslip (else yaw)
        self.diff_tau: Final = diff_tau  # s, the differentiator's time constant
        self.diff_max_dt: Final = diff_max_dt  # s, a longer gap restarts it


class Lane:
    """The lane phase's state: the last lane errors and their derivatives."""

    def __init__(self, *, errors: LaneErrors = NO_LANE_ERRORS, d_y: Differentiator = Differentiator(),
                 d_theta: Differentiator = Differentiator()) -> None:
        self.errors: Final = errors
        self.d_y: Final = d_y  # of e_y: derivative in m/s
        self.d_theta: Final = d_theta  # of e_theta: derivative in rad/s


def track_lane(cfg: LaneConfig, course: Course, lane: Lane, vehicle: VehicleSample | None, new_sample: bool,
               sideslip_mapped: bool, t: float) -> Lane:
    """The lane errors of a new vehicle sample (held between samples); the movement
    direction is yaw + sideslip when the config asks for it and the simulator sends it."""
    if not new_sample or vehicle is None:
        return lane
    chi = vehicle.yaw + vehicle.sideslip if cfg.use_sideslip and sideslip_mapped else vehicle.yaw
    errors = lane_errors(course, vehicle.x, vehicle.y, chi, vehicle.speed, cfg.t_near, cfg.t_far,
                         lane.errors.hints)
    return Lane(errors=errors,
                d_y=differentiate(lane.d_y, errors.e_y, t, cfg.diff_tau, cfg.diff_max_dt),
                d_theta=differentiate(lane.d_theta, errors.e_theta, t, cfg.diff_tau, cfg.diff_max_dt,
                                      angular=True))
