"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The simulated far side of the bus: steering unit + vehicle + driver, as frames.

:class:`PlantNode` is deterministic and clock-free, like the control step. It
encodes what a steering unit and a driving simulator would send (with the DBC
mapping of the config: counters, CRC, sequence) and takes the runtime's command
frames in. The lock-step simulator calls it directly; the emulator
(:mod:`hgs_runtime.sim.emulator`) puts it on a real bus.

Each steering message is sent at its own declared period (a profile's
``messages.<NAME>.period_s``; 0, the default, is the node's cycle): it is due on its own grid
of whole periods, ``n·P``, and goes out in the first cycle at or after that time
(:func:`next_send`). A period that is not a multiple of the cycle keeps its mean rate exactly
and comes out with gaps of whole cycles around it (50 Hz from 120 Hz cycles: 3, 2, 3, 2, 2
cycles, 20 ms on average), each frame less than one cycle after its nominal time; a period
shorter than the cycle is sent every cycle. The unit's lifecycle and safety run every cycle
whichever frames are due, and a message's counter steps once per frame it sends. The vehicle
state goes out every cycle.

The emulated steering unit enforces its own safety, independent of the runtime:

* a command frame with a bad DLC, CRC or counter is ignored (and counted);
* no valid command for more than ``command_timeout_s`` (``sim.unit_command_timeout_s``,
  50 ms) → applied torque 0;
* the command is clamped to the motor's own limit (``config/plant.yaml``);
* a disabled command → 0 at once.

The echoed ``motor_torque`` is what the motor applied (after the injected faults).
Fault injection (:class:`Injection`) makes it misbehave on purpose for tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import itemgetter
from typing import Any, Callable, Final

from ..core.conventions import is_finite, wrap_angle
from ..course import Course
from ..core.host import gains_in_force
from ..core.lane import LaneHints, lane_errors
from ..protocol import LOGICAL_SIGNALS, MessageCodec, Protocol, RejectReason
from ..core.feeds import CounterTrack, track_counter
from ..core.frames import Frame, make_frame
from ..configuration.simfiles import PulseParams
from .driver import Driver
from .plant import Plant
from .unit import initial_unit, unit_model, unit_step
from ..protocol.datagrams import UDP_VEHICLE_ID, encode_vehicle

FAULT_KINDS: Final = (
    "drop-steering",  # steering-unit frames not sent
    "drop-vehicle",  # vehicle-state frames not sent
    "delay",  # every outgoing frame held back by `value` seconds (default 0.1)
    "crc",  # steering-unit frames with a wrong CRC
    "counter",  # steering-unit counter frozen
    "wrong-dlc",  # steering-unit frames one byte short
    "vehicle-crc",  # vehicle-state frames with a wrong CRC
    "stall",  # nothing sent at all (node frozen)
    "flood",  # `value` unrelated frames (default 40) per cycle on top
    "second-controller",  # also send torque commands, as a second controller would
    "unit-fault",  # steering unit reports its FAULT state
    "turn-signal",  # turn signal on
    "lane-change",  # the driver changes into the lane on the right
    "ignore-timeout",  # the unit's own 50 ms command timeout disabled (a broken unit)
    "motor-reversed",  # the motor applies every command with the opposite sign (a wiring fault)
    "unit-mirrored",  # every sign of the unit the other way round: it reports angle, rate and torques and
    # applies the command clockwise-positive (a unit whose convention is the opposite of its profile's)
    "torque-scale",  # the motor applies `value` (default 0.5) times the command (a scale fault)
    "command-latency",  # a command takes effect `value` seconds (default 0.04) after it arrived
    "driver-turn",  # the emulated driver holds `value` N·m (default +1, to the left) on the wheel
)


@dataclass(frozen=True)
class Injection:
    kind: str
    start_s: float
    duration_s: float = math.inf
    value: float | None = None

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s

    @classmethod
    def parse(cls, text: str) -> "Injection":
        """``KIND[@START[:DURATION[:VALUE]]]``, e.g. ``crc@5:1``, ``flood@2:3:80``; an empty
        field keeps its default (``torque-scale@0::0.5``: from 0 s on, for ever, 0.5×)."""
        kind, _, when = text.partition("@")
        kind = kind.strip()
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault injection {kind!r}; expected one of {', '.join(FAULT_KINDS)}")
        parts = [p.strip() for p in when.split(":")] if when else []
        if len(parts) > 3:
            raise ValueError(f"fault injection {text!r}: expected KIND[@START[:DURATION[:VALUE]]]")
        start = float(parts[0]) if parts and parts[0] else 0.0
        dur = float(parts[1]) if len(parts) > 1 and parts[1] else math.inf
        val = float(parts[2]) if len(parts) > 2 and parts[2] else None
        return cls(kind, start, dur, val)


@dataclass
class NodeCounters:
    commands_ok: int = 0
    commands_rejected: int = 0
    timeouts: int = 0  # transitions into the command-timeout state
    frames_sent: int = 0


_NO_INJECTIONS: Final[dict[str, Injection]] = {}
R_OK: Final = RejectReason.NONE
SEND_EPS: Final = 1e-9  # s: a message due at the cycle's time (within rounding) is sent in that cycle
# the node's source values are laid out in the logical signals' order (one definition: protocol)
_STEER_SOURCES: Final = tuple(LOGICAL_SIGNALS["steering"])  # driver_torque, wheel_angle, wheel_rate, motor_torque, unit_state
_VEHICLE_SOURCES: Final = tuple(LOGICAL_SIGNALS["vehicle"])  # x, y, yaw, speed, yaw_rate, sideslip, turn_signal


def _source_picker(codec: MessageCodec, sources: tuple[str, ...]) -> Callable[[tuple], Any]:
    """Picks a codec's values, in its field order, out of a tuple laid out as ``sources``."""
    idx = [sources.index(n) for n in codec.logical]
    if len(idx) == 1:
        i = idx[0]
        return lambda values: (values[i],)
    return itemgetter(*idx)


class PlantNode:
    """Steering unit, vehicle and driver behind one bus node (see the module text)."""

    def __init__(self, protocol: Protocol, course: Course, plant: Plant, driver: Driver, period: float,
                 driver_t_near: float = 0.3, driver_t_far: float = 1.0, command_timeout_s: float = 0.05,
                 injections: list[Injection] | None = None, counters: NodeCounters | None = None,
                 lifecycle: Any = None, udp_vehicle: bool = False) -> None:
        self.protocol = protocol
        self.course = course
        self.plant = plant
        self.driver = driver
        self.period = period
        self.driver_t_near = driver_t_near
        self.driver_t_far = driver_t_far
        self.command_timeout_s = command_timeout_s
        self.injections: list[Injection] = list(injections) if injections else []
        self.counters: NodeCounters = counters if counters is not None else NodeCounters()
        self.t = 0.0
        self.udp_vehicle = udp_vehicle  # the vehicle state as the network feed's record (protocol.datagrams), not CAN frames
        self.udp_sequence = 0
        self.cmd_torque = 0.0
        self.cmd_enable = False
        self.cmd_t: float | None = None
        self._pending: list[tuple[float, float, bool | None]] = []  # (due, torque, enable): command-latency
        self.cmd_track = CounterTrack()  # see hgs_runtime.core.feeds.track_counter
        self.timed_out = True
        self.seq = 0
        self.foreign_counter = 0
        self._hints = LaneHints()  # the driver's lane errors' station hints
        self.lane_shift = 0.0
        self.guidance_felt = 0.0
        self.driver_torque = 0.0
        self._active_t = math.nan
        self._active_now: dict[str, Injection] = {}
        p = protocol
        self._cmd = p.command
        self._ti = self._cmd.logical.index("torque_request")
        self._ei = self._cmd.logical.index("enable") if "enable" in self._cmd.logical else -1
        # a further command message carrying the enable (a mode request), when the torque's does not
        self._extra_enable: dict[tuple[int, bool], tuple[Any, int]] = {
            (c.frame_id, c.is_extended): (c.check, c.logical.index("enable"))
            for c in p.command_extra if "enable" in c.logical}
        # no enable signal at all (or a lifecycle's mode request instead): every command enables
        self._no_enable = self._ei < 0 and not self._extra_enable
        # the codecs' functions and fields the cycle uses, looked up once
        self._cmd_check = self._cmd.check
        self._cmd_modulus_rx = self._cmd.modulus if self._cmd.counter is not None else -1
        self._cmd_id, self._cmd_ext = self._cmd.frame_id, self._cmd.is_extended
        # every steering message: (codec, picker of its values from the sensor tuple)
        self._steer = [(sc, _source_picker(sc, _STEER_SOURCES)) for sc in (p.steering_parts or (p.steering,))]
        self.steer_counters = [0] * len(self._steer)
        # what each steering frame needs per cycle, looked up once: (encode, picker, id, extended, length, modulus)
        self._steer_fast = [(sc.encode, pick, sc.frame_id, sc.is_extended, sc.length,
                             sc.modulus if sc.counter is not None else 0) for sc, pick in self._steer]
        # each steering message's own period (0: every cycle, a period no longer than the cycle too)
        # and the time it is next due (see next_send)
        self.steer_periods = [sc.period if sc.period > period + SEND_EPS else 0.0 for sc, _ in self._steer]
        self.steer_due = [0.0] * len(self._steer)
        self._veh = [(vc.encode, vc.frame_id, vc.is_extended, vc.length) for vc in p.vehicle]
        self._veh_picks = [(vc, _source_picker(vc, _VEHICLE_SOURCES)) for vc in p.vehicle]
        seq = p.vehicle[0].sequence
        self._seq_modulus = seq.mask + 1 if seq is not None else 16
        self._cmd_modulus = self._cmd.counter_modulus() if self._cmd.counter is not None else 0
        self._max_step = p.max_counter_step
        self._unit_fault_state = next(iter(sorted(p.unit_state_fault)), 3)
        self._unit_idle_state = p.unit_state_idle
        self._unit_active_state = p.unit_state_active
        # a unit with a lifecycle (hgs_runtime.sim.unit): it takes the mode requests, answers with its state
        # and applies torque only when on
        self._unit_model = unit_model(lifecycle) if lifecycle is not None else None
        self.unit = initial_unit(self._unit_model) if self._unit_model is not None else None
        self.unit_events: list = []  # what the emulated unit did (for the log)
        self._mode_rx: dict[tuple[int, bool], tuple[Any, int]] = {
            (c.frame_id, c.is_extended): (c.check, c.logical.index("mode_request"))
            for c in (p.command, *p.command_extra) if "mode_request" in c.logical}
        self._requests: list[int] = []  # the mode requests received since the last cycle, in order
        self._unit_reports = self._unit_idle_state
        self._unit_on = self._unit_model is None

    def inject(self, injection: Injection) -> None:
        """Add a fault injection while the node runs (an emulated operator turning the wheel, say)."""
        self.injections.append(injection)
        self._active_t = math.nan  # the active set is looked up afresh

    # -- inputs from the runtime --------------------------------------------
    def receive(self, arbitration_id: int, data: "bytes | bytearray | memoryview", dlc: int, t: float,
                is_extended: bool = False) -> None:
        if arbitration_id != self._cmd_id or bool(is_extended) != self._cmd_ext:
            self._receive_extra(arbitration_id, data, dlc, bool(is_extended))
            return
        reason, values, counter, _ = self._cmd_check(data if isinstance(data, bytes) else bytes(data), dlc)
        # the runtime's counter rule; a controller restarted after a gap longer than the
        # unit's own timeout resynchronises at once
        if self._cmd_modulus_rx >= 0:
            reason, self.cmd_track = track_counter(reason, counter, self.cmd_track, t,
                                                   self.command_timeout_s + 1e-9, self._cmd_modulus_rx,
                                                   self._max_step)
        if reason is not R_OK:  # (an enum member: compared by identity)
            self.counters.commands_rejected += 1
            return
        self.counters.commands_ok += 1
        torque: float = values[self._ti]
        enable: bool | None = None  # None: the enable comes from a further command message
        if self._ei >= 0:
            enable = bool(values[self._ei])
        elif self._no_enable:
            enable = True
        if self._mode_rx:
            mode = self._mode_rx.get((arbitration_id, bool(is_extended)))
            if mode is not None:
                self._requests.append(int(values[mode[1]]))
        lag = self._active("command-latency", t) if self.injections else None
        if lag is not None or self._pending:
            delay = 0.0 if lag is None else (lag.value if lag.value is not None else 0.04)
            self._pending.append((t + delay, torque, enable))  # in order, also once the injection ends
            return
        self._take_command(torque, enable, t)

    def _take_command(self, torque: float, enable: bool | None, t: float) -> None:
        """A valid command takes effect at ``t`` (``enable`` None: it comes from a further message)."""
        self.cmd_torque = torque
        if enable is not None:
            self.cmd_enable = enable
        self.cmd_t = t

    def _release(self, t: float) -> None:
        """Commands held back by the command-latency injection take effect when due."""
        pending = self._pending
        while pending and pending[0][0] <= t + 1e-9:
            due, torque, enable = pending.pop(0)
            self._take_command(torque, enable, due)

    def _receive_extra(self, arbitration_id: int, data: "bytes | bytearray | memoryview", dlc: int,
                       is_extended: bool) -> None:
        """A further command message: the enable, or a lifecycle's mode request, where it carries it."""
        mode = self._mode_rx.get((arbitration_id, is_extended))
        if mode is not None:
            reason, values, _, _ = mode[0](data if isinstance(data, bytes) else bytes(data), dlc)
            if reason is R_OK:
                self._requests.append(int(values[mode[1]]))
            else:
                self.counters.commands_rejected += 1
            return
        found = self._extra_enable.get((arbitration_id, is_extended))
        if found is None:
            return
        reason, values, _, _ = found[0](data if isinstance(data, bytes) else bytes(data), dlc)
        if reason is not R_OK:
            self.counters.commands_rejected += 1
            return
        self.cmd_enable = bool(values[found[1]])

    def applied_command(self, t: float) -> tuple[float, bool]:
        """The torque the unit's motor is asked for, after the unit's own checks."""
        if self._pending:
            self._release(t)
        cmd_t = self.cmd_t
        if cmd_t is None or (t - cmd_t > self.command_timeout_s + 1e-9
                             and "ignore-timeout" not in self._actives(t)):
            if not self.timed_out:
                self.counters.timeouts += 1
            self.timed_out = True
            return 0.0, False
        self.timed_out = False
        if not self.cmd_enable or not self._unit_on or not is_finite(self.cmd_torque):
            return 0.0, False
        return self.cmd_torque, True

    # -- outputs to the runtime ---------------------------------------------
    def _actives(self, t: float) -> dict[str, Injection]:
        """The injections active at ``t``, by kind (one shared empty dict when there are none)."""
        if not self.injections:
            return _NO_INJECTIONS
        if t != self._active_t:
            self._active_t = t
            self._active_now = {i.kind: i for i in self.injections if i.active(t)}
        return self._active_now

    def _active(self, kind: str, t: float) -> Injection | None:
        return self._actives(t).get(kind)

    def frames(self, t: float) -> list[Frame]:
        """Frames this node sends at time ``t`` (time stamped ``t``)."""
        self.t = t
        act = self._actives(t)
        if act and "stall" in act:
            return []
        out: list[Frame] = []
        if not (act and "drop-steering" in act):
            self._steering_frames(t, act, out)
        if not (act and "drop-vehicle" in act):
            if self.udp_vehicle:
                out.append(self._vehicle_record(t, act))
            else:
                self._vehicle_frames(t, act, out)
        if act:
            self._injected_frames(t, act, out)
        self.counters.frames_sent += len(out)
        return out

    def _switch_unit(self, t: float) -> None:
        """The emulated unit's lifecycle: the newest mode request taken, its state answered."""
        model, unit = self._unit_model, self.unit
        if model is None or unit is None:
            return
        self.unit, out = unit_step(model, unit, request=tuple(self._requests) if self._requests else None, t=t)
        self._requests = []
        if out.state is not None:
            self._unit_reports = out.state
        self._unit_on = out.applies_torque
        if out.events:
            self.unit_events.extend(out.events)

    def _steering_frames(self, t: float, act: dict[str, Injection], out: list[Frame]) -> None:
        """The steering unit's frames: its sensors, its state, its counters (and the injected faults)."""
        s = self.plant.sensors()
        if self._unit_model is not None:
            self._switch_unit(t)
            unit_state = self._unit_reports
        else:
            unit_state = self._unit_active_state if self.cmd_enable and not self.timed_out else self._unit_idle_state
        if act and "unit-fault" in act:
            unit_state = self._unit_fault_state
        source = (s.driver_torque, s.wheel_angle, s.wheel_rate, s.motor_torque, unit_state)
        if act and "unit-mirrored" in act:
            source = (-s.driver_torque, -s.wheel_angle, -s.wheel_rate, -s.motor_torque, unit_state)
        counters = self.steer_counters
        periods, due = self.steer_periods, self.steer_due
        for i in range(len(self._steer_fast)):
            own = periods[i]
            if own > 0.0:
                if t + SEND_EPS < due[i]:
                    continue
                due[i] = next_send(t, own)
            encode, pick, fid, ext, length, modulus = self._steer_fast[i]
            counter = counters[i]
            payload = encode(pick(source), counter)
            if modulus and not (act and "counter" in act):
                counters[i] = (counter + 1) % modulus
            dlc = length
            if act:
                sc: MessageCodec = self._steer[i][0]
                if "crc" in act and sc.crc is not None:
                    payload = _flip_crc(sc, payload)
                if "wrong-dlc" in act:
                    payload, dlc = payload[:-1], length - 1
            out.append(make_frame(fid, payload, dlc, ext, t))

    def _vehicle_frames(self, t: float, act: dict[str, Injection], out: list[Frame]) -> None:
        """The simulator's vehicle-state frames of one instant, all with its sequence value."""
        st = self.plant.state
        turn = 2 if act and "turn-signal" in act else 0
        source = (st.x, st.y, wrap_angle(st.yaw), st.speed, st.yaw_rate, st.beta, turn)
        seq = self.seq
        for j in range(len(self._veh)):
            encode, fid, ext, length = self._veh[j]
            payload = encode(self._veh_picks[j][1](source), 0, seq)
            if act and "vehicle-crc" in act:
                vc = self._veh_picks[j][0]
                if vc.crc is not None:
                    payload = _flip_crc(vc, payload)
            out.append(make_frame(fid, payload, length, ext, t))
        self.seq = (seq + 1) % self._seq_modulus

    def _vehicle_record(self, t: float, act: dict[str, Injection]) -> Frame:
        """The simulator's vehicle state as one network-feed record, on its reserved id (the
        emulator sends it as a UDP datagram; the lock-step simulation steps it as a frame)."""
        st = self.plant.state
        record = encode_vehicle(sequence=self.udp_sequence, sim_time=t, x=st.x, y=st.y, yaw=wrap_angle(st.yaw),
                                speed=st.speed, yaw_rate=st.yaw_rate, sideslip=st.beta,
                                turn_signal=2 if act and "turn-signal" in act else 0)
        self.udp_sequence = (self.udp_sequence + 1) % 4294967296
        if act and "vehicle-crc" in act:
            record = record[:-1] + bytes([record[-1] ^ 0x55])
        return make_frame(UDP_VEHICLE_ID, record, len(record), True, t)

    def _injected_frames(self, t: float, act: dict[str, Injection], out: list[Frame]) -> None:
        """Frames of a second controller and a flood, when injected."""
        if "second-controller" in act:
            c = self._cmd
            vals = [0.0] * len(c.logical)
            vals[self._ti] = 1.0
            if self._ei >= 0:
                vals[self._ei] = 1.0
            out.append(make_frame(c.frame_id, c.encode(vals, self.foreign_counter), c.length, c.is_extended, t))
            if self._cmd_modulus:
                self.foreign_counter = (self.foreign_counter + 1) % self._cmd_modulus
        flood = act.get("flood")
        if flood is not None:
            n = int(flood.value) if flood.value else 40
            out.extend([make_frame(0x7F0, bytes(8), 8, False, t) for _ in range(n)])

    # -- physics ---------------------------------------------------------------
    def advance(self, dt: float) -> None:
        """Advance plant and driver by ``dt`` with the command the unit accepted."""
        t = self.t
        torque, enabled = self.applied_command(t)
        plant = self.plant
        st = plant.state
        shift = 0.0
        act = self._actives(t)
        if act:
            lc = act.get("lane-change")
            if lc is not None:
                shift = lc.value if lc.value is not None else -self.course.lane_width
            torque = _motor_fault(act, torque)
        errors = lane_errors(self.course, st.x, st.y, st.yaw + st.beta, st.speed, self.driver_t_near,
                             self.driver_t_far, self._hints)
        self._hints = errors.hints
        felt = st.motor_torque
        self.guidance_felt = felt
        self.driver_torque = self.driver.step(dt, errors.e_y + shift, errors.e_theta, st.phi, felt,
                                              station=errors.station)
        turn = act.get("driver-turn") if act else None
        if turn is not None:
            self.driver_torque = turn.value if turn.value is not None else 1.0
        plant.step(dt, self.driver_torque, torque, enabled)


def next_send(t: float, period: float) -> float:
    """When a message of its own ``period`` (s) that is sent at ``t`` is next due: the first
    point of its grid ``n·period`` after ``t``. A message is sent in the first cycle at or after
    each point of its grid; a cycle that came late (the emulator skipped cycles) sends it once,
    and the grid goes on where it was."""
    return (math.floor((t + SEND_EPS) / period) + 1) * period


def _motor_fault(act: dict[str, Injection], torque: float) -> float:
    """The torque a faulty motor applies for the command ``torque`` (motor-reversed, unit-mirrored,
    torque-scale)."""
    if "motor-reversed" in act or "unit-mirrored" in act:
        torque = -torque
    scale = act.get("torque-scale")
    if scale is not None:
        torque *= scale.value if scale.value is not None else 0.5
    return torque


def _flip_crc(codec, payload: bytes) -> bytes:
    b = bytearray(payload)
    le = int.from_bytes(b, "little")
    placed, big = codec.crc.place(codec.crc.mask)
    if big:
        placed = int.from_bytes(placed.to_bytes(codec.length, "big"), "little")
    return (le ^ (placed & (0x55 * 0x0101010101010101))).to_bytes(codec.length, "little") if placed else payload


def build_node(boot, condition: str | None = None, pulse: bool | None = None,
               injections: list[Injection] | None = None) -> PlantNode:
    """A node of a simulating start-up (:class:`hgs_runtime.configuration.startup.StartUp`: its
    config, step parameters, plant and driver), on the course start."""
    cfg, params = boot.config, boot.params
    pp, dp = boot.models()
    plant = Plant(pp)
    course = params.course
    x0, y0, h0, _ = course.pose_at(0.0)
    speed = course.speed if course.speed else pp.speed  # the course's nominal speed (m/s)
    # start on the reference line, shifted by start_offset_m to the left
    off = cfg.sim.start_offset_m
    plant.reset(x0 - off * math.sin(h0), y0 + off * math.cos(h0), h0, speed)
    cond = (condition or cfg.sim.condition).replace("-", "_")
    gains = gains_in_force(params.config.host, params.config.initial_preset)
    use_pulse = cfg.sim.pulse if pulse is None else pulse
    pulse_p = PulseParams(magnitude=1.0, duration=2.0, start_time=cfg.sim.pulse_start_s) if use_pulse else None
    driver = Driver(dp, cond, assisted=gains.k1 > 0.0, pulse=pulse_p)
    return PlantNode(params.protocol, course, plant, driver, params.period,
                     driver_t_near=driver.near_lookahead,
                     driver_t_far=driver.far_lookahead if driver.far_lookahead is not None else 1.0,
                     # a command sent every N cycles: the unit waits two of its periods at least
                     command_timeout_s=max(cfg.sim.unit_command_timeout_s, 2.0 * params.config.command.send_period),
                     injections=list(injections or []), lifecycle=params.config.lifecycle,
                     udp_vehicle=cfg.vehicle_feed == "udp")
