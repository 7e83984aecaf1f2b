"""What is replayed, and with which config: a trial folder (its frames file, manifest and
recorded ``config.yaml``) or a bare log file; the config loaded through the one config
loader (:func:`hgs_runtime.configuration.settings.load_config`), and warnings where the files it names
differ from those the trial was recorded with.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from ..files import file_text
from .logdata import LogError
from .logfiles import log_kind

FRAMES_FILES = "frames.blf, .asc, .log or .mf4"


@dataclass
class ReplaySource:
    log_path: Path
    trial: Path | None  # the trial folder, if the log is a trial's
    manifest: dict | None

    @property
    def recorded_config(self) -> Path | None:
        """The trial's recorded ``config.yaml`` (None: not a trial, or none recorded)."""
        if self.trial is None or not (self.trial / "config.yaml").exists():
            return None
        return self.trial / "config.yaml"

    @property
    def shutdown_after_cycle(self) -> int | None:
        """The cycle after which a run stopped with Ctrl-C/SIGTERM ramped out (not on the bus)."""
        return (self.manifest or {}).get("shutdown_after_cycle")


def resolve_source(arg: str | Path) -> ReplaySource:
    """A trial folder or a log file (a log named ``frames.*`` beside a manifest is its trial's)."""
    from ..recording.recorder import frames_file

    p = Path(arg)
    trial: Path | None
    if p.is_dir():
        fp = frames_file(p)
        if fp is None:
            raise LogError(f"{p}: no frames file: expected {FRAMES_FILES} in the trial folder, got none")
        trial = p
    else:
        if not p.exists():
            raise LogError(f"{p}: no such file or folder")
        log_kind(p)  # a log file the replay reads (LogError otherwise)
        fp = p
        trial = p.parent if (p.parent / "manifest.json").exists() and p.stem.startswith("frames") else None
    man = None
    if trial is not None and (trial / "manifest.json").exists():
        try:
            man = json.loads(file_text(trial / "manifest.json"))
        except ValueError:
            man = None
    return ReplaySource(fp, trial, man)


def load_trial_config(path: str | Path, preset: str | None = None, overrides: Sequence[str] = ()):
    """A trial's recorded ``config.yaml`` through the config loader, its preset *not* merged
    again (the file holds the values the run had, preset and ``--set``s included).

    ``preset`` merges a preset over it (a what-if), ``overrides`` are ``--set``s applied
    after it, as :func:`~hgs_runtime.configuration.settings.load_config` applies them (``--set preset=NAME``
    chooses a preset like ``preset``). The config keeps the recorded preset's name unless
    another preset (or none) is chosen."""
    from ..configuration.settings import ConfigError, load_config, read_yaml

    path = Path(path)
    recorded = read_yaml(path)
    label = recorded.pop("preset", None)  # its values are in the file already
    if label is not None and not isinstance(label, str):
        raise ConfigError(path, "preset", "a preset name (string)", label)
    cfg = load_config(path, preset, list(overrides), data=recorded)
    if not chooses_preset(preset, overrides):
        cfg = dataclasses.replace(cfg, preset=label)
    return cfg


def chooses_preset(preset: str | None, overrides: Sequence[str]) -> bool:
    """The user chose the preset: ``--preset NAME`` or ``--set preset=...``."""
    return preset is not None or any(ov.partition("=")[0].strip() == "preset" for ov in overrides)


def hash_warnings(manifest: dict, cfg, preset_chosen: bool = False) -> list[str]:
    """Differences between the files the trial was recorded with and those of ``cfg``; the
    preset file is not compared when the user chose the preset (``preset_chosen``), nor the config
    file itself (the replay reads the trial's resolved copy) or the plant and driver files (a
    replay simulates nothing)."""
    from ..configuration.startup import sources_of
    from ..recording.recorder import file_hashes

    out = []
    rec = manifest.get("files") or {}
    now = file_hashes(sources_of(cfg, simulated=False))
    left_out = {"config", "plant", "driver", *(("preset",) if preset_chosen else ())}
    for key in (k for k in dict.fromkeys((*now, *rec)) if k not in left_out):
        r = rec.get(key) or {}
        c = now.get(key) or {}
        r_sha, c_sha = r.get("sha256"), c.get("sha256")
        if r_sha and c_sha and r_sha != c_sha:
            out.append(f"the {key} file differs from the one the trial was recorded with "
                       f"({c.get('path')} vs recorded {r.get('path')}, SHA-256 {c_sha[:12]}… vs {r_sha[:12]}…)")
        elif r_sha and not c_sha and key != "preset":
            out.append(f"the recorded {key} file {r.get('path')} is not part of this config")
    return out


def load_replay_config(src: ReplaySource, config: str | Path | None = None, preset: str | None = None,
                       overrides: Sequence[str] = ()) -> tuple:
    """``(config, warnings)`` for replaying ``src``: ``config`` if given, else the trial's
    recorded config, else the default config; ``preset`` and ``overrides`` over it. The
    warnings name files that differ from the recorded ones and a rate that differs."""
    from ..configuration.settings import load_config

    man = src.manifest or {}
    warnings: list[str] = []
    if config is None and src.recorded_config is not None:
        cfg = load_trial_config(src.recorded_config, preset, overrides)
    else:
        cfg = load_config(config, preset, list(overrides))
        if config is None and src.trial is None:
            warnings.append("no trial manifest next to the log: using the default config "
                            "(give --config to replay with the recorded one)")
    if man and (config is not None or src.recorded_config is not None):
        warnings += hash_warnings(man, cfg, chooses_preset(preset, overrides))
    if man and abs(float(man.get("rate_hz", cfg.rate_hz)) - cfg.rate_hz) > 1e-9:
        warnings.append(f"the trial ran at {man.get('rate_hz')} Hz, the config says {cfg.rate_hz} Hz")
    return cfg, warnings
