"""Tests of the simulated driver (hgs_runtime.sim.driver), alone and with the plant."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from hgs_runtime.core.conventions import heading_error, lateral_error_from_offset
from hgs_runtime.configuration.simfiles import (
    ConditionParams,
    DriverConfigError,
    DriverParams,
    PulseParams,
    load_driver_params,
    load_plant_params,
)
from hgs_runtime.sim.driver import Driver
from hgs_runtime.sim.plant import Plant, steady_state_cornering
from hgs_runtime.values import ConfigError

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "driver.yaml"
DT = 1.0 / 120.0


@pytest.fixture(scope="module")
def params() -> DriverParams:
    return load_driver_params(CONFIG)


@pytest.fixture(scope="module")
def plant_params():
    return load_plant_params(ROOT / "config" / "plant.yaml")


def only(**kw) -> ConditionParams:
    base = dict(name="custom", a1=0.0, a2=0.0, a3=0.0, a4=0.0, processing_delay=0.1,
                near_lookahead=0.3, far_lookahead=1.0)
    base.update(kw)
    return ConditionParams(**base)


# -- configuration ------------------------------------------------------------------------------


def test_condition_table_4_3_values(params):
    n = params.condition("normal")
    assert (n.a1, n.a2, n.a3, n.a4, n.processing_delay) == (0.1, 0.05, 0.0, 3.7, 0.1)
    assert (n.near_lookahead, n.far_lookahead, n.hands_off) == (0.3, 1.0, False)
    lv = params.condition("low_visibility")
    assert (lv.a1, lv.a2, lv.a3, lv.a4, lv.processing_delay) == (0.1, 0.05, 0.3, 0.0, 0.1)
    assert (lv.near_lookahead, lv.far_lookahead) == (0.3, None)
    da = params.condition("declined_attention")
    assert (da.a1, da.a2, da.a3, da.a4, da.processing_delay) == (0.1, 0.05, 0.0, 3.7, 0.5)
    assert (da.near_lookahead, da.far_lookahead) == (0.3, 1.0)
    assert params.condition("hands_off").hands_off is True
    nm = params.neuromuscular
    assert (nm.k_d_manual, nm.k_d_assisted, nm.k_hf, nm.k_nms, nm.t_nms) == (3.8, 3.2, 0.5, 1.0, 0.1)
    assert params.pulse is None  # disabled in the shipped config
    assert params.derivative_filter == 0.0


def test_k_d_follows_assisted_flag(params):
    d = Driver(params, "normal")
    assert d.k_d == 3.8
    d.assisted = True
    assert d.k_d == 3.2
    assert Driver(params, "normal", assisted=True).k_d == 3.2


def test_unknown_condition(params):
    with pytest.raises(KeyError):
        Driver(params, "sleepy")


# -- visual part ---------------------------------------------------------------------------------


@pytest.mark.parametrize("t_p", [0.1, 0.2, 0.5])
def test_pade_delay_step_response(params, t_p):
    """phi' for a unit step of the delayed signal: jumps to -1, then 1 - 2 exp(-2 t / t_p)."""
    d = Driver(params, only(a1=1.0, processing_delay=t_p))
    samples = []
    for _ in range(round(3 * t_p / DT) + 1):
        d.step(DT, 1.0, 0.0, 0.0, 0.0)
        samples.append(d.target_wheel_angle)
    assert samples[0] == pytest.approx(-1.0, abs=1e-12)  # inverse initial jump, -1 x
    for k, val in enumerate(samples):
        assert val == pytest.approx(1.0 - 2.0 * math.exp(-2.0 * k * DT / t_p), abs=1e-9)
    # time constant t_p / 2: 63 % of the way from -1 to +1 after t_p / 2
    k = round(0.5 * t_p / DT)
    frac = (samples[k] + 1.0) / 2.0
    assert frac == pytest.approx(1.0 - math.exp(-k * DT / (0.5 * t_p)), abs=1e-9)
    assert 0.55 < frac < 0.70
    assert samples[-1] > 0.99  # approaches +1


def test_target_angle_combines_all_visual_terms(params):
    """After the delay has settled, phi' = a1 e_y + a2 int(e_y) + a3 de_y/dt + a4 e_theta."""
    d = Driver(params, only(a1=0.2, a2=0.05, a3=0.5, a4=3.0))
    slope = 0.1  # e_y ramp, m/s
    for k in range(240):
        e_y = 0.05 + slope * k * DT
        d.step(DT, e_y, 0.02, 0.0, 0.0)
    t = 239 * DT
    integral = d.lateral_error_integral  # includes the last step
    e_y = 0.05 + slope * t
    u = 0.2 * e_y + 0.05 * (integral - e_y * DT) + 0.5 * slope + 3.0 * 0.02
    # the Pade delay lags a ramp by t_p: compare with u evaluated t_p earlier
    du_dt = 0.2 * slope + 0.05 * e_y
    assert d.target_wheel_angle == pytest.approx(u - 0.1 * du_dt, abs=3e-4)


def test_derivative_is_zero_on_first_step_then_backward_difference(params):
    d = Driver(params, only(a3=1.0, processing_delay=0.02))
    d.step(DT, 0.5, 0.0, 0.0, 0.0)  # first sample: no derivative kick
    assert d.target_wheel_angle == 0.0
    for k in range(1, 120):
        d.step(DT, 0.5 + 0.2 * k * DT, 0.0, 0.0, 0.0)
    assert d.target_wheel_angle == pytest.approx(0.2, abs=1e-9)


def test_no_far_point_ignores_e_theta(params):
    a = Driver(params, "low_visibility")
    b = Driver(params, "low_visibility")
    for k in range(100):
        ta = a.step(DT, 0.1 * math.sin(k * 0.1), None, 0.01, 0.0)
        tb = b.step(DT, 0.1 * math.sin(k * 0.1), 0.3, 0.01, 0.0)
        assert ta == tb
    assert a.far_lookahead is None and a.near_lookahead == 0.3
    with pytest.raises(ValueError, match="e_theta"):
        Driver(params, "normal").step(DT, 0.1, None, 0.0, 0.0)


# -- neuromuscular part -----------------------------------------------------------------------------


@pytest.mark.parametrize("assisted", [False, True])
def test_neuromuscular_steady_state(params, assisted):
    d = Driver(params, "normal", assisted=assisted)
    e_theta, phi, t_h = 0.05, 0.1, 0.4
    for _ in range(round(5.0 / DT)):
        td = d.step(DT, 0.0, e_theta, phi, t_h)
    k_d = 3.2 if assisted else 3.8
    phi_target = 3.7 * e_theta
    assert d.target_wheel_angle == pytest.approx(phi_target, abs=1e-9)
    assert td == pytest.approx((k_d + 1.0) * phi_target - 1.0 * phi - 0.5 * t_h, abs=1e-9)


def test_neuromuscular_first_order_response(params):
    """Pure reflex/haptic path: T_d(t) = -(K_nms phi + K_hf T_h)(1 - exp(-t / t_nms))."""
    d = Driver(params, only())
    phi, t_h = 0.2, 1.0
    for k in range(1, 61):
        td = d.step(DT, 0.0, 0.0, phi, t_h)
        assert td == pytest.approx(-(1.0 * phi + 0.5 * t_h) * (1 - math.exp(-k * DT / 0.1)), abs=1e-12)


def test_hands_off_gives_zero(params):
    d = Driver(params, "hands_off", pulse=PulseParams(1.0, 2.0, start_time=0.0))
    assert d.hands_off
    for k in range(600):
        assert d.step(DT, 0.5, 0.2, 0.3, 2.0) == 0.0
    assert d.time == pytest.approx(600 * DT)


def test_reset_clears_states(params):
    d = Driver(params, "normal")
    for _ in range(100):
        d.step(DT, 0.3, 0.05, 0.1, 0.2)
    d.reset()
    assert (d.neuromuscular_torque, d.lateral_error_integral, d.target_wheel_angle, d.time) == (0, 0, 0, 0)
    fresh = Driver(params, "normal")
    assert d.step(DT, 0.3, 0.05, 0.1, 0.2) == fresh.step(DT, 0.3, 0.05, 0.1, 0.2)


# -- pulse ------------------------------------------------------------------------------------------


def test_pulse_timing_by_time(params):
    pulse = PulseParams(magnitude=1.0, duration=2.0, start_time=1.0)
    with_pulse = Driver(params, "normal", pulse=pulse)
    without = Driver(params, "normal", pulse=None)
    active = []
    for k in range(round(5.0 / DT)):
        a = with_pulse.step(DT, 0.01, 0.001, 0.0, 0.0)
        b = without.step(DT, 0.01, 0.001, 0.0, 0.0)
        assert with_pulse.neuromuscular_torque == b  # the pulse does not feed back internally
        assert a - b in (0.0, 1.0) or a - b == pytest.approx(1.0)
        if a - b > 0.5:
            active.append(k)
    assert active[0] == 120  # starts at t = 1.0 s (start of step 120)
    assert len(active) == 240  # exactly 2.0 s at 120 Hz
    assert active == list(range(120, 360))


def test_pulse_timing_by_station(params):
    v = 60 / 3.6
    d = Driver(params, "normal", pulse=PulseParams(magnitude=-1.0, duration=2.0, start_station=101.0))
    active = []
    for k in range(round(12.0 / DT)):
        d.step(DT, 0.0, 0.0, 0.0, 0.0, station=k * DT * v)
        if d.pulse_torque != 0.0:
            assert d.pulse_torque == -1.0
            active.append(k)
    first = math.ceil(101.0 / (v * DT))
    assert active == list(range(first, first + 240))
    with pytest.raises(ValueError, match="station"):
        Driver(params, "normal", pulse=PulseParams(start_station=1.0)).step(DT, 0, 0, 0, 0)


def test_pulse_from_config(tmp_path, params):
    data = yaml.safe_load(CONFIG.read_text())
    data["pulse"] = {"enabled": True, "magnitude_nm": 1.0, "duration_s": 2.0, "start_time_s": 30.0}
    path = tmp_path / "driver.yaml"
    path.write_text(yaml.safe_dump(data))
    loaded = load_driver_params(path)
    assert loaded.pulse == PulseParams(1.0, 2.0, start_time=30.0)
    assert Driver(loaded).pulse == loaded.pulse
    assert Driver(loaded, pulse=None).pulse is None


# -- bad config ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "mutate, key, expected",
    [
        (lambda d: d["conditions"]["normal"].__setitem__("a5", 1.0), "conditions.normal.a5", "unknown key"),
        (lambda d: d["conditions"]["normal"].__setitem__("a1", "0.1"), "conditions.normal.a1", "a number in [0, 10]"),
        (lambda d: d["conditions"]["normal"].__setitem__("processing_delay_s", 5.0),
         "conditions.normal.processing_delay_s", "[0.005, 2]"),
        (lambda d: d["conditions"]["low_visibility"].__setitem__("a4", 3.7), "conditions.low_visibility.a4",
         "0 when far_lookahead_s is null"),
        (lambda d: d["conditions"]["hands_off"].__setitem__("a1", 0.1), "conditions.hands_off.a1", "unknown key"),
        (lambda d: d["neuromuscular"].__setitem__("k_hf", 1.5), "neuromuscular.k_hf", "a number in [0, 1]"),
        (lambda d: d["neuromuscular"].pop("t_nms_s"), "neuromuscular.t_nms_s", "missing required key"),
        (lambda d: d["pulse"].__setitem__("start_time_s", 3.0), "pulse.start_station_m",
         "exactly one of start_time_s, start_station_m"),
        (lambda d: d["pulse"].__setitem__("enabled", "yes"), "pulse.enabled", "true or false"),
        (lambda d: d.__setitem__("derivative_filter_s", -1), "derivative_filter_s", "[0, 1]"),
    ],
)
def test_bad_config_errors(tmp_path, mutate, key, expected):
    data = yaml.safe_load(CONFIG.read_text())
    mutate(data)
    path = tmp_path / "driver.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(DriverConfigError) as info:
        load_driver_params(path)
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, ConfigError)
    assert (err.file, err.key) == (str(path), key)
    assert str(path) in str(err) and expected in str(err)


def test_numbers_with_an_exponent_are_numbers(tmp_path):
    """``1e-1`` is a number in the driver file (YAML 1.1 read it as the string '1e-1')."""
    path = tmp_path / "driver.yaml"
    path.write_text(CONFIG.read_text().replace("a1: 0.1 ", "a1: 1e-1", 1), encoding="utf-8")
    assert load_driver_params(path).condition("normal").a1 == 0.1


def test_a_condition_given_twice_is_refused(tmp_path):
    """Two conditions of one name are an error naming the second one's line (the second
    silently replaced the first)."""
    text = CONFIG.read_text().replace("  hands_off:                    # driver torque identically 0\n",
                                      "  normal:\n    hands_off: true\n  hands_off:\n", 1)
    path = tmp_path / "driver.yaml"
    path.write_text(text, encoding="utf-8")
    line = 1 + text.splitlines().index("  normal:")
    with pytest.raises(DriverConfigError) as info:
        load_driver_params(path)
    assert (info.value.key, info.value.line) == ("conditions.normal", line)
    assert "duplicate key 'normal'" in str(info.value)


def test_missing_key_wording(tmp_path):
    data = yaml.safe_load(CONFIG.read_text())
    del data["neuromuscular"]["k_hf"]
    path = tmp_path / "driver.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(DriverConfigError) as info:
        load_driver_params(path)
    assert str(info.value) == f"{path}: neuromuscular.k_hf: missing required key (expected a number in [0, 1])"


# -- closed loop with the plant -------------------------------------------------------------------


def straight_lane_errors(state, t_n):
    """Straight centreline y = 0 along +x: near point by straight-line prediction along the
    movement direction; the far-point tangent heading is 0 everywhere."""
    theta = state.yaw + state.beta
    e_y = lateral_error_from_offset(state.y + t_n * state.speed * math.sin(theta))
    e_theta = heading_error(0.0, theta)
    return e_y, e_theta


def simulate_straight(plant_params, driver, seconds=60.0, guidance=None, y0=0.5):
    plant = Plant(plant_params)
    plant.reset(y=y0)
    ys, phis, tds = [], [], []
    for _ in range(round(seconds / DT)):
        s = plant.state
        e_y, e_theta = straight_lane_errors(s, driver.near_lookahead)
        m = plant.sensors()
        td = driver.step(DT, e_y, e_theta, m.wheel_angle, m.motor_torque)
        cmd = guidance(s) if guidance else 0.0
        plant.step(DT, td, cmd, guidance is not None)
        ys.append(plant.state.y)
        phis.append(plant.state.phi)
        tds.append(td)
    return plant, ys, phis, tds


@pytest.mark.parametrize("condition", ["normal", "low_visibility", "declined_attention"])
def test_closed_loop_straight_converges(params, plant_params, condition):
    driver = Driver(params, condition, pulse=None)
    plant, ys, phis, tds = simulate_straight(plant_params, driver)
    n10 = round(10.0 / DT)
    assert max(abs(y) for y in ys) < 1.0  # never leaves the lane (half width 1.8 m)
    assert ys[n10] < 0.5 * 0.5  # moving towards the centreline
    assert max(abs(y) for y in ys[-n10:]) < 0.02  # settled within 2 cm over the last 10 s
    assert max(abs(p) for p in phis[-n10:]) < 0.01  # wheel back at centre
    assert max(abs(t) for t in tds[-n10:]) < 0.01
    assert abs(plant.state.yaw) < 1e-3


def test_closed_loop_hands_off_keeps_its_line(params, plant_params):
    driver = Driver(params, "hands_off")
    plant, ys, phis, tds = simulate_straight(plant_params, driver)
    assert set(tds) == {0.0}
    assert max(abs(y - 0.5) for y in ys) < 1e-12  # nobody steers: straight line, offset kept
    assert plant.state.yaw == 0.0


def test_closed_loop_with_guidance_converges_faster(params, plant_params):
    def guidance(s):  # eq. 2.3 with HG-normal gains, proportional terms only
        e_y, e_theta = straight_lane_errors(s, 0.3)
        return max(-5.0, min(5.0, 0.25 * (1.9 * e_y + 38.0 * e_theta)))

    _, ys_manual, _, _ = simulate_straight(plant_params, Driver(params, "normal"), seconds=20.0)
    _, ys_assist, _, _ = simulate_straight(
        plant_params, Driver(params, "normal", assisted=True), seconds=20.0, guidance=guidance)
    span = slice(round(5.0 / DT), None)
    assert max(abs(y) for y in ys_assist[span]) < 0.8 * max(abs(y) for y in ys_manual[span])
    last = slice(-round(5.0 / DT), None)
    assert max(abs(y) for y in ys_assist[last]) < 0.5 * max(abs(y) for y in ys_manual[last])
    assert max(abs(y) for y in ys_assist[last]) < 0.02


def test_closed_loop_pulse_response_trends(params, plant_params):
    """Sec. 4.4.1: declined attention gives a larger lateral error after the torque pulse."""
    peaks = {}
    for cond in ("normal", "declined_attention"):
        d = Driver(params, cond, pulse=PulseParams(1.0, 2.0, start_time=2.0))
        _, ys, _, _ = simulate_straight(plant_params, d, seconds=40.0, y0=0.0)
        peaks[cond] = max(abs(y) for y in ys)
        assert max(abs(y) for y in ys[-round(5.0 / DT):]) < 0.1  # recovered, stable
    assert 0.2 < peaks["normal"] < 1.8  # the pulse pushes the car, which stays in the lane
    assert peaks["declined_attention"] > peaks["normal"]


def test_closed_loop_left_curve(params, plant_params):
    """Normal driver on a 200 m left circle from a straight start: steers left to the
    closed-form steady-state angle and stays near the centreline."""
    radius = 200.0
    centre_y = radius

    def circle_errors(s, t_n, t_f):
        th = s.yaw + s.beta
        v = s.speed
        nx, ny = s.x + t_n * v * math.cos(th), s.y + t_n * v * math.sin(th)
        e_y = lateral_error_from_offset(radius - math.hypot(nx, ny - centre_y))
        fx, fy = s.x + t_f * v * math.cos(th), s.y + t_f * v * math.sin(th)
        tangent = math.atan2(fy - centre_y, fx) + 0.5 * math.pi
        return e_y, heading_error(tangent, th)

    plant = Plant(plant_params)
    driver = Driver(params, "normal")
    offsets = []
    for _ in range(round(30.0 / DT)):
        s = plant.state
        e_y, e_theta = circle_errors(s, driver.near_lookahead, driver.far_lookahead)
        td = driver.step(DT, e_y, e_theta, plant.sensors().wheel_angle, 0.0)
        plant.step(DT, td, 0.0, False)
        offsets.append(radius - math.hypot(plant.state.x, plant.state.y - centre_y))
    ss = steady_state_cornering(plant_params, radius, plant.speed)
    assert plant.state.phi == pytest.approx(ss.wheel_angle, rel=0.05)
    assert plant.state.yaw_rate == pytest.approx(ss.yaw_rate, rel=0.05)
    # holding a left curve takes a positive driver torque that balances T_a
    assert plant.driver_torque == pytest.approx(-ss.aligning_torque, rel=0.1)
    assert max(abs(o) for o in offsets) < 1.0
    assert max(abs(o) for o in offsets[-round(10.0 / DT):]) < 0.3
