"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The experiment host's request.

The step's host phase: what the experiment host (the control message, or the config
when there is none) asks of the guidance this cycle.

* **Enable request**: the control message's ``enable_request``; without a control
  message mapped (or before its first frame), ``watchdog.enable_on_start``. A control
  stream silent for longer than ``watchdog.control_timeout_s`` withdraws the request
  (the guidance ramps out).
* **Fault reset**: the control message's ``fault_reset`` or the operator's (the shell's
  ``CycleInputs.reset``).
* **Preset**: the control message's ``preset`` indexes ``control.presets``; an index
  outside that list is ignored (the preset in force stays). Without one, the config's
  own gains (preset index -1).
"""

from __future__ import annotations

from typing import Final

from .feeds import ControlSample, Feed
from .guidance import Gains


class HostConfig:
    """The host phase's tunables."""

    def __init__(self, *, enable_on_start: bool, control_timeout: float, gains: Gains,
                 preset_gains: tuple[Gains, ...], preset_names: tuple[str, ...]) -> None:
        self.enable_on_start: Final = enable_on_start
        self.control_timeout: Final = control_timeout  # s (inf: never)
        self.gains: Final = gains  # the config's own gains (preset -1)
        self.preset_gains: Final = preset_gains  # by control-frame preset index
        self.preset_names: Final = preset_names


class HostRequest:
    """What the host asks this cycle."""

    def __init__(self, *, requested: bool, reset: bool, preset: int, gains: Gains) -> None:
        self.requested: Final = requested  # guidance requested
        self.reset: Final = reset  # fault reset requested (the supervisor takes its edge)
        self.preset: Final = preset  # the preset in force (-1: the config's own gains)
        self.gains: Final = gains  # its gains


def read_host(cfg: HostConfig, control: Feed, preset: int, operator_reset: bool, t: float,
              events: list) -> HostRequest:
    """The host's request from its newest control sample (``preset``: the one in force)."""
    requested, reset = cfg.enable_on_start, False
    sample = control.sample
    sample_t = control.t
    if sample is not None and sample_t is not None:
        c: ControlSample = sample
        if c.enable_request is not None:
            requested = c.enable_request
        if t - sample_t > cfg.control_timeout:
            requested = False  # the host went silent: withdraw its request (ramp-out)
        if c.fault_reset is not None:
            reset = c.fault_reset
        preset = _chosen_preset(cfg, c.preset, preset, events)
    return HostRequest(requested=requested, reset=reset or operator_reset, preset=preset,
                       gains=gains_in_force(cfg, preset))


def gains_in_force(cfg: HostConfig, preset: int) -> Gains:
    """The gains of a preset index (-1: the config's own)."""
    return cfg.preset_gains[preset] if preset >= 0 else cfg.gains


def _chosen_preset(cfg: HostConfig, index: int | None, current: int, events: list) -> int:
    if index is None or not 0 <= index < len(cfg.preset_gains):
        return current
    if index != current:
        events.append(("preset_changed", {"preset": cfg.preset_names[index]}))
    return index
