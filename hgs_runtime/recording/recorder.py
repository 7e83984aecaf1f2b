"""Trial recording: raw CAN traffic, per-cycle records and a manifest in one folder.

A trial folder holds

``frames.blf``      every frame of the run through python-can's writers (``.asc``,
                    ``.log`` or ``.mf4`` on request): per cycle first the frames the
                    runtime received (``is_rx=True``, in drain order), then the frames it
                    sent (``is_rx=False``), so the log order is the cycle order;
``cycles.csv``      one row per control cycle: every :class:`~hgs_runtime.core.step.CycleRecord`
                    field, plus ``lateness_s`` and ``compute_s`` of the live loop (``hgs
                    run``) or ``true_lateral_offset_m`` of the plant (``hgs sim``);
``cycles.parquet``  the same table, written from the CSV when the trial ends (``hgs
                    analyze`` / ``hgs replay`` regenerate it, or read the CSV, after a crash);
``config.yaml``     the resolved config (preset merged in, absolute paths), which
                    ``load_config`` and ``hgs replay`` read back;
``manifest.json``   config, file hashes, versions, ids, host, command line, start/stop time,
                    cycle count and the loop summary;
``events.jsonl``    the events, one JSON object a line, in the order they happened: of a
                    live run every log event while it was recorded (state changes, faults,
                    the shutdown, the loop's summary; :func:`hgs_runtime.logs.add_sink`), of
                    a simulation the step's events (state changes, faults, preset changes,
                    the unit's lifecycle, ...), stamped with the simulated time. Either way
                    the record of :func:`hgs_runtime.logs.event_record`, a step event's
                    fields beginning with its ``cycle`` and ``t_s``.

The live path (the loop's hooks, the writer thread, what a full disk does) and the simulated
trial written at once are :mod:`hgs_runtime.recording.trial`. MF4 is never written live (python-can's
MF4 writer is slow and leaves nothing readable when the process dies): ``can_log="mf4"`` records
BLF live and converts it when the trial ends (:func:`convert_log`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import can
import yaml

from .. import __version__
from ..files import file_bytes, file_text
from ..core.frames import is_fd_payload
from ..core.step import RECORD_FIELDS, CycleRecord
from ..protocol.datagrams import UDP_IDS, UDP_LOG_CHANNEL

CAN_LOG_FORMATS = ("blf", "asc", "log", "mf4")
LIVE_COLUMNS = RECORD_FIELDS + ("lateness_s", "compute_s")
SIM_COLUMNS = RECORD_FIELDS + ("true_lateral_offset_m",)
FRAMES_STEM = "frames"
EVENTS_FILE = "events.jsonl"


# ---------------------------------------------------------------------------
# column types (for the Parquet file and for reading the CSV back)


def _type_name(annotation) -> str:
    """``"int"`` of ``int``, of ``"int"`` and of ``ForwardRef('int')`` alike.

    The pure-Python step module postpones its annotations (strings, which NamedTuple makes
    ForwardRefs); the compiled one keeps the classes. Both must give the same table types.
    """
    if isinstance(annotation, str):
        return annotation
    forward = getattr(annotation, "__forward_arg__", None)
    if forward:
        return forward
    return getattr(annotation, "__name__", "float")


def column_kinds(columns: Sequence[str]) -> dict[str, str]:
    """``"float"``, ``"int"`` or ``"bool"`` per column (from the CycleRecord annotations)."""
    ann = CycleRecord.__annotations__
    out = {}
    for c in columns:
        a = _type_name(ann.get(c, "float"))
        out[c] = "bool" if a == "bool" else "int" if a == "int" else "float"
    return out


def _cell(v) -> str:
    t = type(v)
    if t is float:
        return repr(v) if v == v else ""
    if t is bool:
        return "1" if v else "0"
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(float(v)) if v == v else ""
    return str(int(v)) if isinstance(v, (int, bool)) else str(v)


def format_row(values: Iterable) -> str:
    """One CSV line (floats as ``repr``, exact; NaN as an empty cell; bools as 0/1)."""
    return ",".join([_cell(v) for v in values]) + "\n"


# ---------------------------------------------------------------------------
# folder, hashes, manifest


def default_trial_dir(participant: str | None = None, condition: str | None = None,
                      trial: str | None = None, base: str | Path = "trials",
                      now: _dt.datetime | None = None) -> Path:
    """``trials/<YYYYmmdd-HHMMSS>[-<participant>-<condition>-<trial>]`` under ``base``."""
    now = now or _dt.datetime.now()
    name = now.strftime("%Y%m%d-%H%M%S")
    ids = [s for s in (participant, condition, trial) if s]
    if ids:
        name += "-" + "-".join(_safe(s) for s in (participant or "x", condition or "x", trial or "x"))
    path = Path(base) / name
    n = 2
    while path.exists():  # two trials within one second
        path = Path(base) / f"{name}_{n}"
        n += 1
    return path


def _safe(s: str) -> str:
    return "".join(c if c.isalnum() or c in "._+" else "_" for c in str(s))


def sha256_file(path: str | Path | None) -> str | None:
    if path is None:
        return None
    try:
        return hashlib.sha256(file_bytes(path)).hexdigest()  # the bytes the start-up read
    except OSError:
        return None


def git_commit() -> str | None:
    """``git rev-parse HEAD`` in the package's folder, or None."""
    here = Path(__file__).resolve().parent
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                           timeout=2.0)
    except (OSError, subprocess.SubprocessError):
        return None
    out = r.stdout.strip()
    return out if r.returncode == 0 and out else None


def file_hashes(sources) -> dict[str, dict[str, str | None]]:
    """Each file a start-up read (its :class:`~hgs_runtime.configuration.startup.Sources`), by part,
    with the SHA-256 of its bytes (None: no longer readable)."""
    return {part: {"path": path, "sha256": sha256_file(path)} for part, path in sources.files().items()}


def resolved_config_dict(cfg) -> dict:
    """``cfg.to_dict()`` made loadable: absolute file paths, no loader-internal keys."""
    from ..configuration.settings import resolve_course_path, resolve_sim_path

    d = cfg.to_dict()
    d.pop("source", None)
    d["course"] = str(resolve_course_path(cfg).resolve())
    d["protocol"]["dbc"] = str(Path(cfg.protocol.dbc).resolve())

    d["sim"]["plant"] = str(resolve_sim_path(cfg, cfg.sim.plant).resolve())
    d["sim"]["driver"] = str(resolve_sim_path(cfg, cfg.sim.driver).resolve())
    return d


CONFIG_HEADER = (
    "# Resolved configuration of this trial, written by the recorder: the preset is\n"
    "# already merged in and every path is absolute. `hgs replay TRIAL` loads it as it\n"
    "# is (without merging the preset again); load_config() reads it too.\n"
)


def write_config_yaml(folder: Path, cfg) -> Path:
    path = Path(folder) / "config.yaml"
    path.write_text(CONFIG_HEADER + yaml.safe_dump(resolved_config_dict(cfg), sort_keys=False,
                                                   default_flow_style=None))
    return path


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def jsonable(v):
    """``v`` for JSON: NaN and infinities as null, keys as strings, tuples as lists, other objects as text."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return str(v)


def write_json_atomic(path: Path, data: Mapping) -> None:
    """``data`` as ``path``, replaced at once: a write that fails (a full disk) leaves the file
    before it, and no partial temporary file."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(json.dumps(jsonable(dict(data)), indent=2) + "\n")
        os.replace(tmp, path)
    except OSError:
        _remove_quietly(tmp)
        raise


def _remove_quietly(path: Path) -> None:
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass


# ---------------------------------------------------------------------------
# CSV -> Parquet and reading the table back


def read_csv_table(path: Path):
    """The CSV as a pyarrow Table; a partly written last line (a killed recorder) is dropped.

    Integer columns take a whole number written as a float too (``0.0``: a record field
    the step fills with a float when its signal is not mapped, such as ``turn_signal``).
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    raw = Path(path).read_bytes()
    end = raw.rfind(b"\n")
    raw = raw[: end + 1] if end >= 0 else b""
    header = raw.split(b"\n", 1)[0].decode().strip().split(",") if raw else []
    if not header or header == [""]:
        raise ValueError(f"{path}: no CSV header")
    kinds = column_kinds(header)
    types = {c: (pa.bool_() if k == "bool" else pa.string() if k == "int" else pa.float64())
             for c, k in kinds.items()}
    table = pacsv.read_csv(
        pa.py_buffer(raw),
        convert_options=pacsv.ConvertOptions(column_types=types, strings_can_be_null=True),
    )
    for i, name in enumerate(table.column_names):
        if kinds[name] == "int":
            table = table.set_column(i, name, _whole_numbers(table.column(i), f"{path}: column {name}"))
    return table


def _whole_numbers(column, where: str):
    """A text column of whole numbers (``3`` or ``3.0``; empty: null) as int64."""
    import pyarrow as pa
    import pyarrow.compute as pc

    try:
        return pc.cast(column, pa.int64())
    except pa.ArrowInvalid:
        pass
    try:
        return pc.cast(pc.cast(column, pa.float64()), pa.int64())  # safe: 1.5 is refused
    except pa.ArrowInvalid as e:
        raise ValueError(f"{where}: expected whole numbers ({e})") from None


def csv_to_parquet(csv_path: Path, parquet_path: Path | None = None) -> Path:
    import pyarrow.parquet as pq

    csv_path = Path(csv_path)
    parquet_path = Path(parquet_path) if parquet_path else csv_path.with_suffix(".parquet")
    table = read_csv_table(csv_path)
    tmp = parquet_path.with_name(parquet_path.name + ".tmp")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, parquet_path)
    except OSError:
        _remove_quietly(tmp)
        raise
    return parquet_path


def load_cycles(folder: str | Path, regenerate: bool = True) -> tuple[dict, str]:
    """A trial's per-cycle table as ``{column: numpy array}`` and the file it came from.

    Reads ``cycles.parquet``; when it is missing or older than the CSV (the recorder
    died before writing it) reads ``cycles.csv`` and, with ``regenerate``, writes the
    Parquet file from it. Nulls become NaN in float columns.
    """
    import numpy as np
    import pyarrow.parquet as pq

    folder = Path(folder)
    pqf, csvf = folder / "cycles.parquet", folder / "cycles.csv"
    table = None
    source = ""
    if pqf.exists() and (not csvf.exists() or pqf.stat().st_mtime >= csvf.stat().st_mtime):
        try:
            table = pq.read_table(pqf)
            source = str(pqf)
        except Exception:  # a damaged Parquet file: fall back to the CSV
            table = None
    if table is None:
        if not csvf.exists():
            raise FileNotFoundError(f"{folder}: neither cycles.parquet nor cycles.csv")
        table = read_csv_table(csvf)
        source = str(csvf)
        if regenerate:
            try:
                import pyarrow.parquet as pq2

                tmp = pqf.with_name(pqf.name + ".tmp")
                pq2.write_table(table, tmp)
                os.replace(tmp, pqf)
            except OSError:
                pass
    out = {}
    for name in table.column_names:
        col = table.column(name)
        kind = str(col.type)
        if kind == "bool":
            out[name] = np.asarray(col.fill_null(False).to_numpy(zero_copy_only=False), dtype=bool)
        elif kind.startswith("int"):
            out[name] = np.asarray(col.fill_null(-1).to_numpy(zero_copy_only=False), dtype=np.int64)
        else:
            out[name] = np.asarray(col.cast("double").to_numpy(zero_copy_only=False), dtype=float)
    return out, source


# ---------------------------------------------------------------------------
# CAN log writers


def log_flags(arbitration_id: int, is_extended_id: bool, data: bytes | bytearray) -> tuple[int | None, bool]:
    """A frame's channel and CAN FD flag in the CAN log, decided here once: the network feed's
    records (:data:`~hgs_runtime.protocol.datagrams.UDP_IDS`) on a channel of their own and always as FD
    frames (a record is up to 64 bytes); any other frame on the one bus, the writer's default
    channel (names like "vcan0" vary), and FD when its payload says it is one
    (:func:`~hgs_runtime.core.frames.is_fd_payload`), so BLF and ASC keep every byte (a classic
    frame object holds 8)."""
    if is_extended_id and arbitration_id in UDP_IDS:
        return UDP_LOG_CHANNEL, True
    return None, is_fd_payload(data)


def mark_for_log(msg: can.Message) -> None:
    """``msg`` given its channel and FD flags in the log (:func:`log_flags`), with the bit-rate
    switch when it is marked FD here; a frame the bus marked FD keeps its own flags."""
    channel, fd = log_flags(msg.arbitration_id, msg.is_extended_id, msg.data)
    msg.channel = channel
    if fd and not msg.is_fd:
        msg.is_fd = msg.bitrate_switch = True


def open_can_writer(path: Path, fmt: str, channel: str = "can0"):
    """A python-can writer for ``fmt`` and the function that flushes it to the OS."""
    w: can.BLFWriter | can.ASCWriter | can.CanutilsLogWriter
    if fmt == "blf":
        w = can.BLFWriter(str(path))

        def flush():
            w._flush()  # write the buffered objects as one complete container
            w.file.flush()
    elif fmt == "asc":
        w = can.ASCWriter(str(path))

        def flush():
            w.file.flush()
    elif fmt == "log":
        w = can.CanutilsLogWriter(str(path), channel=channel)

        def flush():
            w.file.flush()
    else:
        raise ValueError(f"cannot write {fmt!r} live; expected one of blf, asc, log")
    return w, flush


def convert_log(src: Path, dst: Path) -> int:
    """Copy every frame of ``src`` into ``dst`` (format from the suffix); returns the count."""
    n = 0
    with can.LogReader(str(src)) as reader, can.Logger(str(dst)) as writer:
        for msg in reader:
            writer.on_message_received(msg)
            n += 1
    return n


def frames_file(folder: str | Path) -> Path | None:
    """The frames file of a trial folder (the manifest's, else the first one present)."""
    folder = Path(folder)
    man = folder / "manifest.json"
    if man.exists():
        try:
            name = json.loads(file_text(man)).get("frames", {}).get("file")
            if name and (folder / name).exists():
                return folder / name
        except (ValueError, AttributeError):
            pass
    for ext in ("blf", "asc", "log", "mf4"):
        p = folder / f"{FRAMES_STEM}.{ext}"
        if p.exists():
            return p
    return None


# ---------------------------------------------------------------------------
# the recorder


@dataclass(frozen=True)
class Recording:
    """What a run is asked to record: the trial folder, the CAN log format, the ids
    (participant, condition, trial) and the command line for the manifest (None:
    ``sys.argv``)."""

    folder: Path
    can_log: str = "blf"
    ids: Mapping[str, str | None] = field(default_factory=dict)
    argv: Sequence[str] | None = None


def begin_trial(recording: Recording, kind: str, extra: Mapping[str, Any] | None = None) -> None:
    """The trial folder with a first, incomplete manifest, before any work that could die.

    For a trial whose recorder starts only at the end (a lock-step simulation, recorded once
    it is done): should the process die before then, the folder still says what it was,
    ``complete: false``, beside the crash trace. The recorder's manifest replaces it."""
    folder = Path(recording.folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_json_atomic(folder / "manifest.json", {
        "format": "hgs-trial/1",
        "kind": kind,
        "ids": {k: recording.ids.get(k) for k in ("participant", "condition", "trial")},
        "start_utc": utc_now(),
        "stop_utc": None,
        "command_line": list(recording.argv if recording.argv is not None else sys.argv),
        "package_version": __version__,
        "complete": False,
        **(extra or {}),
    })
