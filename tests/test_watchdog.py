"""The watchdog's conditions (hgs_runtime/core/watchdog.py): each fault condition and its edge, the
priorities between them, the inhibits and the lane change, the verdict's fields, and through the
step the deadline-miss window and a feed that never speaks. The feeds are made by hand for each
case, with a config of round numbers, so every edge is hit exactly. Each test states the rule it
holds."""

from __future__ import annotations

import math

import pytest

from hgs_runtime.course import CourseStatus
from hgs_runtime.core.feeds import Drained, Feed, Feeds, SteeringSample, VehicleFeed, VehicleSample
from hgs_runtime.core.lane import NO_LANE_ERRORS, LaneErrors
from hgs_runtime.core.supervisor import Fault, Inhibit, State
from hgs_runtime.core.watchdog import WatchdogConfig, find_fault, find_inhibit, recent_misses, watch

from stepkit import ControlValues, Rig

T = 10.0  # s, the cycle's time
HALF = 1.75  # m, half the lane width
READY, FAULTY, NOT_READY = 1, 3, 0


def _cfg(**changes) -> WatchdogConfig:
    """Round numbers, exact in binary: stale after 0.25 s, 3 bad frames, 3 misses."""
    values = dict(stale_after=0.25, invalid_to_fault=3, foreign_command_faults=True,
                  unit_state_fault=frozenset({FAULTY}), unit_state_ready=frozenset({READY}), miss_window=120,
                  misses_to_fault=3, min_speed=2.0, max_course_offset=4.0, lane_change_margin=0.25,
                  turn_signal_inhibits=True, turn_signal_active=frozenset({1, 2}))
    values.update(changes)
    return WatchdogConfig(**values)


def _steering(unit_state: int = READY) -> SteeringSample:
    return SteeringSample(driver_torque=0.0, wheel_angle=0.0, wheel_rate=0.0, motor_torque=0.0,
                          unit_state=unit_state)


def _vehicle(speed: float = 15.0, turn_signal: int = 0) -> VehicleSample:
    return VehicleSample(x=0.0, y=0.0, yaw=0.0, speed=speed, yaw_rate=0.0, sideslip=0.0, turn_signal=turn_signal,
                         sequence=3)


def _feeds(*, steering_t: float | None = T, vehicle_t: float | None = T, steering_bad: int = 0,
           vehicle_bad: int = 0, control_bad: int = 0, unit_state: int = READY, parts: tuple = (),
           steering: SteeringSample | None = None, vehicle: VehicleSample | None = None) -> Feeds:
    st = steering if steering is not None else (_steering(unit_state) if steering_t is not None else None)
    vs = vehicle if vehicle is not None else (_vehicle() if vehicle_t is not None else None)
    return Feeds(steering=Feed(sample=st, t=steering_t, history=steering_bad),
                 vehicle=VehicleFeed(parts=(), tracks=(), sample=vs, t=vehicle_t, history=vehicle_bad),
                 control=Feed(history=control_bad), steering_parts=parts)


def _drained(*, foreign: bool = False, bus_error: bool = False) -> Drained:
    d = Drained()
    d.foreign, d.bus_error = foreign, bus_error
    return d


def _fault(cfg=None, feeds=None, drained=None, bus_error=False, tx_failed=0, misses=(), t=T) -> Fault:
    return find_fault(cfg or _cfg(), feeds or _feeds(), drained or _drained(), bus_error, tx_failed, misses, t)


def _lane(offset: float = 0.0, status: CourseStatus = CourseStatus.ON_COURSE) -> LaneErrors:
    return LaneErrors(e_y=0.0, e_theta=0.0, station=50.0, lateral_offset=offset, path_heading=0.0, curvature=0.0,
                      status=status, hints=NO_LANE_ERRORS.hints)


def _inhibit(cfg=None, steering=None, vehicle=None, lane=None) -> tuple[Inhibit, bool]:
    return find_inhibit(cfg or _cfg(), steering if steering is not None else _steering(),
                        vehicle if vehicle is not None else _vehicle(), lane or _lane(), HALF)


# ---------------------------------------------------------------------------
# faults


def test_healthy_inputs_are_no_fault():
    """Fresh, valid samples, a clean drain, no miss: no fault condition."""
    assert _fault() is Fault.NONE
    assert _fault(feeds=_feeds(steering_bad=0b11, vehicle_bad=0b101, control_bad=0b1001)) is Fault.NONE


def test_bus_error_from_the_drain_or_the_bus():
    """Fault BUS_ERROR: an error frame in the drain, or the bus reported an error, each alone."""
    assert _fault(drained=_drained(bus_error=True)) is Fault.BUS_ERROR
    assert _fault(bus_error=True) is Fault.BUS_ERROR


def test_send_failed():
    """Fault SEND_FAILED: a frame of the previous cycle could not be sent (any of them)."""
    assert _fault(tx_failed=1) is Fault.SEND_FAILED
    assert _fault(tx_failed=2) is Fault.SEND_FAILED


def test_a_foreign_command_faults_unless_switched_off():
    """Fault FOREIGN_COMMAND: a frame with the runtime's command id, unless
    watchdog.foreign_command_faults is false (acknowledged)."""
    assert _fault(drained=_drained(foreign=True)) is Fault.FOREIGN_COMMAND
    assert _fault(cfg=_cfg(foreign_command_faults=False), drained=_drained(foreign=True)) is Fault.NONE
    assert _fault(cfg=_cfg(foreign_command_faults=True), drained=_drained(foreign=False)) is Fault.NONE


@pytest.mark.parametrize("feed, fault", [("steering", Fault.STEERING_STALE), ("vehicle", Fault.VEHICLE_STALE)])
def test_stale_strictly_after_the_limit(feed, fault):
    """Faults STEERING_STALE / VEHICLE_STALE: the last valid sample is older than stale_after; one
    exactly stale_after old is not stale yet; before the first sample: waiting, not stale."""
    at = {f"{feed}_t": T - 0.25}
    assert _fault(feeds=_feeds(**at)) is Fault.NONE
    assert _fault(feeds=_feeds(**{f"{feed}_t": T - 0.25 - 2 ** -20})) is fault
    assert _fault(feeds=_feeds(**{f"{feed}_t": None})) is Fault.NONE
    assert _fault(feeds=_feeds(**{f"{feed}_t": T - 1.0})) is fault


@pytest.mark.parametrize("feed, fault", [("steering_bad", Fault.STEERING_INVALID),
                                         ("vehicle_bad", Fault.VEHICLE_INVALID),
                                         ("control_bad", Fault.CONTROL_INVALID)])
def test_invalid_at_exactly_the_bad_frame_count(feed, fault):
    """Faults STEERING_INVALID / VEHICLE_INVALID / CONTROL_INVALID: at least
    invalid_frames_to_fault of the feed's last frames rejected (3 of them: a fault, 2: none)."""
    assert _fault(feeds=_feeds(**{feed: 0b10101})) is fault
    assert _fault(feeds=_feeds(**{feed: 0b111})) is fault
    assert _fault(feeds=_feeds(**{feed: 0b101})) is Fault.NONE
    assert _fault(cfg=_cfg(invalid_to_fault=2), feeds=_feeds(**{feed: 0b101})) is fault


def test_each_steering_message_is_judged_on_its_own():
    """Fault STEERING_INVALID with several steering messages: one message with too many bad
    frames faults, though the combined feed and the other messages are clean; all clean: none."""
    clean, bad = Feed(history=0b1), Feed(history=0b111)
    assert _fault(feeds=_feeds(parts=(clean, bad))) is Fault.STEERING_INVALID
    assert _fault(feeds=_feeds(parts=(bad, clean))) is Fault.STEERING_INVALID
    assert _fault(feeds=_feeds(parts=(clean, clean))) is Fault.NONE
    assert _fault(feeds=_feeds(parts=(clean, Feed(history=0b11)))) is Fault.NONE
    assert _fault(feeds=_feeds(steering_bad=0b111, parts=(clean, clean))) is Fault.STEERING_INVALID


def test_the_unit_reports_a_fault_state():
    """Fault STEERING_UNIT_FAULT: the unit reports a state of unit_state_fault (another state is
    no fault; no steering sample yet is none either)."""
    assert _fault(feeds=_feeds(unit_state=FAULTY)) is Fault.STEERING_UNIT_FAULT
    assert _fault(feeds=_feeds(unit_state=NOT_READY)) is Fault.NONE
    assert _fault(feeds=_feeds(steering_t=None)) is Fault.NONE


def test_deadline_missed_at_exactly_the_miss_count():
    """Fault DEADLINE_MISSED: deadline_misses_to_fault misses (3) within the window fault; 2 do not."""
    assert _fault(misses=(100, 101, 102)) is Fault.DEADLINE_MISSED
    assert _fault(misses=(100, 102)) is Fault.NONE
    assert _fault(cfg=_cfg(misses_to_fault=2), misses=(100, 102)) is Fault.DEADLINE_MISSED


def test_faults_by_priority():
    """The first fault that holds is the cycle's: BUS_ERROR, SEND_FAILED, FOREIGN_COMMAND, stale
    (steering first), invalid (steering, vehicle, control), STEERING_UNIT_FAULT, DEADLINE_MISSED."""
    every = dict(steering_t=T - 1.0, vehicle_t=T - 1.0, steering_bad=0b111, vehicle_bad=0b111,
                 control_bad=0b111, steering=_steering(FAULTY), vehicle=_vehicle())
    misses = (1, 2, 3)
    assert _fault(feeds=_feeds(**every), drained=_drained(foreign=True, bus_error=True), tx_failed=1,
                  misses=misses) is Fault.BUS_ERROR
    assert _fault(feeds=_feeds(**every), drained=_drained(foreign=True), tx_failed=1,
                  misses=misses) is Fault.SEND_FAILED
    assert _fault(feeds=_feeds(**every), drained=_drained(foreign=True), misses=misses) is Fault.FOREIGN_COMMAND
    assert _fault(feeds=_feeds(**every), misses=misses) is Fault.STEERING_STALE
    assert _fault(feeds=_feeds(**{**every, "steering_t": T}), misses=misses) is Fault.VEHICLE_STALE
    fresh = {**every, "steering_t": T, "vehicle_t": T}
    assert _fault(feeds=_feeds(**fresh), misses=misses) is Fault.STEERING_INVALID
    assert _fault(feeds=_feeds(**{**fresh, "steering_bad": 0}), misses=misses) is Fault.VEHICLE_INVALID
    assert _fault(feeds=_feeds(**{**fresh, "steering_bad": 0, "vehicle_bad": 0}),
                  misses=misses) is Fault.CONTROL_INVALID
    valid = {**fresh, "steering_bad": 0, "vehicle_bad": 0, "control_bad": 0}
    assert _fault(feeds=_feeds(**valid), misses=misses) is Fault.STEERING_UNIT_FAULT
    assert _fault(feeds=_feeds(**{**valid, "steering": _steering()}), misses=misses) is Fault.DEADLINE_MISSED


# ---------------------------------------------------------------------------
# the deadline-miss window


def test_recent_misses_adds_the_cycles_skipped_just_before():
    """Deadline misses: a cycle that skipped ``missed`` cycle indices adds exactly those (the ones
    just before it); a cycle that skipped none adds nothing."""
    assert recent_misses((), 10, 0, 120) == ()
    assert recent_misses((), 10, 2, 120) == (8, 9)
    assert recent_misses((3,), 10, 1, 120) == (3, 9)
    assert recent_misses((3, 9), 11, 0, 120) == (3, 9)


def test_a_miss_leaves_the_window_after_exactly_window_cycles():
    """Deadline misses count within the last deadline_miss_window_cycles cycles: a miss
    ``window`` cycles back has left it, one a cycle later is still in it; only the old ones go."""
    assert recent_misses((0,), 119, 0, 120) == (0,)
    assert recent_misses((0,), 120, 0, 120) == ()
    assert recent_misses((0, 1, 60), 120, 0, 120) == (1, 60)
    assert recent_misses((0, 1, 60), 121, 0, 120) == (60,)
    assert recent_misses((5, 100), 125, 0, 120) == (100,)


def test_a_missed_cycle_counts_for_exactly_the_window():
    assert recent_misses((), 10, 2, 120) == (8, 9)
    assert recent_misses((5,), 124, 0, 120) == (5,)  # 5 > 124 - 120: still inside
    assert recent_misses((5,), 125, 0, 120) == ()  # 5 is 120 cycles back: out
    assert recent_misses((5, 6, 200), 126, 0, 120) == (200,)


@pytest.mark.parametrize("third_after, faults", [(118, True), (119, False)])
def test_deadline_missed_on_the_third_miss_in_the_window(third_after, faults):
    """The window is the cycle and the 119 before it: a first miss at index a still counts
    when the third one is missed at a + 118 (judged in cycle a + 119), not at a + 119."""
    rig = Rig()
    rig.control = ControlValues(enable_request=1)
    rig.activate()
    a = rig.run(missed=1).inputs.cycle - 1  # the index skipped
    c = rig.run(missed=1)
    assert c.fault is Fault.NONE
    while rig.cycle < a + third_after:
        rig.run()
    c = rig.run(missed=1)
    assert c.inputs.cycle == a + third_after + 1
    assert (c.fault is Fault.DEADLINE_MISSED) is faults
    assert (c.torque == 0.0 and not c.enable) if faults else c.sup_state is State.ACTIVE


# ---------------------------------------------------------------------------
# inhibits and the lane change


def test_waiting_for_inputs_until_both_feeds_have_spoken():
    """Inhibit WAITING_FOR_INPUTS: no steering or no vehicle sample yet (either one missing), and
    no lane change judged while waiting."""
    cfg = _cfg()
    wide = _lane(HALF + 1.0)
    assert find_inhibit(cfg, None, _vehicle(), wide, HALF) == (Inhibit.WAITING_FOR_INPUTS, False)
    assert find_inhibit(cfg, _steering(), None, wide, HALF) == (Inhibit.WAITING_FOR_INPUTS, False)
    assert find_inhibit(cfg, None, None, wide, HALF) == (Inhibit.WAITING_FOR_INPUTS, False)
    assert find_inhibit(cfg, _steering(), _vehicle(), _lane(), HALF) == (Inhibit.NONE, False)


def test_unit_not_ready():
    """Inhibit UNIT_NOT_READY: the unit reports a state outside unit_state_ready (0 too); a unit
    without a state signal (-1) is not judged."""
    assert _inhibit(steering=_steering(NOT_READY))[0] is Inhibit.UNIT_NOT_READY
    assert _inhibit(steering=_steering(2))[0] is Inhibit.UNIT_NOT_READY
    assert _inhibit(steering=_steering(READY))[0] is Inhibit.NONE
    assert _inhibit(steering=_steering(-1))[0] is Inhibit.NONE


def test_low_speed_strictly_below_the_minimum():
    """Inhibit LOW_SPEED: slower than min_speed_mps; exactly at it, not."""
    assert _inhibit(vehicle=_vehicle(speed=2.0 - 2 ** -20))[0] is Inhibit.LOW_SPEED
    assert _inhibit(vehicle=_vehicle(speed=2.0))[0] is Inhibit.NONE


def test_off_course_by_status_or_offset():
    """Inhibit OFF_COURSE: the vehicle off the course (any status but ON_COURSE), or farther than
    max_course_offset from it (strictly: exactly at it is on the course), either side."""
    for status in (CourseStatus.BEFORE_START, CourseStatus.PAST_END, CourseStatus.FAR):
        assert _inhibit(lane=_lane(0.0, status))[0] is Inhibit.OFF_COURSE
    assert _inhibit(lane=_lane(4.0 + 2 ** -20))[0] is Inhibit.OFF_COURSE
    assert _inhibit(lane=_lane(-4.0 - 2 ** -20))[0] is Inhibit.OFF_COURSE
    assert _inhibit(lane=_lane(4.0))[0] is Inhibit.NONE


def test_inhibits_by_priority():
    """The first inhibit that holds is the cycle's: UNIT_NOT_READY, LOW_SPEED, OFF_COURSE."""
    far = _lane(0.0, CourseStatus.FAR)
    slow = _vehicle(speed=1.0)
    assert _inhibit(steering=_steering(NOT_READY), vehicle=slow, lane=far)[0] is Inhibit.UNIT_NOT_READY
    assert _inhibit(vehicle=slow, lane=far)[0] is Inhibit.LOW_SPEED


def test_lane_change_beyond_the_boundary_plus_the_margin():
    """Lane change: the vehicle centre beyond the ego-lane boundary plus lane_change_margin_m
    (strictly, either side); within it, none."""
    edge = HALF + 0.25
    assert _inhibit(lane=_lane(edge + 2 ** -20)) == (Inhibit.NONE, True)
    assert _inhibit(lane=_lane(-edge - 2 ** -20)) == (Inhibit.NONE, True)
    assert _inhibit(lane=_lane(edge)) == (Inhibit.NONE, False)
    assert _inhibit(lane=_lane(HALF)) == (Inhibit.NONE, False)


def test_lane_change_by_the_turn_signal():
    """Lane change: the turn signal on (a state of turn_signal_active) when turn_signal_inhibits;
    off, or with turn_signal_inhibits false, none."""
    assert _inhibit(vehicle=_vehicle(turn_signal=1)) == (Inhibit.NONE, True)
    assert _inhibit(vehicle=_vehicle(turn_signal=2)) == (Inhibit.NONE, True)
    assert _inhibit(vehicle=_vehicle(turn_signal=0)) == (Inhibit.NONE, False)
    assert _inhibit(cfg=_cfg(turn_signal_inhibits=False), vehicle=_vehicle(turn_signal=1)) == (Inhibit.NONE, False)


def test_no_lane_change_off_the_course():
    """Lane change is judged on the course only: far off it the vehicle is inhibited (OFF_COURSE)
    instead; other inhibits do not stop the lane change from being judged."""
    assert _inhibit(lane=_lane(5.0)) == (Inhibit.OFF_COURSE, False)
    assert _inhibit(vehicle=_vehicle(turn_signal=1), lane=_lane(0.0, CourseStatus.FAR)) == (Inhibit.OFF_COURSE, False)
    assert _inhibit(vehicle=_vehicle(speed=1.0), lane=_lane(3.0)) == (Inhibit.LOW_SPEED, True)


@pytest.mark.parametrize("silent", ["steering", "vehicle"])
def test_a_feed_that_never_speaks_grants_no_guidance(silent):
    rig = Rig()
    rig.control = ControlValues(enable_request=1)
    cycles = rig.run_for(1.0, steering=silent != "steering", vehicle=silent != "vehicle")
    assert all(c.record.inhibit == Inhibit.WAITING_FOR_INPUTS for c in cycles)
    assert all(c.torque == 0.0 and not c.enable for c in cycles)
    assert all(c.sup_state in (State.STANDBY, State.INHIBITED) for c in cycles)


# ---------------------------------------------------------------------------
# the phase's verdict


def test_the_verdict_holds_fault_inhibit_lane_change_and_the_ages():
    """The watchdog phase: the cycle's fault, inhibit and lane change, and the age of each feed's
    last valid sample (NaN before the first)."""
    cfg = _cfg()
    feeds = _feeds(steering_t=T - 0.5, vehicle_t=T - 0.125)
    c = watch(cfg, feeds, _drained(), _lane(HALF + 1.0), HALF, False, 0, (), T)
    assert (c.fault, c.inhibit, c.lane_change) == (Fault.STEERING_STALE, Inhibit.NONE, True)
    assert (c.steering_age, c.vehicle_age) == (0.5, 0.125)
    slow = Feeds(steering=feeds.steering, control=feeds.control,
                 vehicle=VehicleFeed(parts=(), tracks=(), sample=_vehicle(speed=1.0), t=T, history=0))
    c = watch(cfg, slow, _drained(), _lane(), HALF, False, 1, (), T)
    assert (c.fault, c.inhibit, c.lane_change, c.vehicle_age) == (Fault.SEND_FAILED, Inhibit.LOW_SPEED, False, 0.0)
    c = watch(cfg, _feeds(), _drained(bus_error=True), _lane(), HALF, False, 0, (1, 2, 3), T)
    assert c.fault is Fault.BUS_ERROR
    c = watch(cfg, _feeds(), _drained(), _lane(), HALF, True, 0, (), T)
    assert c.fault is Fault.BUS_ERROR
    c = watch(cfg, _feeds(), _drained(), _lane(), HALF, False, 0, (1, 2, 3), T)
    assert c.fault is Fault.DEADLINE_MISSED
    c = watch(cfg, _feeds(steering_t=None, vehicle_t=None), _drained(), _lane(), HALF, False, 0, (), T)
    assert (c.fault, c.inhibit, c.lane_change) == (Fault.NONE, Inhibit.WAITING_FOR_INPUTS, False)
    assert math.isnan(c.steering_age) and math.isnan(c.vehicle_age)


@pytest.mark.parametrize("window, faults", [(50, False), (100, True)])
def test_the_step_counts_misses_within_the_configured_window(window, faults):
    """Fault DEADLINE_MISSED through the step: three single missed cycles about 30 cycles apart
    are within a deadline_miss_window_cycles of 100 (a fault) and never three within one of 50."""
    rig = Rig(overrides=[f"watchdog.deadline_miss_window_cycles={window}"])
    seen = [rig.run(missed=1 if k in (10, 40, 70) else 0).fault for k in range(80)]
    assert (Fault.DEADLINE_MISSED in seen) is faults
    assert all(f in (Fault.NONE, Fault.DEADLINE_MISSED) for f in seen)


def test_a_deadline_miss_counts_within_the_configs_window_only():
    """``miss_window`` (``watchdog.deadline_miss_window_cycles``) is how far back a miss counts."""
    window = _cfg(miss_window=10).miss_window
    misses = recent_misses((), 100, 3, window)  # cycles 97, 98 and 99 skipped before cycle 100
    assert misses == (97, 98, 99)
    assert recent_misses(misses, 108, 0, window) == (99,)
    assert recent_misses(misses, 109, 0, window) == ()
