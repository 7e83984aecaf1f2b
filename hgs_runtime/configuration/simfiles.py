"""The simulation's parameter files: the plant (``config/plant.yaml``) and the driver
(``config/driver.yaml``), read into SI parameters for :mod:`hgs_runtime.sim.plant` and
:mod:`hgs_runtime.sim.driver`.

Edge units (km/h, degrees, milliseconds) are converted here, once; every value is checked by
:class:`~.yamlfile.Reader`, so an error names the file, the key and what was expected. Plain
Python: the models that use these parameters are compiled, the files are read once per start-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Final

from ..core.conventions import DEG, KMH
from ..values import ConfigError
from .yamlfile import Reader

__all__ = [
    "SimConfigError", "PlantConfigError", "DriverConfigError", "MIN_SPEED", "PlantParams", "load_plant_params",
    "ConditionParams", "NeuromuscularParams", "PulseParams", "DriverParams", "load_driver_params",
]


class SimConfigError(ConfigError):
    """A simulation parameter file is malformed; names the file, the key and what was expected."""

    top_level: ClassVar[str] = "<document>"


class PlantConfigError(SimConfigError):
    """Error in ``config/plant.yaml`` (or another plant parameter file)."""


class DriverConfigError(SimConfigError):
    """Error in ``config/driver.yaml`` (or another driver parameter file)."""


# --------------------------------------------------------------------------------------
# The plant
# --------------------------------------------------------------------------------------

MIN_SPEED: Final = 1.0
"""Lowest speed (m/s) the linear bicycle model is run at; the model is singular at 0."""


@dataclass(frozen=True)
class PlantParams:
    """Plant parameters in SI (the loader converts the config's edge units)."""

    mass: float  # m, kg
    yaw_inertia: float  # I, kg m^2
    cg_to_front_axle: float  # l_f, m
    cg_to_rear_axle: float  # l_r, m
    front_cornering_stiffness: float  # K_f per tyre, N/rad
    rear_cornering_stiffness: float  # K_r per tyre, N/rad
    speed: float  # v, m/s (initial / nominal)
    column_inertia: float  # J_s, kg m^2
    column_damping: float  # B_s, N m s/rad
    steering_ratio: float  # phi / delta = 1 / K_t
    total_trail: float  # E_t, m
    kingpin_stiffness: float  # K_s, N m/rad
    motor_time_constant: float  # s (0 = ideal)
    motor_torque_limit: float  # N m
    driver_torque_resolution: float  # N m (0 = unquantised)
    wheel_angle_resolution: float  # rad (0 = unquantised)
    wheel_rate_resolution: float  # rad/s (0 = unquantised)
    motor_torque_resolution: float  # N m (0 = unquantised)
    rk4_substeps: int  # RK4 sub-steps per 1/120 s

    @property
    def k_t(self) -> float:
        """Transmission ratio K_t = delta / phi."""
        return 1.0 / self.steering_ratio

    @property
    def k_aln(self) -> float:
        """Aligning coefficient K_aln at the steering wheel (eq. 2.9), N m/rad."""
        ekf2 = 2.0 * self.total_trail * self.front_cornering_stiffness
        return ekf2 * self.k_t / (1.0 + ekf2 / self.kingpin_stiffness)

    @property
    def wheelbase(self) -> float:
        return self.cg_to_front_axle + self.cg_to_rear_axle


def load_plant_params(path: str | Path) -> PlantParams:
    """Load ``config/plant.yaml`` (edge units) into SI :class:`PlantParams`.

    Raises :class:`PlantConfigError` (a :class:`ValueError`) naming file, key and the
    expected value for unknown or missing keys, wrong types and out-of-range values.
    """
    root = Reader.from_file(path, PlantConfigError)

    veh = root.section("vehicle")
    mass = veh.take_float("mass_kg", 0.0, 1e5, lo_open=True)
    yaw_inertia = veh.take_float("yaw_inertia_kg_m2", 0.0, 1e6, lo_open=True)
    lf = veh.take_float("cg_to_front_axle_m", 0.0, 20.0, lo_open=True)
    lr = veh.take_float("cg_to_rear_axle_m", 0.0, 20.0, lo_open=True)
    kf = veh.take_float("front_cornering_stiffness_n_per_rad", 0.0, 1e7, lo_open=True)
    kr = veh.take_float("rear_cornering_stiffness_n_per_rad", 0.0, 1e7, lo_open=True)
    speed_kmh = veh.take_float("speed_kmh", MIN_SPEED / KMH, 300.0)
    veh.finish()

    st = root.section("steering")
    js = st.take_float("column_inertia_kg_m2", 0.0, 10.0, lo_open=True)
    bs = st.take_float("column_damping_nm_s_per_rad", 0.0, 100.0)
    ratio = st.take_float("steering_ratio", 1.0, 100.0)
    et = st.take_float("total_trail_m", 0.0, 0.5)
    ks = st.take_float("kingpin_stiffness_nm_per_rad", 0.0, 1e8, lo_open=True)
    st.finish()

    mo = root.section("motor")
    tau_ms = mo.take_float("time_constant_ms", 0.0, 1000.0)
    limit = mo.take_float("torque_limit_nm", 0.0, 100.0, lo_open=True)
    mo.finish()

    se = root.section("sensors")
    res_td = se.take_float("driver_torque_resolution_nm", 0.0, 1.0)
    res_phi_deg = se.take_float("wheel_angle_resolution_deg", 0.0, 10.0)
    res_rate_deg = se.take_float("wheel_rate_resolution_deg_per_s", 0.0, 100.0)
    res_tm = se.take_float("motor_torque_resolution_nm", 0.0, 1.0)
    se.finish()

    it = root.section("integration")
    substeps = it.take_int("rk4_substeps", 1, 100)
    it.finish()

    root.finish()

    return PlantParams(
        mass=mass,
        yaw_inertia=yaw_inertia,
        cg_to_front_axle=lf,
        cg_to_rear_axle=lr,
        front_cornering_stiffness=kf,
        rear_cornering_stiffness=kr,
        speed=speed_kmh * KMH,
        column_inertia=js,
        column_damping=bs,
        steering_ratio=ratio,
        total_trail=et,
        kingpin_stiffness=ks,
        motor_time_constant=tau_ms * 1e-3,
        motor_torque_limit=limit,
        driver_torque_resolution=res_td,
        wheel_angle_resolution=res_phi_deg * DEG,
        wheel_rate_resolution=res_rate_deg * DEG,
        motor_torque_resolution=res_tm,
        rk4_substeps=substeps,
    )


# --------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ConditionParams:
    """Visual-part parameters of one driving condition (SI)."""

    name: str
    hands_off: bool = False
    a1: float = 0.0  # rad per m of e_y
    a2: float = 0.0  # rad per (m s) of int(e_y)
    a3: float = 0.0  # rad per (m/s) of de_y/dt
    a4: float = 0.0  # rad per rad of e_theta
    processing_delay: float = 0.1  # t_p, s
    near_lookahead: float = 0.3  # t_n, s
    far_lookahead: float | None = 1.0  # t_f, s; None = no far point (a4 must be 0)

    def __post_init__(self) -> None:
        if not self.hands_off:
            if not (self.processing_delay > 0.0 and math.isfinite(self.processing_delay)):
                raise ValueError(f"condition {self.name!r}: processing_delay must be > 0")
            if self.far_lookahead is None and self.a4 != 0.0:
                raise ValueError(f"condition {self.name!r}: a4 must be 0 without a far point")


@dataclass(frozen=True)
class NeuromuscularParams:
    k_d_manual: float = 3.8  # N m/rad
    k_d_assisted: float = 3.2  # N m/rad
    k_hf: float = 0.5  # -
    k_nms: float = 1.0  # N m/rad
    t_nms: float = 0.1  # s


@dataclass(frozen=True)
class PulseParams:
    """A torque pulse added to the driver torque; exactly one start must be given."""

    magnitude: float = 1.0  # N m (positive steers left)
    duration: float = 2.0  # s
    start_time: float | None = None  # s of driver time since reset
    start_station: float | None = None  # m along the course (needs ``station`` in step)

    def __post_init__(self) -> None:
        if (self.start_time is None) == (self.start_station is None):
            raise ValueError("PulseParams needs exactly one of start_time, start_station")
        if not self.duration >= 0.0:
            raise ValueError("PulseParams.duration must be >= 0")


@dataclass(frozen=True)
class DriverParams:
    conditions: tuple[ConditionParams, ...]
    neuromuscular: NeuromuscularParams = NeuromuscularParams()
    derivative_filter: float = 0.0  # s; 0 = plain backward difference
    pulse: PulseParams | None = None  # default pulse of a Driver (None = no pulse)

    def condition(self, name: str) -> ConditionParams:
        for c in self.conditions:
            if c.name == name:
                return c
        raise KeyError(f"unknown driver condition {name!r}; known: {[c.name for c in self.conditions]}")


def load_driver_params(path: str | Path) -> DriverParams:
    """Load ``config/driver.yaml`` into :class:`DriverParams`.

    Raises :class:`DriverConfigError` (a :class:`ValueError`) naming file, key and the
    expected value for unknown or missing keys, wrong types and out-of-range values.
    """
    root = Reader.from_file(path, DriverConfigError)

    conds_r = root.section("conditions")
    names = conds_r.keys()
    if not names:
        raise root.fail("conditions", "at least one condition", {})
    conditions = []
    for name in names:
        c = conds_r.section(name)
        hands_off = c.take_bool("hands_off", default=False)
        if hands_off:
            c.finish()
            conditions.append(ConditionParams(name=name, hands_off=True, far_lookahead=None))
            continue
        a1 = c.take_float("a1", 0.0, 10.0)
        a2 = c.take_float("a2", 0.0, 10.0)
        a3 = c.take_float("a3", 0.0, 10.0)
        a4 = c.take_float("a4", 0.0, 20.0)
        t_p = c.take_float("processing_delay_s", 0.005, 2.0)
        t_n = c.take_float("near_lookahead_s", 0.0, 5.0)
        t_f = c.take_number("far_lookahead_s", 0.0, 10.0, lo_open=True, allow_none=True)
        if t_f is None and a4 != 0.0:
            raise c.fail("a4", "0 when far_lookahead_s is null (no far point)", a4)
        c.finish()
        conditions.append(ConditionParams(name, False, a1, a2, a3, a4, t_p, t_n, t_f))
    conds_r.finish()

    nm = root.section("neuromuscular")
    nmp = NeuromuscularParams(
        k_d_manual=nm.take_float("k_d_manual", 0.0, 50.0),
        k_d_assisted=nm.take_float("k_d_assisted", 0.0, 50.0),
        k_hf=nm.take_float("k_hf", 0.0, 1.0),
        k_nms=nm.take_float("k_nms", 0.0, 50.0),
        t_nms=nm.take_float("t_nms_s", 0.005, 2.0),
    )
    nm.finish()

    deriv = root.take_float("derivative_filter_s", 0.0, 1.0)

    pulse: PulseParams | None = None
    if root.has("pulse"):
        pr = root.section("pulse")
        enabled = pr.take_bool("enabled")
        magnitude = pr.take_float("magnitude_nm", -20.0, 20.0)
        duration = pr.take_float("duration_s", 0.0, 600.0)
        start_time = pr.take_number("start_time_s", 0.0, 1e6, default=None)
        start_station = pr.take_number("start_station_m", -1e7, 1e7, default=None)
        if (start_time is None) == (start_station is None):
            key = "start_time_s" if start_time is None else "start_station_m"
            raise pr.fail(key, "exactly one of start_time_s, start_station_m",
                          {"start_time_s": start_time, "start_station_m": start_station})
        pr.finish()
        if enabled:
            pulse = PulseParams(magnitude, duration, start_time, start_station)
    root.finish()

    return DriverParams(tuple(conditions), nmp, deriv, pulse)
