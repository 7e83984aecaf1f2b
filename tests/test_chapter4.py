"""The chapter-4 numerical study (thesis sec. 4.3, 4.4) reproduced in the lock-step simulator.

Runs: driver condition ``normal`` / ``low_visibility`` / ``declined_attention`` (Table 4.3)
x preset ``manual`` / ``hg-normal`` (Table 4.5) on ``config/courses/chapter4.yaml``
(1000 m straight, 500 m left curve of radius 200 m, 300 m straight; 60 km/h), each with the
1 N·m, 2 s torque pulse at ``sim.pulse_start_s`` on the first straight and without it.
The thesis gives no numbers for these runs (figures only), so each published trend is
turned into a stated, measurable criterion:

Windows (from the course sections and the per-cycle records):

* **along the curve** (S3): stations ``[curve start + 50 m, curve end - 50 m)`` -- the data
  within 50 m of a straight/curve junction are dropped, as in the thesis metrics;
* **after the pulse**: ``[pulse start, pulse start + 20 s)``; it must end on the first
  straight, at least 100 m before the curve (checked);
* **entering** the curve: the first 150 m of the curve; **leaving**: the first 150 m after it.

Lateral error is the true distance of the vehicle centre from the centreline
(``SimResult.true_offsets``); the wheel angle is the sensed one (``CycleRecord``).

Criteria:

* worse (degraded vs normal vision): RMS along the curve at least 20 % larger; for declined
  attention also max |offset| after the pulse at least 20 % larger;
* guidance clearly reduces the error (low visibility, declined attention): RMS along the
  curve at least 20 % lower with ``hg-normal`` than ``manual``;
* little change along the curve with normal vision: the RMS difference is below 0.1 m
  (under 3 % of the 3.6 m lane) and the manual RMS is already below 0.2 m. (The relative
  change is not small -- the manual error itself is small; see ``docs/chapter4.md``);
* smaller error after the pulse with guidance: max |offset| in the window at least 10 %
  lower, in every condition;
* peak of wheel angle entering / leaving the curve (low visibility; the thesis says the
  same of declined attention): the sensed wheel angle overshoots the closed-form
  steady-state cornering angle by at least 3 deg on entering, and counter-steers by at
  least 3 deg on leaving, each at least twice as much as with normal vision; guidance
  lowers both by at least 20 % ("smoother steering");
* stable: ``summarize(...)["stable"]`` and the guidance torque within the 5 N·m clamp.

The closed-form steady-state check at the end goes through the whole closed loop (control
step, frames, plant node): the ``automated`` preset with the ``hands_off`` driver on a
constant-radius arc written to ``tmp_path``.

``python tests/test_chapter4.py`` prints the measured numbers as tables.
"""

from __future__ import annotations

import functools
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hgs_runtime.configuration.startup import start_up
from hgs_runtime.configuration.settings import load_config
from hgs_runtime.core.conventions import KMH
from hgs_runtime.configuration.params import build_params
from hgs_runtime.sim.lockstep import simulate, summarize
from hgs_runtime.sim.node import build_node
from hgs_runtime.sim.plant import steady_state_cornering

CONDITIONS = ("normal", "low_visibility", "declined_attention")
PRESETS = ("manual", "hg-normal")
JUNCTION_MARGIN_M = 50.0  # data within 50 m of a straight/curve junction are dropped
AFTER_PULSE_S = 20.0
ENTRY_LEAVE_M = 150.0
MAX_GUIDANCE_NM = 5.0


# ---------------------------------------------------------------------------------------
# Running and measuring


@dataclass(frozen=True)
class Run:
    condition: str
    preset: str
    pulse: bool
    t: np.ndarray  # s
    station: np.ndarray  # m (the runtime's, from the vehicle frames)
    offset: np.ndarray  # m, true lateral offset of the vehicle centre, + left
    phi: np.ndarray  # rad, sensed steering-wheel angle
    guidance: np.ndarray  # N m, commanded guidance torque
    summary: dict
    curve: tuple  # (start_s, end_s, curvature) of the course's curve
    lane_half_width: float
    pulse_start_s: float
    phi_steady: float  # rad, closed-form steady-state wheel angle on the curve (signed)


@functools.lru_cache(maxsize=None)
def chapter4_run(condition: str, preset: str, pulse: bool) -> Run:
    cfg = load_config(None, preset, ["course=chapter4"])
    params = build_params(cfg)
    node = build_node(start_up(cfg, simulated=True, params=params), condition=condition, pulse=pulse)
    res = simulate(params, node)
    recs = res.records
    curves = [s for s in params.course.sections() if s.kind == "curve"]
    assert len(curves) == 1, "chapter4 has exactly one curve"
    c = curves[0]
    ss = steady_state_cornering(node.plant.params, 1.0 / c.curvature, node.plant.state.speed)
    return Run(
        condition, preset, pulse,
        t=np.array([r.t_s for r in recs]),
        station=np.array([r.station_m for r in recs]),
        offset=np.array(res.true_offsets),
        phi=np.array([r.wheel_angle_rad for r in recs]),
        guidance=np.array([r.guidance_torque_nm for r in recs]),
        summary=summarize(params, res),
        curve=(c.start_s, c.end_s, c.curvature),
        lane_half_width=params.course.lane_width / 2.0,
        pulse_start_s=cfg.sim.pulse_start_s,
        phi_steady=ss.wheel_angle,
    )


def along_curve(run: Run) -> np.ndarray:
    start, end, _ = run.curve
    m = (run.station >= start + JUNCTION_MARGIN_M) & (run.station < end - JUNCTION_MARGIN_M)
    assert m.sum() > 1000
    return run.offset[m]


def after_pulse(run: Run) -> np.ndarray:
    t0 = run.pulse_start_s
    m = (run.t >= t0) & (run.t < t0 + AFTER_PULSE_S)
    assert m.sum() > 1000
    # the whole window lies on the first straight, well before the curve
    assert run.station[m].max() < run.curve[0] - 2 * JUNCTION_MARGIN_M
    return run.offset[m]


def metrics(run: Run) -> dict:
    start, end, k = run.curve
    sgn = math.copysign(1.0, k)
    deg = np.degrees(sgn * run.phi)  # wheel angle, positive towards the curve
    entry = (run.station >= start) & (run.station < start + ENTRY_LEAVE_M)
    leave = (run.station >= end) & (run.station < end + ENTRY_LEAVE_M)
    cur = along_curve(run)
    post = after_pulse(run) if run.pulse else None
    return {
        "curve_rms_m": float(np.sqrt(np.mean(cur**2))),
        "curve_max_m": float(np.max(np.abs(cur))),
        "after_pulse_max_m": float(np.max(np.abs(post))) if post is not None else math.nan,
        "entry_overshoot_deg": float(deg[entry].max() - math.degrees(sgn * run.phi_steady)),
        "leave_countersteer_deg": float(-deg[leave].min()),
        "peak_wheel_angle_deg": run.summary["peak_wheel_angle_deg"],
        "peak_guidance_nm": float(np.max(np.abs(run.guidance))),
        "stable": run.summary["stable"],
    }


@functools.lru_cache(maxsize=None)
def measured(condition: str, preset: str, pulse: bool) -> dict:
    return metrics(chapter4_run(condition, preset, pulse))


# The pulse runs are the default set (they show both the pulse response and the curve, as
# the thesis figures do); the six runs without the pulse repeat the curve trends (slow).
RUN_SETS = [True, pytest.param(False, marks=pytest.mark.slow, id="no-pulse")]


def _ids(v):
    return "pulse" if v is True else None


@pytest.fixture(scope="module", params=RUN_SETS, ids=_ids)
def pulse(request) -> bool:
    return request.param


# ---------------------------------------------------------------------------------------
# Sanity of the set-up


def test_pulse_is_applied_on_the_straight_at_sim_pulse_start():
    run = chapter4_run("normal", "manual", True)
    before = run.offset[run.t < run.pulse_start_s]
    assert np.max(np.abs(before)) < 1e-3  # on the centreline until the pulse
    post = after_pulse(run)
    assert np.max(np.abs(post)) > 0.3
    # 1 N·m steers left: the vehicle first moves left
    first = post[np.argmax(np.abs(post) > 0.05)]
    assert first > 0


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("condition", CONDITIONS)
def test_every_run_is_stable(condition, preset, pulse):
    m = measured(condition, preset, pulse)
    assert m["stable"]
    assert m["peak_guidance_nm"] <= MAX_GUIDANCE_NM + 1e-9
    if preset == "manual":
        assert m["peak_guidance_nm"] == 0.0


# ---------------------------------------------------------------------------------------
# Manual driving (sec. 4.4.1)


@pytest.mark.parametrize("condition", ["low_visibility", "declined_attention"])
def test_degraded_vision_is_worse_along_the_curve(condition, pulse):
    normal = measured("normal", "manual", pulse)
    worse = measured(condition, "manual", pulse)
    assert worse["curve_rms_m"] >= 1.2 * normal["curve_rms_m"]
    assert worse["curve_max_m"] >= 1.2 * normal["curve_max_m"]


def test_declined_attention_is_worse_after_the_pulse():
    normal = measured("normal", "manual", True)
    declined = measured("declined_attention", "manual", True)
    assert declined["after_pulse_max_m"] >= 1.2 * normal["after_pulse_max_m"]


@pytest.mark.parametrize("condition", ["normal", "low_visibility"])
def test_vehicle_stays_in_the_lane_after_the_pulse(condition):
    """Sec. 4.4.1: with normal vision and low visibility the vehicle maintains within the lane."""
    m = measured(condition, "manual", True)
    run = chapter4_run(condition, "manual", True)
    assert m["after_pulse_max_m"] < run.lane_half_width


@pytest.mark.parametrize("condition", ["low_visibility", "declined_attention"])
def test_wheel_angle_peaks_entering_and_leaving_the_curve(condition, pulse):
    normal = measured("normal", "manual", pulse)
    m = measured(condition, "manual", pulse)
    assert m["entry_overshoot_deg"] >= 3.0
    assert m["entry_overshoot_deg"] >= 2.0 * normal["entry_overshoot_deg"]
    assert m["leave_countersteer_deg"] >= 3.0
    assert m["leave_countersteer_deg"] >= 2.0 * normal["leave_countersteer_deg"]


@pytest.mark.xfail(strict=True, reason=(
    "DISCREPANCY with thesis sec. 4.5 (model/course, not a code fault): 'a3 equaling to 0.3 kept "
    "the vehicle within the lane along the curve', but with Table 4.3's low-visibility driver "
    "and the curvature step of chapter4.yaml the centre reaches 2.05 m from the centreline "
    "(lane half-width 1.8 m) about 65 m into the curve"))
def test_low_visibility_manual_stays_in_the_lane_along_the_curve():
    m = measured("low_visibility", "manual", True)
    assert m["curve_max_m"] < chapter4_run("low_visibility", "manual", True).lane_half_width


@pytest.mark.slow
def test_larger_a3_improves_low_visibility_curve_following(tmp_path):
    """Sec. 4.5: a low a3 crosses the lane boundary along the curve; raising a3 helps."""
    src = (Path(__file__).resolve().parents[1] / "config" / "driver.yaml").read_text()
    block = "  low_visibility:               # Table 4.3, \"Low visibility\": no far point\n" \
            "    a1: 0.1\n    a2: 0.05\n    a3: 0.3\n"
    assert block in src
    maxima = []
    for a3 in (0.1, 0.3, 0.5):
        p = tmp_path / f"driver_a3_{a3}.yaml"
        p.write_text(src.replace(block, block.replace("a3: 0.3", f"a3: {a3}")))
        cfg = load_config(None, "manual", ["course=chapter4", f"sim.driver={p}"])
        params = build_params(cfg)
        res = simulate(params, build_node(start_up(cfg, simulated=True, params=params), condition="low_visibility"))
        c = next(s for s in params.course.sections() if s.kind == "curve")
        maxima.append(max(abs(o) for r, o in zip(res.records, res.true_offsets)
                          if c.start_s + JUNCTION_MARGIN_M <= r.station_m < c.end_s - JUNCTION_MARGIN_M))
    assert maxima[0] > params.course.lane_width / 2.0  # a3 = 0.1 leaves the lane
    assert maxima[0] > maxima[1] > maxima[2]


# ---------------------------------------------------------------------------------------
# Assisted driving (sec. 4.4.2)


@pytest.mark.parametrize("condition", ["low_visibility", "declined_attention"])
def test_guidance_clearly_reduces_curve_error_when_vision_is_degraded(condition, pulse):
    manual = measured(condition, "manual", pulse)
    hg = measured(condition, "hg-normal", pulse)
    assert hg["curve_rms_m"] <= 0.8 * manual["curve_rms_m"]


def test_guidance_changes_little_along_the_curve_with_normal_vision(pulse):
    manual = measured("normal", "manual", pulse)
    hg = measured("normal", "hg-normal", pulse)
    assert manual["curve_rms_m"] < 0.2  # manual driving is already satisfying
    assert abs(hg["curve_rms_m"] - manual["curve_rms_m"]) < 0.1


@pytest.mark.parametrize("condition", CONDITIONS)
def test_guidance_gives_smaller_error_after_the_pulse(condition):
    manual = measured(condition, "manual", True)
    hg = measured(condition, "hg-normal", True)
    assert hg["after_pulse_max_m"] <= 0.9 * manual["after_pulse_max_m"]


@pytest.mark.parametrize("condition", ["low_visibility", "declined_attention"])
def test_guidance_smooths_steering_entering_and_leaving_when_degraded(condition, pulse):
    manual = measured(condition, "manual", pulse)
    hg = measured(condition, "hg-normal", pulse)
    assert hg["entry_overshoot_deg"] <= 0.8 * manual["entry_overshoot_deg"]
    assert hg["leave_countersteer_deg"] <= 0.8 * manual["leave_countersteer_deg"]


@pytest.mark.slow
@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("condition", CONDITIONS)
def test_the_pulse_on_the_straight_does_not_change_the_curve(condition, preset):
    """By the curve (40 s after the pulse) its effect has died out."""
    with_p = measured(condition, preset, True)
    without = measured(condition, preset, False)
    assert with_p["curve_rms_m"] == pytest.approx(without["curve_rms_m"], abs=0.02)
    assert with_p["entry_overshoot_deg"] == pytest.approx(without["entry_overshoot_deg"], abs=0.3)


# ---------------------------------------------------------------------------------------
# Regression: the node once ignored the course's speed (it read a non-existent
# ``course.speed_kmh`` instead of ``course.speed``), so study3 ran at 60 instead of 40 km/h.


def test_true_offsets_are_the_plant_positions_projected_on_the_course():
    """``SimResult.true_offsets`` (the summary's lateral errors) is the plant's own position
    after each cycle, projected on the course: against course.project of the positions an
    observer records."""
    cfg = load_config(None, "hg-normal", ["course=chapter4"])
    params = build_params(cfg)
    node = build_node(start_up(cfg, simulated=True, params=params), condition="low-visibility")
    xy = []
    res = simulate(params, node, duration_s=70.0,
                   observe=lambda k, n: xy.append((n.plant.state.x, n.plant.state.y)))
    assert len(xy) == len(res.true_offsets) == len(res.records)
    course = params.course
    expect = [course.project(x, y).offset for x, y in xy]  # global searches, no hints
    assert np.allclose(res.true_offsets, expect, rtol=0.0, atol=1e-9)
    assert max(abs(o) for o in expect) > 0.05  # it drove off the centreline, along the curve too
    assert max(r.station_m for r in res.records) > 1050.0


def test_node_starts_at_the_course_speed(tmp_path):
    course = tmp_path / "slow.yaml"
    course.write_text("lane_width_m: 3.5\nspeed_kmh: 40\nsegments:\n  - {type: straight, length_m: 500}\n")
    cfg = load_config(None, "manual", [f"course={course}"])
    params = build_params(cfg)
    assert params.course.speed == pytest.approx(40 * KMH)
    node = build_node(start_up(cfg, simulated=True, params=params))
    assert node.plant.state.speed == pytest.approx(40 * KMH)
    # without speed_kmh the plant's nominal speed (config/plant.yaml, 60 km/h) is used
    course.write_text("lane_width_m: 3.5\nsegments:\n  - {type: straight, length_m: 500}\n")
    cfg = load_config(None, "manual", [f"course={course}"])
    params = build_params(cfg)
    assert params.course.speed is None
    node = build_node(start_up(cfg, simulated=True, params=params))
    assert node.plant.state.speed == pytest.approx(node.plant.params.speed)
    assert node.plant.state.speed == pytest.approx(60 * KMH)


# ---------------------------------------------------------------------------------------
# Closed-loop steady-state cornering vs the closed form


ARC_M = 500.0  # 143 deg of a 200 m circle, 286 deg of a 100 m one
LEAD_IN_M = 50.0


class TruthNode:
    """Records the plant's true state after every cycle (a ``simulate`` observer)."""

    def __init__(self, node):
        self.samples = []
        self.node = node

    def __call__(self, k, node):
        assert node is self.node
        plant = node.plant
        s = plant.state
        self.samples.append((s.phi, plant.aligning_torque, s.yaw_rate))


def steady_run(tmp_path: Path, radius: float, turn: str, speed_kmh: float) -> dict:
    arc = ARC_M
    path = tmp_path / f"arc_{radius:g}_{turn}_{speed_kmh:g}.yaml"
    path.write_text(
        "name: steady-arc\n"
        "description: constant-radius arc for the closed-loop steady-state check\n"
        "lane_width_m: 3.6\n"
        f"speed_kmh: {speed_kmh:g}\n"
        "start: {x_m: 0, y_m: 0, heading_deg: 0}\n"
        "segments:\n"
        f"  - {{type: straight, length_m: {LEAD_IN_M:g}}}\n"
        f"  - {{type: arc, length_m: {arc:.6f}, radius_m: {radius:g}, turn: {turn}}}\n"
        "  - {type: straight, length_m: 100}\n"
    )
    cfg = load_config(None, "automated", [f"course={path}"])
    params = build_params(cfg)
    node = build_node(start_up(cfg, simulated=True, params=params), condition="hands_off")
    assert node.driver.hands_off
    v = speed_kmh * KMH
    assert node.plant.state.speed == pytest.approx(v)  # the course's speed_kmh
    truth = TruthNode(node)
    arc_start, arc_end = LEAD_IN_M, LEAD_IN_M + arc
    res = simulate(params, node, duration_s=(arc_end - 20.0) / v, observe=truth)
    recs = res.records
    idx = [i for i, r in enumerate(recs) if arc_start + 0.5 * arc <= r.station_m < arc_end - 50.0]
    assert len(idx) > 1000
    phi = [truth.samples[i][0] for i in idx]
    ta = [truth.samples[i][1] for i in idx]
    yr = [truth.samples[i][2] for i in idx]
    off = statistics.fmean(res.true_offsets[i] for i in idx)
    sgn = 1.0 if turn == "left" else -1.0
    return {
        "plant_params": node.plant.params,
        "speed": v,
        "signed_radius": sgn * radius,
        "effective_radius": sgn * (radius - sgn * off),  # a left offset shortens a left circle
        "offset_m": off,
        "phi": statistics.fmean(phi),
        "phi_spread": max(phi) - min(phi),
        "t_a": statistics.fmean(ta),
        "yaw_rate": statistics.fmean(yr),
        "phi_sensed": statistics.fmean(recs[i].wheel_angle_rad for i in idx),
        # column at rest: driver + motor torque balance T_a (hands off: driver torque 0)
        "t_a_from_commands": -statistics.fmean(recs[i].guidance_torque_nm + recs[i].driver_torque_nm for i in idx),
        "driver_torque_max": max(abs(recs[i].driver_torque_nm) for i in idx),
        "stable": summarize(params, res)["stable"],
    }


STEADY_CASES = [(r, turn, kmh) for r in (200.0, 100.0) for turn in ("left", "right") for kmh in (60.0, 40.0)]
# the default run keeps one left and one right case; the other six run with -m slow
_FAST_STEADY = {(200.0, "left", 60.0), (100.0, "right", 40.0)}
STEADY_PARAMS = [c if c in _FAST_STEADY else pytest.param(*c, marks=pytest.mark.slow) for c in STEADY_CASES]


@pytest.mark.parametrize("radius, turn, speed_kmh", STEADY_PARAMS)
def test_closed_loop_steady_state_cornering_matches_closed_form(tmp_path, radius, turn, speed_kmh):
    m = steady_run(tmp_path, radius, turn, speed_kmh)
    ss = steady_state_cornering(m["plant_params"], m["signed_radius"], m["speed"])
    assert m["stable"]
    assert m["driver_torque_max"] == 0.0
    # settled: the true wheel angle varies by < 0.5 % over the window
    assert m["phi_spread"] < 0.005 * abs(ss.wheel_angle)
    # the plant's true state, against the course's radius (2 %)
    assert m["phi"] == pytest.approx(ss.wheel_angle, rel=0.02)
    assert m["t_a"] == pytest.approx(ss.aligning_torque, rel=0.02)
    assert m["yaw_rate"] == pytest.approx(ss.yaw_rate, rel=0.02)
    # what the runtime sees: the sensed wheel angle (0.1 deg) and the torque it commands
    assert m["phi_sensed"] == pytest.approx(ss.wheel_angle, rel=0.02)
    assert m["t_a_from_commands"] == pytest.approx(ss.aligning_torque, rel=0.02)
    # the residual is the guidance's steady lateral offset: on the circle actually driven
    # (radius minus the offset) the closed form holds to 0.2 %
    ss_eff = steady_state_cornering(m["plant_params"], m["effective_radius"], m["speed"])
    assert m["phi"] == pytest.approx(ss_eff.wheel_angle, rel=0.002)
    assert m["t_a"] == pytest.approx(ss_eff.aligning_torque, rel=0.002)
    assert m["yaw_rate"] == pytest.approx(ss_eff.yaw_rate, rel=0.002)


# ---------------------------------------------------------------------------------------
# Tables of the measured numbers: python tests/test_chapter4.py


def _print_tables() -> None:  # pragma: no cover - a report, not a test
    import tempfile

    hdr = (f"{'condition':<19} {'preset':<9} {'pulse':<5} {'S3 RMS m':>8} {'S3 max m':>8} {'post-pulse':>10}"
           f" {'entry +deg':>10} {'leave -deg':>10} {'peak deg':>8} {'peak Th':>7} stable")
    print(hdr)
    for cond in CONDITIONS:
        for preset in PRESETS:
            for p in (False, True):
                m = measured(cond, preset, p)
                print(f"{cond:<19} {preset:<9} {'yes' if p else 'no':<5} {m['curve_rms_m']:8.3f} {m['curve_max_m']:8.3f}"
                      f" {m['after_pulse_max_m']:10.3f} {m['entry_overshoot_deg']:10.2f}"
                      f" {m['leave_countersteer_deg']:10.2f} {m['peak_wheel_angle_deg']:8.1f}"
                      f" {m['peak_guidance_nm']:7.3f} {m['stable']}")
    print()
    print(f"{'R m':>5} {'turn':<5} {'km/h':>4} {'phi deg':>9} {'closed':>9} {'err %':>6} {'T_a Nm':>8} {'closed':>8}"
          f" {'err %':>6} {'sensed %':>8} {'cmd %':>6} {'offset m':>8} {'eff. err %':>10}")
    with tempfile.TemporaryDirectory() as d:
        for r, turn, kmh in STEADY_CASES:
            m = steady_run(Path(d), r, turn, kmh)
            ss = steady_state_cornering(m["plant_params"], m["signed_radius"], m["speed"])
            se = steady_state_cornering(m["plant_params"], m["effective_radius"], m["speed"])
            e = lambda a, b: 100.0 * (a / b - 1.0)  # noqa: E731
            print(f"{r:5.0f} {turn:<5} {kmh:4.0f} {math.degrees(m['phi']):9.3f} {math.degrees(ss.wheel_angle):9.3f}"
                  f" {e(m['phi'], ss.wheel_angle):6.2f} {m['t_a']:8.4f} {ss.aligning_torque:8.4f}"
                  f" {e(m['t_a'], ss.aligning_torque):6.2f} {e(m['phi_sensed'], ss.wheel_angle):8.2f}"
                  f" {e(m['t_a_from_commands'], ss.aligning_torque):6.2f} {m['offset_m']:8.3f}"
                  f" {max(abs(e(m['phi'], se.wheel_angle)), abs(e(m['t_a'], se.aligning_torque))):10.3f}")


if __name__ == "__main__":  # pragma: no cover
    _print_tables()
