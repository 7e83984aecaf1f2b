"""The logical signals the runtime needs, by group, with their dimensions and accepted DBC units."""

from __future__ import annotations

from enum import IntEnum

from ..core.conventions import si_factor


class Dim(IntEnum):
    NONE = 0
    LENGTH = 1
    ANGLE = 2
    ANGULAR_RATE = 3
    SPEED = 4
    TORQUE = 5


# the DBC unit strings (lower case, as si_factor reads them) a signal of each dimension may carry
DIM_UNITS: dict[Dim, tuple[str, ...]] = {
    Dim.NONE: ("", "-"),
    Dim.LENGTH: ("m", "mm", "cm", "km"),
    Dim.ANGLE: ("rad", "mrad", "deg", "°"),
    Dim.ANGULAR_RATE: ("rad/s", "deg/s", "°/s"),
    Dim.SPEED: ("m/s", "km/h", "kph"),
    Dim.TORQUE: ("nm", "n·m", "n.m", "n*m"),
}

DIM_NAMES: dict[Dim, str] = {
    Dim.NONE: "dimensionless",
    Dim.LENGTH: "length",
    Dim.ANGLE: "angle",
    Dim.ANGULAR_RATE: "angular rate",
    Dim.SPEED: "speed",
    Dim.TORQUE: "torque",
}

# group -> logical signal -> (dimension, required)
LOGICAL_SIGNALS: dict[str, dict[str, tuple[Dim, bool]]] = {
    "steering": {
        "driver_torque": (Dim.TORQUE, True),
        "wheel_angle": (Dim.ANGLE, True),
        "wheel_rate": (Dim.ANGULAR_RATE, False),
        "motor_torque": (Dim.TORQUE, False),
        "unit_state": (Dim.NONE, False),
    },
    "vehicle": {
        "x": (Dim.LENGTH, True),
        "y": (Dim.LENGTH, True),
        "yaw": (Dim.ANGLE, True),
        "speed": (Dim.SPEED, True),
        "yaw_rate": (Dim.ANGULAR_RATE, False),
        "sideslip": (Dim.ANGLE, False),
        "turn_signal": (Dim.NONE, False),
    },
    "command": {
        "torque_request": (Dim.TORQUE, True),
        "enable": (Dim.NONE, False),
        "mode_request": (Dim.NONE, False),  # a unit with a lifecycle: the request it sends (raw)
    },
    "status": {
        "state": (Dim.NONE, False),
        "fault_code": (Dim.NONE, False),
        "e_y": (Dim.LENGTH, False),
        "e_theta": (Dim.ANGLE, False),
        "late_cycles": (Dim.NONE, False),
        "missed_cycles": (Dim.NONE, False),
    },
    "control": {
        "enable_request": (Dim.NONE, False),
        "preset": (Dim.NONE, False),
        "fault_reset": (Dim.NONE, False),
    },
}

REQUIRED_GROUPS = ("steering", "vehicle", "command")
OPTIONAL_GROUPS = ("status", "control")


def unit_factor(dim: Dim, unit: str | None) -> float | None:
    """Factor from a DBC unit to SI for a signal of dimension ``dim``; None when the unit
    is not one of that dimension (``None`` and ``""`` are the dimensionless unit)."""
    if (unit or "").strip().lower() not in DIM_UNITS[dim]:
        return None
    return si_factor(unit)
