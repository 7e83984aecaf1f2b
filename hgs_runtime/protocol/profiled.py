"""A message codec for what the generated straight-line code does not express: a named
integrity scheme, sign-magnitude pairs, value maps, constant fields, fields written by the
frame's enable, sums of fields and a unit state combined from several signals.

The generated codec (:mod:`.codegen`) still does the layout work: DLC, every field's
shift, mask, SI scale and DBC range, the counter. Around it this module adds, per message
of a steering-unit profile:

* **checksum scheme** (:mod:`.schemes`): on receive, the scheme is computed over the payload
  with the checksum signal's bits cleared and compared with the checksum signal (a mismatch
  is :attr:`RejectReason.CRC`); on send, it is computed and placed after the rest is encoded;
* **sign-magnitude**: a logical value is carried as a magnitude signal (scaled) and a sign
  signal (1: negative), e.g. VW's ``HCA_01_LM_Offset`` + ``HCA_01_LM_OffSign``;
* **value maps**: a logical 0/1 (the command's enable) written as two raw values of a
  signal (e.g. a mode request 0x10 off / 0x14 on); read back, only the enabled value is 1;
* **constants**: fields written with the same value into every frame (Toyota's ``SET_ME_1``);
* **switched constants**: fields written with one raw value into an enabled frame and another
  into a disabled one (Hyundai CAN FD's ``LKA_SysIndReq``, 2 enabled, 1 not), by the enable of
  the same frame. They are not the enable: read back, the enable comes from the enable signal
  alone, and a frame whose switched field does not hold the value of that enable is refused
  (:attr:`RejectReason.RANGE`), so such a field can never make a frame enabled that the output
  checker reads as disabled;
* **sums**: one logical value read as the sum of the SI values of several fields of the message
  (Chrysler's ``STEERING_ANGLE`` in 0.5° plus ``STEERING_ANGLE_HP`` in 0.1°); written (by the
  emulated unit), each field but the last takes what remains rounded to its own step, the last
  the rest (:class:`Sum`);
* **combined unit state**: the logical ``unit_state`` from several signals of the message: the
  fault value when any fault signal is at one of its fault values, else the ready value when
  every ready signal is at one of its ready values, else the not-ready value
  (:class:`CombinedState`), so the core still sees one state.

The wrapped functions keep the generated ones' signatures, so the phases, the emulated unit
and the replay use them unchanged. The reference protocol never comes here: its CRC-8 J1850
stays in the generated code (and the compiled build).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

from .fields import Field
from .integrity import RejectReason

R_NONE = RejectReason.NONE
R_CRC = RejectReason.CRC
R_RANGE = RejectReason.RANGE


class StateMember:
    """One signal of a combined unit state: its raw field, the raw values that mean a fault and
    those that mean ready (either may be empty), and the raws the emulated unit writes."""

    __slots__ = ("field", "fault", "ready", "ok_raw", "fault_raw", "not_ready_raw")

    def __init__(self, *, field: Field, fault: tuple[int, ...], ready: tuple[int, ...], ok_raw: int,
                 fault_raw: int, not_ready_raw: int) -> None:
        self.field = field  # read raw (factor 1, offset 0)
        self.fault = fault  # any of these (on any fault member): fault
        self.ready = ready  # () or the values this signal must be at for ready
        self.ok_raw = ok_raw  # neither a fault nor a not-ready value
        self.fault_raw = fault_raw  # the first fault value (= ok_raw when it has none)
        self.not_ready_raw = not_ready_raw  # a value neither fault nor ready (= ok_raw when it has no ready values)


class CombinedState:
    """A unit state from several signals of one message: any-of fault, all-of ready."""

    __slots__ = ("members", "fault_value", "ready_value", "not_ready_value", "fault_values", "ready_values")

    def __init__(self, *, members: tuple[StateMember, ...], fault_value: int, ready_value: int,
                 not_ready_value: int, fault_values: frozenset, ready_values: frozenset) -> None:
        self.members = members
        self.fault_value = fault_value  # the logical state decoded when a fault signal says so
        self.ready_value = ready_value  # ... when every ready condition holds
        self.not_ready_value = not_ready_value  # ... otherwise
        self.fault_values = fault_values  # the logical states the protocol takes as a fault
        self.ready_values = ready_values  # ... and as ready

    def decode(self, raws: Sequence[int]) -> int:
        """The logical state of the members' raw values (in ``members`` order)."""
        for m, raw in zip(self.members, raws):
            if raw in m.fault:
                return self.fault_value
        for m, raw in zip(self.members, raws):
            if m.ready and raw not in m.ready:
                return self.not_ready_value
        return self.ready_value

    def encode(self, value: Any) -> list[int]:
        """The members' raw values for the logical state ``value`` (what the emulated unit sends)."""
        raws = [m.ok_raw for m in self.members]
        wanted = self.fault_value if value in self.fault_values else \
            self.ready_value if value in self.ready_values else self.not_ready_value
        if wanted == self.fault_value:
            j = next((j for j, m in enumerate(self.members) if m.fault), -1)
            if j >= 0:
                raws[j] = self.members[j].fault_raw
                return raws
            wanted = self.not_ready_value  # no fault signal: the nearest it can say
        if wanted == self.not_ready_value:
            j = next((j for j, m in enumerate(self.members) if m.ready), -1)
            if j >= 0:
                raws[j] = self.members[j].not_ready_raw
        return raws


class Sum:
    """One logical value as the sum of the SI values of several fields (``parts``, in order)."""

    __slots__ = ("parts",)

    def __init__(self, parts: tuple[Field, ...]) -> None:
        self.parts = parts

    def split(self, value: float) -> list[float]:
        """``value`` over the parts: each but the last the remainder rounded to its own step and
        held within its range, the last the rest (which its encoding clamps and rounds)."""
        out = []
        rest = float(value)
        for f in self.parts[:-1]:
            lo, hi = f.raw_range()
            raw = round((rest - f.offset) / f.factor) if math.isfinite(rest) else 0
            raw = min(max(raw, lo), hi)
            v = min(max(raw * f.factor + f.offset, f.minimum), f.maximum)
            out.append(v)
            rest -= v
        out.append(rest)
        return out


class Slot:
    """How one logical value sits in the full field list of the base codec."""

    __slots__ = ("index", "sign_index", "on_raw", "off_raw", "parts", "summed", "state")

    def __init__(self, *, index: int, sign_index: int = -1, on_raw: float | None = None,
                 off_raw: float | None = None, parts: tuple[int, ...] = (), summed: Sum | None = None,
                 state: CombinedState | None = None) -> None:
        self.index = index  # the (magnitude, first summed, first state) field
        self.sign_index = sign_index  # the sign field of a sign-magnitude pair (-1: none)
        self.on_raw = on_raw  # value map of a 0/1 value (None: none)
        self.off_raw = off_raw
        self.parts = parts  # the fields of a sum or of a combined state, ``index`` first (): neither
        self.summed = summed  # a sum of fields (None: none)
        self.state = state  # a unit state combined from several signals (None: none)


class Switched:
    """A field written with one raw value in a disabled frame and another in an enabled one."""

    __slots__ = ("index", "off_raw", "on_raw")

    def __init__(self, *, index: int, off_raw: int, on_raw: int) -> None:
        self.index = index  # in the base codec's fields
        self.off_raw = off_raw
        self.on_raw = on_raw


def _placed_le(f: Field, raw: int, length: int) -> int:
    """``raw`` placed in the little-endian payload integer."""
    placed, big = f.place(raw)
    if big:
        placed = int.from_bytes(placed.to_bytes(length, "big"), "little")
    return placed


def wrap_codec(*, check: Callable, encode: Callable, length: int, frame_id: int, is_extended: bool,
               n_fields: int, slots: Sequence[Slot], constants: Sequence[tuple[int, float]],
               checksum: Field | None, scheme: Any, switched: Sequence[Switched] = (),
               enable_at: int = -1) -> tuple[Callable, Callable]:
    """(check, encode) over the logical values only, around a generated codec of ``n_fields``
    fields (the logical ones, the sign fields, the further fields of sums and combined states,
    the constant and the switched fields); ``enable_at``: the logical index of the enable the
    ``switched`` fields follow."""
    template = [0.0] * n_fields
    for i, v in constants:
        template[i] = v
    full_mask = (1 << (8 * length)) - 1
    clear = full_mask & ~_placed_le(checksum, checksum.mask, length) if checksum is not None else full_mask

    def checksum_of(le: int, counter: int) -> int:
        return int(scheme.compute(frame_id, is_extended, (le & clear).to_bytes(length, "little"), counter))

    def wrapped_check(data: Any, dlc: Any) -> tuple:
        reason, values, counter, sequence = check(data, dlc)
        if reason is not R_NONE:
            return reason, (), -1, -1
        if checksum is not None:
            le = int.from_bytes(bytes(data[:length]), "little")
            be = int.from_bytes(bytes(data[:length]), "big")
            if checksum.raw(le, be) != checksum_of(le, counter if counter >= 0 else 0):
                return R_CRC, (), -1, -1
        out = []
        for s in slots:
            v = values[s.index]
            if s.state is not None:
                v = s.state.decode([values[j] for j in s.parts])
            elif s.summed is not None:
                v = sum(values[j] for j in s.parts)
            elif s.on_raw is not None:
                v = 1 if v == s.on_raw else 0
            elif s.sign_index >= 0 and values[s.sign_index]:
                v = -v
            out.append(v)
        if switched:
            enabled = bool(out[enable_at])
            for w in switched:
                if values[w.index] != (w.on_raw if enabled else w.off_raw):
                    return R_RANGE, (), -1, -1
        return R_NONE, tuple(out), counter, sequence

    def wrapped_encode(values: Sequence[Any], counter: int = 0, sequence: int = 0) -> bytes:
        full: list[float | None] = list(template)  # (a value map's raws are both set or both None)
        for s, v in zip(slots, values):
            if s.state is not None:
                for j, raw in zip(s.parts, s.state.encode(v)):
                    full[j] = raw
            elif s.summed is not None:
                for j, part in zip(s.parts, s.summed.split(v)):
                    full[j] = part
            elif s.on_raw is not None:
                full[s.index] = s.on_raw if v else s.off_raw
            elif s.sign_index >= 0:
                negative = v < 0
                full[s.index] = -v if negative else v
                full[s.sign_index] = 1 if negative else 0
            else:
                full[s.index] = v
        if switched:
            enabled = bool(values[enable_at])
            for w in switched:
                full[w.index] = w.on_raw if enabled else w.off_raw
        payload = encode(full, counter, sequence)
        if checksum is None:
            return payload
        le = int.from_bytes(payload, "little")
        le = (le & clear) | _placed_le(checksum, checksum_of(le, counter) & checksum.mask, length)
        return le.to_bytes(length, "little")

    wrapped_check.__doc__ = check.__doc__
    wrapped_encode.__doc__ = encode.__doc__
    return wrapped_check, wrapped_encode
