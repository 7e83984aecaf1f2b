"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The one CAN frame type.

Every part of the runtime passes frames as :class:`Frame`: the plant node sends them, the
lock-step simulator hands them to the step and keeps them as the trial's log, the replay
rebuilds them from a log, and the step reads them. Its field names are those of
``can.Message``, so a ``can.Message`` (what the live loop receives) steps alike:
:func:`frame_fields` reads either.

A frame's identity on the bus is its arbitration id *and* its id type (11 or 29 bit):
:func:`frame_key` makes the one key every lookup by id uses.
"""

from __future__ import annotations

from typing import Any, Final, NamedTuple


class Frame(NamedTuple):
    """A CAN frame (the field names of ``can.Message``)."""

    arbitration_id: int
    data: bytes
    dlc: int = 8
    is_extended_id: bool = False
    is_error_frame: bool = False
    timestamp: float = 0.0  # s
    is_rx: bool = True  # False: sent by the runtime itself


FRAME: Final = Frame  # (a Final name: read natively when compiled)
EXTENDED_KEY_BIT: Final = 1 << 29  # above every 29-bit id


def frame_key(arbitration_id: int, is_extended_id: bool) -> int:
    """The lookup key of a frame id: 11- and 29-bit ids of the same number differ."""
    return arbitration_id | EXTENDED_KEY_BIT if is_extended_id else arbitration_id


def make_frame(arbitration_id: int, data: bytes, dlc: int, is_extended_id: bool, timestamp: float = 0.0,
               is_rx: bool = True, is_error_frame: bool = False) -> Frame:
    """A :class:`Frame`, made without the named tuple's interpreted ``__new__`` (the plant
    node makes several a cycle); ``tests/test_frames.py`` holds it to ``Frame(...)``."""
    return tuple.__new__(FRAME, (arbitration_id, data, dlc, is_extended_id, is_error_frame, timestamp, is_rx))


def is_fd_payload(data: "bytes | bytearray | memoryview") -> bool:
    """A payload over 8 bytes is a CAN FD frame's: it goes on the bus and into the log as one,
    with the bit-rate switch (a classic frame holds 8 bytes). A :class:`Frame` does not say
    whether a frame of 8 bytes or fewer was FD: such a frame is sent and logged as classic."""
    return len(data) > 8


def frame_fields(f: Any) -> tuple[int, Any, int, bool, bool]:
    """``(arbitration_id, data, dlc, is_extended_id, is_error_frame)`` of a :class:`Frame`
    or of anything with those attributes (a ``can.Message``)."""
    if isinstance(f, Frame):
        return f[0], f[1], f[2], bool(f[3]), bool(f[4])
    return f.arbitration_id, f.data, f.dlc, bool(f.is_extended_id), bool(f.is_error_frame)
