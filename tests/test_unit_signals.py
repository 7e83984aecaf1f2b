"""Units whose state and signals are more than one field, on opendbc's published DBC files:

* a unit state combined from several signals — Hyundai's MDPS12 ``CF_Mdps_ToiUnavail`` or
  ``CF_Mdps_ToiFlt`` (openpilot's temporary steering fault), Subaru's ``Steer_Error_1`` or
  ``Steer_Warning`` — decoded by the codec into the one logical ``unit_state`` the core judges;
* a field written by the frame's enable — Hyundai CAN FD's ``LKA_SysIndReq``, 2 enabled, 1 not;
* one logical signal as the sum of two fields — Chrysler's ``STEERING_ANGLE`` (0.5°) plus its
  ``STEERING_ANGLE_HP`` (0.1°), as openpilot adds them.

Frames are built by cantools from the message's definition as published (cut out of the vendor
file, so that no runtime code reads it) and read through the runtime's codecs and its step.
"""

from __future__ import annotations

import re
from pathlib import Path

import cantools
import pytest

from hgs_runtime.configuration.params import load_protocol
from hgs_runtime.configuration.profiles import load_profile
from hgs_runtime.configuration.settings import load_config
from hgs_runtime.core.frames import make_frame
from hgs_runtime.core.supervisor import Fault, Inhibit, State
from hgs_runtime.protocol import RejectReason
from hgs_runtime.values import ConfigError

from stepkit import Rig
from unitkit import (DEG, HYUNDAI_CANFD_LKAS_CONSTANTS, chrysler_profile, chrysler_published_checksum,
                     hyundai_can_profile, hyundai_canfd_layout, load_unit, opendbc_file, subaru_global_profile,
                     subaru_published_checksum, write_vendor_profile)

REPO = Path(__file__).resolve().parents[1]
HEADER = 'VERSION ""\n\nNS_ :\n    CM_\n\nBS_:\n\nBU_: XXX\n\n'


def published_message(file: str, name: str):
    """The cantools message ``name`` as the vendor file ``file`` (of opendbc's) defines it: its
    ``BO_`` line and signal lines cut out of the file as published, loaded by cantools alone."""
    text = opendbc_file(file).read_text(encoding="utf-8")
    block = re.search(rf"^BO_ \d+ {name}:.*?(?=^\s*$)", text, re.M | re.S)
    assert block is not None, (file, name)
    db = cantools.database.load_string(HEADER + block.group(0) + "\n", database_format="dbc", strict=False)
    return db.get_message_by_name(name)


def protocol_of(tmp_path: Path, profile: dict):
    return load_protocol(load_config(overrides=[f"unit={write_vendor_profile(tmp_path, profile)}"]))


def refused(tmp_path: Path, profile: dict) -> ConfigError:
    path = write_vendor_profile(tmp_path, profile)
    with pytest.raises(ConfigError) as e:
        load_protocol(load_config(overrides=[f"unit={path}"]))
    assert e.value.file == str(path)
    return e.value


def decoded(codec, data: bytes) -> dict:
    reason, values, _, _ = codec.check(data, len(data))
    assert reason is RejectReason.NONE, reason
    return dict(zip(codec.logical, values))


def steering_codec(protocol, logical: str):
    return next(c for c in protocol.steering_parts if logical in c.logical)


def run_until_active(rig: Rig, frames) -> None:
    """Regular cycles (the unit ready) until the supervisor is ACTIVE."""
    for _ in range(rig.cycles_in(3.0)):
        if rig.run(frames=[*frames(rig.cycle), *rig.vehicle_frames()]).sup_state == State.ACTIVE:
            return
    raise AssertionError("not ACTIVE within 3 s")


# ---------------------------------------------------------------------------
# (a) a unit state from several signals: Hyundai CAN, MDPS12

HYUNDAI_STATE = {"fault_if_any": {"MDPS12.CF_Mdps_ToiUnavail": 1, "MDPS12.CF_Mdps_ToiFlt": 1},
                 "ready_if_all": {"MDPS12.CF_Mdps_FailStat": 0}}


def hyundai(state=None) -> dict:
    profile = hyundai_can_profile()
    profile.pop("unit_state")
    steering = {**profile["signals"]["steering"], "unit_state": state or HYUNDAI_STATE}
    return {**profile, "signals": {**profile["signals"], "steering": steering}}


@pytest.fixture(scope="module")
def hyundai_unit(tmp_path_factory):
    return load_unit(str(write_vendor_profile(tmp_path_factory.mktemp("hyundai"), hyundai())))


def mdps12(counter: int = 0, **flags) -> bytes:
    msg = published_message("hyundai_kia_generic.dbc", "MDPS12")
    values = {s.name: 0 for s in msg.signals}
    values.update({"CR_Mdps_StrColTq": 1024, "CF_Mdps_MsgCount2": counter % 256, **flags})
    return msg.encode(values, scaling=False)


def sas11(counter: int = 0) -> bytes:
    msg = published_message("hyundai_kia_generic.dbc", "SAS11")
    return msg.encode({**{s.name: 0 for s in msg.signals}, "MsgCount": counter % 16}, scaling=False)


@pytest.mark.parametrize("flags,state", [
    ({}, 1),
    ({"CF_Mdps_ToiUnavail": 1}, 3),
    ({"CF_Mdps_ToiFlt": 1}, 3),
    ({"CF_Mdps_ToiUnavail": 1, "CF_Mdps_ToiFlt": 1}, 3),
    ({"CF_Mdps_FailStat": 1}, 0),
    ({"CF_Mdps_FailStat": 1, "CF_Mdps_ToiFlt": 1}, 3),
    ({"CF_Mdps_ToiActive": 1, "CF_Mdps_Def": 1}, 1),  # signals the state is not made of
], ids=["ready", "ToiUnavail", "ToiFlt", "both", "FailStat: not ready", "fault over not ready", "others"])
def test_hyundais_mdps12_flags_decode_to_one_unit_state(hyundai_unit, flags, state):
    p = hyundai_unit.protocol
    assert (p.unit_state_ready, p.unit_state_fault) == ({1}, {3})
    values = decoded(steering_codec(p, "unit_state"), mdps12(**flags))
    assert values["unit_state"] == state and isinstance(values["unit_state"], int)
    assert values["driver_torque"] == pytest.approx(0.0)


@pytest.mark.parametrize("flag", ["CF_Mdps_ToiUnavail", "CF_Mdps_ToiFlt"])
def test_the_step_faults_on_each_of_hyundais_fault_flags(hyundai_unit, flag):
    rig = Rig(params=hyundai_unit.params)
    p = rig.protocol
    mdps, sas = steering_codec(p, "unit_state"), steering_codec(p, "wheel_angle")

    def frames(k, **flags):
        return [make_frame(mdps.frame_id, mdps12(k, **flags), 8, False),
                make_frame(sas.frame_id, sas11(k), sas.length, False)]

    run_until_active(rig, frames)
    c = rig.run(frames=[*frames(rig.cycle, **{flag: 1}), *rig.vehicle_frames()])
    assert (c.fault, c.sup_state) == (Fault.STEERING_UNIT_FAULT, State.FAULT)


def test_hyundais_failstat_inhibits_as_a_unit_not_ready(hyundai_unit):
    rig = Rig(params=hyundai_unit.params)
    p = rig.protocol
    mdps, sas = steering_codec(p, "unit_state"), steering_codec(p, "wheel_angle")
    rig.run_n(30, frames=None, steering=False)
    for k in range(30):
        c = rig.run(frames=[make_frame(mdps.frame_id, mdps12(k, CF_Mdps_FailStat=1), 8, False),
                            make_frame(sas.frame_id, sas11(k), sas.length, False), *rig.vehicle_frames()])
    assert (c.inhibit, c.fault) == (Inhibit.UNIT_NOT_READY, Fault.NONE)
    assert c.sup_state != State.ACTIVE


def test_the_emulated_unit_writes_each_combined_state_so_it_reads_back(hyundai_unit):
    """The emulated unit encodes the logical state (1 ready, 3 fault, 0 not ready) into the flags."""
    codec = steering_codec(hyundai_unit.protocol, "unit_state")
    msg = published_message("hyundai_kia_generic.dbc", "MDPS12")
    for state, flags in ((1, (0, 0, 0)), (3, (1, 0, 0)), (0, (0, 0, 1)), (2, (0, 0, 1))):
        values = [state if n == "unit_state" else 0.0 for n in codec.logical]
        data = codec.encode(values, 5)
        raw = msg.decode(data, decode_choices=False, scaling=False)
        assert (raw["CF_Mdps_ToiUnavail"], raw["CF_Mdps_ToiFlt"], raw["CF_Mdps_FailStat"]) == flags, state
        assert decoded(codec, data)["unit_state"] == (state if state != 2 else 0)


# ---------------------------------------------------------------------------
# (a) Subaru global: Steer_Error_1 (a Motorola bit) or Steer_Warning, no ready condition

def subaru() -> dict:
    profile = subaru_global_profile()
    profile.pop("unit_state")
    state = {"fault_if_any": {"Steering_Torque.Steer_Error_1": 1, "Steering_Torque.Steer_Warning": 1}}
    steering = {**profile["signals"]["steering"], "unit_state": state}
    return {**profile, "signals": {**profile["signals"], "steering": steering}}


def steering_torque(counter: int = 0, **flags) -> bytes:
    msg = published_message("generator/subaru/_subaru_global.dbc", "Steering_Torque")
    values = {**{s.name: 0 for s in msg.signals}, "COUNTER": counter % 16, **flags}
    data = bytearray(msg.encode(values, scaling=False))
    data[0] = subaru_published_checksum(msg.frame_id, bytes(data))
    return bytes(data)


@pytest.fixture(scope="module")
def subaru_unit(tmp_path_factory):
    return load_unit(str(write_vendor_profile(tmp_path_factory.mktemp("subaru"), subaru())))


def test_subarus_error_and_warning_decode_to_one_unit_state(subaru_unit):
    codec = subaru_unit.protocol.steering
    assert decoded(codec, steering_torque())["unit_state"] == 1
    assert decoded(codec, steering_torque(Steer_Error_1=1))["unit_state"] == 3
    assert decoded(codec, steering_torque(Steer_Warning=1))["unit_state"] == 3
    assert decoded(codec, steering_torque(Steer_Error_2=1))["unit_state"] == 1  # not one of the state's


@pytest.mark.parametrize("flag", ["Steer_Error_1", "Steer_Warning"])
def test_the_step_faults_on_each_of_subarus_fault_signals(subaru_unit, flag):
    rig = Rig(params=subaru_unit.params)
    codec = rig.protocol.steering

    def frames(k, **flags):
        return [make_frame(codec.frame_id, steering_torque(k, **flags), 8, False)]

    run_until_active(rig, frames)
    c = rig.run(frames=[*frames(rig.cycle, **{flag: 1}), *rig.vehicle_frames()])
    assert (c.fault, c.sup_state) == (Fault.STEERING_UNIT_FAULT, State.FAULT)


# ---------------------------------------------------------------------------
# (a) what a combined unit state refuses

@pytest.mark.parametrize("state,key,text", [
    ({"fault_if_any": {"MDPS12.CF_Mdps_ToiFlt": 2}}, "signals.steering.unit_state.fault_if_any.MDPS12.CF_Mdps_ToiFlt",
     "expected raw values CF_Mdps_ToiFlt holds (0 to 1), got 2"),
    ({"fault_if_any": {"MDPS12.CF_Mdps_ToiFlt": 1, "SAS11.MsgCount": 3}},
     "signals.steering.unit_state.fault_if_any.SAS11.MsgCount",
     "expected a signal of MDPS12, as the others (a unit state is read from signals of one message: each "
     "message is judged on its own), got 'SAS11.MsgCount'"),
    ({"fault_if_any": {"MDPS12.CF_Mdps_ToiFlt": [0, 1]}},
     "signals.steering.unit_state.fault_if_any.MDPS12.CF_Mdps_ToiFlt",
     "expected fault values that leave CF_Mdps_ToiFlt a value that is no fault, got [0, 1]"),
    ({"fault_if_any": {"MDPS12.CF_Mdps_ToiFlt": 1}, "ready_if_all": {"MDPS12.CF_Mdps_ToiFlt": 1}},
     "signals.steering.unit_state.ready_if_all.MDPS12.CF_Mdps_ToiFlt",
     "expected ready values of CF_Mdps_ToiFlt that are none of its fault values, got 1"),
    ({"fault_if_any": {}}, "signals.steering.unit_state.fault_if_any",
     "expected a mapping of 'Message.Signal' to a raw value or a list of them, got {}"),
    ({"fault_if_any": {"MDPS12.CF_Mdps_ToiFlt": 1}, "ready_when": {}}, "signals.steering.unit_state.ready_when",
     "expected fault_if_any or ready_if_all (a unit state from several signals), got 'ready_when'"),
    ({"fault_if_any": {"MDPS12.CF_Mdps_ToiFlt": "on"}},
     "signals.steering.unit_state.fault_if_any.MDPS12.CF_Mdps_ToiFlt",
     "expected an integer raw value, got 'on'"),
    ({"fault_if_any": {"MDPS12.Nope": 1}}, "signals.steering.unit_state.fault_if_any.MDPS12.Nope",
     "expected a signal of message MDPS12"),
], ids=["out of range", "two messages", "every value a fault", "ready and fault", "empty", "unknown key",
        "not a number", "unknown signal"])
def test_bad_combined_unit_states_name_the_key(tmp_path, state, key, text):
    e = refused(tmp_path, hyundai(state))
    assert e.key == key
    assert text in str(e)


def test_a_combined_state_is_the_steering_unit_states_only(tmp_path):
    profile = hyundai()
    profile["signals"]["steering"]["driver_torque"] = {"fault_if_any": {"MDPS12.CF_Mdps_ToiFlt": 1}}
    e = refused(tmp_path, profile)
    assert e.key == "signals.steering.driver_torque"
    assert "(fault_if_any and ready_if_all state the steering unit_state only)" in str(e)


def test_a_combined_state_has_no_unit_state_section_and_no_lifecycle(tmp_path):
    path = write_vendor_profile(tmp_path, {**hyundai(), "unit_state": {"ready": [0], "fault": [1]}})
    with pytest.raises(ConfigError) as e:
        load_profile(path)
    assert (e.value.file, e.value.key) == (str(path), "unit_state")
    assert "expected no unit_state section (signals.steering.unit_state combines several signals into ready 1, " \
           "fault 3, else not ready)" in str(e.value)
    path = write_vendor_profile(tmp_path, {**hyundai(), "lifecycle": {}})
    with pytest.raises(ConfigError) as e:
        load_profile(path)
    assert e.value.key == "lifecycle"


def test_an_inline_mapping_combines_against_the_configs_unit_states(tmp_path):
    """Without a profile, the combined state decodes to the config's first ready and fault
    values, and to the smallest value that is neither when not ready."""
    from hgs_runtime.protocol import ProtocolError, build_protocol

    pc = load_config().protocol  # the runtime's own messages beside the unit's (EMS20 has 0x200: left out)
    db = cantools.database.load_file(str(REPO / "dbc" / "hgs_eps.dbc"))
    db.messages.extend(published_message("hyundai_kia_generic.dbc", name) for name in ("MDPS12", "SAS11", "LKAS11"))
    signals = {**{g: v for g, v in pc.signals.items() if g in ("vehicle", "status")}, **hyundai()["signals"]}
    p = build_protocol(db, "hyundai", signals, pc.messages, unit_state_ready=(2, 5), unit_state_fault=(0, 7))
    codec = steering_codec(p, "unit_state")
    assert [decoded(codec, mdps12(**f))["unit_state"] for f in ({}, {"CF_Mdps_ToiFlt": 1}, {"CF_Mdps_FailStat": 1})] \
        == [2, 0, 1]
    with pytest.raises(ProtocolError) as e:
        build_protocol(db, "hyundai", signals, pc.messages, unit_state_ready=(1,), unit_state_fault=())
    assert e.value.key == "protocol.unit_state_fault"


# ---------------------------------------------------------------------------
# (b) a field written by the frame's enable: Hyundai CAN FD's LKA_SysIndReq

def hyundai_canfd(constants=None, enable: str = "LKAS.ActToiSta") -> dict:
    """The CAN FD family's signals (unitkit's), LKAS with no checksum and ``constants``
    (openpilot's LKA_SysIndReq and LKA_OptUsmSta by default), its enable ``enable`` (none: "")."""
    layout = hyundai_canfd_layout()
    command = dict(layout["signals"]["command"])
    if enable:
        command["enable"] = enable
    return {**layout, "runtime_ids": 0x300,
            "messages": {"LKAS": {"counter": "COUNTER", "checksum": "none",
                                  "constants": constants or HYUNDAI_CANFD_LKAS_CONSTANTS}},
            "signals": {**layout["signals"], "command": command}}


@pytest.fixture(scope="module")
def canfd_unit(tmp_path_factory):
    return load_unit(str(write_vendor_profile(tmp_path_factory.mktemp("canfd"), hyundai_canfd())))


def lkas() -> object:
    return published_message("generator/hyundai/_hyundai_canfd_common.dbc", "LKAS")


def test_the_step_writes_lka_sysindreq_by_the_frames_enable(canfd_unit):
    """Disabled frames (waiting for the unit) carry 1, enabled ones (ACTIVE) 2, read by cantools."""
    rig = Rig(params=canfd_unit.params)
    msg = lkas()
    waiting = rig.run(steering=False)
    raw = msg.decode(waiting.command, decode_choices=False, scaling=False)
    assert (waiting.enable, raw["ActToiSta"], raw["LKA_SysIndReq"], raw["LKA_OptUsmSta"]) == (False, 0, 1, 2)
    c = rig.activate()
    c = rig.run()
    raw = msg.decode(c.command, decode_choices=False, scaling=False)
    assert (c.enable, raw["ActToiSta"], raw["LKA_SysIndReq"], raw["LKA_OptUsmSta"]) == (True, 1, 2, 2)
    rig.vehicle.speed = 0.0  # low speed: guidance ramps out and the command is disabled again
    c = rig.run_until(lambda c: not c.enable, rig.cycles_in(5.0))
    raw = msg.decode(c.command, decode_choices=False, scaling=False)
    assert (raw["ActToiSta"], raw["LKA_SysIndReq"]) == (0, 1)


@pytest.mark.parametrize("enable", [False, True])
def test_encoded_command_frames_decode_back_with_cantools(canfd_unit, enable):
    payload, _ = canfd_unit.command_frames(1.5, enable, counter=7)
    raw = lkas().decode(payload, decode_choices=False, scaling=False)
    assert (raw["ActToiSta"], raw["LKA_SysIndReq"], raw["COUNTER"]) == (int(enable), 2 if enable else 1, 7)
    assert raw["StrTqReqVal"] == 1024 + 150
    assert canfd_unit.read_back(payload) == (pytest.approx(1.5), enable)


@pytest.mark.parametrize("act,ind,reads", [
    (0, 1, (False,)), (1, 2, (True,)), (0, 2, None), (1, 1, None), (0, 4, None)],
    ids=["disabled", "enabled", "indicator on, enable off", "indicator off, enable on", "another value"])
def test_the_indicator_never_enables_a_frame_the_checker_reads_disabled(canfd_unit, act, ind, reads):
    """The enable is ActToiSta alone; a frame whose LKA_SysIndReq is not the value of that enable
    is refused as a whole (RANGE), never read as enabled."""
    msg = lkas()
    values = {**{s.name: 0 for s in msg.signals}, "StrTqReqVal": 1024, "LKA_OptUsmSta": 2, "ActToiSta": act,
              "LKA_SysIndReq": ind}
    data = msg.encode(values, scaling=False)
    codec = canfd_unit.protocol.command
    reason, values_, _, _ = codec.check(data, len(data))
    if reads is None:
        assert reason is RejectReason.RANGE
    else:
        assert reason is RejectReason.NONE
        assert (bool(values_[codec.logical.index("enable")]),) == reads


@pytest.mark.parametrize("constants,enable,key,text", [
    ({"LKA_SysIndReq": {"enabled": 2}}, "LKAS.ActToiSta", "messages.LKAS.constants.LKA_SysIndReq",
     "expected an integer raw value or {disabled: RAW, enabled: RAW}, got {'enabled': 2}"),
    ({"LKA_SysIndReq": {"enabled": 2, "disabled": 1.5}}, "LKAS.ActToiSta",
     "messages.LKAS.constants.LKA_SysIndReq.disabled", "expected an integer raw value, got 1.5"),
    ({"LKA_SysIndReq": {"enabled": 2, "disabled": 1}}, "", "messages.LKAS.constants.LKA_SysIndReq",
     "expected a raw value (a field written by the enable is one of the message that carries the command's "
     "enable), got {disabled, enabled} in LKAS, which does not carry it"),
], ids=["one value", "not an integer", "no enable in the message"])
def test_bad_enable_written_constants_name_the_key(tmp_path, constants, enable, key, text):
    e = refused(tmp_path, hyundai_canfd(constants, enable))
    assert e.key == key
    assert str(e).endswith(text)


# ---------------------------------------------------------------------------
# (c) one logical signal as a sum of fields: Chrysler's STEERING_ANGLE + STEERING_ANGLE_HP

def chrysler(wheel_angle=None) -> dict:
    profile = chrysler_profile()
    steering = {**profile["signals"]["steering"],
                "wheel_angle": wheel_angle or {"sum_of": ["STEERING.STEERING_ANGLE", "STEERING.STEERING_ANGLE_HP"]}}
    return {**profile, "signals": {**profile["signals"], "steering": steering}}


@pytest.fixture(scope="module")
def chrysler_protocol(tmp_path_factory):
    return protocol_of(tmp_path_factory.mktemp("chrysler"), chrysler())


def steering_frame(angle_deg: float, hp_deg: float, counter: int = 0) -> bytes:
    msg = published_message("generator/chrysler/_stellantis_common.dbc", "STEERING")
    values = {**{s.name: 0 for s in msg.signals}, "STEERING_ANGLE": angle_deg, "STEERING_ANGLE_HP": hp_deg,
              "STEERING_RATE": 0, "COUNTER": counter}
    data = bytearray(msg.encode(values))
    data[7] = chrysler_published_checksum(bytes(data))
    return bytes(data)


@pytest.mark.parametrize("angle,hp", [(0.0, 0.0), (12.5, 0.3), (-90.0, -0.4), (-0.5, 0.2), (400.0, 0.1)])
def test_chryslers_wheel_angle_is_the_sum_of_both_fields(chrysler_protocol, angle, hp):
    codec = steering_codec(chrysler_protocol, "wheel_angle")
    assert codec.name == "STEERING"
    assert decoded(codec, steering_frame(angle, hp))["wheel_angle"] == pytest.approx((angle + hp) * DEG, abs=1e-12)


def test_the_emulated_unit_splits_the_angle_over_both_fields(chrysler_protocol):
    codec = steering_codec(chrysler_protocol, "wheel_angle")
    msg = published_message("generator/chrysler/_stellantis_common.dbc", "STEERING")
    for deg in (0.0, 12.34, -7.77, 100.06, -0.21):
        data = codec.encode([deg * DEG if n == "wheel_angle" else 0.0 for n in codec.logical], 3)
        phys = msg.decode(data, decode_choices=False)
        assert phys["STEERING_ANGLE"] + phys["STEERING_ANGLE_HP"] == pytest.approx(deg, abs=0.05 + 1e-9)
        assert -0.4 - 1e-9 <= phys["STEERING_ANGLE_HP"] <= 0.4 + 1e-9
        assert decoded(codec, data)["wheel_angle"] == pytest.approx(deg * DEG, abs=0.05 * DEG + 1e-12)


def test_a_sum_of_fields_is_refused_for_a_command_signal(tmp_path):
    profile = chrysler()
    profile["signals"]["command"]["torque_request"] = {"sum_of": ["LKAS_COMMAND.STEERING_TORQUE",
                                                                  "LKAS_COMMAND.LKAS_CONTROL_BIT"]}
    e = refused(tmp_path, profile)
    assert e.key == "signals.command.torque_request.sum_of"
    assert str(e).endswith("expected one 'Message.Signal' (a sum of fields is read from an incoming message; the "
                           "runtime writes each command signal into one field), got ['LKAS_COMMAND.STEERING_TORQUE', "
                           "'LKAS_COMMAND.LKAS_CONTROL_BIT']")


@pytest.mark.parametrize("mapping,key,text", [
    ({"sum_of": ["STEERING.STEERING_ANGLE"]}, "signals.steering.wheel_angle.sum_of",
     "expected a list of two or more 'Message.Signal' of one message, got ['STEERING.STEERING_ANGLE']"),
    ({"sum_of": "STEERING.STEERING_ANGLE"}, "signals.steering.wheel_angle.sum_of",
     "got 'STEERING.STEERING_ANGLE'"),
    ({"sum_of": ["STEERING.STEERING_ANGLE", "EPS_2.COLUMN_TORQUE"]}, "signals.steering.wheel_angle.sum_of[1]",
     "expected a signal of STEERING, as the others (a sum is of fields of one message: each message is judged on "
     "its own), got 'EPS_2.COLUMN_TORQUE'"),
    ({"sum_of": ["STEERING.STEERING_ANGLE", "STEERING.STEERING_ANGLE"]}, "signals.steering.wheel_angle.sum_of[1]",
     "expected a field not summed already"),
    ({"sum_of": ["STEERING.STEERING_ANGLE", "STEERING.STEERING_RATE"]}, "signals.steering.wheel_angle.sum_of[1]",
     "expected a angle unit"),
    ({"sum_of": ["STEERING.STEERING_ANGLE", "STEERING.STEERING_ANGLE_HP"], "factor": 2.0},
     "signals.steering.wheel_angle.factor", "expected nothing beside sum_of (each field is read with its DBC scale "
                                            "and unit), got 'factor'"),
], ids=["one field", "not a list", "two messages", "twice", "another dimension", "a factor"])
def test_bad_sums_name_the_key(tmp_path, mapping, key, text):
    e = refused(tmp_path, chrysler(mapping))
    assert e.key == key
    assert text in str(e)


# ---------------------------------------------------------------------------
# the emulated unit speaks every form: a lock-step run of each profile

@pytest.mark.parametrize("name", ["hyundai", "subaru", "canfd", "chrysler"])
def test_a_lockstep_run_of_each_profile_guides_and_faults_on_the_units_state(tmp_path, name):
    from hgs_runtime.sim.lockstep import simulate
    from hgs_runtime.sim.node import Injection

    profile = {"hyundai": hyundai, "subaru": subaru, "canfd": hyundai_canfd, "chrysler": chrysler}[name]()
    unit = load_unit(str(write_vendor_profile(tmp_path, profile)))
    fault_at = 3.0
    result = simulate(unit.params, unit.node(injections=[Injection("unit-fault", fault_at)]), duration_s=4.0)
    before = [r for r in result.records if r.t_s < fault_at]
    assert any(r.state == State.ACTIVE for r in before) and all(r.fault == Fault.NONE for r in before)
    faulted = {r.fault for r in result.records if r.t_s >= fault_at + 0.1}
    # the units whose state the profile maps fault; Hyundai CAN FD's profile maps none
    assert faulted == ({Fault.NONE} if name == "canfd" else {Fault.STEERING_UNIT_FAULT})


# ---------------------------------------------------------------------------
# hgs dbc shows each form

def test_hgs_dbc_shows_the_combined_state_the_written_field_and_the_sum(tmp_path, capsys):
    from clikit import hgs

    shown = {}
    for name, profile in (("hyundai", hyundai()), ("canfd", hyundai_canfd()), ("chrysler", chrysler())):
        folder = tmp_path / name
        folder.mkdir()
        assert hgs(["dbc", "--set", f"unit={write_vendor_profile(folder, profile)}"]) == 0
        shown[name] = capsys.readouterr().out
    assert "CF_Mdps_ToiUnavail|CF_Mdps_ToiFlt|CF_Mdps_FailStat" in shown["hyundai"]
    assert ("unit_state=3 (fault) if CF_Mdps_ToiUnavail=1 or CF_Mdps_ToiFlt=1, else 1 (ready) if "
            "CF_Mdps_FailStat=0, else 0") in shown["hyundai"]
    assert "LKA_SysIndReq=1 disabled, 2 enabled (by the frame's enable)" in shown["canfd"]
    assert "LKA_OptUsmSta=2 (constant)" in shown["canfd"]
    assert "STEERING_ANGLE+STEERING_ANGLE_HP" in shown["chrysler"]
    assert re.search(r"wheel_angle=STEERING_ANGLE\*0\.00872665-35\.7443 \+ STEERING_ANGLE_HP\*0\.00174533-0\.00698132",
                     shown["chrysler"])


def test_the_shipped_profiles_use_none_of_the_new_forms():
    """Their codecs stay the generated ones (and the golden trials bit for bit)."""
    for unit in ("reference", "sensodrive", "toyota-lka", "honda-lkas", "vw-hca"):
        p = load_unit(unit).protocol
        for m in p.messages():
            assert not any(m.sums) and not any(s is not None for s in m.states) and m.switched == (), (unit, m.name)
