"""How a value from outside is judged, and how an error about it is worded.

Every file of the project (config, presets, unit profiles, courses, plant and driver
parameters) and every argument (``--set key=value``) is checked with these functions, so a
mistake reads the same wherever it is made::

    FILE: key.path: expected WHAT, got WHAT          (ConfigError(file, key, expected, got))
    FILE: key.path: PROBLEM (expected WHAT)          (ConfigError(..., problem=...): a missing key)
    FILE: line N: key.path: expected ..., got ...    (a duplicate key)

Nothing here reads a file or parses YAML (:mod:`hgs_runtime.configuration.yamlfile` does), so
the course's Python API and the integrity schemes word their errors the same way without
importing the loader. Finite numbers: where a finite number is expected, NaN and the
infinities are refused with a message that says so, whether a file writes them
``.nan``/``.inf`` or ``nan``/``inf``.
"""

from __future__ import annotations

import math
import numbers
import re
from pathlib import Path
from typing import Any, ClassVar, Iterable, Mapping, Self


class _Nothing:
    """The "no value given" marker (a value of None is null)."""

    def __repr__(self) -> str:
        return "NOTHING"


NOTHING: Any = _Nothing()


class Description(str):
    """What was found, already in words: printed as it is, not as a value (``got an unknown key``)."""


def describe(value: Any) -> str:
    """A found value as an error message shows it."""
    if isinstance(value, Description):
        return str(value)
    if value is None:
        return "null"
    if isinstance(value, float) and value != value:
        return "nan (not a number)"
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10 ** 40:
        return f"an integer of {len(str(abs(value)))} digits"
    if isinstance(value, (dict, list)):
        text = repr(value)
        if len(text) <= 40:
            return text
        return f"a mapping of {len(value)} keys" if isinstance(value, dict) else f"a list of {len(value)} items"
    return repr(value)


class ConfigError(ValueError):
    """A file (or an argument) does not say what it must: names the file, the key and what was
    expected (and what was found).

    ``file``, ``key``, ``expected``, ``got`` (None when not given), ``problem`` and ``line`` are
    also attributes. Subclasses name their kind of file (``CourseError``, ``PlantConfigError``)
    and may label the top level and a missing file differently.
    """

    top_level: ClassVar[str] = "<top level>"  # the key of an error about the whole file
    no_file: ClassVar[str] = "<config>"  # the file of an error without one (a mapping from code)

    def __init__(self, file: str | Path | None, key: str | None, expected: str = "", got: Any = NOTHING, *,
                 problem: str = "", line: int | None = None):
        self.file = str(file) if file is not None else self.no_file
        self.key = key or self.top_level
        self.expected = expected
        self.got = None if got is NOTHING else got
        self._got = got
        self.problem = problem
        self.line = line
        super().__init__(self._message())

    def _message(self) -> str:
        if self.problem:
            text = self.problem + (f" (expected {self.expected})" if self.expected else "")
        else:
            text = f"expected {self.expected}"
        if self._got is not NOTHING:
            text += f", got {describe(self._got)}"
        where = (self.file, f"line {self.line}" if self.line else "", self.key)
        return ": ".join(p for p in (*where, text) if p)

    def restated(self, **changes: Any) -> Self:
        """The same error (same class) with some of its parts changed, e.g. ``key=`` or ``expected=``."""
        parts = {"file": self.file, "key": self.key, "expected": self.expected, "got": self._got,
                 "problem": self.problem, "line": self.line}
        parts.update(changes)
        return type(self)(parts.pop("file"), parts.pop("key"), parts.pop("expected"), parts.pop("got"), **parts)


ErrorType = type[ConfigError]


def join_key(prefix: str, key: Any) -> str:
    """The key path of mapping key ``key`` inside ``prefix``: ``a.b`` (``b`` at the top level)."""
    return f"{prefix}.{key}" if prefix else str(key)


def item_key(prefix: str, index: int) -> str:
    """The key path of list item ``index`` inside ``prefix``: ``a[3]``."""
    return f"{prefix}[{index}]"


# a NaN or an infinity spelled as a word (YAML reads ``nan`` and ``inf`` as strings)
_NONFINITE_WORD = re.compile(r"[-+]?\.?(?:nan|inf|infinity)", re.I)


def _fmt(v: float) -> str:
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:g}"


def number_text(lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, hi_open: bool = False, *,
                finite: bool = False, allow_inf: bool = False) -> str:
    """How :func:`number` words the numbers it takes: ``a number``, ``a positive number``,
    ``a number in (0, 100]``, ``a number >= 2``; ``finite`` words a refused NaN or infinity."""
    adjective, where = "", ""
    if lo == 0.0 and hi == math.inf:
        adjective = "positive " if lo_open else "non-negative "
    elif lo > -math.inf and hi < math.inf:
        where = f" in {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}"
    elif lo > -math.inf:
        where = f" {'>' if lo_open else '>='} {_fmt(lo)}"
    elif hi < math.inf:
        where = f" {'<' if hi_open else '<='} {_fmt(hi)}"
    if finite:
        text = f"a finite {adjective}number{where}"
        return text if adjective or where else text + " (not NaN or infinite)"
    return f"a {adjective}number{where}" + (" or .inf" if allow_inf else "")


def is_number(value: Any) -> bool:
    """A real number (int, float, numpy's), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _as_float(value: Any) -> float:
    try:
        return float(value)
    except OverflowError:  # an integer beyond the float range
        return math.inf if value > 0 else -math.inf


def number(value: Any, file: str | Path | None, key: str, error: ErrorType = ConfigError, *,
           lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, hi_open: bool = False,
           allow_inf: bool = False) -> float:
    """``value`` as a float when it is a number in the range: finite unless ``allow_inf``
    (NaN never), within ``lo``..``hi`` (open ends excluded)."""
    expected = number_text(lo, hi, lo_open, hi_open, allow_inf=allow_inf)
    finite = number_text(lo, hi, lo_open, hi_open, finite=True)
    if not is_number(value):
        spelled_nonfinite = isinstance(value, str) and _NONFINITE_WORD.fullmatch(value.strip())
        raise error(file, key, finite if spelled_nonfinite and not allow_inf else expected, value)
    x = _as_float(value)
    if x != x or (not allow_inf and math.isinf(x)):
        raise error(file, key, expected if allow_inf else finite, value)
    low_ok = x > lo if lo_open else x >= lo
    high_ok = x < hi if hi_open else x <= hi
    if not (low_ok and high_ok):
        raise error(file, key, expected, value)
    return x


def integer_text(lo: int | None = None, hi: int | None = None) -> str:
    """How :func:`integer` words the integers it takes: ``an integer in [1, 100]``, ``an integer >= 1``."""
    if lo is not None and hi is not None:
        return f"an integer in [{lo}, {hi}]"
    if lo is not None:
        return f"an integer >= {lo}"
    return "an integer" if hi is None else f"an integer <= {hi}"


def integer(value: Any, file: str | Path | None, key: str, error: ErrorType = ConfigError, *,
            lo: int | None = None, hi: int | None = None, expected: str = "") -> int:
    """``value`` when it is an integer (not a bool, not a float) within ``lo``..``hi``;
    ``expected`` words it otherwise than :func:`integer_text`."""
    expected = expected or integer_text(lo, hi)
    if not isinstance(value, numbers.Integral) or isinstance(value, bool):
        raise error(file, key, expected, value)
    v = int(value)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise error(file, key, expected, value)
    return v


def boolean(value: Any, file: str | Path | None, key: str, error: ErrorType = ConfigError) -> bool:
    if not isinstance(value, bool):
        raise error(file, key, "true or false", value)
    return value


def string(value: Any, file: str | Path | None, key: str, error: ErrorType = ConfigError) -> str:
    if not isinstance(value, str):
        raise error(file, key, "a string", value)
    return value


def choice_text(options: Iterable[Any]) -> str:
    opts = [repr(o) for o in options]
    return " or ".join(opts) if len(opts) <= 2 else "one of " + ", ".join(opts)


def choice(value: Any, options: Iterable[Any], file: str | Path | None, key: str,
           error: ErrorType = ConfigError) -> Any:
    """``value`` when it is one of ``options``."""
    options = tuple(options)
    if isinstance(value, (dict, list)) or value not in options:
        raise error(file, key, choice_text(options), value)
    return value


def check_keys(data: Mapping, allowed: Iterable[str], file: str | Path | None, prefix: str = "",
               error: ErrorType = ConfigError) -> None:
    """Every key of ``data`` is one of ``allowed`` (named in that order in the error)."""
    allowed = list(allowed)
    for k in data:
        if k not in allowed:
            raise error(file, join_key(prefix, k), f"a known key (one of: {', '.join(allowed)})",
                        Description("an unknown key"))
