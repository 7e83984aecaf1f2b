"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Units and sign conventions, written once.

Inside hgs_runtime every quantity is SI: metres, radians, seconds, newton-metres.
Degrees, millimetres and km/h appear only at the edges (config files, DBC signals,
printed summaries) and are converted with the helpers below.

Signs follow ISO 8855:

* x forward, y to the left, z up; yaw (heading) is measured from the x axis,
  positive counter-clockwise, i.e. to the left.
* Steering-wheel angle and front-wheel angle are positive to the left.
* A positive torque on the steering wheel steers to the left.
* A lateral offset from the lane centreline is positive when the point lies to the
  left of the centreline (looking along the direction of travel).
* Curvature is positive for a left-hand bend.

Lane errors (``e_y``, ``e_theta``) are defined so that the guidance gains are
positive: a positive error asks for a positive (leftward) torque.

* ``e_y = -lateral_offset(near point)``: the signed distance *from* the predicted
  near point *to* the centreline, positive when the centreline lies to the left.
* ``e_theta = wrap(tangent heading of the centreline at the far point - movement
  direction)``: positive when the lane ahead turns left of where the vehicle moves.
"""

from __future__ import annotations

import math
from typing import Final

PI: Final = math.pi
TWO_PI: Final = 2.0 * math.pi

DEG: Final = math.pi / 180.0
"""One degree in radians."""

KMH: Final = 1000.0 / 3600.0
"""One km/h in m/s."""


def deg_to_rad(deg: float) -> float:
    return deg * DEG


def rad_to_deg(rad: float) -> float:
    return rad / DEG


def kmh_to_mps(kmh: float) -> float:
    return kmh * KMH


def mps_to_kmh(mps: float) -> float:
    return mps / KMH


def is_finite(x: float) -> bool:
    """``math.isfinite`` for a float, in arithmetic the compiled build keeps native
    (``x - x`` is 0 exactly for every finite ``x``, NaN for NaN and the infinities)."""
    return x - x == 0.0


def wrap_angle(angle: float) -> float:
    """Wrap an angle in radians to the half-open interval (-pi, pi]; one inside it is
    returned as it is, NaN or an infinity as NaN."""
    if -PI < angle <= PI:
        return float(angle)  # (a float, as fmod gives: an int or numpy scalar as Python runs it)
    if not angle - angle == 0.0:
        return math.nan
    a = math.fmod(angle + PI, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - PI


def lateral_error_from_offset(lateral_offset: float) -> float:
    """``e_y`` from the signed lateral offset of the near point (left positive)."""
    return -lateral_offset


def heading_error(path_heading: float, movement_direction: float) -> float:
    """``e_theta``: path tangent heading minus movement direction, wrapped."""
    return wrap_angle(path_heading - movement_direction)


# Unit strings a DBC may use for a signal, and the factor that turns them into SI.
# Keys are compared case-insensitively with surrounding whitespace removed.
UNIT_TO_SI: Final[dict[str, float]] = {
    "": 1.0,
    "-": 1.0,
    "m": 1.0,
    "mm": 1e-3,
    "cm": 1e-2,
    "km": 1e3,
    "rad": 1.0,
    "mrad": 1e-3,
    "deg": DEG,
    "°": DEG,
    "rad/s": 1.0,
    "deg/s": DEG,
    "°/s": DEG,
    "m/s": 1.0,
    "km/h": KMH,
    "kph": KMH,
    "nm": 1.0,
    "n·m": 1.0,
    "n.m": 1.0,
    "n*m": 1.0,
    "s": 1.0,
    "ms": 1e-3,
}


def si_factor(unit: str | None) -> float | None:
    """Factor from a DBC unit string to SI, or None when the unit is unknown."""
    key = (unit or "").strip().lower()
    return UNIT_TO_SI.get(key)
