"""What a profile states about its unit besides the layout: the kind of command it takes (a
torque; Nissan's LKAS takes an angle and is refused, as is a torque request mapped onto an angle
signal) and the bit rates of its bus (a bus config at another rate is refused, naming both)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hgs_runtime.configuration.params import load_protocol
from hgs_runtime.configuration.profiles import load_profile
from hgs_runtime.configuration.settings import load_config
from hgs_runtime.values import ConfigError

from unitkit import hyundai_canfd_layout, opendbc_file  # the CAN FD family's signals, shared with its battery

REPO = Path(__file__).resolve().parents[1]
ENVELOPE = {"max_torque_nm": 3.0, "max_rate_up_nm_per_s": 5.0, "max_rate_down_nm_per_s": 20.0,
            "min_ramp_in_s": 1.0, "min_ramp_out_s": 0.5, "max_step_nm": 0.25, "min_rate_hz": 20,
            "max_rate_hz": 200}
HEADER = 'VERSION ""\n\nNS_ :\n    CM_\n\nBS_:\n\nBU_: A B\n\n'


def write_profile(tmp_path: Path, profile: dict) -> Path:
    path = tmp_path / "unit.yaml"
    path.write_text(yaml.safe_dump({**profile, "envelope": ENVELOPE}, sort_keys=False), encoding="utf-8")
    return path


def protocol_of(tmp_path: Path, profile: dict, *more: str):
    return load_protocol(load_config(overrides=[f"unit={write_profile(tmp_path, profile)}", *more]))


def refused(tmp_path: Path, profile: dict, *more: str) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        protocol_of(tmp_path, profile, *more)
    return e.value


# ---------------------------------------------------------------------------
# the command kind


def nissan(torque_request) -> dict:
    return {"name": "nissan-leaf", "dbc": str(opendbc_file("generator/nissan/nissan_leaf_2018.dbc")),
            "signals": {"steering": {"driver_torque": "STEER_TORQUE_SENSOR.STEER_TORQUE_DRIVER",
                                     "wheel_angle": {"signal": "STEER_ANGLE_SENSOR.STEER_ANGLE",
                                                     "factor": -0.0017453292519943296}},
                        "command": {"torque_request": torque_request, "enable": "LKAS.LKA_ACTIVE"}}}


def test_nissans_angle_command_mapped_as_a_torque_is_refused(tmp_path):
    """The issue's case: LKAS.DESIRED_ANGLE has no DBC unit, so only its name tells."""
    e = refused(tmp_path, nissan({"signal": "LKAS.DESIRED_ANGLE", "factor": 0.01, "range": "none"}))
    assert (e.key, e.file) == ("signals.command.torque_request", str(tmp_path / "unit.yaml"))
    assert str(e).endswith("expected a torque signal for the torque request (the runtime commands a torque, not an "
                           "angle; if the signal is a torque, say so with unit: Nm), got LKAS.DESIRED_ANGLE, an angle "
                           "by its name")


def test_a_profile_that_states_an_angle_command_is_refused(tmp_path):
    profile = {**nissan("LKAS.MAX_TORQUE"), "command_kind": "angle"}
    with pytest.raises(ConfigError) as e:
        load_profile(write_profile(tmp_path, profile))
    assert e.value.key == "command_kind"
    assert str(e.value).endswith("expected torque (the runtime commands a torque; a unit that steers to a commanded "
                                 "angle cannot be driven by it), got 'angle'")
    profile["command_kind"] = "curvature"
    with pytest.raises(ConfigError, match=r"expected torque \(the runtime commands a torque; one of torque, angle\), "
                                          "got 'curvature'"):
        load_profile(write_profile(tmp_path, profile))


def test_a_torque_command_is_the_default_and_stated_in_the_shipped_profiles(tmp_path):
    profile = nissan("LKAS.MAX_TORQUE")  # a signal in N·m: taken
    assert load_profile(write_profile(tmp_path, profile)).command_kind == "torque"
    assert protocol_of(tmp_path, profile).command.name == "LKAS"
    for path in sorted((REPO / "config" / "units").glob("*.yaml")):
        assert yaml.safe_load(path.read_text(encoding="utf-8"))["command_kind"] == "torque", path.name


ANGLE_DBC = HEADER + """BO_ 288 STEER: 8 A
 SG_ Torque : 0|16@1- (0.01,0) [-327.68|327.67] "Nm" B
 SG_ Angle : 16|16@1- (0.1,0) [-3276.8|3276.7] "deg" B

BO_ 289 CMD: 8 B
 SG_ REQ : 0|16@1- (0.1,0) [-3276.8|3276.7] "deg" A
 SG_ SETPOINT : 16|16@1- (1,0) [-32768|32767] "" A
 SG_ LENKWINKEL_SOLL : 32|16@1- (1,0) [-32768|32767] "" A
 SG_ TQ : 48|16@1- (1,0) [-32768|32767] "" A

CM_ SG_ 289 SETPOINT "desired steering wheel angle, 0.1 deg per count";
"""


def synthetic(tmp_path: Path, torque_request) -> dict:
    dbc = tmp_path / "unit.dbc"
    dbc.write_text(ANGLE_DBC, encoding="utf-8")
    return {"name": "synthetic", "dbc": str(dbc),
            "signals": {"steering": {"driver_torque": "STEER.Torque", "wheel_angle": "STEER.Angle"},
                        "command": {"torque_request": torque_request}}}


@pytest.mark.parametrize("request_,evidence", [
    ({"signal": "CMD.REQ", "factor": 0.01}, "CMD.REQ, in 'deg', an angle unit"),
    ("CMD.REQ", "CMD.REQ, in 'deg', an angle unit"),
    ({"signal": "CMD.SETPOINT", "factor": 0.01}, "CMD.SETPOINT, an angle by its DBC comment ('desired steering "
                                                 "wheel angle, 0.1 deg...')"),
    ({"signal": "CMD.LENKWINKEL_SOLL", "factor": 0.01}, "CMD.LENKWINKEL_SOLL, an angle by its name"),
], ids=["unit", "unit without a factor", "comment", "name (German)"])
def test_a_torque_request_on_an_angle_signal_is_refused(tmp_path, request_, evidence):
    e = refused(tmp_path, synthetic(tmp_path, request_))
    assert e.key == "signals.command.torque_request"
    assert str(e).endswith(f", got {evidence}")


def test_a_torque_request_stated_in_a_torque_unit_is_taken(tmp_path):
    p = protocol_of(tmp_path, synthetic(tmp_path, {"signal": "CMD.SETPOINT", "factor": 0.01, "unit": "Nm"}))
    assert p.command.logical == ("torque_request",)
    assert protocol_of(tmp_path, synthetic(tmp_path, {"signal": "CMD.TQ", "factor": 0.01})).command.name == "CMD"
    # a unit that is no torque's does not count as saying so
    e = refused(tmp_path, synthetic(tmp_path, {"signal": "CMD.SETPOINT", "factor": 0.01, "unit": "deg"}))
    assert e.key == "signals.command.torque_request"


# ---------------------------------------------------------------------------
# the bus's bit rates


def test_the_shipped_sensodrive_profile_states_1_mbit_s():
    assert load_profile(REPO / "config" / "units" / "sensodrive.yaml").bitrate == 1_000_000
    assert load_profile(REPO / "config" / "units" / "reference.yaml").bitrate is None


def test_a_bus_config_at_another_bit_rate_is_refused_naming_both():
    """The README's example PCAN config is at 500 kbit/s; the SENSO-Wheel at 1 Mbit/s."""
    with pytest.raises(ConfigError) as e:
        load_config(REPO / "config" / "bus-pcan.yaml", overrides=["unit=sensodrive"])
    profile = REPO / "config" / "units" / "sensodrive.yaml"
    assert e.value.key == "bus.bitrate" and e.value.file.startswith(str(REPO / "config" / "bus-pcan.yaml"))
    assert str(e.value).endswith(f"expected 1000000 bit/s, the bit rate the steering unit's profile states "
                                 f"({profile}: bus.bitrate), got 500000")
    cfg = load_config(REPO / "config" / "bus-pcan.yaml", overrides=["unit=sensodrive", "bus.bitrate=1000000"])
    assert cfg.bus.bitrate == 1_000_000
    # unset (the interface's own, SocketCAN's ip link, the virtual bus): nothing to compare
    assert load_config(REPO / "config" / "bus-can0.yaml", overrides=["unit=sensodrive"]).bus.bitrate is None


def test_a_can_fd_data_bit_rate_is_compared_too(tmp_path):
    profile = {**nissan("LKAS.MAX_TORQUE"), "bus": {"bitrate": 500000, "data_bitrate": 2000000}}
    path = write_profile(tmp_path, profile)
    assert (load_profile(path).bitrate, load_profile(path).data_bitrate) == (500000, 2000000)
    with pytest.raises(ConfigError) as e:
        load_config(overrides=[f"unit={path}", "bus.fd=true", "bus.options={data_bitrate: 4000000}"])
    assert e.value.key == "bus.options.data_bitrate"
    assert str(e.value).endswith(f"expected 2000000 bit/s, the bit rate the steering unit's profile states ({path}: "
                                 "bus.data_bitrate), got 4000000")
    assert load_config(overrides=[f"unit={path}", "bus.options={data_bitrate: 2000000}", "bus.bitrate=500000"])


@pytest.mark.parametrize("bus,key,text", [
    ({"bitrate": 0}, "bus.bitrate", "got 0"),
    ({"bitrate": "1M"}, "bus.bitrate", "got '1M'"),
    ({"bitrate": 500000, "dbitrate": 2000000}, "bus.dbitrate", "dbitrate"),
    ([500000], "bus", "got [500000]"),
], ids=["zero", "a string", "an unknown key", "not a mapping"])
def test_bad_bus_sections(tmp_path, bus, key, text):
    with pytest.raises(ConfigError) as e:
        load_profile(write_profile(tmp_path, {**nissan("LKAS.MAX_TORQUE"), "bus": bus}))
    assert e.value.key == key
    assert text in str(e.value)


# ---------------------------------------------------------------------------
# the runtime's own ids, from a block the profile chooses


def hyundai_canfd(command: str = "LKAS", **more) -> dict:
    """Hyundai's CAN FD layout as published: its LKAS (the command) is on 0x50, HGS_Control's id;
    LFA (0x12A) carries the same request on the camera's side."""
    return {**hyundai_canfd_layout(command), **more}


def test_a_clash_with_the_units_ids_names_the_free_blocks(tmp_path):
    from hgs_runtime.configuration.startup import start_up

    path = write_profile(tmp_path, hyundai_canfd())
    with pytest.raises(ConfigError) as e:
        start_up(load_config(overrides=[f"unit={path}"]), simulated=True)
    assert (e.value.file, e.value.key) == (str(path), "runtime_dbc")
    assert str(e.value).endswith(
        "expected distinct arbitration ids for the mapped messages (11- and 29-bit alike); a profile's runtime_ids "
        "moves the runtime's own messages to a free block of 4 ids (0x010, 0x020, 0x030, 0x040, 0x060, 0x070, ... "
        "(126 free)), got 0x50 for LKAS and HGS_Control")


def test_check_config_warns_of_every_runtime_id_the_units_files_use(tmp_path, capsys):
    from clikit import hgs

    from hgs_runtime.configuration.profiles import id_clash_warnings

    path = write_profile(tmp_path, hyundai_canfd("LFA"))
    protocol = load_protocol(load_config(overrides=[f"unit={path}"]))
    clashes = id_clash_warnings(load_profile(path), protocol)
    assert [w.split(": set runtime_ids")[0] for w in clashes] == [
        f"{path}: the runtime's SIM_VehiclePose (0x200) has the id of ADRV_0x200 in the unit's DBC files",
        f"{path}: the runtime's SIM_VehicleMotion (0x201) has the id of RADAR_0x201 in the unit's DBC files",
        f"{path}: the runtime's HGS_Control (0x50) has the id of LKAS in the unit's DBC files"]
    free = clashes[0].split("a free block of 4 ids (")[1].rstrip(")")
    # the blocks named are free of every 11-bit id of the unit's file, mapped or not
    from hgs_runtime.configuration.dbc_files import load_dbcs

    db, _ = load_dbcs([opendbc_file("generator/hyundai/hyundai_canfd.dbc")], [], "dbc")
    theirs = {m.frame_id for m in db.messages if not m.is_extended_frame}
    for block in (int(b, 16) for b in free.split(", ")[:6]):
        assert not theirs & set(range(block, block + 4)), hex(block)
    # hgs check-config lists them with the profile's other warnings
    assert hgs(["check-config", "--set", f"unit={path}"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert [line for line in printed if "set runtime_ids to" in line] == [f"# warning: {w}" for w in clashes]


def test_runtime_ids_move_the_runtimes_own_messages(tmp_path):
    from hgs_runtime.configuration.profiles import id_clash_warnings
    from hgs_runtime.configuration.startup import start_up

    path = write_profile(tmp_path, hyundai_canfd(runtime_ids=0x300))
    boot = start_up(load_config(overrides=[f"unit={path}"]), simulated=True)
    p = boot.params.protocol
    assert {m.name: m.frame_id for m in (*p.vehicle, p.status, p.control)} == {
        "HGS_Control": 0x300, "SIM_VehiclePose": 0x301, "SIM_VehicleMotion": 0x302, "HGS_Status": 0x303}
    assert p.command.frame_id == 0x50
    assert id_clash_warnings(load_profile(path), p) == []
    # the reference profile, without runtime_ids, keeps the reference ids
    reference = load_protocol(load_config())
    assert (reference.control.frame_id, reference.vehicle[0].frame_id) == (0x50, 0x200)


@pytest.mark.parametrize("value,text", [
    (0x305, "expected a multiple of 0x10 (the first id of a block of 4), got 0x305"),
    (0x7FD, "got 2045"),
    ("0x300", "got '0x300'"),
], ids=["not a block start", "beyond 11 bits", "a string"])
def test_bad_runtime_ids(tmp_path, value, text):
    with pytest.raises(ConfigError) as e:
        load_profile(write_profile(tmp_path, hyundai_canfd(runtime_ids=value)))
    assert e.value.key == "runtime_ids"
    assert str(e.value).endswith(text)


def test_free_blocks_and_relocated_copies():
    from hgs_runtime.configuration.dbc_files import free_blocks, load_dbc, relocated

    blocks = free_blocks({0x10, 0x23, 0x7F3})
    assert blocks[:2] == [0x30, 0x40] and blocks[-1] == 0x7E0 and 0x10 not in blocks and 0x20 not in blocks
    assert free_blocks(range(0x800)) == []
    assert free_blocks(set(), size=16)[-1] == 0x7F0
    own = load_dbc(str(REPO / "dbc" / "hgs_eps.dbc")).messages
    moved = relocated(own, 0x700)
    assert {m.name: m.frame_id for m in moved} == {
        "HGS_Control": 0x700, "HGS_TorqueCommand": 0x100, "EPS_Status": 0x110, "SIM_VehiclePose": 0x701,
        "SIM_VehicleMotion": 0x702, "HGS_Status": 0x703}
    assert {m.name: m.frame_id for m in own}["HGS_Control"] == 0x50  # the loaded ones untouched
    assert relocated(own, None) == list(own)
