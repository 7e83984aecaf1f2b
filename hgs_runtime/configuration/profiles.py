"""Steering-unit profiles: how one family of steering units is driven, as data.

A profile is a YAML file, ``config/units/NAME.yaml`` or any path, chosen by the config's
top-level key ``unit`` (``--set unit=sensodrive``, ``--set unit=path/to/profile.yaml``). It
holds everything about the steering side of the bus; the vehicle-state, control and status
messages stay in the runtime's own DBC (``dbc/hgs_eps.dbc``, the config's ``protocol``
section), so a vendor's DBC file is never edited or merged by hand. Keys:

``name``, ``description``
    what the profile is for (shown by ``hgs check-config``).
``command_kind``
    what the unit takes as its command: ``torque`` (the default, and the only kind the runtime
    sends). ``angle`` — a unit that steers to a commanded angle, as Nissan's ``LKAS`` does — is
    refused, as is a torque request mapped onto a signal that reads as an angle (its DBC unit,
    name or comment: :mod:`hgs_runtime.protocol.mapping`).
``bus``
    (optional) the unit's bus: ``bitrate`` (bit/s, e.g. 1000000 for the SENSO-Wheel) and, for a
    CAN FD unit, ``data_bitrate`` (bit/s); a config whose ``bus.bitrate`` (or
    ``bus.options.data_bitrate``) is set to another value is refused, naming both
    (:func:`check_bus_rates`). Unset there (SocketCAN, set with ``ip link``; the virtual bus),
    nothing is compared.
``dbc``
    one DBC file or a list, relative to the profile; loaded as the vendor publishes them
    (see :mod:`hgs_runtime.configuration.dbc_files`).
``runtime_dbc``
    (optional) the runtime's own messages from this DBC instead of the config's
    ``protocol.dbc``, for a unit whose ids collide with the reference ones (the SENSO-Wheel's
    0x200/0x201 are the reference vehicle-state ids): ``dbc/hgs_runtime_0x300.dbc``.
``runtime_ids``
    (optional) the first id of a block of four 11-bit ids (a multiple of 0x10) that holds the
    runtime's own messages instead of their DBC's ids: ``HGS_Control``, ``SIM_VehiclePose``,
    ``SIM_VehicleMotion``, ``HGS_Status`` at the block's first id and the three after it
    (:data:`~hgs_runtime.configuration.dbc_files.RUNTIME_BLOCK`). ``hgs check-config`` warns
    about a runtime message whose id a message of the unit's DBC files has, naming the free
    blocks (:func:`id_clash_warnings`).
``signals``
    ``steering`` (driver_torque, wheel_angle, wheel_rate, motor_torque, unit_state) and
    ``command`` (torque_request, enable): each ``Message.Signal`` or a mapping with
    ``signal`` and ``factor``/``offset`` (SI per raw count), ``unit``, ``sign`` (the sign
    signal of a sign-magnitude pair), ``values`` ({disabled: RAW, enabled: RAW} of the enable)
    or ``range`` (``none`` or ``[lo, hi]`` in SI: the values accepted, instead of the DBC's
    ``[min|max]``, for a published file whose range is wrong). A steering signal may be
    ``{sum_of: [Msg.A, Msg.B]}``, the sum of the fields' SI values (Chrysler's 0.5° angle plus
    its 0.1° ``STEERING_ANGLE_HP``; not a command signal), and ``unit_state`` may be combined from
    several signals of one message: ``{fault_if_any: {Msg.Sig: RAW or [RAW, ...]},
    ready_if_all: {...}}`` (:mod:`hgs_runtime.protocol.mapping`); the profile then has no
    ``unit_state`` section (the combined state is 1 ready, 3 fault, 0 not ready) and no lifecycle.
    Each signal may be in a different message; every steering message is judged on its own
    (staleness, integrity), the command messages are sent together (every cycle, or every N
    cycles by the command's ``period_s``), the one carrying the torque request first.
``messages``
    per message: ``counter`` (a signal of any width), ``checksum`` (``none``, or
    ``{signal: NAME, scheme: ...}``, a scheme of :mod:`hgs_runtime.protocol.schemes`),
    ``crc`` (the reference protocol's CRC-8 SAE J1850, generated inline), ``constants``
    ({signal: raw value} written into every frame, or {signal: {disabled: RAW, enabled: RAW}}
    written by the enable of the frame, in the message that carries the enable), ``period_s``
    (expected period; 0 or absent: the runtime's).
``unit_state``
    the unit-state value map: ``ready`` (accepts torque), ``active`` (applies it),
    ``fault`` — lists of raw values.
``envelope``
    the safe envelope of the unit (max_torque_nm, max_rate_up_nm_per_s,
    max_rate_down_nm_per_s, min_ramp_in_s, min_ramp_out_s, max_step_nm: the largest growth of the
    command from one frame to the next, min_rate_hz and max_rate_hz: the rates the unit takes
    commands at, the command's own), every key required, > 0 and within the ceiling in code
    (:data:`~hgs_runtime.core.checker.CEILING`): the checker's
    :class:`~hgs_runtime.core.checker.Envelope`.
``lifecycle``
    switching the unit on and off by mode requests (:mod:`hgs_runtime.core.lifecycle`; its states
    default to ``unit_state``'s ready, active and fault values). The command then maps
    ``mode_request`` (the signal the requests go in) instead of ``enable``: the enable read
    back from a frame is "the request is the last switch-on one".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from ..core.checker import CEILING, Envelope, beyond_ceiling
from ..protocol.errors import ProtocolError
from ..protocol.mapping import COMBINED_STATES, is_combined_state
from .dbc_files import BLOCK_STEP, MAX_STANDARD_ID, RUNTIME_BLOCK, free_blocks, load_dbcs
from .unit_lifecycle import parse_lifecycle
from ..values import NOTHING, ConfigError, Description, check_keys, join_key, number
from .yamlfile import Reader, read_mapping

PROFILE_KEYS = ("name", "description", "command_kind", "bus", "dbc", "runtime_dbc", "runtime_ids", "signals",
                "messages", "unit_state", "envelope", "lifecycle", "max_counter_step")
BUS_KEYS = ("bitrate", "data_bitrate")
MAX_BITRATE = 16_000_000  # bit/s: beyond any CAN FD data phase
COMMAND_KINDS = ("torque", "angle")  # what a unit may take; the runtime sends the first only
PROFILE_GROUPS = ("steering", "command")
UNIT_STATE_KEYS = ("ready", "active", "fault")
ENVELOPE_KEYS = ("max_torque_nm", "max_rate_up_nm_per_s", "max_rate_down_nm_per_s", "min_ramp_in_s",
                 "min_ramp_out_s", "max_step_nm", "min_rate_hz", "max_rate_hz")
DEFAULT_UNIT = "reference"


class UnitProfile:
    """A loaded steering-unit profile (see the module text); ``path`` is its file."""

    def __init__(self, *, name: str, path: str, description: str, dbc: tuple[str, ...], runtime_dbc: str | None,
                 signals: dict,
                 messages: dict, ready: tuple[int, ...], active: tuple[int, ...], fault: tuple[int, ...],
                 envelope: Envelope, lifecycle: Any, max_counter_step: int, command_kind: str = "torque",
                 bitrate: int | None = None, data_bitrate: int | None = None,
                 runtime_ids: int | None = None) -> None:
        self.name = name
        self.runtime_ids = runtime_ids  # the first id of the runtime's own messages (None: their DBC's)
        self.bitrate = bitrate  # bit/s of the unit's bus (None: not stated)
        self.data_bitrate = data_bitrate  # bit/s of its CAN FD data phase (None: not stated)
        self.command_kind = command_kind  # "torque": the only kind the runtime drives
        self.path = path
        self.description = description
        self.dbc = dbc  # absolute paths
        self.runtime_dbc = runtime_dbc  # absolute path, or None: the config's protocol.dbc
        self.signals = signals  # steering / command -> logical -> spec
        self.messages = messages  # message name -> its entry
        self.ready = ready
        self.active = active
        self.fault = fault
        self.envelope = envelope  # the checker's Envelope (N·m, N·m/s, s; the resolution is the command's)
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


def _free_mapping(r: Reader, key: str, expected: str, default: Any = NOTHING) -> dict:
    """The mapping under ``key``, whose own keys are checked where it is used (a signal group by
    the protocol, a message's entry by its parsers); null is an empty one."""
    value = r.take(key, expected, default)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise r.fail(key, expected, value)
    return dict(value)


def _dbc_paths(value: Any, file: Path, key: str) -> tuple[str, ...]:
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError(file, key, "a DBC file or a list of them", value)
    out = []
    for i, v in enumerate(items):
        where = f"{key}[{i}]" if isinstance(value, list) else key
        if not isinstance(v, str):
            raise ConfigError(file, where, "a DBC file name (string)", v)
        p = Path(v) if Path(v).is_absolute() else file.parent / v
        if not p.is_file():
            raise ConfigError(file, where, "an existing DBC file", str(p.resolve()))
        out.append(str(p.resolve()))
    return tuple(out)


def parse_envelope(mapping: Any, key: str = "envelope", file: Any = None) -> Envelope:
    """The checker's :class:`Envelope` from a unit profile's ``envelope:`` section (every key
    required, all > 0, none beyond the ceiling in code)."""
    if not isinstance(mapping, Mapping):
        raise ConfigError(file, key, "a mapping of " + ", ".join(ENVELOPE_KEYS), mapping)
    check_keys(mapping, ENVELOPE_KEYS, file, key)
    values: list[float] = []
    for name in ENVELOPE_KEYS:
        if name not in mapping:
            raise ConfigError(file, join_key(key, name), "a positive number (the envelope names all of "
                              + ", ".join(ENVELOPE_KEYS) + ")", Description("nothing"))
        values.append(number(mapping[name], file, join_key(key, name), lo=0.0, lo_open=True))
    env = Envelope(max_torque=values[0], rate_up=values[1], rate_down=values[2], min_ramp_in_s=values[3],
                   min_ramp_out_s=values[4], max_step=values[5], min_rate_hz=values[6], max_rate_hz=values[7])
    for name, value, ceiling, relation, unit in beyond_ceiling(env):
        raise ConfigError(file, join_key(key, name), f"{relation} {ceiling:g} {unit}, the ceiling no unit profile goes "
                          f"beyond (hgs_runtime.core.checker.CEILING: {CEILING.describe()})", value)
    if env.min_rate_hz > env.max_rate_hz:
        raise ConfigError(file, join_key(key, "max_rate_hz"), f"at least min_rate_hz ({env.min_rate_hz:g} Hz)",
                          env.max_rate_hz)
    return env


def _unit_states(r: Reader, combined: bool) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]:
    """The ``unit_state`` section's ready, active and fault values (each a raw value or a list); with
    a unit state combined from several signals (``combined``), its own values and no section."""
    if combined:
        if r.has("unit_state"):
            raise r.fail("unit_state", "no unit_state section (signals.steering.unit_state combines several "
                                       f"signals into ready {COMBINED_STATES['ready']}, fault "
                                       f"{COMBINED_STATES['fault']}, else not ready)", r.take("unit_state", ""))
        return (COMBINED_STATES["ready"],), (), (COMBINED_STATES["fault"],)
    given = _free_mapping(r, "unit_state", "a mapping of ready, active and fault values", default={})
    states = Reader(r.file, given, prefix="unit_state")
    found = tuple(_int_list(states.take(k, "", default=[]), Path(r.file), f"unit_state.{k}") for k in UNIT_STATE_KEYS)
    states.finish()
    return found[0], found[1], found[2]


def _command_kind(r: Reader) -> str:
    kind = r.take("command_kind", "", default=COMMAND_KINDS[0])
    if kind != COMMAND_KINDS[0]:
        said = "a unit that steers to a commanded angle cannot be driven by it" if kind == "angle" else \
            f"one of {', '.join(COMMAND_KINDS)}"
        raise r.fail("command_kind", f"torque (the runtime commands a torque; {said})", kind)
    return kind


def _bus_rates(r: Reader) -> tuple[int | None, int | None]:
    """The ``bus`` section's bit rates (each optional)."""
    given = _free_mapping(r, "bus", "a mapping of " + ", ".join(BUS_KEYS), default={})
    bus = Reader(r.file, given, prefix="bus")
    rates = tuple(bus.take_int(k, 1, MAX_BITRATE, default=None) for k in BUS_KEYS)
    bus.finish()
    return rates[0], rates[1]


def check_bus_rates(profile: UnitProfile, bus: Any, file: Any) -> None:
    """A config's bus (``bus.bitrate``, ``bus.options.data_bitrate``) at the bit rates the unit's
    profile states, where both give one; else a :class:`ConfigError` naming both."""
    options = bus.options if isinstance(bus.options, Mapping) else {}
    for key, stated, given in (("bus.bitrate", profile.bitrate, bus.bitrate),
                               ("bus.options.data_bitrate", profile.data_bitrate, options.get("data_bitrate"))):
        if stated is not None and given is not None and given != stated:
            name = "bitrate" if key == "bus.bitrate" else "data_bitrate"
            raise ConfigError(file, key, f"{stated} bit/s, the bit rate the steering unit's profile states "
                                         f"({profile.path}: bus.{name})", given)


def _runtime_ids(r: Reader) -> int | None:
    base = r.take_int("runtime_ids", 0, MAX_STANDARD_ID + 1 - len(RUNTIME_BLOCK), default=None)
    if base is not None and base % BLOCK_STEP:
        raise r.fail("runtime_ids", f"a multiple of 0x{BLOCK_STEP:X} (the first id of a block of "
                                    f"{len(RUNTIME_BLOCK)})", Description(f"0x{base:X}"))
    return base


def _blocks_text(used: set[int]) -> str:
    free = free_blocks(used)
    shown = ", ".join(f"0x{b:03X}" for b in free[:6]) + (f", ... ({len(free)} free)" if len(free) > 6 else "")
    return f"a free block of {len(RUNTIME_BLOCK)} ids ({shown or 'none free'})"


def free_block_text(protocol: Any, profile: UnitProfile) -> str:
    """What an id clash among the mapped messages adds to its error: the free blocks a profile's
    ``runtime_ids`` may move the runtime's own messages to (their own ids not counted: they move)."""
    used = {m.frame_id for m in protocol.messages() if not m.is_extended and m.name not in RUNTIME_BLOCK}
    return f"; a profile's runtime_ids moves the runtime's own messages to {_blocks_text(used)}"


def id_clash_warnings(profile: UnitProfile, protocol: Any) -> list[str]:
    """The runtime's own messages (vehicle state, control, status) whose id a message of the
    unit's DBC files has (mapped or not: the unit's bus may carry it), each naming the free blocks
    ``runtime_ids`` may choose."""
    own = [m for m in (*protocol.vehicle, protocol.status, protocol.control) if m is not None]
    own_names = {m.name for m in own}
    try:
        db, _ = load_dbcs(list(profile.dbc), [], "dbc")
    except ProtocolError:  # the protocol was built from these files: they load
        return []
    theirs = {(m.frame_id, bool(m.is_extended_frame)): m.name for m in db.messages if m.name not in own_names}
    clashes = [(m, theirs[(m.frame_id, m.is_extended)]) for m in own if (m.frame_id, m.is_extended) in theirs]
    if not clashes:
        return []
    used = {i for i, extended in theirs if not extended} | {m.frame_id for m in (*protocol.steering_parts,
                                                                                 protocol.command,
                                                                                 *protocol.command_extra)}
    return [f"{profile.path}: the runtime's {m.name} (0x{m.frame_id:X}) has the id of {name} in the unit's DBC "
            f"files: set runtime_ids to {_blocks_text(used)}" for m, name in clashes]


def load_profile(path: str | Path) -> UnitProfile:
    """Read and check a profile file's own keys (the mapping onto its DBC is checked when the
    protocol is built, :func:`hgs_runtime.configuration.params.load_protocol`)."""
    path = Path(path).resolve()
    r = Reader(path, read_mapping(path))
    r.only(PROFILE_KEYS)
    command_kind = _command_kind(r)
    bitrate, data_bitrate = _bus_rates(r)
    runtime_ids = _runtime_ids(r)
    groups = r.section("signals")
    groups.only(PROFILE_GROUPS)
    signals = {g: _free_mapping(groups, g, "a mapping of logical signals") for g in PROFILE_GROUPS}
    for g in PROFILE_GROUPS:
        if not signals[g]:
            raise groups.fail(g, "a mapping of logical signals", Description("an empty one"))
    entries = Reader(path, _free_mapping(r, "messages", "a mapping of message names to their entries", default={}),
                     prefix="messages")
    messages = {name: _free_mapping(entries, name, "a mapping") for name in entries.keys()}
    combined = is_combined_state(signals["steering"].get("unit_state"))
    ready, active, fault = _unit_states(r, combined)
    if combined and r.has("lifecycle"):
        raise r.fail("lifecycle", "no lifecycle (it reads the unit's own ready, active and fault states; "
                                  "signals.steering.unit_state combines several signals)", Description("a lifecycle"))
    lifecycle = parse_lifecycle(r.take("lifecycle", "", default=None), "lifecycle", path, states=(ready, active, fault))
    if lifecycle is not None and "mode_request" not in signals["command"]:
        raise ConfigError(path, "signals.command.mode_request", "the signal the lifecycle's mode requests go in "
                          "(the profile has a lifecycle)", Description("nothing"))
    runtime_dbc = r.take("runtime_dbc", "", default=None)
    return UnitProfile(
        name=r.take_str("name", default=path.stem), path=str(path),
        description=r.take_str("description", default=""),
        dbc=_dbc_paths(r.take("dbc", "a DBC file or a list of them"), path, "dbc"),
        runtime_dbc=_dbc_paths(runtime_dbc, path, "runtime_dbc")[0] if runtime_dbc is not None else None,
        signals=signals, messages=messages, ready=ready, active=active, fault=fault,
        envelope=parse_envelope(r.take("envelope", "a mapping of " + ", ".join(ENVELOPE_KEYS)), "envelope", path),
        lifecycle=lifecycle, max_counter_step=r.take_int("max_counter_step", 1, 7, default=1),
        command_kind=command_kind, bitrate=bitrate, data_bitrate=data_bitrate, runtime_ids=runtime_ids)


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
