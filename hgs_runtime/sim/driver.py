"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Driver model: two-point visual part + neuromuscular part (thesis sec. 2.3, 2.4, 4.2).

Pure numerics, SI, ISO 8855 signs (a positive lane error asks for a leftward, positive
wheel angle / torque). The caller computes the lane errors at the driver's own look-ahead
points (:attr:`Driver.near_lookahead`, :attr:`Driver.far_lookahead`) with the runtime's
lane-error function and passes them to :meth:`Driver.step`.

Visual part (eq. 4.3 and Fig. 2.5)::

    u    = a1 e_y + a2 int(e_y) dt + a3 de_y/dt + a4 e_theta
    phi' = e^(-t_p s) u  ~  (1 - 0.5 t_p s) / (1 + 0.5 t_p s) u           (first-order Pade)

realised as ``z' = (2/t_p)(u - z)``, ``phi' = 2 z - u`` -- the state-space form of eq. 4.2,
with ``a3`` added (eq. 4.2 leaves it out because it is zero with normal vision).

Neuromuscular part (Fig. 2.7)::

    t_nms T_d' = -T_d + (K_d + K_nms) phi' - K_nms phi - K_hf T_h

``T_h`` is the guidance torque felt at the wheel (the motor's applied torque).

Eq. 4.2 prints ``-a3`` in the output row of ``phi'``; the state equations above it need
``-a4`` there (``phi' = -a2 x1 + 2 x2 - a1 e_y - a4 e_theta``), which is what is used.

Discretisation: the inputs ``(e_y, de_y/dt, e_theta, phi, T_h)`` are sampled at the start
of each step and held (zero-order hold); the linear 3-state system
``(int e_y, z, T_d)`` is then advanced *exactly* with the matrix exponential of the
augmented ``[[A, B], [0, 0]] dt`` (computed once per distinct ``dt``; the step itself is
plain float arithmetic, ~0.8 us). ``de_y/dt`` is the backward difference of the sampled
``e_y`` (0 on the first step after :meth:`Driver.reset`), optionally low-passed with the
time constant ``derivative_filter_s``. :meth:`Driver.step` returns ``T_d`` at the end of
the step, to be applied over that step by the plant.

Conditions (Table 4.3): ``normal``, ``low_visibility`` (no far point, ``a3 = 0.3``),
``declined_attention`` (``t_p = 0.5 s``) and ``hands_off`` (driver torque identically 0).
``K_d`` is 3.8 in manual driving and 3.2 while guidance is on (Tables 4.4, 4.5); switch
with :attr:`Driver.assisted`.

Torque pulse (sec. 4.3.1.3): optional ``magnitude`` N m for ``duration`` s, added to the
returned driver torque (not fed back into the neuromuscular state) from a start time, or
from the first step at which the passed ``station`` reaches a start station. A hands-off
driver returns 0 and ignores the pulse.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np

from hgs_runtime.configuration.simfiles import ConditionParams, DriverParams, PulseParams

__all__ = [
    "Driver",
    "CONDITION_NAMES",
]

CONDITION_NAMES: Final = ("normal", "low_visibility", "declined_attention", "hands_off")
"""The conditions of Table 4.3 plus hands-off; a config may add others."""

_EPS_T: Final = 1e-9  # tolerance on time comparisons (accumulated dt)


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Taylor series (small matrices)."""
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    s = max(0, int(math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0)
    a = m / (2.0**s)
    result = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for k in range(1, 20):
        term = term @ a / k
        result = result + term
    for _ in range(s):
        result = result @ result
    return result


_DEFAULT: Final = object()


class Driver:
    """Simulated driver; :meth:`step` returns the driver torque for the next ``dt``."""

    def __init__(
        self,
        params: DriverParams,
        condition: str | ConditionParams = "normal",
        *,
        assisted: bool = False,
        pulse: PulseParams | None | Any = _DEFAULT,
    ):
        self.params = params
        self._cond = params.condition(condition) if isinstance(condition, str) else condition
        self._assisted = bool(assisted)
        self.pulse: PulseParams | None = params.pulse if pulse is _DEFAULT else pulse
        self._dt = -1.0
        self._coef: tuple[float, ...] = ()
        self.reset()

    # -- configuration -----------------------------------------------------------------

    @property
    def condition(self) -> ConditionParams:
        return self._cond

    @property
    def hands_off(self) -> bool:
        return self._cond.hands_off

    @property
    def near_lookahead(self) -> float:
        """t_n (s): where the caller evaluates ``e_y``."""
        return self._cond.near_lookahead

    @property
    def far_lookahead(self) -> float | None:
        """t_f (s): where the caller evaluates ``e_theta``; None if the driver has no far point."""
        return self._cond.far_lookahead

    @property
    def assisted(self) -> bool:
        """True while guidance is on (uses ``k_d_assisted``)."""
        return self._assisted

    @assisted.setter
    def assisted(self, on: bool) -> None:
        on = bool(on)
        if on != self._assisted:
            self._assisted = on
            self._dt = -1.0  # rebuild the discretisation on the next step

    @property
    def k_d(self) -> float:
        nm = self.params.neuromuscular
        return nm.k_d_assisted if self._assisted else nm.k_d_manual

    # -- state read-out ----------------------------------------------------------------

    @property
    def time(self) -> float:
        """Driver time since :meth:`reset` (s), i.e. the sum of the step ``dt``s."""
        return self._t

    @property
    def target_wheel_angle(self) -> float:
        """phi' (rad) at the start of the last step."""
        return self._phi_target

    @property
    def neuromuscular_torque(self) -> float:
        """T_d of the neuromuscular state, without the pulse (N m)."""
        return self._td

    @property
    def pulse_torque(self) -> float:
        """Pulse torque included in the last returned driver torque (N m)."""
        return self._pulse_now

    @property
    def lateral_error_integral(self) -> float:
        return self._ie

    # -- dynamics ----------------------------------------------------------------------

    def reset(self) -> None:
        """Zero all internal states and the driver clock; re-arm the pulse."""
        self._ie = 0.0  # int(e_y) dt
        self._z = 0.0  # Pade state
        self._td = 0.0  # neuromuscular torque
        self._ey_prev: float | None = None
        self._dey = 0.0
        self._phi_target = 0.0
        self._t = 0.0
        self._pulse_t0: float | None = None
        self._pulse_now = 0.0

    def _prepare(self, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        c = self._cond
        nm = self.params.neuromuscular
        p = 2.0 / c.processing_delay
        q = 1.0 / nm.t_nms
        g = (self.k_d + nm.k_nms) * q
        a1, a2, a3, a4 = c.a1, c.a2, c.a3, c.a4
        # states (int e_y, z, T_d); inputs (e_y, de_y/dt, e_theta, phi, T_h)
        m = np.zeros((8, 8))
        m[1, 0] = p * a2
        m[1, 1] = -p
        m[2, 0] = -g * a2
        m[2, 1] = 2.0 * g
        m[2, 2] = -q
        m[0, 3] = 1.0
        m[1, 3:6] = (p * a1, p * a3, p * a4)
        m[2, 3:8] = (-g * a1, -g * a3, -g * a4, -q * nm.k_nms, -q * nm.k_hf)
        e = _expm(m * dt)
        self._coef = tuple(float(v) for v in e[:3, :].ravel())
        tf = self.params.derivative_filter
        self._deriv_alpha = 1.0 if tf <= 0.0 else -math.expm1(-dt / tf)
        self._dt = dt

    def step(
        self,
        dt: float,
        e_y: float,
        e_theta: float | None,
        phi: float,
        guidance_torque: float = 0.0,
        station: float | None = None,
    ) -> float:
        """Advance by ``dt`` and return the driver torque (N m) to apply over this step.

        ``e_y`` (m) is the lateral error at the near point, ``e_theta`` (rad) the yaw error
        at the far point (ignored, may be None, when the condition has no far point),
        ``phi`` the steering-wheel angle (rad), ``guidance_torque`` the guidance torque
        felt at the wheel (N m), ``station`` the distance along the course (m; needed
        only for a station-triggered pulse).
        """
        if self._cond.hands_off:
            if not (math.isfinite(dt) and dt > 0.0):
                raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
            self._t += dt
            self._pulse_now = 0.0
            return 0.0
        if dt != self._dt:
            self._prepare(dt)
        t = self._t
        self._t = t + dt
        pulse = self.pulse

        if self._cond.far_lookahead is None:
            e_theta = 0.0
        elif e_theta is None:
            raise ValueError(f"condition {self._cond.name!r} has a far point: e_theta is required")
        # de_y/dt: backward difference, optionally low-passed
        prev = self._ey_prev
        if prev is None:
            dey = 0.0
        else:
            raw = (e_y - prev) / dt
            dey = self._dey + self._deriv_alpha * (raw - self._dey)
        self._ey_prev = e_y
        self._dey = dey

        cond = self._cond
        ie = self._ie
        z = self._z
        td = self._td
        self._phi_target = 2.0 * z - (cond.a1 * e_y + cond.a2 * ie + cond.a3 * dey + cond.a4 * e_theta)

        (f00, f01, f02, g00, g01, g02, g03, g04,
         f10, f11, f12, g10, g11, g12, g13, g14,
         f20, f21, f22, g20, g21, g22, g23, g24) = self._coef
        th = guidance_torque
        self._ie = f00 * ie + f01 * z + f02 * td + g00 * e_y + g01 * dey + g02 * e_theta + g03 * phi + g04 * th
        self._z = f10 * ie + f11 * z + f12 * td + g10 * e_y + g11 * dey + g12 * e_theta + g13 * phi + g14 * th
        td = f20 * ie + f21 * z + f22 * td + g20 * e_y + g21 * dey + g22 * e_theta + g23 * phi + g24 * th
        self._td = td

        extra = 0.0
        if pulse is not None:
            t0 = self._pulse_t0
            if t0 is None:
                if pulse.start_time is not None:
                    if t >= pulse.start_time - _EPS_T:
                        t0 = self._pulse_t0 = pulse.start_time
                else:
                    if station is None:
                        raise ValueError("a station-triggered pulse needs the station argument")
                    if pulse.start_station is not None and station >= pulse.start_station:
                        t0 = self._pulse_t0 = t
            if t0 is not None and t0 - _EPS_T <= t < t0 + pulse.duration - _EPS_T:
                extra = pulse.magnitude
        self._pulse_now = extra
        return td + extra
