"""The guidance law and its derivative filter (guidance.py, docs/design.md "Where each rule lives":
"guidance law, derivative filter"), held exactly where mutation testing (tools/mutation) found
them untested. The times and values are binary fractions, so every expected figure is exact."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from hgs_runtime.core.guidance import Differentiator, Gains, differentiate, guidance_terms

TAU = 0.375  # s
MAX_DT = 0.25  # s
DT = 0.125  # s: alpha = DT / (TAU + DT) = 0.25


def test_a_fresh_filter_has_no_sample_and_a_zero_derivative():
    """Before the first vehicle sample the guidance reads a zero derivative."""
    d = Differentiator()
    assert d.primed is False and d.derivative == 0.0


def test_the_first_sample_primes_the_filter_whenever_it_comes():
    """The first sample is taken as it is, with a zero derivative, at any time (not
    differentiated against a sample at t = 0)."""
    for t in (0.0625, 0.5, 7.0):
        d = differentiate(Differentiator(), 3.0, t, TAU, MAX_DT)
        assert (d.value, d.time, d.derivative, d.primed) == (3.0, t, 0.0, True)


def test_the_filtered_difference_exactly():
    """derivative += alpha · (raw - derivative), raw = Δvalue / Δt, alpha = Δt / (tau + Δt)."""
    d = differentiate(Differentiator(), 1.0, 2.0, TAU, MAX_DT)
    d = differentiate(d, 1.5, 2.0 + DT, TAU, MAX_DT)  # raw 4, alpha 0.25
    assert (d.value, d.time, d.derivative, d.primed) == (1.5, 2.125, 1.0, True)
    d = differentiate(d, 1.75, 2.0 + 2 * DT, TAU, MAX_DT)  # raw 2: 1 + 0.25 · (2 - 1)
    assert (d.value, d.time, d.derivative, d.primed) == (1.75, 2.25, 1.25, True)
    d = differentiate(d, 1.5, 2.0 + 3 * DT, TAU, MAX_DT)  # raw -2: 1.25 + 0.25 · (-2 - 1.25)
    assert d.derivative == 0.4375


def test_a_sample_at_the_same_time_changes_nothing():
    """No time between two samples: the filter keeps its state (no division by zero)."""
    d = differentiate(differentiate(Differentiator(), 1.0, 2.0, TAU, MAX_DT), 1.5, 2.125, TAU, MAX_DT)
    assert differentiate(d, 9.0, 2.125, TAU, MAX_DT) is d
    assert differentiate(d, 9.0, 2.0, TAU, MAX_DT) is d  # an older sample likewise


def test_a_gap_of_exactly_max_dt_is_still_differentiated_and_a_longer_one_restarts():
    """"A gap longer than max_dt restarts the filter with a zero derivative"."""
    start = differentiate(Differentiator(), 1.0, 2.0, TAU, MAX_DT)
    d = differentiate(start, 2.0, 2.0 + MAX_DT, TAU, MAX_DT)  # raw 4, alpha 0.25 / 0.625 = 0.4
    assert d.derivative == pytest.approx(1.6) and d.primed
    d = differentiate(d, 2.5, 2.25 + DT, TAU, MAX_DT)  # the filter runs on after the edge
    assert d.derivative == pytest.approx(1.6 + 0.25 * (4.0 - 1.6))
    late = differentiate(start, 5.0, 2.0 + MAX_DT + DT, TAU, MAX_DT)
    assert (late.value, late.time, late.derivative, late.primed) == (5.0, 2.375, 0.0, True)
    d = differentiate(late, 5.5, 2.5, TAU, MAX_DT)  # differentiated against the restart's sample
    assert (d.value, d.time, d.derivative, d.primed) == (5.5, 2.5, 1.0, True)


def test_an_angular_difference_is_wrapped_and_a_plain_one_is_not():
    """e_θ's derivative across ±π is the short way round; e_y's is the plain difference."""
    a = differentiate(Differentiator(), math.pi - 0.25, 2.0, TAU, MAX_DT, angular=True)
    a = differentiate(a, -math.pi + 0.25, 2.0 + DT, TAU, MAX_DT, angular=True)  # +0.5 rad the short way
    assert a.derivative == pytest.approx(0.25 * 0.5 / DT)
    b = differentiate(Differentiator(), 0.25, 2.0, TAU, MAX_DT, angular=True)
    b = differentiate(b, 0.75, 2.0 + DT, TAU, MAX_DT, angular=True)  # no wrap needed: the plain difference
    assert b.derivative == pytest.approx(0.25 * 0.5 / DT)
    p = differentiate(Differentiator(), 3.0, 2.0, TAU, MAX_DT)
    p = differentiate(p, -3.0, 2.0 + DT, TAU, MAX_DT)  # default: not angular, -6 m in 1/8 s
    assert p.derivative == 0.25 * -6.0 / DT


def test_gains_from_the_config_keep_each_gain_in_its_place():
    g = Gains.from_config(SimpleNamespace(k1=0.5, a1=2.0, a2=3.0, a3=5.0, a4=7.0))
    assert g == Gains(k1=0.5, a1=2.0, a2=3.0, a3=5.0, a4=7.0)


def test_the_guidance_law_term_by_term():
    """Thesis eq. 2.3: T_h = K1 · (a1·e_y + a2·ė_y + a3·e_θ + a4·ė_θ), each term K1·a·error."""
    g = Gains(k1=0.5, a1=2.0, a2=3.0, a3=5.0, a4=7.0)
    terms = guidance_terms(g, 4.0, 8.0, 0.25, 2.0)
    assert (terms.lateral, terms.lateral_rate, terms.heading, terms.heading_rate) == (4.0, 12.0, 0.625, 7.0)
    assert terms.total == 23.625
