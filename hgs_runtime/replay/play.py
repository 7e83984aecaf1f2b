"""Real-time playback of a log onto a bus, on the log's own schedule."""

from __future__ import annotations

import time
from array import array

from ..core.frames import is_fd_payload
from .logdata import LogData


def play(log: LogData, bus, *, speed: float = 1.0, all_frames: bool = False, clock=time.perf_counter,
         progress=None, stop=None, lead_s: float = 0.05, spin_s: float = 0.001, datagrams=None) -> dict:
    """Send the log's frames onto ``bus`` on an absolute schedule ``t_wall0 + (ts − ts0)/speed``.

    Every frame's send time is computed from the first frame's, never from the previous
    send, so there is no drift over long logs; pauses are kept (scaled by ``speed``).
    By default only the frames the runtime received (``is_rx``) are played, so a live
    runtime on the bus can consume them; ``all_frames`` plays the runtime's too. Frames
    whose time stamp goes backwards are sent at once. Error frames are not sent.

    The network feed's records (frames on its reserved identifiers) are datagrams, not CAN
    frames: ``datagrams(arbitration_id, data) -> bool`` sends them (None: they are skipped,
    counted in ``records_skipped``).
    """
    import can

    from ..protocol.datagrams import UDP_IDS

    if not speed > 0:
        raise ValueError(f"speed: expected a number > 0, got {speed!r}")
    idx = frames_to_play(log, all_frames)
    skipped_err = sum(1 for f in log.frames if f[4])
    if not idx:
        return {"frames_sent": 0, "send_errors": 0, "error_frames_skipped": skipped_err}
    frames, ts = log.frames, log.ts
    ts0 = ts[idx[0]]
    inv = 1.0 / speed
    sleep = time.sleep
    late = array("d")
    errors = 0
    records_skipped = 0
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
        if f[3] and f[0] in UDP_IDS:
            if datagrams is None:
                records_skipped += 1
                continue
            late.append(clock() - target)
            if not datagrams(f[0], f[1]):
                errors += 1
            continue
        fd = is_fd_payload(f[1])
        msg = can.Message(arbitration_id=f[0], is_extended_id=f[3], data=f[1], dlc=f[2], is_fd=fd, bitrate_switch=fd,
                          timestamp=time.time())
        late.append(clock() - target)
        try:
            bus.send(msg, timeout=0.01)
        except (can.CanError, OSError):
            errors += 1
        if progress is not None and n % every == 0:
            progress.update(n)
    if progress is not None:
        progress.close()
    return {
        "frames_sent": len(late) - errors,
        "send_errors": errors,
        "error_frames_skipped": skipped_err,
        "records_skipped": records_skipped,
        "speed": speed,
        "log_duration_s": ts[idx[-1]] - ts0,
        "wall_duration_s": clock() - t_wall0,
        **_lateness(late),
    }


def frames_to_play(log: LogData, all_frames: bool = False) -> list[int]:
    """Positions of the frames :func:`play` sends: the received ones (all with
    ``all_frames``), error frames aside."""
    rx, frames = log.rx, log.frames
    return [i for i in range(len(frames)) if (all_frames or rx[i]) and not frames[i][4]]


def _lateness(late) -> dict:
    s = sorted(late)
    if not s:
        return {"lateness_median_s": None, "lateness_p99_s": None, "lateness_max_s": None}
    return {
        "lateness_median_s": s[len(s) // 2],
        "lateness_p99_s": s[min(len(s) - 1, int(0.99 * (len(s) - 1) + 0.5))],
        "lateness_max_s": s[-1],
    }
