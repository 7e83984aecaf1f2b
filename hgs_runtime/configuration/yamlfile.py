"""Reading YAML files: one strict loader for every file of the project.

The config files, presets, unit profiles, courses and the plant and driver parameters are all
read here; every value in them is checked, and every error worded, by :mod:`hgs_runtime.values`
(``FILE: key.path: expected WHAT, got WHAT``). :class:`Reader` walks one mapping key by key.

Rules of the loader
-------------------
* **Duplicate keys** are errors naming the file, the line of the second one and the full
  key path (PyYAML itself keeps the last value without a word).
* **Unknown keys** are errors naming the file and the full key path, and listing the keys
  that are known there (:func:`check_keys`, :meth:`Reader.finish`).
* **Numbers are read as people write them.** PyYAML follows YAML 1.1, where ``1e9`` and
  ``1e-3`` (no dot, or an exponent without a sign) are strings, ``010`` is eight and
  ``1:30`` is ninety. Here, as in YAML 1.2 and Python:

  - an integer is decimal digits with an optional sign (``42``, ``-3``, ``+7``, ``010`` is
    ten), or ``0x``/``0o``/``0b`` with hexadecimal, octal or binary digits;
  - a float has a fraction or an exponent or both: ``1.5``, ``.5``, ``5.``, ``-.5``,
    ``+1.5``, ``1e9``, ``1E-3``, ``2.5e+3``; and ``.inf``, ``-.inf``, ``.nan`` as in YAML;
  - digits may be grouped with single underscores between them: ``1_000``, ``0.000_1``
    (YAML 1.1 and Python allow them; ``1__0`` and ``1_`` are not numbers);
  - sexagesimal numbers (``1:30``) are plain strings.

  The same rules apply to ``--set key=value`` (:func:`parse_value`) and to the numbers of a
  course's CSV file (:func:`number_in_text`). A quoted number (``"1e9"``) stays a string.
  An integer field takes only integers: ``2.0`` and ``1e3`` are floats.
* **Finite numbers.** Where a finite number is expected, NaN and the infinities are refused
  with a message that says so ("expected a finite number ..."), whether they are written
  ``.nan``/``.inf`` or ``nan``/``inf`` (which YAML reads as strings).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from ..files import file_text
from ..values import (NOTHING, ConfigError, Description, ErrorType, boolean, check_keys, choice, choice_text, integer,
                      integer_text, item_key, join_key, number, number_text, string)

# ---------------------------------------------------------------------------
# The loader: YAML 1.2 numbers, duplicate keys refused

_INT_TAG = "tag:yaml.org,2002:int"
_FLOAT_TAG = "tag:yaml.org,2002:float"
_MERGE_TAG = "tag:yaml.org,2002:merge"
_DIGITS = r"[0-9]+(?:_[0-9]+)*"
_INT_RE = re.compile(rf"""^(?:[-+]?{_DIGITS}
    |0x[0-9a-fA-F]+(?:_[0-9a-fA-F]+)*|0o[0-7]+(?:_[0-7]+)*|0b[01]+(?:_[01]+)*)$""", re.X)
_FLOAT_RE = re.compile(rf"""^(?:[-+]?(?:{_DIGITS}\.(?:{_DIGITS})?(?:[eE][-+]?[0-9]+)?
    |\.{_DIGITS}(?:[eE][-+]?[0-9]+)?|{_DIGITS}[eE][-+]?[0-9]+)
    |[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""", re.X)


def _int_from_text(text: str) -> int:
    t = text.replace("_", "")
    for prefix, base in (("0x", 16), ("0o", 8), ("0b", 2)):
        if t.startswith(prefix):
            return int(t[2:], base)
    return int(t, 10)


def _float_from_text(text: str) -> float:
    t = text.replace("_", "").lower()
    if t.endswith(".inf"):
        return -math.inf if t.startswith("-") else math.inf
    if t == ".nan":
        return math.nan
    return float(t)


class _Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 numbers (see the module docstring)."""


def _number_resolvers() -> dict[str, list]:
    """SafeLoader's implicit resolvers with its int and float rules replaced by ours."""
    out: dict[str, list] = {}
    for first, rules in yaml.SafeLoader.yaml_implicit_resolvers.items():
        out[first] = [(tag, rx) for tag, rx in rules if tag not in (_INT_TAG, _FLOAT_TAG)]
    for first in "-+0123456789":
        out.setdefault(first, []).insert(0, (_INT_TAG, _INT_RE))
    for first in "-+0123456789.":
        out.setdefault(first, []).insert(1 if first != "." else 0, (_FLOAT_TAG, _FLOAT_RE))
    return out


_Loader.yaml_implicit_resolvers = _number_resolvers()
_Loader.add_constructor(_INT_TAG, lambda loader, node: _int_from_text(loader.construct_scalar(node)))
_Loader.add_constructor(_FLOAT_TAG, lambda loader, node: _float_from_text(loader.construct_scalar(node)))


def scalar_number(text: str) -> int | float | None:
    """The number a plain YAML scalar ``text`` is (the loader's rules), or None."""
    t = text.strip()
    if _INT_RE.match(t):
        return _int_from_text(t)
    if _FLOAT_RE.match(t):
        return _float_from_text(t)
    return None


def _refuse_duplicates(loader: Any, node: Any, path: str, file: str, error: ErrorType, seen: set[int]) -> None:
    """Walk the composed document: a key twice in one mapping is an error (with both lines)."""
    if id(node) in seen:  # an alias of a node already walked
        return
    seen.add(id(node))
    if isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _refuse_duplicates(loader, item, item_key(path, i), file, error, seen)
        return
    if not isinstance(node, yaml.MappingNode):
        return
    first_line: dict[Any, int] = {}
    for key_node, value_node in node.value:
        if key_node.tag == _MERGE_TAG or not isinstance(key_node, yaml.ScalarNode):
            continue
        key = loader.construct_object(key_node)
        sub = join_key(path, key)
        line = key_node.start_mark.line + 1
        if key in first_line:
            raise error(file, sub, "each key once", Description(
                f"duplicate key {key!r} (first on line {first_line[key]})"), line=line)
        first_line[key] = line
        _refuse_duplicates(loader, value_node, sub, file, error, seen)


def parse_yaml(text: str, file: str | Path, error: ErrorType = ConfigError, key: str = "") -> Any:
    """The value of YAML ``text`` (None for an empty one); ``file`` and ``key`` name it in errors."""
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _refuse_duplicates(loader, node, key, str(file), error, set())
        return loader.construct_document(node)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e)
        raise error(file, key, f"valid YAML{where}", Description(f"invalid YAML: {problem}")) from None
    finally:
        loader.dispose()


def parse_value(text: str, file: str, key: str, error: ErrorType = ConfigError) -> Any:
    """One value written on a command line (``--set key=value``), read as in a file."""
    return parse_yaml(text, file, error, key)


def read_yaml(path: str | Path, error: ErrorType = ConfigError) -> Any:
    """The value of a YAML file (None for an empty one)."""
    path = Path(path)
    try:
        text = file_text(path)
    except FileNotFoundError:
        raise error(path, "", "an existing file", Description("file not found")) from None
    except UnicodeDecodeError as e:
        raise error(path, "", "a UTF-8 text file", Description(f"undecodable bytes ({e.reason})")) from None
    except OSError as e:
        raise error(path, "", "a readable file", Description(e.strerror or str(e))) from None
    return parse_yaml(text, path, error)


def read_mapping(path: str | Path, error: ErrorType = ConfigError) -> dict:
    """A YAML file whose top level is a mapping (an empty file is an empty one)."""
    data = read_yaml(path, error)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise error(path, "", "a mapping at the top level", type(data).__name__)
    return data


# ---------------------------------------------------------------------------
# Numbers in plain text


def number_in_text(text: str, file: str | Path | None, key: str, error: ErrorType = ConfigError,
                   **limits: Any) -> float:
    """A number written as plain text (a CSV cell), read by the loader's rules, as :func:`number`."""
    found = scalar_number(text)
    return number(text.strip() if found is None else found, file, key, error, **limits)


# ---------------------------------------------------------------------------
# A mapping read key by key


class Reader:
    """One mapping of a file, read key by key, every value checked as it is taken.

    Each ``take_*`` names a key of the schema (so do :meth:`has`, :meth:`section` and
    :meth:`only`); :meth:`finish` then refuses any key that none of them named. Key paths in
    errors are dotted from the file's top level (``vehicle.mass_kg``, ``segments[2].turn``).
    """

    def __init__(self, file: str | Path, data: Any, error: ErrorType = ConfigError, prefix: str = ""):
        self.file = str(file) if file is not None else None  # None: a mapping from no file
        self.error = error
        self.prefix = prefix
        if not isinstance(data, Mapping):
            raise error(file, prefix, "a mapping of keys to values", data)
        for k in data:
            if not isinstance(k, str):
                raise error(file, join_key(prefix, k), "a string key", k)
        self._data = dict(data)
        self._known: list[str] = []

    @classmethod
    def from_file(cls, path: str | Path, error: ErrorType = ConfigError) -> "Reader":
        return cls(path, read_mapping(path, error), error)

    def path(self, key: str) -> str:
        """The key path of ``key`` of this mapping (``""``: of the mapping itself)."""
        return join_key(self.prefix, key) if key else self.prefix

    def _name(self, key: str) -> None:
        if key not in self._known:
            self._known.append(key)

    def has(self, key: str) -> bool:
        self._name(key)
        return key in self._data

    def keys(self) -> list[str]:
        """The keys the mapping has (all of them part of the schema)."""
        for k in self._data:
            self._name(k)
        return list(self._data)

    def fail(self, key: str, expected: str = "", got: Any = NOTHING, **kw: Any) -> ConfigError:
        """The error about ``key`` of this mapping, to raise."""
        return self.error(self.file, self.path(key), expected, got, **kw)

    def only(self, keys: Iterable[str]) -> None:
        """Refuse now any key that is not one of ``keys`` (instead of at :meth:`finish`)."""
        keys = list(keys)
        for k in keys:
            self._name(k)
        check_keys(self._data, keys, self.file, self.prefix, self.error)

    def take(self, key: str, expected: str, default: Any = NOTHING) -> Any:
        """The raw value of ``key``; a missing key is ``default``, or an error saying ``expected``."""
        self._name(key)
        if key in self._data:
            return self._data[key]
        if default is NOTHING:
            raise self.fail(key, expected, problem="missing required key")
        return default

    def _absent(self, key: str, default: Any) -> bool:
        """``key`` is missing and has a default (which the caller returns)."""
        self._name(key)
        return key not in self._data and default is not NOTHING

    def section(self, key: str, default: Any = NOTHING) -> "Reader":
        """The mapping under ``key`` (``default`` when it is missing, if given)."""
        if self._absent(key, default):
            return default
        if key not in self._data:
            raise self.fail(key, "a mapping", problem="missing required section")
        return Reader(self.file, self._data[key], self.error, self.path(key))

    def items(self, key: str, *, non_empty: bool = False, default: Any = NOTHING) -> list["Reader"]:
        """The mappings of the list under ``key``, each a :class:`Reader`."""
        if self._absent(key, default):
            return default
        what = "a non-empty list of mappings" if non_empty else "a list of mappings"
        value = self.take(key, what)
        if not isinstance(value, list) or (non_empty and not value):
            raise self.fail(key, what, value)
        return [Reader(self.file, v, self.error, item_key(self.path(key), i)) for i, v in enumerate(value)]

    def take_number(self, key: str, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
                    hi_open: bool = False, allow_none: bool = False, allow_inf: bool = False,
                    default: Any = NOTHING) -> float | None:
        """A number in ``lo``..``hi`` (see :func:`number`); null too with ``allow_none``."""
        if self._absent(key, default):
            return default
        or_null = " or null" if allow_none else ""
        value = self.take(key, number_text(lo, hi, lo_open, hi_open, allow_inf=allow_inf) + or_null)
        if value is None and allow_none:
            return None
        try:
            return number(value, self.file, self.path(key), self.error, lo=lo, hi=hi, lo_open=lo_open,
                          hi_open=hi_open, allow_inf=allow_inf)
        except ConfigError as e:
            raise e.restated(expected=e.expected + or_null) from None

    def take_float(self, key: str, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
                   hi_open: bool = False, allow_inf: bool = False, default: Any = NOTHING) -> float:
        """A number that is never null (:meth:`take_number`)."""
        v = self.take_number(key, lo, hi, lo_open=lo_open, hi_open=hi_open, allow_inf=allow_inf, default=default)
        assert v is not None  # null is refused without allow_none
        return v

    def take_int(self, key: str, lo: int | None = None, hi: int | None = None, *, expected: str = "",
                 default: Any = NOTHING) -> int:
        if self._absent(key, default):
            return default
        expected = expected or integer_text(lo, hi)
        return integer(self.take(key, expected), self.file, self.path(key), self.error, lo=lo, hi=hi,
                       expected=expected)

    def take_bool(self, key: str, default: Any = NOTHING) -> bool:
        if self._absent(key, default):
            return default
        return boolean(self.take(key, "true or false"), self.file, self.path(key), self.error)

    def take_str(self, key: str, default: Any = NOTHING) -> str:
        if self._absent(key, default):
            return default
        return string(self.take(key, "a string"), self.file, self.path(key), self.error)

    def take_choice(self, key: str, options: Iterable[Any], default: Any = NOTHING) -> Any:
        if self._absent(key, default):
            return default
        options = tuple(options)
        return choice(self.take(key, choice_text(options)), options, self.file, self.path(key), self.error)

    def finish(self) -> None:
        """Refuse every key that no ``take_*`` (or :meth:`has`, :meth:`section`) named."""
        check_keys(self._data, self._known, self.file, self.prefix, self.error)
