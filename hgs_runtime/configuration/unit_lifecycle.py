"""The ``lifecycle:`` section of a unit profile, read into the core's :class:`LifecycleConfig`.

What the section means and how the phase drives a unit: :mod:`hgs_runtime.core.lifecycle`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

from ..core.lifecycle import MAX_CODE, LifecycleConfig, Step, code_text
from ..values import ConfigError, Description, integer, item_key, join_key
from .yamlfile import Reader


_KEYS: Final = ("switch_on", "switch_off", "clear_error", "idle", "states", "hold_s", "step_timeout_s",
                "max_restarts")
DEFAULT_HOLD_S: Final = 0.05
DEFAULT_MAX_RESTARTS: Final = 3
_CODE: Final = "an integer in [0, 0xFFFFFFFF]"


def _texts(values: frozenset) -> list[str]:
    return [code_text(v) for v in sorted(values)]


def _code(value: Any, file: str, key: str) -> int:
    return integer(value, file, key, lo=0, hi=MAX_CODE, expected=_CODE)


def _set_text(non_empty: bool) -> str:
    return f"{_CODE} or a {'non-empty ' if non_empty else ''}list of them"


def _code_set(value: Any, file: str, key: str, *, non_empty: bool) -> frozenset:
    """A state value or a list of them."""
    what = _set_text(non_empty)
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or (non_empty and not value):
        raise ConfigError(file, key, what, value)
    codes = [integer(v, file, item_key(key, i), lo=0, hi=MAX_CODE, expected=_CODE) for i, v in enumerate(value)]
    return frozenset(codes)


def _states(r: Reader) -> tuple[frozenset, frozenset, frozenset]:
    s = r.section("states")
    ready = _code_set(s.take("ready", _set_text(True)), r.file, s.path("ready"), non_empty=True)
    on = _code_set(s.take("on", _set_text(True)), r.file, s.path("on"), non_empty=True)
    error = _code_set(s.take("error", "", []), r.file, s.path("error"), non_empty=False)
    s.finish()
    for name, values, others in (("on", on, ready), ("error", error, ready | on)):
        both = sorted(values & others)
        if both:
            raise s.fail(name, "states that are not also ready" + (" or on" if name == "error" else ""),
                         [code_text(v) for v in both])
    return ready, on, error


def _bare_on(spec: Any) -> Any:
    """``spec`` with a ``states`` key read as true renamed ``on`` (YAML 1.1 reads a bare ``on`` as true)."""
    states = spec.get("states") if isinstance(spec, dict) else None
    if not isinstance(states, dict) or True not in states or "on" in states:
        return spec
    return {**spec, "states": {("on" if k is True else k): v for k, v in states.items()}}


def _step(value: Any, file: str, key: str, default: frozenset | None, error: frozenset) -> Step:
    """A request written as a number, or as ``{request: N, answer: [states]}``."""
    if not isinstance(value, dict):
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(file, key, f"{_CODE} or a mapping with request (and answer)", value)
        return Step(request=_code(value, file, key), answer=default)
    r = Reader(file, value, ConfigError, key)
    request = _code(r.take("request", _CODE), file, r.path("request"))
    answer = default
    if r.has("answer"):
        answer = _code_set(r.take("answer", _set_text(True)), file, r.path("answer"), non_empty=True)
        if answer & error:
            raise r.fail("answer", "states that are not error states", [code_text(v) for v in sorted(answer & error)])
    r.finish()
    return Step(request=request, answer=answer)


def _sequence_of(r: Reader, key: str, last_answer: frozenset, error: frozenset) -> tuple:
    """A non-empty list of requests; the last one is answered by ``last_answer`` unless it says otherwise."""
    value = r.take(key, "a non-empty list of mode requests")
    if not isinstance(value, list) or not value:
        raise r.fail(key, "a non-empty list of mode requests", value)
    n = len(value)
    return tuple(_step(v, r.file, item_key(r.path(key), i), last_answer if i == n - 1 else None, error)
                 for i, v in enumerate(value))


def _given_states(states: tuple, file: str, key: str) -> tuple[frozenset, frozenset, frozenset]:
    """The (ready, on, error) states given by the caller (the profile's unit-state map), checked as ``states``."""
    ready, on, error = (frozenset(int(v) for v in values) for values in states)
    if not ready or not on or ready & on or error & (ready | on):
        raise ConfigError(file, join_key(key, "states"), "a states section (the unit-state map's ready, on and "
                          "error values must be non-empty and apart to stand for it)",
                          Description(f"ready {_texts(ready)}, on {_texts(on)}, error {_texts(error)}"))
    return ready, on, error


def parse_lifecycle(spec: Any, key: str = "lifecycle", file: str | Path | None = None, *,
                    states: tuple | None = None) -> LifecycleConfig | None:
    """A profile's ``lifecycle:`` section (``spec``, at key path ``key`` of ``file``); None when it
    has none. ``states``: the (ready, on, error) state values to use when the section has no
    ``states`` of its own (the profile's unit-state map, so that they are written once).
    Raises :class:`~hgs_runtime.configuration.yamlfile.ConfigError` ("FILE: key.path: expected …, got …")."""
    if spec is None:
        return None
    where = str(file) if file is not None else ConfigError.no_file
    r = Reader(where, _bare_on(spec), ConfigError, key)
    r.only(_KEYS)
    if states is not None and not r.has("states"):
        ready, on, error = _given_states(states, where, key)
    else:
        ready, on, error = _states(r)
    switch_on = _sequence_of(r, "switch_on", on, error)
    switch_off = _sequence_of(r, "switch_off", ready, error)
    clear = None
    if r.take("clear_error", "", None) is not None:
        clear = _step(r.take("clear_error", ""), where, r.path("clear_error"), ready, error)
    idle = _code(r.take("idle", "", switch_off[-1].request), where, r.path("idle"))
    timeout = r.take_float("step_timeout_s", 0.0, lo_open=True)
    hold = r.take_float("hold_s", 0.0, default=DEFAULT_HOLD_S)
    if hold >= timeout:
        raise r.fail("hold_s", f"a value below step_timeout_s ({timeout:g})", hold)
    max_restarts = r.take_int("max_restarts", 0, default=DEFAULT_MAX_RESTARTS)
    r.finish()
    return LifecycleConfig(switch_on=switch_on, switch_off=switch_off, clear=clear, idle=idle, ready=ready, on=on,
                           error=error, hold_s=hold, step_timeout_s=timeout, max_restarts=max_restarts)
