"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The control step, as composed phases.

``step(params, state, inputs, t) -> (state, outputs, record)`` is pure and
deterministic: no clock, bus, file or global inside. Time is an argument (the
cycle's nominal time, ``cycle · period``), frames are passed in, frames come out.
The live loop, the lock-step simulator and the replay all call this one function,
so a replayed log reproduces the live commands exactly.

One cycle is the diagram of the thesis' Figure 2.13, a phase a line::

    drain        frames → feed samples              (feeds.py)
    track_lane   vehicle sample → lane errors        (lane.py)
    read_host    control sample → request, preset    (host.py)
    guidance     lane errors → raw torque            (guidance.py)
    watch        inputs → fault, inhibit, lane change (watchdog.py)
    supervise    conditions → state, ramp gain       (supervisor.py)
    switch_unit  unit lifecycle → mode request       (lifecycle.py; units that have one)
    command      limiter → encode → output check     (command.py, limits.py, checker.py)
    report       status frame, record, events        (below)

Each phase is a pure function of its own part of the state (:class:`StepState` is
made of those parts) and returns its own named result.

Frames are :class:`hgs_runtime.core.frames.Frame` (or anything with ``can.Message``'s
attributes: a ``can.Message`` steps alike).
"""

from __future__ import annotations

import math
from operator import itemgetter
from typing import Any, Callable, Final, NamedTuple, Sequence

from .command import Command, CommandConfig, CommandLayout, CommandState, command, dt_since_command
from ..course import Course
from .feeds import (Drained, FeedConfig, Feeds, FeedTables, SteeringSample, VehicleSample, drain,
                    initial_feeds)
from .frames import Frame
from .guidance import GuidanceTerms, guidance_terms
from .host import HostConfig, HostRequest, read_host
from .lane import Lane, LaneConfig, LaneErrors, track_lane
from .lifecycle import LifecycleState, lifecycle
from ..protocol import LOGICAL_SIGNALS, Protocol, RejectReason
from .supervisor import Inhibit, Mode, Ramps, Supervision, SupervisorInputs, supervise
from .watchdog import Conditions, WatchdogConfig, recent_misses, watch

__all__ = ["Frame", "StepConfig", "StepTables", "StepParams", "StepState", "CycleInputs", "CycleOutputs",
           "CycleRecord", "RECORD_FIELDS", "initial_state", "step"]


# ---------------------------------------------------------------------------
# parameters: what the user sets, and what is derived from the protocol and course


class StepConfig:
    """The tunables of every phase (from the config file, presets and ``--set``)."""

    def __init__(self, *, period: float, feeds: FeedConfig, lane: LaneConfig, host: HostConfig,
                 watchdog: WatchdogConfig, ramps: Ramps, command: CommandConfig, status_every: int,
                 initial_preset: int, lifecycle: Any = None) -> None:
        self.period: Final = period  # s
        self.feeds: Final = feeds
        self.lane: Final = lane
        self.host: Final = host
        self.watchdog: Final = watchdog
        self.ramps: Final = ramps
        self.command: Final = command  # the limiter's limits and the checker's envelope
        self.status_every: Final = status_every  # send the status frame every N cycles
        self.initial_preset: Final = initial_preset  # -1: the config's own gains
        self.lifecycle: Final = lifecycle  # the unit's LifecycleConfig (hgs_runtime.core.lifecycle), None: none


# the status signals in their one order (the protocol's); the report phase builds its values so
STATUS_VALUES: Final = tuple(LOGICAL_SIGNALS["status"])  # state, fault_code, e_y, e_theta, late_cycles, missed_cycles


class StatusLayout:
    """The status message as the report phase writes it."""

    def __init__(self, protocol: Protocol) -> None:
        codec = protocol.status
        assert codec is not None
        self.encode: Final = codec.encode  # (values, counter) -> payload
        self.modulus: Final = codec.modulus if codec.counter is not None else 0  # 0: no counter
        order = [STATUS_VALUES.index(n) for n in codec.logical]
        self.pick: Final = _picker(order)  # STATUS_VALUES-ordered tuple -> the codec's fields


def _picker(indices: list[int]) -> Callable[[tuple], tuple]:
    if len(indices) == 1:
        i = indices[0]
        return lambda values: (values[i],)
    return itemgetter(*indices)


class StepTables:
    """What the phases derive from the protocol and the course, built in one place."""

    def __init__(self, protocol: Protocol, course: Course, lifecycle: Any = None,
                 feeds: FeedConfig | None = None) -> None:
        self.feeds: Final = FeedTables(protocol, feeds)
        # with a lifecycle, the mode request is the enable: on is its last switch-on request
        self.command: Final = CommandLayout(
            protocol.command, protocol.command_extra,
            mode_on=lifecycle.switch_on[-1].request if lifecycle is not None else -1,
            mode_idle=lifecycle.idle if lifecycle is not None else 0)
        self.status: Final = StatusLayout(protocol) if protocol.status is not None else None
        self.sideslip_mapped: Final = self.feeds.sideslip_mapped
        self.lane_half_width: Final = course.lane_width / 2.0  # m


class StepParams:
    """Everything the step needs that does not change while it runs: the tunables, the
    protocol and course, and the tables derived from those two (always together: there
    is no way to change one without the others being derived anew)."""

    def __init__(self, config: StepConfig, protocol: Protocol, course: Course) -> None:
        self.config: Final = config
        self.protocol: Final = protocol
        self.course: Final = course
        self.tables: Final = StepTables(protocol, course, config.lifecycle, config.feeds)

    @property
    def period(self) -> float:
        return self.config.period


# ---------------------------------------------------------------------------
# state, inputs and outputs


class Counts:
    """Running counts of the trial (the status frame's and the shells')."""

    def __init__(self, *, late: int = 0, missed: int = 0, rejected: int = 0, unknown: int = 0,
                 status_counter: int = 0, by_reason: tuple = (), jumps: int = 0) -> None:
        self.late: Final = late  # late cycles
        self.missed: Final = missed  # missed cycles
        self.rejected: Final = rejected  # mapped input frames rejected
        self.unknown: Final = unknown  # frames of unmapped ids
        self.status_counter: Final = status_counter  # the next status frame's counter
        self.by_reason: Final = by_reason  # rejected frames by RejectReason value (index), () before the first
        self.jumps: Final = jumps  # datagram sequence numbers that skipped ahead


def add_reasons(by_reason: tuple, rejections: list) -> tuple:
    """``by_reason`` with this cycle's ``rejections`` (the drain's (message, reason name)
    pairs) counted in by reason."""
    counts = list(by_reason)
    for _, name in rejections:
        i: int = int(RejectReason[name])
        while len(counts) <= i:
            counts.append(0)
        counts[i] += 1
    return tuple(counts)


class StepState:
    """The step's state: one part per phase."""

    def __init__(self, *, feeds: Feeds, preset: int, lane: Lane = Lane(), sup: Supervision = Supervision(),
                 command: CommandState = CommandState(), misses: tuple = (), counts: Counts = Counts(),
                 unit: Any = None) -> None:
        self.feeds: Final = feeds  # drain
        self.preset: Final = preset  # host: the preset in force (-1: the config's own gains)
        self.lane: Final = lane  # lane errors and their derivatives
        self.sup: Final = sup  # supervisor
        self.command: Final = command  # limiter, counter, checker
        self.misses: Final = misses  # watchdog: cycle indices of recent deadline misses
        self.counts: Final = counts  # report
        self.unit: Final = unit  # the unit's LifecycleState (None: the unit has no lifecycle)


def initial_state(params: StepParams) -> StepState:
    return StepState(feeds=initial_feeds(params.tables.feeds), preset=params.config.initial_preset,
                     unit=LifecycleState() if params.config.lifecycle is not None else None)


class CycleInputs:
    """What the shell gives the step each cycle besides the time."""

    def __init__(self, cycle: int, frames: Sequence = (), *, missed: int = 0, late: bool = False,
                 tx_failed: int = 0, bus_error: bool = False, shutdown: bool = False, reset: bool = False) -> None:
        self.cycle: Final = cycle
        self.frames: Final = frames  # received since the last cycle, oldest first
        self.missed: Final = missed  # cycles skipped just before this one
        self.late: Final = late  # this cycle started later than the late threshold
        self.tx_failed: Final = tx_failed  # the previous cycle's sends that failed: bit 0 command, bit 1 status
        self.bus_error: Final = bus_error  # the bus reported an error (state change, error frame)
        self.shutdown: Final = shutdown  # ramp out and stop
        self.reset: Final = reset  # fault reset from the operator (besides the control frame)


class CycleOutputs:
    """What the shell sends and logs after the cycle."""

    def __init__(self, *, command: bytes, status: bytes | None, torque: float, enable: bool, events: tuple,
                 extra: tuple = (), rejections: tuple = (), unit_off: bool = True) -> None:
        self.command: Final = command  # the command frame payload (always sent)
        self.extra: Final = extra  # the further command messages' payloads (protocol.command_extra), sent after it
        self.rejections: Final = rejections  # ((message, reason name), ...) of the input frames the drain rejected
        self.unit_off: Final = unit_off  # the unit is switched off after a shutdown (always, without a lifecycle)
        self.status: Final = status  # the status frame payload, when due
        self.torque: Final = torque  # N·m, the commanded torque in the frame
        self.enable: Final = enable
        self.events: Final = events  # ((event, {fields}), ...) for the shell to log


class CycleRecord(NamedTuple):
    """Every input, intermediate term and decision of one cycle (a row of cycles.csv)."""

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


RECORD_FIELDS: Final = CycleRecord._fields
CYCLE_RECORD: Final = CycleRecord  # (a Final name: read natively when compiled)
TUPLE_NEW: Final = tuple.__new__


def cycle_record(
        *, cycle: int, t_s: float, frames: int, rejected: int, driver_torque_nm: float, wheel_angle_rad: float,
        wheel_rate_radps: float, motor_torque_nm: float, unit_state: int, steering_age_s: float, x_m: float,
        y_m: float, yaw_rad: float, speed_mps: float, yaw_rate_radps: float, turn_signal: int,
        vehicle_age_s: float, new_vehicle_sample: bool, station_m: float, lateral_offset_m: float,
        course_status: Any, e_y_m: float, de_y_mps: float, e_theta_rad: float, de_theta_radps: float,
        term_lateral_nm: float, term_lateral_rate_nm: float, term_heading_nm: float, term_heading_rate_nm: float,
        torque_raw_nm: float, ramp_gain: float, torque_target_nm: float, guidance_torque_nm: float, enable: bool,
        violation: int, state: Any, fault: Any, inhibit: Any, lane_change: bool, requested: bool, preset: int,
        missed: int, late: bool, bus_error: bool, shutdown: bool) -> CycleRecord:
    """A :class:`CycleRecord` built by name. (The named tuple's own constructor is interpreted
    Python, about 2 µs for 45 fields; this keyword-only function is compiled, and
    ``tests/test_hot_path_rules.py`` holds its parameters and tuple to ``RECORD_FIELDS``.)"""
    return TUPLE_NEW(CYCLE_RECORD, (
        cycle, t_s, frames, rejected, driver_torque_nm, wheel_angle_rad, wheel_rate_radps, motor_torque_nm,
        unit_state, steering_age_s, x_m, y_m, yaw_rad, speed_mps, yaw_rate_radps, turn_signal, vehicle_age_s,
        new_vehicle_sample, station_m, lateral_offset_m, course_status, e_y_m, de_y_mps, e_theta_rad,
        de_theta_radps, term_lateral_nm, term_lateral_rate_nm, term_heading_nm, term_heading_rate_nm,
        torque_raw_nm, ramp_gain, torque_target_nm, guidance_torque_nm, enable, violation, state, fault, inhibit,
        lane_change, requested, preset, missed, late, bus_error, shutdown))


# ---------------------------------------------------------------------------
# the step


def step(params: StepParams, state: StepState, inputs: CycleInputs,
         t: float) -> tuple[StepState, CycleOutputs, CycleRecord]:
    """One control cycle. Returns ``(new_state, CycleOutputs, CycleRecord)``."""
    cfg, tables = params.config, params.tables
    events: list = []
    feeds, drained = drain(cfg.feeds, tables.feeds, state.feeds, inputs.frames, t, events)
    lane = track_lane(cfg.lane, params.course, state.lane, feeds.vehicle.sample, drained.new_vehicle_sample,
                      tables.sideslip_mapped, t)
    host = read_host(cfg.host, feeds.control, state.preset, inputs.reset, t, events)
    errors = lane.errors
    terms = guidance_terms(host.gains, errors.e_y, lane.d_y.derivative, errors.e_theta, lane.d_theta.derivative)
    misses = recent_misses(state.misses, inputs.cycle, inputs.missed, cfg.watchdog.miss_window)
    conditions = watch(cfg.watchdog, feeds, drained, errors, tables.lane_half_width, inputs.bus_error,
                       inputs.tx_failed, misses, t)
    dt = dt_since_command(cfg.command, state.command, t)
    sup = supervise(state.sup, SupervisorInputs(
        fault=conditions.fault, requested=host.requested, reset=host.reset, lane_change=conditions.lane_change,
        inhibit=conditions.inhibit, shutdown=inputs.shutdown), t, dt, cfg.ramps)
    unit, request, unit_off = switch_unit(cfg, state, feeds, host.requested, host.reset, inputs.shutdown, t, events,
                                          sup.mode is Mode.FAULT)
    command_state, cmd = command(cfg.command, tables.command, state.command, terms.total, sup, state.sup,
                                 inputs.tx_failed, t, dt, events, request)
    return report(params, state, inputs, t, events, feeds=feeds, drained=drained, lane=lane, host=host,
                  terms=terms, conditions=conditions, misses=misses, command_state=command_state, cmd=cmd,
                  unit=unit, unit_off=unit_off)


def switch_unit(cfg: StepConfig, state: StepState, feeds: Feeds, requested: bool, reset: bool, shutdown: bool,
                t: float, events: list, fault: bool = False) -> tuple[Any, int, bool]:
    """The lifecycle phase, for a unit that has one (:mod:`hgs_runtime.core.lifecycle`): (its new
    state, the mode request to send, whether a shutdown has switched it off). The unit is
    wanted on while guidance is requested or a torque is still being sent, never in a fault
    cycle (whose frame must be disabled: the output checker's ENABLED_WHEN_OFF), and is switched
    off once a shutdown has ramped the torque out; its state feedback counts while the
    steering feed is fresh. Without a lifecycle: (None, -1, True)."""
    lc = cfg.lifecycle
    if lc is None:
        return None, -1, True
    sample = feeds.steering.sample
    seen = feeds.steering.t
    fresh = sample is not None and seen is not None and t - seen <= cfg.feeds.stale_after
    unit_state = sample.unit_state if fresh and sample.unit_state >= 0 else None
    sent = state.command.sent
    new, out = lifecycle(lc, state.unit, unit_state=unit_state, want_on=not fault and (requested or sent != 0.0),
                         shutdown=shutdown and sent == 0.0 and state.sup.gain == 0.0, t=t, reset=reset)
    if out.events:
        events.extend(out.events)
    return new, out.request, out.off_done


# ---------------------------------------------------------------------------
# the report phase


def _state_changed(before: Supervision, after: Supervision, inhibit: Inhibit, events: list) -> None:
    if after.state is not before.state or after.fault is not before.fault:
        events.append(("state_changed", {"from": before.state.name, "to": after.state.name,
                                         "fault": after.fault.name, "inhibit": inhibit.name}))


def _status_frame(layout: StatusLayout | None, every: int, cycle: int, sup: Supervision, errors: LaneErrors,
                  late: int, missed: int, counter: int) -> tuple[bytes | None, int]:
    """The status payload when one is due (None otherwise), and the next status counter."""
    if layout is None or cycle % every != 0:
        return None, counter
    values = (sup.state, sup.fault, errors.e_y, errors.e_theta, late % 256, missed % 256)
    payload = layout.encode(layout.pick(values), counter)  # (values in STATUS_VALUES order)
    return payload, (counter + 1) % layout.modulus if layout.modulus > 0 else counter


def report(params: StepParams, state: StepState, inputs: CycleInputs, t: float, events: list, *, feeds: Feeds,
           drained: Drained, lane: Lane, host: HostRequest, terms: GuidanceTerms, conditions: Conditions,
           misses: tuple, command_state: CommandState, cmd: Command, unit: Any = None,
           unit_off: bool = True) -> tuple[StepState, CycleOutputs, CycleRecord]:
    """The report phase: the status frame, the events, the new state and the cycle record."""
    sup = cmd.supervision
    _state_changed(state.sup, sup, conditions.inhibit, events)
    before = state.counts
    late, missed = before.late + (1 if inputs.late else 0), before.missed + inputs.missed
    status, status_counter = _status_frame(params.tables.status, params.config.status_every, inputs.cycle, sup,
                                           lane.errors, late, missed, before.status_counter)
    rejections = drained.rejections
    counts = Counts(late=late, missed=missed, rejected=before.rejected + drained.rejected,
                    unknown=before.unknown + drained.unknown, status_counter=status_counter,
                    by_reason=add_reasons(before.by_reason, rejections) if rejections else before.by_reason,
                    jumps=before.jumps + drained.jumps)
    new_state = StepState(feeds=feeds, preset=host.preset, lane=lane, sup=sup, command=command_state,
                          misses=misses, counts=counts, unit=unit)
    outputs = CycleOutputs(command=cmd.payload, status=status, torque=cmd.torque, enable=cmd.enable,
                           events=tuple(events) if events else (), extra=cmd.extras,
                           rejections=tuple(rejections) if rejections else (), unit_off=unit_off)
    record = _record(inputs, t, feeds, drained, lane, host, terms, conditions, cmd)
    return new_state, outputs, record


def _record(inputs: CycleInputs, t: float, feeds: Feeds, drained: Drained, lane: Lane, host: HostRequest,
            terms: GuidanceTerms, conditions: Conditions, cmd: Command) -> CycleRecord:
    s = feeds.steering.sample
    steering: SteeringSample = s if s is not None else NO_STEERING
    v = feeds.vehicle.sample
    vehicle: VehicleSample = v if v is not None else NO_VEHICLE
    errors = lane.errors
    sup = cmd.supervision
    return cycle_record(
        cycle=inputs.cycle, t_s=t, frames=len(inputs.frames), rejected=drained.rejected,
        driver_torque_nm=steering.driver_torque, wheel_angle_rad=steering.wheel_angle,
        wheel_rate_radps=steering.wheel_rate, motor_torque_nm=steering.motor_torque,
        unit_state=steering.unit_state, steering_age_s=conditions.steering_age,
        x_m=vehicle.x, y_m=vehicle.y, yaw_rad=vehicle.yaw, speed_mps=vehicle.speed,
        yaw_rate_radps=vehicle.yaw_rate, turn_signal=vehicle.turn_signal,
        vehicle_age_s=conditions.vehicle_age, new_vehicle_sample=drained.new_vehicle_sample,
        station_m=errors.station, lateral_offset_m=errors.lateral_offset, course_status=errors.status,
        e_y_m=errors.e_y, de_y_mps=lane.d_y.derivative, e_theta_rad=errors.e_theta,
        de_theta_radps=lane.d_theta.derivative,
        term_lateral_nm=terms.lateral, term_lateral_rate_nm=terms.lateral_rate, term_heading_nm=terms.heading,
        term_heading_rate_nm=terms.heading_rate, torque_raw_nm=terms.total,
        ramp_gain=sup.gain, torque_target_nm=cmd.target, guidance_torque_nm=cmd.torque, enable=cmd.enable,
        violation=int(cmd.violation), state=sup.state, fault=sup.fault, inhibit=conditions.inhibit,
        lane_change=conditions.lane_change, requested=host.requested, preset=host.preset, missed=inputs.missed,
        late=inputs.late, bus_error=inputs.bus_error or drained.bus_error, shutdown=inputs.shutdown)


NAN: Final = math.nan
NO_STEERING: Final = SteeringSample(driver_torque=NAN, wheel_angle=NAN, wheel_rate=NAN, motor_torque=NAN,
                                    unit_state=-1)
NO_VEHICLE: Final = VehicleSample(x=NAN, y=NAN, yaw=NAN, speed=NAN, yaw_rate=NAN, sideslip=NAN, turn_signal=0,
                                  sequence=-1)
