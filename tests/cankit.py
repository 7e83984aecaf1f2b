"""Frames of the reference protocol read and written independently of the runtime's codecs:
cantools on the published DBC (dbc/hgs_eps.dbc) and a bitwise CRC-8 SAE J1850 written here
from its parameters (polynomial 0x1D, initial value 0xFF, final XOR 0xFF; check value 0x4B
for "123456789") over the identifier (2 bytes little-endian for an 11-bit id) and the payload
with the CRC byte cleared; and a read log written back as BLF, frame by frame (edited or not)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import can
import cantools

DBC = Path(__file__).resolve().parents[1] / "dbc" / "hgs_eps.dbc"
CMD_ID, STATUS_ID = 0x100, 0x310


def crc8_sae_j1850(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


@lru_cache(maxsize=None)
def database(path: str = str(DBC)):
    return cantools.database.load_file(path)


def frame_crc(frame_id: int, payload: bytes, crc_byte: int = 7) -> int:
    cleared = bytearray(payload)
    cleared[crc_byte] = 0
    return crc8_sae_j1850(frame_id.to_bytes(2, "little") + bytes(cleared))


def command_frame(torque: float, enable: bool, counter: int, *, bad_crc: bool = False) -> bytes:
    """``HGS_TorqueCommand`` encoded with cantools, its CRC computed here."""
    msg = database().get_message_by_frame_id(CMD_ID)
    values = {"TorqueRequest": torque, "Enable": int(enable), "Counter": counter % 16, "CRC": 0}
    data = bytearray(msg.encode(values))
    data[7] = frame_crc(CMD_ID, bytes(data)) ^ (0x5A if bad_crc else 0)
    return bytes(data)


def decode_command(payload: bytes) -> tuple[float, bool, int, bool]:
    """(torque N·m, enable, counter, CRC right) of a command payload, by cantools."""
    msg = database().get_message_by_frame_id(CMD_ID)
    v = msg.decode(payload, decode_choices=False, scaling=True)
    return float(v["TorqueRequest"]), bool(v["Enable"]), int(v["Counter"]), v["CRC"] == frame_crc(CMD_ID, payload)


def decode_status(payload: bytes) -> dict:
    return database().get_message_by_frame_id(STATUS_ID).decode(payload, decode_choices=False)


def write_blf(path: Path, log, *, edit=None) -> Path:
    """Re-write a read log (``hgs_runtime.replay.read_log``), optionally edited: ``edit(i, msg)
    -> msg | list of msgs | None``, as BLF."""
    with can.BLFWriter(str(path)) as w:
        for i, f in enumerate(log.frames):
            m = can.Message(timestamp=f.timestamp, arbitration_id=f.arbitration_id, is_extended_id=f.is_extended_id,
                            data=bytes(f.data), dlc=f.dlc, is_error_frame=f.is_error_frame, is_rx=bool(log.rx[i]))
            out = edit(i, m) if edit else m
            for o in (out if isinstance(out, list) else [out] if out is not None else []):
                w.on_message_received(o)
    return path
