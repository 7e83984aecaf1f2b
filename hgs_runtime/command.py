"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The command phase: limiter → encode → independent check.

The step's command phase turns the raw guidance torque and the supervisor's ramp gain
into the command frame, and holds that frame to the safety rules:

1. **Limiter** (:func:`hgs_runtime.limits.limit`): clamp, ramp gain, rate limit,
   rounding to the command signal's resolution. In FAULT the command is 0 at once.
2. **Enable**: set while a torque is commanded or the gain is above 0 (not in FAULT).
3. **Encode** with the command codec; the command counter advances each cycle, except
   that a command that never reached the bus (a failed send) gives its counter to the
   next one, so the receiver sees an unbroken sequence.
4. **Independent check** (:mod:`hgs_runtime.checker`): the frame is decoded back from
   its bytes and judged against the steering unit's envelope (not the config's limits),
   the previous *sent* command and the cycle's state (a fault, or no guidance granted:
   0 N·m and disabled). A failing frame is replaced
   by a zero, disabled one, counted, reported (``output_check_failed``) and latches the
   fault OUTPUT_CHECK: it is never sent.
"""

from __future__ import annotations

import math
from typing import Final

from .checker import Envelope, Violation, check_command
from .limits import Limits, limit
from .protocol import MessageCodec, RejectReason
from .supervisor import M_FAULT, Fault, Supervision, faulted

OK: Final = RejectReason.NONE
V_OK: Final = Violation.OK


class CommandConfig:
    """The command phase's tunables."""

    def __init__(self, *, limits: Limits, envelope: Envelope, period: float) -> None:
        self.limits: Final = limits  # the limiter's (the experiment config's)
        self.envelope: Final = envelope  # the checker's (the steering unit's, with the command resolution)
        self.period: Final = period  # s: the first command's dt


class CommandLayout:
    """The command message as the phase writes and reads it (from the protocol)."""

    def __init__(self, codec: MessageCodec) -> None:
        logical = codec.logical
        self.torque_i: Final = logical.index("torque_request")
        self.enable_i: Final = logical.index("enable") if "enable" in logical else -1  # -1: torque != 0 enables
        self.fields: Final = len(logical)
        self.encode: Final = codec.encode  # (values, counter) -> payload
        self.check: Final = codec.check  # payload, dlc -> (reason, values, counter, sequence)
        self.modulus: Final = codec.modulus if codec.counter is not None else 0  # 0: no counter


class CommandState:
    """The last command sent, the limiter's unrounded value behind it, the counter."""

    def __init__(self, *, sent: float = 0.0, exact: float = 0.0, sent_t: float | None = None, counter: int = 0,
                 violations: int = 0) -> None:
        self.sent: Final = sent  # N·m: the torque in the last command frame
        self.exact: Final = exact  # N·m: the limiter's state
        self.sent_t: Final = sent_t  # s, its cycle time (None: nothing sent yet)
        self.counter: Final = counter  # the next command's counter
        self.violations: Final = violations  # commands the checker refused, so far


class Command:
    """One cycle's command frame and what went into it."""

    def __init__(self, *, payload: bytes, torque: float, enable: bool, target: float, violation: Violation,
                 supervision: Supervision) -> None:
        self.payload: Final = payload  # the command frame's payload (always sent)
        self.torque: Final = torque  # N·m, as a receiver decodes it from the payload
        self.enable: Final = enable  # as a receiver decodes it
        self.target: Final = target  # N·m: the limiter's target (clamped, ramped)
        self.violation: Final = violation  # V_OK, or why the checker refused the limiter's frame
        self.supervision: Final = supervision  # the cycle's supervision (FAULT after a refusal)


def encode_command(layout: CommandLayout, torque: float, enable: bool, counter: int) -> bytes:
    """The command payload of ``torque`` (N·m) and ``enable``."""
    e = 1.0 if enable else 0.0
    values = [0.0] * layout.fields
    values[layout.torque_i] = torque
    if layout.enable_i >= 0:
        values[layout.enable_i] = e
    return layout.encode(values, counter)


def read_back(layout: CommandLayout, payload: bytes) -> tuple[float, bool]:
    """Torque and enable as a receiver decodes them from the command payload (NaN: unreadable)."""
    judged = layout.check(payload, len(payload))
    reason: RejectReason = judged[0]
    if reason is not OK:
        return math.nan, False
    values: tuple = judged[1]
    torque: float = values[layout.torque_i]
    enable = bool(values[layout.enable_i]) if layout.enable_i >= 0 else torque != 0.0
    return torque, enable


def zero_frame_reads_back(codec: MessageCodec) -> bool:
    """Does a zero, disabled command of this layout decode back as exactly that?"""
    layout = CommandLayout(codec)
    torque, enable = read_back(layout, encode_command(layout, 0.0, False, 0))
    return torque == 0.0 and not enable


def command(cfg: CommandConfig, layout: CommandLayout, state: CommandState, raw: float, sv: Supervision,
            sv_prev: Supervision, tx_failed: int, t: float, dt: float, events: list) -> tuple[CommandState, Command]:
    """The command phase (see the module text); ``dt`` is :func:`dt_since_command`."""
    lim = cfg.limits
    if sv.mode is M_FAULT:
        target, exact, torque = 0.0, 0.0, 0.0
    else:
        limited = limit(state.exact, raw, sv.gain, dt, lim, fading=sv.gain < sv_prev.gain)
        target, exact, torque = limited.target, limited.exact, limited.command
    enable = torque != 0.0 or (sv.gain > 0.0 and sv.mode is not M_FAULT)
    counter = state.counter
    if tx_failed & 1 and layout.modulus > 0:
        counter = (counter - 1) % layout.modulus  # the last command never reached the bus: reuse its counter
    payload = encode_command(layout, torque, enable, counter)
    sent_torque, sent_enable = read_back(layout, payload)
    violation = check_command(sent_torque, sent_enable, state.sent, dt, cfg.envelope, sv.mode is M_FAULT,
                              sv.gain > 0.0)
    violations = state.violations
    if violation is not V_OK:
        violations += 1
        events.append(("output_check_failed", {"violation": violation.name, "torque_nm": sent_torque,
                                               "previous_nm": state.sent}))
        payload = encode_command(layout, 0.0, False, counter)
        sent_torque, sent_enable, exact = 0.0, False, 0.0
        sv = faulted(sv, Fault.OUTPUT_CHECK)
    if layout.modulus > 0:
        counter = (counter + 1) % layout.modulus
    return (CommandState(sent=sent_torque, exact=exact, sent_t=t, counter=counter, violations=violations),
            Command(payload=payload, torque=sent_torque, enable=sent_enable, target=target, violation=violation,
                    supervision=sv))


def dt_since_command(cfg: CommandConfig, state: CommandState, t: float) -> float:
    """The time since the last command (one period before the first)."""
    return t - state.sent_t if state.sent_t is not None else cfg.period

