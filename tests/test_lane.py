"""Look-ahead points and lane errors (hgs_runtime/core/lane.py, docs/design.md "Where each rule
lives": "look-ahead points, lane errors"), and the lane phase that tracks them sample by sample.

The hairpin below has two antiparallel straights 10 m apart, so a point 6 m left of the first
one is only 4 m from the second: the global projection takes the nearer branch, a hinted one
the branch its hint is on. That is what tells the hints apart."""

from __future__ import annotations

import math

import pytest

from hgs_runtime.course import CourseStatus
from hgs_runtime.course.geometry import Arc, Course, Straight
from hgs_runtime.core.feeds import VehicleSample
from hgs_runtime.core.guidance import Differentiator
from hgs_runtime.core.lane import NO_LANE_ERRORS, Lane, LaneConfig, LaneHints, lane_errors, track_lane

HAIRPIN = Course([Straight(100.0), Arc(5.0 * math.pi, 0.2), Straight(100.0)])  # back along y = 10
B0 = 100.0 + 5.0 * math.pi  # station where the second straight begins (at x = 100)
T_NEAR, T_FAR = 0.3, 0.7


def _b(x: float) -> float:
    """Station on the second straight at ``x``."""
    return B0 + 100.0 - x


def _at_6m(hints: LaneHints):
    # vehicle (50, 6) moving along +x at 10 m/s: near point (53, 6), far point (57, 6)
    return lane_errors(HAIRPIN, 50.0, 6.0, 0.0, 10.0, T_NEAR, T_FAR, hints)


def test_with_hints_each_projection_stays_on_its_branch():
    """"Each projection keeps its own station hint": from its hint the walk keeps to the
    branch the point was on, though another branch is nearer."""
    e = _at_6m(LaneHints(vehicle=50.0, near=53.0, far=57.0))
    assert (e.station, e.lateral_offset, e.path_heading, e.curvature) == (50.0, 6.0, 0.0, 0.0)
    assert (e.e_y, e.e_theta, e.status) == (-6.0, 0.0, CourseStatus.ON_COURSE)
    assert (e.hints.vehicle, e.hints.near, e.hints.far) == (50.0, 53.0, 57.0)


def test_without_hints_every_point_is_projected_globally():
    e = _at_6m(LaneHints())
    assert e.station == pytest.approx(_b(50.0)) and e.lateral_offset == pytest.approx(4.0)
    assert e.e_y == pytest.approx(-4.0) and e.e_theta == pytest.approx(math.pi)
    assert (e.hints.near, e.hints.far) == (pytest.approx(_b(53.0)), pytest.approx(_b(57.0)))


def test_a_point_without_a_hint_of_its_own_starts_from_the_point_before_it():
    """No near hint: the near point's search starts at the vehicle's station; no far hint:
    the far point's at the near point's."""
    e = _at_6m(LaneHints(vehicle=50.0))
    assert (e.e_y, e.e_theta) == (-6.0, 0.0)
    assert (e.hints.vehicle, e.hints.near, e.hints.far) == (50.0, 53.0, 57.0)
    e = _at_6m(LaneHints(vehicle=50.0, near=_b(53.0)))  # the near point on the other branch
    assert e.station == 50.0 and e.e_y == pytest.approx(-4.0) and e.e_theta == pytest.approx(math.pi)
    assert e.hints.far == pytest.approx(_b(57.0))  # the far point followed it there


def test_the_far_point_follows_its_own_hint_round_a_bend():
    """The far point that has gone round the hairpin stays on the branch it followed."""
    e = _at_6m(LaneHints(vehicle=50.0, near=53.0, far=_b(57.0)))
    assert (e.station, e.e_y) == (50.0, -6.0)
    assert e.e_theta == pytest.approx(math.pi) and e.hints.far == pytest.approx(_b(57.0))
    assert e.hints.near == 53.0


def test_a_hinted_result_far_off_the_course_asks_the_global_search():
    """A vehicle that jumped (a simulator reset): the local result is FAR, the course's global
    search finds where it is."""
    course = Course([Straight(100.0), Arc(5.0 * math.pi, 0.2), Straight(100.0)], max_offset=3.0)
    e = lane_errors(course, 50.0, 10.0, 0.0, 10.0, T_NEAR, T_FAR, LaneHints(vehicle=50.0, near=53.0, far=57.0))
    assert e.station == pytest.approx(_b(50.0)) and e.lateral_offset == pytest.approx(0.0, abs=1e-9)
    assert e.status is CourseStatus.ON_COURSE
    assert (e.hints.near, e.hints.far) == (pytest.approx(_b(53.0)), pytest.approx(_b(57.0)))


def test_the_look_ahead_points_lie_along_chi_at_the_current_speed():
    """P = (x, y) + v·t·(cos χ, sin χ), on a straight laid at 0.5 rad: e_y is minus the near
    point's offset, the far point's station is in its hint, e_θ the tangent minus χ."""
    h0 = 0.5
    course = Course([Straight(300.0)], start=(0.0, 0.0, h0))
    x, y, chi, v = 40.0, 30.0, 0.8, 12.0

    def station_offset(px: float, py: float) -> tuple[float, float]:
        return px * math.cos(h0) + py * math.sin(h0), py * math.cos(h0) - px * math.sin(h0)

    e = lane_errors(course, x, y, chi, v, T_NEAR, T_FAR, LaneHints())
    sv, ov = station_offset(x, y)
    sn, on = station_offset(x + v * T_NEAR * math.cos(chi), y + v * T_NEAR * math.sin(chi))
    sf, _ = station_offset(x + v * T_FAR * math.cos(chi), y + v * T_FAR * math.sin(chi))
    assert e.station == pytest.approx(sv) and e.lateral_offset == pytest.approx(ov)
    assert e.e_y == pytest.approx(-on) and e.e_theta == pytest.approx(h0 - chi)
    assert e.path_heading == pytest.approx(h0) and e.curvature == 0.0
    assert (e.hints.vehicle, e.hints.near, e.hints.far) == (pytest.approx(sv), pytest.approx(sn), pytest.approx(sf))


def test_the_curvature_is_the_one_at_the_vehicle():
    e = lane_errors(HAIRPIN, 95.0, 0.0, 0.0, 10.0, T_NEAR, T_FAR, LaneHints())  # far point in the bend
    assert e.curvature == 0.0
    e = lane_errors(HAIRPIN, 105.0, 5.0, math.pi / 2, 1.0, T_NEAR, T_FAR, LaneHints())
    assert e.curvature == pytest.approx(0.2) and e.station == pytest.approx(100.0 + 2.5 * math.pi)


@pytest.mark.parametrize("station, expected", [
    (40.0, CourseStatus.ON_COURSE),
    (96.0, CourseStatus.PAST_END),  # vehicle and near point on the course, the far point past its end
    (98.0, CourseStatus.PAST_END),  # the near point past the end too
    (-1.0, CourseStatus.BEFORE_START),  # the vehicle before the start, its look-ahead points on the course
])
def test_the_status_is_the_first_of_vehicle_near_and_far_that_is_not_on_course(station, expected):
    course = Course([Straight(100.0)])
    e = lane_errors(course, station, 0.0, 0.0, 10.0, T_NEAR, T_FAR, LaneHints())
    assert e.status is expected


def test_the_vehicles_own_status_comes_first():
    course = Course([Straight(5.0)])
    e = lane_errors(course, -1.0, 0.0, 0.0, 10.0, T_NEAR, T_FAR, LaneHints())  # near on, far past the end
    assert e.status is CourseStatus.BEFORE_START


# -- the lane phase ----------------------------------------------------------------------

STRAIGHT = Course([Straight(500.0)])
TAU, MAX_DT = 0.375, 0.25


def _cfg(use_sideslip: bool = True) -> LaneConfig:
    return LaneConfig(t_near=T_NEAR, t_far=T_FAR, use_sideslip=use_sideslip, diff_tau=TAU, diff_max_dt=MAX_DT)


def _vehicle(x: float = 50.0, y: float = 0.5, yaw: float = 0.0, speed: float = 0.0,
             sideslip: float = 0.0) -> VehicleSample:
    return VehicleSample(x=x, y=y, yaw=yaw, speed=speed, yaw_rate=0.0, sideslip=sideslip, turn_signal=0,
                         sequence=1)


def test_between_samples_the_lane_errors_are_held():
    lane = track_lane(_cfg(), STRAIGHT, Lane(), _vehicle(), True, False, 1.0)
    assert track_lane(_cfg(), STRAIGHT, lane, _vehicle(y=2.0), False, False, 1.125) is lane
    assert track_lane(_cfg(), STRAIGHT, lane, None, True, False, 1.125) is lane
    assert track_lane(_cfg(), STRAIGHT, lane, None, False, False, 1.125) is lane


def test_a_new_sample_gives_the_errors_and_their_filtered_derivatives():
    """e_y and e_θ of each new sample, their derivatives by the filter (the plain difference
    for e_y, the wrapped one for e_θ), the hints carried on to the next sample."""
    cfg = _cfg(use_sideslip=False)
    first = track_lane(cfg, STRAIGHT, Lane(), _vehicle(y=0.5, yaw=0.25), True, False, 1.0)
    assert first.errors.e_y == -0.5 and first.errors.e_theta == -0.25
    assert first.d_y.primed and first.d_y.derivative == 0.0 and first.d_theta.primed
    second = track_lane(cfg, STRAIGHT, first, _vehicle(y=1.0, yaw=0.5), True, False, 1.125)
    assert second.errors.e_y == -1.0 and second.errors.e_theta == -0.5
    assert second.d_y.derivative == pytest.approx(0.25 * -0.5 / 0.125)  # alpha = 0.125 / (0.375 + 0.125)
    assert second.d_theta.derivative == pytest.approx(0.25 * -0.25 / 0.125)
    assert second.errors.hints.vehicle == 50.0
    late = track_lane(cfg, STRAIGHT, second, _vehicle(y=2.0, yaw=0.5), True, False, 1.5)  # a gap > max_dt
    assert late.d_y.derivative == 0.0 and late.d_y.time == 1.5


def test_the_heading_errors_derivative_is_taken_the_short_way_round():
    """A vehicle heading against the course: e_θ jumps from -π + 0.01 to π - 0.01, a change of
    -0.02 rad, not 2π - 0.02."""
    cfg = _cfg(use_sideslip=False)
    lane = track_lane(cfg, STRAIGHT, Lane(), _vehicle(yaw=math.pi - 0.01), True, False, 1.0)
    lane = track_lane(cfg, STRAIGHT, lane, _vehicle(yaw=-math.pi + 0.01), True, False, 1.125)
    assert lane.errors.e_theta == pytest.approx(math.pi - 0.01)
    assert lane.d_theta.derivative == pytest.approx(0.25 * -0.02 / 0.125)


@pytest.mark.parametrize("use_sideslip, mapped, chi", [
    (True, True, 0.25 + 0.125), (True, False, 0.25), (False, True, 0.25), (False, False, 0.25)])
def test_the_movement_direction_is_yaw_plus_sideslip_only_when_asked_and_sent(use_sideslip, mapped, chi):
    lane = track_lane(_cfg(use_sideslip), STRAIGHT, Lane(), _vehicle(yaw=0.25, sideslip=0.125, speed=10.0), True,
                      mapped, 1.0)
    assert lane.errors.e_theta == pytest.approx(-chi)
    assert lane.errors.e_y == pytest.approx(-(0.5 + 10.0 * T_NEAR * math.sin(chi)))


def test_the_lane_phase_starts_with_no_errors_and_unprimed_filters():
    lane = Lane()
    assert lane.errors is NO_LANE_ERRORS and lane.errors.hints.vehicle is None
    assert not lane.d_y.primed and not lane.d_theta.primed
    d = Differentiator(value=1.0, time=2.0, derivative=3.0, primed=True)
    kept = Lane(errors=NO_LANE_ERRORS, d_y=d, d_theta=d)
    assert kept.d_y is d and kept.d_theta is d
