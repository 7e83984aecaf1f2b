"""Vendor DBC loading: lenient files, dropped comments, merged files, strict mapped messages;
the shipped unit test DBCs; and the vendor's own published files where the opendbc package is
installed."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cantools
import pytest

from hgs_runtime.protocol import ProtocolError
from hgs_runtime.configuration.dbc_files import load_dbcs, signal_bits

REPO = Path(__file__).resolve().parents[1]
UNITS = REPO / "dbc" / "units"
KEY = "units.test.dbc"

HEADER = 'VERSION ""\n\nNS_ :\n    CM_\n    BA_\n\nBS_:\n\nBU_: A B\n\n'
STEER = """BO_ 288 STEER: 8 A
 SG_ Torque : 0|16@1- (1,0) [-32768|32767] "" B
 SG_ Angle : 16|16@1- (1,0) [-32768|32767] "" B
 SG_ Counter : 32|4@1+ (1,0) [0|15] "" B
 SG_ Checksum : 56|8@1+ (1,0) [0|255] "" B

"""
# two signals on bits 4..7 of an unrelated message: cantools' strict mode rejects the whole file
OVERLAP = """BO_ 1024 UNRELATED_HUD: 8 A
 SG_ Temp : 0|8@1+ (1,0) [0|255] "" B
 SG_ SetMe : 4|8@1+ (1,0) [0|255] "" B

"""
BEYOND = """BO_ 1025 SHORT: 2 A
 SG_ Wide : 8|16@1+ (1,0) [0|65535] "" B

"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_an_overlap_in_an_unrelated_message_does_not_reject_the_file(tmp_path):
    path = write(tmp_path, "vendor.dbc", HEADER + STEER + OVERLAP)
    with pytest.raises(Exception, match="overlapping"):
        cantools.database.load_file(str(path), strict=True)  # what a strict load does
    db, warnings = load_dbcs([path], ["STEER"], KEY)
    assert {m.name for m in db.messages} == {"STEER", "UNRELATED_HUD"}
    assert db.get_message_by_frame_id(0x120).get_signal_by_name("Angle").start == 16
    assert warnings == []
    assert {m.name for m in load_dbcs(str(path), ["STEER"], KEY)[0].messages} == {"STEER", "UNRELATED_HUD"}


def test_a_mapped_message_is_checked_strictly(tmp_path):
    path = write(tmp_path, "vendor.dbc", HEADER + STEER + OVERLAP + BEYOND)
    with pytest.raises(ProtocolError) as e:
        load_dbcs([path], ["STEER", "UNRELATED_HUD"], KEY)
    assert e.value.key == KEY
    assert str(e.value) == (f"message UNRELATED_HUD ({path}) with signals that do not overlap, "
                            "got Temp and SetMe overlapping")
    with pytest.raises(ProtocolError) as e:
        load_dbcs([path], ["SHORT"], KEY)
    assert str(e.value) == f"message SHORT ({path}) with every signal inside its 2 bytes, got signal Wide beyond them"


def test_a_big_endian_overlap_in_a_mapped_message(tmp_path):
    # Motorola signals: A is bits 7..0 of byte 0 and 7..4 of byte 1 (start 7, 12 bits); B starts at bit 12
    text = HEADER + """BO_ 300 MOTO: 4 A
 SG_ A : 7|12@0+ (1,0) [0|4095] "" B
 SG_ B : 12|4@0+ (1,0) [0|15] "" B
 SG_ C : 11|4@0+ (1,0) [0|15] "" B

"""
    path = write(tmp_path, "moto.dbc", text)
    with pytest.raises(ProtocolError, match="got A and B overlapping"):
        load_dbcs([path], ["MOTO"], KEY)
    ok = write(tmp_path, "moto_ok.dbc", text.replace(' SG_ B : 12|4@0+ (1,0) [0|15] "" B\n', ""))
    load_dbcs([ok], ["MOTO"], KEY)  # A ends at bit 12 of the sawtooth (byte 1, bit 4); C is bits 11..8


def test_a_range_beyond_the_signals_bits_is_warned_about(tmp_path):
    text = HEADER + """BO_ 740 LKA: 6 A
 SG_ TorqueCmd : 15|16@0- (1,0) [0|65535] "" B
 SG_ Angle : 31|16@0- (0.1,0) [-500|500] "" B
 SG_ Flag : 40|1@1+ (1,0) [0|255] "" B

"""
    path = write(tmp_path, "lka.dbc", text)
    _, warnings = load_dbcs([path], ["LKA"], KEY)
    assert warnings == [
        f"{path}: LKA.TorqueCmd: the DBC range [0|65535] reaches beyond what its 16 signed bits hold "
        "([-32768|32767])",
        f"{path}: LKA.Flag: the DBC range [0|255] reaches beyond what its 1 unsigned bit holds ([0|1])",
    ]  # a range narrower than the bits (Angle: +-500 of +-3276.8) is the DBC's to set
    assert load_dbcs([path], [], KEY)[1] == []  # only mapped messages are looked at


def test_signal_bits_of_both_byte_orders():
    db = cantools.database.load_string(HEADER + """BO_ 300 M: 8 A
 SG_ LE : 36|8@1+ (1,0) [0|255] "" B
 SG_ BE : 15|16@0- (1,0) [-32768|32767] "" B

""", database_format="dbc", strict=True)
    le, be = (db.get_message_by_name("M").get_signal_by_name(n) for n in ("LE", "BE"))
    assert signal_bits(le) == list(range(36, 44))
    # Motorola from bit 15 (byte 1's MSB) down through byte 1, on into byte 2 from bit 23 down
    assert signal_bits(be) == [15, 14, 13, 12, 11, 10, 9, 8, 23, 22, 21, 20, 19, 18, 17, 16]


def test_multiplexed_signals_may_share_bits(tmp_path):
    text = HEADER + """BO_ 301 MUX: 8 A
 SG_ Page M : 0|4@1+ (1,0) [0|15] "" B
 SG_ OnPage0 m0 : 8|16@1+ (1,0) [0|65535] "" B
 SG_ OnPage1 m1 : 8|16@1+ (1,0) [0|65535] "" B

"""
    load_dbcs([write(tmp_path, "mux.dbc", text)], ["MUX"], KEY)


def test_unparseable_comment_lines_are_dropped_with_a_warning(tmp_path):
    comments = ('CM_ "A file comment that is fine";\n'
                'CM_ SG_ 288 "a signal comment without the signal name";\n'
                'CM_ SG_ 288 Torque "a good one\nover two lines";\n'
                'CM_ 1024 "a message comment without BO_";\n'
                'CM_ BO_ 288 "a good message comment with an \\"escaped\\" quote";\n')
    path = write(tmp_path, "generated.dbc", HEADER + STEER + OVERLAP + comments)
    with pytest.raises(Exception, match="Invalid syntax"):
        cantools.database.load_file(str(path), strict=False)  # what cantools does with the file
    db, warnings = load_dbcs([path], ["STEER"], KEY)
    lines = (HEADER + STEER + OVERLAP).count("\n")
    assert warnings == [
        f'{path}:{lines + 2}: dropped a comment cantools cannot parse: CM_ SG_ 288 "a signal comment without the '
        f'signal name";',
        f'{path}:{lines + 5}: dropped a comment cantools cannot parse: CM_ 1024 "a message comment without BO_";',
    ]
    steer = db.get_message_by_name("STEER")
    assert steer.get_signal_by_name("Torque").comment == "a good one\nover two lines"
    assert steer.comment == 'a good message comment with an "escaped" quote'


def test_an_unflagged_29_bit_id_is_read_as_extended(tmp_path):
    text = HEADER + STEER + """BO_ 13274 HUD_A: 5 A
 SG_ Lanes : 0|1@1+ (1,0) [0|1] "" B

CM_ BO_ 13274 "a 29-bit id without the flag";
VAL_ 13274 Lanes 0 "none" 1 "solid" ;
"""
    path = write(tmp_path, "honda_like.dbc", text)
    db, warnings = load_dbcs([path], ["STEER"], KEY)
    hud = db.get_message_by_name("HUD_A")
    assert (hud.frame_id, hud.is_extended_frame, hud.comment) == (0x33DA, True, "a 29-bit id without the flag")
    assert hud.get_signal_by_name("Lanes").choices[1] == "solid"
    assert warnings == [f"{path}:{text[:text.index('BO_ 13274')].count(chr(10)) + 1}: frame id 0x33DA of HUD_A "
                        "is beyond 11 bits without the extended flag: read as a 29-bit id"]


def test_several_files_are_merged(tmp_path):
    vendor = write(tmp_path, "vendor.dbc", HEADER + STEER + OVERLAP)
    ours = write(tmp_path, "sim.dbc", HEADER + BEYOND)
    db, _ = load_dbcs([vendor, ours], ["STEER", "SHORT_OK"], KEY)
    assert {m.name for m in db.messages} == {"STEER", "UNRELATED_HUD", "SHORT"}
    # the same message, identical, in two files is kept once
    again = write(tmp_path, "again.dbc", HEADER + STEER)
    db, _ = load_dbcs([vendor, again], ["STEER"], KEY)
    assert [m.name for m in db.messages].count("STEER") == 1


def test_the_same_frame_id_in_two_files_names_both(tmp_path):
    vendor = write(tmp_path, "vendor.dbc", HEADER + STEER)
    other = write(tmp_path, "other.dbc", HEADER + STEER.replace("BO_ 288 STEER", "BO_ 288 SIM_POSE"))
    with pytest.raises(ProtocolError) as e:
        load_dbcs([vendor, other], ["STEER"], KEY)
    assert e.value.key == KEY + "[1]"
    assert str(e.value) == (f"one message per frame id across the DBC files (0x120 is STEER in {vendor}), "
                            f"got SIM_POSE (0x120) in {other}")
    renamed = write(tmp_path, "renamed.dbc", HEADER + STEER.replace("BO_ 288 STEER", "BO_ 289 STEER"))
    with pytest.raises(ProtocolError, match=r"one message per name across the DBC files \(STEER is STEER in "):
        load_dbcs([vendor, renamed], ["STEER"], KEY)


def test_opendbc_include_comments(tmp_path):
    write(tmp_path, "_common.dbc", STEER)
    main = write(tmp_path, "car.dbc", 'CM_ "IMPORT _common.dbc";\n' + HEADER + OVERLAP)
    db, _ = load_dbcs([main], ["STEER"], KEY)
    assert {m.name for m in db.messages} == {"STEER", "UNRELATED_HUD"}
    write(tmp_path, "_loop.dbc", 'CM_ "IMPORT _loop.dbc";\n' + STEER)
    loop = write(tmp_path, "loop.dbc", 'CM_ "IMPORT _loop.dbc";\n' + HEADER)
    with pytest.raises(ProtocolError, match="DBC include comments without a cycle, got loop.dbc -> _loop.dbc -> "
                                            "_loop.dbc"):
        load_dbcs([loop], [], KEY)


def test_unreadable_and_unparseable_files(tmp_path):
    with pytest.raises(ProtocolError) as e:
        load_dbcs([tmp_path / "missing.dbc"], [], KEY)
    assert (e.value.key, str(e.value)) == (KEY, f"a readable DBC file, got {tmp_path / 'missing.dbc'}: "
                                                "No such file or directory")
    bad = write(tmp_path, "bad.dbc", HEADER + "BO_ 12 BROKEN 8 A\n")
    with pytest.raises(ProtocolError, match=f"a DBC file cantools can parse, got {bad}: "):
        load_dbcs([bad], [], KEY)
    with pytest.raises(ProtocolError, match="one DBC file or a list of them, got an empty list"):
        load_dbcs([], [], KEY)


# ---------------------------------------------------------------------------
# the shipped unit test DBCs

UNIT_DBCS = {
    "sensodrive.dbc": {"SENSO_ModeRequest": (0x200, 8), "SENSO_Torque": (0x201, 8), "SENSO_State": (0x210, 8),
                       "SENSO_Measurement": (0x211, 8)},
    "toyota_lka.dbc": {"STEERING_LKA": (0x2E4, 5), "STEER_TORQUE_SENSOR": (0x260, 8), "EPS_STATUS": (0x262, 8)},
    "honda_lkas.dbc": {"STEERING_CONTROL": (0xE4, 5), "STEER_STATUS": (0x18F, 7), "STEERING_SENSORS": (0x14A, 8)},
    "vw_hca.dbc": {"HCA_01": (0x126, 8), "LH_EPS_03": (0x9F, 8)},
}


@pytest.mark.parametrize("name", sorted(UNIT_DBCS))
def test_unit_dbcs_load_strictly(name):
    db = cantools.database.load_file(str(UNITS / name), strict=True)
    assert {m.name: (m.frame_id, m.length) for m in db.messages} == UNIT_DBCS[name]
    assert all(not m.is_extended_frame for m in db.messages)
    again, warnings = load_dbcs([UNITS / name], list(UNIT_DBCS[name]), KEY)
    assert warnings == [] and len(again.messages) == len(db.messages)


def test_sensodrive_layout_from_the_issue():
    """Written from the unit's description: little-endian int16 torque, friction, damping, stiffness;
    an int32 angle, int16 rate and torque; the mode and state bytes."""
    db = cantools.database.load_file(str(UNITS / "sensodrive.dbc"), strict=True)
    torque = db.get_message_by_name("SENSO_Torque")
    assert torque.encode({"Torque": -1500, "Friction": 200, "Damping": 3, "Stiffness": 0}) == \
        bytes.fromhex("24FAC80003000000")  # -1500 = 0xFA24 little-endian
    meas = db.get_message_by_name("SENSO_Measurement")
    assert meas.decode(bytes.fromhex("10270000F6FF2C01")) == {"WheelAngle": 10000, "WheelRate": -10,
                                                              "MeasuredTorque": 300}
    mode = db.get_message_by_name("SENSO_ModeRequest")
    assert mode.encode({"ModeRequest": 0x14, "EndStopAngle": 450, "TorqueLimitInside": 20,
                        "TorqueLimitBeyond": 60}, scaling=False) == bytes.fromhex("14 00 C2 01 00 00 14 3C")
    state = db.get_message_by_name("SENSO_State")
    assert state.decode(b"\x18" + bytes(7), decode_choices=False) == {"State": 0x18}


# ---------------------------------------------------------------------------
# the vendors' published files, as the opendbc package ships them


def opendbc_dir() -> Path:
    spec = importlib.util.find_spec("opendbc")  # located, not imported: only its data files are used
    if spec is None or spec.origin is None:
        pytest.skip("the opendbc package is not installed")
    return Path(spec.origin).parent / "dbc"


# profile -> (the vendor file, relative to opendbc/dbc, and the messages the profile maps)
VENDOR = {
    "toyota_lka.dbc": ("generator/toyota/toyota_nodsu_pt.dbc", ["STEERING_LKA", "STEER_TORQUE_SENSOR", "EPS_STATUS"]),
    "honda_lkas.dbc": ("generator/honda/honda_civic_touring_2016_can.dbc",
                       ["STEERING_CONTROL", "STEER_STATUS", "STEERING_SENSORS"]),
    "vw_hca.dbc": ("vw_mqb.dbc", ["HCA_01", "LH_EPS_03"]),
}


def layout(message) -> tuple:
    return (message.frame_id, message.is_extended_frame, message.length,
            sorted((s.name, s.start, s.length, s.byte_order, s.is_signed) for s in message.signals))


@pytest.mark.parametrize("ours", sorted(VENDOR))
def test_unit_dbcs_have_the_vendors_layout(ours):
    """Every message of our test DBC has the vendor's id, length and signal positions."""
    vendor_file, mapped = VENDOR[ours]
    vendor, _ = load_dbcs([opendbc_dir() / vendor_file], mapped, KEY)
    test_db = cantools.database.load_file(str(UNITS / ours), strict=True)
    for message in test_db.messages:
        assert layout(message) == layout(vendor.get_message_by_name(message.name)), message.name


def _loads_plainly(path: Path, mapped: list[str]) -> bool:
    """Whether a plain strict cantools load gives every mapped message."""
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except Exception:
        return False
    return set(mapped) <= {m.name for m in db.messages}


PUBLISHED = [
    # file (relative to opendbc/dbc), mapped messages, the warnings' kinds
    ("generator/toyota/toyota_nodsu_pt.dbc", ["STEERING_LKA", "STEER_TORQUE_SENSOR", "EPS_STATUS"],
     ["range STEERING_LKA.STEER_TORQUE_CMD"]),
    ("generator/toyota/toyota_tnga_k_pt.dbc", ["STEERING_LKA", "STEER_TORQUE_SENSOR", "EPS_STATUS"],
     ["range STEERING_LKA.STEER_TORQUE_CMD"]),
    ("generator/honda/honda_civic_touring_2016_can.dbc", ["STEERING_CONTROL", "STEER_STATUS", "STEERING_SENSORS"],
     ["comment", "comment", "range STEER_STATUS.STEER_ANGLE_RATE"]),
    ("generator/honda/honda_civic_hatchback_ex_2017_can.dbc", ["STEERING_CONTROL", "STEER_STATUS",
                                                              "STEERING_SENSORS"],
     ["comment", "comment", "29-bit", "29-bit", "range STEER_STATUS.STEER_ANGLE_RATE"]),
    ("hyundai_kia_generic.dbc", ["LKAS11", "MDPS12", "SAS11"],
     ["comment", "comment", "range LKAS11.CR_Lkas_StrToqReq", "range MDPS12.CR_Mdps_StrColTq"]),
    ("generator/hyundai/hyundai_canfd.dbc", ["MDPS"], []),
    ("vw_mqb.dbc", ["HCA_01", "LH_EPS_03"], []),
]


def _kind(warning: str) -> str:
    if "dropped a comment" in warning:
        return "comment"
    if "29-bit" in warning:
        return "29-bit"
    if "the DBC range" in warning:
        return "range " + warning.split(": ")[1]
    return warning


@pytest.mark.parametrize("name,mapped,kinds", PUBLISHED, ids=[Path(p[0]).name for p in PUBLISHED])
def test_published_vendor_files_load_unmodified(name, mapped, kinds):
    path = opendbc_dir() / name
    assert not _loads_plainly(path, mapped)
    db, warnings = load_dbcs([path], mapped, KEY)
    names = {m.name for m in db.messages}
    assert set(mapped) <= names
    assert [_kind(w) for w in warnings] == kinds


@pytest.mark.parametrize("name,mapped", [
    ("generator/toyota/toyota_nodsu_pt.dbc", ["STEERING_LKA", "STEER_TORQUE_SENSOR", "EPS_STATUS"]),
    ("generator/honda/honda_civic_hatchback_ex_2017_can.dbc", ["STEERING_CONTROL", "STEER_STATUS",
                                                              "STEERING_SENSORS"]),
], ids=["toyota", "honda"])
def test_the_generated_form_loads_alike(tmp_path, name, mapped):
    """opendbc's repository also carries each file generated: its includes written out in front of it
    (the include comments replaced). That form loads to the same messages."""
    template = opendbc_dir() / name
    text = template.read_text(encoding="utf-8")
    includes = [line.split("IMPORT ")[1].split('"')[0] for line in text.splitlines() if 'CM_ "IMPORT ' in line]
    parts = ['CM_ "AUTOGENERATED FILE, DO NOT EDIT";\n']
    parts += [(template.parent / inc).read_text(encoding="utf-8") for inc in includes]
    parts.append("\n".join(line for line in text.splitlines() if 'CM_ "IMPORT ' not in line))
    generated = write(tmp_path, template.stem + "_generated.dbc", "\n".join(parts))
    from_template, _ = load_dbcs([template], mapped, KEY)
    from_generated, _ = load_dbcs([generated], mapped, KEY)
    assert sorted(layout(m) for m in from_generated.messages) == sorted(layout(m) for m in from_template.messages)


def test_a_vendor_file_and_the_reference_dbc_merge():
    """The runtime's own messages stay in its reference DBC, beside the vendor's unmodified file."""
    db, _ = load_dbcs([opendbc_dir() / "vw_mqb.dbc", REPO / "dbc" / "hgs_eps.dbc"], ["HCA_01", "EPS_Status"], KEY)
    assert {"HCA_01", "LH_EPS_03", "SIM_VehiclePose", "HGS_Status"} <= {m.name for m in db.messages}


def test_a_published_file_with_an_overlap_in_a_mapped_message_is_refused():
    path = opendbc_dir() / "generator/honda/honda_odyssey_twn_2018.dbc"
    with pytest.raises(ProtocolError, match=r"message STEER_STATUS \(.*honda_odyssey_twn_2018.dbc\) with signals "
                                            "that do not overlap, got STEER_STATUS and STEER_CONFIG_INDEX"):
        load_dbcs([path], ["STEER_STATUS"], KEY)
