"""Tests of the simulated plant (hgs_runtime.sim.plant)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from hgs_runtime.configuration.settings import ConfigError
from hgs_runtime.core.conventions import DEG, KMH
from hgs_runtime.configuration.simfiles import MIN_SPEED, PlantConfigError, PlantParams, load_plant_params
from hgs_runtime.sim.plant import NOMINAL_DT, Plant, quantize, steady_state_cornering

CONFIG = Path(__file__).resolve().parents[1] / "config" / "plant.yaml"
DT = NOMINAL_DT


@pytest.fixture(scope="module")
def params() -> PlantParams:
    return load_plant_params(CONFIG)


def run(plant: Plant, seconds: float, driver_torque=0.0, command=0.0, enabled=False) -> None:
    for k in range(round(seconds / DT)):
        t = k * DT
        td = driver_torque(t) if callable(driver_torque) else driver_torque
        cmd = command(t) if callable(command) else command
        plant.step(DT, td, cmd, enabled)


# -- parameters ---------------------------------------------------------------------------


def test_config_loads_table_4_4_in_si(params):
    assert params.mass == 1100.0
    assert params.yaw_inertia == 2940.0
    assert params.cg_to_front_axle == 1.0
    assert params.cg_to_rear_axle == 1.635
    assert params.front_cornering_stiffness == 53300.0
    assert params.rear_cornering_stiffness == 117000.0
    assert params.column_inertia == 0.11
    assert params.column_damping == 0.57
    assert params.k_t == pytest.approx(1.0 / 17.0)
    assert params.total_trail == 0.026
    assert params.kingpin_stiffness == 48510.0
    assert params.speed == pytest.approx(60.0 * KMH)
    assert params.speed == pytest.approx(16.6667, abs=1e-4)
    assert params.motor_time_constant == pytest.approx(0.010)
    assert params.motor_torque_limit == 6.0
    assert params.driver_torque_resolution == 0.005
    assert params.wheel_angle_resolution == pytest.approx(0.1 * math.pi / 180.0)
    assert params.rk4_substeps == 2


def test_k_aln_value(params):
    # eq. 2.9 by hand: 2*E_t*K_f = 2771.6 N m/rad at the kingpin
    ekf2 = 2 * 0.026 * 53300
    expected = ekf2 / 17 / (1 + ekf2 / 48510)
    assert params.k_aln == pytest.approx(expected, rel=1e-12)
    assert params.k_aln == pytest.approx(154.22, abs=0.01)  # the digest's "~154 N m/rad"


# -- steady-state cornering -----------------------------------------------------------------


def test_steady_state_closed_form_matches_textbook_formulas(params):
    p = params
    v, radius = p.speed, 200.0
    ss = steady_state_cornering(p, radius, v)
    wheelbase = p.wheelbase
    kf, kr, m = p.front_cornering_stiffness, p.rear_cornering_stiffness, p.mass
    lf, lr = p.cg_to_front_axle, p.cg_to_rear_axle
    stability_factor = -m * (lf * kf - lr * kr) / (2 * wheelbase**2 * kf * kr)
    assert ss.yaw_rate == pytest.approx(v / radius)
    assert ss.front_wheel_angle == pytest.approx(wheelbase / radius * (1 + stability_factor * v * v), rel=1e-12)
    assert ss.beta == pytest.approx(lr / radius * (1 - m * lf * v * v / (2 * lr * kr * wheelbase)), rel=1e-12)
    assert ss.wheel_angle == pytest.approx(ss.front_wheel_angle * 17.0)
    # front axle force balance: 2 K_f * slip = m v^2/R * l_r / L, and T_a = -K_aln * slip
    slip = m * v * v / radius * lr / wheelbase / (2 * kf)
    assert ss.aligning_torque == pytest.approx(-p.k_aln * slip, rel=1e-12)
    # unpacks as (phi, delta, T_a, beta, r)
    phi, delta, t_a, beta, r = ss
    assert (phi, delta, t_a, beta, r) == tuple(ss)


@pytest.mark.parametrize("radius", [200.0, -200.0])
def test_steady_state_signs(params, radius):
    ss = steady_state_cornering(params, radius, params.speed)
    side = math.copysign(1.0, radius)
    # a left curve (R > 0) needs a positive wheel angle; the aligning torque restores
    assert side * ss.wheel_angle > 0
    assert side * ss.front_wheel_angle > 0
    assert side * ss.yaw_rate > 0
    assert side * ss.aligning_torque < 0
    # 60 km/h, R = 200 m: understeering car, about 19 deg at the wheel, ~1.37 N m to hold
    assert abs(ss.wheel_angle) == pytest.approx(19.08 * DEG, rel=0.01)
    assert abs(ss.aligning_torque) == pytest.approx(1.371, rel=0.01)


def test_steady_state_straight_and_bad_inputs(params):
    ss = steady_state_cornering(params, math.inf, params.speed)
    assert tuple(ss) == (0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        steady_state_cornering(params, 0.0, params.speed)
    with pytest.raises(ValueError):
        steady_state_cornering(params, 100.0, 0.0)


@pytest.mark.parametrize(
    "radius, speed_kmh, via_motor",
    [(200.0, 60.0, False), (-200.0, 60.0, False), (300.0, 60.0, True), (100.0, 40.0, False)],
)
def test_dynamic_plant_settles_on_the_closed_form_circle(params, radius, speed_kmh, via_motor):
    """Hold the closed-form steady-state wheel torque from a straight start; the plant
    must settle on the predicted circle (yaw rate, wheel angle, aligning torque within 2 %)."""
    v = speed_kmh * KMH
    ss = steady_state_cornering(params, radius, v)
    plant = Plant(params)
    plant.reset(speed=v)
    hold = -ss.aligning_torque  # driver + motor must cancel T_a
    if via_motor:
        run(plant, 8.0, driver_torque=0.0, command=hold, enabled=True)
    else:
        run(plant, 8.0, driver_torque=hold)
    s = plant.state
    assert s.yaw_rate == pytest.approx(ss.yaw_rate, rel=0.02)
    assert s.phi == pytest.approx(ss.wheel_angle, rel=0.02)
    assert plant.aligning_torque == pytest.approx(ss.aligning_torque, rel=0.02)
    assert s.beta == pytest.approx(ss.beta, rel=0.02)
    assert plant.front_wheel_angle == pytest.approx(ss.front_wheel_angle, rel=0.02)
    # and the path really is the circle: radius of curvature v / r
    assert s.speed / s.yaw_rate == pytest.approx(radius, rel=0.02)


def test_stiff_pid_hold_gives_the_same_steady_state(params):
    """Holding phi at the closed-form angle with a stiff PID 'driver' (sampled at 120 Hz)
    instead of the exact torque gives the same circle."""
    ss = steady_state_cornering(params, 200.0, params.speed)
    plant = Plant(params)
    kp, ki, kd = 8.0, 20.0, 0.4
    integral = 0.0
    for _ in range(round(10.0 / DT)):
        s = plant.state
        err = ss.wheel_angle - s.phi
        integral += err * DT
        plant.step(DT, kp * err + ki * integral - kd * s.phi_dot, 0.0, False)
    s = plant.state
    assert s.phi == pytest.approx(ss.wheel_angle, rel=0.02)
    assert s.yaw_rate == pytest.approx(ss.yaw_rate, rel=0.02)
    assert plant.aligning_torque == pytest.approx(ss.aligning_torque, rel=0.02)
    # the controller settled on -T_a: driver torque balances the aligning torque
    assert plant.driver_torque == pytest.approx(-ss.aligning_torque, rel=0.02)


def test_aligning_torque_restores_positive_steer(params):
    plant = Plant(params)
    run(plant, 0.5, driver_torque=0.5)
    s = plant.state
    assert s.phi > 0
    assert plant.aligning_torque < 0  # low slip: restoring, opposes the positive delta
    # released wheel returns towards centre
    run(plant, 5.0, driver_torque=0.0)
    assert abs(plant.state.phi) < 0.01 * s.phi


# -- basic motion -------------------------------------------------------------------------------


def test_straight_run_with_zero_inputs_stays_straight(params):
    plant = Plant(params)
    plant.reset(x=10.0, y=-2.0, yaw=0.0)
    run(plant, 30.0)
    s = plant.state
    assert s.x == pytest.approx(10.0 + params.speed * 30.0, rel=1e-9)
    assert (s.y, s.yaw, s.beta, s.yaw_rate, s.phi, s.phi_dot, s.motor_torque) == (-2.0, 0, 0, 0, 0, 0, 0)


def test_straight_run_along_initial_heading(params):
    plant = Plant(params)
    yaw0 = 0.3
    plant.reset(yaw=yaw0, speed=20.0)
    run(plant, 5.0)
    s = plant.state
    assert s.x == pytest.approx(100.0 * math.cos(yaw0), rel=1e-9)
    assert s.y == pytest.approx(100.0 * math.sin(yaw0), rel=1e-9)
    assert s.yaw == yaw0 and s.speed == 20.0


def test_positive_torque_steers_left(params):
    plant = Plant(params)
    run(plant, 2.0, driver_torque=0.3)
    s = plant.state
    assert s.phi > 0
    assert s.yaw_rate > 0
    assert s.yaw > 0
    assert s.y > 0
    plant.reset()
    run(plant, 2.0, driver_torque=0.0, command=-0.3, enabled=True)
    s = plant.state
    assert s.phi < 0 and s.yaw_rate < 0 and s.y < 0


# -- motor -------------------------------------------------------------------------------------


def test_motor_first_order_lag(params):
    plant = Plant(params)
    tau = params.motor_time_constant
    for k in range(1, 13):
        plant.step(DT, 0.0, 2.0, True)
        assert plant.state.motor_torque == pytest.approx(2.0 * (1.0 - math.exp(-k * DT / tau)), rel=1e-12)
    run(plant, 0.2, command=2.0, enabled=True)
    assert plant.state.motor_torque == pytest.approx(2.0, abs=1e-9)


def test_motor_clamp(params):
    plant = Plant(params)
    seen = []
    for _ in range(60):
        plant.step(DT, 0.0, 50.0, True)
        seen.append(plant.state.motor_torque)
    assert max(seen) <= params.motor_torque_limit
    assert seen[-1] == pytest.approx(params.motor_torque_limit, abs=1e-9)
    for _ in range(120):
        plant.step(DT, 0.0, -50.0, True)
        assert plant.state.motor_torque >= -params.motor_torque_limit
    assert plant.state.motor_torque == pytest.approx(-params.motor_torque_limit, abs=1e-9)


def test_motor_disable_cuts_torque_and_reenable_ramps_from_zero(params):
    plant = Plant(params)
    run(plant, 0.2, command=3.0, enabled=True)
    assert plant.state.motor_torque == pytest.approx(3.0, abs=1e-6)
    plant.step(DT, 0.0, 3.0, False)
    assert plant.state.motor_torque == 0.0
    plant.step(DT, 0.0, 3.0, True)
    assert plant.state.motor_torque == pytest.approx(3.0 * (1 - math.exp(-DT / params.motor_time_constant)))
    plant.step(DT, 0.0, math.nan, True)  # refused command: treated as disabled
    assert plant.state.motor_torque == 0.0


def test_disabled_motor_has_no_effect(params):
    a, b = Plant(params), Plant(params)
    run(a, 3.0, driver_torque=lambda t: 0.4 * math.sin(3 * t), command=4.0, enabled=False)
    run(b, 3.0, driver_torque=lambda t: 0.4 * math.sin(3 * t), command=0.0, enabled=False)
    assert a.state == b.state


def test_ideal_motor_when_time_constant_zero(params):
    plant = Plant(dataclasses.replace(params, motor_time_constant=0.0))
    plant.step(DT, 0.0, 1.5, True)
    assert plant.state.motor_torque == 1.5


# -- sensors -----------------------------------------------------------------------------------


def test_quantize_rounds_to_nearest_step():
    assert quantize(0.0074, 0.005) == pytest.approx(0.005)
    assert quantize(0.0076, 0.005) == pytest.approx(0.010)
    assert quantize(-0.0076, 0.005) == pytest.approx(-0.010)
    assert quantize(0.0024, 0.005) == 0.0
    assert quantize(-0.0024, 0.005) == 0.0
    assert quantize(1.23456, 0.0) == 1.23456


def test_sensor_quantisation_steps(params):
    plant = Plant(params)
    # 0.0037 N m -> 0.005 ; 0.0087 N m -> 0.010
    plant.step(DT, 0.0037, 0.0, False)
    assert plant.sensors().driver_torque == pytest.approx(0.005, abs=1e-12)
    plant.step(DT, 0.0087, 0.0, False)
    assert plant.sensors().driver_torque == pytest.approx(0.010, abs=1e-12)
    plant.step(DT, -0.0087, 0.0, False)
    assert plant.sensors().driver_torque == pytest.approx(-0.010, abs=1e-12)

    step_rad = 0.1 * DEG
    run(plant, 4.0, driver_torque=0.3)
    s = plant.state
    m = plant.sensors()
    assert m.driver_torque == pytest.approx(0.3, abs=1e-12)
    assert abs(m.wheel_angle - s.phi) <= 0.5 * step_rad + 1e-15
    assert m.wheel_angle / step_rad == pytest.approx(round(m.wheel_angle / step_rad), abs=1e-9)
    assert m.wheel_angle == pytest.approx(round(s.phi / step_rad) * step_rad, abs=1e-12)
    # sweep: every reading is a multiple of 0.1 deg and within half a step of the truth
    for k in range(240):
        plant.step(DT, 0.5 * math.sin(k * 0.05), 0.0, False)
        m = plant.sensors()
        phi = plant.state.phi
        assert abs(m.wheel_angle - phi) <= 0.5 * step_rad + 1e-15
        assert abs(m.wheel_angle / step_rad - round(m.wheel_angle / step_rad)) < 1e-9
        assert abs(m.driver_torque / 0.005 - round(m.driver_torque / 0.005)) < 1e-9
        rate_step = params.wheel_rate_resolution
        assert abs(m.wheel_rate - plant.state.phi_dot) <= 0.5 * rate_step + 1e-12


def test_sensors_report_applied_motor_torque(params):
    plant = Plant(params)
    run(plant, 0.3, command=2.02, enabled=True)
    assert plant.sensors().motor_torque == pytest.approx(2.0, abs=1e-12)  # 0.05 N m steps
    unq = Plant(dataclasses.replace(params, motor_torque_resolution=0.0))
    run(unq, 0.3, command=2.02, enabled=True)
    assert unq.sensors().motor_torque == pytest.approx(2.02, abs=1e-9)


# -- integration accuracy --------------------------------------------------------------------------


def _excited_run(params: PlantParams, substeps: int, speed: float, seconds: float = 20.0):
    plant = Plant(dataclasses.replace(params, rk4_substeps=substeps))
    plant.reset(speed=speed)
    out = []
    for k in range(round(seconds / DT)):
        t = k * DT
        td = 0.5 * math.sin(2 * math.pi * (0.5 + 0.0625 * t) * t)  # 0.5 -> 3 Hz chirp
        cmd = 1.0 if (k // 120) % 2 else -1.0  # motor steps every second
        plant.step(DT, td, cmd, (k // 600) % 2 == 0)
        out.append(plant.state)
    return out


def _max_err(a, b, attr):
    return max(abs(getattr(p, attr) - getattr(q, attr)) for p, q in zip(a, b))


@pytest.mark.parametrize("speed_kmh", [60.0, 20.0])
def test_substep_convergence(params, speed_kmh):
    """RK4 at the configured sub-step vs 10x finer: tolerance 1e-6 rad (phi), 1e-5 m (y),
    1e-7 rad/s (yaw rate) over 20 s; measured ~1.6e-7 rad, 2.3e-6 m, 3.6e-8 rad/s."""
    v = speed_kmh * KMH
    n = params.rk4_substeps
    ours = _excited_run(params, n, v)
    fine = _excited_run(params, 10 * n, v)
    assert max(abs(s.phi) for s in fine) > 0.1  # the run is not trivial
    assert _max_err(ours, fine, "phi") < 1e-6
    assert _max_err(ours, fine, "y") < 1e-5
    assert _max_err(ours, fine, "yaw_rate") < 1e-7
    assert _max_err(ours, fine, "beta") < 1e-7
    # fourth order: halving the sub-step cuts the error by ~16
    coarse = _excited_run(params, max(1, n // 2), v) if n > 1 else None
    if coarse is not None:
        assert _max_err(coarse, fine, "phi") > 8 * _max_err(ours, fine, "phi")


def test_longer_dt_uses_the_same_substep_length(params):
    a, b = Plant(params), Plant(params)
    for k in range(60):
        td = 0.3 * math.sin(0.1 * k)
        a.step(2 * DT, td, 1.0, True)
        b.step(DT, td, 1.0, True)
        b.step(DT, td, 1.0, True)
    for f in ("x", "y", "yaw", "beta", "yaw_rate", "phi", "phi_dot", "motor_torque"):
        assert getattr(a.state, f) == pytest.approx(getattr(b.state, f), rel=1e-9, abs=1e-12)


def test_step_and_speed_validation(params):
    plant = Plant(params)
    with pytest.raises(ValueError):
        plant.step(0.0, 0.0, 0.0, False)
    with pytest.raises(ValueError):
        plant.step(-DT, 0.0, 0.0, False)
    with pytest.raises(ValueError):
        plant.step(DT, math.nan, 0.0, False)
    with pytest.raises(ValueError):
        plant.reset(speed=0.0)
    with pytest.raises(ValueError):
        plant.set_speed(0.5 * MIN_SPEED)
    plant.reset(speed=10.0)
    plant.set_speed(12.0)
    assert plant.state.speed == 12.0


# -- bad config ----------------------------------------------------------------------------------


def _write(tmp_path: Path, data) -> Path:
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def _base() -> dict:
    return yaml.safe_load(CONFIG.read_text())


@pytest.mark.parametrize(
    "mutate, key, expected",
    [
        (lambda d: d["vehicle"].__setitem__("mas_kg", 1100), "vehicle.mas_kg", "unknown key"),
        (lambda d: d.__setitem__("extra", {}), "extra", "unknown key"),
        (lambda d: d["vehicle"].__setitem__("mass_kg", "1100"), "vehicle.mass_kg", "a number in (0, 100000]"),
        (lambda d: d["vehicle"].__setitem__("mass_kg", True), "vehicle.mass_kg", "a number"),
        (lambda d: d["vehicle"].__setitem__("mass_kg", -5), "vehicle.mass_kg", "(0, 100000]"),
        (lambda d: d["vehicle"].__setitem__("speed_kmh", 0), "vehicle.speed_kmh", "a number in [3.6, 300]"),
        (lambda d: d["motor"].__setitem__("torque_limit_nm", float("nan")), "motor.torque_limit_nm", "a number"),
        (lambda d: d["steering"].pop("steering_ratio"), "steering.steering_ratio", "missing required key"),
        (lambda d: d.pop("sensors"), "sensors", "missing required section"),
        (lambda d: d["integration"].__setitem__("rk4_substeps", 2.5), "integration.rk4_substeps", "an integer in [1, 100]"),
        (lambda d: d["integration"].__setitem__("rk4_substeps", 0), "integration.rk4_substeps", "an integer in [1, 100]"),
        (lambda d: d.__setitem__("vehicle", [1, 2]), "vehicle", "a mapping"),
    ],
)
def test_bad_config_errors_name_file_key_and_expectation(tmp_path, mutate, key, expected):
    data = _base()
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(PlantConfigError) as info:
        load_plant_params(path)
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, ConfigError)
    assert err.file == str(path)
    assert err.key == key
    msg = str(err)
    assert str(path) in msg and f": {key}:" in msg and expected in msg


def test_bad_yaml_and_non_mapping_documents(tmp_path):
    with pytest.raises(PlantConfigError, match="invalid YAML"):
        load_plant_params(_write(tmp_path, "vehicle: [unclosed\n"))
    with pytest.raises(PlantConfigError, match="<document>"):
        load_plant_params(_write(tmp_path, "- just\n- a list\n"))


def test_numbers_with_an_exponent_are_numbers(tmp_path):
    """``1.1e3`` and ``5.33e4`` are numbers in the plant file (YAML 1.1 read them as strings:
    "expected a number in (0, 100000], got '1.1e3'")."""
    text = CONFIG.read_text().replace("mass_kg: 1100 ", "mass_kg: 1.1e3").replace(
        "front_cornering_stiffness_n_per_rad: 53300", "front_cornering_stiffness_n_per_rad: 5.33e4")
    loaded = load_plant_params(_write(tmp_path, text))
    assert loaded.mass == 1100.0 and loaded.front_cornering_stiffness == 53300.0


def test_duplicate_key_is_refused_with_its_line(tmp_path):
    """A key twice is an error naming the line and the key path (it was the last value)."""
    text = CONFIG.read_text().replace("  mass_kg: 1100", "  mass_kg: 1100\n  mass_kg: 1200", 1)
    path = _write(tmp_path, text)
    line = 1 + next(i for i, t in enumerate(text.splitlines()) if t.startswith("  mass_kg: 1200"))
    with pytest.raises(PlantConfigError) as info:
        load_plant_params(path)
    assert str(info.value) == (f"{path}: line {line}: vehicle.mass_kg: expected each key once, got duplicate "
                               f"key 'mass_kg' (first on line {line - 1})")


def test_nan_is_refused_as_not_finite(tmp_path):
    data = _base()
    data["motor"]["torque_limit_nm"] = float("nan")
    path = _write(tmp_path, data)
    with pytest.raises(PlantConfigError) as info:
        load_plant_params(path)
    assert str(info.value) == (f"{path}: motor.torque_limit_nm: expected a finite number in (0, 100], "
                               "got nan (not a number)")


def test_unknown_key_lists_the_known_ones(tmp_path):
    data = _base()
    data["motor"]["lag_ms"] = 3
    path = _write(tmp_path, data)
    with pytest.raises(PlantConfigError) as info:
        load_plant_params(path)
    assert str(info.value) == (f"{path}: motor.lag_ms: expected a known key (one of: time_constant_ms, "
                               "torque_limit_nm), got an unknown key")


def test_missing_plant_file_is_a_config_error(tmp_path):
    """A missing file is a PlantConfigError naming it (it was a bare FileNotFoundError)."""
    with pytest.raises(PlantConfigError) as info:
        load_plant_params(tmp_path / "nope.yaml")
    assert str(info.value) == f"{tmp_path / 'nope.yaml'}: <document>: expected an existing file, got file not found"
