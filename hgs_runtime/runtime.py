"""Assemble the step's parameters from a validated config (DBC, course, presets)."""

from __future__ import annotations

import math
from pathlib import Path

from dataclasses import asdict

from .config import (Config, ConfigError, GuidanceConfig, deep_merge, find_preset, from_mapping, read_with_base,
                     read_yaml, resolve_course_path, safety_switches_off, unit_envelope)
from .checker import Envelope
from .logs import get_logger
from .guidance import Gains
from .limits import Limits
from .command import CommandConfig, zero_frame_reads_back
from .feeds import FeedConfig
from .host import HostConfig
from .lane import LaneConfig
from .protocol import ProtocolError, build_protocol, load_dbc
from .step import StepConfig, StepParams
from .supervisor import Ramps
from .watchdog import WatchdogConfig


log = get_logger("hgs.config")


def load_protocol(cfg: Config):
    pc = cfg.protocol
    try:
        db = load_dbc(pc.dbc)
    except Exception as e:  # cantools raises several types for a bad DBC
        raise ConfigError(cfg.source, "protocol.dbc", "a readable DBC file", f"{pc.dbc}: {e}") from None
    try:
        return build_protocol(
            db, pc.dbc, pc.signals, pc.messages, pc.unit_overrides,
            pc.unit_state_ready, pc.unit_state_fault, pc.turn_signal_active, pc.max_counter_step,
        )
    except ProtocolError as e:
        raise ConfigError(cfg.source, e.key, e.message) from None


def load_course_for(cfg: Config):
    from .course import CourseError, load_course

    path = resolve_course_path(cfg)
    try:
        return load_course(path)
    except CourseError as e:
        raise ConfigError(cfg.source, "course", f"a valid course file ({e})") from None


def preset_gains(cfg: Config) -> tuple[tuple[str, ...], tuple[Gains, ...]]:
    names, gains = [], []
    base = Path(cfg.base_dir)
    for i, name in enumerate(cfg.control.presets):
        try:
            path = find_preset(name, base, cfg.source)
        except ConfigError as e:
            raise ConfigError(cfg.source, f"control.presets[{i}]", e.expected, name) from None
        # merged as --preset would merge it, so a partial preset keeps the file's other gains
        gcfg = from_mapping(GuidanceConfig, deep_merge(asdict(cfg_without_preset(cfg).guidance),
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


def check_command_signal(cfg: Config, cmd, field, limits: Limits) -> None:
    """The command signal must carry ±max_torque exactly enough, and a zero frame must read
    back as exactly 0 N·m and disabled; otherwise no frame the checker passes would mean
    what it says."""
    key = f"protocol.signals.command.torque_request ({cmd.name}.{field.name})"
    lo_raw = -(field.mask + 1) // 2 if field.sign_bit else 0
    hi_raw = field.mask // 2 if field.sign_bit else field.mask
    ends = sorted((lo_raw * field.factor + field.offset, hi_raw * field.factor + field.offset))
    lo, hi = max(ends[0], field.minimum), min(ends[1], field.maximum)
    if not (lo <= -limits.max_torque and limits.max_torque <= hi):
        raise ConfigError(cfg.source, key, f"a signal whose range covers ±limits.max_torque_nm "
                          f"({limits.max_torque:g} N·m); it carries {lo:g}..{hi:g} N·m")
    if abs(field.factor) > limits.max_torque / 100.0:
        raise ConfigError(cfg.source, key, f"a resolution of at most 1 % of the bound "
                          f"({limits.max_torque / 100.0:g} N·m); it has {abs(field.factor):g} N·m")
    if not zero_frame_reads_back(cmd):
        raise ConfigError(cfg.source, key, "a layout in which a zero, disabled command encodes to exactly "
                          "0 N·m and enable 0 (check the signal's offset)")


def _check_course_offset(cfg: Config, course) -> None:
    wd, le = cfg.watchdog, cfg.lane_errors
    lane_change_at = course.lane_width / 2.0 + wd.lane_change_margin_m
    if le.max_course_offset_m <= lane_change_at:
        raise ConfigError(cfg.source, "lane_errors.max_course_offset_m",
                          f"more than half the lane width plus watchdog.lane_change_margin_m "
                          f"({lane_change_at:g} m), or a lane change would look like leaving the course",
                          le.max_course_offset_m)


def _check_distinct_ids(cfg: Config, protocol) -> None:
    seen: set[int] = set()
    for fid, _ext in protocol.by_id():
        if fid in seen:
            raise ConfigError(cfg.source, "protocol.signals",
                              "distinct arbitration ids for the mapped messages (11- and 29-bit alike)", hex(fid))
        seen.add(fid)


def step_config(cfg: Config, protocol, gains: Gains, preset_gains: tuple[Gains, ...],
                preset_names: tuple[str, ...], initial_preset: int, limits: Limits,
                envelope: Envelope) -> StepConfig:
    """The step's tunables from a validated config (every phase's, by name)."""
    wd, le, period = cfg.watchdog, cfg.lane_errors, cfg.period_s
    stale_after = wd.stale_periods * period + 1e-9
    return StepConfig(
        period=period,
        feeds=FeedConfig(stale_after=stale_after, pair_window=2 * period + 1e-9,
                         invalid_window=wd.invalid_window_frames, max_counter_step=protocol.max_counter_step),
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
        command=CommandConfig(limits=limits, envelope=envelope, period=period),
        status_every=cfg.live.status_every,
        initial_preset=initial_preset,
    )


def build_params(cfg: Config, course=None, protocol=None) -> StepParams:
    protocol = protocol or load_protocol(cfg)
    course = course or load_course_for(cfg)
    names, gains = preset_gains(cfg)
    initial = names.index(cfg.preset) if cfg.preset in names else -1
    if initial >= 0:
        # the run starts with the merged config's gains (preset + --set), not the bare preset file
        gains = gains[:initial] + (Gains.from_config(cfg.guidance.gains),) + gains[initial + 1:]
    cmd = protocol.command
    torque_field = cmd.fields[cmd.logical.index("torque_request")]
    limits = Limits.from_config(cfg.limits, torque_field.factor)
    check_command_signal(cfg, cmd, torque_field, limits)
    _check_distinct_ids(cfg, protocol)
    _check_course_offset(cfg, course)
    envelope = unit_envelope(cfg)[0].for_signal(torque_field.factor)
    for name, lost in safety_switches_off(cfg):
        log.warning("safety_switch_off", key=f"watchdog.{name}", switches_off=lost, acknowledged=True)
    config = step_config(cfg, protocol, Gains.from_config(cfg.guidance.gains), gains, names, initial, limits,
                         envelope)
    return StepParams(config, protocol, course)
