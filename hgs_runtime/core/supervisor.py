"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Supervisor (watchdog): explicit states, named faults and inhibit reasons.

The supervisor decides each cycle whether guidance may act and how strongly (the
ramp gain ``g`` in [0, 1]); the limiter then shapes the torque with that gain.

States (reported on the status frame):

=============  ==============================================================
STANDBY        guidance not requested (or not yet any input); torque 0
RAMP_IN        requested; ``g`` rises to 1 over ``ramp_in_s``
ACTIVE         ``g`` = 1
RAMP_OUT       request withdrawn (or shutting down); ``g`` falls over ``ramp_out_s``
INHIBITED      a temporary condition (unit not ready, too slow, off course,
               inputs not yet received): ramps out, resumes by itself
LANE_CHANGE    vehicle centre beyond the ego-lane boundary + margin, or the turn
               signal on: ramps out, then stays off until reset, a new enable
               request, or (when configured) ``lane_change_rearm_s`` back in lane
FAULT          a fault: torque cut to 0 at once, latched until a fault reset
               while no fault condition remains
=============  ==============================================================
"""

from __future__ import annotations

from enum import IntEnum
from typing import Final


class State(IntEnum):
    STANDBY = 0
    RAMP_IN = 1
    ACTIVE = 2
    RAMP_OUT = 3
    INHIBITED = 4
    LANE_CHANGE = 5
    FAULT = 6


class Fault(IntEnum):
    NONE = 0
    STEERING_STALE = 1
    VEHICLE_STALE = 2
    STEERING_INVALID = 3
    VEHICLE_INVALID = 4
    STEERING_UNIT_FAULT = 5
    DEADLINE_MISSED = 6
    BUS_ERROR = 7
    SEND_FAILED = 8
    FOREIGN_COMMAND = 9
    OUTPUT_CHECK = 10
    CONTROL_INVALID = 11


class Inhibit(IntEnum):
    NONE = 0
    WAITING_FOR_INPUTS = 1
    UNIT_NOT_READY = 2
    LOW_SPEED = 3
    OFF_COURSE = 4
    SHUTDOWN = 5


class Mode(IntEnum):
    """The latched part of the supervisor; the reported State derives from it."""

    NORMAL = 0
    LANE_CHANGE = 1
    FAULT = 2


class Supervision:
    """The supervisor's state (latched mode, fault, ramp gain, edges) and the reported state."""

    def __init__(self, *, mode: Mode = Mode.NORMAL, fault: Fault = Fault.NONE, gain: float = 0.0,
                 requested_prev: bool = False, reset_prev: bool = False, in_lane_since: float | None = None,
                 state: State = State.STANDBY) -> None:
        self.mode: Final = mode
        self.fault: Final = fault
        self.gain: Final = gain  # ramp gain in [0, 1]
        self.requested_prev: Final = requested_prev
        self.reset_prev: Final = reset_prev
        self.in_lane_since: Final = in_lane_since  # for re-arming after a lane change
        self.state: Final = state


class SupervisorInputs:
    """What the supervisor is told each cycle."""

    def __init__(self, *, fault: Fault, requested: bool, reset: bool, lane_change: bool, inhibit: Inhibit,
                 shutdown: bool) -> None:
        self.fault: Final = fault  # the highest-priority fault condition this cycle (NONE if none)
        self.requested: Final = requested  # guidance requested by the host / config
        self.reset: Final = reset  # fault-reset request (edge-detected here)
        self.lane_change: Final = lane_change  # lane-change condition this cycle
        self.inhibit: Final = inhibit
        self.shutdown: Final = shutdown


class Ramps:
    """The supervisor's timing: ramp-in and ramp-out times and the lane-change re-arm time."""

    def __init__(self, *, ramp_in_s: float, ramp_out_s: float, rearm_s: float | None) -> None:
        self.ramp_in_s: Final = ramp_in_s
        self.ramp_out_s: Final = ramp_out_s
        self.rearm_s: Final = rearm_s  # None: a lane change latches until a reset or a new request


# gains within this of an end snap to it, so that ramp_s / dt steps of float dt/ramp_s
# (which sum to 0.9999999999999999) take exactly ramp_s, not one cycle more
SNAP: Final = 1e-9


def faulted(sv: Supervision, fault: Fault) -> Supervision:
    """The supervision after a fault found outside the supervisor (the output check)."""
    return Supervision(mode=Mode.FAULT, fault=fault, gain=0.0, requested_prev=sv.requested_prev,
                       reset_prev=sv.reset_prev, in_lane_since=None, state=State.FAULT)


def _latched(sv: Supervision, inp: SupervisorInputs, reset_edge: bool) -> tuple[Mode, Fault]:
    """Mode and fault after this cycle's fault condition: a fault latches (the first one is
    kept); a reset edge clears it once no fault condition remains."""
    if inp.fault is not Fault.NONE:
        return Mode.FAULT, (sv.fault if sv.mode is Mode.FAULT else inp.fault)
    if sv.mode is Mode.FAULT and reset_edge:
        return Mode.NORMAL, Fault.NONE
    return sv.mode, sv.fault


def _lane_change_mode(mode: Mode, sv: Supervision, inp: SupervisorInputs, reset_edge: bool, t: float,
                      rearm_s: float | None) -> tuple[Mode, float | None]:
    """Mode and in-lane time after the lane-change rule: a lane change latches LANE_CHANGE
    until a reset or a new enable request, or ``rearm_s`` back in the lane."""
    in_lane_since = sv.in_lane_since
    request_edge = inp.requested and not sv.requested_prev
    if inp.lane_change:
        return Mode.LANE_CHANGE, None
    if mode is Mode.LANE_CHANGE:
        if reset_edge or request_edge:
            return Mode.NORMAL, None
        if rearm_s is not None:
            if in_lane_since is None:
                return mode, t
            if t - in_lane_since >= rearm_s - 1e-9:
                return Mode.NORMAL, None
        return mode, in_lane_since
    return mode, None


def _ramped(mode: Mode, gain: float, inp: SupervisorInputs, dt: float, ramps: Ramps) -> tuple[float, State]:
    """The ramp gain after ``dt`` and the reported state."""
    down = (dt / ramps.ramp_out_s if ramps.ramp_out_s > 0 else 1.0) + SNAP
    up = (dt / ramps.ramp_in_s if ramps.ramp_in_s > 0 else 1.0) + SNAP
    inhibit = Inhibit.SHUTDOWN if inp.shutdown else inp.inhibit
    if mode is Mode.LANE_CHANGE:
        return max(0.0, gain - down), State.LANE_CHANGE
    if inhibit is not Inhibit.NONE:
        gain = max(0.0, gain - down)
        if inhibit is not Inhibit.SHUTDOWN:
            return gain, State.INHIBITED
        return gain, State.RAMP_OUT if gain > 0.0 else State.STANDBY
    if inp.requested:
        gain = min(1.0, gain + up)
        return gain, State.ACTIVE if gain >= 1.0 else State.RAMP_IN
    gain = max(0.0, gain - down)
    return gain, State.RAMP_OUT if gain > 0.0 else State.STANDBY


def supervise(sv: Supervision, inp: SupervisorInputs, t: float, dt: float, ramps: Ramps) -> Supervision:
    """One supervisor cycle. Pure."""
    reset_edge = inp.reset and not sv.reset_prev
    mode, fault = _latched(sv, inp, reset_edge)
    if mode is Mode.FAULT:
        return Supervision(mode=mode, fault=fault, gain=0.0, requested_prev=inp.requested, reset_prev=inp.reset,
                           in_lane_since=None, state=State.FAULT)
    mode, in_lane_since = _lane_change_mode(mode, sv, inp, reset_edge, t, ramps.rearm_s)
    gain, state = _ramped(mode, sv.gain, inp, dt, ramps)
    return Supervision(mode=mode, fault=Fault.NONE, gain=gain, requested_prev=inp.requested, reset_prev=inp.reset,
                       in_lane_since=in_lane_since, state=state)
