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


def _parts(m: MessageCodec, i: int, f: Field) -> tuple[Field, ...]:
    """The fields logical signal ``i`` is read from: the summed ones, those of a combined unit state, or ``f``."""
    if m.sums and m.sums[i]:
        return m.sums[i]
    if m.states and m.states[i] is not None:
        return tuple(member.field for member in m.states[i].members)
    return (f,)


def describe(protocol: Protocol) -> list[tuple[str, ...]]:
    """Rows (group, message, id, logical, signal, bits, SI factor, integrity) for ``hgs dbc``,
    in the order steering, vehicle, command, status, control; a sum's fields joined by "+", a
    combined unit state's signals by "|"."""
    rows: list[tuple[str, ...]] = []
    for m in protocol.messages():
        integrity = _integrity(m)
        for i, (lname, f) in enumerate(zip(m.logical, m.fields)):
            parts = _parts(m, i, f)
            join = "+" if m.sums and m.sums[i] else "|"
            rows.append((m.group, m.name, f"0x{m.frame_id:X}", lname, join.join(p.name for p in parts),
                         join.join(_bits(p) for p in parts), join.join(f"{p.factor:.6g}" for p in parts), integrity))
    return rows


MESSAGE_HEADER = ("message", "id", "direction", "period", "stale after", "counter", "integrity", "signals (SI)")
DIRECTIONS = {"steering": "unit -> runtime", "vehicle": "simulator -> runtime", "control": "host -> runtime",
              "command": "runtime -> unit", "status": "runtime -> bus"}


def _scaled(f: Field) -> str:
    return f"{f.name}*{f.factor:.6g}" + (f"{f.offset:+.6g}" if f.offset else "")


def _raws(values: tuple[int, ...]) -> str:
    return str(values[0]) if len(values) == 1 else "{" + ", ".join(map(str, values)) + "}"


def _state_text(state) -> str:
    """A combined unit state in words: "3 if A=1 or B=1, else 1 if C=0, else 0"."""
    fault = " or ".join(f"{x.field.name}={_raws(x.fault)}" for x in state.members if x.fault)
    ready = " and ".join(f"{x.field.name}={_raws(x.ready)}" for x in state.members if x.ready)
    text = f"{state.fault_value} (fault) if {fault}, else " if fault else ""
    text += f"{state.ready_value} (ready) if {ready}, else {state.not_ready_value}" if ready else \
        f"{state.ready_value} (ready)"
    return text


def _scaling(m: MessageCodec, i: int, f: Field) -> str:
    """One signal's SI scaling: "driver_torque=Sig*0.001", with its sign signal or value map; a sum
    of fields, a combined unit state."""
    if m.sums and m.sums[i]:
        return f"{m.logical[i]}=" + " + ".join(_scaled(p) for p in m.sums[i])
    if m.states and m.states[i] is not None:
        return f"{m.logical[i]}={_state_text(m.states[i])}"
    text = f"{m.logical[i]}={_scaled(f)}"
    if m.signs and m.signs[i]:
        text += f" (sign {m.signs[i]})"
    if m.value_maps and m.value_maps[i] is not None:
        off, on = m.value_maps[i]
        text = f"{m.logical[i]}={f.name} (0x{off:X} disabled, 0x{on:X} enabled)"
    return text


def describe_messages(protocol: Protocol, period: float, stale_periods: float) -> list[tuple[str, ...]]:
    """Rows of :data:`MESSAGE_HEADER`, one per mapped message: direction, expected period,
    staleness limit (inputs), counter width, integrity scheme with its parameters, and the SI
    scaling of every signal (and the constants written into every frame or by its enable)."""
    rows: list[tuple[str, ...]] = []
    for m in protocol.messages():
        p = m.period or period
        stale = f"{stale_periods * p * 1000:.1f} ms" if m.group in ("steering", "vehicle") else "-"
        counter = f"{m.counter.length_bits} bits" if m.counter is not None else "none"
        signals = [_scaling(m, i, f) for i, f in enumerate(m.fields)]
        signals += [f"{name}={value:g} (constant)" for name, value in m.constants]
        signals += [f"{name}={off} disabled, {on} enabled (by the frame's enable)" for name, off, on in m.switched]
        rows.append((m.name, f"0x{m.frame_id:X}", DIRECTIONS[m.group],
                     f"{p * 1000:.2f} ms" + ("" if m.period else " (runtime)"), stale, counter, m.integrity_text,
                     "; ".join(signals)))
    return rows
