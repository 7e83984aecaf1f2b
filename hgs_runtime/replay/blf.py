"""The replay's own BLF reader.

BLF files are parsed here directly (the python-can object layout, without building a
``can.Message`` per frame), which makes the replay cheaper than python-can merely
iterating the same file. A damaged file is read up to the damage and the damage is
reported: a truncated BLF (python-can's reader stops there silently) is recognised by the
file header's object count and file size (written when the recorder stops) or, for a file
whose header was never finalised, by a container or object cut off at the end; a
corrupted container (``zlib.error``) stops the reading at its byte offset.

Runs of plain 48-byte CAN messages (the recorder's whole output) are read with numpy, a
run at a time; anything else (error frames, CAN FD — ``CAN_FD_MESSAGE``, what python-can
writes, and ``CAN_FD_MESSAGE_64``, what Vector tools write —, version-2 headers, a run's last
few objects) object by object. Both give the same frames, directions and time stamps.

An object of any other type (a marker, a text, a bus statistic, a type this reader does not
know) is not a frame: it is counted by type (``LogData.skipped_objects``), and the replay
report names each type and its count among its warnings — never skipped silently.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

from .logdata import FrameColumns, LogData, LogError, frame_tuples, numpy_columns

_FILE_HDR = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_BASE = struct.Struct("<4sHHLL")
_V1 = struct.Struct("<LHHQ")
_V2 = struct.Struct("<LBxHQ8x")
_CONTAINER = struct.Struct("<H6xL4x")
_CAN_V1 = struct.Struct("<4sHHLL LHHQ HBBL8s")  # base + v1 header + CAN_MESSAGE, 48 bytes
_CAN = struct.Struct("<HBBL8s")
_CAN_FD = struct.Struct("<HBBLLBBB5x64s")
# CAN_FD_MESSAGE_64: channel, dlc, valid bytes, tx count, id, frame length, flags, bit-rate
# configurations of the arbitration and data phases, time offsets of the BRS and CRC delimiter
# fields, bit count, direction (0 rx, 1 tx), extended-data offset, CRC; the data follows
_CAN_FD64 = struct.Struct("<BBBBLLLLLLLHBBL")
_FD64_EDL, _FD64_BRS, _FD64_ESI = 0x1000, 0x2000, 0x4000
_ERR = struct.Struct("<HHLBBBxLLH2x8s")
_DLC2LEN = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
_MASK29 = 0x1FFFFFFF
_EXT = 0x80000000
_LOG_CONTAINER = 10
_CAN_MESSAGE = (1, 86)  # CAN_MESSAGE, CAN_MESSAGE2
_CAN_ERROR_EXT = 73
_CAN_FD_MESSAGE = 100
_CAN_FD_MESSAGE_64 = 101
# names of some object types (the numbers of the BLF format, as python-can names them)
OBJECT_NAMES = {1: "CAN_MESSAGE", 10: "LOG_CONTAINER", 73: "CAN_ERROR_EXT", 86: "CAN_MESSAGE2", 96: "GLOBAL_MARKER",
                100: "CAN_FD_MESSAGE", 101: "CAN_FD_MESSAGE_64"}
_RUN_MIN = 16  # objects: shorter runs are not worth numpy's set-up
_PROGRESS_EVERY = 1 << 22  # bytes


@dataclass(frozen=True)
class _FileHeader:
    size: int  # bytes of the header: the first object follows
    file_size: int  # as the header says (0: never finalised)
    objects: int  # as the header says (0: never finalised)
    start: float  # the measurement's start time (s since the epoch), added to every time stamp
    finalised: bool  # the recorder stopped cleanly and wrote the size and the object count


def read_blf(path: str | Path, progress=None) -> LogData:
    """Read a BLF file; a damaged one up to the damage (``LogData.damage``)."""
    path = str(path)
    size = os.path.getsize(path)
    cols = FrameColumns()
    out = LogData(path, "blf", [], cols.rx, cols.ts, file_size=size)
    with open(path, "rb") as f:
        head = _file_header(f.read(_FILE_HDR.size), path)
        out.header_objects = head.objects if head.finalised else None
        f.seek(head.size)
        _read_objects(f, head, out, cols, progress)
    _check_complete(out, head)
    if not head.finalised:
        out.notes.append("the BLF header was never finalised (the recorder did not stop cleanly, "
                         "e.g. the process was killed); read up to the last complete container")
    out.frames = frame_tuples(cols)
    out.columns = (out.frames, *numpy_columns(cols))
    out.first_timestamp = head.start
    return out


def _file_header(head: bytes, path: str) -> _FileHeader:
    from can.io.blf import systemtime_to_timestamp

    if not head:
        raise LogError(f"{path}: empty file: expected a BLF log, got 0 bytes")
    if head[:4] != b"LOGG":
        raise LogError(f"{path}: not a BLF file: expected the signature b'LOGG' at byte 0, got {head[:4]!r}")
    if len(head) < _FILE_HDR.size:
        raise LogError(f"{path}: not a BLF file: expected a file header of {_FILE_HDR.size} bytes, "
                       f"got {len(head)} bytes")
    hdr = _FILE_HDR.unpack(head)
    header_size, size_in_header, objects_in_header = hdr[1], hdr[10], hdr[12]
    return _FileHeader(header_size, size_in_header, objects_in_header,
                       systemtime_to_timestamp(hdr[14:22]) or 0.0,
                       objects_in_header > 0 or size_in_header > header_size)


def _read_objects(f, head: _FileHeader, out: LogData, cols: FrameColumns, progress) -> None:
    """Every top-level object after the file header: containers are unpacked and their
    objects read (an object may continue in the next container); stops at the damage."""
    pos = head.size
    tail = b""  # the start of an object that continues in the next container
    nobj = 0
    next_progress = 0
    while True:
        got = _next_object(f, pos, out)
        if got is None:
            break
        advance, data = got
        if data is not None:
            if tail:
                data = tail + data
            p, n, damage = _parse_objects(data, head.start, cols, out.skipped_objects)
            nobj += n
            if damage is not None:
                out.damage, out.damage_offset = f"{damage} inside the container at byte {pos}", pos
                break
            tail = data[p:]
        pos += advance
        if progress is not None and pos >= next_progress:
            progress.update(pos)
            next_progress = pos + _PROGRESS_EVERY
    out.bytes_read = pos
    out.objects_read = nobj
    if out.damage is None and tail and len(tail.strip(b"\x00")) > 0:
        out.damage = f"truncated: the last object ({len(tail)} bytes) is cut off at byte {pos}"
        out.damage_offset = pos


def _next_object(f, pos: int, out: LogData) -> tuple[int, bytes | None] | None:
    """The top-level object at ``pos``: ``(bytes to the next one, its objects' bytes or None
    to skip it)``; None at the end of the file or at damage (then ``out.damage`` says which)."""
    base = f.read(16)
    if not base:
        return None
    if len(base) < 16:
        out.damage = f"truncated: an object header cut off at byte {pos} (the file ends at {out.file_size})"
        out.damage_offset = pos
        return None
    sig, _hs, _hv, osize, otype = _BASE.unpack(base)
    if sig != b"LOBJ" or osize < 16:
        out.damage, out.damage_offset = f"corrupt: no valid object at byte {pos}", pos
        return None
    body = f.read(osize - 16)
    if len(body) < osize - 16:
        out.damage = (f"truncated: the container at byte {pos} is cut off: expected {osize} bytes, "
                      f"got {16 + len(body)}")
        out.damage_offset = pos
        return None
    pad = osize % 4
    if pad:
        f.read(pad)
    if otype != _LOG_CONTAINER:
        return osize + pad, base + body  # an object outside any container
    method, _usize = _CONTAINER.unpack_from(body)
    payload = body[_CONTAINER.size:]
    if method == 0:
        return osize + pad, payload
    if method == 2:
        try:
            return osize + pad, zlib.decompress(payload)
        except zlib.error as e:
            out.damage, out.damage_offset = f"corrupt: the container at byte {pos} does not decompress ({e})", pos
            return None
    out.notes.append(f"container at byte {pos}: unknown compression {method}, skipped")
    return osize + pad, None


def _parse_objects(data: bytes, start: float, cols: FrameColumns,
                   skipped: dict[int, int]) -> tuple[int, int, str | None]:
    """The objects in ``data``, appended to ``cols``: ``(where the unread rest begins (an
    object that continues in the next container), objects read, damage or None)``; objects
    that are not frames are counted by type in ``skipped``."""
    p = 0
    n = len(data)
    nobj = 0
    while p + 16 <= n:
        if n - p >= _RUN_MIN * 48:  # a run of plain CAN messages, read with numpy at once
            q = _can_run(data, p, start, cols)
            if q != p:
                nobj += (q - p) // 48
                p = q
                continue
        if p + 48 <= n:  # the common case: a CAN_MESSAGE with a version-1 header, 48 bytes
            o = _CAN_V1.unpack_from(data, p)
            if o[0] == b"LOBJ" and o[3] == 48 and o[2] == 1 and (o[4] == 1 or o[4] == 86):
                dlc = o[11]
                cid = o[12]
                cols.ids.append(cid & _MASK29)
                cols.data.append(o[13][:dlc])
                cols.dlc.append(dlc)
                cols.extended.append(cid >= _EXT)
                cols.error.append(False)
                cols.ts.append(start + o[8] * (1e-5 if o[5] == 1 else 1e-9))
                cols.rx.append(0 if o[10] & 1 else 1)
                nobj += 1
                p += 48
                continue
        if data[p:p + 4] != b"LOBJ":
            j = data.find(b"LOBJ", p, p + 8)
            if j < 0:
                return p, nobj, "corrupt: garbage"
            p = j
            if p + 16 > n:
                break
        _s, _hsz, hver, osz, ot = _BASE.unpack_from(data, p)
        if osz < 16:
            return p, nobj, f"corrupt: an object of {osz} bytes"
        if p + osz > n:
            break  # continues in the next container
        if not _other_object(data, p, osz, hver, ot, start, cols):
            skipped[ot] = skipped.get(ot, 0) + 1
        nobj += 1
        p += osz
    return p, nobj, None


_CAN48 = None  # numpy dtype of a 48-byte CAN_MESSAGE object with a version-1 header (built on first use)


def _can48():
    import numpy as np

    global _CAN48
    if _CAN48 is None:
        _CAN48 = np.dtype([("sig", "S4"), ("hsz", "<u2"), ("hver", "<u2"), ("osz", "<u4"), ("otype", "<u4"),
                           ("tflags", "<u4"), ("cv", "<u4"), ("tstamp", "<u8"), ("ch", "<u2"),
                           ("mflags", "u1"), ("dlc", "u1"), ("cid", "<u4"), ("payload", "V8")])
    return _CAN48


def _can_run(data: bytes, p: int, start: float, cols: FrameColumns) -> int:
    """Read the run of 48-byte CAN_MESSAGE objects (version-1 header) at ``p`` in ``data``
    with numpy; return where the run ends (``p`` if there is none). Frames, directions and
    time stamps come out exactly as the object-by-object path makes them."""
    import numpy as np

    m = (len(data) - p) // 48
    a = np.frombuffer(data, dtype=_can48(), count=m, offset=p)
    ok = (a["sig"] == b"LOBJ") & (a["osz"] == 48) & (a["hver"] == 1) & ((a["otype"] == 1) | (a["otype"] == 86))
    if not ok[0]:
        return p
    r = m if ok.all() else int(np.argmin(ok))
    a = a[:r]
    t = start + a["tstamp"].astype(np.float64) * np.where(a["tflags"] == 1, 1e-5, 1e-9)
    cid = a["cid"]
    dlc = a["dlc"]
    if bool((dlc >= 8).all()):  # the usual run: whole 8-byte payloads, sliced by numpy
        cols.data.extend(a["payload"].tolist())
    else:
        cols.data.extend([data[o:o + (d if d < 8 else 8)]
                          for o, d in zip(range(p + 40, p + 40 + 48 * r, 48), dlc.tolist())])
    cols.ids.frombytes((cid & _MASK29).astype(np.int64).tobytes())
    cols.dlc.extend(dlc.tolist())
    cols.extended.extend((cid >= _EXT).tolist())
    cols.error.extend([False] * r)
    cols.ts.frombytes(t.tobytes())
    cols.rx.extend(np.where(a["mflags"] & 1, 0, 1).astype(np.uint8).tobytes())
    return p + 48 * r


def _other_object(data: bytes, p: int, osz: int, hver: int, ot: int, start: float, cols: FrameColumns) -> bool:
    """CAN error frames, CAN FD frames and header-version-2 objects (rare: not on the fast
    path), appended to ``cols``; False for an object that is not a frame (or has a header
    version this reader does not know), which the caller counts."""
    q = p + 16
    if hver == 1:
        tflags, _c, _v, tstamp = _V1.unpack_from(data, q)
        q += _V1.size
    elif hver == 2:
        tflags, _st, _v, tstamp = _V2.unpack_from(data, q)
        q += _V2.size
    else:
        return False
    if ot in _CAN_MESSAGE:
        _ch, mflags, dlc, can_id, pl = _CAN.unpack_from(data, q)
        payload, error, rx = pl[:dlc], False, 0 if mflags & 1 else 1
    elif ot == _CAN_ERROR_EXT:
        m = _ERR.unpack_from(data, q)
        dlc, can_id, pl = m[5], m[7], m[9]
        payload, error, rx = pl[:dlc], True, 1
    elif ot == _CAN_FD_MESSAGE:
        _ch, mflags, fd_dlc, can_id, _fl, _bl, _fdf, valid, pl = _CAN_FD.unpack_from(data, q)
        payload, dlc, error, rx = pl[:valid], _DLC2LEN[fd_dlc & 15], False, 0 if mflags & 1 else 1
    elif ot == _CAN_FD_MESSAGE_64:
        can_id, payload, dlc, rx = _fd64(data, p, q, osz)
        error = False
    else:
        return False
    cols.ids.append(can_id & _MASK29)
    cols.data.append(payload)
    cols.dlc.append(dlc)
    cols.extended.append(bool(can_id & _EXT))
    cols.error.append(error)
    cols.ts.append(start + tstamp * (1e-5 if tflags == 1 else 1e-9))
    cols.rx.append(rx)
    return True


def _fd64(data: bytes, p: int, q: int, osz: int) -> tuple[int, bytes, int, int]:
    """``(id with its extended flag, payload, length, rx)`` of the CAN_FD_MESSAGE_64 object at
    ``p`` whose fields start at ``q``. The data follows the fields, up to the extended-data part
    when the object has one; a payload announced longer than the data present is padded with
    zero bytes (as Vector's own reader does)."""
    (_ch, fd_dlc, valid, _tx, can_id, _fl, _flags, _b1, _b2, _o1, _o2, _bits, direction, ext_offset,
     _crc) = _CAN_FD64.unpack_from(data, q)
    first = q + _CAN_FD64.size
    end = p + (ext_offset or osz)
    payload = data[first:min(first + valid, end)].ljust(valid, b"\x00")
    return can_id, payload, _DLC2LEN[fd_dlc & 15], 0 if direction else 1


def _check_complete(out: LogData, head: _FileHeader) -> None:
    """A finalised header says how big the file is and how many objects it holds: a file
    read to its end without damage but short of either was truncated."""
    if out.damage is not None or not head.finalised:
        return
    if out.file_size < head.file_size:
        out.damage = (f"truncated: the file has {out.file_size} bytes, its header says {head.file_size}; "
                      f"read {out.objects_read} of {head.objects} objects")
        out.damage_offset = out.file_size
    elif out.objects_read < head.objects:
        out.damage = f"truncated: read {out.objects_read} of the {head.objects} objects the header announces"
        out.damage_offset = out.bytes_read
