"""A finished trial folder for the monitor's playback: its cycle table as telemetry records.

The trial's ``cycles.parquet`` (or ``cycles.csv``) holds every field of the cycle record; each row
becomes the record the live loop would have sent (:func:`hgs_runtime.live.telemetry.telemetry_record`),
with the trial's recorded config for the look-ahead points, the presets and the course. The late
and missed counts are summed row by row; the rejected frames by feed and reason are not in the
table (the trial's ``events.jsonl`` has them), so a played-back record's ``rejected`` is empty.
Its wall-clock time is the cycle's time: a playback has no latency to measure.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

from ..configuration.settings import ConfigError, load_config
from ..configuration.startup import start_up
from ..configuration.settings import Config
from ..core.step import RECORD_FIELDS, CycleRecord, StepParams
from ..live.telemetry import LookAhead, recorded_outputs, telemetry_record
from ..recording.recorder import load_cycles
from ..replay import load_trial_config

MAX_PLAYBACK_CYCLES = 1_000_000  # about 2.3 h at 120 Hz


class TrialPlayback(NamedTuple):
    folder: Path
    config: Config  # the trial's
    params: StepParams  # its
    records: list  # telemetry records, one per cycle


def _kind(annotation) -> str:
    """The name of a field's type: ``int``, ``bool``, ``float`` (its annotation, a forward reference or a type)."""
    annotation = getattr(annotation, "__forward_arg__", annotation)
    return annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "float")


KINDS = {name: _kind(CycleRecord.__annotations__.get(name)) for name in RECORD_FIELDS}


def _value(column, i: int, name: str):
    v = column[i]
    dtype = getattr(getattr(column, "dtype", None), "kind", "f")  # numpy's: b bool, i/u integer, f float
    kind = KINDS[name] if KINDS[name] in ("int", "bool") else {"b": "bool", "i": "int", "u": "int"}.get(dtype, "float")
    if kind == "bool":
        return bool(v) if not (isinstance(v, float) and math.isnan(v)) else False
    if kind == "int":
        return int(v) if not (isinstance(v, float) and math.isnan(v)) else 0
    return float(v)


def load_playback(folder: str | Path) -> TrialPlayback:
    """The trial in ``folder`` as telemetry records; a folder without a cycle table or with a
    config that does not load is a ConfigError naming it."""
    folder = Path(folder)
    try:
        columns, _source = load_cycles(folder, regenerate=False)
    except (FileNotFoundError, ValueError, OSError) as e:
        raise ConfigError(folder, "cycles", "a trial folder with cycles.parquet or cycles.csv", str(e)) from None
    cfg = load_trial_config(folder / "config.yaml") if (folder / "config.yaml").exists() else load_config(None)
    boot = start_up(cfg)
    look = LookAhead(boot.params)
    missing = [name for name in RECORD_FIELDS if name not in columns]
    if missing:
        raise ConfigError(folder, "cycles", "every field of the cycle record", f"no {', '.join(missing[:3])}")
    n = min(len(columns["cycle"]), MAX_PLAYBACK_CYCLES)
    lateness = columns.get("lateness_s")
    records = []
    late = missed = 0
    for i in range(n):
        rec = CycleRecord(**{name: _value(columns[name], i, name) for name in RECORD_FIELDS})
        late += 1 if rec.late else 0
        missed += rec.missed
        out = recorded_outputs(rec)
        lat = float(lateness[i]) if lateness is not None else math.nan
        records.append(telemetry_record(rec, out, look, lateness_s=lat, late=late, missed=missed,
                                        rejected={}, dropped=0, wall=rec.t_s))
    return TrialPlayback(folder, cfg, boot.params, records)
