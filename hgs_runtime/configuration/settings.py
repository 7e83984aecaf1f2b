"""Configuration: YAML files loaded into typed, validated, frozen objects.

A config file is read with the project's one YAML loader (:mod:`hgs_runtime.configuration.yamlfile`:
duplicate keys refused, numbers such as ``1e-3`` read as numbers) and checked against the
dataclasses below: unknown keys, wrong types and out-of-range values are errors that name
the file, the key path and what was expected (:class:`ConfigError`; the CLI exits 2).

Presets (``config/presets/NAME.yaml``) are partial configs merged over the base
file; ``--set key.path=value`` overrides single values after that (the value is read as a
YAML value, with the same rules). Relative paths inside a config file (DBC, course) are
relative to that file's folder; a preset that sets a path has it resolved against the
preset's folder.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

import yaml

from ..core.checker import Envelope
from .profiles import DEFAULT_UNIT, check_bus_rates, is_profile_name, load_profile, profile_path
from ..values import ConfigError, Description, boolean, check_keys, integer, item_key, join_key, number, string
from .yamlfile import Reader, parse_value, read_mapping


def _num(lo=None, hi=None, *, gt=None, doc=""):
    return {"lo": lo, "hi": hi, "gt": gt, "doc": doc}


def fld(default, *, lo=None, hi=None, gt=None, doc=""):
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda d=default: type(d)(d), metadata=_num(lo, hi, gt=gt, doc=doc))
    return field(default=default, metadata=_num(lo, hi, gt=gt, doc=doc))


# ---------------------------------------------------------------------------
# Schema: one class per section of a config file (``XSection``; the core's ``XConfig`` are the
# phases' tunables built from them, hgs_runtime.configuration.params)


@dataclass(frozen=True)
class BusSection:
    interface: str = fld("virtual", doc="python-can interface: socketcan, virtual, pcan, kvaser, vector, ... "
                                        "(checked against python-can's list)")
    channel: str | int = fld("hgs", doc="python-can channel, e.g. vcan0, can0, PCAN_USBBUS1, or a number (Kvaser, "
                                        "Vector: 0)")
    bitrate: int | None = fld(None, gt=0, doc="bit/s, passed to can.Bus (PCAN, Kvaser, Vector, slcan: e.g. 500000); "
                                    "null: the interface's own; SocketCAN's is set with ip link, not here")
    fd: bool = fld(False, doc="open the bus for CAN FD, for a unit with frames over 8 bytes (what each interface gets: "
                              "canbus.adapters.fd_arguments; bus.options.data_bitrate the data phase's rate)")
    receive_own_messages: bool = fld(False, doc="passed to can.Bus: the bus echoes the runtime's own frames back "
                                             "to it; keep false (an echoed command reads as FOREIGN_COMMAND)")
    options: dict[str, Any] = fld({}, doc="further keyword arguments passed to can.Bus")


DEFAULT_DBC = "../dbc/hgs_eps.dbc"  # the runtime's own messages, relative to config/


@dataclass(frozen=True)
class ProtocolSection:
    dbc: str = fld(DEFAULT_DBC, doc="the DBC of the runtime's own messages (vehicle state, control, status; the "
                   "reference unit's too), relative to the config file (default: the shipped dbc/hgs_eps.dbc); a "
                   "profile's runtime_dbc replaces it")
    messages: dict[str, dict[str, str]] = fld({}, doc="per DBC message, its integrity signals (each optional): "
                                              "counter, crc (CRC-8 J1850), sequence; the unit's are in its profile; "
                                              "a control message without crc and counter needs "
                                              "watchdog.acknowledge_off: [control_integrity]")
    signals: dict[str, dict[str, str]] = fld({}, doc="per group (vehicle, status, control), logical signal -> "
                                             "Message.Signal of the DBC (steering and command: in the unit profile)")
    unit_overrides: dict[str, str] = fld({}, doc="the unit a signal is read in instead of its DBC unit string, "
                                         "by group.logical (e.g. vehicle.speed: km/h); converted to SI")
    unit_state_ready: list[int] = fld([1, 2], doc="raw unit_state values in which the unit takes torque (others: "
                                      "inhibit UNIT_NOT_READY); inline mapping only, a profile gives its unit_state")
    unit_state_fault: list[int] = fld([3], doc="raw unit_state values that mean the unit is in fault (fault "
                                      "STEERING_UNIT_FAULT); inline mapping only, a profile gives its unit_state")
    turn_signal_active: list[int] = fld([1, 2, 3], doc="raw values of vehicle.turn_signal that mean it is on (a "
                                        "lane change while watchdog.turn_signal_inhibits); reference DBC: left, "
                                        "right, hazard; [] switches that reaction off and needs "
                                        "watchdog.acknowledge_off: [turn_signal_inhibits]")
    max_counter_step: int = fld(1, lo=1, hi=7, doc="largest counter step a received frame may take (1: none lost); "
                                "inline mapping only, a unit profile gives its own max_counter_step")


@dataclass(frozen=True)
class LaneErrorsSection:
    near_time_s: float = fld(0.3, lo=0.0, hi=5.0, doc="s: look-ahead time of the near point, where the lateral "
                             "error e_y is taken (thesis t'_n)")
    far_time_s: float = fld(0.7, lo=0.0, hi=10.0, doc="s: look-ahead time of the far point, where the heading "
                            "error e_θ is taken (thesis t'_f; at least near_time_s)")
    movement_direction: Literal["yaw", "yaw+sideslip"] = fld("yaw", doc="the direction χ the look-ahead points lie "
                                                         "along: yaw, or yaw + vehicle.sideslip where the simulator "
                                                         "sends it")
    max_course_offset_m: float = fld(20.0, gt=0.0, hi=30.0, doc="m: farther than this from the centreline the "
                                     "vehicle is off course (inhibit OFF_COURSE); above half a lane + the "
                                     "lane-change margin; at most 30 m (several lanes): farther off, the lane errors "
                                     "steer toward a line the vehicle is not driving on")


@dataclass(frozen=True)
class GainsSection:
    k1: float = fld(0.25, lo=0.0, hi=10.0, doc="K1: overall guidance gain (dimensionless; scales the whole law; "
                    "0: no guidance torque)")
    a1: float = fld(1.9, lo=0.0, doc="a1: weight of the lateral error e_y (N·m/m before K1)")
    a2: float = fld(0.05, lo=0.0, doc="a2: weight of the lateral error's rate ė_y (N·m·s/m before K1)")
    a3: float = fld(38.0, lo=0.0, doc="a3: weight of the heading error e_θ (N·m/rad before K1)")
    a4: float = fld(1.9, lo=0.0, doc="a4: weight of the heading error's rate ė_θ (N·m·s/rad before K1)")


@dataclass(frozen=True)
class GuidanceSection:
    gains: GainsSection = field(default_factory=GainsSection)
    derivative_time_constant_s: float = fld(0.05, lo=0.0, hi=1.0, doc="s: time constant of the low-pass filter on "
                                            "the derivatives ė_y, ė_θ (0: the plain difference)")
    max_derivative_dt_s: float = fld(0.1, gt=0.0, hi=0.5, doc="s: a longer gap between samples restarts the "
                                     "differentiator; at least two periods; at most 0.5 s: a difference taken "
                                     "across a longer gap (a feed that paused) is not the errors' rate any more")


@dataclass(frozen=True)
class LimitsSection:
    max_torque_nm: float = fld(5.0, gt=0.0, hi=20.0, doc="N·m: bound the guidance torque is clamped to (the "
                               "thesis' 5 N·m); tightens the unit's envelope, follows it where not given")
    rate_up_nm_per_s: float = fld(5.0, gt=0.0, doc="N·m/s: fastest growth of the torque's magnitude (rate limit)")
    rate_down_nm_per_s: float = fld(20.0, gt=0.0, doc="N·m/s: fastest decay of the torque's magnitude (a cut to 0 "
                                    "is always allowed); at least max_torque_nm over the shortest ramp-out")
    ramp_in_s: float = fld(1.0, lo=0.0, hi=30.0, doc="s: the ramp gain rises from 0 to 1 over this long when "
                           "guidance is granted (RAMP_IN)")
    ramp_out_s: float = fld(0.5, lo=0.0, hi=30.0, doc="s: the ramp gain falls from 1 to 0 over this long when "
                            "guidance is withdrawn or inhibited (RAMP_OUT); at most live.shutdown_ramp_s")


@dataclass(frozen=True)
class WatchdogSection:
    stale_periods: float = fld(3.0, lo=1.5, hi=12.0, doc="periods: a steering-unit or vehicle-state feed silent "
                               "this long faults (STEERING_/VEHICLE_STALE); below 1.5 normal jitter trips it; at "
                               "most 12 (0.1 s at 120 Hz): longer, the torque follows a wheel angle or vehicle "
                               "state a tenth of a second old")
    invalid_window_frames: int = fld(10, lo=1, hi=64, doc="frames: how many of a feed's latest frames the "
                                     "invalid-frame fault counts over")
    invalid_frames_to_fault: int = fld(3, lo=1, hi=64, doc="this many rejected frames (CRC, counter, DLC, range) "
                                       "among a feed's last invalid_window_frames fault it "
                                       "(STEERING_/VEHICLE_/CONTROL_INVALID)")
    lane_change_margin_m: float = fld(0.3, lo=0.0, hi=1.0, doc="m: the vehicle centre this far beyond the "
                                      "ego-lane boundary is a lane change (LANE_CHANGE: ramp out, latched); at "
                                      "most 1 m: farther, a car is wholly in the next lane before it counts")
    lane_change_rearm_s: float | None = fld(None, gt=0.0, doc="null: latched until reset")
    turn_signal_inhibits: bool = fld(True, doc="a turn signal on (protocol.turn_signal_active) is a lane change; "
                                     "a safety switch: false needs acknowledge_off")
    min_speed_mps: float = fld(2.0, lo=1.0, doc="m/s: slower than this, guidance is inhibited (LOW_SPEED: ramps "
                               "out, resumes by itself); at least 1 m/s: slower, the look-ahead points lie within "
                               "centimetres of the vehicle, and a standing car's wheel would be turned under the "
                               "driver's hands")
    deadline_miss_window_cycles: int = fld(120, lo=1, hi=1200, doc="cycles: the window missed deadlines are "
                                           "counted over; at most 1200 (10 s at 120 Hz): with "
                                           "deadline_misses_to_fault as large, a longer one never faults")
    deadline_misses_to_fault: int = fld(3, lo=1, doc="this many missed deadlines within "
                                        "deadline_miss_window_cycles fault (DEADLINE_MISSED, latched)")
    late_threshold_s: float = fld(0.002, gt=0.0, doc="a cycle starting later than this counts as late")
    enable_on_start: bool = fld(True, doc="request guidance from the start, without a host message (when no "
                                "control message is mapped, or before its first frame); on a bus other than "
                                "virtual or udp_multicast the config gives it itself (it is not inherited from "
                                "the shipped default.yaml)")
    control_timeout_s: float | None = fld(1.0, gt=0.0, hi=10.0, doc="s: a control message silent this long "
                                          "withdraws the enable request (ramp-out); at most 10 s: longer, a host "
                                          "that died keeps guidance on through a trial; null: never, a safety "
                                          "switch that needs acknowledge_off")
    foreign_command_faults: bool = fld(True, doc="a frame with the runtime's command id from another node faults "
                                       "(FOREIGN_COMMAND); a safety switch: false needs acknowledge_off")
    acknowledge_off: list[str] = fld([], doc="the safety switches knowingly switched off: foreign_command_faults "
                                     "(false), turn_signal_inhibits (false, or protocol.turn_signal_active: []), "
                                     "control_timeout_s (null), control_integrity (the control message without a "
                                     "CRC or counter in protocol.messages); warned about at every start")


@dataclass(frozen=True)
class ControlSection:
    presets: list[str] = fld(["manual", "hg-normal", "hg-strong", "automated"],
                             doc="preset names by the control frame's preset index")


@dataclass(frozen=True)
class LiveSection:
    spin_s: float = fld(0.001, lo=0.0, hi=0.008, doc="sleep until this long before a deadline, then spin")
    gc: Literal["default", "freeze", "disable"] = fld("freeze", doc="Python's garbage collector during a run: "
                                                  "freeze (collect, then gc.freeze), disable (collect, then off), "
                                                  "default (unchanged)")
    gil_switch_interval_s: float | None = fld(0.0005, gt=0.0, hi=0.005,
                                              doc="how long another thread may hold the GIL while the loop "
                                                  "waits for it (Python's default is 5 ms); null: unchanged")
    sched_fifo_priority: int | None = fld(40, lo=1, hi=99, doc="SCHED_FIFO priority of the loop where permitted "
                                          "(SCHED_RESET_ON_FORK; said at start when refused); null: never asked")
    cpu_affinity: list[int] | None = fld(None, doc="CPU numbers the loop's thread is pinned to (sched_setaffinity; "
                                         "warned about when refused); null: unchanged")
    duration_s: float | None = fld(None, gt=0.0, doc="s: hgs run stops after this long (unless --duration); null: "
                                   "at Ctrl-C or SIGTERM (emulated: after sim.duration_s)")
    shutdown_ramp_s: float = fld(0.5, gt=0.0, hi=0.5, doc="s: the longest a stop (Ctrl-C, SIGTERM, a timed run's "
                                 "end) ramps the torque out before the final zero, disabled frame")
    status_every: int = fld(1, lo=1, doc="send the status frame every N cycles")


@dataclass(frozen=True)
class SimSection:
    plant: str = fld("plant.yaml", doc="the simulated vehicle and steering column (thesis Table 4.4): a YAML "
                     "file, relative to the config file, else the shipped config/")
    driver: str = fld("driver.yaml", doc="the driver model (thesis Tables 4.3-4.5): a YAML file, relative to the "
                      "config file, else the shipped config/")
    condition: Literal["normal", "low-visibility", "declined-attention", "hands-off"] = fld(
        "normal", doc="the emulated driver's condition (thesis Table 4.3; hands-off: no driver torque); "
                      "hgs sim / hgs emulate --condition overrides")
    pulse: bool = fld(False, doc="the emulated driver adds the thesis' 1 N·m, 2 s torque pulse (a driver error) "
                      "at pulse_start_s; hgs sim --pulse / --no-pulse overrides")
    pulse_start_s: float = fld(20.0, lo=0.0, doc="s: when the torque pulse starts, from the start of the "
                               "emulated drive (20 s: on the chapter-4 course's straight)")
    emulate: bool = fld(False, doc="hgs run starts the emulator in-process on the same virtual bus")
    duration_s: float = fld(60.0, gt=0.0, doc="s: an emulated hgs run's length (unless --duration or "
                            "live.duration_s); hgs sim's when the config gives it itself, else the whole course")
    start_offset_m: float = fld(0.0, doc="m: the simulated vehicle starts this far left of the course's "
                                "centreline at its start (negative: right)")
    unit_command_timeout_s: float = fld(0.05, gt=0.0, hi=1.0, doc="the emulated steering unit applies 0 N·m "
                                        "when no valid command arrived for this long (at least two periods of a "
                                        "command sent every N cycles)")


@dataclass(frozen=True)
class UdpSection:
    bind_address: str = fld("127.0.0.1", doc="the address the feed's sockets bind to; another than a loopback "
                            "address takes datagrams from allowed_senders only")
    vehicle_port: int = fld(47810, lo=1, hi=65535, doc="the vehicle-state datagrams (vehicle_feed: udp)")
    control_port: int | None = fld(None, lo=1, hi=65535, doc="the experiment host's control datagrams "
                                   "(instead of the control CAN message); null: control stays on CAN")
    allowed_senders: list[str] = fld([], doc="sender IP addresses taken when bound to a non-loopback address")
    control_key_file: str | None = fld(None, doc="the shared key signing the control datagrams (made at first use, "
                                       "mode 0600); null: $XDG_CONFIG_HOME/hgs_runtime/control.key")
    emulator_address: str = fld("127.0.0.1", doc="where the emulated simulator, hgs feed and hgs replay "
                                "--realtime send their datagrams")


@dataclass(frozen=True)
class Config:
    base: str | None = fld(None, doc="a config file this one is merged over (relative to this file)")
    rate_hz: float = fld(120.0, gt=0.0, hi=1000.0, doc="Hz: the control loop's rate (the thesis' 120 Hz); "
                         "staleness and deadlines count in its periods")
    course: str = fld("chapter4", doc="a name from config/courses/ or a path to a YAML/CSV course")
    preset: str | None = fld(None, doc="name of the preset merged into this file")
    unit: str | None = fld(None, doc="the steering-unit profile: a name from config/units/ or a path to one "
                                     "(none: 'reference', unless protocol.signals maps the steering unit itself)")
    vehicle_feed: Literal["can", "udp"] = fld("can", doc="the simulator's vehicle state as CAN frames or UDP datagrams")
    bus: BusSection = field(default_factory=BusSection)
    protocol: ProtocolSection = field(default_factory=ProtocolSection)
    lane_errors: LaneErrorsSection = field(default_factory=LaneErrorsSection)
    guidance: GuidanceSection = field(default_factory=GuidanceSection)
    limits: LimitsSection = field(default_factory=LimitsSection)
    watchdog: WatchdogSection = field(default_factory=WatchdogSection)
    control: ControlSection = field(default_factory=ControlSection)
    live: LiveSection = field(default_factory=LiveSection)
    sim: SimSection = field(default_factory=SimSection)
    udp: UdpSection = field(default_factory=UdpSection)

    # filled by the loader, not from YAML
    source: str = field(default="<built-in>", metadata={"internal": True})
    base_dir: str = field(default=".", metadata={"internal": True})
    # the key paths the experiment config gives itself (its files but the shipped default.yaml,
    # its preset, --set): a default it leaves alone may follow something else (see gives())
    given: frozenset[str] = field(default=frozenset(), metadata={"internal": True})
    # the key paths its --set overrides give (an error at one of them says so)
    overridden: tuple[str, ...] = field(default=(), metadata={"internal": True})

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def path(self, rel: str) -> Path:
        p = Path(rel)
        return p if p.is_absolute() else Path(self.base_dir) / p

    def gives(self, key: str) -> bool:
        """Whether the experiment config sets ``key`` (a dotted path) itself, rather than leaving
        it at the shipped default: a limit it leaves alone follows the unit's envelope where that
        is tighter, a ``sim.duration_s`` it leaves alone lets ``hgs sim`` run the whole course."""
        return key in self.given

    def file_of(self, key: str) -> str:
        """What an error at ``key`` names as its file: the config file, and the ``--set`` the value
        came from (``(with --set)`` alone when another override may have caused it)."""
        if not self.overridden:
            return self.source
        by = [k for k in self.overridden if key == k or key.startswith((f"{k}.", f"{k}[", f"{k} "))]
        return f"{self.source} (with --set {by[0]}=...)" if by else f"{self.source} (with --set)"

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("base_dir")
        d.pop("given")
        d.pop("overridden")
        return d


# ---------------------------------------------------------------------------
# Generic conversion with key paths


def _optional_inner(tp) -> Any:
    """T of ``T | None`` (the only unions of the schema), else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
        raise TypeError(f"unsupported config type {tp} (only T | None)")
    return None


def _type_name(tp) -> str:
    if tp in _SCALAR_NAMES:
        return _SCALAR_NAMES[tp]
    origin = typing.get_origin(tp)
    inner = _optional_inner(tp)
    if inner is not None:
        return _type_name(inner) + " (or null)"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin is list:
        return f"a list of {_type_name(typing.get_args(tp)[0]).removeprefix('a ').removeprefix('an ')}s"
    if origin is dict or dataclasses.is_dataclass(tp):
        return "a mapping"
    return _SCALAR_NAMES.get(tp, str(tp))


_SCALAR_NAMES = {float: "a number", int: "an integer", bool: "true or false", str: "a string", Any: "any value",
                 str | int: "a string or an integer"}


def _string_or_integer(v, file, key):
    if isinstance(v, str) or (isinstance(v, int) and not isinstance(v, bool)):
        return v
    raise ConfigError(file, key, "a string or an integer", v)


# scalar types: (value, file, key) -> the value, or a ConfigError
_SCALARS: dict[Any, Any] = {
    float: lambda v, file, key: number(v, file, key),
    int: lambda v, file, key: integer(v, file, key),
    bool: lambda v, file, key: boolean(v, file, key),
    str: lambda v, file, key: string(v, file, key),
    str | int: _string_or_integer,
    Any: lambda v, file, key: v,
}


def _convert_optional(inner, value, key: str, file) -> Any:
    if value is None:
        return None
    try:
        return _convert(inner, value, key, file)
    except ConfigError as e:
        if e.key != key:  # an error inside the value (a list item, a nested key)
            raise
        raise e.restated(expected=e.expected + " (or null)") from None


def _convert_list(tp, value, key: str, file) -> list:
    if not isinstance(value, list):
        raise ConfigError(file, key, _type_name(tp), value)
    (inner,) = typing.get_args(tp)
    return [_convert(inner, v, item_key(key, i), file) for i, v in enumerate(value)]


def _convert_dict(tp, value, key: str, file) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(file, key, "a mapping", value)
    kt, vt = typing.get_args(tp)
    return {_convert(kt, k, key, file): _convert(vt, v, join_key(key, k), file) for k, v in value.items()}


def _convert(tp, value, key: str, file) -> Any:
    """``value`` as type ``tp`` of the schema, or a ConfigError naming ``key``."""
    if tp in _SCALARS:
        return _SCALARS[tp](value, file, key)
    origin = typing.get_origin(tp)
    inner = _optional_inner(tp)
    if inner is not None:
        return _convert_optional(inner, value, key, file)
    if origin is Literal:
        if isinstance(value, (dict, list)) or value not in typing.get_args(tp):
            raise ConfigError(file, key, _type_name(tp), value)
        return value
    if origin is list:
        return _convert_list(tp, value, key, file)
    if origin is dict:
        return _convert_dict(tp, value, key, file)
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, key, file)
    raise TypeError(f"unsupported config type {tp}")


def _take_field(r: Reader, name: str, tp, meta: Mapping) -> Any:
    """Field ``name`` of type ``tp`` taken from ``r``, within its bounds (``gt``, ``lo``, ``hi`` of
    :func:`fld`) when it is a number."""
    inner = _optional_inner(tp) if tp not in _SCALARS else None
    scalar = inner if inner is not None else tp
    lo, hi, gt = meta.get("lo"), meta.get("hi"), meta.get("gt")
    bounded = lo is not None or hi is not None or gt is not None
    if scalar is float and bounded:
        low = gt if gt is not None else (lo if lo is not None else -math.inf)
        return r.take_number(name, low, hi if hi is not None else math.inf, lo_open=gt is not None,
                             allow_none=inner is not None)
    value = r.take(name, _type_name(tp))
    if scalar is int and bounded and value is not None:
        return integer(value, r.file, r.path(name), lo=gt + 1 if gt is not None else lo, hi=hi)
    return _convert(tp, value, r.path(name), r.file)


def from_mapping(cls, data, key: str = "", file=None):
    """Build dataclass ``cls`` from a mapping, checking every key and value: the schema is walked
    with the :class:`~.yamlfile.Reader` every YAML file of the project is read with, its numbers
    checked and worded by :mod:`hgs_runtime.values` as everywhere else."""
    r = Reader(file, {} if data is None else data, ConfigError, key)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    r.only(fields)  # an unknown key is named before any value is judged
    kwargs = {name: _take_field(r, name, hints[name], f.metadata) for name, f in fields.items() if r.has(name)}
    return cls(**kwargs)


# ---------------------------------------------------------------------------
# Files, presets, overrides


def read_yaml(path: Path) -> dict:
    """A config or preset file's mapping (duplicate keys refused; see :mod:`hgs_runtime.configuration.yamlfile`)."""
    return read_mapping(path, ConfigError)


def deep_merge(base: dict, over: Mapping) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


_PATH_KEYS = (("course",), ("unit",), ("protocol", "dbc"), ("sim", "plant"), ("sim", "driver"))


def _absolutise(data: dict, folder: Path) -> dict:
    data = dict(data)
    for keys in _PATH_KEYS:
        d: Any = data
        for k in keys[:-1]:
            d = d.get(k) if isinstance(d, dict) else None
            if d is None:
                break
        if isinstance(d, dict) and isinstance(d.get(keys[-1]), str):
            p = Path(d[keys[-1]])
            if not p.is_absolute() and not _is_builtin_name(keys, d[keys[-1]]):
                # copy the nested mapping before editing
                node = data
                for k in keys[:-1]:
                    node[k] = dict(node[k])
                    node = node[k]
                node[keys[-1]] = str((folder / p).resolve())
    return data


def _is_builtin_name(keys, value: str) -> bool:
    # a bare course name ("chapter4") refers to config/courses/NAME.yaml, a bare unit name
    # ("sensodrive") to config/units/NAME.yaml
    if keys == ("unit",):
        return is_profile_name(value)
    return keys == ("course",) and "/" not in value and "." not in value


def config_dir() -> Path:
    """The shipped config folder (repo checkout or installed share)."""
    package = Path(__file__).resolve().parents[1]  # hgs_runtime/
    for cand in (package.parent / "config", package / "_shipped" / "config"):
        if (cand / "default.yaml").exists():
            return cand
    return package.parent / "config"


def preset_folders(near: Path) -> tuple[Path, Path]:
    """Where a preset is looked for, in this order: beside the config, then the shipped ones."""
    return near / "presets", config_dir() / "presets"


def find_preset(name: str, near: Path, file: str | Path | None = None, key: str = "preset") -> Path:
    """The file of the preset ``name`` (:func:`preset_folders`: ``near/presets/``, then the shipped
    ``config/presets/``). An unknown name is a config error at ``file``'s ``key`` (where the name
    came from: a config file's ``preset``, or the command line's ``--preset``) that lists the known
    presets and suggests the closest."""
    folders = preset_folders(near)
    for folder in folders:
        p = folder / f"{name}.yaml"
        if p.exists():
            return p
    avail = sorted({p.stem for f in folders if f.is_dir() for p in f.glob("*.yaml")})
    close = difflib.get_close_matches(str(name), avail, n=1)
    got: Any = Description(f"{name!r} (did you mean {close[0]!r}?)") if close else name
    raise ConfigError(file or near, key, f"a preset name (one of: {', '.join(avail)})", got)


def preset_path(cfg: Config) -> Path | None:
    """The file of the config's preset (None: no preset, or one no longer found)."""
    if not cfg.preset:
        return None
    return next((p for folder in preset_folders(Path(cfg.base_dir)) if (p := folder / f"{cfg.preset}.yaml").exists()),
                None)


def shadowed_presets(cfg: Config) -> list[tuple[Path, Path]]:
    """The presets of ``cfg`` (its ``preset``, ``control.presets``) found beside the config that
    shadow a shipped preset of the same name: (the file used, the shipped file)."""
    names = dict.fromkeys([*([cfg.preset] if cfg.preset else []), *cfg.control.presets])
    out = []
    beside, shipped_folder = preset_folders(Path(cfg.base_dir))
    for name in names:
        used, shipped = beside / f"{name}.yaml", shipped_folder / f"{name}.yaml"
        if used.is_file() and shipped.is_file() and used.resolve() != shipped.resolve():
            out.append((used, shipped))
    return out


def _key_origin(path: Path, key: str) -> Path:
    """The file of ``path``'s base chain whose own mapping sets ``key`` (the nearest: a file's
    value replaces its base's), else ``path``."""
    p: Path | None = path.resolve()
    seen: set[Path] = set()
    while p is not None and p not in seen and p.is_file():
        seen.add(p)
        raw = read_yaml(p)
        if key in raw:
            return path if p == path.resolve() else p  # the file named as it was given
        base = raw.get("base")
        p = None if not isinstance(base, str) else (Path(base) if Path(base).is_absolute() else p.parent / base)
    return path


def read_with_base(path: Path, seen: tuple = ()) -> dict:
    """A config file merged over the file its ``base`` key names (recursively)."""
    path = path.resolve()
    if path in seen:
        raise ConfigError(path, "base", "no cycle of base files", " -> ".join(str(p) for p in (*seen, path)))
    raw = _absolutise(read_yaml(path), path.parent)
    # every file's own keys and values are checked against its own name, before any merge
    # hides them (a base's error names the base, a value a preset replaces is still checked)
    from_mapping(Config, raw, "", path)
    base = raw.get("base")
    if base is None:
        return raw
    if not isinstance(base, str):
        raise ConfigError(path, "base", "a file name (string)", base)
    bpath = Path(base) if Path(base).is_absolute() else path.parent / base
    if not bpath.exists():
        raise ConfigError(path, "base", "an existing config file", str(bpath))
    merged = deep_merge(read_with_base(bpath, (*seen, path)), raw)
    merged["base"] = str(bpath)
    return merged


def parse_override(text: str) -> tuple[list[str], Any]:
    """``key.path=value`` of ``--set``: the key path and the value, read as YAML by the project's
    loader (so ``1e-3`` is a number, as in a file)."""
    if "=" not in text:
        raise ConfigError("--set", text, "key.path=value")
    k, v = text.split("=", 1)
    keys = k.strip().split(".")
    if not all(keys):
        raise ConfigError("--set", k.strip(), "a dotted key path (e.g. limits.max_torque_nm=4)")
    return keys, parse_value(v, "--set", k.strip())


def _split_overrides(overrides, preset: str | None) -> tuple[str | None, list[tuple[list[str], Any]]]:
    """The preset ``--set preset=NAME`` chooses (``--preset``, given, wins) and the other overrides,
    a path among them made absolute against the current directory (a bare course name is kept)."""
    parsed = [parse_override(ov) for ov in overrides]
    for keys, value in parsed:
        if keys == ["preset"] and preset is None:
            preset = value
    rest = [(k, str(Path(v).resolve()) if (tuple(k) in _PATH_KEYS and isinstance(v, str)
                                         and not _is_builtin_name(tuple(k), v)) else v)
            for k, v in parsed if k != ["preset"]]
    return preset, rest


def _merge_preset(raw: dict, preset: Any, folder: Path, origin: tuple[str | Path, str]) -> dict:
    """``raw`` with the preset's file merged over it (its own keys and types checked first);
    ``origin`` is where the preset's name came from, ``(file, key)``, as its errors name it."""
    if not isinstance(preset, str):
        raise ConfigError(origin[0], origin[1], "a preset name (string)", preset)
    ppath = find_preset(preset, folder, *origin)
    praw = read_yaml(ppath)
    if "preset" in praw:
        raise ConfigError(ppath, "preset", "no nested preset in a preset file", praw["preset"])
    from_mapping(Config, praw, "", ppath)
    raw = deep_merge(raw, _absolutise(praw, ppath.parent))
    raw["preset"] = preset
    return raw


def _set_value(raw: dict, keys: list[str], value: Any) -> None:
    """Put one override into the raw mapping, making the sections on its path."""
    node = raw
    for k in keys[:-1]:
        nxt = node.get(k)
        node[k] = dict(nxt) if isinstance(nxt, dict) else {}
        node = node[k]
    node[keys[-1]] = value


def load_config(
    path: str | Path | None = None,
    preset: str | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    data: dict | None = None,
) -> Config:
    """Load, merge and validate a config. ``path=None`` uses ``config/default.yaml``.

    ``--set preset=NAME`` chooses the preset like ``--preset NAME`` (which wins if both are
    given); every other override applies after the preset, so a what-if can change a preset's
    values."""
    path = Path(path) if path is not None else config_dir() / "default.yaml"
    folder = path.resolve().parent
    raw = read_with_base(path) if data is None else _absolutise(data, folder)
    from_option = preset is not None
    preset, parsed = _split_overrides(overrides, preset)
    # where the preset's name came from, as its errors name it
    origin: tuple[str | Path, str] = ("command line", "--preset") if from_option else ("--set", "preset")
    if not preset:
        preset = raw.get("preset")
        origin = (_key_origin(path, "preset") if data is None else path, "preset")
    if preset:
        raw = _merge_preset(raw, preset, folder, origin)
    for keys, value in parsed:
        _set_value(raw, keys, value)
    cfg = from_mapping(Config, raw, "", path if not overrides else f"{path} (with --set)")
    cfg = dataclasses.replace(cfg, source=str(path), base_dir=str(folder))
    if not Path(cfg.protocol.dbc).is_absolute():
        # left at its default: the shipped DBC, wherever the config file lives
        shipped = (config_dir() / cfg.protocol.dbc).resolve()
        cfg = dataclasses.replace(cfg, protocol=dataclasses.replace(cfg.protocol, dbc=str(shipped)))
    cfg = dataclasses.replace(cfg, given=_given_keys(path, data, preset, folder, parsed),
                              overridden=tuple(".".join(keys) for keys, _ in parsed))
    cfg = _limits_within_envelope(cfg)
    try:
        validate(cfg, path)
    except ConfigError as e:
        if e.file != str(path):  # a file the config names (a unit profile, a course)
            raise
        raise e.restated(file=cfg.file_of(e.key)) from None
    unit = unit_profile_path(cfg)
    if unit is not None:  # resolved, as the course and DBC are: a recorded config names the very file
        cfg = dataclasses.replace(cfg, unit=str(unit.resolve()))
    return cfg


def _leaf_keys(section: Any, prefix: str = "") -> set[str]:
    """The dotted key paths of a mapping's values (a mapping inside is walked down)."""
    if not isinstance(section, dict):
        return {prefix} if prefix else set()
    out: set[str] = set()
    for k, v in section.items():
        out |= _leaf_keys(v, join_key(prefix, str(k)))
    return out


def _given_keys(path: Path, data: dict | None, preset: Any, folder: Path, parsed) -> frozenset[str]:
    """The key paths the experiment config gives itself (``limits.max_torque_nm``, ``sim.duration_s``):
    in its files (the shipped ``config/default.yaml`` aside), its preset, its ``--set`` overrides or
    the mapping given."""
    given: set[str] = set()
    shipped = (config_dir() / "default.yaml").resolve()
    if data is not None:
        given |= _leaf_keys(data)
    else:
        p: Path | None = path.resolve()
        while p is not None:  # the base chain (read_with_base has checked it)
            raw = read_yaml(p)
            if p != shipped:
                given |= _leaf_keys(raw)
            base = raw.get("base")
            p = None if not isinstance(base, str) else (Path(base) if Path(base).is_absolute() else p.parent / base).resolve()
    if isinstance(preset, str) and preset:
        given |= _leaf_keys(read_yaml(find_preset(preset, folder, path)))
    for keys, value in parsed:
        given |= _leaf_keys(value, ".".join(keys))
    return frozenset(given)


def _limits_within_envelope(cfg: Config) -> Config:
    """The limits the experiment config does not give itself, tightened to the steering unit's
    envelope (the shipped 5 N·m meets a 3 N·m unit at 3 N·m); a given one is checked against
    the envelope by :func:`validate`, never changed."""
    env, _ = unit_envelope(cfg)
    lim = cfg.limits
    tight = {"max_torque_nm": min(lim.max_torque_nm, env.max_torque),
             "rate_up_nm_per_s": min(lim.rate_up_nm_per_s, env.rate_up),
             "rate_down_nm_per_s": min(lim.rate_down_nm_per_s, env.rate_down),
             "ramp_in_s": max(lim.ramp_in_s, env.min_ramp_in_s),
             "ramp_out_s": max(lim.ramp_out_s, env.min_ramp_out_s)}
    changes = {k: v for k, v in tight.items() if not cfg.gives(f"limits.{k}") and v != getattr(lim, k)}
    return dataclasses.replace(cfg, limits=dataclasses.replace(lim, **changes)) if changes else cfg


def resolve_course_path(cfg: Config) -> Path:
    c = cfg.course
    if _is_builtin_name(("course",), c):
        return config_dir() / "courses" / f"{c}.yaml"
    return cfg.path(c)


def resolve_sim_path(cfg: Config, rel: str) -> Path:
    """A plant or driver file of ``sim``: absolute as given, else beside the config, else shipped."""
    p = Path(rel)
    if p.is_absolute():
        return p
    cand = Path(cfg.base_dir) / p
    return cand if cand.exists() else config_dir() / p


# the buses no steering unit can be on: python-can's in-process and host-local software buses
SOFTWARE_BUSES = ("virtual", "udp_multicast")


def check_enable_on_start(cfg: Config, file) -> None:
    """Guidance that comes on without a host message (``watchdog.enable_on_start``) is the built-in
    demo's; on a bus a real unit may be on, the experiment config says so itself."""
    if cfg.bus.interface in SOFTWARE_BUSES or cfg.gives("watchdog.enable_on_start"):
        return
    if cfg.watchdog.enable_on_start:
        raise ConfigError(file, "watchdog.enable_on_start",
                          f"given in the config itself on bus.interface {cfg.bus.interface!r} (true: guidance "
                          "ramps in at start without a host message; false: it waits for the host's enable "
                          "request)", Description("true, inherited from the shipped default.yaml"))


def check_emulation(cfg: Config) -> None:
    """An emulator in this process is only for python-can's virtual bus."""
    if cfg.sim.emulate and cfg.bus.interface != "virtual":
        raise ConfigError(cfg.file_of("sim.emulate"), "sim.emulate", "false unless bus.interface is 'virtual' "
                          "(run `hgs emulate` as its own process on a real bus)", True)


def check_interface(cfg: Config, file) -> None:
    """``bus.interface`` is one python-can knows (its own and installed plug-ins)."""
    from .can_interfaces import valid_interfaces

    known = valid_interfaces()
    if cfg.bus.interface not in known:
        raise ConfigError(file, "bus.interface", f"a python-can interface (one of: {', '.join(known)})",
                          cfg.bus.interface)


# ---------------------------------------------------------------------------
# The steering unit's safe envelope and the safety switches

# the safety switches -> what is lost when one is off (watchdog.acknowledge_off names them)
SAFETY_SWITCHES = {
    "foreign_command_faults": "the FOREIGN_COMMAND fault (a second controller on the bus)",
    "turn_signal_inhibits": "the LANE_CHANGE reaction to the turn signal",
    "control_timeout_s": "the withdrawal of the enable request when the experiment host goes silent",
    "control_integrity": "the CRC and counter checks of the experiment host's control message",
}


def _control_messages(cfg: Config) -> list[str]:
    """The CAN messages the control group is mapped to (none when control comes as datagrams)."""
    if cfg.udp.control_port is not None:
        return []
    refs = cfg.protocol.signals.get("control", {}).values()
    return list(dict.fromkeys(str(ref).split(".")[0] for ref in refs))


def _without_integrity(integrity: Mapping[str, str]) -> bool:
    """Whether a message's ``protocol.messages`` entry lacks a CRC (or checksum) or a counter."""
    has_checksum = "crc" in integrity or integrity.get("checksum", "none") != "none"
    return not has_checksum or "counter" not in integrity


def switched_off_by(cfg: Config, name: str) -> str | None:
    """The key that switches the safety switch ``name`` off in ``cfg`` (None: it is on)."""
    wd = cfg.watchdog
    if name == "turn_signal_inhibits":
        if not wd.turn_signal_inhibits:
            return "watchdog.turn_signal_inhibits"
        return "protocol.turn_signal_active" if not cfg.protocol.turn_signal_active else None
    if name == "control_timeout_s":
        return "watchdog.control_timeout_s" if wd.control_timeout_s is None else None
    if name == "control_integrity":
        bare = [m for m in _control_messages(cfg) if _without_integrity(cfg.protocol.messages.get(m, {}))]
        return f"protocol.messages.{bare[0]}" if bare else None
    return None if getattr(wd, name) else f"watchdog.{name}"


# what the key that switches a safety switch off must be instead
_SWITCH_ON = {
    "watchdog.foreign_command_faults": ("true", Description("false")),
    "watchdog.turn_signal_inhibits": ("true", Description("false")),
    "protocol.turn_signal_active": ("at least one raw value", []),
    "watchdog.control_timeout_s": ("a time in seconds", None),
}


def _switch_on(key: str) -> tuple[str, Any]:
    """What ``key`` must be for its safety switch to be on, and what it is instead."""
    if key.startswith("protocol.messages."):
        return "a CRC (crc or checksum) and a counter", Description("no CRC or no counter")
    return _SWITCH_ON[key]


def unit_envelope(cfg: Config) -> tuple[Envelope, Path]:
    """The safe envelope of the config's steering unit (its profile's ``envelope:`` section) and
    the profile file it comes from. A config that maps the unit inline (no profile) is held to
    the reference unit's envelope."""
    path = unit_profile_path(cfg) or profile_path(DEFAULT_UNIT, cfg.source, cfg.base_dir, config_dir() / "units")
    profile = load_profile(path)
    return profile.envelope, Path(profile.path)


def check_within_envelope(cfg: Config, env: Envelope, env_file: Path, file) -> None:
    """The experiment config's limits may only tighten the unit's envelope (the checker enforces the envelope)."""
    lim = cfg.limits
    where = f"the steering unit's envelope ({env.describe()}; {env_file})"
    checks = (
        ("max_torque_nm", lim.max_torque_nm, env.max_torque, "at most", "N·m"),
        ("rate_up_nm_per_s", lim.rate_up_nm_per_s, env.rate_up, "at most", "N·m/s"),
        ("rate_down_nm_per_s", lim.rate_down_nm_per_s, env.rate_down, "at most", "N·m/s"),
        ("ramp_in_s", lim.ramp_in_s, env.min_ramp_in_s, "at least", "s"),
        ("ramp_out_s", lim.ramp_out_s, env.min_ramp_out_s, "at least", "s"),
    )
    for name, value, bound, relation, unit in checks:
        inside = value <= bound if relation == "at most" else value >= bound
        if not inside:
            raise ConfigError(file, f"limits.{name}", f"{relation} {bound:g} {unit}, from {where}", value)
    check_command_rate(cfg, env, env_file, file)


def check_command_rate(cfg: Config, env: Envelope, env_file: Path, file, every: int = 0,
                       period_at: tuple[Any, str] | None = None) -> None:
    """The envelope's rates judge the frames the unit receives: the command messages' rate (the
    loop's ``rate_hz``, or every ``every``-th cycle's, their ``period_s``, declared at
    ``period_at``: (file, key)) within min_rate_hz..max_rate_hz, and the limiter's growth
    between two of them within max_step_nm. ``every`` 0: the message periods are not known yet
    (the config alone): what holds whatever they are — the loop no slower than min_rate_hz (no
    command goes out faster than the loop) and the growth over one loop period."""
    lim = cfg.limits
    where = f"the steering unit's envelope ({env.describe()}; {env_file})"
    rate = cfg.rate_hz / max(every, 1)  # Hz, the command messages'
    period = 1.0 / rate  # s
    too_fast = every > 0 and rate > env.max_rate_hz
    if rate < env.min_rate_hz or too_fast:
        if period_at is None:
            raise ConfigError(file, "rate_hz", f"{env.min_rate_hz:g} to {env.max_rate_hz:g} Hz, from {where}",
                              cfg.rate_hz)
        allowed = (f"a command period of {1.0 / env.max_rate_hz:.4g} to {1.0 / env.min_rate_hz:.4g} s "
                   f"(min_rate_hz {env.min_rate_hz:g} to max_rate_hz {env.max_rate_hz:g}), from {where}")
        raise ConfigError(period_at[0], period_at[1], allowed, Description(f"{period:.4g} s ({rate:.4g} Hz)"))
    growth = lim.rate_up_nm_per_s / rate  # the limiter's largest growth from one frame to the next
    if growth > env.max_step:
        at = f"rate_hz {cfg.rate_hz:g}" if every <= 1 else f"a command period of {period:.4g} s"
        raise ConfigError(cfg.file_of("limits.rate_up_nm_per_s") if every > 0 else file, "limits.rate_up_nm_per_s",
                          f"at most {env.max_step * rate:g} N·m/s at {at} (a growth of at most max_step_nm "
                          f"{env.max_step:g} N·m a frame), from {where}", lim.rate_up_nm_per_s)


def check_safety_switches(cfg: Config, file) -> None:
    """A safety switch that is off needs its name in ``watchdog.acknowledge_off`` (and the reverse)."""
    wd = cfg.watchdog
    for i, name in enumerate(wd.acknowledge_off):
        if name not in SAFETY_SWITCHES:
            raise ConfigError(file, f"watchdog.acknowledge_off[{i}]",
                              f"the name of a safety switch (one of: {', '.join(SAFETY_SWITCHES)})", name)
        if switched_off_by(cfg, name) is None:
            raise ConfigError(file, f"watchdog.acknowledge_off[{i}]",
                              f"a switch that is set to false or off (nothing in the config switches {name} off)",
                              name)
    for key, name, lost in safety_switches_off(cfg):
        if name not in wd.acknowledge_off:
            expected, got = _switch_on(key)
            raise ConfigError(file, key, f"{expected}, or '{name}' listed in watchdog.acknowledge_off "
                              f"(this value switches off {lost})", got)


def safety_switches_off(cfg: Config) -> list[tuple[str, str, str]]:
    """The safety switches that are off: the key that switches each off, its name, what it switches off."""
    off = [(switched_off_by(cfg, name), name, lost) for name, lost in SAFETY_SWITCHES.items()]
    return [(key, name, lost) for key, name, lost in off if key is not None]


def validate(cfg: Config, file) -> None:
    """Cross-field checks that a single key cannot express."""
    check_interface(cfg, file)
    lim = cfg.limits
    shortest = min(x for x in (lim.ramp_out_s, cfg.live.shutdown_ramp_s) if x > 0)
    if lim.rate_down_nm_per_s < lim.max_torque_nm / shortest:
        raise ConfigError(
            file, "limits.rate_down_nm_per_s",
            f"at least max_torque_nm / min(ramp_out_s, live.shutdown_ramp_s) = {lim.max_torque_nm / shortest:g} "
            "so that no ramp-out is slowed by the rate limit",
            lim.rate_down_nm_per_s,
        )
    if lim.ramp_out_s > cfg.live.shutdown_ramp_s:
        raise ConfigError(
            file, "limits.ramp_out_s",
            f"at most live.shutdown_ramp_s ({cfg.live.shutdown_ramp_s:g} s), so that a stop ramps out "
            "completely before the final zero frame", lim.ramp_out_s)
    period = 1.0 / cfg.rate_hz
    if cfg.guidance.max_derivative_dt_s < 2 * period:
        raise ConfigError(
            file, "guidance.max_derivative_dt_s",
            f"at least two periods ({2 * period:g} s), or the differentiator restarts on every sample",
            cfg.guidance.max_derivative_dt_s)
    if cfg.watchdog.late_threshold_s >= period:
        raise ConfigError(file, "watchdog.late_threshold_s", f"less than one period ({period:g} s)",
                          cfg.watchdog.late_threshold_s)
    le = cfg.lane_errors
    if le.far_time_s < le.near_time_s:
        raise ConfigError(file, "lane_errors.far_time_s", f"a value >= near_time_s ({le.near_time_s})", le.far_time_s)
    wd = cfg.watchdog
    if wd.invalid_frames_to_fault > wd.invalid_window_frames:
        raise ConfigError(
            file, "watchdog.invalid_frames_to_fault",
            f"a value <= invalid_window_frames ({wd.invalid_window_frames})", wd.invalid_frames_to_fault,
        )
    if wd.deadline_misses_to_fault > wd.deadline_miss_window_cycles:
        raise ConfigError(
            file, "watchdog.deadline_misses_to_fault",
            f"a value <= deadline_miss_window_cycles ({wd.deadline_miss_window_cycles})",
            wd.deadline_misses_to_fault,
        )
    validate_udp(cfg, file)
    dbc = Path(cfg.protocol.dbc)
    if not dbc.exists():
        raise ConfigError(file, "protocol.dbc", "an existing DBC file", str(dbc))
    course = resolve_course_path(cfg)
    if not course.exists():
        raise ConfigError(file, "course", "an existing course file (YAML or CSV)", str(course))
    check_safety_switches(cfg, file)
    check_enable_on_start(cfg, file)
    env, env_file = unit_envelope(cfg)
    check_within_envelope(cfg, env, env_file, file)
    check_bus_rates(load_profile(env_file), cfg.bus, file)


def inline_unit(cfg: Config) -> bool:
    """Does the config's protocol section map the steering unit itself (the form before unit
    profiles, e.g. a trial recorded then)? Then no profile is used."""
    return cfg.unit is None and bool(cfg.protocol.signals.get("steering") or cfg.protocol.signals.get("command"))


def unit_profile_path(cfg: Config) -> Path | None:
    """The profile file of the config's ``unit`` (``reference`` when unset), None for an inline mapping."""
    if inline_unit(cfg):
        return None
    if cfg.unit is not None and (cfg.protocol.signals.get("steering") or cfg.protocol.signals.get("command")):
        raise ConfigError(cfg.file_of("protocol.signals.steering"), "protocol.signals.steering",
                          "the steering and command signals in the unit profile only (unit is set)",
                          Description("a mapping here as well"))
    return profile_path(cfg.unit or DEFAULT_UNIT, cfg.source, cfg.base_dir, config_dir() / "units")


def _ip_address(text: str, file, key: str):
    import ipaddress

    try:
        return ipaddress.ip_address(text)
    except ValueError:
        raise ConfigError(file, key, "an IP address (e.g. 127.0.0.1)", text) from None


def validate_udp(cfg: Config, file) -> None:
    """The network feed's addresses and ports (see :mod:`hgs_runtime.netfeed.receiver`)."""
    u = cfg.udp
    bind = _ip_address(u.bind_address, file, "udp.bind_address")
    for i, a in enumerate(u.allowed_senders):
        _ip_address(a, file, f"udp.allowed_senders[{i}]")
    _ip_address(u.emulator_address, file, "udp.emulator_address")
    uses_udp = cfg.vehicle_feed == "udp" or u.control_port is not None
    if uses_udp and not bind.is_loopback and not u.allowed_senders:
        raise ConfigError(file, "udp.allowed_senders",
                          f"at least one sender address when udp.bind_address ({u.bind_address}) is not a "
                          "loopback address", [])
    if cfg.vehicle_feed == "udp" and u.control_port == u.vehicle_port:
        raise ConfigError(file, "udp.control_port", f"a port other than udp.vehicle_port ({u.vehicle_port})",
                          u.control_port)


def to_yaml(cfg: Config) -> str:
    return yaml.safe_dump(cfg.to_dict(), sort_keys=False, default_flow_style=None)
