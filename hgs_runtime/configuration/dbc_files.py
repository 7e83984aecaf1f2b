"""DBC files: the runtime's own, read strictly (:func:`load_dbc`), and vendor files as published.

:func:`load_dbcs` reads one or more DBC files into one cantools database:

* each file is parsed leniently (cantools ``strict=False``), so an overlap or an out-of-range
  signal in a message the profile does not use does not reject the whole file;
* a comment (``CM_`` statement) that cantools cannot parse — e.g. ``CM_ SG_ 304 "…";`` without a
  signal name, or ``CM_ 145 "…";`` without ``BO_``, as in opendbc's Honda and Hyundai files — is
  dropped with a warning naming the file and line;
* a frame id above 0x7FF written without the DBC's extended flag (bit 31), as opendbc's Honda
  files write their 29-bit ids, is read as a 29-bit id, with a warning;
* opendbc's include comments ``CM_ "IMPORT other.dbc";`` read the named file (beside the one
  that names it) before it, as opendbc's own generator does, so its template files load as they
  are shipped;
* the messages of all files are merged: the same frame id (or message name) defined differently
  in two files is an error naming both;
* the messages the profile maps are then checked strictly: no two signals overlapping (unless
  they belong to different multiplexer values), no signal beyond the message's length; a
  signal whose DBC range reaches beyond what its bits hold (Toyota's ``STEER_TORQUE_CMD``,
  signed, ``[0|65535]``) is warned about.

Errors are :class:`~hgs_runtime.protocol.ProtocolError` at the config key given (``<key>[i]`` for the i-th
of several files); warnings come back as plain lines for the caller to log or print.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..files import file_text
from ..protocol.errors import ProtocolError

# a comment statement cantools reads: general, or about a node, an environment variable,
# a message or a signal; the text may span lines and hold escaped quotes
_GOOD_COMMENT = re.compile(
    r'CM_\s+(?:(?:BU_|EV_)\s+\w+\s+|BO_\s+\d+\s+|SG_\s+\d+\s+\w+\s+)?"(?:[^"\\]|\\.)*"\s*;', re.S)
_ANY_COMMENT = re.compile(r'CM_[^";]*"(?:[^"\\]|\\.)*"\s*;', re.S)
_COMMENT_START = re.compile(r"^[ \t]*(CM_)[ \t]+\S", re.M)  # not the bare keyword of the NS_ list
_IMPORT = re.compile(r'^[ \t]*CM_\s+"IMPORT\s+(.*?)"\s*;[ \t]*$', re.M)
_MESSAGE = re.compile(r"^[ \t]*BO_\s+(\d+)\s+(\w+)", re.M)
_ID_REFERENCE = r"\b(BO_|SG_|VAL_|SIG_VALTYPE_|BO_TX_BU_|SG_MUL_VAL_)(\s+){id}\b"
EXTENDED_FLAG = 0x80000000
MAX_IMPORT_DEPTH = 8


@dataclass(frozen=True)
class _Source:
    """One file's text as cantools will read it, with what was changed on the way."""

    path: Path
    text: str
    warnings: tuple[str, ...]


def _line_of(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def _drop_bad_comments(path: Path, text: str, warnings: list[str]) -> str:
    """The text without the comment statements cantools cannot parse (each one warned about)."""
    out, pos, scanned = [], 0, 0
    for start in _COMMENT_START.finditer(text):
        at = start.start(1)
        if at < scanned:  # inside a statement already read (a comment text spanning lines)
            continue
        good = _GOOD_COMMENT.match(text, at)
        if good:
            scanned = good.end()
            continue
        whole = _ANY_COMMENT.match(text, at)
        line_end = text.find("\n", at)
        end = whole.end() if whole else (len(text) if line_end < 0 else line_end)
        shown = text[at:end].split("\n")[0]
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        warnings.append(f"{path}:{_line_of(text, at)}: dropped a comment cantools cannot parse: {shown}")
        out.append(text[pos:at])
        pos = scanned = end
    out.append(text[pos:])
    return "".join(out)


def _unflagged_ids(path: Path, text: str, warnings: list[str]) -> set[int]:
    """Frame ids above 0x7FF defined without the extended flag (each one warned about)."""
    found = set()
    for m in _MESSAGE.finditer(text):
        frame_id = int(m.group(1))
        if 0x7FF < frame_id < EXTENDED_FLAG:
            warnings.append(f"{path}:{_line_of(text, m.start())}: frame id 0x{frame_id:X} of {m.group(2)} is beyond "
                            f"11 bits without the extended flag: read as a 29-bit id")
            found.add(frame_id)
    return found


def _flag_ids(text: str, ids: set[int]) -> str:
    """Every reference to one of ``ids`` (definition, comment, attribute, value table) flagged extended."""
    for frame_id in ids:
        pattern = re.compile(_ID_REFERENCE.format(id=frame_id))
        text = pattern.sub(lambda r: f"{r.group(1)}{r.group(2)}{frame_id | EXTENDED_FLAG}", text)
    return text


def _read_source(path: Path, key: str) -> _Source:
    try:
        text = file_text(path, errors="replace")
    except OSError as e:
        raise ProtocolError(key, "a readable DBC file", f"{path}: {e.strerror or e}") from None
    warnings: list[str] = []
    text = _drop_bad_comments(path, text, warnings)
    return _Source(path=path, text=text, warnings=tuple(warnings))


def _with_imports(path: Path, key: str, seen: tuple[Path, ...] = ()) -> list[_Source]:
    """The file and, before it, the files its opendbc include comments name (recursively)."""
    resolved = path.resolve()
    if resolved in seen or len(seen) >= MAX_IMPORT_DEPTH:
        chain = " -> ".join(p.name for p in (*seen, resolved))
        raise ProtocolError(key, "DBC include comments without a cycle", chain)
    source = _read_source(path, key)
    sources: list[_Source] = []
    for name in _IMPORT.findall(source.text):
        sources.extend(_with_imports(path.parent / name, key, (*seen, resolved)))
    sources.append(source)
    return sources


def _parse(path: Path, key: str) -> tuple[Any, list[str]]:
    """One listed file (its included files before it, read as one text, as opendbc's generator
    joins them) parsed leniently, and the warnings of cleaning its parts."""
    import cantools

    sources = _with_imports(path, key)
    warnings = [w for s in sources for w in s.warnings]
    unflagged: set[int] = set()
    for s in sources:
        unflagged |= _unflagged_ids(s.path, s.text, warnings)
    text = _flag_ids("\n".join(s.text for s in sources), unflagged)
    try:
        db = cantools.database.load_string(text, database_format="dbc", strict=False)
    except Exception as e:  # cantools raises several types for a bad file
        reason = " ".join(str(e).split())
        names = " with " + ", ".join(str(s.path.name) for s in sources[:-1]) if len(sources) > 1 else ""
        raise ProtocolError(key, "a DBC file cantools can parse", f"{path}{names}: {reason}") from None
    return db, warnings


def _signature(message: Any) -> tuple:
    """What makes two definitions of a message the same message."""
    return (message.name, message.frame_id, message.is_extended_frame, message.length,
            tuple(sorted((s.name, s.start, s.length, s.byte_order, s.is_signed, s.scale, s.offset)
                         for s in message.signals)))


def _frame_text(message: Any) -> str:
    return f"0x{message.frame_id:X}" + (" (29-bit)" if message.is_extended_frame else "")


class _Merged:
    """The messages of several files, by frame id and by name, each with the file it came from."""

    def __init__(self, key: str):
        self.key = key
        self.by_id: dict[tuple[int, bool], tuple[Any, Path]] = {}
        self.by_name: dict[str, tuple[Any, Path]] = {}

    def add(self, message: Any, path: Path) -> None:
        frame = (message.frame_id, message.is_extended_frame)
        for known, where, what in ((self.by_id.get(frame), "frame id", _frame_text(message)),
                                   (self.by_name.get(message.name), "name", message.name)):
            if known is None:
                continue
            other, other_path = known
            if _signature(other) == _signature(message):
                return  # the same message in two files (an included file, a shared one): kept once
            raise ProtocolError(self.key, f"one message per {where} across the DBC files ({what} is "
                                          f"{other.name} in {other_path})",
                                f"{message.name} ({_frame_text(message)}) in {path}")
        self.by_id[frame] = (message, path)
        self.by_name[message.name] = (message, path)

    def origin(self, name: str) -> Path:
        return self.by_name[name][1]

    def messages(self) -> list[Any]:
        return [m for m, _ in self.by_id.values()]


def signal_bits(signal: Any) -> list[int]:
    """The payload bits a signal occupies, as ``byte * 8 + bit`` (bit 0 the least significant)."""
    if signal.byte_order == "little_endian":
        return list(range(signal.start, signal.start + signal.length))
    # Motorola: the start bit is the MSB; the bits run down a byte, then on to the next byte's bit 7
    msb = (signal.start // 8) * 8 + (7 - signal.start % 8)
    return [(n // 8) * 8 + (7 - n % 8) for n in range(msb, msb + signal.length)]


def _exclusive(a: Any, b: Any) -> bool:
    """Two signals never present together: the same multiplexer, different multiplexer values."""
    return (a.multiplexer_signal is not None and a.multiplexer_signal == b.multiplexer_signal
            and bool(a.multiplexer_ids) and bool(b.multiplexer_ids)
            and not set(a.multiplexer_ids) & set(b.multiplexer_ids))


def check_message_strictly(message: Any, path: Path, key: str) -> None:
    """No signal beyond the message's length, no two signals on the same bit (multiplexing aside)."""
    size = message.length * 8
    owner: dict[int, list[Any]] = {}
    for signal in message.signals:
        bits = signal_bits(signal)
        if min(bits) < 0 or max(bits) >= size:
            raise ProtocolError(key, f"message {message.name} ({path}) with every signal inside its "
                                     f"{message.length} bytes", f"signal {signal.name} beyond them")
        for bit in bits:
            for other in owner.get(bit, ()):
                if not _exclusive(signal, other):
                    raise ProtocolError(key, f"message {message.name} ({path}) with signals that do not overlap",
                                        f"{other.name} and {signal.name} overlapping")
            owner.setdefault(bit, []).append(signal)


def _fmt(value: float) -> str:
    return f"{value:g}"


def range_warnings(message: Any, path: Path) -> list[str]:
    """The signals of a mapped message whose DBC ``[min|max]`` reaches beyond what their bits
    can hold (e.g. ``[0|65535]`` on a signed 16-bit signal): a range check against the DBC would
    refuse values the signal carries, so the profile should set the range itself."""
    out = []
    for s in message.signals:
        if s.minimum is None or s.maximum is None or (s.minimum == 0 and s.maximum == 0):
            continue
        lo_raw = -(1 << (s.length - 1)) if s.is_signed else 0
        hi_raw = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        lo, hi = sorted((lo_raw * s.scale + s.offset, hi_raw * s.scale + s.offset))
        tol = abs(s.scale) * 0.5
        if s.minimum < lo - tol or s.maximum > hi + tol:
            kind = "signed" if s.is_signed else "unsigned"
            bits = f"{s.length} {kind} bits hold" if s.length > 1 else f"1 {kind} bit holds"
            out.append(f"{path}: {message.name}.{s.name}: the DBC range [{_fmt(s.minimum)}|{_fmt(s.maximum)}] "
                       f"reaches beyond what its {bits} ([{_fmt(lo)}|{_fmt(hi)}])")
    return out


def load_dbcs(paths: Sequence[str | Path], mapped: Iterable[str], key: str) -> tuple[Any, list[str]]:
    """One cantools database from the DBC files ``paths`` (or one path), and the warnings of reading them.

    ``mapped``: the names of the messages the profile uses (checked strictly; a name no file
    defines is left to the mapping to report). ``key``: the config key of the file list.
    Raises :class:`ProtocolError` (see the module text)."""
    import cantools

    if isinstance(paths, (str, Path)):
        paths = [paths]
    if not paths:
        raise ProtocolError(key, "one DBC file or a list of them", "an empty list")
    merged = _Merged(key)
    warnings: list[str] = []
    for i, path in enumerate(paths):
        file_key = f"{key}[{i}]" if len(paths) > 1 else key
        merged.key = file_key
        db, found = _parse(Path(path), file_key)
        warnings.extend(found)
        for message in db.messages:
            merged.add(message, Path(path))
    merged.key = key
    for name in mapped:
        if name in merged.by_name:
            check_message_strictly(merged.by_name[name][0], merged.origin(name), key)
            warnings.extend(range_warnings(merged.by_name[name][0], merged.origin(name)))
    db = cantools.database.can.Database(messages=merged.messages(), strict=False)
    db.refresh()
    return db, warnings


def load_dbc(path: str):
    """A DBC file (its text read once per start-up: :mod:`hgs_runtime.files`), strictly parsed."""
    import cantools

    return cantools.database.load_string(file_text(path), database_format="dbc", strict=True)
