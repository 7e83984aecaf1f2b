"""A log's frames cut into the runtime's control cycles.

The recorder logs per cycle the received frames (``is_rx=True``) and then the runtime's
command and status frames (``is_rx=False``). Received frames accumulate; a *sent* frame
with the command ID closes a cycle and the status frame after it belongs to the same cycle
(a status without a command: that cycle's command send failed, so the next cycle gets
``tx_failed`` — or, for command messages sent every N cycles (their ``period_s``), the cycle
was not due: the replay engine keeps ``tx_failed`` only after a cycle whose step sent a command). A unit with further command messages (``protocol.command_extra``, e.g. a mode
request beside the torque) has them sent after the command and before the status: each such
frame belongs to the cycle its command opened (one sent while no command is open, its command
send having failed, to the cycle the next status opens), and ``Cycles.extra`` keeps them per
cycle for the comparison; a cycle without one of them had that send fail, so the next cycle
gets ``tx_failed`` too, as live. The cycle index comes from the status frame's MissedCycles
(cumulative, mod 256): ``k_j = k_{j-1} + 1 + ΔMissed``, and ΔLateCycles gives ``CycleInputs.late``.
Without a status frame in (nearly) every cycle the command timestamps are rounded to the
120 Hz grid instead (late flags are then unknown and taken as false; a log of command messages
sent every N cycles then has only its due cycles, the ones between them taken as missed). A log without any
sent command frames is cut into cycles on the grid of the received frames' timestamps.
The time passed to the step is ``k · period`` exactly, as live.

Direction: a frame with the command ID is the runtime's own only when it is marked sent
(``is_rx=False``); a *received* frame with the command ID is a foreign controller's and
goes into the step's frames (which faults as live). A log without direction flags (every
frame marked received, e.g. a plain ``candump -l``) cannot tell them apart: there, every
frame with the command, a further command or the status ID is taken as the runtime's own.

Error frames in the log are passed to the step (which treats them as bus errors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import itemgetter

from .layout import ReplayLayout, layout_of
from .logdata import LogData
from .nogc import gc_paused

INDEX_FROM_STATUS = "status MissedCycles"
INDEX_FROM_COMMANDS = "command time stamps on the 120 Hz grid (no status frame every cycle)"
INDEX_FROM_RECEIVED = "received frame time stamps on the 120 Hz grid (no command frames in the log)"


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
    index_source: str = INDEX_FROM_STATUS
    final_frame: bytes | None = None
    trailing_frames: int = 0
    own_other: int = 0  # runtime frames with neither a command nor the status ID
    foreign_commands: int = 0
    # per cycle, the recorded payloads of the further command messages (ReplayLayout.extra_ids), in
    # their order (None: not in the log); empty when the protocol has none or the log no commands
    extra: list = field(default_factory=list)
    final_extra: tuple = ()  # the final zero frame's further command messages (None: not in the log)


def frame_columns(log: LogData):
    """(ids, extended, error) of every frame as numpy arrays: the reader's (``log.columns``),
    or made from the frames (and kept) when the log's frames are another list since."""
    import numpy as np

    frames = log.frames
    cached = log.columns
    if cached is not None and cached[0] is frames and cached[1].size == len(frames):
        return cached[1:]
    n = len(frames)
    ids = np.fromiter(map(itemgetter(0), frames), dtype=np.int64, count=n)
    ext = np.fromiter(map(itemgetter(3), frames), dtype=bool, count=n)
    err = np.fromiter(map(itemgetter(4), frames), dtype=bool, count=n)
    log.columns = (frames, ids, ext, err)
    return ids, ext, err


def reconstruct(params, log: LogData) -> Cycles:
    """The log's frames cut into control cycles (see the module docstring); ``params`` are
    the step's parameters."""
    return cut_cycles(layout_of(params), log)


def cut_cycles(lay: ReplayLayout, log: LogData) -> Cycles:
    """:func:`reconstruct` with the replay's view of the parameters."""
    with gc_paused():
        rx, own, foreign = _directions(lay, log)
        if _alternates(lay, log, own):
            c = _split_alternating(log.frames, own, len(lay.extra_ids))
        else:
            c = _split_any(lay, log.frames, own)
        c.foreign_commands = foreign
        if not c.cmd:
            _grid_cycles(lay, log, c, rx)
            return c
        _take_final_frame(lay, c)
        _index_cycles(lay, c)
        return c


def _directions(lay: ReplayLayout, log: LogData):
    """(received mask, positions of the runtime's own frames, received frames with the
    command ID) — without direction flags every command/status-ID frame is the runtime's."""
    import numpy as np

    ids, _ext, err = frame_columns(log)
    rx = np.frombuffer(bytes(log.rx), dtype=np.uint8).astype(bool) if len(log.rx) else np.zeros(0, bool)
    if not log.has_direction:
        own = (ids == lay.command_id) | (ids == lay.status_id)
        for fid in lay.extra_ids:
            own |= ids == fid
        rx = ~(own & ~err)
    foreign = int(np.count_nonzero(rx & (ids == lay.command_id)))
    return rx, np.flatnonzero(~rx), foreign


def _alternates(lay: ReplayLayout, log: LogData, own) -> bool:
    """The runtime's frames are command, status, command, status, ... with each status
    right after its command (the recorder's own layout); with further command messages,
    command, its further messages in their order, status, ... The last group may stop
    short of its status (the final zero frame: a command and its further messages)."""
    import numpy as np

    if lay.status_id < 0 or own.size < 2:
        return False
    oid = frame_columns(log)[0][own]
    pattern = (lay.command_id, *lay.extra_ids, lay.status_id)
    s = len(pattern)
    m = int(own.size)
    h = m // s * s
    if not bool(np.all(own[s - 1:h:s] == own[0:h:s] + (s - 1))):  # each group's frames back to back
        return False
    if not all(bool(np.all(oid[i:h:s] == fid)) for i, fid in enumerate(pattern)):
        return False
    return all(int(oid[h + i]) == pattern[i] for i in range(m - h))


def _split_alternating(frames: list, own, n_extra: int = 0) -> Cycles:
    """Cycles of an alternating log (see :func:`_alternates`), without a Python loop per frame;
    ``n_extra`` further command messages after each command."""
    s = 2 + n_extra
    cp = own[0::s].tolist()
    sp = own[s - 1::s].tolist()
    starts = [0] + [i + 1 for i in sp[: len(cp) - 1]]
    c = Cycles([frames[a:b] for a, b in zip(starts, cp)], [frames[i][1] for i in cp],
               [frames[i][1] for i in sp] + [None] * (len(cp) - len(sp)), [frames[i][5] for i in cp],
               [], [], [], [])
    if n_extra:
        columns = []
        for i in range(n_extra):
            col = [frames[p][1] for p in own[1 + i::s].tolist()]
            columns.append(col + [None] * (len(cp) - len(col)))
        c.extra = list(zip(*columns))
    c.trailing_frames = len(frames) - int(own[-1]) - 1
    return c


def _split_any(lay: ReplayLayout, frames: list, own) -> Cycles:
    """Cycles of any order of runtime frames: lost commands or statuses, received frames
    between a command and its status (they belong to the next cycle), other own frames;
    further command messages to the cycle of the command before them (see the module text)."""
    c = Cycles([], [], [], [], [], [], [], [])
    extra_at = {fid: i for i, fid in enumerate(lay.extra_ids)}
    no_extra = (None,) * len(extra_at)
    pending = list(no_extra)  # further command messages sent while no command was open
    last_open = False  # the last cycle has a command and still waits for its status
    carry: list = []  # received frames before a runtime frame that is neither command nor status
    start = 0  # first received frame not yet in a cycle
    for pos in own.tolist():
        f = frames[pos]
        fid = f[0]
        if fid == lay.command_id or (fid == lay.status_id and not last_open):
            # a command opens a cycle; a status without a command: that cycle's command send failed
            c.frames.append(carry + frames[start:pos] if carry else frames[start:pos])
            carry = []
            is_cmd = fid == lay.command_id
            c.cmd.append(f[1] if is_cmd else None)
            c.status.append(None if is_cmd else f[1])
            c.t_rec.append(f[5])
            if extra_at:
                if is_cmd:  # further messages of a cycle whose command and status were both lost
                    c.own_other += len(pending) - pending.count(None)
                c.extra.append(list(no_extra) if is_cmd else pending)
                pending = list(no_extra)
            last_open = is_cmd
        elif fid == lay.status_id:
            c.status[-1] = f[1]
            if pos > start:  # received frames between command and status: the next cycle's
                carry += frames[start:pos]
            last_open = False
        elif fid in extra_at:
            (c.extra[-1] if last_open else pending)[extra_at[fid]] = f[1]
            carry += frames[start:pos]
        else:
            c.own_other += 1
            carry += frames[start:pos]
        start = pos + 1
    c.trailing_frames = len(carry) + len(frames) - start
    c.extra = [tuple(e) for e in c.extra]
    return c


def _take_final_frame(lay: ReplayLayout, c: Cycles) -> None:
    """The final zero frame (sent after the loop) is a command without a status: not a cycle."""
    n = len(c.cmd)
    with_status = n - c.status.count(None)
    if (lay.status_id >= 0 and n >= 2 and c.status[-1] is None and c.cmd[-1] is not None
            and with_status >= 0.9 * (n - 1)):
        c.final_frame = c.cmd.pop()
        c.trailing_frames += len(c.frames.pop())
        c.status.pop()
        c.t_rec.pop()
        if c.extra:
            c.final_extra = tuple(c.extra.pop())


def _index_cycles(lay: ReplayLayout, c: Cycles) -> None:
    """Cycle index, missed and late cycles, failed sends: from the status counts when there
    is a status frame in (nearly) every cycle, else from the command time stamps."""
    n = len(c.cmd)
    with_status = n - c.status.count(None)
    status_ok = lay.status_id >= 0 and n > 0 and with_status >= 0.98 * n and lay.status_every == 1
    if not (status_ok and lay.missed_index >= 0):
        _index_from_timestamps(lay, c)
        c.index_source = INDEX_FROM_COMMANDS
        return
    if (with_status == n and lay.status_length == 8 and None not in c.cmd
            and all(len(s) == 8 for s in c.status) and not any(None in e for e in c.extra)):
        _index_from_status_counts(lay, c)
    else:
        _index_from_status_frames(lay, c)
    c.index_source = INDEX_FROM_STATUS


def _index_from_status_counts(lay: ReplayLayout, c: Cycles) -> None:
    """Every cycle has its command and an 8-byte status: the counts straight from the
    payload integers, vectorised."""
    import numpy as np

    raw = b"".join(c.status)
    n = len(c.status)

    def counts(fld):
        x = np.frombuffer(raw, dtype=">u8" if fld.big_endian else "<u8")
        return ((x >> np.uint64(fld.shift)) & np.uint64(fld.mask)).astype(np.int64)

    dm = np.diff(counts(lay.missed_field), prepend=0) % 256
    c.k.extend((np.cumsum(dm + 1) - 1).tolist())
    c.missed.extend(dm.tolist())
    if lay.late_field is not None:
        c.late.extend((np.diff(counts(lay.late_field), prepend=0) % 256 > 0).tolist())
    else:
        c.late.extend([False] * n)
    c.tx_failed.extend([False] * n)


def _index_from_status_frames(lay: ReplayLayout, c: Cycles) -> None:
    """Some cycles lack their command or status: the status frames decoded one by one."""
    check, mi, li = lay.status_check, lay.missed_index, lay.late_index
    prev_k, prev_m, prev_l = -1, 0, 0
    prev_tx_failed = 0
    for j, s in enumerate(c.status):
        dm = 0
        lt = False
        if s is not None and check is not None:  # (a status id has its check)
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
        c.k.append(kj)
        c.missed.append(dm)
        c.late.append(lt)
        c.tx_failed.append(prev_tx_failed)
        # CycleInputs.tx_failed bits, as live sets them: 1 command (or a further command message) lost,
        # 2 status lost
        prev_tx_failed = (1 if _command_lost(c, j) else 0) | (2 if s is None else 0)
        prev_k = kj


def _index_from_timestamps(lay: ReplayLayout, c: Cycles) -> None:
    """No status frame every cycle: the command time stamps rounded to the cycle grid."""
    T = lay.period
    t0 = c.t_rec[0]
    prev_k = -1
    prev_tx_failed = False
    for j, t in enumerate(c.t_rec):
        kj = int(round((t - t0) / T))
        if kj <= prev_k:
            kj = prev_k + 1
        c.k.append(kj)
        c.missed.append(kj - prev_k - 1)
        c.late.append(False)
        c.tx_failed.append(prev_tx_failed)
        prev_tx_failed = _command_lost(c, j)
        prev_k = kj


def _command_lost(c: Cycles, j: int) -> bool:
    """Cycle ``j``'s command, or one of its further command messages, is not in the log (its send failed)."""
    return c.cmd[j] is None or (bool(c.extra) and None in c.extra[j])


def _grid_cycles(lay: ReplayLayout, log: LogData, c: Cycles, rx) -> None:
    """No runtime frames at all: cut the received frames into cycles on the 120 Hz grid."""
    T = lay.period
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
    c.index_source = INDEX_FROM_RECEIVED
