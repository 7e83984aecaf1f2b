"""Known-answer tests of hgs_runtime.analysis.metrics and smoke tests of the plots."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hgs_runtime.analysis import metrics as M
from hgs_runtime.core.conventions import DEG, kmh_to_mps

FS = 120.0  # Hz, the simulator's logging rate
V = kmh_to_mps(60.0)
LANE = 3.6


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------


def _course_curvature(station, sections, radius_by_curve):
    """Curvature at each station: arcs at ±1/R, linear ramps on transitions."""
    secs = M.normalise_sections(sections)
    k = np.zeros_like(station)
    arc_k = {}
    ci = 0
    for i, s in enumerate(secs):
        if s.kind == "curve":
            arc_k[i] = 1.0 / radius_by_curve[ci]
            ci += 1
    for i, s in enumerate(secs):
        m = (station >= s.start_s) & (station < s.end_s)
        if s.kind == "curve":
            k[m] = arc_k[i]
        elif s.kind == "transition":
            k0 = arc_k.get(i - 1, 0.0) if i > 0 and secs[i - 1].kind == "curve" else 0.0
            k1 = arc_k.get(i + 1, 0.0) if i + 1 < len(secs) and secs[i + 1].kind == "curve" else 0.0
            f = (station[m] - s.start_s) / (s.end_s - s.start_s)
            k[m] = k0 + (k1 - k0) * f
    return k


def _heading_from_curvature(station, kappa):
    ds = np.diff(station, prepend=station[0])
    return np.cumsum(kappa * ds)


# ---------------------------------------------------------------------------------------
# SDLP / MALE
# ---------------------------------------------------------------------------------------


def test_sdlp_of_sine_is_amplitude_over_root_two():
    amp, f = 0.25, 0.1
    t = np.arange(0.0, 100.0, 1.0 / FS)  # whole periods, endpoint excluded -> zero mean
    y = amp * np.sin(2 * np.pi * f * t)
    n = t.size
    got = M.sdlp(y)
    assert got == pytest.approx(amp / math.sqrt(2) * math.sqrt(n / (n - 1)), rel=1e-9)
    assert got == pytest.approx(amp / math.sqrt(2), rel=1e-3)
    # N-1, not N
    assert got == pytest.approx(float(np.std(y, ddof=1)), rel=1e-12)
    assert got != pytest.approx(float(np.std(y, ddof=0)), rel=1e-6)


def test_sdlp_is_mean_over_straights_not_pooled():
    y = np.concatenate([np.full(100, 0.3), np.full(100, -0.3)])
    y[:100] += np.tile([0.1, -0.1], 50)
    y[100:] += np.tile([0.2, -0.2], 50)
    seg1 = np.zeros(200, bool)
    seg1[:100] = True
    segs = [seg1, ~seg1]
    expected = 0.5 * (np.std(y[:100], ddof=1) + np.std(y[100:], ddof=1))
    assert M.sdlp(y, segs) == pytest.approx(expected, rel=1e-12)
    assert M.sdlp(y, segs) < M.sdlp(y)  # the pooled value includes the offset between straights


def test_male_of_known_signals():
    t = np.arange(0.0, 50.0, 1.0 / FS)
    amp = 0.4
    y = amp * np.sin(2 * np.pi * 0.2 * t)
    assert M.male(y) == pytest.approx(2 * amp / math.pi, rel=1e-4)
    assert M.male(np.array([-0.2, 0.2, -0.5, 0.1])) == pytest.approx(0.25)


def test_empty_and_single_sample_give_nan():
    assert math.isnan(M.sdlp(np.array([])))
    assert math.isnan(M.sdlp(np.array([0.3])))
    assert math.isnan(M.male(np.array([0.1, 0.2]), np.zeros(2, bool)))
    assert math.isnan(M.rms(np.array([])))
    assert math.isnan(M.tlc_low_fraction_mean(np.array([])))


# ---------------------------------------------------------------------------------------
# Steering wheel reversals
# ---------------------------------------------------------------------------------------


def test_swrr_sine_of_5_deg_counts_two_reversals_per_period():
    f = 0.25
    t = np.arange(0.0, 60.0 + 0.5 / FS, 1.0 / FS)  # 0 .. 60 s inclusive
    phi = 5.0 * DEG * np.sin(2 * np.pi * f * t)
    # extrema at 1, 3, ..., 59 s -> 30, each followed by a swing >= 3 deg
    assert M.count_steering_reversals(phi) == 30
    assert M.steering_reversal_rate(t, phi) == pytest.approx(30.0, rel=1e-9)
    # half the time window -> same rate
    half = t <= 30.0
    assert M.steering_reversal_rate(t, phi, half) == pytest.approx(15 / 0.5, rel=1e-9)


def test_swrr_ignores_ripple_below_the_gap():
    t = np.arange(0.0, 60.0, 1.0 / FS)
    ripple = 1.0 * DEG * np.sin(2 * np.pi * 1.3 * t)  # 2 deg peak-to-peak < 3 deg
    assert M.count_steering_reversals(ripple) == 0
    assert M.steering_reversal_rate(t, ripple) == 0.0
    # ripple riding on a slow 40 deg turn-in ramp: still no reversal
    ramp = np.linspace(0.0, 40.0 * DEG, t.size)
    assert M.count_steering_reversals(ramp + ripple) == 0
    # ripple on the 5 deg sine leaves its count unchanged
    slow = 5.0 * DEG * np.sin(2 * np.pi * 0.25 * t)
    assert M.count_steering_reversals(slow + 0.4 * ripple) == M.count_steering_reversals(slow)


def test_reversal_gap_threshold_and_quantised_plateaus():
    # triangle with swings of 2.9 deg (not counted) and 3.1 deg (counted)
    def zigzag(amp_deg, n):
        pts = np.array([0.0] + [amp_deg if i % 2 == 0 else 0.0 for i in range(n)]) * DEG
        return np.interp(np.linspace(0, n, 40 * n + 1), np.arange(n + 1), pts)

    assert M.count_steering_reversals(zigzag(2.9, 10)) == 0
    # 10 swings of 3.1 deg: the first fixes the direction, the other 9 confirm reversals
    assert M.count_steering_reversals(zigzag(3.1, 10)) == 9
    # 0.1 deg sensor quantisation creates flat plateaus; they are not extra extrema
    t = np.arange(0.0, 20.0, 1.0 / FS)
    phi = np.round(5.0 * np.sin(2 * np.pi * 0.25 * t) / 0.1) * 0.1 * DEG
    assert M.count_steering_reversals(phi) == M.count_steering_reversals(
        5.0 * DEG * np.sin(2 * np.pi * 0.25 * t))


def test_swrr_runs_are_counted_separately():
    t = np.arange(0.0, 20.0, 1.0 / FS)
    phi = np.where(t < 10.0, 0.0, 10.0 * DEG)  # a step between two runs
    m = (t < 5.0) | (t >= 15.0)
    assert M.steering_reversal_rate(t, phi, m) == 0.0


# ---------------------------------------------------------------------------------------
# Time to lane crossing
# ---------------------------------------------------------------------------------------


def test_tlc_straight_line_departure():
    psi = 2.0 * DEG
    expected = (LANE / 2 - 0.1) / (V * math.sin(psi))
    tlc = M.time_to_lane_crossing(0.0, psi, V, 0.0, 0.0, LANE / 2, -LANE / 2)
    assert float(tlc) == pytest.approx(expected, rel=1e-9)
    # to the right, symmetric
    tlc_r = M.time_to_lane_crossing(0.0, -psi, V, 0.0, 0.0, LANE / 2, -LANE / 2)
    assert float(tlc_r) == pytest.approx(expected, rel=1e-9)
    # from an offset of 0.5 m to the left
    tlc_o = M.time_to_lane_crossing(0.5, psi, V, 0.0, 0.0, LANE / 2, -LANE / 2)
    assert float(tlc_o) == pytest.approx((LANE / 2 - 0.1 - 0.5) / (V * math.sin(psi)), rel=1e-9)


def test_tlc_parallel_is_capped_or_inf():
    capped = M.time_to_lane_crossing(np.array([0.0, 0.3]), 0.0, V, 0.0, 0.0, LANE / 2, -LANE / 2)
    assert np.all(capped == 20.0)
    free = M.time_to_lane_crossing(0.0, 0.0, V, 0.0, 0.0, LANE / 2, -LANE / 2, cap=False)
    assert np.isinf(free)
    # a very shallow angle crossing after 40 s is beyond the 20 s horizon
    psi = math.asin((LANE / 2 - 0.1) / (40.0 * V))
    assert float(M.time_to_lane_crossing(0.0, psi, V, 0.0, 0.0, LANE / 2, -LANE / 2)) == 20.0
    # standing still never crosses
    assert float(M.time_to_lane_crossing(0.0, 0.1, 0.0, 0.0, 0.0, LANE / 2, -LANE / 2)) == 20.0


def test_tlc_outside_margin_is_zero_and_nan_propagates():
    out = M.time_to_lane_crossing(np.array([1.75, -1.8, np.nan]), 0.0, V, 0.0, 0.0,
                                  LANE / 2, -LANE / 2)
    assert out[0] == 0.0 and out[1] == 0.0 and np.isnan(out[2])


def test_tlc_circular_path_on_straight_road_matches_geometry():
    radius = 400.0  # path turning left, heading along the lane, on the centreline
    b = LANE / 2 - 0.1
    sigma = radius * math.acos(1.0 - b / radius)  # exact: circle reaches y = b
    tlc = M.time_to_lane_crossing(0.0, 0.0, V, 1.0 / radius, 0.0, LANE / 2, -LANE / 2)
    assert float(tlc) == pytest.approx(sigma / V, rel=1e-9)


def test_tlc_on_curve_uses_road_curvature():
    radius = 200.0
    b = LANE / 2 - 0.1
    # following the bend exactly -> never leaves the lane
    follow = M.time_to_lane_crossing(0.0, 0.0, V, 1.0 / radius, 1.0 / radius, LANE / 2, -LANE / 2)
    assert float(follow) == 20.0
    # driving straight on in a left bend: leaves to the right (outside of the bend);
    # exact circle geometry: sqrt((R + b)^2 - R^2)
    exact = math.sqrt((radius + b) ** 2 - radius**2) / V
    straight_on = M.time_to_lane_crossing(0.0, 0.0, V, 0.0, 1.0 / radius, LANE / 2, -LANE / 2)
    assert float(straight_on) == pytest.approx(exact, rel=0.01)


def test_tlc_closed_form_matches_numerical_integration():
    rng = np.random.default_rng(1)
    n = 60
    d0 = rng.uniform(-1.5, 1.5, n)
    phi = rng.uniform(-0.05, 0.05, n)
    k = np.concatenate([rng.uniform(-0.01, 0.01, n // 2), rng.uniform(-2e-7, 2e-7, n - n // 2)])
    got = M.time_to_lane_crossing(d0, phi, V, k, 0.0, LANE / 2, -LANE / 2, cap=False, horizon_s=1e9)
    ds = 0.01
    sig = np.arange(0.0, 2000.0, ds)
    b = LANE / 2 - 0.1
    for i in range(n):
        d = d0[i] + (np.cos(phi[i]) - np.cos(phi[i] + k[i] * sig)) / k[i] if k[i] else d0[i] + sig * np.sin(phi[i])
        hit = np.flatnonzero((d >= b) | (d <= -b))
        if hit.size == 0:
            assert got[i] > sig[-1] / V
        else:
            assert got[i] == pytest.approx(sig[hit[0]] / V, abs=2 * ds / V)


def test_tlc_low10_mean():
    vals = np.arange(1.0, 101.0)
    assert M.tlc_low_fraction_mean(vals) == pytest.approx(5.5)
    assert M.tlc_low_fraction_mean(np.array([3.0, 9.0])) == 3.0  # at least one value


# ---------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------

SCS = [("straight", 0.0, 600.0), ("curve", 600.0, 914.0), ("straight", 914.0, 1500.0)]


def test_split_straight_curve_straight_drops_the_50_m_margins():
    s = np.arange(0.0, 1500.0, 0.5)
    kappa = np.where((s >= 600) & (s < 914), 1 / 200.0, 0.0)
    sp = M.split_sections(s, SCS, curvature=kappa)
    assert len(sp.curves) == 1
    c = sp.curves[0]
    assert c.direction == 1
    expect = {"S1": (0, 550), "S2": (550, 650), "S3": (650, 864), "S4": (864, 964), "S5": (964, 1500)}
    for lab, (lo, hi) in expect.items():
        assert c.bounds[lab] == (lo, hi)
        np.testing.assert_array_equal(c.masks[lab], (s >= lo) & (s < hi))
    np.testing.assert_array_equal(sp.masks["straight"], (s < 550) | (s >= 964))
    np.testing.assert_array_equal(sp.masks["curve"], (s >= 650) & (s < 864))
    # samples within 50 m of a junction are in neither
    near = (np.abs(s - 600) < 50) | (np.abs(s - 914) < 50)
    assert not np.any(near & (sp.masks["straight"] | sp.masks["curve"]))
    assert len(sp.straight_segments) == 2
    assert sp.index_ranges("S3") == [(1300, 1728)]
    # the margin is a parameter
    sp30 = M.split_sections(s, SCS, margin_m=30.0)
    assert sp30.curves[0].bounds["S3"] == (630, 884)
    assert sp30.curves[0].direction == 0  # no curvature given


def test_split_with_transitions_and_short_straight():
    secs = [("straight", 0, 500), ("transition", 500, 560), ("curve", 560, 800),
            ("transition", 800, 860), ("straight", 860, 920), ("curve", 920, 1200),
            ("straight", 1200, 1600)]
    s = np.arange(0.0, 1600.0, 1.0)
    kappa = _course_curvature(s, secs, [100.0, -150.0])
    sp = M.split_sections(s, secs, curvature=kappa)
    c1, c2 = sp.curves
    assert (c1.entry_junction_s, c1.arc_start_s, c1.arc_end_s, c1.exit_junction_s) == (500, 560, 800, 860)
    assert c1.bounds["S2"] == (450, 610) and c1.bounds["S3"] == (610, 750)
    assert c1.bounds["S4"] == (750, 890)  # clipped at the middle of the 60 m straight
    assert c1.bounds["S5"] is None and not c1.masks["S5"].any()
    assert c2.bounds["S2"][0] == 890 and c2.direction == -1
    assert not np.any(c1.masks["S4"] & c2.masks["S2"])


def test_sections_accept_mappings_and_reject_bad_kinds():
    secs = [{"kind": "straight", "start_s": 0, "end_s": 100}, {"kind": "Curve", "start": 100, "end": 300}]
    assert [x.kind for x in M.normalise_sections(secs)] == ["straight", "curve"]
    with pytest.raises(ValueError):
        M.normalise_sections([("spiral", 0, 10)])


# ---------------------------------------------------------------------------------------
# Turning start
# ---------------------------------------------------------------------------------------


def _turning_signal(s, sign, ramp_start, steady_deg=20.0, unwind_start=800.0, slope=0.5):
    """Wheel angle (rad): 0, ramp at `slope` deg/m from ramp_start to steady, unwinding from
    unwind_start at the same slope back to zero."""
    deg = np.clip((s - ramp_start) * slope, 0.0, steady_deg)
    deg = np.where(s >= unwind_start, np.clip(steady_deg - (s - unwind_start) * slope, 0.0, None), deg)
    return sign * deg * DEG


@pytest.mark.parametrize("sign", [1, -1])
def test_turning_start_on_ramp(sign):
    secs = [("straight", 0, 500), ("curve", 500, 814), ("straight", 814, 1400)]
    s = np.arange(0.0, 1400.0, 0.25)
    kappa = sign * np.where((s >= 500) & (s < 814), 1 / 200.0, 0.0)
    sp = M.split_sections(s, secs, curvature=kappa)
    # ramp from 470 m at 0.5 deg/m -> 3 deg at 476 m, i.e. 24 m before the junction;
    # unwinding from 800 m -> 3 deg off the curve level at 806 m, 8 m before the arc end
    phi = _turning_signal(s, sign, 470.0)
    (app, leave), = M.turning_starts(s, phi, sp)
    assert app == pytest.approx(-24.0, abs=1e-6)
    assert leave == pytest.approx(-8.0, abs=1e-6)
    # onset before S2 (starts 450 m): traced back into S1 -> 446 m, i.e. -54 m
    phi_early = _turning_signal(s, sign, 440.0)
    (app_e, _), = M.turning_starts(s, phi_early, sp)
    assert app_e == pytest.approx(-54.0, abs=1e-6)
    # late start inside the curve
    phi_late = _turning_signal(s, sign, 520.0)
    (app_l, _), = M.turning_starts(s, phi_late, sp)
    assert app_l == pytest.approx(26.0, abs=1e-6)


def test_turning_start_ignores_counter_steer_and_gives_nan_without_turn():
    secs = [("straight", 0, 500), ("curve", 500, 814), ("straight", 814, 1400)]
    s = np.arange(0.0, 1400.0, 0.5)
    kappa = np.where((s >= 500) & (s < 814), 1 / 200.0, 0.0)
    sp = M.split_sections(s, secs, curvature=kappa)
    phi = _turning_signal(s, 1, 470.0)
    phi = np.where((s > 455) & (s < 465), -5 * DEG, phi)  # outward swing before turning in
    (app, _), = M.turning_starts(s, phi, sp)
    assert app == pytest.approx(-24.0, abs=1e-6)
    (app0, leave0), = M.turning_starts(s, np.zeros_like(s), sp)
    assert math.isnan(app0) and math.isnan(leave0)


# ---------------------------------------------------------------------------------------
# Torques
# ---------------------------------------------------------------------------------------


def test_opposing_torque_share_on_constructed_torques():
    n = 400
    th = np.ones(n)
    td = np.empty(n)
    td[:100] = -0.8   # opposing
    td[100:300] = 0.6  # agreeing
    td[300:] = -0.01  # opposite sign but inside the deadband: not opposing
    assert M.opposing_torque_share(td, th) == pytest.approx(0.25)
    # guidance negligible on half of the samples -> they leave the denominator
    th2 = th.copy()
    th2[200:] = 0.02
    assert M.opposing_torque_share(td, th2) == pytest.approx(0.5)
    # time weighting: the opposing samples last twice as long
    t = np.concatenate([np.arange(100) * 2.0, 200.0 + np.arange(300) * 1.0])
    assert M.opposing_torque_share(td, th, t=t) == pytest.approx(200 / 500, rel=1e-2)
    # manual driving: no guidance -> NaN
    assert math.isnan(M.opposing_torque_share(td, np.zeros(n)))


def test_rms_mean_torque_and_relative_change():
    x = np.array([3.0, -4.0, 3.0, -4.0])
    assert M.rms(x) == pytest.approx(math.sqrt(12.5))
    assert M.mean_abs_driver_torque(x) == pytest.approx(3.5)
    assert M.relative_change_percent(0.20, 0.15) == pytest.approx(-25.0)
    assert math.isnan(M.relative_change_percent(0.0, 0.1))
    np.testing.assert_allclose(M.relative_change_percent([1.0, 2.0], [1.5, 1.0]), [50.0, -50.0])


# ---------------------------------------------------------------------------------------
# compute_metrics
# ---------------------------------------------------------------------------------------


def _synthetic_trial(duration_s, *, offset_amp=0.2, seed=0):
    """A trial at 60 km/h on alternating 600 m straights and 314 m curves (R 200, L/R)."""
    t = np.arange(0.0, duration_s, 1.0 / FS)
    s = V * t
    total = float(s[-1]) + 1.0
    secs, x, i = [], 0.0, 0
    radii = []
    while x < total:
        secs.append(("straight", x, x + 600.0))
        secs.append(("curve", x + 600.0, x + 914.0))
        radii.append(200.0 if i % 2 == 0 else -200.0)
        x += 914.0
        i += 1
    kappa = _course_curvature(s, secs, radii)
    heading = _heading_from_curvature(s, kappa)
    f = 0.1
    y = offset_amp * np.sin(2 * np.pi * f * t)
    rel = np.arcsin(np.gradient(y, s))  # movement direction relative to the lane
    yaw = heading + rel
    phi = 17.0 * 2.635 * kappa + 4.0 * DEG * np.sin(2 * np.pi * 0.3 * t)
    rng = np.random.default_rng(seed)
    th = 0.5 * np.sin(2 * np.pi * 0.05 * t)
    td = 1.0 * kappa * 200.0 + 0.3 * rng.standard_normal(t.size)
    arrays = dict(t=t, station=s, lateral_offset=y, yaw=yaw, path_heading=heading,
                  speed=np.full(t.size, V), wheel_angle=phi, driver_torque=td,
                  guidance_torque=th, curvature=kappa)
    return arrays, secs


def test_compute_metrics_on_synthetic_trial():
    arrays, secs = _synthetic_trial(300.0)
    res = M.compute_metrics(arrays, secs, LANE)
    assert set(res) == set(M.METRIC_KEYS)
    assert all(isinstance(v, float) for v in res.values())
    assert res["sdlp_straight_m"] == pytest.approx(0.2 / math.sqrt(2), rel=0.05)
    assert res["male_m"] == pytest.approx(2 * 0.2 / math.pi, rel=0.05)
    # 4 deg sine at 0.3 Hz on a constant curve angle: 36 extrema per minute; each S3 run
    # (214 m = 12.8 s, ~7.7 extrema) loses up to one unconfirmed extremum at each end
    sp = M.split_sections(arrays["station"], secs, curvature=arrays["curvature"])
    assert res["swrr_curve_per_min"] == pytest.approx(
        M.steering_reversal_rate(arrays["t"], arrays["wheel_angle"], sp.curve_segments()))
    assert 36.0 * (1 - 2 / 7.7) <= res["swrr_curve_per_min"] <= 36.0
    assert 0.0 < res["tlc_curve_low10_mean_s"] < 20.0
    assert res["mean_driver_torque_curve_nm"] == pytest.approx(1.0, rel=0.05)
    assert res["mean_driver_torque_into_bend_nm"] == pytest.approx(1.0, rel=0.05)
    assert 0.0 < res["opposing_torque_share"] < 1.0
    assert res["rms_guidance_torque_nm"] == pytest.approx(0.5 / math.sqrt(2), rel=0.02)
    assert res["n_curves"] >= 4 and res["n_straight_segments"] >= 4
    assert math.isfinite(res["turn_start_approach_m"]) and math.isfinite(res["turn_start_leave_m"])


def test_compute_metrics_gives_nan_not_exceptions_without_data():
    s = np.arange(0.0, 300.0, 0.5)
    only_curve = [("curve", 0.0, 300.0)]
    res = M.compute_metrics({"station": s, "lateral_offset": np.zeros_like(s)}, only_curve, LANE)
    assert math.isnan(res["sdlp_straight_m"]) and math.isnan(res["male_m"])
    for key in ("tlc_curve_low10_mean_s", "swrr_curve_per_min", "turn_start_approach_m",
                "mean_driver_torque_curve_nm", "opposing_torque_share", "rms_guidance_torque_nm"):
        assert math.isnan(res[key]), key
    assert res["male_curve_m"] == 0.0
    # no samples at all
    empty = {k: np.array([]) for k in ("t", "station", "lateral_offset", "wheel_angle",
                                       "driver_torque", "guidance_torque")}
    res2 = M.compute_metrics(empty, SCS, LANE)
    assert all(math.isnan(res2[k]) for k in M.METRIC_KEYS if not k.startswith("n_"))
    # no course sections
    res3 = M.compute_metrics({"station": s, "lateral_offset": np.zeros_like(s)}, [], LANE)
    assert math.isnan(res3["sdlp_straight_m"])
    with pytest.raises(ValueError):
        M.compute_metrics({"station": s, "lateral_offset": np.zeros(3)}, SCS, LANE)


def test_compute_metrics_on_a_36_minute_trial():
    # the speed is measured by tools/bench_replay.py; here only that the full size works
    arrays, secs = _synthetic_trial(36 * 60.0)
    assert arrays["t"].size == 259_200
    res = M.compute_metrics(arrays, secs, LANE)
    assert math.isfinite(res["sdlp_straight_m"])


# ---------------------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------------------


def _png_ok(path):
    with open(path, "rb") as fh:
        head = fh.read(8)
    import os

    return head == b"\x89PNG\r\n\x1a\n" and os.path.getsize(path) > 1000


def test_plots_write_png(tmp_path):
    pytest.importorskip("matplotlib", reason="matplotlib is not installed; plots are optional")
    from hgs_runtime.analysis import plots

    s = np.arange(0.0, 1500.0, 1.0)
    kappa = _course_curvature(s, SCS, [200.0])
    h = _heading_from_curvature(s, kappa)
    x = np.cumsum(np.cos(h))
    y = np.cumsum(np.sin(h))
    off = 0.3 * np.sin(s / 80.0)
    p1 = plots.plot_trajectory(tmp_path / "traj.png", x, y, h, left_offset=LANE / 2,
                               right_offset=-LANE / 2, course_station=s, vehicle_station=s,
                               vehicle_lateral_offset=off, lateral_exaggeration=5.0)
    p1b = plots.plot_trajectory(tmp_path / "traj_xy.png", x, y, h, left_offset=LANE / 2,
                                right_offset=-LANE / 2, vehicle_x=x, vehicle_y=y + off)
    phi = 17 * 2.635 * kappa
    p2 = plots.plot_signals_along_station(tmp_path / "sig.png", s, wheel_angle=phi,
                                          driver_torque=kappa * 200, guidance_torque=0.5 * kappa * 200,
                                          lateral_offset=off, sections=SCS)
    p3 = plots.plot_metric_boxplot(tmp_path / "box" / "sdlp.png",
                                   {"Manual": [0.21, 0.25, 0.19, 0.3], "HG-normal": [0.15, 0.18, 0.2],
                                    "HG-strong": [0.1, 0.12, float("nan")], "empty": []},
                                   metric_label="SDLP", unit="m")
    for p in (p1, p1b, p2, p3):
        assert _png_ok(p), p
