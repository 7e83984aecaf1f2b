"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Guidance law (thesis eq. 2.3) and the filtered differentiator it needs.

``T_h = K1 · (a1·e_y + a2·ė_y + a3·e_θ + a4·ė_θ)`` with ``e_y`` the near-point
lateral error and ``e_θ`` the far-point heading error (see
:mod:`hgs_runtime.core.conventions` for their signs).

The derivatives come from a first-order filtered difference evaluated only when a
new vehicle-state sample arrives, using the real time between samples, so an
irregular arrival (a late or a lost frame) does not distort it, and the low-pass
with time constant ``tau`` keeps position quantisation (1 mm) from turning into
noise. A gap longer than ``max_dt`` restarts the filter with a zero derivative.
"""

from __future__ import annotations

from typing import Final, NamedTuple

from .conventions import wrap_angle


class Differentiator:
    """A filtered derivative's state: the last sample (value, time) and the derivative."""

    def __init__(self, *, value: float = 0.0, time: float = 0.0, derivative: float = 0.0,
                 primed: bool = False) -> None:
        self.value: Final = value
        self.time: Final = time  # s
        self.derivative: Final = derivative  # value per second
        self.primed: Final = primed  # False: no sample yet


def differentiate(
    d: Differentiator, value: float, t: float, tau: float, max_dt: float, angular: bool = False
) -> Differentiator:
    """Take in a new sample (``angular``: the difference is wrapped to (-pi, pi])."""
    if not d.primed:
        return Differentiator(value=value, time=t, derivative=0.0, primed=True)
    dt = t - d.time
    if dt <= 0.0:
        return d
    if dt > max_dt:
        return Differentiator(value=value, time=t, derivative=0.0, primed=True)
    delta = wrap_angle(value - d.value) if angular else value - d.value
    raw = delta / dt
    alpha = dt / (tau + dt)
    return Differentiator(value=value, time=t, derivative=d.derivative + alpha * (raw - d.derivative), primed=True)


class Gains(NamedTuple):
    k1: float
    a1: float
    a2: float
    a3: float
    a4: float

    @classmethod
    def from_config(cls, g) -> "Gains":
        return cls(g.k1, g.a1, g.a2, g.a3, g.a4)


class GuidanceTerms:
    """The four terms of the guidance law, N·m; their sum is the raw guidance torque."""

    def __init__(self, *, lateral: float, lateral_rate: float, heading: float, heading_rate: float) -> None:
        self.lateral: Final = lateral  # K1·a1·e_y
        self.lateral_rate: Final = lateral_rate  # K1·a2·ė_y
        self.heading: Final = heading  # K1·a3·e_θ
        self.heading_rate: Final = heading_rate  # K1·a4·ė_θ

    @property
    def total(self) -> float:
        return self.lateral + self.lateral_rate + self.heading + self.heading_rate


def guidance_terms(g: Gains, e_y: float, de_y: float, e_theta: float, de_theta: float) -> GuidanceTerms:
    """Thesis eq. 2.3, term by term."""
    k = g.k1
    return GuidanceTerms(lateral=k * g.a1 * e_y, lateral_rate=k * g.a2 * de_y, heading=k * g.a3 * e_theta,
                         heading_rate=k * g.a4 * de_theta)
