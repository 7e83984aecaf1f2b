"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Independent output checker: the last gate before a command frame goes out.

It re-reads the command *from the encoded frame* and judges it against the steering
unit's safe :class:`Envelope` — not against the experiment config's limits, which the
limiter uses and which may only tighten the envelope (``config.check_within_envelope``) —
with its own code (it does not call the limiter). A command that fails is replaced by 0
and disabled by the caller, counted and logged: it is never sent.

Rules, in the order they are judged (the first that fails names the violation):

* ``NON_FINITE``        the torque reads back as NaN or infinite (or unreadable);
* ``FAULT_TORQUE``      a torque other than 0 in a fault cycle;
* ``ENABLED_WHEN_OFF``  a zero torque still enabled in a fault cycle, or while the
                        supervisor grants no guidance (ramp gain 0: a disabled state);
* ``DISABLED_NONZERO``  a torque other than 0 with Enable = 0;
* ``OVER_BOUND``        ``|torque|`` above the envelope's ``max_torque``;
* ``RATE``              faster than the envelope's rates from the previous *sent*
                        command (the rate rule of :mod:`hgs_runtime.core.limits`, with one
                        command resolution step of slack); a cut to 0 is always allowed.
"""

from __future__ import annotations

from typing import Final
from enum import IntEnum

from .conventions import is_finite


class Violation(IntEnum):
    OK = 0
    NON_FINITE = 1
    OVER_BOUND = 2
    RATE = 3
    DISABLED_NONZERO = 4
    FAULT_TORQUE = 5
    ENABLED_WHEN_OFF = 6


_EPS: Final = 1e-9

class Envelope:
    """A steering unit's safe envelope: what the checker lets out, whatever the config says."""

    def __init__(self, *, max_torque: float, rate_up: float, rate_down: float, min_ramp_in_s: float,
                 min_ramp_out_s: float, resolution: float = 0.0) -> None:
        self.max_torque: Final = max_torque  # N·m, |command| never exceeds this
        self.rate_up: Final = rate_up  # N·m/s, the fastest growth of |command|
        self.rate_down: Final = rate_down  # N·m/s, the fastest decay of |command| (a cut to 0 always allowed)
        self.min_ramp_in_s: Final = min_ramp_in_s  # s, the shortest ramp-in a config may set
        self.min_ramp_out_s: Final = min_ramp_out_s  # s, the shortest ramp-out a config may set
        self.resolution: Final = resolution  # N·m, the command signal's least step: the checker's rounding slack

    def for_signal(self, resolution: float) -> "Envelope":
        """The same envelope with the command signal's resolution as the rounding slack."""
        return Envelope(max_torque=self.max_torque, rate_up=self.rate_up, rate_down=self.rate_down,
                        min_ramp_in_s=self.min_ramp_in_s, min_ramp_out_s=self.min_ramp_out_s,
                        resolution=abs(resolution))

    def describe(self) -> str:
        return (f"max_torque_nm {self.max_torque:g}, max_rate_up_nm_per_s {self.rate_up:g}, "
                f"max_rate_down_nm_per_s {self.rate_down:g}, min_ramp_in_s {self.min_ramp_in_s:g}, "
                f"min_ramp_out_s {self.min_ramp_out_s:g}")


def check_command(torque: float, enabled: bool, prev_sent: float, dt: float, env: Envelope,
                  fault: bool = False, engaged: bool = True) -> Violation:
    """Judge one outgoing command against the previous *sent* command (rules: module text).

    ``fault``: the cycle is in a fault state; ``engaged``: the supervisor grants guidance
    (ramp gain above 0). A log of another controller, whose states are unknown, is judged
    with the defaults."""
    if not is_finite(torque):
        return Violation.NON_FINITE
    if torque == 0.0:
        return Violation.ENABLED_WHEN_OFF if enabled and (fault or not engaged) else Violation.OK
    if fault:
        return Violation.FAULT_TORQUE
    if not enabled:
        return Violation.DISABLED_NONZERO
    if abs(torque) > env.max_torque + _EPS:
        return Violation.OVER_BOUND
    slack = env.resolution + _EPS
    a_new, a_old = abs(torque), abs(prev_sent)
    if prev_sent == 0.0 or (prev_sent > 0.0) == (torque > 0.0):
        if a_new >= a_old:
            need = (a_new - a_old - slack) / env.rate_up
        else:
            need = (a_old - a_new - slack) / env.rate_down
    else:
        need = max(0.0, a_old - slack) / env.rate_down + max(0.0, a_new - slack) / env.rate_up
    return Violation.OK if need <= dt * (1.0 + 1e-9) else Violation.RATE
