"""A protocol as a human-readable table: one row per mapped signal (``hgs dbc`` prints it)."""

from __future__ import annotations

from .fields import Field
from .mapping import MessageCodec, Protocol


def _integrity(m: MessageCodec) -> str:
    """The integrity signals a message has ("counter,crc", …), "-" for none."""
    roles = (("counter", m.counter), ("crc", m.crc), ("sequence", m.sequence))
    return ",".join(role for role, f in roles if f) or "-"


def _bits(f: Field) -> str:
    """Width and signedness ("16s", "2u"), "/BE" for a big-endian (Motorola) signal."""
    return f"{f.length_bits}{'s' if f.sign_bit else 'u'}{'/BE' if f.big_endian else ''}"


def describe(protocol: Protocol) -> list[tuple[str, ...]]:
    """Rows (group, message, id, logical, signal, bits, SI factor, integrity) for ``hgs dbc``,
    in the order steering, vehicle, command, status, control."""
    rows: list[tuple[str, ...]] = []
    for m in (protocol.steering, *protocol.vehicle, protocol.command, protocol.status, protocol.control):
        if m is None:
            continue
        integrity = _integrity(m)
        for lname, f in zip(m.logical, m.fields):
            rows.append((m.group, m.name, f"0x{m.frame_id:X}", lname, f.name, _bits(f), f"{f.factor:.6g}", integrity))
    return rows
