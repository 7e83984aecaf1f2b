"""Frame integrity: the CRC-8 SAE J1850, the identifier bytes it covers, and why a frame is rejected.

The rules (documented in docs/connecting/units.md#the-reference-protocol as well):

* **DLC** must equal the DBC message length.
* **CRC**: CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF)
  over the identifier (2 bytes little-endian for 11-bit, 4 bytes for 29-bit IDs)
  followed by all payload bytes with the CRC field's bits cleared.
* **Counter**: 4-bit (or any width) rolling counter, +1 modulo 2^n per frame. The
  receiver accepts a step of 1..``max_counter_step``; a repeated value means the
  sender is frozen, a larger step means lost frames — both reject the frame. The
  first frame, or the first after a stale period, resynchronises.
* **Sequence** (vehicle state): every frame of one vehicle-state instant carries the
  same sequence value; the runtime only combines frames with equal sequence.
* **Range**: a value outside the DBC ``[min|max]`` (when the DBC gives one) or not
  finite rejects the frame.

This module imports nothing of the package: the generated ``hgs_runtime/_codecs.py``
imports :data:`J1850_TABLE` and :class:`RejectReason` from it.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Iterable


class RejectReason(IntEnum):
    """Why a received frame was not used (``NONE``: it was)."""

    NONE = 0
    DLC = 1
    CRC = 2
    COUNTER = 3
    RANGE = 4
    NON_FINITE = 5
    REPEATED = 6
    # the network feed's datagrams (hgs_runtime.protocol.datagrams) besides CRC, RANGE, NON_FINITE, REPEATED
    SIZE = 7  # not the layout's length
    MAGIC = 8  # not the layout's magic bytes
    VERSION = 9  # a layout version this runtime does not read
    REVERSED = 10  # a sequence number older than the newest accepted one


def _crc8_table(poly: int) -> bytes:
    """The 256 CRC-8 values of ``poly`` (a bytes object: the compiled codecs index it natively)."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return bytes(table)


J1850_TABLE = _crc8_table(0x1D)  # the byte-wise table of the CRC-8 SAE J1850 polynomial


def crc8_j1850(data: bytes | bytearray | Iterable[int]) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, xor-out 0xFF (check value 0x4B)."""
    crc = 0xFF
    table = J1850_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF


def id_bytes(frame_id: int, is_extended: bool) -> bytes:
    """The identifier as the CRC covers it: 2 bytes little-endian (11-bit) or 4 (29-bit)."""
    return frame_id.to_bytes(4 if is_extended else 2, "little")
