"""Integrity schemes (hgs_runtime.protocol.schemes): the rules the mutation run showed untested.

Each test states the rule it holds; the values are published check values, hand-worked sums
and frames, or the exact texts a profile author reads.
"""

from __future__ import annotations

import pytest

from hgs_runtime.protocol import ProtocolError
from hgs_runtime.protocol.schemes import IntegrityScheme, parse_scheme

K = "units.u.messages.M.checksum"
CHECK = b"123456789"


def spec(**params) -> IntegrityScheme:
    return parse_scheme(params, K)


def refused(spec_value) -> tuple[str, str]:
    with pytest.raises(ProtocolError) as e:
        parse_scheme(spec_value, K)
    return e.value.key, str(e.value)


# ---------------------------------------------------------------------------
# the scheme record itself


def test_an_unknown_kind_is_refused_when_the_scheme_is_built():
    """A scheme record of a kind the runtime cannot compute is never built (no silent zero checksum)."""
    with pytest.raises(ValueError, match=r"^unknown integrity scheme kind 'crc32'$"):
        IntegrityScheme(kind="crc32")


@pytest.mark.parametrize("kind,width,want", [
    ("crc8", 8, 0xF4),  # CRC-8/SMBUS of "123456789"
    ("crc16", 16, 0x31C3),  # CRC-16/XMODEM
    ("sum8", 8, 0xDD),  # 0x31 + ... + 0x39 = 477 = 0x1DD
    ("nibble4", 4, 8),  # over "123456789" and 0x80: 3 + d per digit d, 8 + 0: 80; (8 - 80) mod 16 = 8
    ("none", 0, 0),
])
def test_a_scheme_built_by_name_computes_for_every_kind(kind, width, want):
    """IntegrityScheme(kind=...) built directly (not through a spec) is a working scheme of every
    kind: the CRCs give the catalogue's check values, the sums the hand-worked ones, none 0."""
    s = IntegrityScheme(kind=kind, poly=0x1021 if kind == "crc16" else 0x07)
    assert (s.name, s.width_bits) == (kind, width)
    assert s.compute(0x123, False, CHECK + (b"\x80" if kind == "nibble4" else b""), 0) == want


def test_a_data_id_table_needs_a_counter_signal():
    """A data ID per counter value is refused on a message without a counter (the table could not
    be indexed), with the sub-key data_ids named."""
    table = spec(scheme="crc8", poly=0x2F, data_ids=list(range(16)))
    for bits in (0, -1):
        with pytest.raises(ProtocolError) as e:
            table.check_counter(bits, K)
        assert (e.value.key, str(e.value)) == (
            K + ".data_ids", "a data ID per counter value only with a counter signal, got a message without a counter")
    table.check_counter(4, K)
    spec(scheme="crc8", poly=0x2F, data_ids=[0x10, 0x20]).check_counter(1, K)  # a 1-bit counter: two IDs
    spec(scheme="crc8", poly=0x2F, data_id=0x10).check_counter(0, K)  # one constant data ID: no counter needed


def test_a_checksum_signal_must_be_as_wide_as_the_schemes_value():
    """check_signal: 8 bits for crc8/sum8/j1850, 16 for crc16, 4 for nibble4; a scheme none
    (no checksum) takes a signal of any width, as it never writes one."""
    j1850 = parse_scheme("j1850", K)
    j1850.check_signal(8, K)
    with pytest.raises(ProtocolError) as e:
        j1850.check_signal(4, K)
    assert (e.value.key, str(e.value)) == (K, "an 8-bit checksum signal for scheme j1850, got a 4-bit signal")
    with pytest.raises(ProtocolError, match=r"^an 8-bit checksum signal for scheme sum8, got a 16-bit signal$"):
        spec(scheme="sum8").check_signal(16, K)
    none = parse_scheme("none", K)
    for bits in (0, 4, 8, 16):
        none.check_signal(bits, K)


@pytest.mark.parametrize("bits,said", [(1, "a 1-bit"), (5, "a 5-bit"), (8, "an 8-bit"), (11, "an 11-bit"),
                                       (12, "a 12-bit"), (16, "a 16-bit"), (18, "an 18-bit"), (19, "a 19-bit"),
                                       (80, "an 80-bit")])
def test_the_article_before_a_width_is_the_spoken_one(bits, said):
    """'an' before a number said with a vowel first (8, 11, 18, 80...), 'a' before the others."""
    with pytest.raises(ProtocolError) as e:
        spec(scheme="nibble4").check_signal(bits, K)
    assert str(e.value) == f"a 4-bit checksum signal for scheme nibble4, got {said} signal"


def test_a_found_zero_is_shown_in_hexadecimal_too():
    """A whole number found in a spec is shown with its hexadecimal form, zero included; a negative
    one is shown as it is."""
    assert refused({"scheme": "crc8", "poly": 0}) == (K + ".poly", "an integer in [0x1, 0xFF], got 0 (0x0)")
    assert refused({"scheme": "crc8", "poly": 1, "init": -1}) == (K + ".init", "an integer in [0x0, 0xFF], got -1")
    assert refused({"scheme": "crc8", "poly": 1, "data_ids": [0, -1]}) == \
        (K + ".data_ids[1]", "an integer in [0x0, 0xFF], got -1")


# ---------------------------------------------------------------------------
# describe and params, every branch


def test_describe_nibble4_every_form():
    """hgs check-config's line for a nibble sum: one base when both are alike, the 29-bit base
    named when it differs, the id's nibbles only when they are included."""
    assert spec(scheme="nibble4").describe() == \
        "nibble4: (8 - sum of the id's nibbles and all payload bytes's nibbles) mod 16"
    assert spec(scheme="nibble4", base=5, include_id=False, bytes=[0, 3]).describe() == \
        "nibble4: (5 - sum of payload bytes [0, 3]'s nibbles) mod 16"
    assert spec(scheme="nibble4", base=3, base_extended=11).describe() == \
        "nibble4: (3 (29-bit ids: 11) - sum of the id's nibbles and all payload bytes's nibbles) mod 16"


def test_describe_none_says_why_there_is_no_checksum():
    assert parse_scheme("none", K).describe() == "none (no checksum: staleness is the only integrity check)"


def test_describe_sum8_every_form():
    assert spec(scheme="sum8").describe() == "sum8: low byte of the sum of all payload bytes"
    assert spec(scheme="sum8", include_id=True).describe() == \
        "sum8: low byte of the sum of the id bytes, all payload bytes"
    assert spec(scheme="sum8", include_length=True, bytes=[1, -2], skip_bytes=[3, 4]).describe() == \
        "sum8: low byte of the sum of the length, payload bytes [1, -2] but 3, 4"


def test_describe_crc_every_form():
    """The CRC's parameters in hexadecimal of its width, the id's place, the data ID or table."""
    assert spec(scheme="crc16", poly=0x1021, init=0xFFFF, reflect=True, include_id="after").describe() == \
        "crc16 poly=0x1021 init=0xFFFF xor_out=0x0000 reflect=yes over all payload bytes, the id after them"
    assert spec(scheme="crc8", poly=0x07, xor_out=0x55, include_id="before", skip_bytes=[6]).describe() == \
        "crc8 poly=0x07 init=0x00 xor_out=0x55 reflect=no over all payload bytes but 6, the id before them"
    table = spec(scheme="crc8", poly=0x2F, data_ids=[0x01, 0xAB, 0x0C, 0xFF], data_id_at="start")
    assert table.describe() == ("crc8 poly=0x2F init=0x00 xor_out=0x00 reflect=no over all payload bytes, "
                                "data IDs per counter [01 AB 0C FF] at the start")
    assert spec(scheme="crc8", poly=0x2F, data_id=0x05, data_id_at="start").describe().endswith(
        ", data ID 0x05 at the start")
    assert parse_scheme("j1850", K).describe() == \
        "j1850 (crc8 poly=0x1D init=0xFF xor_out=0xFF reflect=no over all payload bytes, the id before them)"


def test_params_every_form():
    """The scheme as plain data with the spec's key names; read back, it is the same scheme."""
    table = spec(scheme="crc16", poly=0x8005, reflect=True, data_ids=[1, 2], data_id_at="start", skip_bytes=[-1])
    assert table.params() == {"scheme": "crc16", "kind": "crc16", "width_bits": 16, "bytes": [0, -1],
                              "skip_bytes": [-1], "poly": 0x8005, "init": 0, "xor_out": 0, "reflect": True,
                              "include_id": "none", "data_ids": [1, 2], "data_id_at": "start"}
    assert spec(scheme="crc8", poly=7).params() == {"scheme": "crc8", "kind": "crc8", "width_bits": 8,
                                                    "bytes": [0, -1], "poly": 7, "init": 0, "xor_out": 0,
                                                    "reflect": False, "include_id": "none"}
    assert spec(scheme="sum8", include_id=True, bytes=[2, 5]).params() == \
        {"scheme": "sum8", "kind": "sum8", "width_bits": 8, "bytes": [2, 5], "include_id": True,
         "include_length": False}
    assert spec(scheme="nibble4", include_id=False, base=2).params() == \
        {"scheme": "nibble4", "kind": "nibble4", "width_bits": 4, "bytes": [0, -1], "include_id": False,
         "base": 2, "base_extended": 2}
    assert spec(scheme="sum8", include_length=True).params() == \
        {"scheme": "sum8", "kind": "sum8", "width_bits": 8, "bytes": [0, -1], "include_id": False,
         "include_length": True}
    assert parse_scheme("j1850", K).params()["scheme"] == "j1850"
    for s in (table, spec(scheme="sum8", include_id=True, include_length=True), spec(scheme="nibble4", base=2)):
        again = {k: v for k, v in s.params().items() if k not in ("kind", "width_bits")}
        assert parse_scheme(again, K) == s


# ---------------------------------------------------------------------------
# parsing: every integer parameter at the ends of its range, every key named in its error

RANGES = [  # (scheme's other keys, the key, lowest, highest)
    ({"scheme": "crc8"}, "poly", 1, 0xFF),
    ({"scheme": "crc16"}, "poly", 1, 0xFFFF),
    ({"scheme": "crc8", "poly": 7}, "init", 0, 0xFF),
    ({"scheme": "crc16", "poly": 7}, "init", 0, 0xFFFF),
    ({"scheme": "crc8", "poly": 7}, "xor_out", 0, 0xFF),
    ({"scheme": "crc16", "poly": 7}, "xor_out", 0, 0xFFFF),
    ({"scheme": "crc16", "poly": 7}, "data_id", 0, 0xFF),
    ({"scheme": "nibble4"}, "base", 0, 0xF),
    ({"scheme": "nibble4"}, "base_extended", 0, 0xF),
]


@pytest.mark.parametrize("others,name,lo,hi", RANGES, ids=[f"{o['scheme']}.{n}" for o, n, _, _ in RANGES])
def test_integer_parameters_at_the_ends_of_their_range(others, name, lo, hi):
    """Both ends of a parameter's range are taken as given; one past either end is refused with
    the range and the sub-key named."""
    attr = {"data_id": "data_ids"}.get(name, name)
    for value in (lo, hi):
        got = getattr(parse_scheme({**others, name: value}, K), attr)
        assert got == ((value,) if name == "data_id" else value)
    expected = f"an integer in [0x{lo:X}, 0x{hi:X}]"
    assert refused({**others, name: hi + 1}) == (f"{K}.{name}", f"{expected}, got {hi + 1} (0x{hi + 1:X})")
    below = f"{lo - 1} (0x0)" if lo == 1 else f"{lo - 1}"
    assert refused({**others, name: lo - 1}) == (f"{K}.{name}", f"{expected}, got {below}")


def test_defaults_of_the_optional_keys():
    """crc: init 0, xor_out 0, not reflected, no id, no data ID (at the end when given), all bytes;
    sum8: no id, no length; nibble4: the id included, base 8, base_extended = base."""
    c = spec(scheme="crc8", poly=0x07)
    assert (c.init, c.xor_out, c.reflect, c.include_id, c.data_ids, c.data_id_at, c.first, c.last, c.skip) == \
        (0, 0, False, "none", (), "end", 0, -1, ())
    assert spec(scheme="crc8", poly=0x07, data_id=3).data_id_at == "end"
    s = spec(scheme="sum8")
    assert (s.include_id, s.include_length) == ("none", False)
    n = spec(scheme="nibble4")
    assert (n.include_id, n.base, n.base_extended) == ("before", 8, 8)
    assert spec(scheme="nibble4", base=2).base_extended == 2


def test_included_ids_are_recorded_as_documented():
    """The record's include_id: a sum or nibble sum that includes the id says "before", one that
    does not says "none" (the same record as built by name)."""
    assert spec(scheme="sum8", include_id=True) == IntegrityScheme(kind="sum8", include_id="before")
    assert spec(scheme="sum8", include_id=False) == IntegrityScheme(kind="sum8")
    assert spec(scheme="nibble4", include_id=True) == IntegrityScheme(kind="nibble4", include_id="before")
    assert spec(scheme="nibble4", include_id=False) == IntegrityScheme(kind="nibble4", include_id="none")
    assert spec(scheme="sum8", include_length=True) == IntegrityScheme(kind="sum8", include_length=True)


BOOLEANS = [({"scheme": "crc8", "poly": 7}, "reflect"), ({"scheme": "sum8"}, "include_id"),
            ({"scheme": "sum8"}, "include_length"), ({"scheme": "nibble4"}, "include_id")]


@pytest.mark.parametrize("others,name", BOOLEANS, ids=[f"{o['scheme']}.{n}" for o, n in BOOLEANS])
def test_a_switch_must_be_true_or_false(others, name):
    """A switch key takes a YAML boolean only; anything else is refused with the sub-key named."""
    for bad, shown in ((1, "1"), ("true", "'true'"), (None, "null")):
        assert refused({**others, name: bad}) == (f"{K}.{name}", f"true or false, got {shown}")


# ---------------------------------------------------------------------------
# the CRC register


def test_the_crc_table_of_the_j1850_polynomial_is_the_codecs_table():
    """crc_table gives the 256 register updates; for poly 0x1D it is the table the generated
    codecs use (hgs_runtime.protocol.integrity, computed there on its own)."""
    from hgs_runtime.protocol.integrity import J1850_TABLE
    from hgs_runtime.protocol.schemes import crc_table

    assert crc_table(8, 0x1D, False) == tuple(J1850_TABLE)
    reflected = crc_table(16, 0x8005, True)  # CRC-16/ARC's table: 0xC0C1 for byte 1, 0x4040 for 0x80
    assert len(reflected) == 256 and reflected[:2] == (0x0000, 0xC0C1) and reflected[0x80] == 0xA001


def test_the_id_before_the_payload_is_four_bytes_for_a_29_bit_id():
    """include_id before: 2 bytes little-endian for an 11-bit id, 4 for a 29-bit id, then the bytes
    (the J1850 rule written as a crc8 spec gives the reference CRC)."""
    from hgs_runtime.protocol import crc8_j1850

    same = spec(scheme="crc8", poly=0x1D, init=0xFF, xor_out=0xFF, include_id="before")
    payload = bytes(range(8))
    assert same.compute(0x18DAF110, True, payload, 0) == crc8_j1850(b"\x10\xf1\xda\x18" + payload)
    assert same.compute(0x110, False, payload, 0) == crc8_j1850(b"\x10\x01" + payload)
    assert same.compute(0x110, True, payload, 0) == crc8_j1850(b"\x10\x01\x00\x00" + payload)


# ---------------------------------------------------------------------------
# the covered bytes


def test_byte_indices_range_from_minus_64_to_63():
    """bytes and skip_bytes take indices in [-64, 63] (a CAN FD frame of 64 bytes, from either
    end); one past either end is refused."""
    s = spec(scheme="sum8", bytes=[-64, 63], skip_bytes=[-64, 63])
    assert (s.first, s.last, s.skip) == (-64, 63, (-64, 63))
    payload = bytes(range(1, 65))  # 1..64: the first and the last byte are left out
    assert s.compute(0, False, payload, 0) == (sum(payload) - 1 - 64) & 0xFF
    for bad in ([-65, 3], [0, 64]):
        assert refused({"scheme": "sum8", "bytes": bad}) == (
            K + ".bytes", f"[first, last]: two byte indices in [-64, 63] (negative: from the end), got {bad}")
    for bad in ([-65], [64]):
        assert refused({"scheme": "sum8", "skip_bytes": bad}) == (
            K + ".skip_bytes", f"a list of byte indices in [-64, 63] (negative: from the end), got {bad}")


def test_first_after_last_is_refused_when_both_count_from_the_same_end():
    """[first, last] with both from the start (or both from the end) needs first <= last; a range
    mixing the ends is judged per payload (it may be empty for a short one)."""
    for bad in ([1, 0], [3, 2], [-1, -2]):
        assert refused({"scheme": "sum8", "bytes": bad}) == (K + ".bytes",
                                                            f"[first, last] with first <= last, got {bad}")
    for good in ([0, 0], [2, 2], [-1, -1], [-3, 0], [5, -8]):
        assert (spec(scheme="sum8", bytes=good).first, spec(scheme="sum8", bytes=good).last) == tuple(good)
    assert spec(scheme="sum8", bytes=[5, -8]).compute(0, False, bytes(range(1, 9)), 0) == 0  # nothing covered


def test_a_skipped_index_past_the_payload_leaves_nothing_out():
    """A skip index beyond a shorter payload's end (either way) skips nothing of it; within it, an
    index counts from its start (or, negative, from its end)."""
    s = spec(scheme="sum8", skip_bytes=[4, -5])
    assert s.compute(0, False, b"\x01\x02\x04\x08", 0) == 15
    assert s.compute(0, False, b"\x01\x02\x04\x08\x10", 0) == 0x1F - 0x10 - 0x01  # 5 bytes: both ends out
    assert s.compute(0, False, b"\x01\x02\x04\x08\x10\x20", 0) == 0x3F - 0x10 - 0x02


def test_a_data_id_table_takes_byte_values_only():
    """Each entry of data_ids must be an integer byte value: a boolean, a string or a float is
    refused with its index named (never a crash)."""
    for bad, shown in ((True, "True"), ("0x10", "'0x10'"), (1.0, "1.0"), (None, "null")):
        assert refused({"scheme": "crc8", "poly": 7, "data_ids": [1, bad]}) == (
            K + ".data_ids[1]", f"an integer in [0x0, 0xFF], got {shown}")
    assert spec(scheme="crc8", poly=7, data_ids=[0, 0xFF]).data_ids == (0, 0xFF)


def test_sums_cover_only_their_byte_range():
    """sum8 and nibble4 over bytes [first, last] leave the bytes before first out."""
    payload = b"\x11\x22\x34\x05"
    assert spec(scheme="nibble4", include_id=False, bytes=[2, -1]).compute(0x7FF, False, payload, 0) == \
        (8 - (3 + 4 + 0 + 5)) % 16
    assert spec(scheme="nibble4", bytes=[1, 2]).compute(0x123, False, payload, 0) == (8 - (2 + 2 + 3 + 4 + 6)) % 16
    assert spec(scheme="sum8", bytes=[2, -1]).compute(0, False, payload, 0) == 0x34 + 0x05
