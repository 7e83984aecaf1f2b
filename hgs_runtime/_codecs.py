"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Generated codecs: do not edit.

The codecs of the shipped configs, compiled by the compiled build.

Written by tools/gen_codecs.py from config/default.yaml, config/hil-vcan.yaml:
the source of each message's check and encode (hgs_runtime.protocol.codec_source), one
pair of functions per source, named by its hash. hgs_runtime.protocol takes a codec from
CODECS when the compiled build is in use and holds that exact source; any other layout
runs its source through exec."""

from typing import Any, Final, Sequence

from mypy_extensions import i64

from .protocol.integrity import J1850_TABLE, RejectReason

R_NONE: Final = RejectReason.NONE
R_DLC: Final = RejectReason.DLC
R_CRC: Final = RejectReason.CRC
R_RANGE: Final = RejectReason.RANGE
T: Final = J1850_TABLE


# EPS_Status
def check_60d5c2b4882749a1(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: i64 = int.from_bytes(data[:8] if len(data) > 8 else data, 'little', signed=True)
    c: int = 232
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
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


def encode_60d5c2b4882749a1(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: i64 = 0
    be: i64 = 0
    r: i64
    rb: int
    x: float
    d: float
    o0, o1, o2, o3, o4 = values
    v0: float
    if isinstance(o0, float): v0 = o0
    elif isinstance(o0, int) and -4611686018427387904 <= o0 <= 4611686018427387903: v0 = float(o0)
    else: v0 = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    if not (v0 > -1e300 and v0 < 1e300): v0 = 0.0
    x = v0 / 0.005
    x = -32768.0 if x < -32768.0 else 32767.0 if x > 32767.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 65535) << 0
    v1: float
    if isinstance(o1, float): v1 = o1
    elif isinstance(o1, int) and -4611686018427387904 <= o1 <= 4611686018427387903: v1 = float(o1)
    else: v1 = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    if not (v1 > -1e300 and v1 < 1e300): v1 = 0.0
    x = v1 / 0.0017453292519943296
    x = -32768.0 if x < -32768.0 else 32767.0 if x > 32767.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 65535) << 16
    v2: float
    if isinstance(o2, float): v2 = o2
    elif isinstance(o2, int) and -4611686018427387904 <= o2 <= 4611686018427387903: v2 = float(o2)
    else: v2 = float(o2) if o2 > -1e300 and o2 < 1e300 else 0.0
    if not (v2 > -1e300 and v2 < 1e300): v2 = 0.0
    x = v2 / 0.03490658503988659
    x = -512.0 if x < -512.0 else 511.0 if x > 511.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 1023) << 32
    v3: float
    if isinstance(o3, float): v3 = o3
    elif isinstance(o3, int) and -4611686018427387904 <= o3 <= 4611686018427387903: v3 = float(o3)
    else: v3 = float(o3) if o3 > -1e300 and o3 < 1e300 else 0.0
    if not (v3 > -1e300 and v3 < 1e300): v3 = 0.0
    x = v3 / 0.05
    x = -128.0 if x < -128.0 else 127.0 if x > 127.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 255) << 42
    v4: float
    if isinstance(o4, float): v4 = o4
    elif isinstance(o4, int) and -4611686018427387904 <= o4 <= 4611686018427387903: v4 = float(o4)
    else: v4 = float(o4) if o4 > -1e300 and o4 < 1e300 else 0.0
    if not (v4 > -1e300 and v4 < 1e300): v4 = 0.0
    x = v4
    x = 0.0 if x < 0.0 else 3.0 if x > 3.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 3) << 50
    le |= (counter & 15) << 52
    c: int = 232
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
    c ^= 255
    le |= (((c & 255) ^ 128) - 128) << 56
    return int(le).to_bytes(8, 'little', signed=True)


# HGS_Control
def check_97719068c9e2dbb6(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: i64 = int.from_bytes(data[:8] if len(data) > 8 else data, 'little', signed=True)
    c: int = 31
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
    if ((le >> 56) & 255) != (c ^ 255):
        return R_CRC, (), -1, -1
    r0: int = (le & 1)
    r1: int = ((le >> 4) & 15)
    r2: int = ((le >> 1) & 1)
    return R_NONE, (r0, r1, r2), ((le >> 52) & 15), -1


def encode_97719068c9e2dbb6(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: i64 = 0
    be: i64 = 0
    r: i64
    rb: int
    x: float
    d: float
    o0, o1, o2 = values
    v0: float
    if isinstance(o0, float): v0 = o0
    elif isinstance(o0, int) and -4611686018427387904 <= o0 <= 4611686018427387903: v0 = float(o0)
    else: v0 = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    if not (v0 > -1e300 and v0 < 1e300): v0 = 0.0
    x = v0
    x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 1) << 0
    v1: float
    if isinstance(o1, float): v1 = o1
    elif isinstance(o1, int) and -4611686018427387904 <= o1 <= 4611686018427387903: v1 = float(o1)
    else: v1 = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    if not (v1 > -1e300 and v1 < 1e300): v1 = 0.0
    x = v1
    x = 0.0 if x < 0.0 else 15.0 if x > 15.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 15) << 4
    v2: float
    if isinstance(o2, float): v2 = o2
    elif isinstance(o2, int) and -4611686018427387904 <= o2 <= 4611686018427387903: v2 = float(o2)
    else: v2 = float(o2) if o2 > -1e300 and o2 < 1e300 else 0.0
    if not (v2 > -1e300 and v2 < 1e300): v2 = 0.0
    x = v2
    x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 1) << 1
    le |= (counter & 15) << 52
    c: int = 31
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
    c ^= 255
    le |= (((c & 255) ^ 128) - 128) << 56
    return int(le).to_bytes(8, 'little', signed=True)


# HGS_Status
def check_cbb5e5195a45c0f3(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: i64 = int.from_bytes(data[:8] if len(data) > 8 else data, 'little', signed=True)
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


def encode_cbb5e5195a45c0f3(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: i64 = 0
    be: i64 = 0
    r: i64
    rb: int
    x: float
    d: float
    o0, o1, o2, o3, o4, o5 = values
    v0: float
    if isinstance(o0, float): v0 = o0
    elif isinstance(o0, int) and -4611686018427387904 <= o0 <= 4611686018427387903: v0 = float(o0)
    else: v0 = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    if not (v0 > -1e300 and v0 < 1e300): v0 = 0.0
    x = v0
    x = 0.0 if x < 0.0 else 15.0 if x > 15.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 15) << 0
    v1: float
    if isinstance(o1, float): v1 = o1
    elif isinstance(o1, int) and -4611686018427387904 <= o1 <= 4611686018427387903: v1 = float(o1)
    else: v1 = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    if not (v1 > -1e300 and v1 < 1e300): v1 = 0.0
    x = v1
    x = 0.0 if x < 0.0 else 255.0 if x > 255.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 255) << 8
    v2: float
    if isinstance(o2, float): v2 = o2
    elif isinstance(o2, int) and -4611686018427387904 <= o2 <= 4611686018427387903: v2 = float(o2)
    else: v2 = float(o2) if o2 > -1e300 and o2 < 1e300 else 0.0
    if not (v2 > -1e300 and v2 < 1e300): v2 = 0.0
    x = v2 / 0.001
    x = -32768.0 if x < -32768.0 else 32767.0 if x > 32767.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 65535) << 16
    v3: float
    if isinstance(o3, float): v3 = o3
    elif isinstance(o3, int) and -4611686018427387904 <= o3 <= 4611686018427387903: v3 = float(o3)
    else: v3 = float(o3) if o3 > -1e300 and o3 < 1e300 else 0.0
    if not (v3 > -1e300 and v3 < 1e300): v3 = 0.0
    x = v3 / 0.0001
    x = -32768.0 if x < -32768.0 else 32767.0 if x > 32767.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 65535) << 32
    v4: float
    if isinstance(o4, float): v4 = o4
    elif isinstance(o4, int) and -4611686018427387904 <= o4 <= 4611686018427387903: v4 = float(o4)
    else: v4 = float(o4) if o4 > -1e300 and o4 < 1e300 else 0.0
    if not (v4 > -1e300 and v4 < 1e300): v4 = 0.0
    x = v4
    x = 0.0 if x < 0.0 else 255.0 if x > 255.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 255) << 48
    v5: float
    if isinstance(o5, float): v5 = o5
    elif isinstance(o5, int) and -4611686018427387904 <= o5 <= 4611686018427387903: v5 = float(o5)
    else: v5 = float(o5) if o5 > -1e300 and o5 < 1e300 else 0.0
    if not (v5 > -1e300 and v5 < 1e300): v5 = 0.0
    x = v5
    x = 0.0 if x < 0.0 else 255.0 if x > 255.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (((r & 255) ^ 128) - 128) << 56
    le |= (counter & 15) << 4
    return int(le).to_bytes(8, 'little', signed=True)


# HGS_TorqueCommand
def check_f035e8f68aae552d(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: i64 = int.from_bytes(data[:8] if len(data) > 8 else data, 'little', signed=True)
    c: int = 92
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
    if ((le >> 56) & 255) != (c ^ 255):
        return R_CRC, (), -1, -1
    r0: int = (le & 65535)
    if r0 & 32768: r0 -= 65536
    v0: float = r0 * 0.001
    r1: int = ((le >> 16) & 1)
    return R_NONE, (v0, r1), ((le >> 52) & 15), -1


def encode_f035e8f68aae552d(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: i64 = 0
    be: i64 = 0
    r: i64
    rb: int
    x: float
    d: float
    o0, o1 = values
    v0: float
    if isinstance(o0, float): v0 = o0
    elif isinstance(o0, int) and -4611686018427387904 <= o0 <= 4611686018427387903: v0 = float(o0)
    else: v0 = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    if not (v0 > -1e300 and v0 < 1e300): v0 = 0.0
    x = v0 / 0.001
    x = -32768.0 if x < -32768.0 else 32767.0 if x > 32767.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 65535) << 0
    v1: float
    if isinstance(o1, float): v1 = o1
    elif isinstance(o1, int) and -4611686018427387904 <= o1 <= 4611686018427387903: v1 = float(o1)
    else: v1 = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    if not (v1 > -1e300 and v1 < 1e300): v1 = 0.0
    x = v1
    x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 1) << 16
    le |= (counter & 15) << 52
    c: int = 92
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
    c ^= 255
    le |= (((c & 255) ^ 128) - 128) << 56
    return int(le).to_bytes(8, 'little', signed=True)


# SIM_VehicleMotion
def check_4b8975b018383870(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: i64 = int.from_bytes(data[:8] if len(data) > 8 else data, 'little', signed=True)
    c: int = 55
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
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


def encode_4b8975b018383870(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: i64 = 0
    be: i64 = 0
    r: i64
    rb: int
    x: float
    d: float
    o0, o1, o2, o3 = values
    v0: float
    if isinstance(o0, float): v0 = o0
    elif isinstance(o0, int) and -4611686018427387904 <= o0 <= 4611686018427387903: v0 = float(o0)
    else: v0 = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    if not (v0 > -1e300 and v0 < 1e300): v0 = 0.0
    x = v0 / 0.0001
    x = -32768.0 if x < -32768.0 else 32767.0 if x > 32767.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 65535) << 0
    v1: float
    if isinstance(o1, float): v1 = o1
    elif isinstance(o1, int) and -4611686018427387904 <= o1 <= 4611686018427387903: v1 = float(o1)
    else: v1 = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    if not (v1 > -1e300 and v1 < 1e300): v1 = 0.0
    x = v1 / 0.01
    x = 0.0 if x < 0.0 else 65535.0 if x > 65535.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 65535) << 16
    v2: float
    if isinstance(o2, float): v2 = o2
    elif isinstance(o2, int) and -4611686018427387904 <= o2 <= 4611686018427387903: v2 = float(o2)
    else: v2 = float(o2) if o2 > -1e300 and o2 < 1e300 else 0.0
    if not (v2 > -1e300 and v2 < 1e300): v2 = 0.0
    x = v2 / 0.0001
    x = -32768.0 if x < -32768.0 else 32767.0 if x > 32767.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 65535) << 32
    v3: float
    if isinstance(o3, float): v3 = o3
    elif isinstance(o3, int) and -4611686018427387904 <= o3 <= 4611686018427387903: v3 = float(o3)
    else: v3 = float(o3) if o3 > -1e300 and o3 < 1e300 else 0.0
    if not (v3 > -1e300 and v3 < 1e300): v3 = 0.0
    x = v3
    x = 0.0 if x < 0.0 else 3.0 if x > 3.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 3) << 48
    le |= (sequence & 15) << 52
    c: int = 55
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
    c ^= 255
    le |= (((c & 255) ^ 128) - 128) << 56
    return int(le).to_bytes(8, 'little', signed=True)


# SIM_VehiclePose
def check_e9953274456da46d(data: 'bytes | bytearray | memoryview', dlc: 'Any') -> tuple:
    if dlc != 8 or len(data) < 8:
        return R_DLC, (), -1, -1
    le: i64 = int.from_bytes(data[:8] if len(data) > 8 else data, 'little', signed=True)
    c: int = 123
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
    if ((le >> 56) & 255) != (c ^ 255):
        return R_CRC, (), -1, -1
    r0: int = (le & 67108863)
    if r0 & 33554432: r0 -= 67108864
    v0: float = r0 * 0.001
    r1: int = ((le >> 26) & 67108863)
    if r1 & 33554432: r1 -= 67108864
    v1: float = r1 * 0.001
    return R_NONE, (v0, v1), -1, ((le >> 52) & 15)


def encode_e9953274456da46d(values: 'Sequence[Any]', counter: int = 0, sequence: int = 0) -> bytes:
    le: i64 = 0
    be: i64 = 0
    r: i64
    rb: int
    x: float
    d: float
    o0, o1 = values
    v0: float
    if isinstance(o0, float): v0 = o0
    elif isinstance(o0, int) and -4611686018427387904 <= o0 <= 4611686018427387903: v0 = float(o0)
    else: v0 = float(o0) if o0 > -1e300 and o0 < 1e300 else 0.0
    if not (v0 > -1e300 and v0 < 1e300): v0 = 0.0
    x = v0 / 0.001
    x = -33554432.0 if x < -33554432.0 else 33554431.0 if x > 33554431.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 67108863) << 0
    v1: float
    if isinstance(o1, float): v1 = o1
    elif isinstance(o1, int) and -4611686018427387904 <= o1 <= 4611686018427387903: v1 = float(o1)
    else: v1 = float(o1) if o1 > -1e300 and o1 < 1e300 else 0.0
    if not (v1 > -1e300 and v1 < 1e300): v1 = 0.0
    x = v1 / 0.001
    x = -33554432.0 if x < -33554432.0 else 33554431.0 if x > 33554431.0 else x
    r = int(x)
    d = x - float(r)
    if d > 0.5 or (d == 0.5 and r & 1): r += 1
    elif d < -0.5 or (d == -0.5 and r & 1): r -= 1
    le |= (r & 67108863) << 26
    le |= (sequence & 15) << 52
    c: int = 123
    c = T[c ^ (le & 255)]
    c = T[c ^ ((le >> 8) & 255)]
    c = T[c ^ ((le >> 16) & 255)]
    c = T[c ^ ((le >> 24) & 255)]
    c = T[c ^ ((le >> 32) & 255)]
    c = T[c ^ ((le >> 40) & 255)]
    c = T[c ^ ((le >> 48) & 255)]
    c = T[c]
    c ^= 255
    le |= (((c & 255) ^ 128) - 128) << 56
    return int(le).to_bytes(8, 'little', signed=True)


CODECS: Final = {
    "60d5c2b4882749a1": (check_60d5c2b4882749a1, encode_60d5c2b4882749a1),  # EPS_Status
    "97719068c9e2dbb6": (check_97719068c9e2dbb6, encode_97719068c9e2dbb6),  # HGS_Control
    "cbb5e5195a45c0f3": (check_cbb5e5195a45c0f3, encode_cbb5e5195a45c0f3),  # HGS_Status
    "f035e8f68aae552d": (check_f035e8f68aae552d, encode_f035e8f68aae552d),  # HGS_TorqueCommand
    "4b8975b018383870": (check_4b8975b018383870, encode_4b8975b018383870),  # SIM_VehicleMotion
    "e9953274456da46d": (check_e9953274456da46d, encode_e9953274456da46d),  # SIM_VehiclePose
}
