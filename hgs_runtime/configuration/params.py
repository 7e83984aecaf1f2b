"""Assemble the step's parameters from a validated config (DBC, course, presets)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Sequence

from dataclasses import asdict

from .settings import (DEFAULT_DBC, Config, ConfigError, config_dir, GuidanceSection, check_command_rate, deep_merge,
                     find_preset, from_mapping, read_with_base, read_yaml, resolve_course_path, safety_switches_off,
                     unit_envelope, unit_profile_path)
from ..core.checker import Envelope
from ..logs import get_logger
from ..core.guidance import Gains
from ..core.limits import Limits
from ..core.command import CommandConfig, zero_frame_reads_back
from ..core.feeds import FeedConfig
from ..core.host import HostConfig
from ..core.lane import LaneConfig
from ..protocol import ProtocolError, build_protocol
from .dbc_files import load_dbc, load_dbcs, relocated
from ..core.step import StepConfig, StepParams
from ..core.supervisor import Ramps
from .profiles import UnitProfile, free_block_text, load_profile, merged_messages
from ..values import Description
from ..core.watchdog import WatchdogConfig


log = get_logger("hgs.config")


class _Messages:
    """The messages of several DBC files, as :func:`build_protocol` reads a database."""

    def __init__(self, messages: list) -> None:
        self.messages = messages


def _read_dbc(cfg: Config, path: str, key: str, file: str):
    try:
        return load_dbc(path)
    except Exception as e:  # cantools raises several types for a bad DBC
        raise ConfigError(file, key, "a readable DBC file", f"{path}: {e}") from None


def _profile_dbcs(profile: UnitProfile, files: list[str]) -> tuple[list, list[str]]:
    """The profile's DBC files, as the vendor publishes them (:mod:`.dbc_files`), and
    the warnings of reading them."""
    mapped = {str(ref if isinstance(ref, str) else ref.get("signal", "")).split(".")[0]
              for g in profile.signals.values() for ref in g.values()}
    try:
        loaded = load_dbcs(files, sorted(mapped), "dbc")
    except ProtocolError as e:
        raise ConfigError(profile.path, e.key, e.expected, Description(e.got)) from None
    db, warnings = loaded
    return list(db.messages), list(warnings)


def _unit_database(cfg: Config, profile: UnitProfile):
    """The runtime's own DBC and the profile's, one set of messages. A profile on the shipped
    reference DBC (the reference profile) reads the runtime's DBC instead, so a config that
    replaces ``protocol.dbc`` replaces it for the steering unit too."""
    own_path, *vendor_files = dbc_files(cfg, profile)
    own = _read_dbc(cfg, own_path, "protocol.dbc", cfg.file_of("protocol.dbc")) if profile.runtime_dbc is None \
        else _read_dbc(cfg, own_path, "runtime_dbc", profile.path)
    messages = relocated(own.messages, profile.runtime_ids)  # the runtime's own at the profile's block, if any
    names = {m.name: own_path for m in messages}
    vendor, warnings = _profile_dbcs(profile, vendor_files) if vendor_files else ([], [])
    for m in vendor:
        if m.name in names:
            raise ConfigError(profile.path, "dbc", f"message names of their own (the runtime's DBC "
                              f"{own_path} has {m.name} too)", m.name)
        names[m.name] = "profile"
        messages.append(m)
    return _Messages(messages), "; ".join(dict.fromkeys((*vendor_files, own_path))), warnings


def dbc_files(cfg: Config, profile: UnitProfile | None) -> list[str]:
    """The DBC files of ``cfg`` with its unit ``profile``: the runtime's own first (the profile's
    ``runtime_dbc``, else ``protocol.dbc``), then the profile's vendor files (the shipped reference
    DBC, which the runtime's stands in for, and the runtime's own left out)."""
    own_path = (profile.runtime_dbc if profile is not None else None) or cfg.protocol.dbc
    if profile is None:
        return [own_path]
    reference = str((config_dir() / DEFAULT_DBC).resolve())
    return [own_path, *(p for p in profile.dbc if p not in (reference, str(Path(own_path).resolve())))]


def load_unit_profile(cfg: Config) -> UnitProfile | None:
    """The config's steering-unit profile (None: the config maps the unit inline)."""
    path = unit_profile_path(cfg)
    return load_profile(path) if path is not None else None


def load_protocol(cfg: Config, profile: UnitProfile | None = None):
    """The protocol of the config and its unit profile (``profile`` given: that one)."""
    pc = cfg.protocol
    profile = profile or load_unit_profile(cfg)
    ready: Sequence[int]
    fault: Sequence[int]
    if profile is None:
        db = _read_dbc(cfg, pc.dbc, "protocol.dbc", cfg.file_of("protocol.dbc"))
        dbc_path, signals, messages = pc.dbc, pc.signals, pc.messages
        warnings = []
        ready, fault, idle, active, step = pc.unit_state_ready, pc.unit_state_fault, None, None, pc.max_counter_step
    else:
        db, dbc_path, warnings = _unit_database(cfg, profile)
        signals = {**{g: v for g, v in pc.signals.items() if g not in profile.signals}, **profile.signals}
        messages = merged_messages(profile, pc.messages)
        # the states in which the unit takes torque: with a lifecycle, only when it is on
        ready = profile.active if profile.lifecycle is not None else (*profile.ready, *profile.active)
        fault = profile.fault
        idle = profile.ready[0] if profile.ready else (profile.active[0] if profile.active else None)
        active = profile.active[0] if profile.active else idle
        step = profile.max_counter_step
    try:
        protocol = build_protocol(
            db, dbc_path, signals, messages, pc.unit_overrides, ready, fault, pc.turn_signal_active, step,
            profile_groups=profile.signals if profile else (), profile_messages=profile.messages if profile else (),
            unit_state_idle=idle, unit_state_active=active)
    except ProtocolError as e:
        file = profile.path if profile is not None and not e.key.startswith("protocol.") else cfg.file_of(e.key)
        raise ConfigError(file, e.key, e.expected, Description(e.got)) from None
    return dataclasses.replace(protocol, load_warnings=tuple(warnings)) if warnings else protocol


def load_course_for(cfg: Config):
    from ..course import CourseError
    from .course_file import load_course

    path = resolve_course_path(cfg)
    try:
        return load_course(path)
    except CourseError as e:
        raise ConfigError(cfg.file_of("course"), "course", f"a valid course file ({e})") from None


def preset_gains(cfg: Config) -> tuple[tuple[str, ...], tuple[Gains, ...]]:
    names, gains = [], []
    base = Path(cfg.base_dir)
    for i, name in enumerate(cfg.control.presets):
        try:
            path = find_preset(name, base, cfg.source)
        except ConfigError as e:
            key = f"control.presets[{i}]"
            raise ConfigError(cfg.file_of(key), key, e.expected, e.got) from None  # (with its "did you mean")
        # merged as --preset would merge it, so a partial preset keeps the file's other gains
        gcfg = from_mapping(GuidanceSection, deep_merge(asdict(cfg_without_preset(cfg).guidance),
                                                       read_yaml(path).get("guidance", {})), "guidance", path)
        names.append(name)
        gains.append(Gains.from_config(gcfg.gains))
    return tuple(names), tuple(gains)


def cfg_without_preset(cfg: Config) -> Config:
    """The config as its file gives it, before any preset (the base a preset merges over)."""
    path = Path(cfg.source)
    if not cfg.preset or not path.is_file():
        return cfg
    raw = read_with_base(path)
    raw.pop("preset", None)
    return from_mapping(Config, raw, "", path)


def check_command_signal(cfg: Config, cmd, field, limits: Limits, extra: tuple = (), profile=None) -> None:
    """The command signal must carry ±max_torque exactly enough, and a zero frame must read
    back as exactly 0 N·m and disabled; otherwise no frame the checker passes would mean
    what it says."""
    if profile is not None:
        file, key = profile.path, f"signals.command.torque_request ({cmd.name}.{field.name})"
    else:
        key = f"protocol.signals.command.torque_request ({cmd.name}.{field.name})"
        file = cfg.file_of(key)
    lo_raw = -(field.mask + 1) // 2 if field.sign_bit else 0
    hi_raw = field.mask // 2 if field.sign_bit else field.mask
    ends = sorted((lo_raw * field.factor + field.offset, hi_raw * field.factor + field.offset))
    lo, hi = max(ends[0], field.minimum), min(ends[1], field.maximum)
    if cmd.signs and cmd.signs[cmd.logical.index("torque_request")]:  # sign-magnitude: the magnitude either way
        lo, hi = -hi, hi
    if not (lo <= -limits.max_torque and limits.max_torque <= hi):
        raise ConfigError(file, key, f"a signal whose range covers ±limits.max_torque_nm ({limits.max_torque:g} N·m)",
                          Description(f"{lo:g}..{hi:g} N·m"))
    if abs(field.factor) > limits.max_torque / 100.0:
        raise ConfigError(file, key, f"a resolution of at most 1 % of the bound ({limits.max_torque / 100.0:g} N·m)",
                          Description(f"{abs(field.factor):g} N·m"))
    lc = profile.lifecycle if profile is not None else None
    if not zero_frame_reads_back(cmd, extra, lc.switch_on[-1].request if lc else -1, lc.idle if lc else 0):
        raise ConfigError(file, key, "a layout in which a zero, disabled command encodes to exactly "
                          "0 N·m and enable 0 (check the signal's offset)")


def _check_course_offset(cfg: Config, course) -> None:
    wd, le = cfg.watchdog, cfg.lane_errors
    lane_change_at = course.lane_width / 2.0 + wd.lane_change_margin_m
    if le.max_course_offset_m <= lane_change_at:
        raise ConfigError(cfg.file_of("lane_errors.max_course_offset_m"), "lane_errors.max_course_offset_m",
                          f"more than half the lane width plus watchdog.lane_change_margin_m "
                          f"({lane_change_at:g} m), or a lane change would look like leaving the course",
                          le.max_course_offset_m)


def _check_distinct_ids(cfg: Config, protocol, profile=None) -> None:
    from ..protocol.datagrams import UDP_IDS

    seen: dict[int, str] = {}
    for m in protocol.messages():
        file, key = (profile.path, "runtime_dbc") if profile is not None else \
            (cfg.file_of("protocol.signals"), "protocol.signals")
        if m.frame_id in UDP_IDS:
            raise ConfigError(file, key, "ids other than those reserved for the network feed's datagrams in the "
                              "log (0x1F5D0001, 0x1F5D0002)", Description(f"{hex(m.frame_id)} for {m.name}"))
        if m.frame_id in seen:
            choices = free_block_text(protocol, profile) if profile is not None else ""
            raise ConfigError(file, key, "distinct arbitration ids for the mapped messages (11- and 29-bit alike)"
                              + choices, Description(f"{hex(m.frame_id)} for {seen[m.frame_id]} and {m.name}"))
        seen[m.frame_id] = m.name


def steering_slack(protocol, stale_periods: float, period: float) -> tuple:
    """Per steering message (when there are several), how much longer than ``stale_periods``
    loop periods it may stay silent: the same number of its own, longer, period (``period_s``)."""
    parts = protocol.steering_parts
    if len(parts) < 2:
        return ()
    return tuple(stale_periods * max(0.0, m.period - period) for m in parts)


def check_steering_period(cfg: Config, protocol, profile: UnitProfile | None = None) -> None:
    """A unit with one steering message: its declared period fits within the staleness limit
    (``watchdog.stale_periods`` loop periods; several messages get the slack of
    :func:`steering_slack` instead), else every gap between its frames would fault the feed."""
    if len(protocol.steering_parts) > 1 or protocol.steering.period == 0.0:
        return
    msg, period = protocol.steering, cfg.period_s
    # the loop sees a frame at the first cycle after it arrives: frames P apart are seen up to
    # floor(P / T) + 1 cycles apart
    needed = math.floor(msg.period / period + PERIOD_TOLERANCE) + 1
    if needed <= cfg.watchdog.stale_periods:
        return
    file, key = period_key(cfg, msg.name, profile)
    raise ConfigError(cfg.file_of("watchdog.stale_periods"), "watchdog.stale_periods",
                      f"at least {needed} for the steering message {msg.name}, which comes every {msg.period:.4g} s "
                      f"({file}: {key}; the loop sees its frames up to {needed} cycles of {period:.4g} s apart, and "
                      "the feed is stale after stale_periods of them)", cfg.watchdog.stale_periods)


# a message period within this share of a whole number of loop periods is that number of them
PERIOD_TOLERANCE = 1e-3


def period_key(cfg: Config, name: str, profile: UnitProfile | None = None) -> tuple[str, str]:
    """(file, key) of message ``name``'s ``period_s``: in the unit's profile when it lists the
    message, else in the config's protocol section."""
    if profile is not None and name in profile.messages:
        return profile.path, f"messages.{name}.period_s"
    key = f"protocol.messages.{name}.period_s"
    return cfg.file_of(key), key


def _every(n: int, period: float) -> str:
    """A period of ``n`` loop cycles in words: "0.025 (every 3 cycles)"."""
    return f"{n * period:.4g} (every {'cycle' if n == 1 else f'{n} cycles'})"


def message_every(cfg: Config, codec, profile: UnitProfile | None = None) -> int:
    """Every how many loop cycles an outgoing message goes out: its ``period_s`` is 0 (the
    loop's), the loop's period or a whole multiple of it (within 0.1 %); any other, a shorter
    one too, is refused, naming the nearest whole multiples."""
    period = cfg.period_s
    if codec.period == 0.0:
        return 1
    n = codec.period / period
    nearest = max(1, math.floor(n + 0.5))
    if abs(n - nearest) <= PERIOD_TOLERANCE * n:
        return nearest
    lo = max(1, math.floor(n))
    file, key = period_key(cfg, codec.name, profile)
    raise ConfigError(file, key, f"0 or the loop's period ({period:.4g} s at rate_hz {cfg.rate_hz:g}) or a whole "
                      f"multiple of it, the nearest {_every(lo, period)} or {(lo + 1) * period:.4g} (every {lo + 1})",
                      codec.period)


def send_every(cfg: Config, protocol, profile: UnitProfile | None = None) -> int:
    """Every how many loop cycles the command messages go out (:func:`message_every`); they are
    sent together, so the further ones (``command_extra``) must have the torque command's period."""
    cmd = protocol.command
    every = message_every(cfg, cmd, profile)
    for extra in protocol.command_extra:
        if message_every(cfg, extra, profile) != every:
            file, key = period_key(cfg, extra.name, profile)
            raise ConfigError(file, key, f"the period of the command message {cmd.name}: "
                              f"{_every(every, cfg.period_s)} (the command messages are sent together)",
                              extra.period)
    return every


def step_config(cfg: Config, protocol, gains: Gains, preset_gains: tuple[Gains, ...],
                preset_names: tuple[str, ...], initial_preset: int, limits: Limits, envelope: Envelope,
                lifecycle=None, every: int = 1) -> StepConfig:
    """The step's tunables from a validated config (every phase's, by name)."""
    wd, le, period = cfg.watchdog, cfg.lane_errors, cfg.period_s
    stale_after = wd.stale_periods * period + 1e-9
    return StepConfig(
        period=period,
        feeds=FeedConfig(stale_after=stale_after, pair_window=2 * period + 1e-9,
                         invalid_window=wd.invalid_window_frames, max_counter_step=protocol.max_counter_step,
                         steering_slack=steering_slack(protocol, wd.stale_periods, period),
                         udp_vehicle=cfg.vehicle_feed == "udp", udp_control=cfg.udp.control_port is not None,
                         control_resync=wd.control_timeout_s if wd.control_timeout_s is not None else math.inf),
        lane=LaneConfig(t_near=le.near_time_s, t_far=le.far_time_s,
                        use_sideslip=le.movement_direction == "yaw+sideslip",
                        diff_tau=cfg.guidance.derivative_time_constant_s,
                        diff_max_dt=cfg.guidance.max_derivative_dt_s),
        host=HostConfig(enable_on_start=wd.enable_on_start,
                        control_timeout=wd.control_timeout_s if wd.control_timeout_s is not None else math.inf,
                        gains=gains, preset_gains=preset_gains, preset_names=preset_names),
        watchdog=WatchdogConfig(
            stale_after=stale_after, invalid_to_fault=wd.invalid_frames_to_fault,
            foreign_command_faults=wd.foreign_command_faults,
            unit_state_fault=frozenset(protocol.unit_state_fault), unit_state_ready=frozenset(protocol.unit_state_ready),
            miss_window=wd.deadline_miss_window_cycles, misses_to_fault=wd.deadline_misses_to_fault,
            min_speed=wd.min_speed_mps, max_course_offset=le.max_course_offset_m,
            lane_change_margin=wd.lane_change_margin_m, turn_signal_inhibits=wd.turn_signal_inhibits,
            turn_signal_active=frozenset(protocol.turn_signal_active)),
        ramps=Ramps(ramp_in_s=limits.ramp_in_s, ramp_out_s=limits.ramp_out_s, rearm_s=wd.lane_change_rearm_s),
        command=CommandConfig(limits=limits, envelope=envelope, period=period, every=every),
        status_every=cfg.live.status_every,
        initial_preset=initial_preset,
        lifecycle=lifecycle,
    )


def build_params(cfg: Config, course=None, protocol=None, profile: UnitProfile | None = None) -> StepParams:
    """The step's parameters of ``cfg``: its protocol, course and unit profile as given, or read."""
    profile = profile or load_unit_profile(cfg)
    protocol = protocol or load_protocol(cfg, profile)
    course = course or load_course_for(cfg)
    names, gains = preset_gains(cfg)
    initial = names.index(cfg.preset) if cfg.preset in names else -1
    if initial >= 0:
        # the run starts with the merged config's gains (preset + --set), not the bare preset file
        gains = gains[:initial] + (Gains.from_config(cfg.guidance.gains),) + gains[initial + 1:]
    cmd = protocol.command
    torque_field = cmd.fields[cmd.logical.index("torque_request")]
    limits = Limits.from_config(cfg.limits, torque_field.factor)
    check_command_signal(cfg, cmd, torque_field, limits, protocol.command_extra, profile)
    _check_distinct_ids(cfg, protocol, profile)
    _check_course_offset(cfg, course)
    check_steering_period(cfg, protocol, profile)
    unit_env, env_file = unit_envelope(cfg)
    every = send_every(cfg, protocol, profile)
    check_command_rate(cfg, unit_env, env_file, cfg.file_of("rate_hz"), every,
                       period_key(cfg, cmd.name, profile) if every > 1 else None)
    envelope = unit_env.for_signal(torque_field.factor)
    for key, name, lost in safety_switches_off(cfg):
        log.warning("safety_switch_off", key=key, switch=name, switches_off=lost, acknowledged=True)
    lifecycle = profile.lifecycle if profile is not None else None
    config = step_config(cfg, protocol, Gains.from_config(cfg.guidance.gains), gains, names, initial, limits,
                         envelope, lifecycle, every)
    return StepParams(config, protocol, course)
