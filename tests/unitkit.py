"""Steering-unit profiles as the tests use them: one shipped profile loaded once, its command
frames built and read back (by the runtime's codecs and, independently, by cantools on the
unit's own DBC), frames damaged on purpose, a few cycles of the step.

Usage::

    from unitkit import shipped_unit, step_frames

    u = shipped_unit("toyota-lka")             # config/default.yaml with --set unit=toyota-lka (cached)
    u.cfg, u.params, u.profile, u.boot   # the config, step parameters, profile, start-up bundle
    node = u.node()                      # a fresh emulated unit + plant + driver on the course start
    payload, extras = u.command_frames(1.5, True)      # as the command phase encodes them
    raw = u.dbc_raw(payload, extras)     # {message: {signal: raw count}} decoded by cantools
    u.raw_torque(raw)                    # the torque request's signed raw count

Profiles written on opendbc's vendor files as published (the ``opendbc`` package, a dev
dependency; a test that needs one is skipped without it), shared by the vendor tests::

    gm_profile(), chrysler_profile(), hyundai_can_profile(), subaru_global_profile(),
    hyundai_canfd_profile(), mazda_profile()   # each with its published checksum worked out here
    with_periods(chrysler_profile(), {"EPS_2": 0.01})    # the messages' declared period_s added
    write_vendor_profile(tmp_path, profile)              # as a profile file, with VENDOR_ENVELOPE

Nothing here is cached but the loaded profiles (immutable) and the vendor databases: every
node, state and frame is built fresh per call.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Callable

import cantools
import pytest
import yaml

from hgs_runtime.configuration.settings import Config, load_config
from hgs_runtime.configuration.startup import StartUp, start_up
from hgs_runtime.core.command import encode_command, encode_extras, read_back
from hgs_runtime.core.frames import make_frame
from hgs_runtime.core.step import CycleInputs, initial_state, step
from hgs_runtime.sim.node import build_node

REPO = Path(__file__).resolve().parents[1]
UNITS = REPO / "config" / "units"


@dataclass(frozen=True)
class Unit:
    """A shipped profile loaded as ``hgs --set unit=NAME`` loads it."""

    name: str
    cfg: Config
    boot: StartUp  # simulated: the plant and driver files read too

    @property
    def params(self):
        return self.boot.params

    @property
    def profile(self):
        return self.boot.profile

    @property
    def protocol(self):
        return self.boot.params.protocol

    @property
    def layout(self):
        """The command phase's layout (torque, enable or mode request, further messages)."""
        return self.boot.params.tables.command

    @property
    def envelope(self):
        """The envelope the step's checker holds every command to."""
        return self.boot.params.config.command.envelope

    @property
    def torque_field(self):
        c = self.protocol.command
        return c.fields[c.logical.index("torque_request")]

    @property
    def command_codecs(self) -> tuple:
        p = self.protocol
        return (p.command, *p.command_extra)

    @property
    def unit_codecs(self) -> tuple:
        """Every message of the unit's side: steering, then command."""
        return (*self.protocol.steering_parts, *self.command_codecs)

    def node(self, **kwargs):
        """A fresh plant node (emulated unit, vehicle, driver) of this profile."""
        return build_node(self.boot, **kwargs)

    @cached_property
    def db(self):
        """The unit's own DBC file(s), as cantools reads them (no runtime code involved)."""
        return vendor_db(self.profile.dbc)

    def command_frames(self, torque: float, enable: bool, counter: int = 0) -> tuple[bytes, tuple]:
        """The command payload and the further messages' payloads, as the command phase writes
        them (a unit with a lifecycle: enabled is its switch-on request, disabled its idle one)."""
        request = self.layout.mode_on if enable and self.layout.mode_on >= 0 else -1
        return (encode_command(self.layout, torque, enable, counter, request),
                encode_extras(self.layout, enable, counter, request) if self.layout.extras else ())

    def read_back(self, payload: bytes, extras: tuple = ()) -> tuple[float, bool]:
        """(torque, enable) as the runtime's checker reads the frames back."""
        return read_back(self.layout, payload, extras)

    def dbc_raw(self, payload: bytes, extras: tuple = ()) -> dict:
        """{message name: {signal: raw count}} of the command frames, decoded by cantools."""
        out = {}
        for codec, data in zip(self.command_codecs, (payload, *extras)):
            msg = self.db.get_message_by_frame_id(codec.frame_id)
            out[codec.name] = msg.decode(data, decode_choices=False, scaling=False)
        return out

    def raw_torque(self, raw: dict) -> int:
        """The torque request's signed raw count in cantools' decoding (a sign-magnitude pair
        combined: the sign signal's 1 is negative)."""
        c = self.protocol.command
        i = c.logical.index("torque_request")
        value = raw[c.name][c.fields[i].name]
        sign = c.signs[i] if c.signs else ""
        return -value if sign and raw[c.name][sign] else value


@lru_cache(maxsize=None)
def shipped_unit(name: str) -> Unit:
    """The shipped profile ``name`` on config/default.yaml (loaded once; the bundle is immutable)."""
    return load_unit(name)


def load_unit(name: str, *more: str) -> Unit:
    """Profile ``name`` (a shipped name or a path) with further ``--set`` overrides, loaded afresh."""
    cfg = load_config(overrides=[f"unit={name}", *more])
    return Unit(name, cfg, start_up(cfg, simulated=True))


def params_of(name: str, *more: str):
    """(config, step parameters) of profile ``name`` with further overrides, loaded afresh."""
    u = load_unit(name, *more)
    return u.cfg, u.params


@lru_cache(maxsize=None)
def vendor_db(paths: tuple[str, ...]):
    db = cantools.database.Database()
    for path in paths:
        db.add_dbc_file(path)
    return db


# ---------------------------------------------------------------------------
# frames damaged on purpose, a few cycles of the step


def flip_field(data: bytes, field, length: int, bits: int = 1) -> bytes:
    """``data`` with ``bits`` XORed into ``field`` (a checksum's lowest bit, by default)."""
    le = int.from_bytes(data, "little")
    placed, big = field.place(bits)
    if big:
        placed = int.from_bytes(placed.to_bytes(length, "big"), "little")
    return (le ^ placed).to_bytes(length, "little")


def replaced(frames: list, frame_id: int, new: Callable) -> list:
    """``frames`` with the one of ``frame_id`` replaced by ``new(frame)``."""
    return [new(f) if f.arbitration_id == frame_id else f for f in frames]


def with_data(frame, data: bytes):
    return make_frame(frame.arbitration_id, data, frame.dlc, frame.is_extended_id, frame.timestamp)


def step_frames(params, frames: Callable[[int], list], cycles: int = 1):
    """``cycles`` cycles of the step from its initial state, cycle k given ``frames(k)``: the
    final state and each cycle's (outputs, record)."""
    state = initial_state(params)
    outs = []
    for k in range(cycles):
        state, out, rec = step(params, state, CycleInputs(k, frames(k)), k * params.period)
        outs.append((out, rec))
    return state, outs


# ---------------------------------------------------------------------------
# profiles on opendbc's vendor files, as published

# an envelope for the vendor profiles' tests (the factors of their raw counts are assumed)
VENDOR_ENVELOPE = {"max_torque_nm": 3.0, "max_rate_up_nm_per_s": 5.0, "max_rate_down_nm_per_s": 20.0,
                   "min_ramp_in_s": 1.0, "min_ramp_out_s": 0.5, "max_step_nm": 0.25, "min_rate_hz": 20,
                   "max_rate_hz": 200}
DEG = math.pi / 180.0


def opendbc_file(name: str) -> Path:
    """A file of opendbc's ``dbc`` folder (the test is skipped when the package is not installed)."""
    spec = importlib.util.find_spec("opendbc")  # located, not imported: only its data files are used
    if spec is None or spec.origin is None:
        pytest.skip("the opendbc package is not installed")
    return Path(spec.origin).parent / "dbc" / name


def write_vendor_profile(tmp_path: Path, profile: dict, name: str = "unit.yaml") -> Path:
    """``profile`` as a profile file in ``tmp_path``, with :data:`VENDOR_ENVELOPE`."""
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"envelope": VENDOR_ENVELOPE, **profile}, sort_keys=False), encoding="utf-8")
    return path


def with_periods(profile: dict, periods: dict) -> dict:
    """``profile`` with each named message's ``period_s`` (s) declared (its other entries kept)."""
    messages = {name: dict(entry) for name, entry in profile.get("messages", {}).items()}
    for name, period in periods.items():
        messages[name] = {**messages.get(name, {}), "period_s": period}
    return {**profile, "messages": messages}


GM_FILE = "generator/gm/gm_global_a_powertrain.dbc"
GM_CHECKSUM = {"signal": "LKASteeringCmdChecksum", "scheme": "values12", "constant": 0x1000,
               "terms": [{"signal": "LKASteeringCmdActive", "weight": -2048}, {"signal": "LKASteeringCmd", "weight": -1},
                         {"signal": "RollingCounter", "weight": -1}]}


def gm_profile(checksum: dict = GM_CHECKSUM) -> dict:
    return {
        "name": "gm-global-a", "dbc": str(opendbc_file(GM_FILE)),
        "messages": {"ASCMLKASteeringCmd": {"counter": "RollingCounter", "checksum": checksum}},
        "signals": {
            "steering": {"driver_torque": "PSCMStatus.LKADriverAppldTrq",
                         "wheel_angle": "PSCMSteeringAngle.SteeringWheelAngle",
                         "unit_state": "PSCMStatus.LKATorqueDeliveredStatus"},
            # raw counts without a published N·m figure: 0.01 N·m per count assumed for the test
            "command": {"torque_request": {"signal": "ASCMLKASteeringCmd.LKASteeringCmd", "factor": 0.01,
                                           "range": "none"},
                        "enable": "ASCMLKASteeringCmd.LKASteeringCmdActive"}},
        "unit_state": {"ready": [0], "active": [1], "fault": [3]},
    }


def gm_published_checksum(active: int, torque: int, counter: int) -> int:
    """openpilot's GM steering command checksum, as published."""
    return (0x1000 - (active << 11) - (torque & 0x7FF) - counter) & 0xFFF


CHRYSLER_CRC = {"scheme": "crc8", "poly": 0x1D, "init": 0xFF, "xor_out": 0xFF, "bytes": [0, -2]}


def chrysler_profile() -> dict:
    crc = {"signal": "CHECKSUM", **CHRYSLER_CRC}
    return {
        "name": "chrysler-pacifica", "dbc": str(opendbc_file("generator/chrysler/chrysler_pacifica_2017_hybrid.dbc")),
        "messages": {"LKAS_COMMAND": {"counter": "COUNTER", "checksum": crc},
                     "EPS_2": {"counter": "COUNTER", "checksum": crc},
                     "STEERING": {"counter": "COUNTER", "checksum": crc}},
        "signals": {
            "steering": {"driver_torque": {"signal": "EPS_2.COLUMN_TORQUE", "factor": 0.01, "offset": -10.24},
                         "wheel_angle": "STEERING.STEERING_ANGLE", "unit_state": "EPS_2.LKAS_STATE"},
            "command": {"torque_request": {"signal": "LKAS_COMMAND.STEERING_TORQUE", "factor": 0.01,
                                           "offset": -10.24, "range": "none"},
                        "enable": "LKAS_COMMAND.LKAS_CONTROL_BIT"}},
        "unit_state": {"ready": [1], "active": [1], "fault": [4]},
    }


def chrysler_published_checksum(data: bytes) -> int:
    """openpilot's Chrysler checksum, bit by bit as published, over every byte but the last."""
    checksum = 0xFF
    for curr in data[:-1]:
        shift = 0x80
        for _ in range(8):
            bit_sum = curr & shift
            temp_chk = checksum & 0x80
            if bit_sum:
                bit_sum = 1 if temp_chk else 0x1C
                checksum = (checksum << 1) & 0xFF
                temp_chk = checksum | 1
                bit_sum ^= temp_chk
            else:
                if temp_chk:
                    bit_sum = 0x1D
                checksum = (checksum << 1) & 0xFF
                bit_sum ^= checksum
            checksum = bit_sum
            shift >>= 1
    return ~checksum & 0xFF


def hyundai_can_profile() -> dict:
    """Hyundai/Kia on CAN (``hyundai_kia_generic.dbc``): driver torque and fault flag in MDPS12,
    the wheel angle in SAS11, the command in LKAS11 with its sum of bytes 0–5 and 7 (openpilot's
    checksum for the cars it does not list as CRC-8 or 6-byte; MDPS12's and SAS11's checksums are
    unpublished, openpilot ignores them). Signs as openpilot reads them (positive to the left)."""
    return {
        "name": "hyundai-can", "dbc": str(opendbc_file("hyundai_kia_generic.dbc")),
        "messages": {"LKAS11": {"counter": "CF_Lkas_MsgCount",
                                "checksum": {"signal": "CF_Lkas_Chksum", "scheme": "sum8", "skip_bytes": [6]}},
                     "MDPS12": {"counter": "CF_Mdps_MsgCount2", "checksum": "none"},
                     "SAS11": {"counter": "MsgCount", "checksum": "none"}},
        "signals": {
            # raw counts without a published N·m figure: 0.01 N·m per count assumed for the test
            "steering": {"driver_torque": {"signal": "MDPS12.CR_Mdps_StrColTq", "factor": 0.01, "offset": -10.24},
                         "wheel_angle": {"signal": "SAS11.SAS_Angle", "factor": 0.1 * DEG},
                         "unit_state": "MDPS12.CF_Mdps_ToiFlt"},
            "command": {"torque_request": {"signal": "LKAS11.CR_Lkas_StrToqReq", "factor": 0.01, "offset": -10.24,
                                           "range": "none"},
                        "enable": "LKAS11.CF_Lkas_ActToi"}},
        "unit_state": {"ready": [0], "fault": [1]},
    }


def hyundai_published_checksum(data: bytes) -> int:
    """openpilot's LKAS11 checksum for the cars of neither its CRC-8 nor its 6-byte list: the sum
    of bytes 0 to 5 and 7."""
    return (sum(data[:6]) + data[7]) % 256


def subaru_global_profile() -> dict:
    """Subaru global (``subaru_global_2017.dbc``): torque, angle and the EPS error in
    Steering_Torque, the command in ES_LKAS; both with Subaru's checksum (the id's two bytes plus
    every data byte after the checksum's). The vendor file's factors are negative (positive to the
    left, as openpilot reads them): the SI factors keep that sign."""
    subaru_sum = {"signal": "CHECKSUM", "scheme": "sum8", "include_id": True, "bytes": [1, -1]}
    return {
        "name": "subaru-global", "dbc": str(opendbc_file("generator/subaru/subaru_global_2017.dbc")),
        "messages": {"ES_LKAS": {"counter": "COUNTER", "checksum": subaru_sum, "constants": {"SET_1": 1}},
                     "Steering_Torque": {"counter": "COUNTER", "checksum": subaru_sum}},
        "signals": {
            # raw counts without a published N·m figure: 0.01 N·m (sensor), 0.001 N·m (command) assumed
            "steering": {"driver_torque": {"signal": "Steering_Torque.Steer_Torque_Sensor", "factor": -0.01},
                         "wheel_angle": {"signal": "Steering_Torque.Steering_Angle", "factor": -0.0217 * DEG},
                         "unit_state": "Steering_Torque.Steer_Error_1"},
            "command": {"torque_request": {"signal": "ES_LKAS.LKAS_Output", "factor": -0.001, "range": "none"},
                        "enable": "ES_LKAS.LKAS_Request"}},
        "unit_state": {"ready": [0], "fault": [1]},
    }


def subaru_published_checksum(frame_id: int, data: bytes) -> int:
    """openpilot's Subaru checksum: the id's low and high byte plus every byte after the first."""
    return ((frame_id & 0xFF) + (frame_id >> 8) + sum(data[1:])) & 0xFF


HYUNDAI_CANFD_FILE = "generator/hyundai/hyundai_canfd.dbc"
# LKAS's fields openpilot writes by the enable of the frame (2 enabled, 1 not) and as a constant
HYUNDAI_CANFD_LKAS_CONSTANTS = {"LKA_SysIndReq": {"disabled": 1, "enabled": 2}, "LKA_OptUsmSta": 2}


def hyundai_canfd_layout(command: str = "LKAS") -> dict:
    """Hyundai/Kia CAN FD's signals on ``hyundai_canfd.dbc`` (driver torque and wheel angle in
    MDPS, the torque request in ``command``: LKAS on 0x50, the runtime's own HGS_Control id, or
    LFA on 0x12A); no message entries, no runtime_ids."""
    return {"name": "hyundai-canfd", "dbc": str(opendbc_file(HYUNDAI_CANFD_FILE)),
            "signals": {"steering": {"driver_torque": {"signal": "MDPS.MDPS_StrTqSnsrVal", "factor": 0.01,
                                                       "offset": -40.95, "range": "none"},
                                     "wheel_angle": "MDPS.MDPS_EstStrAnglVal"},
                        "command": {"torque_request": {"signal": f"{command}.StrTqReqVal", "factor": 0.01,
                                                       "offset": -10.24, "range": "none"}}}}


def hyundai_canfd_crc(xor_out: int) -> dict:
    """openpilot's CAN FD checksum as a scheme: CRC-16 (poly 0x1021, init 0) over bytes 2 to the
    end, then the id's two bytes little-endian, XORed with ``xor_out`` (0x819D for a 24-byte frame,
    0x9F5B for 32 bytes, none for 16)."""
    return {"signal": "CHECKSUM", "scheme": "crc16", "poly": 0x1021, "bytes": [2, -1], "include_id": "after",
            "xor_out": xor_out}


def hyundai_canfd_profile() -> dict:
    """Hyundai/Kia CAN FD as openpilot steers an LKA-steering car: LKAS (16 bytes) the command,
    its enable ActToiSta and LKA_SysIndReq written by it, MDPS (24 bytes) the steering message with
    the torque fault MDPS_LkaFailSta (openpilot's temporary steering fault: any value but 0); both
    with their COUNTER byte and the published CRC-16. LKAS's 0x50 is HGS_Control's id: the
    runtime's own messages move to 0x300."""
    layout = hyundai_canfd_layout()
    return {**layout, "runtime_ids": 0x300,
            "messages": {"LKAS": {"counter": "COUNTER", "checksum": hyundai_canfd_crc(0),
                                  "constants": HYUNDAI_CANFD_LKAS_CONSTANTS},
                         "MDPS": {"counter": "COUNTER", "checksum": hyundai_canfd_crc(0x819D)}},
            "signals": {"steering": {**layout["signals"]["steering"], "unit_state": "MDPS.MDPS_LkaFailSta"},
                        "command": {**layout["signals"]["command"], "enable": "LKAS.ActToiSta"}},
            "unit_state": {"ready": [0], "fault": [1, 2, 3]}}


def hyundai_canfd_published_checksum(frame_id: int, data: bytes) -> int:
    """openpilot's CAN FD checksum, bit by bit as published: CRC-16 of poly 0x1021 from 0 over
    bytes 2 to the end and the address's low and high byte, XORed with 0x819D (24 bytes) or 0x9F5B
    (32 bytes)."""
    crc = 0
    for byte in (*data[2:], frame_id & 0xFF, (frame_id >> 8) & 0xFF):
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc ^ {24: 0x819D, 32: 0x9F5B}.get(len(data), 0)


MAZDA_FILE = "mazda_2017.dbc"
MAZDA_TERMS = [
    {"signal": "CTR", "weight": -1},
    {"signal": "LKAS_REQUEST", "bits": [8, 11], "weight": -1},  # hi
    {"signal": "LKAS_REQUEST", "bits": [0, 7], "weight": -1},  # lo
    {"signal": "LINE_NOT_VISIBLE", "weight": -8}, {"signal": "ERR_BIT_1", "weight": -1},
    {"signal": "LDW", "weight": -128}, {"signal": "ERR_BIT_2", "weight": -16}, {"signal": "BIT_1", "weight": -32},
    {"signal": "STEERING_ANGLE", "bits": [10, 11], "weight": -1},  # ahi
    {"signal": "STEERING_ANGLE", "bits": [6, 9], "weight": -1},  # amd, its nibbles swapped
    {"signal": "STEERING_ANGLE", "bits": [2, 5], "weight": -16},
    {"signal": "STEERING_ANGLE", "bits": [0, 1], "weight": -4},  # alo
    {"signal": "ANGLE_ENABLED", "weight": -1},
]
# openpilot sends the angle field as 0 (raw 2048) and BIT_1 as the camera's
MAZDA_CONSTANTS = {"STEERING_ANGLE": 2048, "ANGLE_ENABLED": 0, "BIT_1": 1}


def mazda_profile(constants: dict = MAZDA_CONSTANTS, factor: float = 0.001) -> dict:
    """Mazda 2017 (``mazda_2017.dbc``): the driver torque in STEER_TORQUE, the wheel angle in
    STEER, the unit's state STEER_RATE's LKAS_BLOCK (openpilot's), the command in CAM_LKAS (no
    enable: openpilot's request is the torque alone) with openpilot's checksum over its signal
    values, the fields it does not cover held at ``constants``. The request's raw counts have no
    published N·m figure: ``factor`` N·m per count assumed (0.002 covers the vendor envelope's 3 N·m).
    """
    return {
        "name": "mazda-2017", "dbc": str(opendbc_file(MAZDA_FILE)),
        "messages": {"CAM_LKAS": {"counter": "CTR",
                                  "checksum": {"signal": "CHKSUM", "scheme": "values8", "constant": 249,
                                               "terms": MAZDA_TERMS},
                                  "constants": dict(constants)}},
        "signals": {
            # openpilot's driver torque is the raw byte less 127; 0.02 N·m per count assumed
            "steering": {"driver_torque": {"signal": "STEER_TORQUE.STEER_TORQUE_SENSOR", "factor": 0.02,
                                           "offset": -127 * 0.02, "range": "none"},
                         "wheel_angle": "STEER.STEER_ANGLE",
                         # openpilot's "LKAS blocked" (low speed or hands off): 1 not ready
                         "unit_state": "STEER_RATE.LKAS_BLOCK"},
            "command": {"torque_request": {"signal": "CAM_LKAS.LKAS_REQUEST", "factor": factor,
                                           "offset": -2048 * factor, "range": "none"}}},
        "unit_state": {"ready": [0]},
    }


def mazda_published_checksum(ctr: int, steer: int, lnv: int, er1: int, ldw: int, er2: int, b1: int,
                             angle: int, b2: int) -> int:
    """openpilot's Mazda CAM_LKAS checksum, as published (``steer`` and ``angle`` the raw fields,
    the request and the angle plus 2048)."""
    hi, lo = steer >> 8, steer & 0xFF
    ahi = angle >> 10
    amd = (angle & 0x3FF) >> 2
    amd = (amd >> 4) | ((amd & 0xF) << 4)
    alo = (angle & 0x3) << 2
    csum = 249 - ctr - hi - lo - (lnv << 3) - er1 - (ldw << 7) - (er2 << 4) - (b1 << 5)
    csum = csum - ahi - amd - alo - b2
    if ahi == 1:
        csum = csum + 15
    if csum < 0:
        csum = csum + 512 if csum < -256 else csum + 256
    return csum % 256
