"""The control step: decode → lane errors → guidance law → limiter → supervisor → encode.

``step(params, state, inputs, t) -> (state, outputs, record)`` is pure and
deterministic: no clock, bus, file or global inside. Time is an argument (the
cycle's nominal time, ``cycle · period``), frames are passed in, frames come out.
The live loop, the lock-step simulator and the replay all call this one function,
so a replayed log reproduces the live commands exactly.

Frames are duck-typed: anything with ``arbitration_id``, ``is_extended_id``,
``dlc``, ``data`` and ``is_error_frame`` (a ``can.Message`` or :class:`Frame`), or a
plain tuple in :class:`Frame`'s field order (at least its first five), which the
lock-step simulator passes because it is the cheapest to make.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import itemgetter
from typing import Any, Callable, Final, NamedTuple, Sequence

from .checker import Violation, check_command
from .guidance import Differentiator, Gains, differentiate, guidance_values
from .course import STATUS_BY_CODE
from .lane import LaneHints, lane_error_values
from .limits import Limits, limit_values
from .protocol import MessageCodec, Protocol, RejectReason
from .supervisor import F_NONE, I_NONE, M_FAULT, Fault, Inhibit, State, Supervision, supervise_values

_tnew: Final = tuple.__new__  # hot-path named tuples without their interpreted __new__ (see guidance.py)


class Frame(NamedTuple):
    """A CAN frame as the step sees it (a ``can.Message`` works too)."""

    arbitration_id: int
    data: bytes
    dlc: int = 8
    is_extended_id: bool = False
    is_error_frame: bool = False
    timestamp: float = 0.0


@dataclass(frozen=True)
class StepParams:
    """Everything the step needs that does not change while it runs."""

    period: float
    protocol: Protocol
    course: Any
    limits: Limits
    gains: Gains
    preset_gains: tuple[Gains, ...]  # by control-frame preset index
    preset_names: tuple[str, ...]
    initial_preset: int  # -1: the config's own gains
    t_near: float
    t_far: float
    use_sideslip: bool
    max_course_offset: float
    diff_tau: float
    diff_max_dt: float
    stale_after: float  # s
    pair_window: float  # s; the parts of one vehicle-state instant arrive within this of each other
    invalid_window: int
    invalid_to_fault: int
    lane_half_width: float
    lane_change_margin: float
    lane_change_rearm_s: float | None
    turn_signal_inhibits: bool
    min_speed: float
    miss_window: int
    misses_to_fault: int
    enable_on_start: bool
    control_timeout: float  # s; a silent control message withdraws the request (inf: never)
    foreign_command_faults: bool
    status_every: int
    # derived lookups
    # arbitration id -> (codec, group code, vehicle message index, codec.check, codec.is_extended,
    # codec.modulus if it has a counter else -1): the drain reads no codec attribute
    by_id: dict[int, tuple[MessageCodec, int, int, Callable[..., tuple], bool, int]]
    veh_layout: tuple  # (message index, field index) of x, y, yaw, speed, yaw_rate, sideslip, turn_signal
    cmd_torque_i: int
    cmd_enable_i: int
    status_order: tuple[int, ...]  # per status field: index into (state, fault, e_y, e_theta, late, missed)
    steer_index: dict  # steering logical name -> field index
    steer_record: tuple[int, ...]  # field index (or -1) of driver_torque, wheel_angle, wheel_rate, motor_torque
    ctrl_index: dict  # control logical name -> field index
    # derived from the above by build_params (see step_lookups), so the step does no lookups by name
    invalid_mask: int  # (1 << invalid_window) - 1
    cmd_modulus: int  # command counter modulus (0: no counter)
    status_modulus: int  # status counter modulus (0: no counter or no status message)
    ctrl_enable_i: int  # control field indices (-1: not mapped)
    ctrl_reset_i: int
    ctrl_preset_i: int
    steer_unit_i: int  # steering unit_state field index (-1: not mapped)
    max_counter_step: int  # the protocol's, and its sets of unit and turn-signal states
    unit_state_fault: frozenset
    unit_state_ready: frozenset
    turn_signal_active: frozenset
    cmd_encode: Callable[..., bytes]  # the command codec's encode and check
    cmd_check: Callable[..., tuple]
    cmd_nfields: int
    status_encode: Callable[..., bytes] | None  # None: no status message
    veh_pick: Callable[[tuple], tuple]  # vehicle parts' values concatenated, plus (0.0,) -> vehicle tuple
    steer_pick: Callable[[tuple], tuple]  # steering values plus (nan,) -> the four recorded values
    status_pick: Callable[[tuple], tuple]  # step's status values -> status codec's field order


class StepState(NamedTuple):
    steer: tuple | None = None  # last valid steering values (codec.logical order)
    steer_t: float | None = None
    steer_track: tuple = (-1, 0, None)  # counter tracking: (last counter, unreadable since, last seen t)
    steer_hist: int = 0  # bit history of bad frames (1 = bad), newest in bit 0
    veh_parts: tuple = ()  # per vehicle message: (seq, values, time received or None once used)
    veh_tracks: tuple = ()  # one counter tracking tuple per vehicle message
    veh_hist: int = 0
    vehicle: tuple | None = None  # combined (x, y, yaw, speed, yaw_rate, sideslip, turn_signal)
    vehicle_t: float | None = None
    veh_seq: int = -1  # sequence value of the last combined vehicle state
    ctrl: tuple | None = None
    ctrl_track: tuple = (-1, 0, None)
    ctrl_hist: int = 0
    ctrl_t: float | None = None  # time of the last valid control frame
    preset: int = -1
    hints: LaneHints = LaneHints()
    lane: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)  # last LaneErrors without hints
    d_y: Differentiator = Differentiator()
    d_theta: Differentiator = Differentiator()
    sup: Supervision = Supervision()
    prev_cmd: float = 0.0  # the torque in the last command frame sent
    prev_exact: float = 0.0  # the limiter's unrounded value behind it
    prev_cmd_t: float | None = None
    cmd_counter: int = 0
    status_counter: int = 0
    misses: tuple = ()  # cycle indices of recent deadline misses
    late_count: int = 0
    missed_count: int = 0
    rejected_count: int = 0
    unknown_count: int = 0
    violation_count: int = 0


class CycleInputs(NamedTuple):
    cycle: int
    frames: Sequence = ()
    missed: int = 0  # cycles skipped just before this one
    late: bool = False  # this cycle started later than the late threshold
    tx_failed: int = 0  # the previous cycle's sends that failed: bit 0 command (True), bit 1 status
    bus_error: bool = False  # the bus reported an error (state change, error frame)
    shutdown: bool = False  # ramp out and stop
    reset: bool = False  # fault reset from the operator (besides the control frame)


class CycleOutputs(NamedTuple):
    command: bytes  # the command frame payload (always sent)
    status: bytes | None  # the status frame payload, when due
    torque: float  # the commanded torque in the frame, N·m
    enable: bool
    events: tuple  # ((event, {fields}), ...) for the shell to log


class CycleRecord(NamedTuple):
    cycle: int
    t_s: float
    frames: int
    rejected: int
    driver_torque_nm: float
    wheel_angle_rad: float
    wheel_rate_radps: float
    motor_torque_nm: float
    unit_state: int
    steering_age_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    yaw_rate_radps: float
    turn_signal: int
    vehicle_age_s: float
    new_vehicle_sample: bool
    station_m: float
    lateral_offset_m: float
    course_status: int
    e_y_m: float
    de_y_mps: float
    e_theta_rad: float
    de_theta_radps: float
    term_lateral_nm: float
    term_lateral_rate_nm: float
    term_heading_nm: float
    term_heading_rate_nm: float
    torque_raw_nm: float
    ramp_gain: float
    torque_target_nm: float
    guidance_torque_nm: float
    enable: bool
    violation: int
    state: int
    fault: int
    inhibit: int
    lane_change: bool
    requested: bool
    preset: int
    missed: int
    late: bool
    bus_error: bool
    shutdown: bool


RECORD_FIELDS = CycleRecord._fields
_NAN: Final = math.nan


def initial_state(params: StepParams) -> StepState:
    nveh = len(params.protocol.vehicle)
    return StepState(
        veh_parts=tuple((-1, None, None) for _ in range(nveh)),
        veh_tracks=tuple((-1, 0, None) for _ in range(nveh)),
        preset=params.initial_preset,
    )


G_STEERING: Final = 0
G_VEHICLE: Final = 1
G_COMMAND: Final = 2
G_STATUS: Final = 3
G_CONTROL: Final = 4
GROUP_CODES = {"steering": G_STEERING, "vehicle": G_VEHICLE, "command": G_COMMAND,
               "status": G_STATUS, "control": G_CONTROL}
OK: Final = RejectReason.NONE
R_REPEATED: Final = RejectReason.REPEATED
R_COUNTER: Final = RejectReason.COUNTER
V_OK: Final = Violation.OK
I_OFF_COURSE: Final = Inhibit.OFF_COURSE


def counter_step_ok(previous: int, current: int, modulus: int, max_step: int) -> RejectReason:
    """Judge a rolling counter against the previous accepted value (-1: none yet)."""
    if previous < 0 or modulus == 0:
        return OK
    step = (current - previous) % modulus
    if step == 0:
        return R_REPEATED
    if step > max_step:
        return R_COUNTER
    return OK


def track_counter(reason: RejectReason, counter: int, track: tuple, t: float, stale_after: float,
                  modulus: int, max_step: int) -> tuple[RejectReason, tuple]:
    """Judge a frame's rolling counter and update the stream's tracking tuple.

    ``track = (last counter, frames unreadable since, time last seen)``. A readable
    frame is judged against the last readable one, allowing one more step for every
    unreadable (CRC/DLC) frame in between, so a single corrupted frame costs only
    itself; after a gap with no frames longer than ``stale_after`` it resynchronises.
    A repeated counter (a frozen sender) is always rejected.
    """
    prev: int = track[0]
    lost: int = track[1]
    seen: float | None = track[2]
    if counter < 0:  # unreadable: its counter is unknown
        return reason, (prev, lost + 1, seen)
    if reason is OK and prev >= 0 and seen is not None and t - seen <= stale_after:
        reason = counter_step_ok(prev, counter, modulus, max_step + lost)
    return reason, (counter, 0, t)


def _picker(indices: Sequence[int]) -> Callable[[tuple], tuple]:
    """A function picking ``indices`` out of a tuple, always returning a tuple."""
    if len(indices) == 0:
        return lambda values: ()
    if len(indices) == 1:
        i = indices[0]
        return lambda values: (values[i],)
    return itemgetter(*indices)


def step_lookups(protocol: Protocol, invalid_window: int, veh_layout: tuple,
                 status_order: tuple[int, ...], steer_record: tuple[int, ...], ctrl_index: dict,
                 steer_index: dict) -> dict:
    """The derived :class:`StepParams` fields (keyword arguments) for these lookups."""
    offsets = []  # start of each vehicle message's values in the concatenation
    n = 0
    for m in protocol.vehicle:
        offsets.append(n)
        n += len(m.logical)
    veh_idx = [offsets[mi] + fi if mi >= 0 else n for mi, fi in veh_layout]  # n: the appended 0.0
    nsteer = len(protocol.steering.logical)
    return {
        "invalid_mask": (1 << invalid_window) - 1,
        "cmd_modulus": protocol.command.modulus,
        "status_modulus": protocol.status.modulus if protocol.status is not None else 0,
        "ctrl_enable_i": ctrl_index.get("enable_request", -1),
        "ctrl_reset_i": ctrl_index.get("fault_reset", -1),
        "ctrl_preset_i": ctrl_index.get("preset", -1),
        "steer_unit_i": steer_index.get("unit_state", -1),
        "max_counter_step": protocol.max_counter_step,
        "unit_state_fault": frozenset(protocol.unit_state_fault),
        "unit_state_ready": frozenset(protocol.unit_state_ready),
        "turn_signal_active": frozenset(protocol.turn_signal_active),
        "cmd_encode": protocol.command.encode,
        "cmd_check": protocol.command.check,
        "cmd_nfields": len(protocol.command.logical),
        "status_encode": protocol.status.encode if protocol.status is not None else None,
        "veh_pick": _picker(veh_idx),
        "steer_pick": _picker([i if i >= 0 else nsteer for i in steer_record]),  # nsteer: the appended nan
        "status_pick": _picker(status_order),
    }


ZERO_TAIL: Final = (0.0,)
NAN_TAIL: Final = (math.nan,)
# the classes the step makes each cycle, as Final names (the compiled build reads a Final
# module name natively; an ordinary one is a lookup in the module's dict)
LANE_HINTS: Final = LaneHints
STEP_STATE: Final = StepState
CYCLE_OUTPUTS: Final = CycleOutputs
CYCLE_RECORD: Final = CycleRecord


def _speed_of(vehicle: tuple) -> float:
    """The speed in a combined vehicle tuple (x, y, yaw, speed, ...)."""
    return vehicle[3]


def step(params: StepParams, state: StepState, inputs: CycleInputs,
         t: float) -> tuple[StepState, CycleOutputs, CycleRecord]:
    """One control cycle. Returns ``(new_state, CycleOutputs, CycleRecord)``."""
    p = params
    events: list = []
    wmask = p.invalid_mask

    steer, steer_t, steer_track, steer_hist = state.steer, state.steer_t, state.steer_track, state.steer_hist
    veh_parts = state.veh_parts
    veh_tracks = state.veh_tracks
    veh_hist = state.veh_hist
    ctrl, ctrl_track, ctrl_hist, ctrl_t = state.ctrl, state.ctrl_track, state.ctrl_hist, state.ctrl_t
    vehicle_t = state.vehicle_t
    rejected = 0
    unknown = 0
    foreign = False
    bus_error = inputs.bus_error
    # the vehicle state: combined from its parts when every part carries the same, new
    # sequence value (see the drain below)
    vehicle = state.vehicle
    veh_seq = state.veh_seq
    new_sample = False
    window = p.pair_window

    # ---- decode -----------------------------------------------------------
    by_id = p.by_id
    max_step = p.max_counter_step
    stale = p.stale_after
    frames = inputs.frames
    parts: list | None = None  # veh_parts and veh_tracks as lists, once a vehicle frame came
    tracks: list | None = None
    data: Any  # bytes, or a can.Message's bytearray
    ext: Any
    err: Any
    for f in frames:
        if isinstance(f, tuple):  # a Frame, or a plain tuple in its field order
            fid, data, dlc, ext, err = f[0], f[1], f[2], f[3], f[4]
        else:  # a can.Message, or any frame alike
            fid, data, dlc, ext, err = f.arbitration_id, f.data, f.dlc, f.is_extended_id, f.is_error_frame
        if err:
            bus_error = True
            continue
        entry = by_id.get(fid)
        if entry is None or entry[4] != bool(ext):
            unknown += 1
            continue
        codec, group, vi, check, _, modulus = entry
        if group == G_COMMAND:
            foreign = True
            continue
        if group == G_STATUS:
            continue  # another runtime's status frame: its command frames are what matter
        reason, values, counter, seq = check(data, dlc)
        if group == G_STEERING:
            if modulus >= 0:
                reason, steer_track = track_counter(reason, counter, steer_track, t, stale, modulus, max_step)
            ok = reason is OK  # (an enum member: compared by identity, natively)
            if ok:
                steer, steer_t = values, t
            elif steer_hist == 0:
                events.append(("frame_rejected", {"message": codec.name, "reason": reason.name}))
            steer_hist = ((steer_hist << 1) | (0 if ok else 1)) & wmask
        elif group == G_VEHICLE:
            if modulus >= 0:
                if tracks is None:
                    tracks = list(veh_tracks)
                reason, tracks[vi] = track_counter(reason, counter, tracks[vi], t, stale, modulus, max_step)
            ok = reason is OK
            if ok:
                if parts is None:
                    parts = list(veh_parts)
                parts[vi] = (seq, values, t)
                # Combined as soon as an instant is complete, not only at the end of the
                # drain: a drain that ends between the parts of the next instant (after a
                # held-up cycle, say) still yields the complete one it holds.
                seq0: int = parts[0][0]
                complete = True
                for part in parts:  # every part of one instant, each unused and received just now
                    part_seq: int = part[0]
                    part_t: float | None = part[2]
                    if part_seq != seq0 or part_t is None or t - part_t > window:
                        complete = False
                        break
                # (a simulator repeating the same frames is not fresh: it goes stale)
                if complete and (seq0 < 0 or seq0 != veh_seq):
                    veh_seq = seq0
                    combined: tuple = parts[0][1]
                    for j in range(1, len(parts)):
                        combined += parts[j][1]
                    vehicle = p.veh_pick(combined + ZERO_TAIL)
                    vehicle_t, new_sample = t, True
                    for j in range(len(parts)):  # used
                        part = parts[j]
                        parts[j] = (part[0], part[1], None)
            elif veh_hist == 0:
                events.append(("frame_rejected", {"message": codec.name, "reason": reason.name}))
            veh_hist = ((veh_hist << 1) | (0 if ok else 1)) & wmask
        else:  # control
            if modulus >= 0:
                reason, ctrl_track = track_counter(reason, counter, ctrl_track, t, math.inf, modulus, max_step)
            ok = reason is OK
            if ok:
                ctrl, ctrl_t = values, t
            ctrl_hist = ((ctrl_hist << 1) | (0 if ok else 1)) & wmask
        if not ok:
            rejected += 1

    if parts is not None:
        veh_parts = tuple(parts)
    if tracks is not None:
        veh_tracks = tuple(tracks)

    # ---- lane errors and guidance ----------------------------------------
    hints = state.hints
    lane = state.lane
    d_y, d_theta = state.d_y, state.d_theta
    if new_sample and vehicle is not None:  # (a new sample is never None)
        x: float = vehicle[0]
        y: float = vehicle[1]
        yaw: float = vehicle[2]
        speed: float = vehicle[3]
        chi = yaw
        if p.use_sideslip:
            beta: float = vehicle[5]
            chi = yaw + beta
        hv, hn, hf = hints
        ey, eth, s_veh, o_veh, h_veh, k_veh, code, s_near, s_far = lane_error_values(
            p.course, x, y, chi, speed, p.t_near, p.t_far,
            hv if hv is not None else _NAN, hn if hn is not None else _NAN, hf if hf is not None else _NAN)
        hints = _tnew(LANE_HINTS, (s_veh, s_near, s_far))
        lane = (ey, eth, s_veh, o_veh, h_veh, k_veh, STATUS_BY_CODE[code])
        d_y = differentiate(d_y, ey, t, p.diff_tau, p.diff_max_dt)
        d_theta = differentiate(d_theta, eth, t, p.diff_tau, p.diff_max_dt, angular=True)
    e_y: float = lane[0]
    e_theta: float = lane[1]
    station: float = lane[2]
    offset: float = lane[3]
    lane_code: int = lane[6]

    # control frame: enable request, preset, reset
    preset = state.preset
    if ctrl is not None and ctrl_t is not None:  # (set together)
        i = p.ctrl_enable_i
        requested = bool(ctrl[i]) if i >= 0 else p.enable_on_start
        if t - ctrl_t > p.control_timeout:
            requested = False  # the host went silent: withdraw its request (ramp-out)
        i = p.ctrl_reset_i
        reset = bool(ctrl[i]) if i >= 0 else False
        i = p.ctrl_preset_i
        if i >= 0:
            idx = int(ctrl[i])
            if 0 <= idx < len(p.preset_gains):
                if idx != preset:
                    events.append(("preset_changed", {"preset": p.preset_names[idx]}))
                preset = idx
    else:
        requested, reset = p.enable_on_start, False
    reset = reset or inputs.reset
    gains = p.preset_gains[preset] if preset >= 0 else p.gains
    t_lat, t_lat_rate, t_head, t_head_rate = guidance_values(gains, e_y, d_y.derivative, e_theta,
                                                            d_theta.derivative)
    raw = t_lat + t_lat_rate + t_head + t_head_rate  # GuidanceTerms.total

    # ---- watchdog: faults, inhibits, lane change ------------------------
    cycle = inputs.cycle
    missed = inputs.missed
    misses = state.misses
    if missed:
        misses = misses + tuple(range(cycle - missed, cycle))
    if misses and misses[0] <= cycle - p.miss_window:
        misses = tuple([c for c in misses if c > cycle - p.miss_window])

    fault = F_NONE
    steer_age = (t - steer_t) if steer_t is not None else _NAN
    veh_age = (t - vehicle_t) if vehicle_t is not None else _NAN
    unit_state = -1
    if steer is not None and p.steer_unit_i >= 0:
        unit_state = int(steer[p.steer_unit_i])
    if bus_error:
        fault = Fault.BUS_ERROR
    elif inputs.tx_failed:
        fault = Fault.SEND_FAILED
    elif foreign and p.foreign_command_faults:
        fault = Fault.FOREIGN_COMMAND
    elif steer_t is not None and steer_age > p.stale_after:
        fault = Fault.STEERING_STALE
    elif vehicle_t is not None and veh_age > p.stale_after:
        fault = Fault.VEHICLE_STALE
    elif steer_hist and steer_hist.bit_count() >= p.invalid_to_fault:  # (0: nothing to count)
        fault = Fault.STEERING_INVALID
    elif veh_hist and veh_hist.bit_count() >= p.invalid_to_fault:
        fault = Fault.VEHICLE_INVALID
    elif ctrl_hist and ctrl_hist.bit_count() >= p.invalid_to_fault:
        fault = Fault.CONTROL_INVALID
    elif unit_state in p.unit_state_fault:
        fault = Fault.STEERING_UNIT_FAULT
    elif len(misses) >= p.misses_to_fault:
        fault = Fault.DEADLINE_MISSED

    inhibit = I_NONE
    lane_change = False
    if steer is None or vehicle is None:
        inhibit = Inhibit.WAITING_FOR_INPUTS
    else:
        if unit_state >= 0 and unit_state not in p.unit_state_ready:
            inhibit = Inhibit.UNIT_NOT_READY
        elif _speed_of(vehicle) < p.min_speed:
            inhibit = Inhibit.LOW_SPEED
        elif lane_code != 0 or abs(offset) > p.max_course_offset:
            inhibit = I_OFF_COURSE
        # a lane change is judged on the course only: far off it (a reset or another road),
        # the vehicle is inhibited and guidance resumes by itself when it is back
        lane_change = inhibit != I_OFF_COURSE and (
            abs(offset) > p.lane_half_width + p.lane_change_margin
            or (p.turn_signal_inhibits and vehicle[6] in p.turn_signal_active))

    prev_cmd_t = state.prev_cmd_t
    dt_cmd = (t - prev_cmd_t) if prev_cmd_t is not None else p.period
    sup_prev = state.sup
    lim = p.limits
    sup = supervise_values(sup_prev, fault, requested, reset, lane_change, inhibit, inputs.shutdown,
                           t, dt_cmd, lim.ramp_in_s, lim.ramp_out_s, p.lane_change_rearm_s)

    # ---- limiter, encode, independent check ------------------------------
    prev = state.prev_cmd
    if sup.mode == M_FAULT:
        target, exact, cmd = 0.0, 0.0, 0.0
    else:
        target, exact, cmd = limit_values(state.prev_exact, raw, sup.gain, dt_cmd, lim,
                                   fading=sup.gain < sup_prev.gain)
    enable = cmd != 0.0 or (sup.gain > 0.0 and sup.mode != M_FAULT)
    cmd_counter = state.cmd_counter
    modulus = p.cmd_modulus
    if inputs.tx_failed & 1 and modulus > 0:  # (a modulus of 0: no counter)
        # the last command never reached the bus: reuse its counter, so the receiver sees
        # an unbroken sequence and accepts this (zero) command at once
        cmd_counter = (cmd_counter - 1) % modulus
    payload = _encode_command(p, cmd, enable, cmd_counter)
    sent_torque, sent_enable = _read_back(p, payload)
    violation = check_command(sent_torque, sent_enable, prev, dt_cmd, lim)
    violation_count = state.violation_count
    if violation != V_OK:
        violation_count += 1
        events.append(("output_check_failed", {"violation": violation.name, "torque_nm": sent_torque,
                                               "previous_nm": prev}))
        payload = _encode_command(p, 0.0, False, cmd_counter)
        sent_torque, sent_enable, exact = 0.0, False, 0.0
        sup = Supervision(M_FAULT, Fault.OUTPUT_CHECK, 0.0, sup.requested_prev, sup.reset_prev, None, State.FAULT)
    if modulus > 0:
        cmd_counter = (cmd_counter + 1) % modulus

    if sup.state != sup_prev.state or sup.fault != sup_prev.fault:
        events.append(("state_changed", {"from": sup_prev.state.name, "to": sup.state.name,
                                         "fault": sup.fault.name, "inhibit": inhibit.name}))

    late_count = state.late_count + (1 if inputs.late else 0)
    missed_count = state.missed_count + missed
    status = None
    status_counter = state.status_counter
    status_encode = p.status_encode
    if status_encode is not None and cycle % p.status_every == 0:
        status = status_encode(p.status_pick((sup.state, sup.fault, e_y, e_theta, late_count % 256, missed_count % 256)),
                           status_counter)
        if p.status_modulus > 0:
            status_counter = (status_counter + 1) % p.status_modulus

    new_state = _tnew(STEP_STATE, (
        steer, steer_t, steer_track, steer_hist,
        veh_parts, veh_tracks, veh_hist, vehicle, vehicle_t, veh_seq,
        ctrl, ctrl_track, ctrl_hist, ctrl_t, preset,
        hints, lane, d_y, d_theta, sup,
        sent_torque, exact, t, cmd_counter, status_counter, misses,
        late_count, missed_count,
        state.rejected_count + rejected, state.unknown_count + unknown, violation_count,
    ))
    out = _tnew(CYCLE_OUTPUTS, (payload, status, sent_torque, sent_enable, tuple(events) if events else ()))

    sv = p.steer_pick(steer + NAN_TAIL) if steer is not None else (_NAN, _NAN, _NAN, _NAN)
    veh = vehicle if vehicle is not None else (_NAN, _NAN, _NAN, _NAN, _NAN, _NAN, 0)
    rec = _tnew(CYCLE_RECORD, (
        cycle, t, len(frames), rejected,
        sv[0], sv[1], sv[2], sv[3], unit_state,
        steer_age,
        veh[0], veh[1], veh[2], veh[3], veh[4], veh[6], veh_age, new_sample,
        station, offset, lane[6], e_y, d_y.derivative, e_theta, d_theta.derivative,
        t_lat, t_lat_rate, t_head, t_head_rate, raw,
        sup.gain, target, sent_torque, sent_enable, 0 if violation is V_OK else int(violation),
        sup.state, sup.fault, inhibit, lane_change, requested, preset,
        missed, inputs.late, bus_error, inputs.shutdown,
    ))
    return new_state, out, rec


def _encode_command(p: StepParams, torque: float, enable: bool, counter: int) -> bytes:
    """The command payload (the protocol's command codec, via ``p``)."""
    ti, ei = p.cmd_torque_i, p.cmd_enable_i
    n = p.cmd_nfields
    encode = p.cmd_encode  # (codec.encode)
    if n == 2 and ei >= 0:  # the usual layout: torque and enable, no tuple to fill
        e = 1.0 if enable else 0.0
        return encode((torque, e) if ti == 0 else (e, torque), counter)
    vals = [0.0] * n
    vals[ti] = torque
    if ei >= 0:
        vals[ei] = 1.0 if enable else 0.0
    return encode(vals, counter)


def zero_frame_reads_back(codec: MessageCodec) -> bool:
    """Does a zero, disabled command of this layout decode back as exactly that?"""
    ti = codec.logical.index("torque_request")
    ei = codec.logical.index("enable") if "enable" in codec.logical else -1
    vals = [0.0] * len(codec.logical)
    reason, values, _, _ = codec.check(codec.encode(vals, 0), codec.length)
    return reason == OK and values[ti] == 0.0 and (ei < 0 or values[ei] == 0)


def _read_back(p: StepParams, payload: bytes) -> tuple[float, bool]:
    """Torque and enable as a receiver decodes them from the command payload."""
    reason, got, _, _ = p.cmd_check(payload, len(payload))
    if reason is not OK:
        return math.nan, False
    values: tuple = got
    torque: float = values[p.cmd_torque_i]
    enable = bool(values[p.cmd_enable_i]) if p.cmd_enable_i >= 0 else torque != 0.0
    return torque, enable
