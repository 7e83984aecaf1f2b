"""Guidance law (thesis eq. 2.3) and the filtered differentiator it needs.

``T_h = K1 · (a1·e_y + a2·ė_y + a3·e_θ + a4·ė_θ)`` with ``e_y`` the near-point
lateral error and ``e_θ`` the far-point heading error (see
:mod:`hgs_runtime.conventions` for their signs).

The derivatives come from a first-order filtered difference evaluated only when a
new vehicle-state sample arrives, using the real time between samples, so an
irregular arrival (a late or a lost frame) does not distort it, and the low-pass
with time constant ``tau`` keeps position quantisation (1 mm) from turning into
noise. A gap longer than ``max_dt`` restarts the filter with a zero derivative.
"""

from __future__ import annotations

from typing import Final, NamedTuple

from .conventions import wrap_angle

# Hot-path named tuples are made with tuple.__new__: calling the class runs its
# generated __new__ as interpreted Python (about 1 us for a record), this stays in C.
_tnew: Final = tuple.__new__


class Differentiator(NamedTuple):
    value: float = 0.0
    time: float = 0.0
    derivative: float = 0.0
    primed: bool = False


DIFFERENTIATOR: Final = Differentiator  # (a Final name: read natively when compiled)


def differentiate(
    d: Differentiator, value: float, t: float, tau: float, max_dt: float, angular: bool = False
) -> Differentiator:
    if not d.primed:
        return _tnew(DIFFERENTIATOR, (value, t, 0.0, True))
    dt = t - d.time
    if dt <= 0.0:
        return d
    if dt > max_dt:
        return _tnew(DIFFERENTIATOR, (value, t, 0.0, True))
    delta = wrap_angle(value - d.value) if angular else value - d.value
    raw = delta / dt
    alpha = dt / (tau + dt)
    return _tnew(DIFFERENTIATOR, (value, t, d.derivative + alpha * (raw - d.derivative), True))


class Gains(NamedTuple):
    k1: float
    a1: float
    a2: float
    a3: float
    a4: float

    @classmethod
    def from_config(cls, g) -> "Gains":
        return cls(g.k1, g.a1, g.a2, g.a3, g.a4)


class GuidanceTerms(NamedTuple):
    lateral: float  # K1·a1·e_y
    lateral_rate: float  # K1·a2·ė_y
    heading: float  # K1·a3·e_θ
    heading_rate: float  # K1·a4·ė_θ

    @property
    def total(self) -> float:
        return self.lateral + self.lateral_rate + self.heading + self.heading_rate


def guidance_terms(g: Gains, e_y: float, de_y: float, e_theta: float, de_theta: float) -> GuidanceTerms:
    return _tnew(GuidanceTerms, guidance_values(g, e_y, de_y, e_theta, de_theta))


def guidance_values(g: Gains, e_y: float, de_y: float, e_theta: float,
                    de_theta: float) -> tuple[float, float, float, float]:
    """The four terms of :class:`GuidanceTerms`, as plain values (their sum, in this order, is
    ``GuidanceTerms.total``)."""
    k = g.k1
    return k * g.a1 * e_y, k * g.a2 * de_y, k * g.a3 * e_theta, k * g.a4 * de_theta
