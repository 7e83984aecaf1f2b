"""One DBC signal compiled to shift, mask and SI scale constants (:class:`Field`)."""

from __future__ import annotations

import math
from typing import NamedTuple


class Field(NamedTuple):
    """One DBC signal compiled to integer operations and an SI scale."""

    name: str
    shift: int  # right shift of the frame integer (little- or big-endian view)
    mask: int
    sign_bit: int  # 0 for unsigned signals
    big_endian: bool
    factor: float  # raw -> SI
    offset: float  # SI offset
    minimum: float  # SI, -inf when the DBC gives none
    maximum: float
    length_bits: int

    def raw(self, le_int: int, be_int: int) -> int:
        v = ((be_int if self.big_endian else le_int) >> self.shift) & self.mask
        if self.sign_bit and v & self.sign_bit:
            v -= self.mask + 1
        return v

    def value(self, le_int: int, be_int: int) -> float:
        return self.raw(le_int, be_int) * self.factor + self.offset

    def place(self, raw: int) -> tuple[int, bool]:
        """Raw value positioned in the frame integer, and which integer view it is for."""
        return (raw & self.mask) << self.shift, self.big_endian

    def raw_range(self) -> tuple[int, int]:
        """The smallest and largest raw value the field holds."""
        if self.sign_bit:
            return -(self.mask + 1) // 2, self.mask // 2
        return 0, self.mask


def any_big_endian(*fields: Field | None) -> bool:
    """Whether some of ``fields`` (None for an absent one) is big-endian (Motorola)."""
    return any(f is not None and f.big_endian for f in fields)


def _shift(signal, n_bits: int) -> tuple[int, bool]:
    """Right shift of the signal's LSB in the frame integer, and whether that is the big-endian view."""
    if signal.byte_order == "little_endian":
        return signal.start, False
    # DBC start bit of a Motorola signal is its MSB in sawtooth numbering.
    sb = signal.start
    msb_linear = (sb // 8) * 8 + (7 - sb % 8)
    lsb_linear = msb_linear + signal.length - 1
    return n_bits - 1 - lsb_linear, True


def _si_limits(signal, unit_factor: float, scale: float) -> tuple[float, float]:
    """The DBC [min|max] in SI, widened by half a step; (-inf, inf) when the DBC gives none."""
    mn = signal.minimum
    mx = signal.maximum
    if mn is None or mx is None or (mn == 0 and mx == 0):
        return -math.inf, math.inf
    lo, hi = float(mn) * unit_factor, float(mx) * unit_factor
    if lo > hi:
        lo, hi = hi, lo
    # tolerate the rounding of DBC limits written with few digits
    tol = abs(scale) * 0.5
    return lo - tol, hi + tol


def compile_field(signal, message_length: int, unit_factor: float) -> Field:
    """Compile a cantools signal of a message of ``message_length`` bytes."""
    length = signal.length
    shift, big = _shift(signal, message_length * 8)
    mask = (1 << length) - 1
    sign_bit = (1 << (length - 1)) if signal.is_signed else 0
    scale = float(signal.scale) * unit_factor
    offset = float(signal.offset) * unit_factor
    lo, hi = _si_limits(signal, unit_factor, scale)
    return Field(signal.name, shift, mask, sign_bit, big, scale, offset, lo, hi, length)
