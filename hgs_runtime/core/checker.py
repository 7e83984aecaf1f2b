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
* ``STEP``              ``|torque|`` grown by more than the envelope's ``max_step`` since the
                        previous sent command (after a sign reversal: all of ``|torque|``),
                        whatever the time between the frames: the rates scale with ``dt``, this
                        bound does not, so a slow loop or a late frame cannot make a large step;
* ``RATE``              faster than the envelope's rates from the previous *sent*
                        command (the rate rule of :mod:`hgs_runtime.core.limits`, with one
                        command resolution step of slack; a negative time, a log's clock
                        stepping back, counts as none); a cut to 0 is always allowed.

:data:`CEILING` is the bound no envelope goes beyond, whatever a unit profile's file declares: it
lives here, in code, so that no file can lift it (``configuration.profiles.parse_envelope`` refuses
a profile beyond it, naming it). Its figures and their reasons are beside it.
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
    STEP = 7


_EPS: Final = 1e-9

class Envelope:
    """A steering unit's safe envelope: what the checker lets out, whatever the config says.

    ``min_rate_hz`` and ``max_rate_hz`` are the rates the unit takes commands at (checked at
    start-up against the command's own rate: the loop's ``rate_hz``, or its ``period_s`` when the
    command goes out every N cycles; the checker itself judges frames, not the loop)."""

    def __init__(self, *, max_torque: float, rate_up: float, rate_down: float, min_ramp_in_s: float,
                 min_ramp_out_s: float, max_step: float = 1.0, min_rate_hz: float = 10.0,
                 max_rate_hz: float = 1000.0, resolution: float = 0.0) -> None:
        self.max_torque: Final = max_torque  # N·m, |command| never exceeds this
        self.rate_up: Final = rate_up  # N·m/s, the fastest growth of |command|
        self.rate_down: Final = rate_down  # N·m/s, the fastest decay of |command| (a cut to 0 always allowed)
        self.min_ramp_in_s: Final = min_ramp_in_s  # s, the shortest ramp-in a config may set
        self.min_ramp_out_s: Final = min_ramp_out_s  # s, the shortest ramp-out a config may set
        self.max_step: Final = max_step  # N·m, the largest growth of |command| from one frame to the next
        self.min_rate_hz: Final = min_rate_hz  # Hz, the slowest loop the unit takes commands from
        self.max_rate_hz: Final = max_rate_hz  # Hz, the fastest
        self.resolution: Final = resolution  # N·m, the command signal's least step: the checker's rounding slack

    def for_signal(self, resolution: float) -> "Envelope":
        """The same envelope with the command signal's resolution as the rounding slack."""
        return self.tightened(resolution=abs(resolution))

    def tightened(self, *, max_torque: float | None = None, resolution: float | None = None) -> "Envelope":
        """The same envelope with a lower bound (``max_torque``) or another rounding slack."""
        return Envelope(max_torque=self.max_torque if max_torque is None else min(max_torque, self.max_torque),
                        rate_up=self.rate_up, rate_down=self.rate_down, min_ramp_in_s=self.min_ramp_in_s,
                        min_ramp_out_s=self.min_ramp_out_s, max_step=self.max_step,
                        min_rate_hz=self.min_rate_hz, max_rate_hz=self.max_rate_hz,
                        resolution=self.resolution if resolution is None else resolution)

    def describe(self) -> str:
        return (f"max_torque_nm {self.max_torque:g}, max_rate_up_nm_per_s {self.rate_up:g}, "
                f"max_rate_down_nm_per_s {self.rate_down:g}, min_ramp_in_s {self.min_ramp_in_s:g}, "
                f"min_ramp_out_s {self.min_ramp_out_s:g}, max_step_nm {self.max_step:g}, "
                f"rate_hz {self.min_rate_hz:g} to {self.max_rate_hz:g}")


# The ceiling: no unit profile may declare an envelope beyond it. The figures are those of a
# steering wheel a seated driver holds with both hands, far above any shipped unit's:
CEILING: Final = Envelope(
    max_torque=10.0,  # N·m: twice the thesis' 5 N·m guidance bound; a driver still overpowers it
    rate_up=10.0,  # N·m/s: twice the shipped units' 5 N·m/s (openpilot's cars: 1.5 to 5 N·m/s)
    rate_down=50.0,  # N·m/s: a release within 0.2 s from the bound (a cut to 0 is always allowed)
    min_ramp_in_s=0.1,  # s: no ramp-in shorter (a step of the ramp gain is what the minimum refuses)
    min_ramp_out_s=0.1,  # s: no ramp-out shorter
    max_step=1.0,  # N·m: the largest growth in one frame (10 % of the bound)
    min_rate_hz=10.0,  # Hz: a slower loop sees the driver's torque and the lane too late to guide
    max_rate_hz=1000.0,  # Hz: the fastest a unit's CAN command is sent at (the loop's own limit)
)


def beyond_ceiling(env: Envelope) -> list[tuple[str, float, float, str, str]]:
    """Where ``env`` goes beyond :data:`CEILING`: ``(profile key, value, ceiling, relation, unit)``."""
    c = CEILING
    bounds = (
        ("max_torque_nm", env.max_torque, c.max_torque, "at most", "N·m"),
        ("max_rate_up_nm_per_s", env.rate_up, c.rate_up, "at most", "N·m/s"),
        ("max_rate_down_nm_per_s", env.rate_down, c.rate_down, "at most", "N·m/s"),
        ("min_ramp_in_s", env.min_ramp_in_s, c.min_ramp_in_s, "at least", "s"),
        ("min_ramp_out_s", env.min_ramp_out_s, c.min_ramp_out_s, "at least", "s"),
        ("max_step_nm", env.max_step, c.max_step, "at most", "N·m"),
        ("min_rate_hz", env.min_rate_hz, c.min_rate_hz, "at least", "Hz"),
        ("max_rate_hz", env.max_rate_hz, c.max_rate_hz, "at most", "Hz"),
    )
    return [b for b in bounds if not (b[1] <= b[2] if b[3] == "at most" else b[1] >= b[2])]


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
    same_side = prev_sent == 0.0 or (prev_sent > 0.0) == (torque > 0.0)
    if a_new - (a_old if same_side else 0.0) > env.max_step + slack:
        return Violation.STEP
    if same_side:
        if a_new >= a_old:
            need = (a_new - a_old - slack) / env.rate_up
        else:
            need = (a_old - a_new - slack) / env.rate_down
    else:
        need = max(0.0, a_old - slack) / env.rate_down + max(0.0, a_new - slack) / env.rate_up
    # a time running backwards (a log whose clock stepped back) is no time at all
    return Violation.OK if need <= max(dt, 0.0) * (1.0 + 1e-9) else Violation.RATE
