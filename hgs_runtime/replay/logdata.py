"""What a log reader gives: the frames with their directions and time stamps, and what
stopped the reading (:class:`LogData`); the frame tuples are made in one place
(:func:`frame_tuples`)."""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field
from itertools import repeat

from ..core.frames import Frame


class LogError(Exception):
    """A log that cannot be read at all (exit status 1)."""


@dataclass
class LogData:
    path: str
    format: str
    frames: list  # frames.Frame (timestamp in field 5)
    rx: bytearray  # 1: received by the runtime, 0: sent by it
    ts: array  # timestamps (s), same order
    file_size: int = 0
    bytes_read: int = 0
    damage: str | None = None  # what stopped the reading, None when the whole file was read
    damage_offset: int | None = None  # byte offset of the damage
    notes: list = field(default_factory=list)
    header_objects: int | None = None
    objects_read: int = 0
    has_direction: bool = True
    first_timestamp: float | None = None
    skipped_objects: dict = field(default_factory=dict)  # BLF object type -> count of objects that are not frames
    # (frames, ids, extended, error): the ids, id types and error flags of ``frames`` (this
    # very list) as numpy arrays, made by the reader (see cycles.frame_columns)
    columns: tuple | None = field(default=None, repr=False, compare=False)

    def summary(self) -> dict:
        return {
            "path": self.path,
            "format": self.format,
            "frames": len(self.frames),
            "file_size": self.file_size,
            "bytes_read": self.bytes_read,
            "complete": self.damage is None,
            "damage": self.damage,
            "damage_offset": self.damage_offset,
            "last_timestamp": self.ts[-1] if len(self.ts) else None,
            "header_objects": self.header_objects,
            "objects_read": self.objects_read,
            "has_direction": self.has_direction,
            "notes": list(self.notes),
            "skipped_objects": [{"type": t, "count": n} for t, n in sorted(self.skipped_objects.items())],
        }


class FrameColumns:
    """The frames of a log, one list (or typed array) per field, while the log is read; the
    readers append to them, and :func:`frame_tuples` makes the frame tuples at the end."""

    __slots__ = ("ids", "data", "dlc", "extended", "error", "ts", "rx")

    def __init__(self) -> None:
        self.ids = array("q")
        self.data: list = []
        self.dlc: list = []
        self.extended: list = []
        self.error: list = []
        self.ts = array("d")
        self.rx = bytearray()  # 1 received, 0 sent

    def __len__(self) -> int:
        return len(self.ts)


# Frame field -> the column that fills it (a field of Frame without a column gets its default)
_FIELD_COLUMNS = {"arbitration_id": "ids", "data": "data", "dlc": "dlc", "is_extended_id": "extended",
                  "is_error_frame": "error", "timestamp": "ts"}


def frame_tuples(cols: FrameColumns) -> list:
    """The frames as :class:`~hgs_runtime.core.frames.Frame` tuples, the one place where the replay
    makes them: the columns zipped in ``Frame``'s field order, each tuple made in C
    (``tuple.__new__`` over ``zip``, no Python call per frame). ``is_rx`` (if ``Frame`` has
    it) comes from the direction column; any other field has its default."""
    n = len(cols)
    columns: list = []
    for name in Frame._fields:
        if name in _FIELD_COLUMNS:
            columns.append(getattr(cols, _FIELD_COLUMNS[name]))
        elif name == "is_rx":
            columns.append(_as_bools(cols.rx))
        else:
            columns.append(repeat(Frame._field_defaults[name], n))
    return list(map(tuple.__new__, repeat(Frame, n), zip(*columns)))


def _as_bools(flags: bytearray) -> list:
    import numpy as np

    return np.frombuffer(bytes(flags), dtype=np.uint8).astype(bool).tolist()


def numpy_columns(cols: FrameColumns) -> tuple:
    """(ids, extended, error) of the frames as numpy arrays (``LogData.columns``), the ids
    without a copy."""
    import numpy as np

    ids = np.frombuffer(cols.ids, dtype=np.int64) if len(cols.ids) else np.zeros(0, dtype=np.int64)
    return ids, np.array(cols.extended, dtype=bool), np.array(cols.error, dtype=bool)
