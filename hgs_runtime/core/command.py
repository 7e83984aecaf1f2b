"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The command phase: limiter → encode → independent check.

The step's command phase turns the raw guidance torque and the supervisor's ramp gain
into the command frame, and holds that frame to the safety rules:

1. **Limiter** (:func:`hgs_runtime.core.limits.limit`): clamp, ramp gain, rate limit,
   rounding to the command signal's resolution. In FAULT the command is 0 at once.
2. **Enable**: set while a torque is commanded or the gain is above 0 (not in FAULT).
3. **Encode** with the command codec; the command counter advances with each command sent,
   except that a command that never reached the bus (a failed send) gives its counter to the
   next one, so the receiver sees an unbroken sequence.
4. **Independent check** (:mod:`hgs_runtime.core.checker`): the frame is decoded back from
   its bytes and judged against the steering unit's envelope (not the config's limits),
   the previous *sent* command and the cycle's state (a fault, or no guidance granted:
   0 N·m and disabled). A failing frame is replaced
   by a zero, disabled one, counted, reported (``output_check_failed``) and latches the
   fault OUTPUT_CHECK: it is never sent.

**Send period.** The command messages (the torque's and its ``extras``) go out together, every
``CommandConfig.every``-th cycle: the first cycle sends, then each cycle at least
``every`` loop periods after the last sent frame (a skipped cycle does not shift the grid
back: the next cycle after it sends). A cycle in which they are not due has an empty payload
(the shells send nothing), keeps the state of the last sent frame, and reports the torque and
enable the unit last received; a fault in such a cycle zeroes the command at the next due
cycle. Limiter and checker take the time since the last *sent* frame.
"""

from __future__ import annotations

import math
from typing import Final

from .checker import Envelope, Violation, check_command
from .limits import Limits, limit
from ..protocol import MessageCodec, RejectReason
from .supervisor import Fault, Mode, Supervision, faulted

OK: Final = RejectReason.NONE


class CommandConfig:
    """The command phase's tunables."""

    def __init__(self, *, limits: Limits, envelope: Envelope, period: float, every: int = 1) -> None:
        self.limits: Final = limits  # the limiter's (the experiment config's)
        self.envelope: Final = envelope  # the checker's (the steering unit's, with the command resolution)
        self.period: Final = period  # s: the loop's period (the first cycle's dt)
        self.every: Final = every  # the command messages go out every N cycles (1: every cycle)
        self.send_period: Final = every * period  # s: the command messages' own period (the first frame's dt)


class ExtraLayout:
    """A further command message (sent after the torque's each cycle), e.g. a mode request."""

    def __init__(self, codec: MessageCodec) -> None:
        logical = codec.logical
        self.enable_i: Final = logical.index("enable") if "enable" in logical else -1
        self.mode_i: Final = logical.index("mode_request") if "mode_request" in logical else -1
        self.fields: Final = len(logical)
        self.encode: Final = codec.encode
        self.check: Final = codec.check
        self.modulus: Final = codec.modulus  # 0: no counter


class CommandLayout:
    """The command messages as the phase writes and reads them (from the protocol): the one
    with the torque request, then the ``extras``."""

    def __init__(self, codec: MessageCodec, extra: tuple = (), *, mode_on: int = -1, mode_idle: int = 0) -> None:
        logical = codec.logical
        self.torque_i: Final = logical.index("torque_request")
        self.enable_i: Final = logical.index("enable") if "enable" in logical else -1  # -1: see enable_part
        self.mode_i: Final = logical.index("mode_request") if "mode_request" in logical else -1
        # a unit with a lifecycle: its mode request is the enable, read back (the request meaning on)
        self.mode_on: Final = mode_on
        self.mode_idle: Final = mode_idle  # the request of a unit switched off (the final frame's)
        self.fields: Final = len(logical)
        self.encode: Final = codec.encode  # (values, counter) -> payload
        self.check: Final = codec.check  # payload, dlc -> (reason, values, counter, sequence)
        self.modulus: Final = codec.modulus  # 0: no counter
        extras = tuple([ExtraLayout(c) for c in extra])
        self.extras: Final = extras
        # the extra message carrying the enable (-1: the torque's, or none: torque != 0 enables)
        self.enable_part: Final = next((j for j, x in enumerate(extras) if x.enable_i >= 0), -1)
        self.mode_part: Final = next((j for j, x in enumerate(extras) if x.mode_i >= 0), -1)


class CommandState:
    """The last command sent, the limiter's unrounded value behind it, the counter."""

    def __init__(self, *, sent: float = 0.0, exact: float = 0.0, sent_t: float | None = None, counter: int = 0,
                 violations: int = 0, enabled: bool = False, cycle_t: float | None = None) -> None:
        self.sent: Final = sent  # N·m: the torque in the last command frame
        self.enabled: Final = enabled  # the enable in the last command frame, as the unit decodes it
        self.exact: Final = exact  # N·m: the limiter's state
        self.sent_t: Final = sent_t  # s, its cycle time (None: nothing sent yet)
        self.cycle_t: Final = cycle_t if cycle_t is not None else sent_t  # s, the last cycle's time
        self.counter: Final = counter  # the next command's counter
        self.violations: Final = violations  # commands the checker refused, so far


class Command:
    """One cycle's command frame and what went into it."""

    def __init__(self, *, payload: bytes, torque: float, enable: bool, target: float, violation: Violation,
                 supervision: Supervision, extras: tuple = ()) -> None:
        self.payload: Final = payload  # the command frame's payload; b"": not due this cycle (nothing is sent)
        self.extras: Final = extras  # the further command messages' payloads, in the layout's order (() when not due)
        self.torque: Final = torque  # N·m, as a receiver decodes it from the payload (not due: the last one sent)
        self.enable: Final = enable  # as a receiver decodes it (not due: the last one sent)
        self.target: Final = target  # N·m: the limiter's target (clamped, ramped)
        self.violation: Final = violation  # Violation.OK, or why the checker refused the limiter's frame
        self.supervision: Final = supervision  # the cycle's supervision (FAULT after a refusal)


def encode_command(layout: CommandLayout, torque: float, enable: bool, counter: int, request: int = -1) -> bytes:
    """The command payload of ``torque`` (N·m) and ``enable`` (and a lifecycle's mode ``request``,
    -1: the idle one)."""
    e = 1.0 if enable else 0.0
    values = [0.0] * layout.fields
    values[layout.torque_i] = torque
    if layout.enable_i >= 0:
        values[layout.enable_i] = e
    if layout.mode_i >= 0:
        values[layout.mode_i] = float(request if request >= 0 else layout.mode_idle)
    return layout.encode(values, counter)


def encode_extras(layout: CommandLayout, enable: bool, counter: int, request: int = -1) -> tuple:
    """The further command messages' payloads (each with ``enable``, or the mode ``request``,
    where it carries it)."""
    out = []
    for x in layout.extras:
        extra: ExtraLayout = x
        values = [0.0] * extra.fields
        if extra.enable_i >= 0:
            values[extra.enable_i] = 1.0 if enable else 0.0
        if extra.mode_i >= 0:
            values[extra.mode_i] = float(request if request >= 0 else layout.mode_idle)
        out.append(extra.encode(values, counter % extra.modulus if extra.modulus > 0 else 0))
    return tuple(out)


def read_back(layout: CommandLayout, payload: bytes, extras: tuple = ()) -> tuple[float, bool]:
    """Torque and enable as a receiver decodes them from the command payloads (NaN: unreadable)."""
    judged = layout.check(payload, len(payload))
    reason: RejectReason = judged[0]
    if reason is not OK:
        return math.nan, False
    values: tuple = judged[1]
    torque: float = values[layout.torque_i]
    if layout.enable_i >= 0:
        return torque, bool(values[layout.enable_i])
    if layout.mode_i >= 0:
        return torque, int(values[layout.mode_i]) == layout.mode_on
    j = layout.enable_part if layout.enable_part >= 0 else layout.mode_part
    if j < 0:
        return torque, torque != 0.0
    extra: ExtraLayout = layout.extras[j]
    data: bytes = extras[j]
    ej = extra.check(data, len(data))
    ereason: RejectReason = ej[0]
    if ereason is not OK:
        return math.nan, False
    evalues: tuple = ej[1]
    if extra.enable_i >= 0:
        return torque, bool(evalues[extra.enable_i])
    return torque, int(evalues[extra.mode_i]) == layout.mode_on


def zero_frame_reads_back(codec: MessageCodec, extra: tuple = (), mode_on: int = -1, mode_idle: int = 0) -> bool:
    """Does a zero, disabled command of this layout decode back as exactly that?"""
    layout = CommandLayout(codec, extra, mode_on=mode_on, mode_idle=mode_idle)
    torque, enable = read_back(layout, encode_command(layout, 0.0, False, 0), encode_extras(layout, False, 0))
    return torque == 0.0 and not enable


def command(cfg: CommandConfig, layout: CommandLayout, state: CommandState, raw: float, sv: Supervision,
            sv_prev: Supervision, tx_failed: int, t: float, dt: float, events: list,
            request: int = -1) -> tuple[CommandState, Command]:
    """The command phase (see the module text); ``dt`` is :func:`dt_since_command` (the time
    since the last cycle: limiter and checker take the time since the last sent frame instead);
    ``request``: the lifecycle's mode request (-1: no lifecycle)."""
    lim = cfg.limits
    frame_dt = t - state.sent_t if state.sent_t is not None else cfg.send_period
    if sv.mode is Mode.FAULT:
        target, exact, torque = 0.0, 0.0, 0.0
    else:
        # a frame later than its period (a skipped cycle) grows the command by one period's worth at
        # most: the checker's step bound (Envelope.max_step) holds whatever the time between frames
        limited = limit(state.exact, raw, sv.gain, min(frame_dt, cfg.send_period), lim,
                        fading=sv.gain < sv_prev.gain)
        target, exact, torque = limited.target, limited.exact, limited.command
    counter = state.counter
    if tx_failed & 1 and layout.modulus > 0:
        counter = (counter - 1) % layout.modulus  # the last command never reached the bus: reuse its counter
    if not due(cfg, state, t):
        return (CommandState(sent=state.sent, enabled=state.enabled, exact=state.exact, sent_t=state.sent_t,
                             cycle_t=t, counter=counter, violations=state.violations),
                Command(payload=b"", torque=state.sent, enable=state.enabled, target=target, violation=Violation.OK,
                        supervision=sv))
    enable = torque != 0.0 or (sv.gain > 0.0 and sv.mode is not Mode.FAULT)
    payload = encode_command(layout, torque, enable, counter, request)
    extras = encode_extras(layout, enable, counter, request) if layout.extras else ()
    sent_torque, sent_enable = read_back(layout, payload, extras)
    # a unit with a lifecycle stays switched on through a standby (its mode request is the
    # enable, and a new switch-on would delay the guidance's return): there a zero torque
    # still enabled is judged in fault cycles only
    engaged = sv.gain > 0.0 or request >= 0
    violation = check_command(sent_torque, sent_enable, state.sent, frame_dt, cfg.envelope, sv.mode is Mode.FAULT,
                              engaged)
    violations = state.violations
    if violation is not Violation.OK:
        violations += 1
        events.append(("output_check_failed", {"violation": violation.name, "torque_nm": sent_torque,
                                               "previous_nm": state.sent}))
        payload = encode_command(layout, 0.0, False, counter, request)
        extras = encode_extras(layout, False, counter, request) if layout.extras else ()
        sent_torque, sent_enable, exact = 0.0, False, 0.0
        sv = faulted(sv, Fault.OUTPUT_CHECK)
    if layout.modulus > 0:
        counter = (counter + 1) % layout.modulus
    return (CommandState(sent=sent_torque, enabled=sent_enable, exact=exact, sent_t=t, counter=counter,
                         violations=violations),
            Command(payload=payload, torque=sent_torque, enable=sent_enable, target=target, violation=violation,
                    supervision=sv, extras=extras))


def due(cfg: CommandConfig, state: CommandState, t: float) -> bool:
    """Are the command messages due at ``t``: every cycle, the first, and then each cycle at least
    their own period after the last sent frame (a nanosecond's slack for the sums of periods)?"""
    return cfg.every == 1 or state.sent_t is None or t - state.sent_t >= cfg.send_period - 1e-9


def dt_since_command(cfg: CommandConfig, state: CommandState, t: float) -> float:
    """The time since the last cycle (one period before the first): the supervisor's ramps
    advance by it, whether the cycle sends a command or not."""
    return t - state.cycle_t if state.cycle_t is not None else cfg.period

