"""The commissioning link: a 120 Hz loop on the bus that judges every input frame and sends safe torque.

:class:`Link` runs in a thread of its own for the whole routine. Every cycle it

1. drains the bus and judges each frame of a mapped input message (steering unit,
   vehicle state, experiment-host control) with the message's codec (DLC, CRC, range)
   and the runtime's counter rule (:func:`hgs_runtime.core.feeds.track_counter`; a repeated
   vehicle sequence value is a frozen simulator), counting frames, rejections by reason
   and the longest gap between valid frames per message (:class:`MessageStats`);
2. keeps every valid steering frame as a :class:`SteeringRow` (its time, echoed motor
   torque, wheel angle, driver torque) and the newest vehicle speed;
3. sends the cycle's command messages, made by the step's own command phase
   (:func:`hgs_runtime.core.command.command`): the torque the playing :class:`Program` asks
   for, shaped by the runtime's limiter (with the commissioning limits: at most 0.5 N·m,
   the config's rates) and held to the same limits by the independent output checker on
   the frames as decoded back from their bytes. A refused frame is never sent: a zero,
   disabled one goes out instead and the program is aborted. A unit with a lifecycle
   (:mod:`hgs_runtime.core.lifecycle`) gets the lifecycle phase's mode request in them: it is
   switched on by :meth:`Link.switch_on` and off by :meth:`Link.switch_off` (and always
   before the link stops).

A program is aborted, and the torque cut to 0 at once, on a refused frame, a steering
unit that reports its fault state, no valid steering frame for longer than the routine
allows, an echoed motor torque or a wheel angle outside the routine's bounds,
or :meth:`Link.abort` (the operator's key press). Between programs the link sends
zero, disabled commands, so the unit always sees a live controller.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

import can

from ..core.checker import Envelope, Violation
from ..core.command import Command, CommandConfig, CommandLayout, CommandState, command, dt_since_command, \
    encode_command, encode_extras
from ..core.frames import is_fd_payload
from ..core.feeds import CounterTrack, counter_step_ok, track_counter
from ..core.lifecycle import LifecycleConfig, LifecycleState, lifecycle
from ..core.limits import Limits
from ..protocol import MessageCodec, Protocol, RejectReason
from ..core.supervisor import Mode, Supervision

INPUT_GROUPS = ("steering", "vehicle", "control")
STEERING_SIGNALS = ("motor_torque", "wheel_angle", "driver_torque", "unit_state")
# the supervision the command phase is given: a program playing (full gain), or none (torque 0 at once);
# a unit with a lifecycle stays switched on between the programs, which the checker allows in a
# standby (gain 0: the torque falls to 0 at the rate limit, within 25 ms from 0.5 N·m) but never
# in a fault (an enabled frame in a fault is refused)
PLAYING = Supervision(mode=Mode.NORMAL, gain=1.0)
IDLE = Supervision(mode=Mode.FAULT, gain=0.0)
IDLE_ON = Supervision(mode=Mode.NORMAL, gain=0.0)


class MessageStats:
    """Frames of one input message over a measuring window."""

    def __init__(self, *, name: str, group: str, expected_hz: float | None = None,
                 stale_s: float | None = None) -> None:
        self.name = name
        self.group = group
        self.expected_hz = expected_hz  # the message's own rate (None: the loop's)
        self.stale_s = stale_s  # the runtime's staleness limit for it (None: the config's)
        self.frames = 0  # all frames with the message's id
        self.rejected: dict[str, int] = {}  # reason name -> count
        self.first_t: float | None = None
        self.last_t: float | None = None
        self.last_valid_t: float | None = None
        # longest pause between two valid frames: only a valid frame keeps the runtime's feed fresh
        self.max_gap_s = 0.0

    def count(self, t: float, reason: RejectReason) -> None:
        self.frames += 1
        if reason is not RejectReason.NONE:
            self.rejected[reason.name] = self.rejected.get(reason.name, 0) + 1
        else:
            if self.last_valid_t is not None:
                self.max_gap_s = max(self.max_gap_s, t - self.last_valid_t)
            self.last_valid_t = t
        if self.first_t is None:
            self.first_t = t
        self.last_t = t

    def rate_hz(self) -> float:
        if self.first_t is None or self.last_t is None or self.frames < 2 or self.last_t <= self.first_t:
            return 0.0
        return (self.frames - 1) / (self.last_t - self.first_t)

    def figures(self) -> dict:
        return {"frames": self.frames, "rate_hz": self.rate_hz(), "rejected": dict(self.rejected),
                "rejected_total": sum(self.rejected.values()), "max_gap_s": self.max_gap_s}


class SteeringRow:
    """One valid steering-unit frame (SI, ISO 8855 signs)."""

    __slots__ = ("t", "motor_torque", "wheel_angle", "driver_torque", "unit_state")

    def __init__(self, *, t: float, motor_torque: float, wheel_angle: float, driver_torque: float,
                 unit_state: int) -> None:
        self.t = t  # s, the frame's time stamp (wall clock, as the command rows)
        self.motor_torque = motor_torque  # N·m, the unit's echo of what its motor applies
        self.wheel_angle = wheel_angle  # rad, + left
        self.driver_torque = driver_torque  # N·m, + left
        self.unit_state = unit_state


class CommandRow:
    """One sent command frame."""

    __slots__ = ("t", "torque", "enable")

    def __init__(self, *, t: float, torque: float, enable: bool) -> None:
        self.t = t  # s, when it was sent (wall clock)
        self.torque = torque  # N·m, as the unit decodes it
        self.enable = enable


class Program:
    """A torque profile to play: ``target(t)`` N·m for ``t`` in [0, duration_s) after its start."""

    def __init__(self, *, name: str, duration_s: float, target: Callable[[float], float]) -> None:
        self.name = name
        self.duration_s = duration_s
        self.target = target


def pulse_train(amplitude: float, pulses: int, hold_s: float, pause_s: float) -> Callable[[float], float]:
    """Pulses of alternating sign (+ first): each ``amplitude`` for ``hold_s``, then 0 for ``pause_s``.

    The steps are the limiter's to ramp (the config's rate limits)."""
    period = hold_s + pause_s

    def target(t: float) -> float:
        i = int(t // period)
        if i >= pulses or t - i * period >= hold_s:
            return 0.0
        return amplitude if i % 2 == 0 else -amplitude

    return target


class Bounds:
    """What aborts a program beside the link's own rules."""

    def __init__(self, *, max_echo_nm: float, max_wheel_rad: float, max_silence_s: float) -> None:
        self.max_echo_nm = max_echo_nm  # |echoed motor torque| above this: the unit applies too much
        self.max_wheel_rad = max_wheel_rad  # |wheel angle - its value at the start| above this
        self.max_silence_s = max_silence_s  # no valid steering frame for longer: the unit cannot be watched


class Played:
    """How a program ended."""

    def __init__(self, *, name: str, aborted: str | None, start_t: float, end_t: float) -> None:
        self.name = name
        self.aborted = aborted  # why it was aborted (None: it ran to its end)
        self.start_t = start_t
        self.end_t = end_t


def _plausible(ts: float, now: float) -> float:
    """A frame's time stamp when it is on the wall clock (within 1 s of now), else now."""
    return ts if ts and abs(ts - now) < 1.0 else now


class _Judge:
    """Judges the frames of every mapped input message and keeps their figures."""

    def __init__(self, protocol: Protocol, resync_after: float, steering_slack: tuple = ()) -> None:
        self.protocol = protocol
        self.resync_after = resync_after
        self.routes = {key: codec for key, codec in protocol.by_id().items() if codec.group in INPUT_GROUPS}
        # per message: its own rate and the staleness limit the runtime holds it to (a steering
        # message slower than the loop gets its slack, see hgs_runtime.core.feeds)
        slack = dict(zip((c.name for c in protocol.steering_parts), steering_slack))
        self.expect = {c.name: (1.0 / c.period if c.period > 0.0 else None, resync_after + slack.get(c.name, 0.0))
                       for c in self.routes.values()}
        self.stats: dict[str, MessageStats] = {}
        self.tracks: dict[str, CounterTrack] = {}
        self.sequences: dict[str, int] = {}
        self.unknown = 0
        self.reset()

    def reset(self) -> None:
        self.stats = {c.name: MessageStats(name=c.name, group=c.group, expected_hz=self.expect[c.name][0],
                                           stale_s=self.expect[c.name][1]) for c in self.routes.values()}
        self.unknown = 0

    def judge(self, msg: can.Message, t: float) -> tuple[MessageCodec, tuple] | None:
        """``(codec, values)`` of a valid input frame, else None (the frame is counted either way)."""
        codec = self.routes.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if codec is None:
            self.unknown += 1
            return None
        reason, values, counter, sequence = codec.check(bytes(msg.data), msg.dlc)
        if codec.counter is not None:
            reason, self.tracks[codec.name] = track_counter(
                reason, counter, self.tracks.get(codec.name, CounterTrack()), t, self.resync_after,
                codec.modulus, self.protocol.max_counter_step)
        if codec.sequence is not None and reason is RejectReason.NONE:
            modulus = codec.sequence.mask + 1
            reason = counter_step_ok(self.sequences.get(codec.name, -1), sequence, modulus, modulus - 1)
            self.sequences[codec.name] = sequence
        self.stats[codec.name].count(t, reason)
        return (codec, values) if reason is RejectReason.NONE else None


class Link:
    """The commissioning loop on ``bus`` (see the module text)."""

    def __init__(self, *, bus: can.BusABC, protocol: Protocol, period: float, limits: Limits, envelope: Envelope,
                 stale_after: float, bounds: Bounds, clock: Callable[[], float] = time.perf_counter, layout: CommandLayout | None = None,
                 lifecycle: LifecycleConfig | None = None, steering_slack: tuple = (), every: int = 1) -> None:
        self.bus = bus
        self.protocol = protocol
        self.period = period
        self.limits = limits
        self.stale_after = stale_after
        self.bounds = bounds
        self.clock = clock
        # the step's command layout (params.tables.command: with a lifecycle, its mode request is the enable)
        self.layout = layout if layout is not None else CommandLayout(protocol.command, protocol.command_extra)
        self.lifecycle = lifecycle
        self.judge = _Judge(protocol, stale_after, steering_slack)
        parts = protocol.steering_parts or (protocol.steering,)
        # per steering message: where each steering signal it carries sits in its values
        self._si = {p.name: {n: p.logical.index(n) for n in STEERING_SIGNALS if n in p.logical} for p in parts}
        self.mapped = frozenset(n for m in self._si.values() for n in m)  # the steering signals mapped at all
        self._newest: dict[str, float] = {n: math.nan for n in STEERING_SIGNALS}
        self._state_t: float | None = None  # when the newest unit state arrived
        self._speed_at = protocol.vehicle_index("speed")
        self.steering: list[SteeringRow] = []
        self.commands: list[CommandRow] = []
        self.speed = math.nan  # m/s, the newest vehicle speed
        self.violations = 0
        self.final_frame_sent = False  # the zero, disabled frame the loop ends with reached the bus
        self._lock = threading.Lock()
        self._program: Program | None = None
        self._program_t0 = 0.0
        self._wheel0 = math.nan
        self._aborted: str | None = None
        self._done = threading.Event()
        self._stop = threading.Event()
        self._cmd_cfg = CommandConfig(limits=limits, envelope=envelope, period=period, every=every)  # every: as the step sends
        self._cmd_state = CommandState()
        self._tx_failed = 0
        self._unit = LifecycleState() if lifecycle is not None else None
        self._want_on = False
        self._shutdown = False
        self.unit_on = lifecycle is None  # the lifecycle phase's figures (a unit without one is always on)
        self.unit_off = lifecycle is None
        self.unit_error = False
        self._unit_done = False
        self.unit_events: list = []
        self._thread = threading.Thread(target=self._run, name="hgs-commission", daemon=True)

    # -- control from the routine ----------------------------------------------
    def start(self) -> "Link":
        self._thread.start()
        return self

    def stop(self) -> None:
        """Switch the unit off (one with a lifecycle), then end the loop with a zero, disabled frame."""
        if self._thread.is_alive():
            self.switch_off()
        self._stop.set()
        self._thread.join(timeout=2.0)

    def switch_on(self) -> str | None:
        """Have the lifecycle phase switch the unit on; why it did not (None: it is on)."""
        lc = self.lifecycle
        if lc is None:
            return None
        self._shutdown, self._want_on = False, True
        deadline = time.time() + (len(lc.switch_on) + 1) * lc.step_timeout_s + 0.5
        while not self.unit_on and time.time() < deadline and self._thread.is_alive():
            time.sleep(0.01)
        if self.unit_on:
            return None
        self._want_on = False
        seen = ", ".join(e[0] for e in self.unit_events) or "no answer"
        return f"the steering unit did not switch on ({seen})"

    def switch_off(self) -> bool:
        """Have the lifecycle phase switch the unit off (its shutdown); whether the unit confirmed it."""
        lc = self.lifecycle
        if lc is None:
            return True
        self._want_on, self._shutdown = False, True
        deadline = time.time() + lc.shutdown_bound_s() + 0.5
        while not self._off_done and time.time() < deadline and self._thread.is_alive():
            time.sleep(0.01)
        return self.unit_off

    def play(self, program: Program, on_wait: Callable[[], str | None] | None = None) -> Played:
        """Play ``program`` and wait for its end; ``on_wait()`` is polled meanwhile and
        aborts the program with the reason it returns (a key press, say)."""
        with self._lock:
            self._aborted = None
            self._done.clear()
            self._wheel0 = self.steering[-1].wheel_angle if self.steering else math.nan
            self._program_t0 = time.time()
            self._program = program
        start = self._program_t0
        while not self._done.wait(0.02):
            reason = on_wait() if on_wait is not None else None
            if reason:
                self.abort(reason)
            if not self._thread.is_alive():
                self.abort("the commissioning loop stopped")
                break
        return Played(name=program.name, aborted=self._aborted, start_t=start, end_t=time.time())

    def abort(self, reason: str) -> None:
        with self._lock:
            if self._program is not None:
                self._aborted = reason
                self._program = None
                self._done.set()

    def newest(self) -> SteeringRow | None:
        return self.steering[-1] if self.steering else None

    # -- the loop ----------------------------------------------------------------
    def _run(self) -> None:
        period = self.period
        t0 = (math.floor(self.clock() / period) + 1) * period  # the grid the embedded emulator keeps
        k = 0
        try:
            while not self._stop.is_set():
                deadline = t0 + k * period
                now = self.clock()
                if deadline > now:
                    time.sleep(deadline - now)
                else:
                    k += int((now - deadline) // period)  # overran: skip, never burst
                self._cycle()
                k += 1
        finally:
            self._final_frame()  # a zero, disabled command, whatever happened

    def _cycle(self) -> None:
        now = time.time()
        while True:
            msg = self.bus.recv(timeout=0)
            if msg is None:
                break
            if not msg.is_error_frame:
                self._take(msg, _plausible(msg.timestamp, now))
        with self._lock:
            program = self._program
            reason = self._fault(now) if program is not None else None
            if reason is not None:
                self._aborted, self._program, program = reason, None, None
                self._done.set()
            t_rel = now - self._program_t0
            if program is not None and t_rel >= program.duration_s:
                self._program, program = None, None
                self._done.set()
            target = program.target(t_rel) if program is not None else 0.0
        self._command(target, program is not None, now)

    def _take(self, msg: can.Message, t: float) -> None:
        judged = self.judge.judge(msg, t)
        if judged is None:
            return
        codec, values = judged
        group = codec.group
        if group == "steering":
            newest = self._newest  # every steering message's newest values: one row per valid frame
            for name, i in self._si[codec.name].items():
                newest[name] = float(values[i])
            if "unit_state" in self._si[codec.name]:
                self._state_t = t
            us = newest["unit_state"]
            self.steering.append(SteeringRow(t=t, motor_torque=newest["motor_torque"],
                                             wheel_angle=newest["wheel_angle"], driver_torque=newest["driver_torque"],
                                             unit_state=int(us) if not math.isnan(us) else -1))
        elif group == "vehicle":
            part, field = self._speed_at
            if part >= 0 and self.protocol.vehicle[part].frame_id == msg.arbitration_id:
                self.speed = float(values[field])

    def _fault(self, now: float) -> str | None:
        """Why a playing program must stop now (None: it may go on)."""
        row = self.newest()
        b = self.bounds
        if row is None or now - row.t > b.max_silence_s:
            return f"no valid {self.protocol.steering.name} frame for more than {b.max_silence_s * 1e3:.0f} ms"
        if row.unit_state in self.protocol.unit_state_fault:
            return f"the steering unit reports its fault state ({row.unit_state})"
        if self.violations:
            return "the output checker refused a command frame"
        if abs(row.motor_torque) > b.max_echo_nm:
            return (f"the unit applied {row.motor_torque:+.2f} N·m (echoed motor torque), more than "
                    f"{b.max_echo_nm:.2f} N·m")
        if not math.isnan(self._wheel0) and abs(row.wheel_angle - self._wheel0) > b.max_wheel_rad:
            return (f"the wheel turned {math.degrees(row.wheel_angle - self._wheel0):+.1f}°, beyond "
                    f"±{math.degrees(b.max_wheel_rad):.0f}°")
        return None

    @property
    def _off_done(self) -> bool:
        return self._unit is None or self._unit_done

    def _unit_request(self, now: float) -> int:
        """The lifecycle phase (:func:`hgs_runtime.core.lifecycle.lifecycle`): this cycle's mode request
        (-1: the unit has no lifecycle). Its state feedback counts while it is fresh."""
        lc, st = self.lifecycle, self._unit
        if lc is None or st is None:
            return -1
        us = self._newest["unit_state"]
        fresh = self._state_t is not None and now - self._state_t <= self.stale_after and not math.isnan(us)
        new, out = lifecycle(lc, st, unit_state=int(us) if fresh else None, want_on=self._want_on,
                             shutdown=self._shutdown, t=now, reset=False)
        self._unit = new
        self.unit_on, self.unit_error, self._unit_done = out.on, out.error, out.off_done
        self.unit_off = out.off_done and not out.error  # a switch-off step that timed out is reported an error
        self.unit_events.extend(out.events)
        return out.request

    def _command(self, target: float, playing: bool, now: float) -> None:
        """The step's command phase (limiter, encoding, the independent check of the frames'
        bytes) with the lifecycle's request, then the send."""
        request = self._unit_request(now)
        dt = dt_since_command(self._cmd_cfg, self._cmd_state, now)
        sv = PLAYING if playing else IDLE_ON if request >= 0 else IDLE
        self._cmd_state, cmd = command(self._cmd_cfg, self.layout, self._cmd_state, target, sv, sv, self._tx_failed,
                                       now, dt, [], request)
        if cmd.violation is not Violation.OK:
            self.violations += 1  # never sent: a zero, disabled frame went out instead; the program aborts
        self._send(cmd, now)

    def _final_frame(self, attempts: int = 20) -> None:
        """A zero, disabled command, retried every millisecond for up to ``attempts`` ms while the bus
        refuses it (as the live loop's final frame); ``final_frame_sent`` says whether it went out."""
        layout = self.layout
        counter = self._cmd_state.counter
        zero = Command(payload=encode_command(layout, 0.0, False, counter),
                       extras=encode_extras(layout, False, counter) if layout.extras else (),
                       torque=0.0, enable=False, target=0.0, violation=Violation.OK, supervision=IDLE)
        for _ in range(attempts):
            if self._send(zero, time.time()):
                self.final_frame_sent = True
                return
            time.sleep(0.001)

    def _send(self, cmd: Command, t: float) -> bool:
        """Send a cycle's checked frames (whether they reached the bus); a frame that never did gives
        its counter to the next (the command phase's ``tx_failed``). A cycle whose command is not
        due (an empty payload: the command's own period) sends nothing."""
        if not cmd.payload:
            self._tx_failed = 0  # (a failed send's counter is already given back)
            return True
        codecs = (self.protocol.command, *self.protocol.command_extra)
        try:
            for codec, data in zip(codecs, (cmd.payload, *cmd.extras)):
                fd = is_fd_payload(data)
                self.bus.send(can.Message(arbitration_id=codec.frame_id, is_extended_id=codec.is_extended,
                                          data=data, is_fd=fd, bitrate_switch=fd, timestamp=t), timeout=0)
        except (can.CanError, OSError):
            self._tx_failed = 1  # the unit's own command timeout cuts the torque; the feeds' figures show the gap
            return False
        self._tx_failed = 0
        self.commands.append(CommandRow(t=t, torque=cmd.torque, enable=cmd.enable))
        return True
