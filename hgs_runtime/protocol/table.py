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
    for m in protocol.messages():
        integrity = _integrity(m)
        for lname, f in zip(m.logical, m.fields):
            rows.append((m.group, m.name, f"0x{m.frame_id:X}", lname, f.name, _bits(f), f"{f.factor:.6g}", integrity))
    return rows


MESSAGE_HEADER = ("message", "id", "direction", "period", "stale after", "counter", "integrity", "signals (SI)")
DIRECTIONS = {"steering": "unit -> runtime", "vehicle": "simulator -> runtime", "control": "host -> runtime",
              "command": "runtime -> unit", "status": "runtime -> bus"}


def _scaling(m: MessageCodec, i: int, f: Field) -> str:
    """One signal's SI scaling: "driver_torque=Sig*0.001", with its sign signal or value map."""
    text = f"{m.logical[i]}={f.name}*{f.factor:.6g}" + (f"{f.offset:+.6g}" if f.offset else "")
    if m.signs and m.signs[i]:
        text += f" (sign {m.signs[i]})"
    if m.value_maps and m.value_maps[i] is not None:
        off, on = m.value_maps[i]
        text = f"{m.logical[i]}={f.name} (0x{off:X} disabled, 0x{on:X} enabled)"
    return text


def describe_messages(protocol: Protocol, period: float, stale_periods: float) -> list[tuple[str, ...]]:
    """Rows of :data:`MESSAGE_HEADER`, one per mapped message: direction, expected period,
    staleness limit (inputs), counter width, integrity scheme with its parameters, and the SI
    scaling of every signal (and the constants written into every frame)."""
    rows: list[tuple[str, ...]] = []
    for m in protocol.messages():
        p = m.period or period
        stale = f"{stale_periods * p * 1000:.1f} ms" if m.group in ("steering", "vehicle") else "-"
        counter = f"{m.counter.length_bits} bits" if m.counter is not None else "none"
        signals = [_scaling(m, i, f) for i, f in enumerate(m.fields)]
        signals += [f"{name}={value:g} (constant)" for name, value in m.constants]
        rows.append((m.name, f"0x{m.frame_id:X}", DIRECTIONS[m.group],
                     f"{p * 1000:.2f} ms" + ("" if m.period else " (runtime)"), stale, counter, m.integrity_text,
                     "; ".join(signals)))
    return rows
