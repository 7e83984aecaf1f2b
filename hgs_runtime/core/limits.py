"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The torque limits, shared by the limiter and the independent output checker.

Rate rule (both layers use it, implemented separately):
a change from ``prev`` to ``cmd`` within ``dt`` is allowed when the time it needs
fits in ``dt``, moving toward zero at most at ``rate_down`` and away from zero at
most at ``rate_up``:

* same sign (or ``prev == 0``), growing:   ``(|cmd| - |prev|) / rate_up   <= dt``
* same sign, shrinking:                    ``(|prev| - |cmd|) / rate_down <= dt``
* sign reversal:               ``|prev| / rate_down + |cmd| / rate_up <= dt``
* ``cmd == 0`` is always allowed (an immediate cut).

Commands are rounded to the command signal's resolution (never past the bound), and
the checker accepts one resolution step of slack for that rounding.
"""

from __future__ import annotations

import math
from typing import Final, NamedTuple


class Limits(NamedTuple):
    max_torque: float  # N·m, |command| never exceeds this
    rate_up: float  # N·m/s, growth of |command|
    rate_down: float  # N·m/s, decay of |command| (a cut to 0 is always allowed)
    ramp_in_s: float
    ramp_out_s: float
    resolution: float  # N·m, least step of the command signal

    @classmethod
    def from_config(cls, lim, resolution: float) -> "Limits":
        return cls(
            lim.max_torque_nm,
            lim.rate_up_nm_per_s,
            lim.rate_down_nm_per_s,
            lim.ramp_in_s,
            lim.ramp_out_s,
            abs(resolution),
        )


def clamp(value: float, bound: float) -> float:
    """Clamp to ±bound; a non-finite value becomes 0."""
    if value != value or math.isinf(value):
        return 0.0
    if value > bound:
        return bound
    if value < -bound:
        return -bound
    return value


def quantise(value: float, resolution: float, bound: float) -> float:
    """Round to the nearest multiple of ``resolution`` without leaving ±``bound``.

    A value that would round past the bound, by a step or by one ulp, is taken one
    step toward zero instead.
    """
    if resolution <= 0.0:
        return value
    x = value / resolution
    n: int
    if -4503599627370496.0 < x < 4503599627370496.0:
        # round half to even, as round() does, in native arithmetic (below 2**52,
        # x - int(x) is exact)
        n = int(x)
        d = x - n
        if d > 0.5 or (d == 0.5 and n & 1):
            n += 1
        elif d < -0.5 or (d == -0.5 and n & 1):
            n -= 1
    else:  # already a whole number, or NaN / inf (round raises, as it always did)
        n = round(x)
    q = n * resolution
    if q > bound or q < -bound:
        # the largest step count m with m·resolution <= bound (the product grows with m,
        # and -m·resolution is its exact negative): one step toward zero at most, as a rule
        m = int(bound / resolution)
        while m > 0 and m * resolution > bound:
            m -= 1
        while (m + 1) * resolution <= bound:
            m += 1
        q = (m if n > 0 else -m) * resolution
    return q


def rate_limit(prev: float, target: float, dt: float, lim: Limits) -> float:
    """Move from ``prev`` toward ``target`` as far as the rate rule allows in ``dt``."""
    if target == 0.0 and prev == 0.0:
        return 0.0
    up = lim.rate_up * dt
    down = lim.rate_down * dt
    if prev == 0.0 or (prev > 0.0) == (target > 0.0):
        ap, at = abs(prev), abs(target)
        s = 1.0 if target > 0.0 else -1.0  # (target 0 here: prev < 0, or the early return above)
        if at >= ap:
            mag = at if at - ap <= up else ap + up
        else:
            mag = at if ap - at <= down else ap - down
        return s * mag
    # sign reversal: first toward zero, then away with the time left
    ap = abs(prev)
    if ap >= down:
        return math.copysign(ap - down, prev)
    left = dt - ap / lim.rate_down
    mag = min(abs(target), left * lim.rate_up)
    return math.copysign(mag, target)


class Limited:
    """The limiter's result."""

    def __init__(self, *, target: float, exact: float, command: float) -> None:
        self.target: Final = target  # clamped, ramped torque the limiter aims at
        self.exact: Final = exact  # rate-limited value before rounding: the limiter's state for the next cycle
        self.command: Final = command  # ``exact`` rounded to the command resolution: what goes into the frame


def limit(prev: float, raw: float, gain: float, dt: float, lim: Limits, fading: bool = False) -> Limited:
    """The limiter: clamp, ramp gain, rate limit, quantise.

    ``prev`` is the previous cycle's ``exact`` value: rate limiting continues from the
    unrounded value, so rounding never accumulates (a 5 N·m/s ramp stays 5 N·m/s,
    neither 4.92 by truncation nor 5.04 by rounding every step from a rounded start).
    ``fading`` (the ramp gain is falling: a ramp-out) keeps the command from growing or
    reversing while it fades, so a guidance that is being withdrawn never pushes harder
    against a driver who is, say, changing lanes.
    """
    target = clamp(raw, lim.max_torque) * gain
    if fading:
        if target * prev <= 0.0:
            target = 0.0
        elif abs(target) > abs(prev):
            target = prev
    exact = rate_limit(prev, target, dt, lim)
    return Limited(target=target, exact=exact, command=quantise(exact, lim.resolution, lim.max_torque))
