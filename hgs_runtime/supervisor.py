"""Supervisor (watchdog): explicit states, named faults and inhibit reasons.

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
from typing import Final, NamedTuple

_tnew: Final = tuple.__new__  # hot-path named tuples without their interpreted __new__ (see guidance.py)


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


class Supervision(NamedTuple):
    mode: Mode = Mode.NORMAL
    fault: Fault = Fault.NONE
    gain: float = 0.0  # ramp gain in [0, 1]
    requested_prev: bool = False
    reset_prev: bool = False
    in_lane_since: float | None = None  # for re-arming after a lane change
    state: State = State.STANDBY


class SupervisorInputs(NamedTuple):
    fault: Fault  # the highest-priority fault condition this cycle (NONE if none)
    requested: bool  # guidance requested by the host / config
    reset: bool  # fault-reset request (edge-detected here)
    lane_change: bool  # lane-change condition this cycle
    inhibit: Inhibit
    shutdown: bool


# Members as module constants: an IntEnum attribute lookup costs ~0.1 µs, and the
# supervisor runs every cycle.
M_NORMAL: Final = Mode.NORMAL
M_LANE_CHANGE: Final = Mode.LANE_CHANGE
M_FAULT: Final = Mode.FAULT
S_STANDBY: Final = State.STANDBY
S_RAMP_IN: Final = State.RAMP_IN
S_ACTIVE: Final = State.ACTIVE
S_RAMP_OUT: Final = State.RAMP_OUT
S_INHIBITED: Final = State.INHIBITED
S_LANE_CHANGE: Final = State.LANE_CHANGE
S_FAULT: Final = State.FAULT
F_NONE: Final = Fault.NONE
I_NONE: Final = Inhibit.NONE
I_SHUTDOWN: Final = Inhibit.SHUTDOWN
SUPERVISION: Final = Supervision  # (a Final name: read natively when compiled)


def supervise(sv: Supervision, inp: SupervisorInputs, t: float, dt: float,
              ramp_in_s: float, ramp_out_s: float, rearm_s: float | None) -> Supervision:
    """One supervisor cycle. Pure."""
    return supervise_values(sv, inp.fault, inp.requested, inp.reset, inp.lane_change, inp.inhibit,
                            inp.shutdown, t, dt, ramp_in_s, ramp_out_s, rearm_s)


def supervise_values(sv: Supervision, in_fault: Fault, requested: bool, reset: bool, lane_change: bool,
                     in_inhibit: Inhibit, shutdown: bool, t: float, dt: float,
                     ramp_in_s: float, ramp_out_s: float, rearm_s: float | None) -> Supervision:
    """:func:`supervise` with the :class:`SupervisorInputs` fields as arguments (the step's
    call, without building the tuple)."""
    mode, fault, gain = sv.mode, sv.fault, sv.gain
    reset_edge = reset and not sv.reset_prev
    request_edge = requested and not sv.requested_prev
    in_lane_since = sv.in_lane_since

    if in_fault != F_NONE:
        mode, fault = M_FAULT, (fault if mode == M_FAULT else in_fault)
    elif mode == M_FAULT and reset_edge:
        mode, fault = M_NORMAL, F_NONE

    if mode == M_FAULT:
        return _tnew(SUPERVISION, (mode, fault, 0.0, requested, reset, None, S_FAULT))

    if lane_change:
        mode = M_LANE_CHANGE
        in_lane_since = None
    elif mode == M_LANE_CHANGE:
        if reset_edge or request_edge:
            mode = M_NORMAL
        elif rearm_s is not None:
            if in_lane_since is None:
                in_lane_since = t
            elif t - in_lane_since >= rearm_s - 1e-9:
                mode = M_NORMAL
    if mode == M_NORMAL:
        in_lane_since = None

    down = dt / ramp_out_s if ramp_out_s > 0 else 1.0
    up = dt / ramp_in_s if ramp_in_s > 0 else 1.0
    # gains within 1e-9 of an end snap to it, so that ramp_s / dt steps of float dt/ramp_s
    # (which sum to 0.9999999999999999) take exactly ramp_s, not one cycle more
    up += 1e-9
    down += 1e-9
    inhibit = I_SHUTDOWN if shutdown else in_inhibit
    if mode == M_LANE_CHANGE:
        gain = max(0.0, gain - down)
        state = S_LANE_CHANGE
    elif inhibit != I_NONE:
        gain = max(0.0, gain - down)
        state = S_INHIBITED if inhibit != I_SHUTDOWN else (
            S_RAMP_OUT if gain > 0.0 else S_STANDBY)
    elif requested:
        gain = min(1.0, gain + up)
        state = S_ACTIVE if gain >= 1.0 else S_RAMP_IN
    else:
        gain = max(0.0, gain - down)
        state = S_RAMP_OUT if gain > 0.0 else S_STANDBY
    if (mode == sv.mode and sv.fault == F_NONE and gain == sv.gain and requested == sv.requested_prev
            and reset == sv.reset_prev and in_lane_since == sv.in_lane_since and state == sv.state):
        return sv  # unchanged (a steady ACTIVE or STANDBY): the same tuple, none made
    return _tnew(SUPERVISION, (mode, F_NONE, gain, requested, reset, in_lane_since, state))
