"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The watchdog's conditions.

The step's watchdog phase judges this cycle's inputs and tells the supervisor (which
latches, ramps and reports them) the one fault condition, the inhibit reason and
whether the vehicle is changing lanes.

**Faults**, by priority (the first that holds is the cycle's fault):

1. ``BUS_ERROR`` — an error frame in the drain, or the bus reported an error;
2. ``SEND_FAILED`` — a frame of the previous cycle could not be sent;
3. ``FOREIGN_COMMAND`` — a frame with the runtime's command id was received
   (unless ``watchdog.foreign_command_faults`` is false);
4. ``STEERING_STALE`` / ``VEHICLE_STALE`` — the last valid sample is older than
   ``stale_periods`` periods (before the first sample: waiting, not stale);
5. ``STEERING_INVALID`` / ``VEHICLE_INVALID`` / ``CONTROL_INVALID`` — at least
   ``invalid_frames_to_fault`` of the feed's last ``invalid_window_frames`` frames
   were rejected;
6. ``STEERING_UNIT_FAULT`` — the unit reports a state of ``unit_state_fault``;
7. ``DEADLINE_MISSED`` — ``deadline_misses_to_fault`` cycles were missed within the
   last ``deadline_miss_window_cycles`` cycles.

**Inhibits** (guidance ramps out and resumes by itself): no steering or vehicle sample
yet (``WAITING_FOR_INPUTS``); the unit reports a state outside ``unit_state_ready``
(``UNIT_NOT_READY``); slower than ``min_speed_mps`` (``LOW_SPEED``); the vehicle off
the course, or more than ``lane_errors.max_course_offset_m`` from it (``OFF_COURSE``).

**Lane change**: the vehicle centre beyond the ego-lane boundary plus
``lane_change_margin_m``, or the turn signal on (when ``turn_signal_inhibits``);
judged on the course only (far off it the vehicle is inhibited instead).
"""

from __future__ import annotations

import math
from typing import Final

from ..course import CourseStatus
from .feeds import Drained, Feed, Feeds, SteeringSample, VehicleSample
from .lane import LaneErrors
from .supervisor import Fault, Inhibit

NAN: Final = math.nan


class WatchdogConfig:
    """The watchdog's tunables, and the unit and turn-signal states of the protocol."""

    def __init__(self, *, stale_after: float, invalid_to_fault: int, foreign_command_faults: bool,
                 unit_state_fault: frozenset, unit_state_ready: frozenset, miss_window: int,
                 misses_to_fault: int, min_speed: float, max_course_offset: float,
                 lane_change_margin: float, turn_signal_inhibits: bool, turn_signal_active: frozenset) -> None:
        self.stale_after: Final = stale_after  # s
        self.invalid_to_fault: Final = invalid_to_fault  # bad frames within the feed's window
        self.foreign_command_faults: Final = foreign_command_faults
        self.unit_state_fault: Final = unit_state_fault
        self.unit_state_ready: Final = unit_state_ready
        self.miss_window: Final = miss_window  # cycles
        self.misses_to_fault: Final = misses_to_fault
        self.min_speed: Final = min_speed  # m/s
        self.max_course_offset: Final = max_course_offset  # m
        self.lane_change_margin: Final = lane_change_margin  # m, beyond the ego-lane boundary
        self.turn_signal_inhibits: Final = turn_signal_inhibits
        self.turn_signal_active: Final = turn_signal_active


class Conditions:
    """The watchdog's verdict on one cycle."""

    def __init__(self, *, fault: Fault, inhibit: Inhibit, lane_change: bool, steering_age: float,
                 vehicle_age: float) -> None:
        self.fault: Final = fault  # Fault.NONE: no fault condition
        self.inhibit: Final = inhibit  # Inhibit.NONE: none
        self.lane_change: Final = lane_change
        self.steering_age: Final = steering_age  # s since the last valid sample (NaN: none yet)
        self.vehicle_age: Final = vehicle_age


def recent_misses(misses: tuple, cycle: int, missed: int, window: int) -> tuple:
    """The cycle indices missed within the last ``window`` cycles, this cycle's ``missed``
    (the cycles skipped just before it) included."""
    if missed:
        misses = misses + tuple(range(cycle - missed, cycle))
    if misses and misses[0] <= cycle - window:
        misses = tuple([c for c in misses if c > cycle - window])
    return misses


def _age(t: float, since: float | None) -> float:
    return t - since if since is not None else NAN


def _too_many_bad(history: int, limit: int) -> bool:
    return history.bit_count() >= limit


def _any_part_bad(feeds: Feeds, limit: int) -> bool:
    """Has one of several steering messages too many bad frames (each is judged on its own)?"""
    for p in feeds.steering_parts:
        part: Feed = p
        if _too_many_bad(part.history, limit):
            return True
    return False


def find_fault(cfg: WatchdogConfig, feeds: Feeds, drained: Drained, bus_error: bool, tx_failed: int,
               misses: tuple, t: float) -> Fault:
    """The highest-priority fault condition of the cycle (see the module text)."""
    steering_t, vehicle_t = feeds.steering.t, feeds.vehicle.t
    steering = feeds.steering.sample
    if bus_error or drained.bus_error:
        return Fault.BUS_ERROR
    if tx_failed:
        return Fault.SEND_FAILED
    if drained.foreign and cfg.foreign_command_faults:
        return Fault.FOREIGN_COMMAND
    if steering_t is not None and t - steering_t > cfg.stale_after:
        return Fault.STEERING_STALE
    if vehicle_t is not None and t - vehicle_t > cfg.stale_after:
        return Fault.VEHICLE_STALE
    if _too_many_bad(feeds.steering.history, cfg.invalid_to_fault) or (
            feeds.steering_parts and _any_part_bad(feeds, cfg.invalid_to_fault)):
        return Fault.STEERING_INVALID
    if _too_many_bad(feeds.vehicle.history, cfg.invalid_to_fault):
        return Fault.VEHICLE_INVALID
    if _too_many_bad(feeds.control.history, cfg.invalid_to_fault):
        return Fault.CONTROL_INVALID
    if steering is not None and steering.unit_state in cfg.unit_state_fault:
        return Fault.STEERING_UNIT_FAULT
    if len(misses) >= cfg.misses_to_fault:
        return Fault.DEADLINE_MISSED
    return Fault.NONE


def find_inhibit(cfg: WatchdogConfig, steering: SteeringSample | None, vehicle: VehicleSample | None,
                 lane: LaneErrors, lane_half_width: float) -> tuple[Inhibit, bool]:
    """The inhibit reason and the lane-change condition (see the module text)."""
    if steering is None or vehicle is None:
        return Inhibit.WAITING_FOR_INPUTS, False
    inhibit = Inhibit.NONE
    offset = lane.lateral_offset
    if steering.unit_state >= 0 and steering.unit_state not in cfg.unit_state_ready:
        inhibit = Inhibit.UNIT_NOT_READY
    elif vehicle.speed < cfg.min_speed:
        inhibit = Inhibit.LOW_SPEED
    elif lane.status is not CourseStatus.ON_COURSE or abs(offset) > cfg.max_course_offset:
        inhibit = Inhibit.OFF_COURSE
    # a lane change is judged on the course only: far off it (a reset or another road),
    # the vehicle is inhibited and guidance resumes by itself when it is back
    lane_change = inhibit is not Inhibit.OFF_COURSE and (
        abs(offset) > lane_half_width + cfg.lane_change_margin
        or (cfg.turn_signal_inhibits and vehicle.turn_signal in cfg.turn_signal_active))
    return inhibit, lane_change


def watch(cfg: WatchdogConfig, feeds: Feeds, drained: Drained, lane: LaneErrors, lane_half_width: float,
          bus_error: bool, tx_failed: int, misses: tuple, t: float) -> Conditions:
    """The watchdog phase: the cycle's fault, inhibit and lane-change conditions."""
    inhibit, lane_change = find_inhibit(cfg, feeds.steering.sample, feeds.vehicle.sample, lane, lane_half_width)
    return Conditions(fault=find_fault(cfg, feeds, drained, bus_error, tx_failed, misses, t), inhibit=inhibit,
                      lane_change=lane_change, steering_age=_age(t, feeds.steering.t),
                      vehicle_age=_age(t, feeds.vehicle.t))
