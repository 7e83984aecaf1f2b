"""Checksums computed from signal values, on the vendor files as published: GM global-A's
12-bit ``LKASteeringCmdChecksum``, Mazda 2017's ``CAM_LKAS`` checksum, and Chrysler Pacifica's
CRC over its ``_stellantis_common.dbc`` layout. Every frame the runtime's codec writes is decoded
by cantools on the vendor's file and its checksum worked out here from the published algorithm."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hgs_runtime.configuration.params import load_protocol
from hgs_runtime.configuration.settings import load_config
from hgs_runtime.protocol import RejectReason
from hgs_runtime.values import ConfigError

from unitkit import (GM_CHECKSUM, GM_FILE, MAZDA_FILE, chrysler_profile, chrysler_published_checksum, gm_profile,
                     gm_published_checksum, mazda_profile, mazda_published_checksum,
                     opendbc_file)  # the profiles the family tests share

HSET = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                        HealthCheck.function_scoped_fixture])
ENVELOPE = {"max_torque_nm": 3.0, "max_rate_up_nm_per_s": 5.0, "max_rate_down_nm_per_s": 20.0,
            "min_ramp_in_s": 1.0, "min_ramp_out_s": 0.5, "max_step_nm": 0.25, "min_rate_hz": 20,
            "max_rate_hz": 200}


def mended(name: str, *lines: int):
    """The vendor's file as cantools reads it once the named lines are taken out by hand (what
    the test decodes with: no runtime code involved)."""
    text = opendbc_file(name).read_text(encoding="utf-8").split("\n")
    for n in lines:
        text[n - 1] = ""
    return cantools.database.load_string("\n".join(text), database_format="dbc", strict=False)


def message_alone(name: str, frame_id: int):
    """One message of the vendor's file, its definition as published, read by cantools alone."""
    paragraph = next(p for p in opendbc_file(name).read_text(encoding="utf-8").split("\n\n")
                     if p.startswith(f"BO_ {frame_id} "))
    return cantools.database.load_string('VERSION ""\nNS_ :\nBS_:\nBU_: XXX\n' + paragraph, database_format="dbc")


def protocol_of(tmp_path: Path, profile: dict):
    path = tmp_path / "unit.yaml"
    path.write_text(yaml.safe_dump({**profile, "envelope": ENVELOPE}, sort_keys=False), encoding="utf-8")
    return load_protocol(load_config(overrides=[f"unit={path}"]))


# ---------------------------------------------------------------------------
# GM global-A

@pytest.fixture(scope="module")
def gm(tmp_path_factory):
    return protocol_of(tmp_path_factory.mktemp("gm"), gm_profile())


@HSET
@given(torque=st.integers(-1024, 1023), enable=st.booleans(), counter=st.integers(0, 3))
def test_gms_command_frames_carry_the_published_checksum(gm, torque, enable, counter):
    vendor = mended(GM_FILE, 345, 352)  # the orphan value table and the one without its ';'
    codec = gm.command
    data = codec.encode((torque * 0.01, enable), counter)
    raw = vendor.get_message_by_frame_id(0x180).decode(data, decode_choices=False, scaling=False)
    assert (raw["LKASteeringCmd"], raw["LKASteeringCmdActive"], raw["RollingCounter"]) == (torque, int(enable), counter)
    assert raw["LKASteeringCmdChecksum"] == gm_published_checksum(int(enable), torque, counter)
    assert codec.check(data, len(data))[0] == RejectReason.NONE


def test_a_gm_frame_with_a_wrong_checksum_is_rejected(gm):
    codec = gm.command
    data = bytearray(codec.encode((1.5, True), 2))
    data[3] ^= 0x10  # a bit of the checksum's low byte
    assert codec.check(bytes(data), 4)[0] == RejectReason.CRC
    assert "values12: (4096 - 2048 * LKASteeringCmdActive - LKASteeringCmd - RollingCounter) mod 2^12" in \
        codec.integrity_text


@pytest.mark.parametrize("checksum,key,text", [
    ({**GM_CHECKSUM, "terms": [{"signal": "LKASteeringCmdChecksum"}]}, "messages.ASCMLKASteeringCmd.checksum.terms[0]"
     ".signal", "a signal of ASCMLKASteeringCmd other than the checksum LKASteeringCmdChecksum, got "
                "'LKASteeringCmdChecksum'"),
    ({**GM_CHECKSUM, "terms": [{"signal": "Torque"}]}, "messages.ASCMLKASteeringCmd.checksum.terms[0].signal",
     "a signal of message ASCMLKASteeringCmd in"),
    ({**GM_CHECKSUM, "scheme": "values8"}, "messages.ASCMLKASteeringCmd.checksum.signal",
     "a signal of 8 bits for the values8 scheme, got LKASteeringCmdChecksum, a signal of 12 bits"),
    ({"signal": "LKASteeringCmdChecksum", "scheme": "sum12"}, None, None),
    ({"signal": "LKASteeringCmdChecksum", "scheme": "crc12", "poly": 0x80F}, None, None),
], ids=["the checksum itself", "no such signal", "width", "sum12", "crc12"])
def test_a_values_scheme_is_checked_against_the_message(tmp_path, checksum, key, text):
    if key is None:  # a sum or CRC of 12 bits fits the 12-bit signal
        assert protocol_of(tmp_path, gm_profile(checksum)).command.scheme.width_bits == 12
        return
    with pytest.raises(ConfigError) as e:
        protocol_of(tmp_path, gm_profile(checksum))
    assert e.value.key == key
    assert text in str(e.value)


# ---------------------------------------------------------------------------
# Mazda 2017

@pytest.fixture(scope="module")
def mazda(tmp_path_factory):
    return protocol_of(tmp_path_factory.mktemp("mazda"), mazda_profile())


@HSET
@given(steer=st.integers(-2048, 2047), counter=st.integers(0, 15))
def test_mazdas_command_frames_carry_the_published_checksum(mazda, steer, counter):
    vendor = message_alone(MAZDA_FILE, 579)
    codec = mazda.command
    data = codec.encode((steer * 0.001,), counter)
    raw = vendor.get_message_by_frame_id(0x243).decode(data, decode_choices=False, scaling=False)
    assert (raw["LKAS_REQUEST"], raw["CTR"], raw["STEERING_ANGLE"]) == (steer + 2048, counter, 2048)
    assert raw["CHKSUM"] == mazda_published_checksum(counter, raw["LKAS_REQUEST"], raw["LINE_NOT_VISIBLE"],
                                                     raw["ERR_BIT_1"], raw["LDW"], raw["ERR_BIT_2"], raw["BIT_1"],
                                                     raw["STEERING_ANGLE"], raw["ANGLE_ENABLED"])
    assert codec.check(data, 8)[0] == RejectReason.NONE


# ---------------------------------------------------------------------------
# Chrysler Pacifica (_stellantis_common.dbc included as published: its `.25` and missing `;` skipped)

@pytest.fixture(scope="module")
def chrysler(tmp_path_factory):
    return protocol_of(tmp_path_factory.mktemp("chrysler"), chrysler_profile())


@HSET
@given(torque=st.integers(-1024, 1023), enable=st.booleans(), counter=st.integers(0, 15))
def test_chryslers_command_frames_carry_the_published_checksum(chrysler, torque, enable, counter):
    codec = chrysler.command
    data = codec.encode((torque * 0.01, enable), counter)
    assert data[-1] == chrysler_published_checksum(data)
    assert data[4] >> 4 == counter  # COUNTER: bits 39..36, the high nibble of byte 4
    assert codec.check(data, 6)[0] == RejectReason.NONE


@HSET
@given(payload=st.binary(min_size=8, max_size=8))
def test_chryslers_steering_frames_are_judged_by_the_published_checksum(chrysler, payload):
    for codec in chrysler.steering_parts:
        good = payload[:7] + bytes((chrysler_published_checksum(payload),))
        reason = codec.check(good, 8)[0]
        assert reason in (RejectReason.NONE, RejectReason.RANGE)
        bad = payload[:7] + bytes((chrysler_published_checksum(payload) ^ 0x01,))
        # a value beyond the DBC's range is judged before the checksum
        assert codec.check(bad, 8)[0] == (RejectReason.CRC if reason == RejectReason.NONE else reason)


def test_a_chrysler_steering_frame_of_the_published_checksum_is_taken(chrysler):
    for codec in chrysler.steering_parts:
        frame = bytes(7)
        assert codec.check(frame + bytes((chrysler_published_checksum(frame + b"\0"),)), 8)[0] == RejectReason.NONE


def test_chryslers_profile_loads_with_the_skipped_lines_warned_about(chrysler):
    assert {m.name for m in chrysler.messages()} >= {"LKAS_COMMAND", "EPS_2", "STEERING"}
    assert any("skipped message ECM_TRQ" in w for w in chrysler.load_warnings)


def test_a_values_scheme_reads_as_an_error_of_the_profile(tmp_path):
    profile = gm_profile({**GM_CHECKSUM, "terms": [{"signal": "RollingCounter", "weight": 1.5}]})
    with pytest.raises(ConfigError) as e:
        protocol_of(tmp_path, profile)
    assert e.value.key == "messages.ASCMLKASteeringCmd.checksum.terms[0].weight"
    assert "an integer in [-0x10000, 0x10000], got 1.5" in str(e.value)
    assert str(tmp_path / "unit.yaml") in str(e.value)
