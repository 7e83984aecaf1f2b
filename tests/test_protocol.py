"""CAN protocol: CRC, compiled codecs against cantools, integrity rules, mapping errors."""

from __future__ import annotations

import ast
import copy
import functools
import importlib.util
import math
import subprocess
import sys
import struct
import textwrap
from pathlib import Path

import cantools
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hgs_runtime import protocol as pr
from hgs_runtime.protocol import ProtocolError, RejectReason, build_protocol
from hgs_runtime.core.feeds import counter_step_ok

REPO = Path(__file__).resolve().parents[1]
DBC_PATH = REPO / "dbc" / "hgs_eps.dbc"
DEFAULT_YAML = REPO / "config" / "default.yaml"
GEN_CODECS = REPO / "tools" / "gen_codecs.py"

DEG = math.pi / 180.0
# Unit factors written out here, independent of hgs_runtime.core.conventions.
UNIT_SI = {None: 1.0, "": 1.0, "Nm": 1.0, "N.m": 1.0, "deg": DEG, "deg/s": DEG, "m": 1.0,
           "mm": 1e-3, "rad": 1.0, "rad/s": 1.0, "m/s": 1.0, "km/h": 1 / 3.6}

HSET = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------
# independent helpers


def crc8_bitwise(data: bytes) -> int:
    """CRC-8 SAE J1850 bit by bit: poly x^8+x^4+x^3+x^2+1 (0x1D), init 0xFF, xorout 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            if crc & 0x80:
                crc = ((crc << 1) ^ 0x1D) & 0xFF
            else:
                crc = (crc << 1) & 0xFF
    return crc ^ 0xFF


def id_prefix(msg) -> bytes:
    return struct.pack("<I" if msg.is_extended_frame else "<H", msg.frame_id)


def raw_bounds(sig) -> tuple[int, int]:
    """Raw integer range of a signal, restricted to its DBC [min|max]."""
    n = sig.length
    lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.is_signed else (0, (1 << n) - 1)
    if sig.minimum is not None and sig.maximum is not None and not (sig.minimum == 0 and sig.maximum == 0):
        lo = max(lo, math.ceil((sig.minimum - sig.offset) / sig.scale - 1e-9))
        hi = min(hi, math.floor((sig.maximum - sig.offset) / sig.scale + 1e-9))
    return lo, hi


def si(sig, raw: int) -> float:
    return (raw * sig.scale + sig.offset) * UNIT_SI[sig.unit]


def cantools_payload(msg, raws: dict, crc_signal: str | None) -> bytes:
    """Encode raw values with cantools; fill the CRC over id + payload with the CRC field cleared."""
    full = {s.name: 0 for s in msg.signals}
    full.update(raws)
    if crc_signal is not None:
        full[crc_signal] = 0
        cleared = msg.encode(full, scaling=False, strict=False)
        full[crc_signal] = crc8_bitwise(id_prefix(msg) + cleared)
    return msg.encode(full, scaling=False, strict=False)


def with_fixed_crc(msg, data: bytes, crc_signal: str) -> bytes:
    raws = msg.decode(data, decode_choices=False, scaling=False)
    return cantools_payload(msg, raws, crc_signal)


def write_dbc(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(textwrap.dedent(text).lstrip(), encoding="utf-8")
    return p


# ---------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC_PATH), strict=True)


@pytest.fixture(scope="module")
def mapping():
    """default.yaml's protocol section with the reference profile's steering unit mapped inline
    (the form a config without a profile has)."""
    cfg = yaml.safe_load(DEFAULT_YAML.read_text(encoding="utf-8"))
    unit = yaml.safe_load((REPO / "config" / "units" / "reference.yaml").read_text(encoding="utf-8"))
    protocol = dict(cfg["protocol"])
    protocol["signals"] = {**protocol["signals"], **unit["signals"]}
    protocol["messages"] = {**unit["messages"], **protocol["messages"]}
    return protocol


@pytest.fixture(scope="module")
def proto(db, mapping):
    return build_protocol(db, str(DBC_PATH), mapping["signals"], mapping["messages"])


def all_codecs(p):
    return [c for c in (p.steering, *p.vehicle, p.command, p.status, p.control) if c is not None]


# ---------------------------------------------------------------------------
# CRC-8 SAE J1850


def test_crc_check_value():
    assert pr.crc8_j1850(b"123456789") == 0x4B
    assert crc8_bitwise(b"123456789") == 0x4B  # the reference implementation is right too


def test_crc_accepts_bytearray_and_int_iterables():
    assert pr.crc8_j1850(bytearray(b"123456789")) == 0x4B
    assert pr.crc8_j1850(list(b"123456789")) == 0x4B


_exec_codec = functools.lru_cache(maxsize=None)(pr.exec_codec)


@settings(max_examples=300)
@given(st.binary(min_size=0, max_size=40))
def test_crc_agrees_with_bitwise(data):
    assert pr.crc8_j1850(data) == crc8_bitwise(data)


@settings(max_examples=200)
@given(st.binary(min_size=0, max_size=40))
def test_crc_agrees_with_crccheck(data):
    crc_mod = pytest.importorskip("crccheck.crc")
    assert pr.crc8_j1850(data) == crc_mod.Crc8SaeJ1850.calc(data)


def test_id_bytes():
    assert pr.id_bytes(0x110, False) == b"\x10\x01"
    assert pr.id_bytes(0x7FF, False) == b"\xff\x07"
    assert pr.id_bytes(0x18FF1234, True) == b"\x34\x12\xff\x18"


# ---------------------------------------------------------------------------
# the default protocol


def test_default_protocol_structure(proto, db):
    assert proto.steering.name == "EPS_Status"
    assert proto.steering.frame_id == 0x110
    assert proto.command.name == "HGS_TorqueCommand"
    assert proto.command.frame_id == 0x100
    assert [c.name for c in proto.vehicle] == ["SIM_VehiclePose", "SIM_VehicleMotion"]
    assert proto.status is not None and proto.status.name == "HGS_Status"
    assert proto.control is not None and proto.control.name == "HGS_Control"
    assert set(proto.by_id()) == {(0x110, False), (0x200, False), (0x201, False),
                                  (0x100, False), (0x310, False), (0x50, False)}
    assert proto.vehicle_index("x") == (0, 0)
    assert proto.vehicle_index("y") == (0, 1)
    assert proto.vehicle_index("yaw") == (1, 0)
    assert proto.vehicle_index("sideslip") == (-1, -1)
    assert proto.steering.counter_modulus() == 16
    assert proto.vehicle[0].counter_modulus() == 0
    assert proto.vehicle[0].sequence is not None and proto.vehicle[0].counter is None
    assert proto.status.crc is None and proto.status.counter is not None
    assert proto.unit_state_ready == frozenset({1, 2})
    assert proto.unit_state_fault == frozenset({3})
    assert proto.turn_signal_active == frozenset({1, 2, 3})
    assert proto.max_counter_step == 1
    for c in all_codecs(proto):
        msg = db.get_message_by_name(c.name)
        assert c.length == msg.length
        assert c.id_prefix == id_prefix(msg)
        assert not c.needs_be  # the shipped DBC is all Intel


def test_default_si_factors(proto):
    st_ = proto.steering
    fields = dict(zip(st_.logical, st_.fields))
    assert fields["driver_torque"].factor == pytest.approx(0.005)
    assert fields["wheel_angle"].factor == pytest.approx(0.1 * DEG)
    assert fields["wheel_rate"].factor == pytest.approx(2 * DEG)
    assert fields["unit_state"].factor == 1.0


@pytest.mark.parametrize("name", ["EPS_Status", "SIM_VehiclePose", "SIM_VehicleMotion",
                                  "HGS_TorqueCommand", "HGS_Status", "HGS_Control"])
def test_encode_check_round_trip_default(name, proto, db):
    codec = next(c for c in all_codecs(proto) if c.name == name)
    msg = db.get_message_by_name(name)
    crc_name = codec.crc.name if codec.crc else None

    @HSET
    @given(st.data())
    def run(data):
        raws = {}
        for f in codec.fields:
            sig = msg.get_signal_by_name(f.name)
            raws[f.name] = data.draw(st.integers(*raw_bounds(sig)), label=f.name)
        counter = data.draw(st.integers(0, 15)) if codec.counter else 0
        seq = data.draw(st.integers(0, 15)) if codec.sequence else 0
        values = [si(msg.get_signal_by_name(f.name), raws[f.name]) for f in codec.fields]
        payload = codec.encode(values, counter=counter, sequence=seq)
        assert len(payload) == msg.length
        # byte-for-byte what cantools (plus an independent CRC) produces
        expect = dict(raws)
        if codec.counter:
            expect[codec.counter.name] = counter
        if codec.sequence:
            expect[codec.sequence.name] = seq
        assert payload == cantools_payload(msg, expect, crc_name)
        reason, got, c_out, s_out = codec.check(payload, len(payload))
        assert reason == RejectReason.NONE
        assert got == pytest.approx(values, rel=1e-9, abs=1e-12)
        assert c_out == (counter if codec.counter else -1)
        assert s_out == (seq if codec.sequence else -1)

    run()


def test_encode_counter_wraps_into_field(proto, db):
    codec = proto.steering
    msg = db.get_message_by_name(codec.name)
    p = codec.encode([0.0] * len(codec.fields), counter=17)  # 17 mod 16 = 1
    assert msg.decode(p, decode_choices=False)["Counter"] == 1
    assert codec.check(p, 8)[2] == 1


def test_encode_clamps_to_raw_range(proto, db):
    codec = proto.command
    msg = db.get_message_by_name(codec.name)
    p = codec.encode([100.0, 1.0])
    assert msg.decode(p, decode_choices=False)["TorqueRequest"] == pytest.approx(32.767)
    p = codec.encode([-100.0, 1.0])
    assert msg.decode(p, decode_choices=False)["TorqueRequest"] == pytest.approx(-32.768)


@pytest.mark.parametrize("name", ["HGS_Control", "HGS_TorqueCommand", "EPS_Status", "SIM_VehiclePose",
                                  "SIM_VehicleMotion", "HGS_Status"])
def test_compiled_fields_agree_with_cantools_every_signal(name, db):
    msg = db.get_message_by_name(name)
    fields = [(s, pr.compile_field(s, msg.length, 1.0)) for s in msg.signals]

    @settings(max_examples=80, deadline=None)
    @given(st.binary(min_size=msg.length, max_size=msg.length))
    def run(data):
        le = int.from_bytes(data, "little")
        be = int.from_bytes(data, "big")
        raw = msg.decode(data, decode_choices=False, scaling=False)
        phys = msg.decode(data, decode_choices=False, scaling=True)
        for s, f in fields:
            assert f.raw(le, be) == raw[s.name], s.name
            assert f.value(le, be) == pytest.approx(phys[s.name], rel=1e-12, abs=1e-12), s.name

    run()


@pytest.mark.parametrize("name", ["EPS_Status", "SIM_VehiclePose", "SIM_VehicleMotion",
                                  "HGS_TorqueCommand", "HGS_Status", "HGS_Control"])
def test_check_agrees_with_cantools_random_payloads(name, proto, db):
    codec = next(c for c in all_codecs(proto) if c.name == name)
    msg = db.get_message_by_name(name)

    @settings(max_examples=60, deadline=None)
    @given(st.binary(min_size=msg.length, max_size=msg.length))
    def run(data):
        if codec.crc is not None:
            data = with_fixed_crc(msg, data, codec.crc.name)
        reason, values, counter, seq = codec.check(data, msg.length)
        # every raw value of the shipped DBC lies within its [min|max]
        assert reason == RejectReason.NONE
        phys = msg.decode(data, decode_choices=False, scaling=True)
        for f, v in zip(codec.fields, values):
            sig = msg.get_signal_by_name(f.name)
            assert v == pytest.approx(phys[f.name] * UNIT_SI[sig.unit], rel=1e-12, abs=1e-12)
        if codec.counter:
            assert counter == phys[codec.counter.name]
        if codec.sequence:
            assert seq == phys[codec.sequence.name]

    run()


# ---------------------------------------------------------------------------
# rejections on the default protocol


def _good_steering_frame(proto) -> bytes:
    return proto.steering.encode([1.25, 10 * DEG, 0.5, 0.3, 1], counter=5)


def test_wrong_dlc(proto):
    p = _good_steering_frame(proto)
    assert proto.steering.check(p, 8)[0] == RejectReason.NONE
    assert proto.steering.check(p, 7)[0] == RejectReason.DLC
    assert proto.steering.check(p + b"\x00", 9)[0] == RejectReason.DLC
    assert proto.steering.check(p[:7], 8)[0] == RejectReason.DLC
    assert proto.steering.check(b"", 0)[0] == RejectReason.DLC
    r = proto.steering.check(p, 7)
    assert r[1:] == ((), -1, -1)


@pytest.mark.parametrize("bit", range(64))
def test_any_single_bit_flip_fails_crc(proto, bit):
    p = bytearray(_good_steering_frame(proto))
    p[bit // 8] ^= 1 << (bit % 8)
    reason, values, counter, seq = proto.steering.check(bytes(p), 8)
    assert reason == RejectReason.CRC
    assert values == () and counter == -1


def test_crc_binds_the_identifier(proto, db):
    # HGS_Control and EPS_Status both carry their CRC in byte 7: a frame valid for one
    # identifier must not pass as the other
    p = _good_steering_frame(proto)
    assert proto.control.check(p, 8)[0] == RejectReason.CRC
    ctrl = proto.control.encode([1, 2, 0], counter=3)
    assert proto.control.check(ctrl, 8)[0] == RejectReason.NONE
    assert proto.steering.check(ctrl, 8)[0] == RejectReason.CRC


def test_status_without_crc_accepts_any_payload(proto):
    assert proto.status.check(bytes(range(8)), 8)[0] == RejectReason.NONE


# ---------------------------------------------------------------------------
# counter rules


def test_counter_first_frame_ok():
    assert counter_step_ok(-1, 7, 16, 1) == RejectReason.NONE


def test_counter_rules_step_one():
    assert counter_step_ok(3, 4, 16, 1) == RejectReason.NONE
    assert counter_step_ok(3, 3, 16, 1) == RejectReason.REPEATED
    assert counter_step_ok(3, 5, 16, 1) == RejectReason.COUNTER
    assert counter_step_ok(3, 2, 16, 1) == RejectReason.COUNTER  # backwards = 15 steps
    assert counter_step_ok(15, 0, 16, 1) == RejectReason.NONE  # wrap
    assert counter_step_ok(15, 1, 16, 1) == RejectReason.COUNTER
    assert counter_step_ok(0, 15, 16, 1) == RejectReason.COUNTER


def test_counter_rules_larger_step():
    assert counter_step_ok(14, 1, 16, 3) == RejectReason.NONE  # 14 -> 1 is 3 steps
    assert counter_step_ok(14, 2, 16, 3) == RejectReason.COUNTER
    assert counter_step_ok(14, 14, 16, 3) == RejectReason.REPEATED


def test_counter_without_modulus_is_ignored():
    assert counter_step_ok(3, 3, 0, 1) == RejectReason.NONE


@settings(max_examples=300)
@given(st.integers(1, 6), st.integers(0, 255), st.integers(0, 255), st.integers(1, 7))
def test_counter_rule_property(bits, prev, cur, max_step):
    mod = 1 << bits
    prev, cur = prev % mod, cur % mod
    r = counter_step_ok(prev, cur, mod, max_step)
    # step forward from prev to cur, counted by hand
    step, v = 0, prev
    while v != cur:
        v = (v + 1) % mod
        step += 1
    if step == 0:
        assert r == RejectReason.REPEATED
    elif step <= max_step:
        assert r == RejectReason.NONE
    else:
        assert r == RejectReason.COUNTER


# ---------------------------------------------------------------------------
# a DBC with Motorola signals, odd start bits and a 29-bit identifier

MOTO_DBC = """
VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 2566853172 EXT_Steer: 8 A
 SG_ DriverTorque : 7|12@0- (0.01,0) [-20.48|20.47] "Nm" B
 SG_ WheelAngle : 11|13@0- (0.1,0) [-409.6|409.5] "deg" B
 SG_ UnitState : 30|3@0+ (1,0) [0|7] "" B
 SG_ Counter : 27|4@0+ (1,0) [0|15] "" B
 SG_ CRC : 35|8@0+ (1,0) [0|255] "" B
 SG_ WheelRate : 43|9@0- (1,0) [-256|255] "deg/s" B
 SG_ MotorTorque : 56|7@1- (0.1,0) [-6.4|6.3] "N.m" B

BO_ 513 VEH_State: 8 A
 SG_ TurnSignal : 0|2@1+ (1,0) [0|3] "" B
 SG_ PosX : 3|13@1- (0.1,0) [-409.6|409.5] "m" B
 SG_ PosY : 23|20@0- (1,0) [-524288|524287] "mm" B
 SG_ Yaw : 35|12@0- (0.001,0) [-2.048|2.047] "rad" B
 SG_ Speed : 55|8@0+ (0.5,-10) [-10|117.5] "km/h" B
 SG_ Seq : 59|4@0+ (1,0) [0|15] "" B

BO_ 256 CMD_Torque: 4 B
 SG_ TorqueRequest : 7|15@0- (0.001,0) [-16.384|16.383] "N.m" A
 SG_ Enable : 8|1@0+ (1,0) [0|1] "" A
 SG_ Counter : 19|4@0+ (1,0) [0|15] "" A
 SG_ CRC : 31|8@0+ (1,0) [0|255] "" A
"""

MOTO_SIGNALS = {
    "steering": {
        "driver_torque": "EXT_Steer.DriverTorque",
        "wheel_angle": "EXT_Steer.WheelAngle",
        "wheel_rate": "EXT_Steer.WheelRate",
        "motor_torque": "EXT_Steer.MotorTorque",
        "unit_state": "EXT_Steer.UnitState",
    },
    "vehicle": {
        "x": "VEH_State.PosX",
        "y": "VEH_State.PosY",
        "yaw": "VEH_State.Yaw",
        "speed": "VEH_State.Speed",
        "turn_signal": "VEH_State.TurnSignal",
    },
    "command": {"torque_request": "CMD_Torque.TorqueRequest", "enable": "CMD_Torque.Enable"},
}
MOTO_MESSAGES = {
    "EXT_Steer": {"counter": "Counter", "crc": "CRC"},
    "VEH_State": {"sequence": "Seq"},
    "CMD_Torque": {"counter": "Counter", "crc": "CRC"},
}


@pytest.fixture(scope="module")
def moto(tmp_path_factory):
    path = write_dbc(tmp_path_factory.mktemp("moto"), "moto.dbc", MOTO_DBC)
    mdb = cantools.database.load_file(str(path), strict=True)
    p = build_protocol(mdb, str(path), MOTO_SIGNALS, MOTO_MESSAGES)
    return mdb, p


def test_moto_extended_identifier(moto):
    mdb, p = moto
    assert p.steering.is_extended
    assert p.steering.frame_id == 0x18FF1234
    assert p.steering.id_prefix == b"\x34\x12\xff\x18"
    assert p.steering.needs_be and p.vehicle[0].needs_be and p.command.needs_be
    assert (0x18FF1234, True) in p.by_id()
    assert p.command.length == 4


def test_moto_known_bit_positions(moto):
    mdb, _ = moto
    msg = mdb.get_message_by_name("EXT_Steer")
    f_torque = pr.compile_field(msg.get_signal_by_name("DriverTorque"), 8, 1.0)
    f_angle = pr.compile_field(msg.get_signal_by_name("WheelAngle"), 8, 1.0)
    # DriverTorque: MSB at byte 0 bit 7, 12 bits: byte 0 and the high nibble of byte 1
    data = bytes([0xAB, 0xC0, 0, 0, 0, 0, 0, 0])
    le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
    assert f_torque.raw(le, be) == 0xABC - 4096
    # WheelAngle: MSB at byte 1 bit 3: low nibble of byte 1, byte 2, bit 7 of byte 3
    data = bytes([0, 0x0F, 0x00, 0x80, 0, 0, 0, 0])
    le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
    assert f_angle.raw(le, be) == 0b1111_0000_0000_1 - 8192
    assert f_torque.raw(le, be) == 0


@pytest.mark.parametrize("which", ["steering", "vehicle", "command"])
def test_moto_encode_agrees_with_cantools(moto, which):
    mdb, p = moto
    codec = {"steering": p.steering, "vehicle": p.vehicle[0], "command": p.command}[which]
    msg = mdb.get_message_by_name(codec.name)
    crc_name = codec.crc.name if codec.crc else None

    @HSET
    @given(st.data())
    def run(data):
        raws = {f.name: data.draw(st.integers(*raw_bounds(msg.get_signal_by_name(f.name))), label=f.name)
                for f in codec.fields}
        counter = data.draw(st.integers(0, 15)) if codec.counter else 0
        seq = data.draw(st.integers(0, 15)) if codec.sequence else 0
        values = [si(msg.get_signal_by_name(f.name), raws[f.name]) for f in codec.fields]
        ours = codec.encode(values, counter=counter, sequence=seq)
        expect = dict(raws)
        if codec.counter:
            expect["Counter"] = counter
        if codec.sequence:
            expect["Seq"] = seq
        theirs = cantools_payload(msg, expect, crc_name)
        assert ours == theirs
        decoded = msg.decode(ours, decode_choices=False, scaling=False)
        for name, raw in expect.items():
            assert decoded[name] == raw
        reason, got, c, s = codec.check(theirs, msg.length)
        assert reason == RejectReason.NONE
        assert got == pytest.approx(values, rel=1e-9, abs=1e-12)
        assert c == (counter if codec.counter else -1)
        assert s == (seq if codec.sequence else -1)

    run()


@pytest.mark.parametrize("name", ["EXT_Steer", "VEH_State", "CMD_Torque"])
def test_moto_compiled_decode_agrees_with_cantools(moto, name):
    mdb, _ = moto
    msg = mdb.get_message_by_name(name)
    fields = [(s, pr.compile_field(s, msg.length, 1.0)) for s in msg.signals]

    @settings(max_examples=80, deadline=None)
    @given(st.binary(min_size=msg.length, max_size=msg.length))
    def run(data):
        le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
        raw = msg.decode(data, decode_choices=False, scaling=False)
        phys = msg.decode(data, decode_choices=False, scaling=True)
        for s, f in fields:
            assert f.raw(le, be) == raw[s.name], s.name
            assert f.value(le, be) == pytest.approx(phys[s.name], rel=1e-12, abs=1e-12), s.name

    run()


def test_moto_crc_is_checked_and_bit_flips_rejected(moto):
    mdb, p = moto
    msg = mdb.get_message_by_name("EXT_Steer")
    good = cantools_payload(msg, {"DriverTorque": -321, "WheelAngle": 1234, "UnitState": 5,
                                  "Counter": 9, "WheelRate": -77, "MotorTorque": 12}, "CRC")
    reason, values, counter, _ = p.steering.check(good, 8)
    assert reason == RejectReason.NONE
    assert counter == 9
    assert values == pytest.approx([-3.21, 123.4 * DEG, -77 * DEG, 1.2, 5.0])
    for bit in range(64):
        bad = bytearray(good)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert p.steering.check(bytes(bad), 8)[0] == RejectReason.CRC, bit


def test_moto_speed_offset_and_mm(moto):
    mdb, p = moto
    veh = p.vehicle[0]
    msg = mdb.get_message_by_name("VEH_State")
    data = cantools_payload(msg, {"Speed": 0, "PosY": -1500, "Seq": 4}, None)
    reason, values, _, seq = veh.check(data, 8)
    assert reason == RejectReason.NONE
    v = dict(zip(veh.logical, values))
    assert v["speed"] == pytest.approx(-10 / 3.6)  # raw 0 is the -10 km/h offset
    assert v["y"] == pytest.approx(-1.5)  # mm to m
    assert seq == 4


# ---------------------------------------------------------------------------
# range rejection on a DBC with narrow [min|max]

RANGE_DBC = """
VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 272 S_Status: 8 A
 SG_ DriverTorque : 0|16@1- (0.01,0) [-5|5] "Nm" B
 SG_ WheelAngle : 16|16@1- (0.1,0) [-90|90] "deg" B
 SG_ WheelRate : 32|8@1- (1,0) [0|0] "deg/s" B
 SG_ CRC : 56|8@1+ (1,0) [0|255] "" B

BO_ 512 V_State: 8 A
 SG_ PosX : 0|16@1- (0.01,0) [-300|300] "m" B
 SG_ PosY : 16|16@1- (0.01,0) [-300|300] "m" B
 SG_ Yaw : 32|16@1- (0.0001,0) [-3.1416|3.1416] "rad" B
 SG_ Speed : 48|8@1+ (0.2,0) [0|50] "m/s" B

BO_ 256 C_Torque: 2 B
 SG_ TorqueRequest : 0|16@1- (0.001,0) [-5|5] "Nm" A
"""


@pytest.fixture(scope="module")
def narrow(tmp_path_factory):
    path = write_dbc(tmp_path_factory.mktemp("narrow"), "narrow.dbc", RANGE_DBC)
    ndb = cantools.database.load_file(str(path), strict=True)
    p = build_protocol(
        ndb, str(path),
        {"steering": {"driver_torque": "S_Status.DriverTorque", "wheel_angle": "S_Status.WheelAngle",
                      "wheel_rate": "S_Status.WheelRate"},
         "vehicle": {"x": "V_State.PosX", "y": "V_State.PosY", "yaw": "V_State.Yaw", "speed": "V_State.Speed"},
         "command": {"torque_request": "C_Torque.TorqueRequest"}},
        {"S_Status": {"crc": "CRC"}},
    )
    return ndb, p


@pytest.mark.parametrize(
    "raws, expected",
    [
        ({"DriverTorque": 0}, RejectReason.NONE),
        ({"DriverTorque": 500}, RejectReason.NONE),  # exactly the DBC maximum
        ({"DriverTorque": -500}, RejectReason.NONE),
        ({"DriverTorque": 501}, RejectReason.RANGE),
        ({"DriverTorque": -501}, RejectReason.RANGE),
        ({"DriverTorque": 32767}, RejectReason.RANGE),
        ({"WheelAngle": 900}, RejectReason.NONE),
        ({"WheelAngle": 901}, RejectReason.RANGE),
        ({"WheelAngle": -901}, RejectReason.RANGE),
        ({"WheelRate": -128}, RejectReason.NONE),  # [0|0]: no range given
        ({"WheelRate": 127}, RejectReason.NONE),
    ],
)
def test_range_rejection(narrow, raws, expected):
    ndb, p = narrow
    msg = ndb.get_message_by_name("S_Status")
    data = cantools_payload(msg, raws, "CRC")
    reason, values, _, _ = p.steering.check(data, 8)
    assert reason == expected
    if expected != RejectReason.NONE:
        assert values == ()


def test_range_rejection_of_own_encoding(narrow):
    _, p = narrow
    # the encoder clamps only to the raw field; 6 N·m fits 16 bits but not the DBC range
    data = p.command.encode([6.0])
    assert p.command.check(data, 2)[0] == RejectReason.RANGE
    assert p.command.check(p.command.encode([4.999]), 2)[0] == RejectReason.NONE


# ---------------------------------------------------------------------------
# build_protocol errors


def _mutated(mapping, fn):
    signals = copy.deepcopy(mapping["signals"])
    messages = copy.deepcopy(mapping["messages"])
    overrides: dict = {}
    fn(signals, messages, overrides)
    return signals, messages, overrides


def _set(path, value):
    def f(signals, messages, overrides):
        root = {"signals": signals, "messages": messages}
        node = root
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return f


def _del(path):
    def f(signals, messages, overrides):
        root = {"signals": signals, "messages": messages}
        node = root
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
    return f


BUILD_ERRORS = [
    ("unknown group", _set(["signals", "brakes"], {"pressure": "EPS_Status.DriverTorque"}),
     "protocol.signals.brakes"),
    ("unknown logical signal", _set(["signals", "steering", "column_torque"], "EPS_Status.DriverTorque"),
     "protocol.signals.steering.column_torque"),
    ("missing required steering", _del(["signals", "steering", "driver_torque"]),
     "protocol.signals.steering.driver_torque"),
    ("missing required vehicle", _del(["signals", "vehicle", "speed"]), "protocol.signals.vehicle.speed"),
    ("missing required command", _del(["signals", "command", "torque_request"]),
     "protocol.signals.command.torque_request"),
    ("message not in DBC (signal ref)", _set(["signals", "steering", "wheel_angle"], "EPS_Nope.WheelAngle"),
     "protocol.signals.steering.wheel_angle"),
    ("message not in DBC (integrity)", _set(["messages", "EPS_Nope"], {"counter": "Counter"}),
     "protocol.messages.EPS_Nope"),
    ("signal not in message", _set(["signals", "steering", "wheel_angle"], "EPS_Status.Angle"),
     "protocol.signals.steering.wheel_angle"),
    ("no dot", _set(["signals", "steering", "wheel_angle"], "EPS_Status"),
     "protocol.signals.steering.wheel_angle"),
    ("two dots", _set(["signals", "steering", "wheel_angle"], "a.b.c"), "protocol.signals.steering.wheel_angle"),
    ("not a string", _set(["signals", "steering", "wheel_angle"], 5), "protocol.signals.steering.wheel_angle"),
    ("unitless torque", _set(["signals", "steering", "driver_torque"], "EPS_Status.UnitState"),
     "protocol.signals.steering.driver_torque"),
    ("angle unit for torque", _set(["signals", "steering", "driver_torque"], "EPS_Status.WheelAngle"),
     "protocol.signals.steering.driver_torque"),
    ("torque unit for length", _set(["signals", "vehicle", "x"], "EPS_Status.DriverTorque"),
     "protocol.signals.vehicle.x"),
    ("vehicle split without sequence", _set(["messages", "SIM_VehiclePose"], {"crc": "CRC"}),
     "protocol.messages.SIM_VehiclePose.sequence"),
    ("crc not 8 bits", _set(["messages", "EPS_Status", "crc"], "Counter"), "protocol.messages.EPS_Status.crc"),
    ("integrity signal missing", _set(["messages", "EPS_Status", "counter"], "Cnt"),
     "protocol.messages.EPS_Status.counter"),
    ("unknown integrity role", _set(["messages", "EPS_Status", "crc16"], "CRC"),
     "protocol.messages.EPS_Status.crc16"),
    ("checksum not a scheme", _set(["messages", "EPS_Status", "checksum"], "CRC"),
     "protocol.messages.EPS_Status.checksum"),
    ("command shares the control message", _set(["signals", "command", "enable"], "HGS_Control.EnableRequest"),
     "protocol.signals.control"),
    ("status shares the steering message", _set(["signals", "status"], {"state": "EPS_Status.UnitState"}),
     "protocol.signals.status"),
    ("control shares the command message", _set(["signals", "control"], {"enable_request": "HGS_TorqueCommand.Enable"}),
     "protocol.signals.control"),
]


@pytest.mark.parametrize("what, mutate, key", BUILD_ERRORS, ids=[e[0] for e in BUILD_ERRORS])
def test_build_protocol_errors(db, mapping, what, mutate, key):
    signals, messages, overrides = _mutated(mapping, mutate)
    with pytest.raises(ProtocolError) as ei:
        build_protocol(db, str(DBC_PATH), signals, messages, unit_overrides=overrides)
    assert ei.value.key == key
    assert isinstance(ei.value, ValueError)
    assert str(ei.value) and ei.value.message == str(ei.value)


def test_error_messages_are_helpful(db, mapping):
    s, m, _ = _mutated(mapping, _set(["signals", "steering", "wheel_angle"], "EPS_Status.Angle"))
    with pytest.raises(ProtocolError) as ei:
        build_protocol(db, str(DBC_PATH), s, m)
    assert "Angle" in ei.value.message and "WheelAngle" in ei.value.message  # lists what exists
    s, m, _ = _mutated(mapping, _set(["signals", "steering", "driver_torque"], "EPS_Status.WheelAngle"))
    with pytest.raises(ProtocolError) as ei:
        build_protocol(db, str(DBC_PATH), s, m)
    assert "deg" in ei.value.message and "unit_overrides" in ei.value.message


# What follows "<key>: expected " for each mapping error of BUILD_ERRORS ({dbc}: the DBC's path)
_DBC_MESSAGES = "EPS_Status, HGS_Control, HGS_Status, HGS_TorqueCommand, SIM_VehicleMotion, SIM_VehiclePose"
_EPS_SIGNALS = "DriverTorque, WheelAngle, WheelRate, MotorTorque, UnitState, Counter, CRC"
_TORQUE_UNITS = "'nm', 'n·m', 'n.m', 'n*m'"
BUILD_ERROR_MESSAGES = {
    "unknown group": "a signal group (one of steering, vehicle, command, status, control), got 'brakes'",
    "unknown logical signal": "a logical steering signal (one of driver_torque, wheel_angle, wheel_rate, "
                              "motor_torque, unit_state), got 'column_torque'",
    "missing required steering": "'Message.Signal' (a required steering signal), got nothing",
    "missing required vehicle": "'Message.Signal' (a required vehicle signal), got nothing",
    "missing required command": "'Message.Signal' (a required command signal), got nothing",
    "message not in DBC (signal ref)": "'Message.Signal' naming a message of the DBC {dbc} "
                                       f"(one of {_DBC_MESSAGES}), got 'EPS_Nope.WheelAngle'",
    "message not in DBC (integrity)": f"a message of the DBC {{dbc}} (one of {_DBC_MESSAGES}), got 'EPS_Nope'",
    "signal not in message": f"a signal of message EPS_Status in {{dbc}} (one of {_EPS_SIGNALS}), got 'Angle'",
    "no dot": "'Message.Signal' (a string with one dot), got 'EPS_Status'",
    "two dots": "'Message.Signal' (a string with one dot), got 'a.b.c'",
    "not a string": "'Message.Signal' (a string with one dot), got 5",
    "unitless torque": f"a torque unit (one of {_TORQUE_UNITS}; or set protocol.unit_overrides.steering.driver_torque), "
                       "got EPS_Status.UnitState without a unit",
    "angle unit for torque": f"a torque unit (one of {_TORQUE_UNITS}; or set "
                             "protocol.unit_overrides.steering.driver_torque), got EPS_Status.WheelAngle in 'deg'",
    "torque unit for length": "a length unit (one of 'm', 'mm', 'cm', 'km'; or set protocol.unit_overrides.vehicle.x), "
                              "got EPS_Status.DriverTorque in 'Nm'",
    "vehicle split without sequence": "a sequence signal that pairs the frames of one instant (the vehicle state "
                                      "spans 2 messages), got nothing",
    "crc not 8 bits": "an 8-bit CRC signal, got Counter, a 4-bit signal",
    "integrity signal missing": f"a signal of message EPS_Status in {{dbc}} (one of {_EPS_SIGNALS}), got 'Cnt'",
    "unknown integrity role": "a message key (one of 'counter', 'crc', 'sequence', 'checksum', 'constants', "
                              "'period_s'), got 'crc16'",
    "checksum not a scheme": "'none' or a mapping with 'signal' and 'scheme', got 'CRC'",
    "command shares the control message": "the control signals in a message of their own, got HGS_Control, "
                                          "which the command signals use too",
    "status shares the steering message": "the status signals in a message of their own, got EPS_Status, which the "
                                          "steering signals use too",
    "control shares the command message": "the control signals in a message of their own, got HGS_TorqueCommand, "
                                          "which the command signals use too",
}


def _assert_reads_expected_got(e: ProtocolError) -> None:
    """The message is "<what was expected>, got <what was found>" and says "expected" nowhere
    itself: the config error puts "<file>: <key>: expected " before it."""
    assert e.message == str(e) == f"{e.expected}, got {e.got}"
    assert e.expected and e.got
    assert "expected" not in e.message


@pytest.mark.parametrize("what, mutate, key", BUILD_ERRORS, ids=[e[0] for e in BUILD_ERRORS])
def test_build_protocol_error_wording(db, mapping, what, mutate, key):
    """Every mapping error reads "<key>: expected <what>, got <what>" once the config error
    prefixes "expected " (no doubled "expected", no sentence after it): the exact text per error."""
    signals, messages, overrides = _mutated(mapping, mutate)
    with pytest.raises(ProtocolError) as ei:
        build_protocol(db, str(DBC_PATH), signals, messages, unit_overrides=overrides)
    _assert_reads_expected_got(ei.value)
    assert ei.value.message == BUILD_ERROR_MESSAGES[what].format(dbc=DBC_PATH)


def test_wrong_unit_override_wording(db, mapping):
    """A unit override of the wrong dimension names the override as the unit's origin."""
    s, m, _ = _mutated(mapping, lambda *a: None)
    with pytest.raises(ProtocolError) as ei:
        build_protocol(db, str(DBC_PATH), s, m, unit_overrides={"steering.driver_torque": "deg"})
    _assert_reads_expected_got(ei.value)
    assert ei.value.key == "protocol.signals.steering.driver_torque"
    assert ei.value.message == (f"a torque unit (one of {_TORQUE_UNITS}; or set "
                                "protocol.unit_overrides.steering.driver_torque), got 'deg' for "
                                "EPS_Status.DriverTorque (from protocol.unit_overrides.steering.driver_torque)")


def test_dimensionless_signal_with_a_unit_wording(db, mapping):
    """A dimensionless logical signal (unit_state) mapped onto a signal with a unit is refused,
    listing the dimensionless units."""
    s, m, _ = _mutated(mapping, _set(["signals", "steering", "unit_state"], "EPS_Status.MotorTorque"))
    with pytest.raises(ProtocolError) as ei:
        build_protocol(db, str(DBC_PATH), s, m)
    _assert_reads_expected_got(ei.value)
    assert ei.value.key == "protocol.signals.steering.unit_state"
    assert ei.value.message == ("a dimensionless unit (one of '', '-'; or set "
                                "protocol.unit_overrides.steering.unit_state), got EPS_Status.MotorTorque in 'Nm'")


MUX_DBC = """
VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 272 S_Status: 8 A
 SG_ Mux M : 0|2@1+ (1,0) [0|3] "" B
 SG_ DriverTorque m0 : 8|16@1- (0.01,0) [-300|300] "Nm" B
 SG_ WheelAngle : 24|16@1- (0.1,0) [-3000|3000] "deg" B

BO_ 273 S_Float: 4 A
 SG_ FloatTorque : 0|32@1- (1,0) [0|0] "Nm" B

BO_ 512 V_State: 8 A
 SG_ PosX : 0|16@1- (0.01,0) [-300|300] "m" B
 SG_ PosY : 16|16@1- (0.01,0) [-300|300] "m" B
 SG_ Yaw : 32|16@1- (0.0001,0) [-3.1416|3.1416] "rad" B
 SG_ Speed : 48|8@1+ (0.2,0) [0|50] "m/s" B

BO_ 256 C_Torque: 2 B
 SG_ TorqueRequest : 0|16@1- (0.001,0) [-5|5] "Nm" A

SIG_VALTYPE_ 273 FloatTorque : 1;
"""


@pytest.mark.parametrize("torque, got", [
    ("S_Status.DriverTorque", "a multiplexed signal (S_Status.DriverTorque)"),
    ("S_Float.FloatTorque", "a float signal (S_Float.FloatTorque)"),
])
def test_float_and_multiplexed_signals_are_refused(tmp_path, torque, got):
    """Float and multiplexed signals are refused: "expected an integer signal that is not
    multiplexed, got a float/multiplexed signal (Message.Signal)"."""
    path = write_dbc(tmp_path, "mux.dbc", MUX_DBC)
    mdb = cantools.database.load_file(str(path), strict=True)
    signals = {"steering": {"driver_torque": torque, "wheel_angle": "S_Status.WheelAngle"},
               "vehicle": {"x": "V_State.PosX", "y": "V_State.PosY", "yaw": "V_State.Yaw", "speed": "V_State.Speed"},
               "command": {"torque_request": "C_Torque.TorqueRequest"}}
    with pytest.raises(ProtocolError) as ei:
        build_protocol(mdb, str(path), signals, {})
    _assert_reads_expected_got(ei.value)
    assert ei.value.key == "protocol.signals.steering.driver_torque"
    assert ei.value.message == f"an integer signal that is not multiplexed, got {got}"


def test_config_error_of_a_mapping_says_expected_once(tmp_path):
    """Through the config loader a mapping error reads "<file>: <key>: expected <what>, got <what>"."""
    from hgs_runtime.configuration.settings import ConfigError, load_config
    from hgs_runtime.configuration.params import load_protocol

    profile = tmp_path / "unit.yaml"
    text = (REPO / "config" / "units" / "reference.yaml").read_text(encoding="utf-8")
    profile.write_text(text.replace("EPS_Status.DriverTorque", "EPS_Status.WheelAngle")
                       .replace("../../dbc/hgs_eps.dbc", str(DBC_PATH)), encoding="utf-8")
    cfg = load_config(overrides=[f"unit={profile}"])
    with pytest.raises(ConfigError) as ei:
        load_protocol(cfg)
    assert str(ei.value) == (f"{profile}: signals.steering.driver_torque: expected a torque unit "
                             f"(one of {_TORQUE_UNITS}; or set protocol.unit_overrides.steering.driver_torque), "
                             "got EPS_Status.WheelAngle in 'deg'")
    assert str(ei.value).count("expected") == 1


def test_key_prefix(db, mapping):
    s, m, _ = _mutated(mapping, _del(["signals", "vehicle", "x"]))
    with pytest.raises(ProtocolError) as ei:
        build_protocol(db, str(DBC_PATH), s, m, key_prefix="rig.protocol")
    assert ei.value.key == "rig.protocol.signals.vehicle.x"


def test_unit_override_makes_a_unitless_signal_usable(db, mapping):
    s, m, _ = _mutated(mapping, _set(["signals", "steering", "motor_torque"], "EPS_Status.UnitState"))
    with pytest.raises(ProtocolError):
        build_protocol(db, str(DBC_PATH), s, m)
    p = build_protocol(db, str(DBC_PATH), s, m, unit_overrides={"steering.motor_torque": "N.m"})
    f = dict(zip(p.steering.logical, p.steering.fields))["motor_torque"]
    assert f.name == "UnitState" and f.factor == 1.0
    # an override also rescales: WheelAngle declared in mrad
    s2, m2, _ = _mutated(mapping, lambda *a: None)
    p2 = build_protocol(db, str(DBC_PATH), s2, m2, unit_overrides={"steering.wheel_angle": "mrad"})
    f2 = dict(zip(p2.steering.logical, p2.steering.fields))["wheel_angle"]
    assert f2.factor == pytest.approx(0.1e-3)


def test_optional_groups_may_be_absent(db, mapping):
    s, m, _ = _mutated(mapping, lambda s, m, o: (s.pop("status"), s.pop("control")))
    p = build_protocol(db, str(DBC_PATH), s, m)
    assert p.status is None and p.control is None
    assert len(p.by_id()) == 4


def test_vehicle_in_one_message_needs_no_sequence(tmp_path):
    path = write_dbc(tmp_path, "one.dbc", RANGE_DBC)
    ndb = cantools.database.load_file(str(path), strict=True)
    p = build_protocol(
        ndb, str(path),
        {"steering": {"driver_torque": "S_Status.DriverTorque", "wheel_angle": "S_Status.WheelAngle"},
         "vehicle": {"x": "V_State.PosX", "y": "V_State.PosY", "yaw": "V_State.Yaw", "speed": "V_State.Speed"},
         "command": {"torque_request": "C_Torque.TorqueRequest"}},
        {},
    )
    assert len(p.vehicle) == 1 and p.vehicle[0].sequence is None


SHARED_DBC = """
VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 272 Combined: 8 A
 SG_ DriverTorque : 0|16@1- (0.01,0) [-300|300] "Nm" B
 SG_ WheelAngle : 16|16@1- (0.1,0) [-3000|3000] "deg" B
 SG_ PosX : 32|8@1- (1,0) [-128|127] "m" B
 SG_ PosY : 40|8@1- (1,0) [-128|127] "m" B
 SG_ Yaw : 48|8@1- (0.025,0) [-3.2|3.175] "rad" B
 SG_ Speed : 56|8@1+ (0.2,0) [0|51] "m/s" B

BO_ 256 C_Torque: 2 B
 SG_ TorqueRequest : 0|16@1- (0.001,0) [-5|5] "Nm" A
"""


def test_steering_and_vehicle_may_not_share_a_message(tmp_path):
    # Protocol.by_id() dispatches one codec per identifier, so a message shared by two
    # groups would silently lose one of them: the mapping must be refused
    path = write_dbc(tmp_path, "shared.dbc", SHARED_DBC)
    sdb = cantools.database.load_file(str(path), strict=True)
    signals = {
        "steering": {"driver_torque": "Combined.DriverTorque", "wheel_angle": "Combined.WheelAngle"},
        "vehicle": {"x": "Combined.PosX", "y": "Combined.PosY", "yaw": "Combined.Yaw", "speed": "Combined.Speed"},
        "command": {"torque_request": "C_Torque.TorqueRequest"},
    }
    with pytest.raises(ProtocolError) as ei:
        build_protocol(sdb, str(path), signals, {})
    assert ei.value.key == "protocol.signals.vehicle"
    assert "Combined" in ei.value.message


def test_by_id_covers_every_group(proto):
    groups = sorted(c.group for c in proto.by_id().values())
    assert groups == sorted(["steering", "vehicle", "vehicle", "command", "status", "control"])


# ---------------------------------------------------------------------------
# describe


def test_describe_rows(proto, mapping):
    rows = pr.describe(proto)
    n_mapped = sum(len(v) for v in mapping["signals"].values())
    assert len(rows) == n_mapped == 22
    assert all(len(r) == 8 for r in rows)
    by_logical = {(r[0], r[3]): r for r in rows}
    assert by_logical[("steering", "driver_torque")] == (
        "steering", "EPS_Status", "0x110", "driver_torque", "DriverTorque", "16s", "0.005", "counter,crc")
    assert by_logical[("steering", "unit_state")][5] == "2u"
    assert by_logical[("steering", "wheel_angle")][6] == f"{0.1 * DEG:.6g}"
    assert by_logical[("vehicle", "x")][1:3] == ("SIM_VehiclePose", "0x200")
    assert by_logical[("vehicle", "x")][5] == "26s"
    assert by_logical[("vehicle", "x")][7] == "crc,sequence"
    assert by_logical[("vehicle", "speed")][5] == "16u"
    assert by_logical[("status", "e_y")][7] == "counter"
    assert by_logical[("command", "torque_request")][2] == "0x100"
    assert by_logical[("control", "preset")][2] == "0x50"
    # groups appear in steering, vehicle, command, status, control order
    order = [r[0] for r in rows]
    assert order == sorted(order, key=["steering", "vehicle", "command", "status", "control"].index)


def test_describe_marks_motorola_and_no_integrity(moto, narrow):
    _, p = moto
    rows = {r[3]: r for r in pr.describe(p)}
    assert rows["driver_torque"][5] == "12s/BE"
    assert rows["motor_torque"][5] == "7s"
    assert rows["driver_torque"][2] == "0x18FF1234"
    assert rows["x"][7] == "sequence"
    _, q = narrow
    rows = {r[3]: r for r in pr.describe(q)}
    assert rows["torque_request"][7] == "-"


# ---------------------------------------------------------------------------
# the generated codecs of the shipped configs (hgs_runtime/_codecs.py)


@functools.lru_cache(maxsize=None)
def _gen_codecs():
    """tools/gen_codecs.py as a module (the tool is not part of the package)."""
    spec = importlib.util.spec_from_file_location("gen_codecs", GEN_CODECS)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@functools.lru_cache(maxsize=None)
def _shipped_codecs():
    from hgs_runtime.configuration.settings import config_dir, load_config
    from hgs_runtime.configuration.params import load_protocol

    out = {}
    for name in _gen_codecs().SHIPPED_CONFIGS:
        for c in load_protocol(load_config(str(config_dir() / name))).by_id().values():
            out[pr.codec_key(c.source)] = c
    return tuple(out.values())


def test_shipped_codecs_module_is_current():
    path = REPO / "hgs_runtime" / "_codecs.py"
    assert path.read_text() == _gen_codecs().shipped_codecs_module(), "run tools/gen_codecs.py (then tools/setup)"


def test_gen_codecs_check_passes():
    """`tools/gen_codecs.py --check` exits 0 on the checked-in hgs_runtime/_codecs.py."""
    r = subprocess.run([sys.executable, str(GEN_CODECS), "--check"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "is current" in r.stdout


def test_shipped_codecs_come_from_the_build_in_use():
    import types

    from hgs_runtime import _accel

    codecs = _shipped_codecs()
    assert len(codecs) == 6
    for c in codecs:
        compiled = not isinstance(c.check, types.FunctionType)
        assert compiled == (_accel.VARIANT == "compiled"), (c.name, c.check)
        assert compiled == (not isinstance(c.encode, types.FunctionType))


def test_shipped_codecs_are_those_of_the_generated_module():
    """A shipped layout takes its functions from hgs_runtime/_codecs.py in either build (the
    import system picks its compiled or its .py variant), never a second copy through exec."""
    from hgs_runtime import _codecs

    for c in _shipped_codecs():
        check, encode = _codecs.CODECS[pr.codec_key(c.source)]
        assert c.check is check and c.encode is encode, c.name


def test_other_layouts_run_their_source_through_exec(moto):
    """A layout that is not in hgs_runtime/_codecs.py runs its generated source as Python."""
    _, p = moto
    for c in (p.steering, *p.vehicle, p.command):
        assert c.check.__code__.co_filename == f"<codec {c.name}>"
        assert c.encode.__code__.co_filename == f"<codec {c.name}>"


_VALUE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-70000, 70000), st.booleans(),
                   st.sampled_from([0.5, 1.5, 2.5, -0.5, -2.5, 1e-9, -0.0, 10**400, -10**400, 2**62 - 1, 2**62,
                                    -(2**62), -(2**62) - 1, 10**299, -(10**299), 2**70]),
                   st.floats(-1e4, 1e4).map(np.float32), st.floats(allow_nan=True).map(np.float64),
                   st.integers(-70000, 70000).map(np.int64), st.sampled_from(list(RejectReason)))


@pytest.mark.parametrize("value, as_float", [
    (3, 3.0), (-2, -2.0), (True, 1.0), (RejectReason.CRC, float(RejectReason.CRC)),
    (2**62 - 1, float(2**62 - 1)), (2**62, float(2**62)), (-(2**62), float(-(2**62))),
    (-(2**62) - 1, float(-(2**62) - 1)), (10**299, 1e299), (10**301, 0.0), (-(10**400), 0.0),
    (np.int64(7), 7.0),
])
def test_an_int_value_encodes_as_its_float(value, as_float):
    """Every value is taken as a float: an int (bool, IntEnum, numpy int) as float() gives
    it, on either side of the compiled build's native range (±2**62); beyond ±1e300 as 0."""
    for c in _shipped_codecs():
        for i in range(len(c.logical)):
            vals = [0.0] * len(c.logical)
            ref = list(vals)
            vals[i], ref[i] = value, as_float
            assert c.encode(vals, 1, 2) == c.encode(ref, 1, 2), (c.name, c.logical[i], value)


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")  # 1e300 vs a float32
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_shipped_codecs_equal_their_source_run_as_python(data):
    """The codecs in use (compiled, with the compiled build) against their own source run
    through exec: the same results, value types included, on any payload and any values."""
    for c in _shipped_codecs():
        check, encode = _exec_codec(c.name, c.source)
        payload = data.draw(st.binary(min_size=c.length, max_size=c.length))
        dlc = data.draw(st.sampled_from([c.length, c.length - 1, np.int64(c.length)]))
        for p in (payload, bytearray(payload), memoryview(payload)):
            got, want = c.check(p, dlc), check(p, dlc)
            assert got == want and [type(v) for v in got[1]] == [type(v) for v in want[1]], c.name
        # a frame that passes its checks: encoded from values, decoded back
        vals = [data.draw(_VALUE) for _ in c.logical]
        counter, seq = data.draw(st.integers(0, 255)), data.draw(st.integers(0, 255))
        for v in (vals, tuple(vals)):
            assert c.encode(v, counter, seq) == encode(v, counter, seq), (c.name, v)
        frame = encode(vals, counter, seq)
        got, want = c.check(frame, c.length), check(frame, c.length)
        assert got == want and [type(v) for v in got[1]] == [type(v) for v in want[1]], c.name
        if c.crc is not None:
            assert got[0] == RejectReason.NONE or got[0] == RejectReason.RANGE, got


def _wide_field(name: str, shift: int, bits: int, signed: bool, big: bool = False) -> pr.Field:
    mask = (1 << bits) - 1
    return pr.Field(name, shift, mask, (1 << (bits - 1)) if signed else 0, big, 1.0, 0.0,
                    -math.inf, math.inf, bits)


@pytest.mark.parametrize("layout", [
    [("A", 0, 64, False)],  # one 64-bit signal: beyond the i64 the codec computes in
    [("A", 0, 64, True)],
    [("A", 0, 60, True), ("B", 60, 4, False)],  # a field in the top bit, sign-extended when placed
    [("A", 0, 8, False), ("B", 8, 55, True), ("C", 63, 1, False)],
    [("A", 4, 60, False, True), ("B", 0, 4, True, True)],  # big-endian (Motorola) view
])
def test_wide_and_top_bit_fields_round_trip(layout):
    """8-byte payloads are computed as signed 64-bit integers: every bit pattern of such a
    layout decodes to its raw values, and encoding them gives the bytes of a plain-integer
    reference (the same bytes again where the values are exact as floats: up to 53 bits)."""
    fields = tuple(_wide_field(*spec) for spec in layout)
    src = pr.codec_source("Wide", 8, fields, None, None, None, (1 << 64) - 1, b"")
    check, encode = pr.exec_codec("Wide", src)

    @settings(max_examples=300, deadline=None)
    @given(st.binary(min_size=8, max_size=8))
    def run(data):
        reason, values, _, _ = check(data, 8)
        assert reason == RejectReason.NONE
        le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
        assert list(values) == [f.raw(le, be) for f in fields]
        ref_le = ref_be = 0
        for f, v in zip(fields, values):
            lo = -(f.mask + 1) // 2 if f.sign_bit else 0
            hi = f.mask // 2 if f.sign_bit else f.mask
            r = min(max(round(float(v)), lo), hi)
            if f.big_endian:
                ref_be |= (r & f.mask) << f.shift
            else:
                ref_le |= (r & f.mask) << f.shift
        ref = (ref_le | int.from_bytes(ref_be.to_bytes(8, "big"), "little")).to_bytes(8, "little")
        assert encode(list(values)) == ref
        if all(f.length_bits <= 53 for f in fields):
            assert ref == data

    run()


# ---------------------------------------------------------------------------
# the protocol package's imports

PACKAGE_DIR = REPO / "hgs_runtime"
PROTOCOL_DIR = PACKAGE_DIR / "protocol"


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str) -> bool:
    base = REPO.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _imports(path: Path) -> set[str]:
    """Every module a source file imports, anywhere in it (inside functions too), by absolute
    name; ``from a import b`` imports ``a``, and ``a.b`` as well when that is a module."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names if _is_module(f"{base}.{a.name}"))
    return out


def _protocol_sources() -> list[Path]:
    return sorted(PROTOCOL_DIR.glob("*.py"))


def test_protocol_imports_no_runtime_step_accel_or_tool():
    """The protocol package never imports the runtime, the step, the variant choice
    (_accel) or the generator tool, not even inside a function."""
    assert len(_protocol_sources()) >= 5
    banned = {"hgs_runtime.configuration.params", "hgs_runtime.core.step", "hgs_runtime._accel", "gen_codecs", "tools"}
    for path in _protocol_sources():
        bad = {m for m in _imports(path) if m in banned or m.split(".")[0] in ("tools", "gen_codecs")}
        assert not bad, (path.name, bad)


def test_no_module_of_the_library_imports_the_generator_tool():
    """tools/gen_codecs.py imports the library; the library never imports it."""
    for path in PACKAGE_DIR.rglob("*.py"):
        assert not {m for m in _imports(path) if m.split(".")[0] in ("tools", "gen_codecs")}, path


def test_protocol_and_codecs_imports_have_no_cycle():
    """The protocol modules and the generated hgs_runtime/_codecs.py import each other
    without a cycle (counting imports inside functions)."""
    paths = [*_protocol_sources(), PACKAGE_DIR / "_codecs.py"]
    graph = {_module_name(p): _imports(p) for p in paths}
    graph = {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}
    done: set[str] = set()

    def visit(m: str, stack: tuple[str, ...]) -> None:
        assert m not in stack, " -> ".join((*stack, m))
        if m in done:
            return
        for d in sorted(graph[m]):
            visit(d, (*stack, m))
        done.add(m)

    for m in sorted(graph):
        visit(m, ())
    assert "hgs_runtime._codecs" in graph["hgs_runtime.protocol.codegen"]


def test_integrity_imports_nothing_of_the_package():
    """protocol/integrity.py (which the generated _codecs.py imports) imports no module of hgs_runtime."""
    assert not {m for m in _imports(PROTOCOL_DIR / "integrity.py") if m.startswith("hgs_runtime")}


def test_generated_codecs_import_public_names_only():
    """hgs_runtime/_codecs.py imports no private (_name) name of another module."""
    tree = ast.parse((PACKAGE_DIR / "_codecs.py").read_text(encoding="utf-8"))
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names]
    assert "J1850_TABLE" in names and "RejectReason" in names
    assert not [n for n in names if n.startswith("_")]
