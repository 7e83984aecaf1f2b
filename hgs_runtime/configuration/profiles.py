"""Steering-unit profiles: how one family of steering units is driven, as data.

A profile is a YAML file, ``config/units/NAME.yaml`` or any path, chosen by the config's
top-level key ``unit`` (``--set unit=sensodrive``, ``--set unit=path/to/profile.yaml``). It
holds everything about the steering side of the bus; the vehicle-state, control and status
messages stay in the runtime's own DBC (``dbc/hgs_eps.dbc``, the config's ``protocol``
section), so a vendor's DBC file is never edited or merged by hand. Keys:

``name``, ``description``
    what the profile is for (shown by ``hgs check-config``).
``dbc``
    one DBC file or a list, relative to the profile; loaded as the vendor publishes them
    (see :mod:`hgs_runtime.configuration.dbc_files`).
``runtime_dbc``
    (optional) the runtime's own messages from this DBC instead of the config's
    ``protocol.dbc``, for a unit whose ids collide with the reference ones (the SENSO-Wheel's
    0x200/0x201 are the reference vehicle-state ids): ``dbc/hgs_runtime_0x300.dbc``.
``signals``
    ``steering`` (driver_torque, wheel_angle, wheel_rate, motor_torque, unit_state) and
    ``command`` (torque_request, enable): each ``Message.Signal`` or a mapping with
    ``signal`` and ``factor``/``offset`` (SI per raw count), ``unit``, ``sign`` (the sign
    signal of a sign-magnitude pair), ``values`` ({disabled: RAW, enabled: RAW} of the enable)
    or ``range`` (``none`` or ``[lo, hi]`` in SI: the values accepted, instead of the DBC's
    ``[min|max]``, for a published file whose range is wrong).
    Each signal may be in a different message; every steering message is judged on its own
    (staleness, integrity), every command message is sent every cycle, the one carrying the
    torque request first.
``messages``
    per message: ``counter`` (a signal of any width), ``checksum`` (``none``, or
    ``{signal: NAME, scheme: ...}``, a scheme of :mod:`hgs_runtime.protocol.schemes`),
    ``crc`` (the reference protocol's CRC-8 SAE J1850, generated inline), ``constants``
    ({signal: raw value} written into every frame), ``period_s`` (expected period; 0 or
    absent: the runtime's).
``unit_state``
    the unit-state value map: ``ready`` (accepts torque), ``active`` (applies it),
    ``fault`` — lists of raw values.
``envelope``
    the safe envelope of the unit (max_torque_nm, max_rate_up_nm_per_s,
    max_rate_down_nm_per_s, min_ramp_in_s, min_ramp_out_s), a plain mapping for the checker.
``lifecycle``
    switching the unit on and off by mode requests (:mod:`hgs_runtime.core.lifecycle`; its states
    default to ``unit_state``'s ready, active and fault values). The command then maps
    ``mode_request`` (the signal the requests go in) instead of ``enable``: the enable read
    back from a frame is "the request is the last switch-on one".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from ..core.checker import Envelope
from .unit_lifecycle import parse_lifecycle
from ..values import ConfigError, Description, check_keys, join_key, number
from .yamlfile import read_mapping

PROFILE_KEYS = ("name", "description", "dbc", "runtime_dbc", "signals", "messages", "unit_state", "envelope",
                "lifecycle", "max_counter_step")
PROFILE_GROUPS = ("steering", "command")
UNIT_STATE_KEYS = ("ready", "active", "fault")
ENVELOPE_KEYS = ("max_torque_nm", "max_rate_up_nm_per_s", "max_rate_down_nm_per_s", "min_ramp_in_s",
                 "min_ramp_out_s")
DEFAULT_UNIT = "reference"


class UnitProfile:
    """A loaded steering-unit profile (see the module text); ``path`` is its file."""

    def __init__(self, *, name: str, path: str, description: str, dbc: tuple[str, ...], runtime_dbc: str | None,
                 signals: dict,
                 messages: dict, ready: tuple[int, ...], active: tuple[int, ...], fault: tuple[int, ...],
                 envelope: dict, lifecycle: Any, max_counter_step: int) -> None:
        self.name = name
        self.path = path
        self.description = description
        self.dbc = dbc  # absolute paths
        self.runtime_dbc = runtime_dbc  # absolute path, or None: the config's protocol.dbc
        self.signals = signals  # steering / command -> logical -> spec
        self.messages = messages  # message name -> its entry
        self.ready = ready
        self.active = active
        self.fault = fault
        self.envelope = envelope  # a plain mapping (the checker's envelope reads it)
        self.lifecycle = lifecycle  # its LifecycleConfig, or None
        self.max_counter_step = max_counter_step


def is_profile_name(value: str) -> bool:
    """A bare name (``sensodrive``) names ``config/units/NAME.yaml``; anything else is a path."""
    return "/" not in value and not value.endswith((".yaml", ".yml"))


def shipped_profiles(units_dir: Path) -> list[str]:
    return sorted(p.stem for p in units_dir.glob("*.yaml"))


def profile_path(value: str, file: str | Path | None, base_dir: str | Path, units_dir: Path) -> Path:
    """The profile file the ``unit`` key names: ``units_dir/NAME.yaml`` (the shipped
    ``config/units``) for a bare name, else a path (relative ones against ``base_dir``)."""
    if is_profile_name(value):
        path = units_dir / f"{value}.yaml"
        if not path.is_file():
            raise ConfigError(file, "unit", f"a unit profile name (one of: {', '.join(shipped_profiles(units_dir))}) "
                                            "or a path to a profile file", value)
        return path
    path = Path(value)
    path = path if path.is_absolute() else Path(base_dir) / path
    if not path.is_file():
        raise ConfigError(file, "unit", "an existing unit profile file", str(path))
    return path


def _int_list(value: Any, file: Path, key: str) -> tuple[int, ...]:
    items = value if isinstance(value, list) else [value]
    for i, v in enumerate(items):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(file, f"{key}[{i}]" if isinstance(value, list) else key, "an integer raw value", v)
    return tuple(items)


def _mapping(value: Any, file: Path, key: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(file, key, "a mapping", value)
    return value


def _dbc_paths(value: Any, file: Path) -> tuple[str, ...]:
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError(file, "dbc", "a DBC file or a list of them", value)
    out = []
    for i, v in enumerate(items):
        key = f"dbc[{i}]" if isinstance(value, list) else "dbc"
        if not isinstance(v, str):
            raise ConfigError(file, key, "a DBC file name (string)", v)
        p = Path(v) if Path(v).is_absolute() else file.parent / v
        if not p.is_file():
            raise ConfigError(file, key, "an existing DBC file", str(p.resolve()))
        out.append(str(p.resolve()))
    return tuple(out)


def _envelope(value: Any, file: Path) -> dict:
    env = _mapping(value, file, "envelope")
    check_keys(env, ENVELOPE_KEYS, file, "envelope")
    for k in ENVELOPE_KEYS:
        if k not in env:
            raise ConfigError(file, f"envelope.{k}", "a number", "nothing")
        v = env[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise ConfigError(file, f"envelope.{k}", "a number >= 0", v)
    return {k: float(env[k]) for k in ENVELOPE_KEYS}


def parse_envelope(mapping: Any, key: str = "envelope", file: Any = None) -> Envelope:
    """The checker's :class:`Envelope` from a unit profile's ``envelope:`` section (every key
    required, all > 0)."""
    if not isinstance(mapping, Mapping):
        raise ConfigError(file, key, "a mapping of " + ", ".join(ENVELOPE_KEYS), mapping)
    check_keys(mapping, ENVELOPE_KEYS, file, key)
    values: list[float] = []
    for name in ENVELOPE_KEYS:
        if name not in mapping:
            raise ConfigError(file, join_key(key, name), "a positive number (the envelope names all of "
                              + ", ".join(ENVELOPE_KEYS) + ")", Description("nothing"))
        values.append(number(mapping[name], file, join_key(key, name), lo=0.0, lo_open=True))
    return Envelope(max_torque=values[0], rate_up=values[1], rate_down=values[2], min_ramp_in_s=values[3],
                    min_ramp_out_s=values[4])


def load_profile(path: str | Path) -> UnitProfile:
    """Read and check a profile file's own keys (the mapping onto its DBC is checked when the
    protocol is built, :func:`hgs_runtime.configuration.params.load_protocol`)."""
    path = Path(path).resolve()
    raw = read_mapping(path)
    check_keys(raw, PROFILE_KEYS, path)
    for k in ("dbc", "signals", "envelope"):
        if k not in raw:
            raise ConfigError(path, k, {"dbc": "a DBC file or a list of them", "signals": "a mapping",
                                        "envelope": "a mapping"}[k], "nothing")
    signals = _mapping(raw["signals"], path, "signals")
    check_keys(signals, PROFILE_GROUPS, path, "signals")
    for g in PROFILE_GROUPS:
        if not signals.get(g):
            raise ConfigError(path, f"signals.{g}", "a mapping of logical signals", "nothing")
        _mapping(signals[g], path, f"signals.{g}")
    messages = _mapping(raw.get("messages"), path, "messages")
    for name, entry in messages.items():
        _mapping(entry, path, f"messages.{name}")
    states = _mapping(raw.get("unit_state"), path, "unit_state")
    check_keys(states, UNIT_STATE_KEYS, path, "unit_state")
    step = raw.get("max_counter_step", 1)
    if isinstance(step, bool) or not isinstance(step, int) or not 1 <= step <= 7:
        raise ConfigError(path, "max_counter_step", "an integer in [1, 7]", step)
    name = raw.get("name", path.stem)
    ready = _int_list(states.get("ready", []), path, "unit_state.ready")
    active = _int_list(states.get("active", []), path, "unit_state.active")
    fault = _int_list(states.get("fault", []), path, "unit_state.fault")
    lifecycle = parse_lifecycle(raw.get("lifecycle"), "lifecycle", path, states=(ready, active, fault))
    if lifecycle is not None and "mode_request" not in signals["command"]:
        raise ConfigError(path, "signals.command.mode_request", "the signal the lifecycle's mode requests go in "
                          "(the profile has a lifecycle)", "nothing")
    return UnitProfile(
        name=str(name), path=str(path), description=str(raw.get("description", "")),
        dbc=_dbc_paths(raw["dbc"], path),
        runtime_dbc=_dbc_paths(raw["runtime_dbc"], path)[0] if raw.get("runtime_dbc") is not None else None,
        signals={g: dict(signals[g]) for g in PROFILE_GROUPS},
        messages={n: dict(e or {}) for n, e in messages.items()},
        ready=ready, active=active, fault=fault,
        envelope=_envelope(raw["envelope"], path), lifecycle=lifecycle, max_counter_step=step)


def profile_warnings(profile: UnitProfile, protocol: Any) -> list[str]:
    """What ``hgs check-config`` warns about: steering and command messages without a checksum
    or a counter (staleness is then their only integrity check)."""
    out = []
    for m in (*protocol.steering_parts, protocol.command, *protocol.command_extra):
        missing = [what for what, present in (("checksum", m.crc is not None), ("counter", m.counter is not None))
                   if not present]
        if missing:
            said = " (the profile says checksum: none)" if m.checksum_none else ""
            out.append(f"{profile.path}: messages.{m.name}: no {' and no '.join(missing)}{said}; "
                       "staleness is its only integrity check" if len(missing) == 2 else
                       f"{profile.path}: messages.{m.name}: no {missing[0]}{said}")
    return out


def merged_messages(profile: UnitProfile, runtime: Mapping[str, Any]) -> dict:
    """The config's ``protocol.messages`` (the runtime's own messages) and the profile's."""
    out = {k: v for k, v in runtime.items() if k not in profile.messages}
    out.update(profile.messages)
    return out
