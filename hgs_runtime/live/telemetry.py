"""Telemetry out of the loop, never into it: one small JSON datagram per cycle to a loopback port.

:class:`TelemetrySender` is an ``on_cycle`` hook (``hgs run --telemetry PORT``): after each cycle it
takes the cycle record the step already built and sends a compact record of it (:func:`telemetry_record`)
to ``127.0.0.1:PORT``, where ``hgs monitor`` listens: the loop thread hands the cycle to a thread of
the sender's own, which makes the record and sends it. The socket is non-blocking: a send that
would block (the receiver is slow, its buffer is full) or fails (nobody listens) is dropped and
counted, never waited for and never retried. The hook never raises: an error of its own is counted
as a dropped record too, so a broken monitor can neither stall the loop nor stop it.

The record (format :data:`TELEMETRY_VERSION`; SI units, ISO 8855 signs; a value that is not finite
is ``null``), built by name:

=================  ==============================================================================
``v``, ``k``, ``t`` format version, cycle, the cycle's nominal time (s)
``wall``           ``time.time()`` when the record was made (s): the monitor's latency reference
``state``          supervisor state name; ``fault``, ``inhibit``: their names (``NONE``)
``preset``, ``k1`` the preset in force (its name, null: the config's own gains) and its K1
``e_y``, ``e_th``  lateral error at the near point (m), heading error at the far point (rad),
``de_y``, ``de_th`` and their filtered derivatives
``terms``          the four terms of the law, N·m: a1·e_y, a2·ė_y, a3·e_θ, a4·ė_θ (times K1)
``cmd``, ``applied``, ``driver``  commanded guidance torque, the unit's motor torque, the driver's torque (N·m)
``wheel``, ``speed`` wheel angle (rad), vehicle speed (m/s)
``pose``           [x, y, yaw] of the vehicle (m, m, rad)
``near``, ``far``  the look-ahead points [x, y] (along the yaw; the record carries no sideslip)
``offset``, ``station`` lateral offset from the centreline (m), station along it (m)
``enable``, ``requested`` the command's Enable, the host's request
``late``, ``missed`` the loop's late and missed cycles so far; ``lateness`` this cycle's (s)
``rejected``       rejected input frames so far, by feed (message) and reason: {feed: {reason: n}}
``dropped``        telemetry records this sender dropped so far
``session``        the experiment session's progress, when one runs (see :meth:`TelemetrySender.set_session`)
=================  ==============================================================================

A run that is not live, a lock-step simulation (``hgs sim --telemetry``) or a replay (``hgs replay
--telemetry``), steps far faster than real time: sent as fast as it runs, its records would only
flood the monitor and be dropped. :class:`Paced` sends them at ``speed`` times real time instead,
by their cycle time, so the monitor shows the run as if it were live; its ``lateness`` is the
pacer's own, how late a record went out against that schedule. A simulation's records go out once
it has run (from :func:`recorded_outputs`: the cycle record carries the commanded torque and Enable);
a replay's as it steps, with the rejected frames of each cycle.
"""

from __future__ import annotations

import json
import math
import queue
import socket
import threading
import time
from typing import Callable, NamedTuple

from ..core.supervisor import Fault, Inhibit, State

TELEMETRY_VERSION = 1
TELEMETRY_ADDRESS = "127.0.0.1"  # loopback only: the monitor runs on the experiment PC
MAX_TELEMETRY_BYTES = 4096  # a record is about 700 bytes; the monitor refuses anything longer
MAX_REJECTION_KEYS = 32  # feed × reason pairs counted; a further pair is counted under "other"
MAX_PENDING = 240  # cycles waiting for the sender thread (2 s at 120 Hz); a further one is dropped

_STATE_NAMES = {int(s): s.name for s in State}
_FAULT_NAMES = {int(f): f.name for f in Fault}
_INHIBIT_NAMES = {int(i): i.name for i in Inhibit}


def finite(value: float, digits: int = 5) -> float | None:
    """``value`` rounded to ``digits``, or None when it is not finite (JSON has no NaN)."""
    return round(value, digits) if math.isfinite(value) else None


class LookAhead:
    """The look-ahead times and the preset names and gains of a run, for the record."""

    def __init__(self, params) -> None:
        cfg = params.config
        self.t_near = cfg.lane.t_near  # s
        self.t_far = cfg.lane.t_far  # s
        host = cfg.host
        self.preset_names = tuple(host.preset_names)
        self.preset_k1 = tuple(g.k1 for g in host.preset_gains)
        self.own_k1 = host.gains.k1

    def preset(self, index: int) -> tuple[str | None, float]:
        """(name, K1) of the preset index in force (-1: the config's own gains)."""
        if 0 <= index < len(self.preset_names):
            return self.preset_names[index], self.preset_k1[index]
        return None, self.own_k1

    def points(self, x: float, y: float, yaw: float, speed: float) -> tuple[list | None, list | None]:
        """The near and far points of a vehicle at (x, y) moving along ``yaw`` at ``speed``."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw) and math.isfinite(speed)):
            return None, None
        c, s = math.cos(yaw), math.sin(yaw)
        dn, df = speed * self.t_near, speed * self.t_far
        return [finite(x + dn * c, 3), finite(y + dn * s, 3)], [finite(x + df * c, 3), finite(y + df * s, 3)]


def telemetry_record(rec, out, look: LookAhead, *, lateness_s: float, late: int, missed: int,
                     rejected: dict, dropped: int, wall: float, session: dict | None = None) -> dict:
    """The telemetry record of one cycle (see the module text), from its cycle record ``rec`` and
    outputs ``out``."""
    preset, k1 = look.preset(rec.preset)
    near, far = look.points(rec.x_m, rec.y_m, rec.yaw_rad, rec.speed_mps)
    record = {
        "v": TELEMETRY_VERSION, "k": rec.cycle, "t": round(rec.t_s, 6), "wall": round(wall, 6),
        "state": _STATE_NAMES.get(rec.state, str(rec.state)), "fault": _FAULT_NAMES.get(rec.fault, str(rec.fault)),
        "inhibit": _INHIBIT_NAMES.get(rec.inhibit, str(rec.inhibit)), "preset": preset, "k1": finite(k1),
        "e_y": finite(rec.e_y_m), "e_th": finite(rec.e_theta_rad),
        "de_y": finite(rec.de_y_mps), "de_th": finite(rec.de_theta_radps),
        "terms": [finite(rec.term_lateral_nm), finite(rec.term_lateral_rate_nm), finite(rec.term_heading_nm),
                  finite(rec.term_heading_rate_nm)],
        "cmd": finite(out.torque), "applied": finite(rec.motor_torque_nm), "driver": finite(rec.driver_torque_nm),
        "wheel": finite(rec.wheel_angle_rad), "speed": finite(rec.speed_mps, 3),
        "pose": [finite(rec.x_m, 3), finite(rec.y_m, 3), finite(rec.yaw_rad)], "near": near, "far": far,
        "offset": finite(rec.lateral_offset_m), "station": finite(rec.station_m, 2),
        "enable": bool(out.enable), "requested": bool(rec.requested),
        "late": late, "missed": missed, "lateness": finite(lateness_s, 7),
        "rejected": rejected, "dropped": dropped,
    }
    if session is not None:
        record["session"] = session
    return record


class TelemetrySender:
    """The loop's ``on_cycle`` hook that sends each cycle's telemetry record to a loopback port.

    The loop thread only hands the cycle on (a queue put: its record and outputs are immutable);
    a thread of its own, ``hgs-telemetry``, makes the record and sends it, as the event thread
    logs the events (:class:`~hgs_runtime.live.loop.EventLog`), so the loop pays neither the JSON
    nor the socket. A cycle that finds :data:`MAX_PENDING` cycles still waiting is dropped; a
    send that would block or fails is dropped; either is counted in :attr:`dropped`, never waited
    for. Nothing here raises into the loop."""

    def __init__(self, params, port: int, address: str = TELEMETRY_ADDRESS) -> None:
        self.look = LookAhead(params)
        self.target = (address, port)
        self.sock = socket.socket(socket.AF_INET6 if ":" in address else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sent = 0
        self.refused_by_queue = 0  # counted by the loop thread: the sender fell MAX_PENDING cycles behind
        self.refused_by_socket = 0  # counted by the sender thread: would block, failed, too long, no record
        self.late = 0
        self.missed = 0
        self.rejected: dict[str, dict[str, int]] = {}
        self._pairs = 0
        self.session: dict | None = None
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._run, name="hgs-telemetry", daemon=True)
        self.thread.start()

    @property
    def dropped(self) -> int:
        """Records not sent: the queue's and the socket's."""
        return self.refused_by_queue + self.refused_by_socket

    def set_session(self, participant: str | None, trial: int | str | None, of: int | None,
                    condition: str | None) -> None:
        """The experiment session's progress, carried in every record from now on: the participant,
        the trial (its number or id) of ``of`` trials (None: not known), the condition."""
        self.session = {"participant": participant, "trial": trial, "of": of, "condition": condition}

    def __call__(self, rec, out, timing, received=(), sent=()) -> None:
        try:
            if self.queue.qsize() >= MAX_PENDING:
                self.refused_by_queue += 1
                return
            self.queue.put((rec, out, timing, time.time()))
        except Exception:  # noqa: BLE001 - never the loop's problem
            self.refused_by_queue += 1

    def _run(self) -> None:
        get = self.queue.get
        while True:
            item = get()
            if item is None:
                return
            self._send(*item)

    def _send(self, rec, out, timing, wall: float) -> None:
        try:
            self._count(rec, out, timing)
            record = telemetry_record(rec, out, self.look, lateness_s=timing[0], late=self.late, missed=self.missed,
                                      rejected=self.rejected, dropped=self.dropped, wall=wall,
                                      session=self.session)
            data = json.dumps(record, separators=(",", ":")).encode("ascii")
            if len(data) > MAX_TELEMETRY_BYTES:
                self.refused_by_socket += 1
                return
            self.sock.sendto(data, self.target)
            self.sent += 1
        except Exception:  # noqa: BLE001 - would block, nobody listens, no record: dropped
            self.refused_by_socket += 1

    def _count(self, rec, out, timing) -> None:
        self.missed += timing[2]
        if rec.late:
            self.late += 1
        for feed, reason in out.rejections:
            by_reason = self.rejected.get(feed)
            if by_reason is None or reason not in by_reason:
                if self._pairs >= MAX_REJECTION_KEYS:
                    feed, reason = "other", "other"
                    by_reason = self.rejected.get(feed)
                else:
                    self._pairs += 1
                if by_reason is None:
                    by_reason = self.rejected[feed] = {}
            by_reason[reason] = by_reason.get(reason, 0) + 1

    def summary(self) -> dict:
        return {"telemetry_sent": self.sent, "telemetry_dropped": self.dropped}

    def close(self, timeout: float = 1.0) -> None:
        """Send what is waiting (for up to ``timeout``), then close the socket."""
        self.queue.put(None)
        self.thread.join(timeout)
        self.sock.close()


class RecordedOutputs(NamedTuple):
    """The part of a cycle's outputs a telemetry record reads, taken from the cycle record alone
    (a simulation's records once it has run, a trial's cycle table): the command's torque and
    Enable; the rejected frames by feed and reason are not in a cycle record."""

    torque: float
    enable: bool
    rejections: tuple = ()


def recorded_outputs(rec) -> RecordedOutputs:
    """The outputs a telemetry record reads, from the cycle record ``rec`` (its guidance torque is
    the command's torque, its Enable the command's)."""
    return RecordedOutputs(torque=rec.guidance_torque_nm, enable=rec.enable)


class Paced:
    """Hands the cycles of a run that is not live to ``sender`` (a :class:`TelemetrySender`) at
    ``speed`` times real time: ``paced(rec, out)`` waits until the cycle's time, counted from the
    first cycle's, is due (``t / speed`` after the first call), then sends. A record due already
    (the run fell behind its schedule) goes out at once, with how late it is as its lateness; the
    pacer never skips a cycle to catch up."""

    def __init__(self, sender: Callable, speed: float = 1.0, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not speed > 0.0:
            raise ValueError(f"speed: expected a factor > 0, got {speed!r}")
        self.sender = sender
        self.speed = speed
        self.clock = clock
        self.sleep = sleep
        self.start: float | None = None  # the clock at the first cycle
        self.t0 = 0.0  # the first cycle's time (s)

    def __call__(self, rec, out) -> None:
        now = self.clock()
        if self.start is None:
            self.start, self.t0 = now, rec.t_s
        due = self.start + (rec.t_s - self.t0) / self.speed
        if due > now:
            self.sleep(due - now)
            now = self.clock()
        self.sender(rec, out, (max(0.0, now - due), 0.0, rec.missed))


def publish_records(records, paced: Paced, progress=None) -> None:
    """A finished run's cycle ``records`` through ``paced``, in cycle order (``progress``: a
    :class:`~hgs_runtime.progress.Progress` over them, closed at the end)."""
    n = len(records)
    every = max(1, n // 200)
    try:
        for i, rec in enumerate(records):
            paced(rec, recorded_outputs(rec))
            if progress is not None and i % every == 0:
                progress.update(i / n)
    finally:
        if progress is not None:
            progress.close()
