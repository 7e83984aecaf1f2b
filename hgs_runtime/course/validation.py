"""CourseError and the checks of course values, shared by the Python API and the file loader.

The values are checked as every file's are (:mod:`hgs_runtime.values`), so a
course's numbers follow the same rules as every other file's: ``1e3`` is a number, NaN is
refused, and infinity only where it means something (``.inf`` for a radius or an offset).
"""

from __future__ import annotations

from typing import Any

from ..values import ConfigError, integer, number, string


class CourseError(ConfigError):
    """A course definition or file is invalid: names the file, the key path and what was
    expected, e.g. ``study1.yaml: segments[3].radius_m: expected a positive number, got -5``.

    A ``ConfigError`` (and a ``ValueError``); ``file``, ``key``, ``expected`` and ``got`` are
    attributes. An error about a whole file names only the file, one from the Python API
    (no file) only the key.
    """

    top_level = ""
    no_file = ""


# the ranges of :func:`check_number`'s kinds, as hgs_runtime.values.number takes them
_KINDS: dict[str, dict[str, Any]] = {
    "number": {},
    "positive": {"lo": 0.0, "lo_open": True},
    "nonnegative": {"lo": 0.0},
}


def check_number(v: Any, key: str, file: str | None, *, kind: str = "number", allow_inf: bool = False) -> float:
    """``v`` as a float: kind ``"number"``, ``"positive"`` or ``"nonnegative"``; finite unless
    ``allow_inf`` (then ``inf`` is allowed, still never NaN)."""
    return number(v, file, key, CourseError, allow_inf=allow_inf, **_KINDS[kind])


def integer_words(lo: int, hi: int | None = None) -> str:
    return f"an integer >= {lo}" if hi is None else f"an integer from {lo} to {hi}"


def check_int(v: Any, key: str, file: str | None, lo: int, hi: int | None = None) -> int:
    """``v`` when it is an integer from ``lo`` (to ``hi``)."""
    return integer(v, file, key, CourseError, lo=lo, hi=hi, expected=integer_words(lo, hi))


def check_str(v: Any, key: str, file: str | None) -> str:
    return string(v, file, key, CourseError)
