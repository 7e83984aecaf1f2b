"""Replay of CAN logs through the control step, and real-time playback onto a bus.

Reading
    BLF files are parsed here directly (the python-can object layout, without building a
    ``can.Message`` per frame), which makes the replay cheaper than python-can merely
    iterating the same file; ASC, candump ``.log`` and MF4 go through python-can's
    readers. A damaged file is read up to the damage and the damage is reported: a
    truncated BLF (python-can's reader stops there silently) is recognised by the file
    header's object count and file size (written when the recorder stops) or, for a
    file whose header was never finalised, by a container or object cut off at the end;
    a corrupted container (``zlib.error``) stops the reading at its byte offset.

Cycles
    The recorder logs per cycle the received frames (``is_rx=True``) and then the
    runtime's command and status frames (``is_rx=False``). Received frames accumulate; a
    *sent* frame with the command ID closes a cycle and the status frame after it belongs
    to the same cycle (a status without a command: that cycle's command send failed, so
    the next cycle gets ``tx_failed``). The cycle index comes from the status frame's
    MissedCycles (cumulative, mod 256): ``k_j = k_{j-1} + 1 + ΔMissed``, and ΔLateCycles
    gives ``CycleInputs.late``. Without a status frame in (nearly) every cycle the
    command timestamps are rounded to the 120 Hz grid instead (late flags are then
    unknown and taken as false). A log without any sent command frames is cut into
    cycles on the grid of the received frames' timestamps. The time passed to the step
    is ``k · period`` exactly, as live.

    Direction: a frame with the command ID is the runtime's own only when it is marked
    sent (``is_rx=False``); a *received* frame with the command ID is a foreign
    controller's and goes into the step's frames (which faults as live). A log without
    direction flags (every frame marked received, e.g. a plain ``candump -l``) cannot
    tell them apart: there, every frame with the command or status ID is taken as the
    runtime's own, with a warning.

    Error frames in the log are passed to the step (which treats them as bus errors).
    The shutdown request of a run stopped with Ctrl-C/SIGTERM is not on the bus: the
    trial manifest's ``shutdown_after_cycle`` supplies it.
"""

from __future__ import annotations

import gc
import json
import math
import os
import struct
import time
import zlib
from array import array
from collections import Counter
from contextlib import contextmanager
from itertools import repeat
from operator import itemgetter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from .feeds import FEED_CONTROL, FEED_STEERING, FEED_VEHICLE
from .frames import frame_key
from .step import RECORD_FIELDS, CycleInputs, Frame, initial_state, step

JUMP_S = 0.25  # a gap between consecutive frames larger than this is reported as a jump
BACKWARDS_TOL_S = 1e-6


class LogError(Exception):
    """A log that cannot be read at all (exit status 1)."""


class ConfigMismatch(Exception):
    """A config that does not fit the log at all (exit status 2)."""


@dataclass
class LogData:
    path: str
    format: str
    frames: list  # step.Frame (timestamp in field 5)
    rx: bytearray  # 1: received by the runtime, 0: sent by it
    ts: array  # timestamps (s), same order
    file_size: int = 0
    bytes_read: int = 0
    damage: str | None = None  # what stopped the reading, None when the whole file was read
    damage_offset: int | None = None  # byte offset of the damage
    notes: list = field(default_factory=list)
    header_objects: int | None = None
    objects_read: int = 0
    has_direction: bool = True
    first_timestamp: float | None = None

    def summary(self) -> dict:
        return {
            "path": self.path,
            "format": self.format,
            "frames": len(self.frames),
            "file_size": self.file_size,
            "bytes_read": self.bytes_read,
            "complete": self.damage is None,
            "damage": self.damage,
            "damage_offset": self.damage_offset,
            "last_timestamp": self.ts[-1] if len(self.ts) else None,
            "header_objects": self.header_objects,
            "objects_read": self.objects_read,
            "has_direction": self.has_direction,
            "notes": list(self.notes),
        }


# ---------------------------------------------------------------------------
# BLF


_FILE_HDR = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_BASE = struct.Struct("<4sHHLL")
_V1 = struct.Struct("<LHHQ")
_V2 = struct.Struct("<LBxHQ8x")
_CONTAINER = struct.Struct("<H6xL4x")
_CAN_V1 = struct.Struct("<4sHHLL LHHQ HBBL8s")  # base + v1 header + CAN_MESSAGE, 48 bytes
_CAN = struct.Struct("<HBBL8s")
_CAN_FD = struct.Struct("<HBBLLBBB5x64s")
_ERR = struct.Struct("<HHLBBBxLLH2x8s")
_DLC2LEN = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
_MASK29 = 0x1FFFFFFF
_EXT = 0x80000000


def read_blf(path: str | Path, progress=None) -> LogData:
    from can.io.blf import systemtime_to_timestamp

    path = str(path)
    size = os.path.getsize(path)
    frames: list = []
    rx = bytearray()
    ts = array("d")
    fa, ra, ta = frames.append, rx.append, ts.append
    out = LogData(path, "blf", frames, rx, ts, file_size=size)
    with open(path, "rb") as f:
        head = f.read(_FILE_HDR.size)
        if len(head) < _FILE_HDR.size or head[:4] != b"LOGG":
            raise LogError(f"{path}: not a BLF file (no LOGG header)")
        hdr = _FILE_HDR.unpack(head)
        header_size, size_in_header, objects_in_header = hdr[1], hdr[10], hdr[12]
        start = systemtime_to_timestamp(hdr[14:22]) or 0.0
        finalised = objects_in_header > 0 or size_in_header > header_size
        out.header_objects = objects_in_header if finalised else None
        f.seek(header_size)
        pos = header_size
        tail = b""
        nobj = 0
        unpack_can = _CAN_V1.unpack_from
        unpack_base = _BASE.unpack_from
        mk = Frame._make
        next_progress = 0
        while True:
            base = f.read(16)
            if not base:
                break
            if len(base) < 16:
                out.damage = f"truncated: an object header cut off at byte {pos} (file ends at {size})"
                out.damage_offset = pos
                break
            sig, _hs, _hv, osize, otype = _BASE.unpack(base)
            if sig != b"LOBJ" or osize < 16:
                out.damage = f"corrupt: no valid object at byte {pos}"
                out.damage_offset = pos
                break
            body = f.read(osize - 16)
            if len(body) < osize - 16:
                out.damage = (f"truncated: the container at byte {pos} is cut off "
                              f"({16 + len(body)} of {osize} bytes)")
                out.damage_offset = pos
                break
            pad = osize % 4
            if pad:
                f.read(pad)
            if otype == 10:  # LOG_CONTAINER
                method, _usize = _CONTAINER.unpack_from(body)
                payload = body[_CONTAINER.size:]
                if method == 2:
                    try:
                        data = zlib.decompress(payload)
                    except zlib.error as e:
                        out.damage = f"corrupt: the container at byte {pos} does not decompress ({e})"
                        out.damage_offset = pos
                        break
                elif method == 0:
                    data = payload
                else:
                    out.notes.append(f"container at byte {pos}: unknown compression {method}, skipped")
                    pos += osize + pad
                    continue
            else:  # an object outside any container
                data = base + body
            if tail:
                data = tail + data
            # ---- objects inside the container
            p = 0
            n = len(data)
            while p + 16 <= n:
                if n - p >= _RUN_MIN * 48:  # a run of plain CAN messages, read with numpy at once
                    q = _can_run(data, p, start, frames, rx, ts)
                    if q != p:
                        nobj += (q - p) // 48
                        p = q
                        continue
                if p + 48 <= n:  # the common case: a CAN_MESSAGE with a version-1 header, 48 bytes
                    o = unpack_can(data, p)
                    if o[0] == b"LOBJ" and o[3] == 48 and o[2] == 1 and (o[4] == 1 or o[4] == 86):
                        t = start + o[8] * (1e-5 if o[5] == 1 else 1e-9)
                        dlc = o[11]
                        cid = o[12]
                        fa(mk((cid & _MASK29, o[13][:dlc], dlc, cid >= _EXT, False, t)))
                        ra(0 if o[10] & 1 else 1)
                        ta(t)
                        nobj += 1
                        p += 48
                        continue
                if data[p:p + 4] != b"LOBJ":
                    j = data.find(b"LOBJ", p, p + 8)
                    if j < 0:
                        out.damage = f"corrupt: garbage inside the container at byte {pos}"
                        out.damage_offset = pos
                        break
                    p = j
                    if p + 16 > n:
                        break
                _s, hsz, hver, osz, ot = unpack_base(data, p)
                if osz < 16:
                    out.damage = f"corrupt: an object of {osz} bytes inside the container at byte {pos}"
                    out.damage_offset = pos
                    break
                if p + osz > n:
                    break  # continues in the next container
                _blf_other(data, p, hsz, hver, osz, ot, start, fa, ra, ta)
                nobj += 1
                p += osz
            if out.damage:
                break
            tail = data[p:]
            pos += osize + pad
            if progress is not None and pos >= next_progress:
                progress.update(pos)
                next_progress = pos + (1 << 22)
        out.bytes_read = pos
        out.objects_read = nobj
        if out.damage is None and tail and len(tail.strip(b"\x00")) > 0:
            out.damage = f"truncated: the last object ({len(tail)} bytes) is cut off at byte {pos}"
            out.damage_offset = pos
        if out.damage is None and finalised:
            if size < size_in_header:
                out.damage = (f"truncated: the file has {size} bytes, its header says {size_in_header}; "
                              f"read {nobj} of {objects_in_header} objects")
                out.damage_offset = size
            elif nobj < objects_in_header:
                out.damage = f"truncated: read {nobj} of the {objects_in_header} objects the header announces"
                out.damage_offset = pos
        if not finalised:
            out.notes.append("the BLF header was never finalised (the recorder did not stop cleanly, "
                             "e.g. the process was killed); read up to the last complete container")
    out.first_timestamp = start
    return out


_RUN_MIN = 16  # objects: shorter runs are not worth numpy's set-up
_CAN48 = None  # numpy dtype of a 48-byte CAN_MESSAGE object with a version-1 header (built on first use)


def _can_run(data: bytes, p: int, start: float, frames: list, rx: bytearray, ts: array) -> int:
    """Read the run of 48-byte CAN_MESSAGE objects (version-1 header) at ``p`` in ``data``
    with numpy; return where the run ends (``p`` if there is none). Frames, directions and
    time stamps come out exactly as the object-by-object path makes them."""
    import numpy as np

    global _CAN48
    if _CAN48 is None:
        _CAN48 = np.dtype([("sig", "S4"), ("hsz", "<u2"), ("hver", "<u2"), ("osz", "<u4"), ("otype", "<u4"),
                           ("tflags", "<u4"), ("cv", "<u4"), ("tstamp", "<u8"), ("ch", "<u2"),
                           ("mflags", "u1"), ("dlc", "u1"), ("cid", "<u4"), ("payload", "V8")])
    m = (len(data) - p) // 48
    a = np.frombuffer(data, dtype=_CAN48, count=m, offset=p)
    ok = (a["sig"] == b"LOBJ") & (a["osz"] == 48) & (a["hver"] == 1) & ((a["otype"] == 1) | (a["otype"] == 86))
    if not ok[0]:
        return p
    r = m if ok.all() else int(np.argmin(ok))
    a = a[:r]
    t = start + a["tstamp"].astype(np.float64) * np.where(a["tflags"] == 1, 1e-5, 1e-9)
    cid = a["cid"]
    dlc = a["dlc"]
    if bool((dlc >= 8).all()):  # the usual run: whole 8-byte payloads, sliced by numpy
        payloads = a["payload"].tolist()
    else:
        payloads = [data[o:o + (d if d < 8 else 8)]
                    for o, d in zip(range(p + 40, p + 40 + 48 * r, 48), dlc.tolist())]
    # the Frame tuples are made in C (tuple.__new__ over zip), not one Python call each
    frames.extend(map(tuple.__new__, repeat(Frame, r),
                           zip((cid & _MASK29).tolist(), payloads, dlc.tolist(), (cid >= _EXT).tolist(),
                               repeat(False, r), t.tolist())))
    rx.extend(np.where(a["mflags"] & 1, 0, 1).astype(np.uint8).tobytes())
    ts.frombytes(t.tobytes())
    return p + 48 * r


def _blf_other(data, p, hsz, hver, osz, ot, start, fa, ra, ta) -> None:
    """CAN error frames, CAN FD frames and header-version-2 objects (rare: not on the fast path)."""
    q = p + 16
    if hver == 1:
        tflags, _c, _v, tstamp = _V1.unpack_from(data, q)
        q += _V1.size
    elif hver == 2:
        tflags, _st, _v, tstamp = _V2.unpack_from(data, q)
        q += _V2.size
    else:
        return
    t = start + tstamp * (1e-5 if tflags == 1 else 1e-9)
    if ot in (1, 86):
        _ch, mflags, dlc, can_id, pl = _CAN.unpack_from(data, q)
        fa(Frame(can_id & _MASK29, pl[:dlc], dlc, bool(can_id & _EXT), False, t))
        ra(0 if mflags & 1 else 1)
        ta(t)
    elif ot == 73:  # CAN_ERROR_EXT
        m = _ERR.unpack_from(data, q)
        dlc, can_id, pl = m[5], m[7], m[9]
        fa(Frame(can_id & _MASK29, pl[:dlc], dlc, bool(can_id & _EXT), True, t))
        ra(1)
        ta(t)
    elif ot == 100:  # CAN_FD_MESSAGE
        _ch, mflags, dlc, can_id, _fl, _bl, _fdf, valid, pl = _CAN_FD.unpack_from(data, q)
        fa(Frame(can_id & _MASK29, pl[:valid], _DLC2LEN[dlc & 15], bool(can_id & _EXT), False, t))
        ra(0 if mflags & 1 else 1)
        ta(t)


# ---------------------------------------------------------------------------
# other formats (python-can readers)


@contextmanager
def _gc_paused():
    """No cyclic garbage collection while millions of acyclic frame tuples are made."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def read_log(path: str | Path, progress=None) -> LogData:
    """Read a CAN log (BLF, ASC, candump .log, MF4, or anything ``can.LogReader`` reads)."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: a folder without a frames file")
    suffix = path.suffix.lower()
    with _gc_paused():
        data = read_blf(path, progress) if suffix == ".blf" else _read_generic(path)
    if not data.frames:
        if data.damage:
            raise LogError(f"{path}: no frame could be read ({data.damage})")
        raise LogError(f"{path}: the log holds no CAN frames")
    data.has_direction = 0 in data.rx
    return data


def _read_generic(path: Path) -> LogData:
    import can

    size = path.stat().st_size
    frames: list = []
    rx = bytearray()
    ts = array("d")
    out = LogData(str(path), path.suffix.lower().lstrip("."), frames, rx, ts, file_size=size)
    try:
        reader = can.LogReader(str(path))
    except ValueError as e:
        raise LogError(f"{path}: unsupported log format ({e})") from None
    except Exception as e:  # noqa: BLE001 - each reader raises its own
        raise LogError(f"{path}: cannot open the log ({type(e).__name__}: {e})") from None
    try:
        for m in reader:
            data = bytes(m.data)
            frames.append(Frame(m.arbitration_id, data, m.dlc, bool(m.is_extended_id),
                                bool(m.is_error_frame), float(m.timestamp)))
            rx.append(1 if m.is_rx else 0)
            ts.append(float(m.timestamp))
    except Exception as e:  # noqa: BLE001 - a damaged text line, a broken MF4 block, ...
        last = f", last timestamp {ts[-1]:.6f} s" if len(ts) else ""
        out.damage = f"unreadable after frame {len(frames)}{last}: {type(e).__name__}: {e}"
    finally:
        try:
            reader.stop()
        except Exception:  # noqa: BLE001
            pass
    out.bytes_read = size if out.damage is None else 0
    out.objects_read = len(frames)
    if out.format == "asc":
        out.notes.append("ASC time stamps are relative to the start of the measurement")
    return out


# ---------------------------------------------------------------------------
# cycle reconstruction


@dataclass
class Cycles:
    frames: list  # per cycle: list of received frames
    cmd: list  # recorded command payload (bytes) or None
    status: list  # recorded status payload or None
    t_rec: list  # timestamp of the cycle's command (or status / first frame)
    k: list  # cycle index
    missed: list
    late: list
    tx_failed: list
    index_source: str = "status"
    final_frame: bytes | None = None
    trailing_frames: int = 0
    own_other: int = 0  # runtime frames with neither the command nor the status ID
    foreign_commands: int = 0


def _columns(log: LogData):
    """(ids, extended, error) of every frame as numpy arrays (cached on the log)."""
    import numpy as np

    cached = getattr(log, "_cols", None)
    if cached is not None and cached[0].size == len(log.frames):
        return cached
    n = len(log.frames)
    ids = np.fromiter(map(itemgetter(0), log.frames), dtype=np.int64, count=n)
    ext = np.fromiter(map(itemgetter(3), log.frames), dtype=bool, count=n)
    err = np.fromiter(map(itemgetter(4), log.frames), dtype=bool, count=n)
    log._cols = (ids, ext, err)
    return log._cols


def reconstruct(params, log: LogData) -> Cycles:
    """The log's frames cut into control cycles (see the module docstring)."""
    with _gc_paused():
        return _reconstruct(params, log)


def _reconstruct(params, log: LogData) -> Cycles:
    import numpy as np

    proto = params.protocol
    cmd_id = proto.command.frame_id
    st = proto.status
    st_id = st.frame_id if st is not None else -1
    frames = log.frames
    ids, _ext, err = _columns(log)
    rxa = np.frombuffer(bytes(log.rx), dtype=np.uint8).astype(bool) if len(log.rx) else np.zeros(0, bool)
    if not log.has_direction:
        rxa = ~(((ids == cmd_id) | (ids == st_id)) & ~err)
    rx = rxa
    op = np.flatnonzero(~rxa)
    foreign = int(np.count_nonzero(rxa & (ids == cmd_id)))
    own_other = 0
    oid = ids[op]
    m = int(op.size)
    h = m // 2
    regular = (st is not None and m >= 2
               and bool(np.all(oid[0:2 * h:2] == cmd_id)) and bool(np.all(oid[1:2 * h:2] == st_id))
               and bool(np.all(op[1:2 * h:2] == op[0:2 * h:2] + 1)) and (m % 2 == 0 or int(oid[-1]) == cmd_id))
    if regular:  # command, status, command, status, ... (the recorder's own layout): no Python loop per frame
        cp = op[0::2].tolist()
        sp = op[1::2].tolist()
        starts = [0] + [i + 1 for i in sp[: len(cp) - 1]]
        cyc_frames = [frames[a:b] for a, b in zip(starts, cp)]
        cyc_cmd = [frames[i][1] for i in cp]
        cyc_st = [frames[i][1] for i in sp] + [None] * (len(cp) - len(sp))
        cyc_t = [frames[i][5] for i in cp]
        pending = frames[op[-1] + 1:]
    else:
        cyc_frames, cyc_cmd, cyc_st, cyc_t = [], [], [], []
        last_open = False  # the last cycle has a command and still waits for its status
        carry: list = []  # received frames before a runtime frame that is neither command nor status
        start = 0  # first received frame not yet in a cycle
        for pos in op.tolist():
            f = frames[pos]
            fid = f[0]
            if fid == cmd_id:
                pend = frames[start:pos]
                if carry:
                    pend = carry + pend
                    carry = []
                cyc_frames.append(pend)
                cyc_cmd.append(f[1])
                cyc_st.append(None)
                cyc_t.append(f[5])
                last_open = True
            elif fid == st_id:
                if last_open:
                    cyc_st[-1] = f[1]
                    if pos > start:  # received frames between command and status: the next cycle's
                        carry += frames[start:pos]
                else:  # a status without a command: that cycle's command send failed
                    pend = frames[start:pos]
                    if carry:
                        pend = carry + pend
                        carry = []
                    cyc_frames.append(pend)
                    cyc_cmd.append(None)
                    cyc_st.append(f[1])
                    cyc_t.append(f[5])
                last_open = False
            else:
                own_other += 1
                carry += frames[start:pos]
            start = pos + 1
        pending = carry + frames[start:]
    c = Cycles(cyc_frames, cyc_cmd, cyc_st, cyc_t, [], [], [], [], own_other=own_other,
               foreign_commands=foreign)
    c.trailing_frames = len(pending)
    n = len(cyc_cmd)
    if n == 0:
        _grid_cycles(params, log, c, rx)
        return c
    with_status = sum(1 for s in cyc_st if s is not None)
    # the final zero frame (sent after the loop) is a command without a status
    if st is not None and n >= 2 and cyc_st[-1] is None and cyc_cmd[-1] is not None and with_status >= 0.9 * (n - 1):
        c.final_frame = cyc_cmd.pop()
        c.trailing_frames += len(cyc_frames.pop())
        cyc_st.pop()
        cyc_t.pop()
        n -= 1
    T = params.period
    k, missed, late, txf = c.k, c.missed, c.late, c.tx_failed
    status_ok = st is not None and n > 0 and with_status >= 0.98 * n and params.config.status_every == 1
    mi = st.logical.index("missed_cycles") if st is not None and "missed_cycles" in st.logical else -1
    li = st.logical.index("late_cycles") if st is not None and "late_cycles" in st.logical else -1
    fast = (status_ok and mi >= 0 and st.length == 8 and with_status == n
            and all(x is not None for x in cyc_cmd) and all(len(x) == 8 for x in cyc_st))
    if fast:  # vectorised: the counts straight from the payload integers
        raw = b"".join(cyc_st)

        def counts(fi):
            fld = st.fields[fi]
            x = np.frombuffer(raw, dtype=">u8" if fld.big_endian else "<u8")
            return ((x >> np.uint64(fld.shift)) & np.uint64(fld.mask)).astype(np.int64)

        dm = np.diff(counts(mi), prepend=0) % 256
        kk = np.cumsum(dm + 1) - 1
        k.extend(kk.tolist())
        missed.extend(dm.tolist())
        late.extend((np.diff(counts(li), prepend=0) % 256 > 0).tolist() if li >= 0 else [False] * n)
        txf.extend([False] * n)
        c.index_source = "status MissedCycles"
    elif status_ok and mi >= 0:
        check = st.check
        prev_k, prev_m, prev_l = -1, 0, 0
        prev_tx_failed = 0
        for j in range(n):
            s = cyc_st[j]
            dm = 0
            lt = False
            if s is not None:
                reason, vals, _c, _s = check(s, len(s))
                if reason == 0 and vals:
                    m = int(vals[mi])
                    dm = (m - prev_m) % 256
                    prev_m = m
                    if li >= 0:
                        lv = int(vals[li])
                        lt = (lv - prev_l) % 256 > 0
                        prev_l = lv
            kj = prev_k + 1 + dm
            k.append(kj)
            missed.append(dm)
            late.append(lt)
            txf.append(prev_tx_failed)
            # CycleInputs.tx_failed bits, as live sets them: 1 command lost, 2 status lost
            prev_tx_failed = (1 if cyc_cmd[j] is None else 0) | (2 if s is None else 0)
            prev_k = kj
        c.index_source = "status MissedCycles"
    else:
        t0 = cyc_t[0]
        prev_k = -1
        prev_tx_failed = False
        for j in range(n):
            kj = int(round((cyc_t[j] - t0) / T))
            if kj <= prev_k:
                kj = prev_k + 1
            k.append(kj)
            missed.append(kj - prev_k - 1)
            late.append(False)
            txf.append(prev_tx_failed)
            prev_tx_failed = cyc_cmd[j] is None
            prev_k = kj
        c.index_source = "command time stamps on the 120 Hz grid (no status frame every cycle)"
    return c


def _grid_cycles(params, log: LogData, c: Cycles, rx) -> None:
    """No runtime frames at all: cut the received frames into cycles on the 120 Hz grid."""
    T = params.period
    frames = [f for i, f in enumerate(log.frames) if rx[i]]
    c.trailing_frames = 0
    if not frames:
        return
    t0 = frames[0][5]
    by_k: dict[int, list] = {}
    for f in frames:
        kk = max(0, int(math.floor((f[5] - t0) / T + 0.5)))
        by_k.setdefault(kk, []).append(f)
    last = max(by_k)
    for kk in range(last + 1):
        c.frames.append(by_k.get(kk, []))
        c.cmd.append(None)
        c.status.append(None)
        c.t_rec.append(t0 + kk * T)
        c.k.append(kk)
        c.missed.append(0)
        c.late.append(False)
        c.tx_failed.append(False)
    c.index_source = "received frame time stamps on the 120 Hz grid (no command frames in the log)"


# ---------------------------------------------------------------------------
# the replay


@dataclass
class ReplayResult:
    records: list
    commands: list  # recomputed command payloads
    recorded_torque: list  # torque of the recorded command (NaN where none)
    report: dict


def _fault_name(code: int) -> str:
    from .supervisor import Fault

    try:
        return Fault(code).name
    except ValueError:
        return str(code)


def _state_name(code: int) -> str:
    from .supervisor import State

    try:
        return State(code).name
    except ValueError:
        return str(code)


def replay(params, log: LogData, *, shutdown_after_cycle: int | None = None, progress=None,
           keep_records: bool = True) -> ReplayResult:
    """Feed the log's cycles through the step; compare with the recorded commands."""
    with _gc_paused():
        return _replay(params, log, shutdown_after_cycle, progress, keep_records)


def _replay(params, log, shutdown_after_cycle, progress, keep_records) -> ReplayResult:
    cyc = reconstruct(params, log)
    report = _report(params, log, cyc)  # raises ConfigMismatch before any stepping
    n = len(cyc.k)
    T = params.period
    codec = params.protocol.command
    st_codec = params.protocol.status
    ti = params.tables.command.torque_i
    state = initial_state(params)
    records: list = []
    commands: list = []
    rec_torque: list = []
    rec_a, cmd_a = records.append, commands.append
    differ = 0
    compared = 0
    max_diff = 0.0
    first = None
    fault_first: dict[int, tuple] = {}
    fault_cycles: Counter = Counter()
    prev_fault = 0
    sd_after = shutdown_after_cycle if shutdown_after_cycle is not None else math.inf
    cyc_frames, cyc_cmd, ks, ms, ls, txs = cyc.frames, cyc.cmd, cyc.k, cyc.missed, cyc.late, cyc.tx_failed
    every = max(1, n // 200)
    nan = math.nan
    for j in range(n):
        if progress is not None and j % every == 0:
            progress.update(j / n)
        k = ks[j]
        state, out, rec = step(params, state,
                               CycleInputs(k, cyc_frames[j], missed=ms[j], late=ls[j], tx_failed=txs[j],
                                           shutdown=k > sd_after), k * T)
        if keep_records:
            rec_a(rec)
            cmd_a(out.command)
        f = rec.fault
        if f:
            fault_cycles[f] += 1
            if f != prev_fault and f not in fault_first:
                fault_first[f] = (k, k * T)
        prev_fault = f
        rc = cyc_cmd[j]
        if rc is None:
            if keep_records:
                rec_torque.append(nan)
            continue
        compared += 1
        if rc == out.command:
            if keep_records:
                rec_torque.append(out.torque)
            continue
        differ += 1
        reason, vals, _c, _s = codec.check(rc, len(rc))
        tr = vals[ti] if reason == 0 else nan
        if keep_records:
            rec_torque.append(tr)
        d = abs(tr - out.torque) if tr == tr else math.inf
        if d > max_diff:
            max_diff = d
        if first is None:
            rstate = None
            s = cyc.status[j]
            if s is not None and st_codec is not None and "state" in st_codec.logical:
                r2, v2, _c, _s = st_codec.check(s, len(s))
                if r2 == 0:
                    rstate = _state_name(int(v2[st_codec.logical.index("state")]))
            first = {"cycle": k, "t_s": k * T, "recorded_torque_nm": tr, "replayed_torque_nm": out.torque,
                     "recorded_state": rstate, "replayed_state": _state_name(rec.state),
                     "replayed_fault": _fault_name(rec.fault),
                     "recorded_payload": rc.hex(), "replayed_payload": out.command.hex()}
    if progress is not None:
        progress.close()

    report["compare"] = {
        "compared_commands": compared,
        "differing_commands": differ,
        "identical": compared > 0 and differ == 0,
        "max_abs_torque_diff_nm": max_diff if compared else None,
        "first_divergence": first,
        "final_zero_frame_recorded": cyc.final_frame is not None,
    }
    report["faults"] = {_fault_name(f): {"cycles": int(c), "first_cycle": fault_first.get(f, (None,))[0],
                                         "first_t_s": fault_first.get(f, (None, None))[1]}
                        for f, c in sorted(fault_cycles.items())}
    if report["faults"]:
        names = ", ".join(f"{k} (from cycle {v['first_cycle']}, t={v['first_t_s']:.3f} s, {v['cycles']} cycles)"
                          for k, v in report["faults"].items())
        report["warnings"].append(f"the step faulted: {names}")
    inputs = report["config"]["mapped_input_frames"]
    if inputs and state.counts.rejected > 0.5 * inputs:
        report["warnings"].append(
            f"{state.counts.rejected} of {inputs} mapped input frames were rejected (CRC, DLC, counter or range): "
            "does the config (DBC, integrity signals) match the log?")
    report["config"]["rejected_frames"] = state.counts.rejected
    return ReplayResult(records, commands, rec_torque, report)


def _report(params, log: LogData, cyc: Cycles) -> dict:
    import numpy as np

    warnings: list[str] = []
    ls = log.summary()
    if log.damage:
        last = f"{log.ts[-1]:.6f} s" if len(log.ts) else "-"
        warnings.append(f"damaged log: {log.damage}; read {len(log.frames)} frames "
                        f"({log.bytes_read} of {log.file_size} bytes, last time stamp {last})")
    warnings.extend(log.notes if log.format == "blf" and log.damage is None and log.notes else [])
    # time stamps
    ts = np.frombuffer(log.ts, dtype=float) if len(log.ts) else np.zeros(0)
    d = np.diff(ts)
    back = np.flatnonzero(d < -BACKWARDS_TOL_S)
    jump = np.flatnonzero(d > JUMP_S)
    tsr = {
        "backwards": int(back.size),
        "first_backwards": ({"frame": int(back[0]) + 1, "t_s": float(ts[back[0] + 1]),
                             "previous_t_s": float(ts[back[0]])} if back.size else None),
        "jumps": int(jump.size),
        "jump_threshold_s": JUMP_S,
        "first_jump": ({"frame": int(jump[0]) + 1, "t_s": float(ts[jump[0] + 1]), "gap_s": float(d[jump[0]])}
                       if jump.size else None),
        "max_gap_s": float(d.max()) if d.size else 0.0,
    }
    if back.size:
        fb = tsr["first_backwards"]
        warnings.append(f"time stamps go backwards {back.size} times (first at frame {fb['frame']}: "
                        f"{fb['previous_t_s']:.6f} -> {fb['t_s']:.6f} s)")
    if jump.size:
        fj = tsr["first_jump"]
        warnings.append(f"time stamps jump by more than {JUMP_S} s {jump.size} times (first at frame "
                        f"{fj['frame']}: a gap of {fj['gap_s']:.3f} s)")
    # ids
    ida, exa, erra = _columns(log)
    keys, counts = np.unique((ida * 2 + exa)[~erra], return_counts=True)
    ids = {(int(k) >> 1, bool(k & 1)): int(c) for k, c in zip(keys.tolist(), counts.tolist())}
    routes = params.tables.feeds.routes  # by frame key
    unknown = {f"0x{i:X}{'x' if e else ''}": n for (i, e), n in ids.items() if frame_key(i, e) not in routes}
    proto = params.protocol
    absent = [m.name for m in (proto.steering, *proto.vehicle) if ids.get((m.frame_id, m.is_extended), 0) == 0]
    if not log.has_direction:
        warnings.append("the log has no direction flags (every frame marked received): frames with the command "
                        "or status ID are taken as the runtime's own; a foreign controller's command frames "
                        "cannot be told apart")
    if cyc.foreign_commands:
        warnings.append(f"{cyc.foreign_commands} received frames carry the command ID (another controller): "
                        "the step treats them as foreign commands, as live")
    if unknown:
        top = ", ".join(f"{k}: {v}" for k, v in sorted(unknown.items(), key=lambda kv: -kv[1])[:8])
        warnings.append(f"{sum(unknown.values())} frames with IDs the config does not map ({top})")
    if absent:
        warnings.append(f"no frames of {', '.join(absent)} in the log (the step faults or waits, as live)")
    if len(absent) == 1 + len(proto.vehicle):
        raise ConfigMismatch(
            "the config does not match the log: none of its steering/vehicle IDs "
            f"({', '.join(f'0x{m.frame_id:X}' for m in (proto.steering, *proto.vehicle))}) occurs in it; "
            f"IDs in the log: {', '.join(sorted({f'0x{i:X}' for i, _ in ids})[:12])}")
    if cyc.index_source != "status MissedCycles":
        warnings.append(f"cycle index from the {cyc.index_source}")
    inputs = (FEED_STEERING, FEED_VEHICLE, FEED_CONTROL)
    mapped = sum(n for (i, e), n in ids.items() if frame_key(i, e) in routes and routes[frame_key(i, e)].feed in inputs)
    return {
        "log": ls,
        "cycles": {
            "count": len(cyc.k),
            "index_source": cyc.index_source,
            "first_cycle": cyc.k[0] if cyc.k else None,
            "last_cycle": cyc.k[-1] if cyc.k else None,
            "missed_cycles": int(sum(cyc.missed)),
            "late_cycles": int(sum(cyc.late)),
            "tx_failed_cycles": int(sum(cyc.tx_failed)),
            "final_zero_frame": cyc.final_frame.hex() if cyc.final_frame is not None else None,
            "frames_after_last_cycle": cyc.trailing_frames,
            "other_runtime_frames": cyc.own_other,
        },
        "timestamps": tsr,
        "ids": {"unknown_frames": sum(unknown.values()), "unknown": unknown, "absent_inputs": absent,
                "counts": {f"0x{i:X}{'x' if e else ''}": n for (i, e), n in sorted(ids.items())}},
        "config": {"mapped_input_frames": mapped, "warnings": []},
        "warnings": warnings,
    }


def write_records_csv(path: Path, result: ReplayResult) -> None:
    from .record import format_row

    with open(path, "w", newline="") as f:
        f.write(",".join(RECORD_FIELDS + ("recorded_torque_nm",)) + "\n")
        rows = []
        rt = result.recorded_torque
        for i, r in enumerate(result.records):
            rows.append(format_row((*r, rt[i] if i < len(rt) else math.nan)))
            if len(rows) >= 8192:
                f.write("".join(rows))
                rows.clear()
        f.write("".join(rows))


# ---------------------------------------------------------------------------
# real-time playback


def play(log: LogData, bus, *, speed: float = 1.0, all_frames: bool = False, clock=time.perf_counter,
         progress=None, stop=None, lead_s: float = 0.05, spin_s: float = 0.001) -> dict:
    """Send the log's frames onto ``bus`` on an absolute schedule ``t_wall0 + (ts − ts0)/speed``.

    Every frame's send time is computed from the first frame's, never from the previous
    send, so there is no drift over long logs; pauses are kept (scaled by ``speed``).
    By default only the frames the runtime received (``is_rx``) are played, so a live
    runtime on the bus can consume them; ``all_frames`` plays the runtime's too. Frames
    whose time stamp goes backwards are sent at once. Error frames are not sent.
    """
    import can

    if speed <= 0:
        raise ValueError("speed must be > 0")
    idx = [i for i in range(len(log.frames)) if (all_frames or log.rx[i]) and not log.frames[i][4]]
    skipped_err = sum(1 for f in log.frames if f[4])
    if not idx:
        return {"frames_sent": 0, "send_errors": 0, "error_frames_skipped": skipped_err}
    frames, ts = log.frames, log.ts
    ts0 = ts[idx[0]]
    inv = 1.0 / speed
    sleep = time.sleep
    late = array("d")
    errors = 0
    t_wall0 = clock() + lead_s
    every = max(1, len(idx) // 200)
    for n, i in enumerate(idx):
        if stop is not None and stop.is_set():
            break
        target = t_wall0 + (ts[i] - ts0) * inv
        now = clock()
        if target - now > spin_s:
            sleep(target - now - spin_s)
        while clock() < target:
            sleep(0)
        f = frames[i]
        msg = can.Message(arbitration_id=f[0], is_extended_id=f[3], data=f[1], dlc=f[2], timestamp=time.time())
        late.append(clock() - target)
        try:
            bus.send(msg, timeout=0.01)
        except (can.CanError, OSError):
            errors += 1
        if progress is not None and n % every == 0:
            progress.update(n)
    if progress is not None:
        progress.close()
    s = sorted(late)
    return {
        "frames_sent": len(late) - errors,
        "send_errors": errors,
        "error_frames_skipped": skipped_err,
        "speed": speed,
        "log_duration_s": ts[idx[-1]] - ts0,
        "wall_duration_s": clock() - t_wall0,
        "lateness_median_s": s[len(s) // 2],
        "lateness_p99_s": s[min(len(s) - 1, int(0.99 * (len(s) - 1) + 0.5))],
        "lateness_max_s": s[-1],
    }


# ---------------------------------------------------------------------------
# trial folders and configs


def load_trial_config(path: str | Path, preset: str | None = None, overrides: Sequence[str] = ()):
    """The resolved ``config.yaml`` of a trial, loaded *without* merging its preset again.

    ``preset`` merges another preset over it (a what-if), ``overrides`` are ``--set``s.
    """
    import dataclasses

    from .config import (Config, ConfigError, _absolutise, deep_merge, find_preset, from_mapping,
                         parse_override, read_yaml, validate)

    path = Path(path)
    folder = path.resolve().parent
    raw = read_yaml(path)
    if preset:
        ppath = find_preset(preset, folder)
        praw = read_yaml(ppath)
        if "preset" in praw:
            raise ConfigError(ppath, "preset", "no nested preset in a preset file", praw["preset"])
        from_mapping(Config, praw, "", ppath)
        raw = deep_merge(raw, _absolutise(praw, ppath.parent))
        raw["preset"] = preset
    for ov in overrides:
        keys, value = parse_override(ov)
        node = raw
        for k in keys[:-1]:
            nxt = node.get(k)
            node[k] = dict(nxt) if isinstance(nxt, dict) else {}
            node = node[k]
        node[keys[-1]] = value
    label = str(path) if not overrides else f"{path} (with --set)"
    cfg = from_mapping(Config, raw, "", label)
    cfg = dataclasses.replace(cfg, source=str(path), base_dir=str(folder))
    validate(cfg, label)
    return cfg


def hash_warnings(manifest: dict, cfg) -> list[str]:
    """Differences between the files the trial was recorded with and those of ``cfg``."""
    from .record import file_hashes

    out = []
    rec = manifest.get("files") or {}
    now = file_hashes(cfg)
    for key in ("dbc", "course", "preset"):
        r = rec.get(key) or {}
        c = now.get(key) or {}
        if r.get("sha256") and c.get("sha256") and r["sha256"] != c["sha256"]:
            out.append(f"the {key} file differs from the one the trial was recorded with "
                       f"({c.get('path')} vs recorded {r.get('path')}, SHA-256 {c['sha256'][:12]}… vs {r['sha256'][:12]}…)")
        elif r.get("sha256") and not c.get("sha256") and key != "preset":
            out.append(f"the recorded {key} file {r.get('path')} is not part of this config")
    return out


@dataclass
class ReplaySource:
    log_path: Path
    trial: Path | None
    manifest: dict | None


def resolve_source(arg: str | Path) -> ReplaySource:
    from .record import frames_file

    p = Path(arg)
    if p.is_dir():
        fp = frames_file(p)
        if fp is None:
            raise LogError(f"{p}: no frames file (frames.blf/.asc/.log/.mf4) in this folder")
        trial = p
    else:
        if not p.exists():
            raise LogError(f"{p}: no such file")
        fp = p
        trial = p.parent if (p.parent / "manifest.json").exists() and p.stem.startswith("frames") else None
    man = None
    if trial is not None and (trial / "manifest.json").exists():
        try:
            man = json.loads((trial / "manifest.json").read_text())
        except ValueError:
            man = None
    return ReplaySource(fp, trial, man)


# ---------------------------------------------------------------------------
# command line


def run_cli(args) -> int:
    import dataclasses
    import sys

    from .config import ConfigError, load_config
    from .progress import Progress
    from .runtime import build_params

    def warn(msg: str) -> None:
        print(f"hgs replay: warning: {msg}", file=sys.stderr)

    try:
        src = resolve_source(args.log)
    except LogError as e:
        print(f"hgs replay: error: {e}", file=sys.stderr)
        return 1
    config_warnings: list[str] = []
    man = src.manifest or {}
    if args.config is not None:
        cfg = load_config(args.config, args.preset, args.overrides)
        if man:
            config_warnings += hash_warnings(man, cfg)
    elif src.trial is not None and (src.trial / "config.yaml").exists():
        cfg = load_trial_config(src.trial / "config.yaml", args.preset, args.overrides)
        if man:
            config_warnings += hash_warnings(man, cfg)
    else:
        cfg = load_config(None, args.preset, args.overrides)
        if src.trial is None:
            config_warnings.append("no trial manifest next to the log: using the default config "
                                   "(give --config to replay with the recorded one)")
    if man and abs(float(man.get("rate_hz", cfg.rate_hz)) - cfg.rate_hz) > 1e-9:
        config_warnings.append(f"the trial ran at {man.get('rate_hz')} Hz, the config says {cfg.rate_hz} Hz")
    params = build_params(cfg)

    if args.realtime:
        return _run_realtime(args, cfg, src, warn)

    show = not args.no_progress and not args.json
    try:
        prog = Progress(float(src.log_path.stat().st_size), f"read {src.log_path.name}",
                        enabled=None if show else False) if src.log_path.suffix.lower() == ".blf" else None
        log = read_log(src.log_path, prog)
        if prog is not None:
            prog.close()
    except LogError as e:
        print(f"hgs replay: error: {e}", file=sys.stderr)
        return 1
    shutdown_after = man.get("shutdown_after_cycle") if man else None
    t0 = time.perf_counter()
    prog = Progress(1.0, "replay", enabled=None if show else False)
    try:
        res = replay(params, log, shutdown_after_cycle=shutdown_after, progress=prog)
    except ConfigMismatch as e:
        prog.close()
        print(f"hgs replay: error: {e}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - t0
    rep = res.report
    rep["config"]["source"] = cfg.source
    rep["config"]["warnings"] = config_warnings
    rep["config"]["overrides"] = list(args.overrides)
    rep["config"]["preset"] = cfg.preset
    rep["warnings"] = config_warnings + rep["warnings"]
    rep["replay_s"] = elapsed
    rep["realtime_factor"] = (len(res.records) * params.period / elapsed) if elapsed > 0 else None
    out = None
    if not args.no_out:
        out = Path(args.out) if args.out else _default_out(src)
        out.mkdir(parents=True, exist_ok=True)
        write_records_csv(out / "cycles.csv", res)
        from .record import write_json_atomic

        write_json_atomic(out / "replay.json", rep)
        rep["out"] = str(out)
    if args.json:
        from .record import _jsonable

        print(json.dumps(_jsonable(rep)))
    else:
        _print_report(rep, args.compare)
    for w in rep["warnings"]:
        warn(w)
    return 0


def _default_out(src: ReplaySource) -> Path:
    import datetime as _dt

    name = src.trial.name if src.trial is not None else src.log_path.stem
    return Path("replays") / f"{name}-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}"


def _print_report(rep: dict, compare: bool) -> None:
    lg, cy, cmp_ = rep["log"], rep["cycles"], rep["compare"]
    print(f"log                      {lg['path']} ({lg['format']}, {lg['frames']} frames"
          f"{'' if lg['complete'] else ', DAMAGED'})")
    print(f"cycles                   {cy['count']} (index from the {cy['index_source']})")
    print(f"missed / late / tx-fail  {cy['missed_cycles']} / {cy['late_cycles']} / {cy['tx_failed_cycles']}")
    if rep.get("realtime_factor"):
        print(f"replay                   {rep['replay_s']:.2f} s, {rep['realtime_factor']:.0f}x real time")
    if rep["faults"]:
        for k, v in rep["faults"].items():
            print(f"fault                    {k}: {v['cycles']} cycles, first at cycle {v['first_cycle']}")
    if compare:
        print(f"commands compared        {cmp_['compared_commands']}")
        print(f"commands differing       {cmp_['differing_commands']}")
        md = cmp_["max_abs_torque_diff_nm"]
        print(f"max |torque difference|  {md if md is None else f'{md:.4f} N·m'}")
        fd = cmp_["first_divergence"]
        if fd:
            print(f"first divergence         cycle {fd['cycle']} (t={fd['t_s']:.3f} s): recorded "
                  f"{fd['recorded_torque_nm']:+.3f} N·m / {fd['recorded_state']}, replayed "
                  f"{fd['replayed_torque_nm']:+.3f} N·m / {fd['replayed_state']}")
        else:
            print("first divergence         none: identical commands" if cmp_["compared_commands"] else
                  "first divergence         (no recorded commands to compare)")
    if rep.get("out"):
        print(f"records                  {rep['out']}/cycles.csv")


def _run_realtime(args, cfg, src: ReplaySource, warn) -> int:
    import dataclasses
    import sys

    from .live import open_bus
    from .progress import Progress

    try:
        log = read_log(src.log_path)
    except LogError as e:
        print(f"hgs replay: error: {e}", file=sys.stderr)
        return 1
    if log.damage:
        warn(f"damaged log: {log.damage}; playing the {len(log.frames)} frames read")
    bus_cfg = cfg.bus
    if args.interface or args.channel:
        bus_cfg = dataclasses.replace(bus_cfg, interface=args.interface or bus_cfg.interface,
                                      channel=args.channel or bus_cfg.channel, options={})
    bus = open_bus(bus_cfg)
    n = len(log.frames) if args.all_frames else sum(log.rx)
    prog = Progress(float(n), f"play x{args.speed:g}",
                    enabled=False if args.no_progress or args.json else None)
    try:
        stats = play(log, bus, speed=args.speed, all_frames=args.all_frames, progress=prog)
    finally:
        bus.shutdown()
    if args.json:
        print(json.dumps(stats))
    else:
        for k, v in stats.items():
            print(f"{k:<24} {v:.6f}" if isinstance(v, float) else f"{k:<24} {v}")
    return 0
