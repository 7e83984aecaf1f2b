"""The straight-line check and encode functions of one message, generated as Python source.

:func:`codec_source` writes them for a message's layout, :func:`codec_key` names that
source, and :func:`generate_codec` turns it into functions: those of
``hgs_runtime/_codecs.py`` when that module holds this exact source (the codecs of the
shipped configs, written by ``tools/gen_codecs.py``), else the source run through ``exec``
(:func:`exec_codec`).

Whether ``_codecs`` is its compiled extension module or its ``.py`` file is decided when
the package is imported (``hgs_runtime/_accel.py`` puts a finder first that loads the
``.py`` files unless the compiled build is in use), so the lookup here needs no variant flag.
"""

from __future__ import annotations

import hashlib
from typing import Any, Callable, NamedTuple

from .fields import Field, any_big_endian
from .integrity import J1850_TABLE, RejectReason, crc8_j1850

Check = Callable[[bytes, int], tuple[RejectReason, tuple[float, ...], int, int]]
Encode = Callable[..., bytes]


class _Frame(NamedTuple):
    """What every line of a message's codec shares."""

    length: int  # bytes
    signed: str  # the from_bytes/to_bytes argument of an 8-byte payload, read as an i64
    needs_be: bool  # some field is big-endian: the payload is read in both views
    crc_init: int  # the CRC register after the identifier bytes
    clear_mask: int  # little-endian integer mask with the CRC bits cleared


def _raw_expr(f: Field) -> str:
    src = "be" if f.big_endian else "le"
    if f.shift == 0:
        return f"({src} & {f.mask})"
    return f"(({src} >> {f.shift}) & {f.mask})"


def _placed(value: str, f: Field, length: int) -> str:
    """``value & mask`` shifted into place, sign-extended when it reaches bit 63."""
    bits = f.mask.bit_length()
    if length == 8 and f.shift + bits == 64:
        sbit = 1 << (bits - 1)
        return f"((({value} & {f.mask}) ^ {sbit}) - {sbit}) << {f.shift}"
    return f"({value} & {f.mask}) << {f.shift}"


def _view(f: Field) -> str:
    """The payload integer a field is written into."""
    return "be" if f.big_endian else "le"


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


# ---------------------------------------------------------------------------
# check(data, dlc) -> (reason, values, counter, sequence)


def _check_head(fr: _Frame, crc: Field | None) -> list[str]:
    """The signature, the DLC check, the payload as integers and the CRC check."""
    L, sg = fr.length, fr.signed
    lines = ["def check(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:",
             f"    if dlc != {L} or len(data) < {L}:",
             "        return R_DLC, (), -1, -1",
             f"    le: i64 = int.from_bytes(data[:{L}] if len(data) > {L} else data, 'little'{sg})"]
    if fr.needs_be:
        lines.append(f"    be: i64 = int.from_bytes(data[:{L}], 'big'{sg})")
    if crc is not None:
        lines += _crc_lines(fr.crc_init, fr.clear_mask, L)
        lines += [f"    if {_raw_expr(crc)} != (c ^ 255):",
                  "        return R_CRC, (), -1, -1"]
    return lines


def _decode_lines(i: int, f: Field) -> tuple[list[str], str]:
    """The lines decoding field ``i`` (raw, sign, SI scale, DBC range check), and the name
    of its value: ``r<i>`` for a raw value that is not scaled (it stays an ``int``), else
    ``v<i>``."""
    r = f"r{i}"
    lines = [f"    {r}: int = {_raw_expr(f)}"]
    if f.sign_bit:
        lines.append(f"    if {r} & {f.sign_bit}: {r} -= {f.mask + 1}")
    expr = r if f.factor == 1.0 else f"{r} * {f.factor!r}"
    if f.offset != 0.0:
        expr += f" + {f.offset!r}"
    name = r
    if expr != r:
        name = f"v{i}"
        lines.append(f"    v{i}: float = {expr}")
    lo_raw, hi_raw = f.raw_range()
    ends = sorted((lo_raw * f.factor + f.offset, hi_raw * f.factor + f.offset))
    if not (f.minimum <= ends[0] and ends[1] <= f.maximum):  # the DBC range is narrower than the field's
        lines.append(f"    if not ({f.minimum!r} <= {name} <= {f.maximum!r}):")
        lines.append("        return R_RANGE, (), -1, -1")
    return lines, name


def _check_lines(fr: _Frame, fields: tuple[Field, ...], counter: Field | None, crc: Field | None,
                 sequence: Field | None) -> list[str]:
    lines = _check_head(fr, crc)
    names = []
    for i, f in enumerate(fields):
        decoded, name = _decode_lines(i, f)
        lines += decoded
        names.append(name)
    cnt = _raw_expr(counter) if counter is not None else "-1"
    seq = _raw_expr(sequence) if sequence is not None else "-1"
    tup = "(" + ", ".join(names) + ("," if len(names) == 1 else "") + ")"
    lines.append(f"    return R_NONE, {tup}, {cnt}, {seq}")
    return lines


# ---------------------------------------------------------------------------
# encode(values, counter=0, sequence=0) -> bytes


def _encode_head(n_fields: int) -> list[str]:
    """The signature, the typed locals and the values unpacked into ``o0``, ``o1`` ..."""
    lines = ["def encode(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:",
             "    le: i64 = 0", "    be: i64 = 0", "    r: i64", "    rb: int", "    x: float", "    d: float"]
    objs = [f"o{i}" for i in range(n_fields)]
    if objs:
        lines.append("    " + ", ".join(objs) + ("," if len(objs) == 1 else "") + " = values")
    return lines


def _encode_value_lines(i: int, f: Field) -> list[str]:
    """Value ``o<i>`` as a float ``v<i>``, then scaled to raw and clamped to the field into ``x``.

    Each value is taken as a float first, compiled or not (an int, bool, numpy scalar ...);
    NaN, inf or beyond ±1e300 (a huge int too): 0, never a crash in the loop (written
    ``o > lo and o < hi``, so that the comparisons are the value's own: a numpy scalar
    answers with a numpy bool). Clamped to the raw range before rounding: the same integer
    as rounding first, and it always fits the i64. A float (numpy's float64 is one) is
    taken as it is, then the same bounds apply; an int (an IntEnum too) within ±2**62
    converts exactly as float() does, in native code when compiled (the general
    comparisons with a float are generic calls there)."""
    v = f"v{i}"
    lo_raw, hi_raw = f.raw_range()
    # (v - 0.0) and v / 1.0 are v exactly, so those terms are left out
    scaled = v if f.offset == 0.0 else f"({v} - {f.offset!r})"
    if f.factor != 1.0:
        scaled = f"{scaled} / {f.factor!r}"
    return [f"    {v}: float",
            f"    if isinstance(o{i}, float): {v} = o{i}",
            f"    elif isinstance(o{i}, int) and {-(1 << 62)} <= o{i} <= {(1 << 62) - 1}: {v} = float(o{i})",
            f"    else: {v} = float(o{i}) if o{i} > -1e300 and o{i} < 1e300 else 0.0",
            f"    if not ({v} > -1e300 and {v} < 1e300): {v} = 0.0",
            f"    x = {scaled}",
            f"    x = {lo_raw}.0 if x < {lo_raw}.0 else {hi_raw}.0 if x > {hi_raw}.0 else x"]


def _encode_round_lines(f: Field, length: int) -> list[str]:
    """``x`` rounded half to even, as round() does, and placed into its payload integer."""
    if f.mask.bit_length() <= 52:
        # in native arithmetic: x - int(x) is exact below 2**52
        return ["    r = int(x)",
                "    d = x - float(r)",
                "    if d > 0.5 or (d == 0.5 and r & 1): r += 1",
                "    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1",
                f"    {_view(f)} |= {_placed('r', f, length)}"]
    # a raw range beyond the i64 (a 64-bit signal): Python's int, masked into place
    lo_raw, hi_raw = f.raw_range()
    return ["    rb = round(x)",
            f"    rb = {lo_raw} if rb < {lo_raw} else {hi_raw} if rb > {hi_raw} else rb",
            f"    {_view(f)} |= {_placed('rb', f, length)}"]


def _encode_tail(fr: _Frame, counter: Field | None, crc: Field | None, sequence: Field | None) -> list[str]:
    """Counter and sequence placed, the big-endian view merged, the CRC computed and placed, the bytes."""
    L, sg = fr.length, fr.signed
    lines = []
    for f, arg in ((counter, "counter"), (sequence, "sequence")):
        if f is not None:
            lines.append(f"    {_view(f)} |= {_placed(arg, f, L)}")
    if fr.needs_be:
        lines.append(f"    le |= int.from_bytes(int(be).to_bytes({L}, 'big'{sg}), 'little'{sg})")
    if crc is not None:
        lines += _crc_lines(fr.crc_init, fr.clear_mask, L)
        lines += ["    c ^= 255"]
        if crc.big_endian:
            lines.append(f"    le |= int.from_bytes(((c & 255) << {crc.shift}).to_bytes({L}, 'big'), 'little'{sg})")
        else:
            lines.append(f"    le |= {_placed('c', crc, L)}")
    lines.append(f"    return int(le).to_bytes({L}, 'little'{sg})")
    return lines


def _encode_lines(fr: _Frame, fields: tuple[Field, ...], counter: Field | None, crc: Field | None,
                  sequence: Field | None) -> list[str]:
    lines = _encode_head(len(fields))
    for i, f in enumerate(fields):
        lines += _encode_value_lines(i, f)
        lines += _encode_round_lines(f, fr.length)
    return lines + _encode_tail(fr, counter, crc, sequence)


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
    which gives the same bits in both builds, as Python's integers are two's complement too.

    ``name`` (the message's) is not part of the source: equal layouts give equal sources."""
    fr = _Frame(length=length,
                signed=", signed=True" if length == 8 else "",
                needs_be=any_big_endian(*fields, counter, crc, sequence),
                crc_init=crc8_j1850(id_prefix) ^ 0xFF,  # the register before the final XOR
                clear_mask=clear_mask)
    check = _check_lines(fr, fields, counter, crc, sequence)
    encode = _encode_lines(fr, fields, counter, crc, sequence)
    return "\n".join(check) + "\n\n\n" + "\n".join(encode) + "\n"


# ---------------------------------------------------------------------------
# from source to functions


def codec_key(src: str) -> str:
    """The name of a generated codec in hgs_runtime/_codecs.py: a hash of its source."""
    return hashlib.sha256(src.encode()).hexdigest()[:16]


def exec_codec(name: str, src: str) -> tuple[Check, Encode]:
    """(check, encode) of a generated source, run as Python.

    Its namespace holds the names the source uses besides builtins; ``tools/gen_codecs.py``
    writes the same names at the head of ``hgs_runtime/_codecs.py``."""
    ns: dict[str, Any] = {"R_NONE": RejectReason.NONE, "R_DLC": RejectReason.DLC, "R_CRC": RejectReason.CRC,
                          "R_RANGE": RejectReason.RANGE, "T": J1850_TABLE}
    exec(compile(src, f"<codec {name}>", "exec"), ns)
    ns["check"].__doc__ = f"Check and decode a {name} payload."
    ns["encode"].__doc__ = f"Encode a {name} payload."
    return ns["check"], ns["encode"]


def shipped_codec(key: str) -> tuple[Check, Encode] | None:
    """(check, encode) of ``hgs_runtime/_codecs.py`` for the source named ``key``, or None.

    Compiled with the compiled build, the same source as Python otherwise (see the module
    docstring). The module is imported here, when a protocol is first built, not with the
    package: it imports :mod:`.integrity` itself."""
    try:
        from .. import _codecs
    except ImportError:  # not generated, or stale against this package
        return None
    return _codecs.CODECS.get(key)


def generate_codec(name: str, length: int, fields: tuple[Field, ...], counter: Field | None,
                   crc: Field | None, sequence: Field | None, clear_mask: int,
                   id_prefix: bytes) -> tuple[Check, Encode, str]:
    """The check and encode functions of one message, and their source: those of
    ``hgs_runtime/_codecs.py`` when it holds this exact source, else the source run through ``exec``."""
    src = codec_source(name, length, fields, counter, crc, sequence, clear_mask, id_prefix)
    shipped = shipped_codec(codec_key(src))
    if shipped is not None:
        return shipped[0], shipped[1], src
    check, encode = exec_codec(name, src)
    return check, encode, src
