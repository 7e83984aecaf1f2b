"""A message codec for what the generated straight-line code does not express: a named
integrity scheme, sign-magnitude pairs, value maps and constant fields.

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
* **constants**: fields written with the same value into every frame (Toyota's ``SET_ME_1``).

The wrapped functions keep the generated ones' signatures, so the phases, the emulated unit
and the replay use them unchanged. The reference protocol never comes here: its CRC-8 J1850
stays in the generated code (and the compiled build).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

from .fields import Field
from .integrity import RejectReason

R_NONE = RejectReason.NONE
R_CRC = RejectReason.CRC


class Slot:
    """How one logical value sits in the full field list of the base codec."""

    __slots__ = ("index", "sign_index", "on_raw", "off_raw")

    def __init__(self, *, index: int, sign_index: int = -1, on_raw: float | None = None,
                 off_raw: float | None = None) -> None:
        self.index = index  # the (magnitude) field
        self.sign_index = sign_index  # the sign field of a sign-magnitude pair (-1: none)
        self.on_raw = on_raw  # value map of a 0/1 value (None: none)
        self.off_raw = off_raw


def _placed_le(f: Field, raw: int, length: int) -> int:
    """``raw`` placed in the little-endian payload integer."""
    placed, big = f.place(raw)
    if big:
        placed = int.from_bytes(placed.to_bytes(length, "big"), "little")
    return placed


def wrap_codec(*, check: Callable, encode: Callable, length: int, frame_id: int, is_extended: bool,
               n_fields: int, slots: Sequence[Slot], constants: Sequence[tuple[int, float]],
               checksum: Field | None, scheme: Any) -> tuple[Callable, Callable]:
    """(check, encode) over the logical values only, around a generated codec of ``n_fields``
    fields (the logical ones, the sign fields and the constant fields)."""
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
            if s.on_raw is not None:
                v = 1 if v == s.on_raw else 0
            elif s.sign_index >= 0 and values[s.sign_index]:
                v = -v
            out.append(v)
        return R_NONE, tuple(out), counter, sequence

    def wrapped_encode(values: Sequence[Any], counter: int = 0, sequence: int = 0) -> bytes:
        full: list[float | None] = list(template)  # (a value map's raws are both set or both None)
        for s, v in zip(slots, values):
            if s.on_raw is not None:
                full[s.index] = s.on_raw if v else s.off_raw
            elif s.sign_index >= 0:
                negative = v < 0
                full[s.index] = -v if negative else v
                full[s.sign_index] = 1 if negative else 0
            else:
                full[s.index] = v
        payload = encode(full, counter, sequence)
        if checksum is None:
            return payload
        le = int.from_bytes(payload, "little")
        le = (le & clear) | _placed_le(checksum, checksum_of(le, counter) & checksum.mask, length)
        return le.to_bytes(length, "little")

    wrapped_check.__doc__ = check.__doc__
    wrapped_encode.__doc__ = encode.__doc__
    return wrapped_check, wrapped_encode
