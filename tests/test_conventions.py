"""Units and sign conventions (hgs_runtime.core.conventions)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgs_runtime.core import conventions as cv

PI = math.pi


def _same_direction(a: float, b: float, tol: float = 1e-9) -> bool:
    """True when two angles point the same way (independent of any wrapping code)."""
    return math.hypot(math.cos(a) - math.cos(b), math.sin(a) - math.sin(b)) <= tol


# ---------------------------------------------------------------------------
# wrap_angle


@pytest.mark.parametrize(
    "angle, expected",
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (-1.0, -1.0),
        (PI, PI),  # the upper end is included
        (-PI, PI),  # ... the lower end is not: -pi maps onto +pi
        (3 * PI, PI),
        (-3 * PI, PI),
        (2 * PI, 0.0),
        (-2 * PI, 0.0),
        (PI / 2 + 2 * PI, PI / 2),
        (-PI / 2 - 4 * PI, -PI / 2),
        (1.5 * PI, -0.5 * PI),
        (-1.5 * PI, 0.5 * PI),
    ],
)
def test_wrap_angle_known_values(angle, expected):
    assert cv.wrap_angle(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_exact_pi_bounds():
    assert cv.wrap_angle(PI) == PI
    assert cv.wrap_angle(-PI) == PI
    assert cv.wrap_angle(PI) > -PI
    # just inside either end stays where it is
    inside_low = math.nextafter(-PI, 0.0)
    assert cv.wrap_angle(inside_low) == pytest.approx(inside_low, abs=1e-15)
    assert -PI < cv.wrap_angle(inside_low) < 0.0
    inside_high = math.nextafter(PI, 0.0)
    assert 0.0 < cv.wrap_angle(inside_high) <= PI


@given(st.floats(min_value=-PI, max_value=PI, exclude_min=True))
def test_wrap_angle_leaves_an_angle_inside_the_interval_exactly_as_it_is(a):
    assert cv.wrap_angle(a) == a
    assert math.copysign(1.0, cv.wrap_angle(a)) == math.copysign(1.0, a)  # -0.0 stays -0.0


def test_wrap_angle_returns_a_python_float_for_an_int_or_numpy_angle():
    import numpy as np

    for a in (1, True, np.float64(0.5), np.float32(0.25), np.int64(-2)):
        w = cv.wrap_angle(a)
        assert type(w) is float and w == float(a)


def test_wrap_angle_of_nan_and_infinities_is_nan():
    for a in (math.nan, math.inf, -math.inf):
        assert math.isnan(cv.wrap_angle(a))


@given(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True))
def test_is_finite_agrees_with_math_isfinite(x):
    assert cv.is_finite(x) is math.isfinite(x)


@pytest.mark.parametrize("x", [0.0, -0.0, 5e-324, -5e-324, 1.7976931348623157e308,
                               -1.7976931348623157e308, math.inf, -math.inf, math.nan, -math.nan])
def test_is_finite_at_the_edges(x):
    assert cv.is_finite(x) is math.isfinite(x)


@pytest.mark.parametrize("k", [1, 2, 3, 7, 10, 100, 1001, 10**5, 10**6])
def test_wrap_angle_large_multiples(k):
    for base in (0.0, 0.3, -0.3, PI / 2, -PI / 2, 3.0, -3.0):
        for sign in (1, -1):
            a = base + sign * k * 2 * PI
            w = cv.wrap_angle(a)
            assert -PI < w <= PI
            # the float error of k*2*pi grows with k
            assert _same_direction(w, base, tol=1e-15 * k * 50 + 1e-12)
    for k_odd in (2 * k - 1, -(2 * k - 1)):
        w = cv.wrap_angle(k_odd * PI)
        assert -PI < w <= PI
        assert abs(abs(w) - PI) < 1e-15 * k * 50 + 1e-12


@settings(max_examples=400)
@given(st.floats(min_value=-1e7, max_value=1e7, allow_nan=False))
def test_wrap_angle_range_and_equivalence(angle):
    w = cv.wrap_angle(angle)
    assert -PI < w <= PI
    assert _same_direction(w, angle, tol=1e-8)


@settings(max_examples=200)
@given(st.floats(min_value=-PI, max_value=PI, exclude_min=True))
def test_wrap_angle_identity_inside_range(angle):
    assert cv.wrap_angle(angle) == pytest.approx(angle, abs=1e-15)


@settings(max_examples=200)
@given(st.floats(min_value=-1e4, max_value=1e4, allow_nan=False))
def test_wrap_angle_idempotent(angle):
    w = cv.wrap_angle(angle)
    assert cv.wrap_angle(w) == pytest.approx(w, abs=1e-15)


# ---------------------------------------------------------------------------
# sign helpers


def test_lateral_error_sign():
    # near point 0.4 m to the right of the centreline (offset negative):
    # the centreline lies to the left, so e_y is positive (asks for a left torque)
    assert cv.lateral_error_from_offset(-0.4) == pytest.approx(0.4)
    assert cv.lateral_error_from_offset(0.25) == pytest.approx(-0.25)
    assert cv.lateral_error_from_offset(0.0) == 0.0


def test_heading_error_sign_and_wrap():
    # lane ahead turns left of the movement direction: positive
    assert cv.heading_error(0.1, 0.0) == pytest.approx(0.1)
    assert cv.heading_error(0.0, 0.1) == pytest.approx(-0.1)
    # across the +-pi seam the short way round is taken
    assert cv.heading_error(-PI + 0.05, PI - 0.05) == pytest.approx(0.1)
    assert cv.heading_error(PI - 0.05, -PI + 0.05) == pytest.approx(-0.1)
    # exactly opposite: +pi, never -pi
    assert cv.heading_error(0.0, PI) == pytest.approx(PI)
    assert cv.heading_error(PI, 0.0) == pytest.approx(PI)


@settings(max_examples=200)
@given(
    st.floats(min_value=-50, max_value=50, allow_nan=False),
    st.floats(min_value=-50, max_value=50, allow_nan=False),
)
def test_heading_error_antisymmetric_and_in_range(a, b):
    e = cv.heading_error(a, b)
    assert -PI < e <= PI
    assert _same_direction(e, a - b, tol=1e-9)
    if abs(abs(e) - PI) > 1e-9:
        assert cv.heading_error(b, a) == pytest.approx(-e, abs=1e-9)


# ---------------------------------------------------------------------------
# unit factors


def test_unit_constants():
    assert cv.DEG == pytest.approx(PI / 180.0)
    assert 180 * cv.DEG == pytest.approx(PI)
    assert cv.KMH == pytest.approx(1 / 3.6)
    assert cv.TWO_PI == pytest.approx(2 * PI)


def test_conversion_helpers():
    assert cv.deg_to_rad(180.0) == pytest.approx(PI)
    assert cv.deg_to_rad(-90.0) == pytest.approx(-PI / 2)
    assert cv.rad_to_deg(PI / 4) == pytest.approx(45.0)
    assert cv.kmh_to_mps(36.0) == pytest.approx(10.0)
    assert cv.kmh_to_mps(100.0) == pytest.approx(27.7777777778)
    assert cv.mps_to_kmh(10.0) == pytest.approx(36.0)


@settings(max_examples=100)
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_conversion_round_trips(x):
    assert cv.rad_to_deg(cv.deg_to_rad(x)) == pytest.approx(x, rel=1e-12, abs=1e-12)
    assert cv.mps_to_kmh(cv.kmh_to_mps(x)) == pytest.approx(x, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(
    "unit, factor",
    [
        ("", 1.0),
        ("-", 1.0),
        ("m", 1.0),
        ("mm", 0.001),
        ("cm", 0.01),
        ("km", 1000.0),
        ("rad", 1.0),
        ("mrad", 0.001),
        ("deg", PI / 180),
        ("°", PI / 180),
        ("rad/s", 1.0),
        ("deg/s", PI / 180),
        ("°/s", PI / 180),
        ("m/s", 1.0),
        ("km/h", 1 / 3.6),
        ("kph", 1 / 3.6),
        ("Nm", 1.0),
        ("N·m", 1.0),
        ("N.m", 1.0),
        ("N*m", 1.0),
        ("s", 1.0),
        ("ms", 0.001),
    ],
)
def test_si_factor_known_units(unit, factor):
    assert cv.si_factor(unit) == pytest.approx(factor, rel=1e-12)


def test_si_factor_case_and_whitespace():
    assert cv.si_factor("  NM ") == 1.0
    assert cv.si_factor("DEG") == pytest.approx(PI / 180)
    assert cv.si_factor(" Km/H") == pytest.approx(1 / 3.6)
    assert cv.si_factor(None) == 1.0  # no unit: dimensionless


@pytest.mark.parametrize("unit", ["furlong", "N", "rpm", "inch", "m/s^2", "V"])
def test_si_factor_unknown_is_none(unit):
    assert cv.si_factor(unit) is None
