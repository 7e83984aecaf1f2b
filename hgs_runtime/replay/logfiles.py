"""Reading a CAN log: BLF with the replay's own parser (:mod:`.blf`), ASC, candump
``.log`` and MF4 through python-can's readers.

A log that cannot be read at all raises :class:`LogError` with a one-line message that
names the file and what was wrong ("FILE: what: expected ..., got ..."). A damaged log is
read up to the damage, like a truncated or corrupted BLF: ``LogData.damage`` says what
stopped the reading (a line that is not a frame, bytes that are not text, ...), and only
a log with no frame before the damage is an error.
"""

from __future__ import annotations

import codecs
import locale
from pathlib import Path

from .blf import read_blf
from .logdata import FrameColumns, LogData, LogError, frame_tuples, numpy_columns
from .nogc import gc_paused

# suffix -> the kind of log, as messages name it
LOG_KINDS = {".blf": "BLF", ".asc": "ASC", ".log": "candump", ".mf4": "MF4"}
_A_KIND = {"BLF": "a BLF", "ASC": "an ASC", "candump": "a candump", "MF4": "an MF4"}
SUPPORTED = "a .blf, .asc, .log (candump) or .mf4 log"
_CANDUMP_LINE = "'(timestamp) channel ID#data'"


def read_log(path: str | Path, progress=None) -> LogData:
    """Read a CAN log (BLF, ASC, candump .log or MF4); ``progress`` (BLF only) is updated
    with the bytes read."""
    path = Path(path)
    kind = log_kind(path)
    with gc_paused():
        data = read_blf(path, progress) if kind == "BLF" else read_with_python_can(path, kind)
    if not data.frames:
        if data.damage:
            raise LogError(f"{path}: unreadable {kind} log: {data.damage}")
        raise LogError(f"{path}: no CAN frames: expected at least one frame in {_A_KIND[kind]} log, got none")
    data.has_direction = 0 in data.rx
    return data


def log_kind(path: Path) -> str:
    """The kind of log ``path`` is (``LOG_KINDS``), or LogError for a path that is no log file
    the replay reads: missing, a folder, another file type, empty."""
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: not a log file: expected {SUPPORTED}, got a folder")
    kind = LOG_KINDS.get(path.suffix.lower())
    if kind is None:
        got = repr(path.suffix) if path.suffix else "a file without a suffix"
        raise LogError(f"{path}: unsupported file type: expected {SUPPORTED} or a trial folder, got {got}")
    if path.stat().st_size == 0:
        raise LogError(f"{path}: empty file: expected {_A_KIND[kind]} log, got 0 bytes")
    return kind


def read_with_python_can(path: Path, kind: str) -> LogData:
    """An ASC, candump or MF4 log through python-can's reader, up to the first line or block
    it cannot read (then ``damage`` says which)."""
    import can

    size = path.stat().st_size
    cols = FrameColumns()
    try:
        reader = can.LogReader(str(path))
    except Exception as e:  # noqa: BLE001 - each reader raises its own
        raise LogError(f"{path}: unreadable {kind} log: {_reader_error(e, path)}") from None
    damage = None
    try:
        _append_messages(reader, cols)
    except Exception as e:  # noqa: BLE001 - a damaged text line, a broken MF4 block, ...
        damage = _describe_damage(path, kind, e, len(cols))
    finally:
        try:
            reader.stop()
        except Exception:  # noqa: BLE001
            pass
    frames = frame_tuples(cols)
    out = LogData(str(path), path.suffix.lower().lstrip("."), frames, cols.rx, cols.ts,
                  file_size=size, bytes_read=size if damage is None else 0, damage=damage,
                  objects_read=len(cols), columns=(frames, *numpy_columns(cols)))
    if kind == "ASC":
        out.notes.append("ASC time stamps are relative to the start of the measurement")
    return out


def _append_messages(reader, cols: FrameColumns) -> None:
    for m in reader:
        cols.ids.append(m.arbitration_id)
        cols.data.append(bytes(m.data))
        cols.dlc.append(m.dlc)
        cols.extended.append(bool(m.is_extended_id))
        cols.error.append(bool(m.is_error_frame))
        cols.ts.append(float(m.timestamp))
        cols.rx.append(1 if m.is_rx else 0)


def _describe_damage(path: Path, kind: str, e: Exception, frames_read: int) -> str:
    """What stopped python-can's reader after ``frames_read`` frames, as a log's damage."""
    if isinstance(e, UnicodeDecodeError):
        off, byte = _first_undecodable(path)
        return f"not text at byte {off}: expected {locale.getpreferredencoding(False)} text, got the byte 0x{byte:02X}"
    if kind == "candump":
        line_no, text = _nth_line(path, frames_read)
        if line_no:
            return f"line {line_no} is not a frame: expected {_CANDUMP_LINE}, got {text[:60]!r}"
    return f"unreadable after frame {frames_read}: {_reader_error(e, path)}"


def _reader_error(e: Exception, path: Path) -> str:
    """A reader's exception as a message part (the file is named once, by the caller)."""
    text = str(e).replace(f'"{path}"', "the file").replace(f"'{path}'", "the file").replace(str(path), "the file")
    return f"{type(e).__name__}: {text}"


def _first_undecodable(path: Path) -> tuple[int, int]:
    """(byte offset, byte) of the first byte that does not decode as text (python-can's
    text readers open the file in the locale's encoding)."""
    decoder = codecs.getincrementaldecoder(locale.getpreferredencoding(False))()
    offset = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            try:
                decoder.decode(chunk)
            except UnicodeDecodeError as e:
                at = offset - (len(e.object) - len(chunk)) + e.start
                return at, e.object[e.start]
            offset += len(chunk)
    return offset, 0


def _nth_line(path: Path, n: int) -> tuple[int, str]:
    """(line number, text) of the non-blank line after the first ``n`` (a candump log holds
    one frame per non-blank line); (0, "") when there is none."""
    seen = 0
    with open(path, encoding=locale.getpreferredencoding(False), errors="replace") as f:
        for no, line in enumerate(f, 1):
            if line.strip():
                if seen == n:
                    return no, line.strip()
                seen += 1
    return 0, ""
