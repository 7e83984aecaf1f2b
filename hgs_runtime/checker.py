"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Independent output checker: the last gate before a command frame goes out.

It re-reads the command *from the encoded frame* and judges it against the shared
:class:`~hgs_runtime.limits.Limits`, with its own code (it does not call the
limiter). A command that fails is replaced by 0 and disabled by the caller,
counted and logged: it is never sent.
"""

from __future__ import annotations

from typing import Final
from enum import IntEnum

from .conventions import is_finite
from .limits import Limits


class Violation(IntEnum):
    OK = 0
    NON_FINITE = 1
    OVER_BOUND = 2
    RATE = 3
    DISABLED_NONZERO = 4


_EPS: Final = 1e-9


def check_command(torque: float, enabled: bool, prev_sent: float, dt: float, lim: Limits) -> Violation:
    """Judge one outgoing command against the previous *sent* command."""
    if not is_finite(torque):
        return Violation.NON_FINITE
    if torque == 0.0:
        return Violation.OK
    if not enabled:
        return Violation.DISABLED_NONZERO
    if abs(torque) > lim.max_torque + _EPS:
        return Violation.OVER_BOUND
    slack = lim.resolution + _EPS
    a_new, a_old = abs(torque), abs(prev_sent)
    if prev_sent == 0.0 or (prev_sent > 0.0) == (torque > 0.0):
        if a_new >= a_old:
            need = (a_new - a_old - slack) / lim.rate_up
        else:
            need = (a_old - a_new - slack) / lim.rate_down
    else:
        need = max(0.0, a_old - slack) / lim.rate_down + max(0.0, a_new - slack) / lim.rate_up
    return Violation.OK if need <= dt * (1.0 + 1e-9) else Violation.RATE
