"""CAN protocol: logical signals mapped onto any DBC, compiled to fast codecs.

The frame layout lives in the DBC only. The config maps each *logical* signal the
runtime needs (``driver_torque``, ``x``, ``torque_request`` …) to a
``Message.Signal`` of the DBC, and names per message an optional rolling counter,
an optional CRC and (for the vehicle state, which may span several frames) a
sequence signal. :func:`build_protocol` reads the DBC with cantools once and
compiles every mapped signal into shift/mask/scale constants, so decoding a frame
inside the 120 Hz step costs a few microseconds and no cantools call.

Integrity rules (documented in the README as well):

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

Values come out in SI units: the DBC unit string of each signal is converted with
:data:`hgs_runtime.conventions.UNIT_TO_SI`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable, Iterable, Mapping, NamedTuple

from .conventions import si_factor

# ---------------------------------------------------------------------------
# CRC-8 SAE J1850


def _crc8_table(poly: int) -> bytes:
    """The 256 CRC-8 values of ``poly`` (a bytes object: the compiled codecs index it natively)."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return bytes(table)


_J1850_TABLE = _crc8_table(0x1D)


def crc8_j1850(data: bytes | bytearray | Iterable[int]) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, xor-out 0xFF (check value 0x4B)."""
    crc = 0xFF
    table = _J1850_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF


def id_bytes(frame_id: int, is_extended: bool) -> bytes:
    return frame_id.to_bytes(4 if is_extended else 2, "little")


# ---------------------------------------------------------------------------
# Logical signals


class Dim(IntEnum):
    NONE = 0
    LENGTH = 1
    ANGLE = 2
    ANGULAR_RATE = 3
    SPEED = 4
    TORQUE = 5


_DIM_UNITS: dict[Dim, tuple[str, ...]] = {
    Dim.NONE: ("", "-"),
    Dim.LENGTH: ("m", "mm", "cm", "km"),
    Dim.ANGLE: ("rad", "mrad", "deg", "°"),
    Dim.ANGULAR_RATE: ("rad/s", "deg/s", "°/s"),
    Dim.SPEED: ("m/s", "km/h", "kph"),
    Dim.TORQUE: ("nm", "n·m", "n.m", "n*m"),
}

# group -> logical signal -> (dimension, required)
LOGICAL_SIGNALS: dict[str, dict[str, tuple[Dim, bool]]] = {
    "steering": {
        "driver_torque": (Dim.TORQUE, True),
        "wheel_angle": (Dim.ANGLE, True),
        "wheel_rate": (Dim.ANGULAR_RATE, False),
        "motor_torque": (Dim.TORQUE, False),
        "unit_state": (Dim.NONE, False),
    },
    "vehicle": {
        "x": (Dim.LENGTH, True),
        "y": (Dim.LENGTH, True),
        "yaw": (Dim.ANGLE, True),
        "speed": (Dim.SPEED, True),
        "yaw_rate": (Dim.ANGULAR_RATE, False),
        "sideslip": (Dim.ANGLE, False),
        "turn_signal": (Dim.NONE, False),
    },
    "command": {
        "torque_request": (Dim.TORQUE, True),
        "enable": (Dim.NONE, False),
    },
    "status": {
        "state": (Dim.NONE, False),
        "fault_code": (Dim.NONE, False),
        "e_y": (Dim.LENGTH, False),
        "e_theta": (Dim.ANGLE, False),
        "late_cycles": (Dim.NONE, False),
        "missed_cycles": (Dim.NONE, False),
    },
    "control": {
        "enable_request": (Dim.NONE, False),
        "preset": (Dim.NONE, False),
        "fault_reset": (Dim.NONE, False),
    },
}

REQUIRED_GROUPS = ("steering", "vehicle", "command")
OPTIONAL_GROUPS = ("status", "control")


class ProtocolError(ValueError):
    """A mapping that does not fit the DBC. ``key`` is the config key path."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key
        self.message = message


# ---------------------------------------------------------------------------
# Compiled fields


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



def compile_field(signal, message_length: int, unit_factor: float) -> Field:
    """Compile a cantools signal of a message of ``message_length`` bytes."""
    n_bits = message_length * 8
    length = signal.length
    if signal.byte_order == "little_endian":
        shift = signal.start
        big = False
    else:
        # DBC start bit of a Motorola signal is its MSB in sawtooth numbering.
        sb = signal.start
        msb_linear = (sb // 8) * 8 + (7 - sb % 8)
        lsb_linear = msb_linear + length - 1
        shift = n_bits - 1 - lsb_linear
        big = True
    mask = (1 << length) - 1
    sign_bit = (1 << (length - 1)) if signal.is_signed else 0
    scale = float(signal.scale) * unit_factor
    offset = float(signal.offset) * unit_factor
    mn = signal.minimum
    mx = signal.maximum
    if mn is None or mx is None or (mn == 0 and mx == 0):
        lo, hi = -math.inf, math.inf
    else:
        lo, hi = float(mn) * unit_factor, float(mx) * unit_factor
        if lo > hi:
            lo, hi = hi, lo
        # tolerate the rounding of DBC limits written with few digits
        tol = abs(scale) * 0.5
        lo -= tol
        hi += tol
    return Field(signal.name, shift, mask, sign_bit, big, scale, offset, lo, hi, length)


class RejectReason(IntEnum):
    NONE = 0
    DLC = 1
    CRC = 2
    COUNTER = 3
    RANGE = 4
    NON_FINITE = 5
    REPEATED = 6


@dataclass(frozen=True, slots=True)
class MessageCodec:
    """A compiled DBC message carrying some logical signals of one group.

    ``check(data, dlc) -> (reason, values, counter, sequence)`` integrity-checks and
    decodes a payload; ``reason`` is :attr:`RejectReason.NONE` for a good frame,
    ``counter``/``sequence`` are -1 when the message has none. Counter continuity is
    judged by the caller, who holds the previous value.

    ``encode(values, counter=0, sequence=0) -> bytes`` encodes logical values (in
    ``logical`` order) with counter, sequence and CRC.

    Both are generated when the protocol is built, as straight-line Python for this
    message's layout (see :func:`codec_source`), so the 120 Hz path does no per-field
    looping; the compiled build has those of the shipped configs compiled.
    """

    group: str
    name: str
    frame_id: int
    is_extended: bool
    length: int
    logical: tuple[str, ...]  # logical names in ``fields`` order
    fields: tuple[Field, ...]
    counter: Field | None
    crc: Field | None
    sequence: Field | None
    crc_clear_mask: int  # little-endian integer mask with the CRC bits cleared
    id_prefix: bytes
    needs_be: bool  # some field is big-endian (Motorola)
    check: Callable[[bytes, int], tuple[RejectReason, tuple[float, ...], int, int]]
    encode: Callable[..., bytes]
    modulus: int  # of the rolling counter, 0 without one (see counter_modulus)
    source: str = ""  # the generated source of check and encode (see codec_source)

    def counter_modulus(self) -> int:
        return self.modulus


def _raw_expr(f: Field) -> str:
    src = "be" if f.big_endian else "le"
    if f.shift == 0:
        return f"({src} & {f.mask})"
    return f"(({src} >> {f.shift}) & {f.mask})"


def _crc_lines(init: int, clear_mask: int, length: int) -> list[str]:
    """CRC-8 (J1850 table ``T``) over the ``length`` little-endian bytes of ``le & clear_mask``
    into ``c``, unrolled: each byte taken from the payload integer by shift and mask, which
    the compiled build keeps native (no bytes object is made; as Python it is a little
    slower than a loop over ``to_bytes``)."""
    lines = [f"    c: int = {init}"]
    for i in range(length):
        bm = (clear_mask >> (8 * i)) & 0xFF
        if bm == 0:  # a byte the CRC is computed with cleared (the CRC's own)
            lines.append("    c = T[c]")
        elif i == 0:
            lines.append(f"    c = T[c ^ (le & {bm})]")
        else:
            lines.append(f"    c = T[c ^ ((le >> {8 * i}) & {bm})]")
    return lines


# The names a generated codec uses besides builtins (the exec namespace, and the header of
# the generated module hgs_runtime/_codecs.py).
_CODEC_GLOBALS = "R_NONE R_DLC R_CRC R_RANGE T".split()


def codec_source(name: str, length: int, fields: tuple[Field, ...], counter: Field | None,
                 crc: Field | None, sequence: Field | None, clear_mask: int, id_prefix: bytes) -> str:
    """The check and encode functions of one message, as Python source.

    The source is typed so that mypyc can compile it as it stands: the payload as one
    ``i64`` (mypyc's native 64-bit integer; a plain ``int`` when run as Python), raw values
    ``int``, scaled ones ``float``. ``tools/gen_codecs.py`` puts the codecs of the shipped
    configs into ``hgs_runtime/_codecs.py``, which the compiled build compiles; any other
    layout runs this same source through ``exec``. A raw value that is not scaled stays an
    ``int`` in the decoded tuple either way.

    An 8-byte payload is read and written as a *signed* 64-bit integer, so that it fits an
    ``i64``; a value placed in the top bit is written sign-extended (``((v ^ s) - s) << shift``),
    which gives the same bits in both builds, as Python's integers are two's complement too."""
    needs_be = any(f is not None and f.big_endian for f in (*fields, counter, crc, sequence))
    crc_init = 0xFF
    for b in id_prefix:
        crc_init = _J1850_TABLE[crc_init ^ b]
    L = length
    sg = ", signed=True" if L == 8 else ""

    def placed(value: str, f: Field) -> str:
        """``value & mask`` shifted into place, sign-extended when it reaches bit 63."""
        bits = f.mask.bit_length()
        if L == 8 and f.shift + bits == 64:
            sbit = 1 << (bits - 1)
            return f"((({value} & {f.mask}) ^ {sbit}) - {sbit}) << {f.shift}"
        return f"({value} & {f.mask}) << {f.shift}"

    # ---- check
    c = ["def check(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:",
         f"    if dlc != {L} or len(data) < {L}:",
         "        return R_DLC, (), -1, -1",
         f"    le: i64 = int.from_bytes(data[:{L}] if len(data) > {L} else data, 'little'{sg})"]
    if needs_be:
        c.append(f"    be: i64 = int.from_bytes(data[:{L}], 'big'{sg})")
    if crc is not None:
        c += _crc_lines(crc_init, clear_mask, L)
        c += [f"    if {_raw_expr(crc)} != (c ^ 255):",
              "        return R_CRC, (), -1, -1"]
    names = []
    for i, f in enumerate(fields):
        r = f"r{i}"
        c.append(f"    {r}: int = {_raw_expr(f)}")
        if f.sign_bit:
            c.append(f"    if {r} & {f.sign_bit}: {r} -= {f.mask + 1}")
        expr = r if f.factor == 1.0 else f"{r} * {f.factor!r}"
        if f.offset != 0.0:
            expr += f" + {f.offset!r}"
        if expr == r:
            names.append(r)
        else:
            names.append(f"v{i}")
            c.append(f"    v{i}: float = {expr}")
        lo_raw = -(f.mask + 1) // 2 if f.sign_bit else 0
        hi_raw = f.mask // 2 if f.sign_bit else f.mask
        ends = sorted((lo_raw * f.factor + f.offset, hi_raw * f.factor + f.offset))
        if not (f.minimum <= ends[0] and ends[1] <= f.maximum):
            c.append(f"    if not ({f.minimum!r} <= {names[-1]} <= {f.maximum!r}):")
            c.append("        return R_RANGE, (), -1, -1")
    cnt = _raw_expr(counter) if counter is not None else "-1"
    seq = _raw_expr(sequence) if sequence is not None else "-1"
    tup = "(" + ", ".join(names) + ("," if len(names) == 1 else "") + ")"
    c.append(f"    return R_NONE, {tup}, {cnt}, {seq}")
    # ---- encode
    e = ["def encode(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:",
         "    le: i64 = 0", "    be: i64 = 0", "    r: i64", "    rb: int", "    x: float", "    d: float"]
    objs = [f"o{i}" for i in range(len(fields))]
    if fields:
        e.append("    " + ", ".join(objs) + ("," if len(objs) == 1 else "") + " = values")
    for i, f in enumerate(fields):
        v = f"v{i}"
        lo_raw = -(f.mask + 1) // 2 if f.sign_bit else 0
        hi_raw = f.mask // 2 if f.sign_bit else f.mask
        # (v - 0.0) and v / 1.0 are v exactly, so those terms are left out
        scaled = v if f.offset == 0.0 else f"({v} - {f.offset!r})"
        if f.factor != 1.0:
            scaled = f"{scaled} / {f.factor!r}"
        # each value as a float first, compiled or not (an int, bool, numpy scalar ...); NaN,
        # inf or beyond ±1e300 (a huge int too): 0, never a crash in the loop
        # (written o > lo and o < hi, so that the comparisons are the value's own: a numpy
        # scalar answers with a numpy bool). Clamped to the raw range before rounding: the
        # same integer as rounding first, and it always fits the i64.
        # A float (numpy's float64 is one) is taken as it is, then the same bounds apply; an
        # int (an IntEnum too) within ±2**62 converts exactly as float() does, in native
        # code when compiled (the general comparisons with a float are generic calls there).
        e += [f"    {v}: float",
              f"    if isinstance(o{i}, float): {v} = o{i}",
              f"    elif isinstance(o{i}, int) and {-(1 << 62)} <= o{i} <= {(1 << 62) - 1}: {v} = float(o{i})",
              f"    else: {v} = float(o{i}) if o{i} > -1e300 and o{i} < 1e300 else 0.0",
              f"    if not ({v} > -1e300 and {v} < 1e300): {v} = 0.0",
              f"    x = {scaled}",
              f"    x = {lo_raw}.0 if x < {lo_raw}.0 else {hi_raw}.0 if x > {hi_raw}.0 else x"]
        if f.mask.bit_length() <= 52:
            # round half to even, as round() does, in native arithmetic: x - int(x) is exact
            # below 2**52
            e += ["    r = int(x)",
                  "    d = x - float(r)",
                  "    if d > 0.5 or (d == 0.5 and r & 1): r += 1",
                  "    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1"]
            e += [f"    {'be' if f.big_endian else 'le'} |= {placed('r', f)}"]
        else:  # a raw range beyond the i64 (a 64-bit signal): Python's int, masked into place
            e += ["    rb = round(x)",
                  f"    rb = {lo_raw} if rb < {lo_raw} else {hi_raw} if rb > {hi_raw} else rb",
                  f"    {'be' if f.big_endian else 'le'} |= {placed('rb', f)}"]
    for f, arg in ((counter, "counter"), (sequence, "sequence")):
        if f is not None:
            e.append(f"    {'be' if f.big_endian else 'le'} |= {placed(arg, f)}")
    if needs_be:
        e.append(f"    le |= int.from_bytes(int(be).to_bytes({L}, 'big'{sg}), 'little'{sg})")
    if crc is not None:
        e += _crc_lines(crc_init, clear_mask, L)
        e += ["    c ^= 255"]
        if crc.big_endian:
            e.append(f"    le |= int.from_bytes(((c & 255) << {crc.shift}).to_bytes({L}, 'big'), 'little'{sg})")
        else:
            e.append(f"    le |= {placed('c', crc)}")
    e.append(f"    return int(le).to_bytes({L}, 'little'{sg})")
    return "\n".join(c) + "\n\n\n" + "\n".join(e) + "\n"


def codec_key(src: str) -> str:
    """The name of a generated codec in hgs_runtime/_codecs.py: a hash of its source."""
    import hashlib

    return hashlib.sha256(src.encode()).hexdigest()[:16]


def _compiled_codec(key: str):
    """(check, encode) of the compiled build for this source, or None."""
    from . import _accel

    if _accel.VARIANT != "compiled":
        return None
    try:
        from . import _codecs
    except ImportError:
        return None
    return _codecs.CODECS.get(key)


def _generate(name: str, length: int, fields: tuple[Field, ...], counter: Field | None,
              crc: Field | None, sequence: Field | None, clear_mask: int, id_prefix: bytes):
    """The check and encode functions of one message, and their source: the compiled ones
    when the build holds this exact source, else the source run through ``exec``."""
    src = codec_source(name, length, fields, counter, crc, sequence, clear_mask, id_prefix)
    built = _compiled_codec(codec_key(src))
    if built is not None:
        return built[0], built[1], src
    check, encode = exec_codec(name, src)
    return check, encode, src


def exec_codec(name: str, src: str):
    """(check, encode) of a generated source, run as Python."""
    ns = {"R_NONE": RejectReason.NONE, "R_DLC": RejectReason.DLC, "R_CRC": RejectReason.CRC,
          "R_RANGE": RejectReason.RANGE, "T": _J1850_TABLE}
    exec(compile(src, f"<codec {name}>", "exec"), ns)
    ns["check"].__doc__ = f"Check and decode a {name} payload."
    ns["encode"].__doc__ = f"Encode a {name} payload."
    return ns["check"], ns["encode"]


# ---------------------------------------------------------------------------
# Building from config


@dataclass(frozen=True, slots=True)
class Protocol:
    """Every mapped message, by group and by frame id."""

    dbc_path: str
    steering: MessageCodec
    vehicle: tuple[MessageCodec, ...]
    command: MessageCodec
    status: MessageCodec | None
    control: MessageCodec | None
    unit_state_ready: frozenset[int]
    unit_state_fault: frozenset[int]
    turn_signal_active: frozenset[int]
    max_counter_step: int

    def by_id(self) -> dict[tuple[int, bool], MessageCodec]:
        out = {}
        for m in (self.steering, *self.vehicle, self.command, self.status, self.control):
            if m is not None:
                out[(m.frame_id, m.is_extended)] = m
        return out

    def vehicle_index(self, logical: str) -> tuple[int, int]:
        """(message index in ``vehicle``, field index) of a vehicle logical signal."""
        for i, m in enumerate(self.vehicle):
            if logical in m.logical:
                return i, m.logical.index(logical)
        return -1, -1


def _split_ref(ref: object, key: str) -> tuple[str, str]:
    if not isinstance(ref, str) or ref.count(".") != 1:
        raise ProtocolError(key, f"expected 'Message.Signal' (a string with one dot), got {ref!r}")
    msg, sig = ref.split(".")
    return msg.strip(), sig.strip()


def build_protocol(
    db,
    dbc_path: str,
    signals: Mapping[str, Mapping[str, str]],
    messages: Mapping[str, Mapping[str, str]],
    unit_overrides: Mapping[str, str] | None = None,
    unit_state_ready: Iterable[int] = (1, 2),
    unit_state_fault: Iterable[int] = (3,),
    turn_signal_active: Iterable[int] = (1, 2, 3),
    max_counter_step: int = 1,
    key_prefix: str = "protocol",
) -> Protocol:
    """Compile the mapping against a loaded cantools database.

    ``signals``: group -> logical name -> "Message.Signal".
    ``messages``: message name -> {"counter": sig, "crc": sig, "sequence": sig} (each optional).
    Raises :class:`ProtocolError` naming the config key on any mismatch.
    """
    unit_overrides = dict(unit_overrides or {})
    db_names = {m.name: m for m in db.messages}
    for mname, integ in messages.items():
        if mname not in db_names:
            raise ProtocolError(
                f"{key_prefix}.messages.{mname}",
                f"message {mname!r} is not in the DBC {dbc_path} (it has: {', '.join(sorted(db_names))})",
            )
        for role in integ:
            if role not in ("counter", "crc", "sequence"):
                raise ProtocolError(
                    f"{key_prefix}.messages.{mname}.{role}",
                    "expected one of 'counter', 'crc', 'sequence'",
                )

    for g in signals:
        if g not in LOGICAL_SIGNALS:
            raise ProtocolError(
                f"{key_prefix}.signals.{g}",
                f"unknown signal group; expected one of {', '.join(LOGICAL_SIGNALS)}",
            )

    def group_codecs(group: str) -> list[MessageCodec]:
        spec = LOGICAL_SIGNALS[group]
        mapping = signals.get(group) or {}
        for lname in mapping:
            if lname not in spec:
                raise ProtocolError(
                    f"{key_prefix}.signals.{group}.{lname}",
                    f"unknown logical signal; expected one of {', '.join(spec)}",
                )
        for lname, (_, required) in spec.items():
            if required and lname not in mapping:
                raise ProtocolError(
                    f"{key_prefix}.signals.{group}.{lname}",
                    "required signal is not mapped; expected 'Message.Signal'",
                )
        per_msg: dict[str, list[tuple[str, object]]] = {}
        for lname, ref in mapping.items():
            key = f"{key_prefix}.signals.{group}.{lname}"
            mname, sname = _split_ref(ref, key)
            if mname not in db_names:
                raise ProtocolError(key, f"message {mname!r} is not in the DBC {dbc_path}")
            msg = db_names[mname]
            sig = next((s for s in msg.signals if s.name == sname), None)
            if sig is None:
                raise ProtocolError(
                    key,
                    f"signal {sname!r} is not in message {mname!r} of {dbc_path} "
                    f"(it has: {', '.join(s.name for s in msg.signals)})",
                )
            if getattr(sig, "is_float", False) or sig.multiplexer_ids:
                raise ProtocolError(key, "float and multiplexed signals are not supported")
            dim = spec[lname][0]
            unit = unit_overrides.get(f"{group}.{lname}", sig.unit)
            factor = si_factor(unit)
            if factor is None or (unit or "").strip().lower() not in _DIM_UNITS[dim]:
                if dim == Dim.NONE and not (unit or "").strip():
                    factor = 1.0
                else:
                    raise ProtocolError(
                        key,
                        f"DBC unit {unit!r} of {mname}.{sname} is not a {dim.name.lower()} unit; "
                        f"expected one of {_DIM_UNITS[dim]} (or set "
                        f"{key_prefix}.unit_overrides.{group}.{lname})",
                    )
            per_msg.setdefault(mname, []).append((lname, (sig, factor)))
        codecs = []
        for mname, items in per_msg.items():
            msg = db_names[mname]
            integ = messages.get(mname, {})

            def integrity(role: str) -> Field | None:
                sname = integ.get(role)
                if sname is None:
                    return None
                sig = next((s for s in msg.signals if s.name == sname), None)
                if sig is None:
                    raise ProtocolError(
                        f"{key_prefix}.messages.{mname}.{role}",
                        f"signal {sname!r} is not in message {mname!r} of {dbc_path}",
                    )
                return compile_field(sig, msg.length, 1.0)

            crc = integrity("crc")
            if crc is not None:
                if crc.length_bits != 8:
                    raise ProtocolError(
                        f"{key_prefix}.messages.{mname}.crc", "expected an 8-bit CRC signal"
                    )
                full = (1 << (msg.length * 8)) - 1
                placed, big = crc.place(crc.mask)
                if big:
                    placed = int.from_bytes(placed.to_bytes(msg.length, "big"), "little")
                clear = full & ~placed
            else:
                clear = (1 << (msg.length * 8)) - 1
            fields = tuple(compile_field(s, msg.length, f) for _, (s, f) in items)
            counter, sequence = integrity("counter"), integrity("sequence")
            prefix = id_bytes(msg.frame_id, bool(msg.is_extended_frame))
            check, encode, source = _generate(mname, msg.length, fields, counter, crc, sequence, clear, prefix)
            codecs.append(
                MessageCodec(
                    group=group,
                    name=mname,
                    frame_id=msg.frame_id,
                    is_extended=bool(msg.is_extended_frame),
                    length=msg.length,
                    logical=tuple(l for l, _ in items),
                    fields=fields,
                    counter=counter,
                    crc=crc,
                    sequence=sequence,
                    crc_clear_mask=clear,
                    id_prefix=prefix,
                    needs_be=any(f is not None and f.big_endian for f in (*fields, counter, crc, sequence)),
                    check=check,
                    encode=encode,
                    modulus=(counter.mask + 1) if counter is not None else 0,
                    source=source,
                )
            )
        return codecs

    built: dict[str, list[MessageCodec]] = {}
    for group in LOGICAL_SIGNALS:
        if group in OPTIONAL_GROUPS and not signals.get(group):
            built[group] = []
            continue
        built[group] = group_codecs(group)
        if group != "vehicle" and len(built[group]) > 1:
            raise ProtocolError(
                f"{key_prefix}.signals.{group}",
                f"all {group} signals must be in one message; got {[c.name for c in built[group]]}",
            )
    veh = built["vehicle"]
    if len(veh) > 1:
        for c in veh:
            if c.sequence is None:
                raise ProtocolError(
                    f"{key_prefix}.messages.{c.name}.sequence",
                    "the vehicle state spans several messages, so each needs a sequence signal "
                    "that pairs frames of one instant",
                )
    owner: dict[str, str] = {}
    for group, cs in built.items():
        for c in cs:
            if c.name in owner and owner[c.name] != group:
                raise ProtocolError(
                    f"{key_prefix}.signals.{group}",
                    f"message {c.name} is used by the {owner[c.name]} and the {group} signals; "
                    "each signal group needs its own message",
                )
            owner[c.name] = group
    return Protocol(
        dbc_path=dbc_path,
        steering=built["steering"][0],
        vehicle=tuple(veh),
        command=built["command"][0],
        status=built["status"][0] if built["status"] else None,
        control=built["control"][0] if built["control"] else None,
        unit_state_ready=frozenset(int(v) for v in unit_state_ready),
        unit_state_fault=frozenset(int(v) for v in unit_state_fault),
        turn_signal_active=frozenset(int(v) for v in turn_signal_active),
        max_counter_step=int(max_counter_step),
    )


def load_dbc(path: str):
    import cantools

    return cantools.database.load_file(path, strict=True)


def describe(protocol: Protocol) -> list[tuple[str, ...]]:
    """Rows (group, message, id, logical, signal, bits, SI factor, integrity) for ``hgs dbc``."""
    rows = []
    for m in (protocol.steering, *protocol.vehicle, protocol.command, protocol.status, protocol.control):
        if m is None:
            continue
        integ = ",".join(
            r for r, f in (("counter", m.counter), ("crc", m.crc), ("sequence", m.sequence)) if f
        ) or "-"
        for lname, f in zip(m.logical, m.fields):
            rows.append(
                (
                    m.group,
                    m.name,
                    f"0x{m.frame_id:X}",
                    lname,
                    f.name,
                    f"{f.length_bits}{'s' if f.sign_bit else 'u'}{'/BE' if f.big_endian else ''}",
                    f"{f.factor:.6g}",
                    integ,
                )
            )
    return rows


# ---------------------------------------------------------------------------
# The codecs of the shipped configs, for the compiled build

SHIPPED_CONFIGS = ("default.yaml", "hil-vcan.yaml")  # in config/


def shipped_codecs_module() -> str:
    """The text of ``hgs_runtime/_codecs.py`` for the configs in :data:`SHIPPED_CONFIGS`
    (``tools/gen_codecs.py`` writes it; a test checks that it is current)."""
    from .config import config_dir, load_config
    from .runtime import load_protocol

    sources: dict[str, tuple[str, str]] = {}  # key -> (message name, source)
    for name in SHIPPED_CONFIGS:
        proto = load_protocol(load_config(str(config_dir() / name)))
        for codec in proto.by_id().values():
            sources.setdefault(codec_key(codec.source), (codec.name, codec.source))
    out = ['"""The codecs of the shipped configs, compiled by the compiled build: do not edit.',
           "",
           f"Written by tools/gen_codecs.py from {', '.join('config/' + n for n in SHIPPED_CONFIGS)}:",
           "the source of each message's check and encode (hgs_runtime.protocol.codec_source), one",
           "pair of functions per source, named by its hash. hgs_runtime.protocol takes a codec from",
           "CODECS when the compiled build is in use and holds that exact source; any other layout",
           'runs its source through exec."""',
           "",
           "from typing import Any, Final, Sequence",
           "",
           "from mypy_extensions import i64",
           "",
           "from .protocol import _J1850_TABLE, RejectReason",
           "",
           "R_NONE: Final = RejectReason.NONE",
           "R_DLC: Final = RejectReason.DLC",
           "R_CRC: Final = RejectReason.CRC",
           "R_RANGE: Final = RejectReason.RANGE",
           "T: Final = _J1850_TABLE",
           ""]
    for key, (mname, src) in sorted(sources.items(), key=lambda kv: (kv[1][0], kv[0])):
        out += ["", f"# {mname}",
                src.replace("def check(", f"def check_{key}(").replace("def encode(", f"def encode_{key}(")]
    out += ["", "CODECS: Final = {"]
    for key, (mname, _) in sorted(sources.items(), key=lambda kv: (kv[1][0], kv[0])):
        out.append(f'    "{key}": (check_{key}, encode_{key}),  # {mname}')
    out.append("}")
    return "\n".join(out) + "\n"
