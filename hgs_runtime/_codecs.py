"""The codecs of the shipped configs, compiled by the compiled build: do not edit.

Written by tools/gen_codecs.py from config/default.yaml, config/hil-vcan.yaml:
the source of each message's check and encode (hgs_runtime.protocol.codec_source), one
pair of functions per source, named by its hash. hgs_runtime.protocol takes a codec from
CODECS when the compiled build is in use and holds that exact source; any other layout
runs its source through exec."""

from typing import Any, Final, Sequence

from .protocol import _J1850_TABLE, RejectReason

R_NONE: Final = RejectReason.NONE
R_DLC: Final = RejectReason.DLC
R_CRC: Final = RejectReason.CRC
R_RANGE: Final = RejectReason.RANGE
T: Final = _J1850_TABLE


# EPS_Status
def check_73499e9b827118f5(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: int = int.from_bytes(data[:8] if len(data) > 8 else data, 'little')
    c: int = 232
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    if ((le >> 56) & 255) != (c ^ 255):
        return R_CRC, (), -1, -1
    r0: int = (le & 65535)
    if r0 & 32768: r0 -= 65536
    v0: float = r0 * 0.005
    r1: int = ((le >> 16) & 65535)
    if r1 & 32768: r1 -= 65536
    v1: float = r1 * 0.0017453292519943296
    r2: int = ((le >> 32) & 1023)
    if r2 & 512: r2 -= 1024
    v2: float = r2 * 0.03490658503988659
    r3: int = ((le >> 42) & 255)
    if r3 & 128: r3 -= 256
    v3: float = r3 * 0.05
    r4: int = ((le >> 50) & 3)
    return R_NONE, (v0, v1, v2, v3, r4), ((le >> 52) & 15), -1


def encode_73499e9b827118f5(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: int = 0
    be: int = 0
    r: int
    o0, o1, o2, o3, o4 = values
    v0: float = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    r = round(v0 / 0.005)
    r = -32768 if r < -32768 else 32767 if r > 32767 else r
    le |= (r & 65535) << 0
    v1: float = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    r = round(v1 / 0.0017453292519943296)
    r = -32768 if r < -32768 else 32767 if r > 32767 else r
    le |= (r & 65535) << 16
    v2: float = float(o2) if o2 > -1e300 and o2 < 1e300 else 0.0
    r = round(v2 / 0.03490658503988659)
    r = -512 if r < -512 else 511 if r > 511 else r
    le |= (r & 1023) << 32
    v3: float = float(o3) if o3 > -1e300 and o3 < 1e300 else 0.0
    r = round(v3 / 0.05)
    r = -128 if r < -128 else 127 if r > 127 else r
    le |= (r & 255) << 42
    v4: float = float(o4) if o4 > -1e300 and o4 < 1e300 else 0.0
    r = round(v4)
    r = 0 if r < 0 else 3 if r > 3 else r
    le |= (r & 3) << 50
    le |= (counter & 15) << 52
    c: int = 232
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    c ^= 255
    le |= c << 56
    return le.to_bytes(8, 'little')


# HGS_Control
def check_9eb50091bda6b279(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: int = int.from_bytes(data[:8] if len(data) > 8 else data, 'little')
    c: int = 31
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    if ((le >> 56) & 255) != (c ^ 255):
        return R_CRC, (), -1, -1
    r0: int = (le & 1)
    r1: int = ((le >> 4) & 15)
    r2: int = ((le >> 1) & 1)
    return R_NONE, (r0, r1, r2), ((le >> 52) & 15), -1


def encode_9eb50091bda6b279(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: int = 0
    be: int = 0
    r: int
    o0, o1, o2 = values
    v0: float = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    r = round(v0)
    r = 0 if r < 0 else 1 if r > 1 else r
    le |= (r & 1) << 0
    v1: float = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    r = round(v1)
    r = 0 if r < 0 else 15 if r > 15 else r
    le |= (r & 15) << 4
    v2: float = float(o2) if o2 > -1e300 and o2 < 1e300 else 0.0
    r = round(v2)
    r = 0 if r < 0 else 1 if r > 1 else r
    le |= (r & 1) << 1
    le |= (counter & 15) << 52
    c: int = 31
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    c ^= 255
    le |= c << 56
    return le.to_bytes(8, 'little')


# HGS_Status
def check_b6f16c93eaab06a9(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: int = int.from_bytes(data[:8] if len(data) > 8 else data, 'little')
    r0: int = (le & 15)
    r1: int = ((le >> 8) & 255)
    r2: int = ((le >> 16) & 65535)
    if r2 & 32768: r2 -= 65536
    v2: float = r2 * 0.001
    r3: int = ((le >> 32) & 65535)
    if r3 & 32768: r3 -= 65536
    v3: float = r3 * 0.0001
    r4: int = ((le >> 48) & 255)
    r5: int = ((le >> 56) & 255)
    return R_NONE, (r0, r1, v2, v3, r4, r5), ((le >> 4) & 15), -1


def encode_b6f16c93eaab06a9(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: int = 0
    be: int = 0
    r: int
    o0, o1, o2, o3, o4, o5 = values
    v0: float = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    r = round(v0)
    r = 0 if r < 0 else 15 if r > 15 else r
    le |= (r & 15) << 0
    v1: float = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    r = round(v1)
    r = 0 if r < 0 else 255 if r > 255 else r
    le |= (r & 255) << 8
    v2: float = float(o2) if o2 > -1e300 and o2 < 1e300 else 0.0
    r = round(v2 / 0.001)
    r = -32768 if r < -32768 else 32767 if r > 32767 else r
    le |= (r & 65535) << 16
    v3: float = float(o3) if o3 > -1e300 and o3 < 1e300 else 0.0
    r = round(v3 / 0.0001)
    r = -32768 if r < -32768 else 32767 if r > 32767 else r
    le |= (r & 65535) << 32
    v4: float = float(o4) if o4 > -1e300 and o4 < 1e300 else 0.0
    r = round(v4)
    r = 0 if r < 0 else 255 if r > 255 else r
    le |= (r & 255) << 48
    v5: float = float(o5) if o5 > -1e300 and o5 < 1e300 else 0.0
    r = round(v5)
    r = 0 if r < 0 else 255 if r > 255 else r
    le |= (r & 255) << 56
    le |= (counter & 15) << 4
    return le.to_bytes(8, 'little')


# HGS_TorqueCommand
def check_abe047838f6e5ee5(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: int = int.from_bytes(data[:8] if len(data) > 8 else data, 'little')
    c: int = 92
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    if ((le >> 56) & 255) != (c ^ 255):
        return R_CRC, (), -1, -1
    r0: int = (le & 65535)
    if r0 & 32768: r0 -= 65536
    v0: float = r0 * 0.001
    r1: int = ((le >> 16) & 1)
    return R_NONE, (v0, r1), ((le >> 52) & 15), -1


def encode_abe047838f6e5ee5(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: int = 0
    be: int = 0
    r: int
    o0, o1 = values
    v0: float = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    r = round(v0 / 0.001)
    r = -32768 if r < -32768 else 32767 if r > 32767 else r
    le |= (r & 65535) << 0
    v1: float = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    r = round(v1)
    r = 0 if r < 0 else 1 if r > 1 else r
    le |= (r & 1) << 16
    le |= (counter & 15) << 52
    c: int = 92
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    c ^= 255
    le |= c << 56
    return le.to_bytes(8, 'little')


# SIM_VehicleMotion
def check_511e145f7dd1fd4b(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: int = int.from_bytes(data[:8] if len(data) > 8 else data, 'little')
    c: int = 55
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    if ((le >> 56) & 255) != (c ^ 255):
        return R_CRC, (), -1, -1
    r0: int = (le & 65535)
    if r0 & 32768: r0 -= 65536
    v0: float = r0 * 0.0001
    r1: int = ((le >> 16) & 65535)
    v1: float = r1 * 0.01
    r2: int = ((le >> 32) & 65535)
    if r2 & 32768: r2 -= 65536
    v2: float = r2 * 0.0001
    r3: int = ((le >> 48) & 3)
    return R_NONE, (v0, v1, v2, r3), -1, ((le >> 52) & 15)


def encode_511e145f7dd1fd4b(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: int = 0
    be: int = 0
    r: int
    o0, o1, o2, o3 = values
    v0: float = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    r = round(v0 / 0.0001)
    r = -32768 if r < -32768 else 32767 if r > 32767 else r
    le |= (r & 65535) << 0
    v1: float = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    r = round(v1 / 0.01)
    r = 0 if r < 0 else 65535 if r > 65535 else r
    le |= (r & 65535) << 16
    v2: float = float(o2) if o2 > -1e300 and o2 < 1e300 else 0.0
    r = round(v2 / 0.0001)
    r = -32768 if r < -32768 else 32767 if r > 32767 else r
    le |= (r & 65535) << 32
    v3: float = float(o3) if o3 > -1e300 and o3 < 1e300 else 0.0
    r = round(v3)
    r = 0 if r < 0 else 3 if r > 3 else r
    le |= (r & 3) << 48
    le |= (sequence & 15) << 52
    c: int = 55
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    c ^= 255
    le |= c << 56
    return le.to_bytes(8, 'little')


# SIM_VehiclePose
def check_86afaca9ec0eafcd(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: int = int.from_bytes(data[:8] if len(data) > 8 else data, 'little')
    c: int = 123
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    if ((le >> 56) & 255) != (c ^ 255):
        return R_CRC, (), -1, -1
    r0: int = (le & 67108863)
    if r0 & 33554432: r0 -= 67108864
    v0: float = r0 * 0.001
    r1: int = ((le >> 26) & 67108863)
    if r1 & 33554432: r1 -= 67108864
    v1: float = r1 * 0.001
    return R_NONE, (v0, v1), -1, ((le >> 52) & 15)


def encode_86afaca9ec0eafcd(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: int = 0
    be: int = 0
    r: int
    o0, o1 = values
    v0: float = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    r = round(v0 / 0.001)
    r = -33554432 if r < -33554432 else 33554431 if r > 33554431 else r
    le |= (r & 67108863) << 0
    v1: float = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    r = round(v1 / 0.001)
    r = -33554432 if r < -33554432 else 33554431 if r > 33554431 else r
    le |= (r & 67108863) << 26
    le |= (sequence & 15) << 52
    c: int = 123
    for b in (le & 72057594037927935).to_bytes(8, 'little'):
        c = T[c ^ b]
    c ^= 255
    le |= c << 56
    return le.to_bytes(8, 'little')


CODECS: Final = {
    "73499e9b827118f5": (check_73499e9b827118f5, encode_73499e9b827118f5),  # EPS_Status
    "9eb50091bda6b279": (check_9eb50091bda6b279, encode_9eb50091bda6b279),  # HGS_Control
    "b6f16c93eaab06a9": (check_b6f16c93eaab06a9, encode_b6f16c93eaab06a9),  # HGS_Status
    "abe047838f6e5ee5": (check_abe047838f6e5ee5, encode_abe047838f6e5ee5),  # HGS_TorqueCommand
    "511e145f7dd1fd4b": (check_511e145f7dd1fd4b, encode_511e145f7dd1fd4b),  # SIM_VehicleMotion
    "86afaca9ec0eafcd": (check_86afaca9ec0eafcd, encode_86afaca9ec0eafcd),  # SIM_VehiclePose
}
