"""What a replay writes: the recomputed cycle records (``cycles.csv``, the recorder's
columns plus the recorded command's torque) and the report (``replay.json``)."""

from __future__ import annotations

import math
from pathlib import Path

from ..core.step import RECORD_FIELDS
from .engine import ReplayResult

_ROWS_PER_WRITE = 8192


def write_records_csv(path: Path, result: ReplayResult) -> None:
    from ..recording.recorder import format_row

    with open(path, "w", newline="") as f:
        f.write(",".join(RECORD_FIELDS + ("recorded_torque_nm",)) + "\n")
        rows = []
        rt = result.recorded_torque
        for i, r in enumerate(result.records):
            rows.append(format_row((*r, rt[i] if i < len(rt) else math.nan)))
            if len(rows) >= _ROWS_PER_WRITE:
                f.write("".join(rows))
                rows.clear()
        f.write("".join(rows))


def write_outputs(folder: Path, result: ReplayResult) -> Path:
    """``cycles.csv`` and ``replay.json`` in ``folder`` (made if missing); the report's
    ``out`` names the folder."""
    from ..recording.recorder import write_json_atomic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_records_csv(folder / "cycles.csv", result)
    write_json_atomic(folder / "replay.json", result.report)
    result.report["out"] = str(folder)
    return folder
