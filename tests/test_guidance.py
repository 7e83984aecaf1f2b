"""Guidance law and the filtered differentiator (hgs_runtime.core.guidance): their behaviour over
realistic sampling, and each rule held exactly on binary fractions (docs/design.md "Where each rule
lives": "guidance law, derivative filter")."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgs_runtime.core.guidance import Differentiator, Gains, GuidanceTerms, differentiate, guidance_terms

DT = 1.0 / 120.0
TAU = 0.05
MAX_DT = 0.1
HG_NORMAL = Gains(k1=0.25, a1=1.9, a2=0.05, a3=38.0, a4=1.9)


def feed(samples, tau=TAU, max_dt=MAX_DT, angular=False):
    """Feed (t, value) samples; return the differentiator after each."""
    d = Differentiator()
    out = []
    for t, v in samples:
        d = differentiate(d, v, t, tau, max_dt, angular)
        out.append(d)
    return out


# ---------------------------------------------------------------------------
# differentiator


def test_first_sample_primes_with_zero_derivative():
    d = differentiate(Differentiator(), 3.5, 10.0, TAU, MAX_DT)
    assert d.primed and d.derivative == 0.0 and d.value == 3.5 and d.time == 10.0


def test_constant_signal_has_zero_derivative():
    out = feed([(k * DT, 1.234) for k in range(100)])
    assert all(d.derivative == 0.0 for d in out)


@pytest.mark.parametrize("slope", [0.5, -2.0, 10.0])
def test_ramp_converges_to_slope_with_time_constant(slope):
    out = feed([(k * DT, 3.0 + slope * k * DT) for k in range(200)])
    ders = [d.derivative for d in out]
    # monotone approach from 0, no overshoot
    mags = [x / slope for x in ders]
    assert all(0.0 <= a <= b + 1e-9 and b <= 1.0 + 1e-9 for a, b in zip(mags, mags[1:]))

    def remaining_at(t):
        k = round(t / DT)  # sample index; the filter starts at sample 0
        return 1.0 - ders[k] / slope

    # a first-order lag: about e^-1 left after one time constant, e^-3 after three
    assert remaining_at(TAU) == pytest.approx(math.exp(-1), abs=0.05)
    assert remaining_at(3 * TAU) == pytest.approx(math.exp(-3), abs=0.02)
    assert remaining_at(10 * TAU) < 1e-3
    assert ders[-1] == pytest.approx(slope, rel=1e-6)


def test_time_constant_with_fine_sampling():
    # with dt << tau the discrete filter approaches exp(-t/tau)
    dt = 1e-4
    out = feed([(k * dt, 2.0 * k * dt) for k in range(int(3 * TAU / dt) + 2)], max_dt=1.0)
    k_tau = round(TAU / dt)
    assert 1 - out[k_tau].derivative / 2.0 == pytest.approx(math.exp(-1), abs=0.005)
    assert 1 - out[2 * k_tau].derivative / 2.0 == pytest.approx(math.exp(-2), abs=0.005)


@pytest.mark.parametrize("tau", [0.02, 0.1, 0.2])
def test_larger_tau_is_slower(tau):
    a = feed([(k * DT, k * DT) for k in range(30)], tau=tau)[-1].derivative
    b = feed([(k * DT, k * DT) for k in range(30)], tau=tau / 2)[-1].derivative
    assert 0 < a < b <= 1.0


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0.002, 0.04), min_size=200, max_size=260),
    st.floats(-3.0, 3.0).filter(lambda s: abs(s) > 1e-3),
    st.floats(-100.0, 100.0),
)
def test_irregular_sampling_still_converges_to_slope(dts, slope, offset):
    t, samples = 5.0, []
    for dt in dts:
        t += dt
        samples.append((t, offset + slope * t))
    d = feed(samples)[-1]
    assert d.derivative == pytest.approx(slope, rel=1e-3, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-50.0, 50.0))
def test_quantised_ramp_derivative_within_bound(slope, offset):
    q = 0.001  # 1 mm position resolution
    samples = [(k * DT, round((offset + slope * k * DT) / q) * q) for k in range(360)]
    out = feed(samples)
    # quantisation error e_k in [-q/2, q/2]; the filtered difference of it is
    # (alpha/dt)*(e_k - alpha*sum (1-alpha)^(j-1) e_(k-j)), bounded by q/(tau+dt)
    bound = q / (TAU + DT)
    settled = out[120:]  # after 1 s the start transient is below 1e-7 of the slope
    worst = max(abs(d.derivative - slope) for d in settled)
    assert worst <= bound + 1e-6 * abs(slope) + 1e-9
    # and the unfiltered difference would be far noisier (about q/dt)
    assert bound < 0.15 * q / DT


def test_gap_longer_than_max_dt_restarts():
    out = feed([(k * DT, 2.0 * k * DT) for k in range(60)])
    d = out[-1]
    assert d.derivative == pytest.approx(2.0, rel=1e-3)
    t_gap = d.time + 0.15
    d2 = differentiate(d, 100.0, t_gap, TAU, MAX_DT)
    assert d2.derivative == 0.0  # no jump from the 100 m step
    assert d2.primed and d2.value == 100.0 and d2.time == t_gap
    # and it carries on from there
    d3 = differentiate(d2, 100.0 + 2.0 * DT, t_gap + DT, TAU, MAX_DT)
    assert 0.0 < d3.derivative < 2.0


def test_gap_equal_to_max_dt_does_not_restart():
    d = Differentiator(value=0.0, time=0.5, derivative=1.0, primed=True)
    d2 = differentiate(d, 0.125, 0.625, TAU, 0.125)  # dt exactly 0.125 s
    alpha = 0.125 / (TAU + 0.125)
    assert d2.derivative == pytest.approx(1.0 + alpha * (1.0 - 1.0))
    d3 = differentiate(d, 0.25, 0.625, TAU, 0.125)  # raw slope 2
    assert d3.derivative == pytest.approx(1.0 + alpha * (2.0 - 1.0))


@pytest.mark.parametrize("dt", [0.0, -0.01])
def test_repeated_or_older_sample_is_ignored(dt):
    d = Differentiator(value=1.0, time=2.0, derivative=0.7, primed=True)
    assert differentiate(d, 5.0, 2.0 + dt, TAU, MAX_DT) is d


@pytest.mark.parametrize("rate, start", [(1.0, 3.0), (-1.0, -3.0), (2.5, 2.9)])
def test_angular_mode_across_pi(rate, start):
    from hgs_runtime.core.conventions import wrap_angle

    n = 240
    samples = [(k * DT, wrap_angle(start + rate * k * DT)) for k in range(n)]
    # the samples really cross the seam
    jumps = [abs(b[1] - a[1]) for a, b in zip(samples, samples[1:])]
    assert max(jumps) > 6.0
    ang = feed(samples, angular=True)
    assert all(abs(d.derivative - rate) < 1e-3 * abs(rate) for d in ang[60:])
    assert all(0.0 <= d.derivative / rate <= 1.0 + 1e-9 for d in ang)
    # without the angular mode the wrap shows up as a huge spike
    lin = feed(samples, angular=False)
    assert max(abs(d.derivative) for d in lin) > 20 * abs(rate)


# ---------------------------------------------------------------------------
# guidance law


def test_guidance_terms_known_values_hg_normal():
    t = guidance_terms(HG_NORMAL, e_y=0.2, de_y=0.1, e_theta=0.05, de_theta=0.02)
    assert isinstance(t, GuidanceTerms)
    assert t.lateral == pytest.approx(0.25 * 1.9 * 0.2)  # 0.095
    assert t.lateral_rate == pytest.approx(0.00125)
    assert t.heading == pytest.approx(0.475)
    assert t.heading_rate == pytest.approx(0.0095)
    assert t.total == pytest.approx(0.58075)


def test_guidance_terms_single_terms():
    assert guidance_terms(HG_NORMAL, 1.0, 0.0, 0.0, 0.0).total == pytest.approx(0.475)
    assert guidance_terms(HG_NORMAL, 0.0, 1.0, 0.0, 0.0).total == pytest.approx(0.0125)
    assert guidance_terms(HG_NORMAL, 0.0, 0.0, 1.0, 0.0).total == pytest.approx(9.5)
    assert guidance_terms(HG_NORMAL, 0.0, 0.0, 0.0, 1.0).total == pytest.approx(0.475)


def test_manual_preset_gives_no_torque():
    manual = HG_NORMAL._replace(k1=0.0)
    assert guidance_terms(manual, 1.0, 2.0, 0.3, 0.4).total == 0.0


def test_strong_is_twice_normal():
    strong = HG_NORMAL._replace(k1=0.5)
    args = (0.31, -0.2, 0.04, 0.1)
    assert guidance_terms(strong, *args).total == pytest.approx(2 * guidance_terms(HG_NORMAL, *args).total)


errs = st.floats(0.0, 5.0)


@settings(max_examples=200)
@given(errs, errs, errs, errs)
def test_positive_errors_give_positive_torque(e_y, de_y, e_t, de_t):
    total = guidance_terms(HG_NORMAL, e_y, de_y, e_t, de_t).total
    if max(e_y, de_y, e_t, de_t) > 1e-6:
        assert total > 0.0
        assert guidance_terms(HG_NORMAL, -e_y, -de_y, -e_t, -de_t).total == pytest.approx(-total)
    else:
        assert abs(total) < 1e-4


@settings(max_examples=100)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))
def test_terms_are_linear(e_y, de_y, e_t, de_t):
    a = guidance_terms(HG_NORMAL, e_y, de_y, e_t, de_t)
    b = guidance_terms(HG_NORMAL, 2 * e_y, 2 * de_y, 2 * e_t, 2 * de_t)
    def terms(g):
        return g.lateral, g.lateral_rate, g.heading, g.heading_rate

    for x, y in zip(terms(a), terms(b)):
        assert y == pytest.approx(2 * x, abs=1e-12)
    assert a.total == pytest.approx(sum(terms(a)), abs=1e-12)


def test_gains_from_config():
    g = Gains.from_config(SimpleNamespace(k1=0.5, a1=3.2, a2=0.08, a3=20.0, a4=0.5))
    assert g == Gains(0.5, 3.2, 0.08, 20.0, 0.5)


# ---------------------------------------------------------------------------
# each rule exactly: the times and values are binary fractions, so every expected figure is exact

BIN_TAU = 0.375  # s
BIN_MAX_DT = 0.25  # s
BIN_DT = 0.125  # s: alpha = BIN_DT / (BIN_TAU + BIN_DT) = 0.25


def test_a_fresh_filter_has_no_sample_and_a_zero_derivative():
    """Before the first vehicle sample the guidance reads a zero derivative."""
    d = Differentiator()
    assert d.primed is False and d.derivative == 0.0


def test_the_first_sample_primes_the_filter_whenever_it_comes():
    """The first sample is taken as it is, with a zero derivative, at any time (not
    differentiated against a sample at t = 0)."""
    for t in (0.0625, 0.5, 7.0):
        d = differentiate(Differentiator(), 3.0, t, BIN_TAU, BIN_MAX_DT)
        assert (d.value, d.time, d.derivative, d.primed) == (3.0, t, 0.0, True)


def test_the_filtered_difference_exactly():
    """derivative += alpha · (raw - derivative), raw = Δvalue / Δt, alpha = Δt / (tau + Δt)."""
    d = differentiate(Differentiator(), 1.0, 2.0, BIN_TAU, BIN_MAX_DT)
    d = differentiate(d, 1.5, 2.0 + BIN_DT, BIN_TAU, BIN_MAX_DT)  # raw 4, alpha 0.25
    assert (d.value, d.time, d.derivative, d.primed) == (1.5, 2.125, 1.0, True)
    d = differentiate(d, 1.75, 2.0 + 2 * BIN_DT, BIN_TAU, BIN_MAX_DT)  # raw 2: 1 + 0.25 · (2 - 1)
    assert (d.value, d.time, d.derivative, d.primed) == (1.75, 2.25, 1.25, True)
    d = differentiate(d, 1.5, 2.0 + 3 * BIN_DT, BIN_TAU, BIN_MAX_DT)  # raw -2: 1.25 + 0.25 · (-2 - 1.25)
    assert d.derivative == 0.4375


def test_a_sample_at_the_same_time_changes_nothing():
    """No time between two samples: the filter keeps its state (no division by zero)."""
    d = differentiate(differentiate(Differentiator(), 1.0, 2.0, BIN_TAU, BIN_MAX_DT), 1.5, 2.125, BIN_TAU, BIN_MAX_DT)
    assert differentiate(d, 9.0, 2.125, BIN_TAU, BIN_MAX_DT) is d
    assert differentiate(d, 9.0, 2.0, BIN_TAU, BIN_MAX_DT) is d  # an older sample likewise


def test_a_gap_of_exactly_max_dt_is_still_differentiated_and_a_longer_one_restarts():
    """"A gap longer than max_dt restarts the filter with a zero derivative"."""
    start = differentiate(Differentiator(), 1.0, 2.0, BIN_TAU, BIN_MAX_DT)
    d = differentiate(start, 2.0, 2.0 + BIN_MAX_DT, BIN_TAU, BIN_MAX_DT)  # raw 4, alpha 0.25 / 0.625 = 0.4
    assert d.derivative == pytest.approx(1.6) and d.primed
    d = differentiate(d, 2.5, 2.25 + BIN_DT, BIN_TAU, BIN_MAX_DT)  # the filter runs on after the edge
    assert d.derivative == pytest.approx(1.6 + 0.25 * (4.0 - 1.6))
    late = differentiate(start, 5.0, 2.0 + BIN_MAX_DT + BIN_DT, BIN_TAU, BIN_MAX_DT)
    assert (late.value, late.time, late.derivative, late.primed) == (5.0, 2.375, 0.0, True)
    d = differentiate(late, 5.5, 2.5, BIN_TAU, BIN_MAX_DT)  # differentiated against the restart's sample
    assert (d.value, d.time, d.derivative, d.primed) == (5.5, 2.5, 1.0, True)


def test_an_angular_difference_is_wrapped_and_a_plain_one_is_not():
    """e_θ's derivative across ±π is the short way round; e_y's is the plain difference."""
    a = differentiate(Differentiator(), math.pi - 0.25, 2.0, BIN_TAU, BIN_MAX_DT, angular=True)
    a = differentiate(a, -math.pi + 0.25, 2.0 + BIN_DT, BIN_TAU, BIN_MAX_DT, angular=True)  # +0.5 rad the short way
    assert a.derivative == pytest.approx(0.25 * 0.5 / BIN_DT)
    b = differentiate(Differentiator(), 0.25, 2.0, BIN_TAU, BIN_MAX_DT, angular=True)
    b = differentiate(b, 0.75, 2.0 + BIN_DT, BIN_TAU, BIN_MAX_DT, angular=True)  # no wrap needed: the plain difference
    assert b.derivative == pytest.approx(0.25 * 0.5 / BIN_DT)
    p = differentiate(Differentiator(), 3.0, 2.0, BIN_TAU, BIN_MAX_DT)
    p = differentiate(p, -3.0, 2.0 + BIN_DT, BIN_TAU, BIN_MAX_DT)  # default: not angular, -6 m in 1/8 s
    assert p.derivative == 0.25 * -6.0 / BIN_DT


def test_gains_from_the_config_keep_each_gain_in_its_place():
    g = Gains.from_config(SimpleNamespace(k1=0.5, a1=2.0, a2=3.0, a3=5.0, a4=7.0))
    assert g == Gains(k1=0.5, a1=2.0, a2=3.0, a3=5.0, a4=7.0)


def test_the_guidance_law_term_by_term():
    """Thesis eq. 2.3: T_h = K1 · (a1·e_y + a2·ė_y + a3·e_θ + a4·ė_θ), each term K1·a·error."""
    g = Gains(k1=0.5, a1=2.0, a2=3.0, a3=5.0, a4=7.0)
    terms = guidance_terms(g, 4.0, 8.0, 0.25, 2.0)
    assert (terms.lateral, terms.lateral_rate, terms.heading, terms.heading_rate) == (4.0, 12.0, 0.625, 7.0)
    assert terms.total == 23.625
