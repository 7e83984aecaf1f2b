"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Simulated plant: steering column, linear bicycle model, steering motor, sensors.

Pure numerics, no bus and no clock. Everything inside is SI and follows ISO 8855
(see :mod:`hgs_runtime.core.conventions`): y left, yaw / steering angles positive to the left,
a positive torque on the steering wheel steers left.

Model (thesis sec. 2.6, 2.7; Table 4.4 for the numbers, in ``config/plant.yaml``)
--------------------------------------------------------------------------------
Steering column (eq. 2.4, 2.5), with the steering motor's applied torque ``T_m`` in the
place of the guidance torque ``T_h``::

    J_s * phi'' + B_s * phi' = T_d + T_m + T_a          delta = K_t * phi

Linear bicycle model at speed ``v`` (eq. 2.6, 2.7), states sideslip ``beta`` and yaw rate
``r``; ``K_f`` and ``K_r`` are per tyre, hence the factors 2::

    m v beta' + 2 (K_f + K_r) beta + (m v + (2/v)(l_f K_f - l_r K_r)) r = 2 K_f delta
    2 (l_f K_f - l_r K_r) beta + I r' + (2 (l_f^2 K_f + l_r^2 K_r) / v) r = 2 l_f K_f delta

Aligning torque at the steering wheel (eq. 2.8, 2.9)::

    T_a   = K_aln * (beta + l_f r / v - delta)        (= -K_aln * front slip angle)
    K_aln = 2 E_t K_f K_t / (1 + 2 E_t K_f / K_s)      = 154.22 N m/rad with Table 4.4

so ``T_a`` is restoring: negative for a positive (leftward) front slip angle.

Pose: ``yaw' = r``, movement direction ``theta = yaw + beta``, ``x' = v cos(theta)``,
``y' = v sin(theta)``. ``yaw`` is integrated continuously and *not* wrapped (wrap it with
:func:`hgs_runtime.core.conventions.wrap_angle` where a bounded angle is needed).

Steering motor: the enabled command is clamped to +-``motor_torque_limit`` and passed
through a first-order lag ``tau_m * T_m' = T_cmd - T_m``. A disabled (or non-finite)
command cuts the applied torque to 0 at once and resets the lag state, so re-enabling
ramps up from zero.

Integration
-----------
The inputs (driver torque, motor command) are held constant over each ``step(dt, ...)``
(zero-order hold, as for a 120 Hz sampled loop). The motor lag is a decoupled first-order
system with a constant input, so it is solved *exactly* (``T_m(s) = c + (T_m0 - c) e^(-s/tau)``)
and evaluated at the RK4 stage times; that removes the fastest mode (1/tau = 100 1/s)
from the explicit integration and keeps any tau >= 0 stable.

The coupled column / tyre / pose states ``(x, y, yaw, beta, r, phi, phi')`` are
integrated with classical fourth-order Runge-Kutta at a fixed sub-step length
``h = (1/120 s) / rk4_substeps``; a call with another ``dt`` uses ``ceil(dt / h)``
equal sub-steps of at most that length.

Choice of ``rk4_substeps = 2`` (h = 1/240 s). Eigenvalues of the linear part (Table 4.4):

=========  ==========================================================
 speed      eigenvalues (1/s)
=========  ==========================================================
 10 km/h    -156, -43, -7.0, -0.23
 30 km/h    -49.5, -10.6 +- 5.1j, -1.6
 60 km/h    -17.1, -11.1, -5.26 +- 5.38j  (column / yaw coupling)
 100 km/h   -10.1 +- 9.4j, -2.55 +- 7.06j
=========  ==========================================================

At 60 km/h the stiffest mode (tyre / yaw, 17 1/s) gives ``|lambda h| = 0.071`` -- far
inside RK4's accurate region; the column's own ``B_s/J_s = 5.2 1/s`` couples through
``K_aln K_t / J_s = 82 1/s^2`` into a 7.5 rad/s mode, also benign. The tyre lag grows
like ``1/v``: with ``h = 1/240 s`` RK4 stays stable down to about 2.4 km/h
(``|lambda h| < 2.78``) and accurate (``|lambda h| < 0.5``) above about 13 km/h; speeds
below :data:`MIN_SPEED` are rejected.

Measured against the same plant with 10x finer sub-steps (h = 1/2400 s), 20 s with a
0.5-3 Hz driver-torque chirp and +-1 N m motor steps every second
(``tests/test_plant.py::test_substep_convergence``, tolerance 1e-6 rad / 1e-5 m /
1e-7 rad/s):

==============  ==============  ==============  ===============
 sub-steps       max abs d phi   max abs d y     max abs d r
==============  ==============  ==============  ===============
 1 (60 km/h)     2.5e-6 rad      3.6e-5 m        5.7e-7 rad/s
 2 (60 km/h)     1.6e-7 rad      2.3e-6 m        3.6e-8 rad/s
 2 (10 km/h)     1.6e-7 rad      1.5e-6 m        9.9e-9 rad/s
==============  ==============  ==============  ===============

The error is fourth order (x16 per halving) and dominated by the RK4 quadrature of the
motor's exponential response (h / tau = 0.42); with the driver torque alone it is 1.3e-9
rad. With two sub-steps it is four orders of magnitude below the 0.1 deg (1.7e-3 rad)
angle-sensor resolution at every speed, for ~1.5 us more than one sub-step.

Cost (CPython 3.11, this container, ``timeit`` best of 5): ``Plant.step`` at dt = 1/120
is 3.5 us with 2 sub-steps (2.0 us with 1, 6.4 us with 4); ``Plant.sensors()`` 0.9 us;
``Plant.state`` 1.1 us. ``python -m hgs_runtime.sim.plant`` re-runs a micro-benchmark.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Final, NamedTuple

from hgs_runtime.core.conventions import is_finite
from hgs_runtime.configuration.simfiles import MIN_SPEED, PlantParams

__all__ = [
    "PlantState",
    "PlantSensors",
    "SteadyStateCornering",
    "Plant",
    "steady_state_cornering",
    "quantize",
    "NOMINAL_DT",
]

NOMINAL_DT: Final = 1.0 / 120.0
"""The loop period the sub-step count refers to (120 Hz)."""


# --------------------------------------------------------------------------------------
# Closed-form steady-state cornering
# --------------------------------------------------------------------------------------


class SteadyStateCornering(NamedTuple):
    """Steady state on a circle; unpacks as ``(phi, delta, T_a, beta, r)``.

    The column is in equilibrium when driver + motor torque equal ``-aligning_torque``.
    """

    wheel_angle: float  # phi, rad
    front_wheel_angle: float  # delta, rad
    aligning_torque: float  # T_a at the steering wheel, N m
    beta: float  # sideslip, rad
    yaw_rate: float  # r, rad/s


def steady_state_cornering(params: PlantParams, radius: float, speed: float) -> SteadyStateCornering:
    """Closed-form steady state of the linear bicycle model on a circle of signed ``radius``.

    ``radius > 0`` is a left-hand circle (curvature positive left), ``radius < 0`` a right
    one, ``math.inf`` a straight line. ``r = v / R``; with ``beta' = r' = 0`` eq. 2.6/2.7 give

        beta  = r (l_r / v - m l_f v / (2 K_r L))
        delta = (2 (K_f + K_r) beta + (m v + (2/v)(l_f K_f - l_r K_r)) r) / (2 K_f)

    and ``phi = delta / K_t``, ``T_a = K_aln (beta + l_f r / v - delta)``.
    """
    if not (math.isfinite(speed) and speed >= MIN_SPEED):
        raise ValueError(f"speed must be >= {MIN_SPEED} m/s, got {speed!r}")
    if radius == 0.0 or math.isnan(radius):
        raise ValueError(f"radius must be non-zero (use math.inf for a straight), got {radius!r}")
    p = params
    m, lf, lr = p.mass, p.cg_to_front_axle, p.cg_to_rear_axle
    kf, kr = p.front_cornering_stiffness, p.rear_cornering_stiffness
    v = speed
    r = v / radius
    wheelbase = lf + lr
    beta = r * (lr / v - m * lf * v / (2.0 * kr * wheelbase))
    delta = (2.0 * (kf + kr) * beta + (m * v + (2.0 / v) * (lf * kf - lr * kr)) * r) / (2.0 * kf)
    phi = delta / p.k_t
    t_a = p.k_aln * (beta + lf * r / v - delta)
    return SteadyStateCornering(phi, delta, t_a, beta, r)


# --------------------------------------------------------------------------------------
# Quantisation
# --------------------------------------------------------------------------------------


def quantize(value: float, resolution: float) -> float:
    """Round ``value`` to the nearest multiple of ``resolution`` (ties away from zero).

    ``resolution <= 0`` returns ``value`` unchanged.
    """
    if resolution <= 0.0:
        return value
    n = math.floor(abs(value) / resolution + 0.5)
    return math.copysign(n * resolution, value) if n else 0.0


# --------------------------------------------------------------------------------------
# Plant
# --------------------------------------------------------------------------------------


class PlantState:
    """A snapshot of the plant (read-only by convention; a plain class, so that the
    compiled build constructs it in C: the lock-step loop takes several a cycle)."""

    __slots__ = ("x", "y", "yaw", "beta", "yaw_rate", "phi", "phi_dot", "motor_torque", "speed")

    def __init__(self, x: float, y: float, yaw: float, beta: float, yaw_rate: float, phi: float,
                 phi_dot: float, motor_torque: float, speed: float) -> None:
        self.x = x  # m, course frame
        self.y = y  # m, left positive
        self.yaw = yaw  # rad, continuous (not wrapped)
        self.beta = beta  # rad, sideslip (velocity left of heading positive)
        self.yaw_rate = yaw_rate  # rad/s
        self.phi = phi  # steering-wheel angle, rad
        self.phi_dot = phi_dot  # rad/s
        self.motor_torque = motor_torque  # applied by the steering motor, N m
        self.speed = speed  # m/s

    @property
    def movement_direction(self) -> float:
        """Course angle ``yaw + beta`` (rad, not wrapped)."""
        return self.yaw + self.beta

    def values(self) -> tuple[float, ...]:
        return (self.x, self.y, self.yaw, self.beta, self.yaw_rate, self.phi, self.phi_dot,
                self.motor_torque, self.speed)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PlantState) and self.values() == other.values()

    def __hash__(self) -> int:
        return hash(self.values())

    def __repr__(self) -> str:
        return (f"PlantState(x={self.x!r}, y={self.y!r}, yaw={self.yaw!r}, beta={self.beta!r}, "
                f"yaw_rate={self.yaw_rate!r}, phi={self.phi!r}, phi_dot={self.phi_dot!r}, "
                f"motor_torque={self.motor_torque!r}, speed={self.speed!r})")


class PlantSensors:
    """What the steering unit reports, quantised at the configured resolutions."""

    __slots__ = ("driver_torque", "wheel_angle", "wheel_rate", "motor_torque")

    def __init__(self, driver_torque: float, wheel_angle: float, wheel_rate: float, motor_torque: float) -> None:
        self.driver_torque = driver_torque  # N m (measured T_m = T_d - J phi'' ~ T_d, eq. 3.1; reported as T_d)
        self.wheel_angle = wheel_angle  # rad
        self.wheel_rate = wheel_rate  # rad/s
        self.motor_torque = motor_torque  # applied motor torque, N m

    def values(self) -> tuple[float, ...]:
        return (self.driver_torque, self.wheel_angle, self.wheel_rate, self.motor_torque)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PlantSensors) and self.values() == other.values()

    def __hash__(self) -> int:
        return hash(self.values())

    def __repr__(self) -> str:
        return (f"PlantSensors(driver_torque={self.driver_torque!r}, wheel_angle={self.wheel_angle!r}, "
                f"wheel_rate={self.wheel_rate!r}, motor_torque={self.motor_torque!r})")


class Plant:
    """Steering column + linear bicycle model + steering motor, advanced by :meth:`step`."""

    __slots__ = (
        "params",
        "_x", "_y", "_yaw", "_beta", "_r", "_phi", "_w", "_tm", "_v", "_td",
        "_a11", "_a12", "_b1", "_a21", "_a22", "_b2",
        "_ka_b", "_ka_r", "_ka_p", "_inv_j", "_b_over_j", "_limit", "_tau",
        "_h_max", "_dt", "_n", "_h", "_e_half", "_e_full",
    )

    def __init__(self, params: PlantParams):
        self.params = params
        self._inv_j = 1.0 / params.column_inertia
        self._b_over_j = params.column_damping / params.column_inertia
        self._limit = params.motor_torque_limit
        self._tau = params.motor_time_constant
        self._h_max = NOMINAL_DT / params.rk4_substeps
        self._dt = -1.0
        self._n = 1
        self._h = 0.0
        self._e_half = 0.0
        self._e_full = 0.0
        self.reset()

    # -- set-up ------------------------------------------------------------------------

    def reset(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, speed: float | None = None) -> None:
        """Place the vehicle at ``(x, y, yaw)`` driving straight at ``speed`` (default: config).

        Sideslip, yaw rate, wheel angle and rate, motor torque and driver torque are zeroed.
        """
        self._x = float(x)
        self._y = float(y)
        self._yaw = float(yaw)
        self._beta = 0.0
        self._r = 0.0
        self._phi = 0.0
        self._w = 0.0
        self._tm = 0.0
        self._td = 0.0
        self.set_speed(self.params.speed if speed is None else speed)

    def set_speed(self, speed: float) -> None:
        """Change the (slowly varying) speed; the other states are kept."""
        if not (math.isfinite(speed) and speed >= MIN_SPEED):
            raise ValueError(f"speed must be a finite number >= {MIN_SPEED} m/s, got {speed!r}")
        p = self.params
        m, inertia = p.mass, p.yaw_inertia
        lf, lr = p.cg_to_front_axle, p.cg_to_rear_axle
        kf, kr = p.front_cornering_stiffness, p.rear_cornering_stiffness
        kt = p.k_t
        v = float(speed)
        self._v = v
        self._a11 = -2.0 * (kf + kr) / (m * v)
        self._a12 = -1.0 - 2.0 * (lf * kf - lr * kr) / (m * v * v)
        self._b1 = 2.0 * kf * kt / (m * v)  # per rad of steering-wheel angle
        self._a21 = -2.0 * (lf * kf - lr * kr) / inertia
        self._a22 = -2.0 * (lf * lf * kf + lr * lr * kr) / (inertia * v)
        self._b2 = 2.0 * lf * kf * kt / inertia
        ka = p.k_aln
        self._ka_b = ka
        self._ka_r = ka * lf / v
        self._ka_p = ka * kt

    def _prepare(self, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        n = max(1, math.ceil(dt / self._h_max - 1e-9))
        h = dt / n
        self._n = n
        self._h = h
        if self._tau > 0.0:
            self._e_half = math.exp(-0.5 * h / self._tau)
            self._e_full = math.exp(-h / self._tau)
        else:
            self._e_half = 0.0
            self._e_full = 0.0
        self._dt = dt

    # -- read-out ----------------------------------------------------------------------

    @property
    def state(self) -> PlantState:
        return PlantState(self._x, self._y, self._yaw, self._beta, self._r,
                          self._phi, self._w, self._tm, self._v)

    @property
    def speed(self) -> float:
        return self._v

    @property
    def front_wheel_angle(self) -> float:
        """delta = K_t * phi (rad)."""
        return self._phi * self.params.k_t

    @property
    def aligning_torque(self) -> float:
        """T_a at the steering wheel for the current state (N m)."""
        return self._ka_b * self._beta + self._ka_r * self._r - self._ka_p * self._phi

    @property
    def driver_torque(self) -> float:
        """Driver torque applied during the last step (N m, unquantised)."""
        return self._td

    def sensors(self) -> PlantSensors:
        """Quantised measurements (round to nearest, ties away from zero)."""
        p = self.params
        return PlantSensors(
            quantize(self._td, p.driver_torque_resolution),
            quantize(self._phi, p.wheel_angle_resolution),
            quantize(self._w, p.wheel_rate_resolution),
            quantize(self._tm, p.motor_torque_resolution),
        )

    # -- integration -------------------------------------------------------------------

    def step(self, dt: float, driver_torque: float, torque_command: float, enabled: bool) -> None:
        """Advance by ``dt`` with the driver torque and motor command held constant.

        ``torque_command`` (N m, positive steers left) is applied only when ``enabled``;
        it is clamped to the motor limit and lagged. A non-finite command is treated as
        disabled (the unit refuses it). A non-finite driver torque raises ``ValueError``.
        """
        if dt != self._dt:
            self._prepare(dt)
        if not is_finite(driver_torque):
            raise ValueError(f"driver_torque must be finite, got {driver_torque!r}")
        td = driver_torque
        self._td = td

        if enabled and is_finite(torque_command):
            lim = self._limit
            c = lim if torque_command > lim else (-lim if torque_command < -lim else torque_command)
            tm = self._tm
        else:
            c = 0.0
            tm = 0.0
        self._integrate(td, c, tm)

    def _integrate(self, td: float, c: float, tm: float) -> None:
        """``self._n`` RK4 steps of the column, the bicycle model and the motor lag from the
        motor torque ``tm`` towards the command ``c``, with the driver torque ``td``."""
        e_half = self._e_half
        e_full = self._e_full

        a11 = self._a11; a12 = self._a12; b1 = self._b1
        a21 = self._a21; a22 = self._a22; b2 = self._b2
        kab = self._ka_b; kar = self._ka_r; kap = self._ka_p
        ij = self._inv_j; bj = self._b_over_j
        v = self._v
        h = self._h
        hh = 0.5 * h
        h6 = h / 6.0
        vh6 = v * h6

        x = self._x; y = self._y; psi = self._yaw
        b = self._beta; r = self._r; p = self._phi; w = self._w

        for _ in range(self._n):
            d = tm - c
            tq1 = td + tm
            tq2 = td + c + d * e_half
            tm = c + d * e_full
            tq4 = td + tm

            # stage 1
            k1b = a11 * b + a12 * r + b1 * p
            k1r = a21 * b + a22 * r + b2 * p
            k1w = (tq1 + kab * b + kar * r - kap * p) * ij - bj * w
            th = psi + b
            cx = math.cos(th); cy = math.sin(th)
            # stage 2
            b_ = b + hh * k1b; r2 = r + hh * k1r; p_ = p + hh * w; w2 = w + hh * k1w
            k2b = a11 * b_ + a12 * r2 + b1 * p_
            k2r = a21 * b_ + a22 * r2 + b2 * p_
            k2w = (tq2 + kab * b_ + kar * r2 - kap * p_) * ij - bj * w2
            th = psi + hh * r + b_
            cx += 2.0 * math.cos(th); cy += 2.0 * math.sin(th)
            # stage 3
            b_ = b + hh * k2b; r3 = r + hh * k2r; p_ = p + hh * w2; w3 = w + hh * k2w
            k3b = a11 * b_ + a12 * r3 + b1 * p_
            k3r = a21 * b_ + a22 * r3 + b2 * p_
            k3w = (tq2 + kab * b_ + kar * r3 - kap * p_) * ij - bj * w3
            th = psi + hh * r2 + b_
            cx += 2.0 * math.cos(th); cy += 2.0 * math.sin(th)
            # stage 4
            b_ = b + h * k3b; r4 = r + h * k3r; p_ = p + h * w3; w4 = w + h * k3w
            k4b = a11 * b_ + a12 * r4 + b1 * p_
            k4r = a21 * b_ + a22 * r4 + b2 * p_
            k4w = (tq4 + kab * b_ + kar * r4 - kap * p_) * ij - bj * w4
            th = psi + h * r3 + b_
            cx += math.cos(th); cy += math.sin(th)
            # combine
            x += vh6 * cx
            y += vh6 * cy
            psi += h6 * (r + 2.0 * (r2 + r3) + r4)
            p += h6 * (w + 2.0 * (w2 + w3) + w4)
            b += h6 * (k1b + 2.0 * (k2b + k3b) + k4b)
            r += h6 * (k1r + 2.0 * (k2r + k3r) + k4r)
            w += h6 * (k1w + 2.0 * (k2w + k3w) + k4w)

        self._x = x; self._y = y; self._yaw = psi
        self._beta = b; self._r = r; self._phi = p; self._w = w
        self._tm = tm


def _benchmark(n: int = 20000) -> dict[str, float]:  # pragma: no cover - manual tool
    import time

    from hgs_runtime.configuration.simfiles import load_plant_params

    params = load_plant_params(Path(__file__).resolve().parents[2] / "config" / "plant.yaml")
    plant = Plant(params)
    dt = NOMINAL_DT
    out: dict[str, float] = {}

    def timed(label: str, fn: Callable[[int], None]) -> None:
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            fn(n)
            best = min(best, time.perf_counter() - t0)
        out[label] = best / n * 1e6

    def run_step(k: int) -> None:
        st = plant.step
        for i in range(k):
            st(dt, 0.5 * math.sin(i * 0.02), 1.0, True)

    def run_sensors(k: int) -> None:
        se = plant.sensors
        for _ in range(k):
            se()

    timed("step_us", run_step)
    timed("sensors_us", run_sensors)
    return out


if __name__ == "__main__":  # pragma: no cover
    for key, val in _benchmark().items():
        print(f"{key}: {val:.2f}")
