"""Helpers for the HIL scenario tests (``test_hil_scenarios.py``).

The runtime (``hgs run``) and the emulated steering unit + driving simulator
(``hgs emulate``) run as separate processes on a vcan interface; the test process
watches the bus through a socket of its own and plays the experiment host
(``HGS_Control`` frames: enable request, fault reset) and the misbehaving third
parties (error frames, a flood, a full transmit queue).

The emulated guest is slow (python imports take tens of seconds, one emulated CPU
is shared by every process), so the test process does as little as it can while
the scenario runs:

``BusTap``       a raw CAN socket with a large kernel receive buffer. Frames (with
                 their kernel receive timestamps) wait in the kernel and are read in
                 a batch after the scenario, so the observer costs the processes under
                 test no CPU while they run. The kernel's drop counter
                 (SO_RXQ_OVFL) proves nothing was lost.
``WarmProcess``  a child that imports the runtime's modules, then blocks on a FIFO
                 until the test starts it: it then calls ``hgs_runtime.cli.main``
                 (what the ``hgs`` console script calls) with the ``hgs`` arguments.
                 All children import in parallel at the start, and each starts when
                 the scenario needs it, so ``--inject`` times (relative to the
                 emulator's start) fall where the timeline wants them.
``Proto``        the protocol codecs of ``config/hil-vcan.yaml`` and decoders of the
                 observed frames.
``rate_violations``  an independent re-statement of the rate rule (docs/safety.md), applied
                 to consecutive observed command frames.
"""

from __future__ import annotations

import errno
import json
import math
import os
import socket
import struct
import subprocess
import time
from pathlib import Path
from typing import Iterable, NamedTuple

import can

from hgs_runtime.configuration.settings import load_config
from hgs_runtime.protocol import RejectReason

from .conftest import REPO, SLOW_FACTOR, HilProcess, venv_python

CONFIG = REPO / "config" / "hil-vcan.yaml"
# Python under TCG emulation is slow, and slowest where the step is: one control step costs
# about 1 ms of the emulated CPU in a hot loop and 5 ms in the live loop (every process
# switch empties the emulator's caches); a whole runtime cycle costs about 11 ms and one of
# the plant about 10 ms. With one guest CPU for both (and the observer, the control host,
# the flooder) 60 Hz asks for ~125 % of it, so the emulated guest (tools/vcan-test sets
# HGS_VCAN_GUEST=1) runs the scenario suite at 30 Hz, about 65 %; every tolerance below is
# in periods or frames. Natively (a lab machine with vcan) it runs at the protocol's 120 Hz.
# HGS_HIL_RATE_HZ overrides.
IN_GUEST = os.environ.get("HGS_VCAN_GUEST") == "1"
RATE_HZ = float(os.environ.get("HGS_HIL_RATE_HZ") or (30.0 if IN_GUEST else 120.0))
PERIOD = 1.0 / RATE_HZ
# The emulated unit's command timeout (sim.unit_command_timeout_s): the protocol's 50 ms, as
# the issue asks, also at 30 Hz, where it is 1.5 periods: a command frame later than that
# makes the unit apply 0 N·m for a moment (counted as emulator_command_timeouts); the runtime
# is not affected (the unit stays ready), and only the SIGKILL check looks at applied torque.
UNIT_TIMEOUT_S = 0.05

# A course with a long bend, so that guidance has real work to do (about 0.5 N·m
# with hg-normal in the steady state) and the torque bound, rate limit, ramp-outs
# and the unit's applied torque are checked on clearly non-zero torques. The
# shipped chapter-4 course starts with a 1000 m straight on which the torque stays
# near 0. Written to the test's temporary folder.
ARC_COURSE = """\
name: hil-arc
description: >-
  HIL scenario course: 20 m straight, a left bend of radius 300 m and 1700 m (about
  325 deg, 102 s at 60 km/h), a 300 m straight. Two 3.6 m lanes, ego lane the left one.
lane_width_m: 3.6
lanes: 2
ego_lane: 1
speed_kmh: 60
start: {x_m: 0, y_m: 0, heading_deg: 0}
segments:
  - {type: straight, length_m: 20}
  - {type: arc, length_m: 1700, radius_m: 300, turn: left}
  - {type: straight, length_m: 300}
"""

FLOOD_ID = 0x7F0  # no mapped message uses it

# A flood source as light as python allows: one raw socket, one pre-packed frame,
# paced to `rate` frames/s in 0.5 ms slices.
FLOODER = r"""
import json, os, socket, struct, sys, time
channel, rate, duration, fid, go = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4], 0), sys.argv[5]
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, b"")  # receives nothing itself
s.bind((channel,))
frame = struct.pack("=IB3x8s", fid, 8, b"\xa5" * 8)
print("hil_warm", flush=True)
with open(go) as f:
    f.read(1)
try:
    os.setpriority(os.PRIO_PROCESS, 0, int(sys.argv[6]))
except OSError:
    pass
send = s.send
t0 = time.monotonic()
t_wall0 = time.time()
n = errors = 0
while True:
    el = time.monotonic() - t0
    if el >= duration:
        break
    due = min(int(el * rate) + 1, n + max(1, int(rate * 0.002)))  # no catch-up burst past the end
    while n < due:
        try:
            send(frame)
        except OSError:
            errors += 1
            break
        n += 1
    time.sleep(0.0005)
print(json.dumps({"flood_sent": n, "flood_errors": errors, "flood_start": t_wall0,
                  "flood_stop": time.time()}), flush=True)
"""

WARM = r"""
import os, sys
go, prio, nice = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
import can, cantools, yaml, structlog
import hgs_runtime.cli as cli
import hgs_runtime.live.loop, hgs_runtime.configuration.params, hgs_runtime.recording.recorder, hgs_runtime.sim.emulator
print("hil_warm", flush=True)
with open(go) as f:  # a FIFO: blocks, costing no CPU, until the test writes to it
    f.read(1)
try:
    if nice:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    if prio:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
except (OSError, AttributeError) as e:
    print(f"hil: priority refused: {e}", flush=True)
sys.argv = ["hgs", *sys.argv[4:]]
sys.exit(cli.main(sys.argv[1:]))
"""

# The emulated steering unit and simulator stand for separate hardware, which the
# runtime's CPU load cannot delay. In the guest they share one emulated CPU with the
# runtime, so the emulator runs SCHED_FIFO (root in the VM; ignored where refused):
# otherwise its frames come late whenever the runtime is busy, and the runtime
# rightly reports them stale.
PLANT_PRIORITY = 50
# The experiment host's heartbeat and the test's own `tc` commands stand for other
# machines too; they get a better nice value than the runtime (not real-time: a
# real-time task that cannot keep up would starve the whole guest).
HOST_NICE = -10
RUNTIME_NICE = -5
# The flood's sender pays for vcan's delivery of every frame (on a real bus the wire
# carries it), so on the guest's one CPU a flooder at the runtime's own priority
# measures the runtime's share of a CPU, not its handling of a flood: the flooder gets
# what the plant and the runtime leave (its achieved rate is reported).
FLOOD_NICE = 10


def scaled(seconds: float) -> float:
    return seconds * SLOW_FACTOR


def write_course(folder: Path) -> Path:
    path = folder / "hil-arc.yaml"
    path.write_text(ARC_COURSE)
    return path


# ---------------------------------------------------------------------------
# the observer socket

_SO_TIMESTAMPNS = 35
_SO_RXQ_OVFL = 40
_SO_RCVBUFFORCE = 33
_CAN_EFF_FLAG = 0x80000000
_CAN_RTR_FLAG = 0x40000000
_CAN_ERR_FLAG = 0x20000000
_CAN_ERR_MASK = 0x1FFFFFFF
_FRAME = struct.Struct("=IB3x8s")
_SOL_CAN_RAW = getattr(socket, "SOL_CAN_RAW", 101)
_CAN_RAW_FILTER = getattr(socket, "CAN_RAW_FILTER", 1)
_CAN_RAW_ERR_FILTER = getattr(socket, "CAN_RAW_ERR_FILTER", 2)  # not exported by every python build


class BusTap:
    """A raw CAN socket that keeps frames of some standard IDs (and all error frames)
    in the kernel until :meth:`drain` reads them."""

    def __init__(self, channel: str, ids: Iterable[int], rcvbuf: int = 96 << 20):
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        mask = _CAN_EFF_FLAG | _CAN_RTR_FLAG | 0x7FF
        s.setsockopt(_SOL_CAN_RAW, _CAN_RAW_FILTER, b"".join(struct.pack("=II", i, mask) for i in ids))
        s.setsockopt(_SOL_CAN_RAW, _CAN_RAW_ERR_FILTER, struct.pack("=I", _CAN_ERR_MASK))
        try:
            s.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, rcvbuf)  # root (the VM)
        except OSError:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        s.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        s.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
        s.bind((channel,))
        s.setblocking(False)
        self.sock = s
        self.channel = channel
        self.rcvbuf = s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.msgs: list[can.Message] = []
        self.dropped = 0
        self._anc = socket.CMSG_SPACE(16) + socket.CMSG_SPACE(4)

    def drain(self) -> int:
        """Read every frame waiting in the kernel; return how many."""
        n = 0
        recvmsg = self.sock.recvmsg
        while True:
            try:
                data, anc, _flags, _addr = recvmsg(16, self._anc)
            except (BlockingIOError, InterruptedError):
                return n
            ts = 0.0
            for level, kind, cdata in anc:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                    sec, nsec = struct.unpack_from("=qq", cdata)
                    ts = sec + nsec * 1e-9
                elif level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL:
                    self.dropped = struct.unpack_from("=I", cdata)[0]
            can_id, dlc, payload = _FRAME.unpack(data)
            err = bool(can_id & _CAN_ERR_FLAG)
            ext = bool(can_id & _CAN_EFF_FLAG)
            self.msgs.append(can.Message(
                timestamp=ts, arbitration_id=can_id & (_CAN_ERR_MASK if (ext or err) else 0x7FF),
                is_extended_id=ext, is_error_frame=err, dlc=dlc, data=payload[:dlc], channel=self.channel,
                check=False))
            n += 1

    def wait_first(self, arbitration_id: int, timeout: float) -> can.Message:
        deadline = time.monotonic() + scaled(timeout)
        while True:
            self.drain()
            for m in self.msgs:
                if m.arbitration_id == arbitration_id and not m.is_error_frame:
                    return m
            if time.monotonic() > deadline:
                raise AssertionError(f"no frame 0x{arbitration_id:X} on {self.channel} within {timeout} s")
            time.sleep(0.02)

    def close(self) -> None:
        self.sock.close()


# ---------------------------------------------------------------------------
# decoding


class Command(NamedTuple):
    ts: float
    ok: bool
    torque: float
    enable: bool
    counter: int

    @property
    def zero(self) -> bool:
        return self.ok and self.torque == 0.0 and not self.enable


class Status(NamedTuple):
    ts: float
    state: int
    fault: int
    e_y: float
    e_theta: float
    late: int
    missed: int
    counter: int


class Steering(NamedTuple):
    ts: float
    reason: RejectReason
    dlc: int
    counter: int  # raw counter bits, also of a frame with a bad CRC; -1 for a short frame
    motor_torque: float
    unit_state: int


class Pose(NamedTuple):
    ts: float
    ok: bool
    x: float
    y: float


class Proto:
    """Codecs of the HIL config (with ``--set`` overrides) and decoders of observed frames."""

    def __init__(self, overrides: Iterable[str] = ()):
        from hgs_runtime.configuration.params import build_params

        self.cfg = load_config(str(CONFIG), None, list(overrides))
        self.params = build_params(self.cfg)
        p = self.params.protocol
        self.protocol = p
        self.command = p.command
        self.status = p.status
        self.steering = p.steering
        self.control = p.control
        self.pose = next(v for v in p.vehicle if "x" in v.logical)
        self.motion = next(v for v in p.vehicle if "yaw" in v.logical)
        self.limits = self.params.config.command.limits
        self.course = self.params.course
        self.CMD = self.command.frame_id
        self.STATUS = self.status.frame_id
        self.EPS = self.steering.frame_id
        self.POSE = self.pose.frame_id
        self.MOTION = self.motion.frame_id
        self.CONTROL = self.control.frame_id
        self.ids = (self.CONTROL, self.CMD, self.EPS, self.POSE, self.MOTION, self.STATUS)
        self.preset_index = self.params.config.host.preset_names.index(self.cfg.preset)
        self._ctrl_counter = 0

    @staticmethod
    def raw_counter(codec, data: bytes) -> int:
        if codec.counter is None or len(data) != codec.length:
            return -1
        return codec.counter.raw(int.from_bytes(bytes(data), "little"), 0)

    def dec_command(self, m: can.Message) -> Command:
        c = self.command
        reason, values, counter, _ = c.check(bytes(m.data), m.dlc)
        if reason != RejectReason.NONE:
            return Command(m.timestamp, False, math.nan, False, self.raw_counter(c, m.data))
        v = dict(zip(c.logical, values))
        return Command(m.timestamp, True, v["torque_request"], bool(v.get("enable", 1.0)), counter)

    def dec_status(self, m: can.Message) -> Status:
        s = self.status
        reason, values, counter, _ = s.check(bytes(m.data), m.dlc)
        assert reason == RejectReason.NONE, f"undecodable status frame {m}"
        v = dict(zip(s.logical, values))
        return Status(m.timestamp, int(v["state"]), int(v["fault_code"]), v["e_y"], v["e_theta"],
                      int(v["late_cycles"]), int(v["missed_cycles"]), counter)

    def dec_steering(self, m: can.Message) -> Steering:
        s = self.steering
        reason, values, _counter, _ = s.check(bytes(m.data), m.dlc)
        raw = self.raw_counter(s, m.data)
        if reason != RejectReason.NONE:
            return Steering(m.timestamp, reason, m.dlc, raw, math.nan, -1)
        v = dict(zip(s.logical, values))
        return Steering(m.timestamp, reason, m.dlc, raw, v["motor_torque"], int(v["unit_state"]))

    def dec_pose(self, m: can.Message) -> Pose:
        c = self.pose
        reason, values, _, _ = c.check(bytes(m.data), m.dlc)
        if reason != RejectReason.NONE:
            return Pose(m.timestamp, False, math.nan, math.nan)
        v = dict(zip(c.logical, values))
        return Pose(m.timestamp, True, v["x"], v["y"])

    def control_frame(self, enable: bool, reset: bool) -> can.Message:
        c = self.control
        vals = {"enable_request": 1.0 if enable else 0.0, "fault_reset": 1.0 if reset else 0.0,
                "preset": float(self.preset_index)}
        payload = c.encode([vals[n] for n in c.logical], self._ctrl_counter)
        self._ctrl_counter = (self._ctrl_counter + 1) % c.counter_modulus()
        return can.Message(arbitration_id=c.frame_id, is_extended_id=c.is_extended, data=payload)


def is_foreign(cmd: Command) -> bool:
    """A command of the emulator's `second-controller` injection: exactly 1 N·m, enabled."""
    return cmd.ok and cmd.enable and abs(cmd.torque - 1.0) < 1e-9


# ---------------------------------------------------------------------------
# checks on observed frames


class Cycle(NamedTuple):
    """One runtime cycle as seen on the bus: its command frame and its status frame."""

    cmd: Command
    status: Status | None


def runtime_cycles(proto: Proto, msgs: list[can.Message], t_from: float = -math.inf,
                   t_to: float = math.inf, skip_foreign: bool = True) -> list[Cycle]:
    """The runtime's cycles between two bus times.

    A cycle sends its command frame and then its status frame from one socket, so
    on the bus the status frame follows its command frame (other nodes' frames may
    come in between). Frames of the `second-controller` injection are skipped."""
    out: list[Cycle] = []
    pending: Command | None = None
    for m in msgs:
        if m.is_error_frame or not t_from <= m.timestamp < t_to:
            continue
        if m.arbitration_id == proto.CMD:
            c = proto.dec_command(m)
            if skip_foreign and is_foreign(c):
                continue
            if pending is not None:
                out.append(Cycle(pending, None))
            pending = c
        elif m.arbitration_id == proto.STATUS:
            if pending is not None:  # (a status frame without its command: that send failed)
                out.append(Cycle(pending, proto.dec_status(m)))
            pending = None
    if pending is not None:
        out.append(Cycle(pending, None))
    return out


def rate_violations(cycles: list[Cycle], limits, period: float = PERIOD) -> list[str]:
    """Consecutive command frames whose change breaks the rate rule.

    Re-stated from docs/safety.md, independently of the runtime's limiter and checker:
    |T| grows at most ``rate_up``, decays at most ``rate_down``, a sign reversal goes
    down then up, a cut to 0 is always allowed; one resolution step of slack per
    frame for the rounding. ``dt`` counts the runtime's cycles between the two frames
    (1 + the cycles it reported skipped on the status frame, MissedCycles), never
    the jittery bus times."""
    res = limits.resolution + 1e-9
    out = []
    for a, b in zip(cycles, cycles[1:]):
        if not (a.cmd.ok and b.cmd.ok):
            continue
        skipped = 0
        if a.status is not None and b.status is not None:
            skipped = (b.status.missed - a.status.missed) % 256
        dt = (1 + skipped) * period
        old, new = a.cmd.torque, b.cmd.torque
        if new == 0.0:
            continue
        if old == 0.0 or (old > 0) == (new > 0):
            if abs(new) >= abs(old):
                need = (abs(new) - abs(old) - res) / limits.rate_up
            else:
                need = (abs(old) - abs(new) - res) / limits.rate_down
        else:
            need = max(0.0, abs(old) - res) / limits.rate_down + max(0.0, abs(new) - res) / limits.rate_up
        if need > dt * (1 + 1e-9):
            out.append(f"{old:+.3f} -> {new:+.3f} N·m in {1 + skipped} cycle(s) at {b.cmd.ts:.3f}")
    return out


def lateral_offsets(proto: Proto, msgs: list[can.Message]) -> list[tuple[float, float]]:
    """(ts, offset of the vehicle from the ego-lane centreline) of each valid SIM_VehiclePose."""
    out = []
    hint = None
    for m in msgs:
        if m.arbitration_id != proto.POSE or m.is_error_frame:
            continue
        p = proto.dec_pose(m)
        if not p.ok:
            continue
        pr = proto.course.project(p.x, p.y, hint)
        hint = pr.station
        out.append((p.ts, pr.offset))
    return out


# ---------------------------------------------------------------------------
# processes


def hgs_env(channel: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        HGS_VCAN_CHANNEL=channel,
        PYTHONUNBUFFERED="1",
        PYTHONPATH=os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p),
    )
    return env


def json_lines(proc: HilProcess) -> list[dict]:
    out = []
    for line in list(proc.lines):
        line = line.strip()
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out


def events(proc: HilProcess, name: str) -> list[dict]:
    return [d for d in json_lines(proc) if d.get("event") == name]


def summary_of(proc: HilProcess, key: str) -> dict | None:
    """The last JSON object printed without an ``event`` field that has ``key``."""
    for d in reversed(json_lines(proc)):
        if "event" not in d and key in d:
            return d
    return None


class WarmProcess:
    """A child that imports, prints ``hil_warm``, then blocks on a FIFO until :meth:`go`."""

    def __init__(self, name: str, script: str, args: list[str], cwd: Path, channel: str):
        self.name = name
        self.fifo = cwd / f".go-{name}"
        if self.fifo.exists():
            self.fifo.unlink()
        os.mkfifo(self.fifo)
        self.proc = HilProcess([venv_python(), "-c", script, *args], env=hgs_env(channel), cwd=cwd, name=name)
        self.t_go: float | None = None

    def wait_warm(self, timeout: float = 900.0) -> None:
        self.proc.wait_for_line(r"^hil_warm$", timeout=timeout)

    def go(self) -> float:
        fd = os.open(self.fifo, os.O_WRONLY | os.O_NONBLOCK)  # ENXIO if the child is gone
        try:
            os.write(fd, b"1")
        finally:
            os.close(fd)
        self.t_go = time.time()
        return self.t_go


def hgs_process(name: str, hgs_args: list[str], cwd: Path, channel: str, fifo_priority: int = 0,
                nice: int = 0) -> WarmProcess:
    """``hgs <hgs_args>`` as a warm child (SCHED_FIFO or a nice value once started)."""
    fifo = cwd / f".go-{name}"
    return WarmProcess(name, WARM, [str(fifo), str(fifo_priority), str(nice), *hgs_args], cwd, channel)


def flood_process(name: str, channel: str, rate: float, duration: float, cwd: Path, nice: int = 0) -> WarmProcess:
    fifo = cwd / f".go-{name}"
    return WarmProcess(name, FLOODER, [channel, str(rate), str(duration), hex(FLOOD_ID), str(fifo), str(nice)],
                       cwd, channel)


def run_cmd(*argv: str, nice: int = 0) -> str:
    pre = (lambda: renice(nice) and None) if nice else None
    proc = subprocess.run(list(argv), capture_output=True, text=True, timeout=60, preexec_fn=pre)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} -> {proc.returncode}: {proc.stderr.strip() or proc.stdout.strip()}")
    return proc.stdout


def link_stats(channel: str) -> dict[str, int]:
    base = Path(f"/sys/class/net/{channel}/statistics")
    return {k: int((base / k).read_text()) for k in ("tx_packets", "rx_packets", "tx_dropped", "rx_dropped")}


def signal_group(proc: HilProcess, sig: int) -> float:
    """Send ``sig`` to the child's process group; return the time (time.time())."""
    t = time.time()
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
    return t


def try_send(bus: can.BusABC, msg: can.Message) -> bool:
    try:
        bus.send(msg)
        return True
    except can.CanError as exc:
        if getattr(exc, "error_code", None) in (errno.ENOBUFS, None):
            return False
        raise


# ---------------------------------------------------------------------------
# the scenario timeline (emulator time, s: 0 = the emulator's first frame)


class Window(NamedTuple):
    """A fault scenario: from ``start`` for ``duration`` s, then fault-reset edges."""

    name: str
    start: float
    duration: float
    expected: int | None  # the Fault value the status frame must carry; None: either outcome


NOMINAL = (3.0, 8.0)  # ACTIVE guidance on the bend, before the lane change
LANE_CHANGE_AT, LANE_CHANGE_FOR = 8.0, 2.0  # the driver heads for the right lane for 2 s, then back
RE_ENABLE_AT = 16.0  # enable request dropped, then raised again 0.1 s later (a new request edge)
WINDOWS = (
    Window("drop-steering", 22.0, 0.25, 1),
    Window("drop-vehicle", 25.5, 0.25, 2),
    Window("crc", 29.0, 0.25, 3),
    Window("counter", 32.5, 0.25, 3),
    Window("wrong-dlc", 36.0, 0.25, 3),
    Window("second-controller", 39.5, 0.25, 9),
    Window("error-frame", 43.0, 0.0, 7),
    Window("flood", 46.5, 3.0, None),
    Window("enobufs", 53.0, 0.3, 8),
)
# Fault-reset edges from the host, blind (a reset edge while no fault is latched does
# nothing; one while a fault condition still holds is spent, hence several):
RESET_DELAYS = (0.6, 0.9, 1.2)  # after each window's end
PRE_RESET = 1.5  # before each window: a spurious fault in the slow guest must not spoil it
START_RESETS = (0.6, 1.0, 6.0)  # from the start (never between the lane change and the new enable request)
SIGTERM_AT = 57.0
EMULATOR_INJECTIONS = (
    f"lane-change@{LANE_CHANGE_AT}:{LANE_CHANGE_FOR}",
    *(f"{w.name}@{w.start}:{w.duration}" for w in WINDOWS
      if w.name in ("drop-steering", "drop-vehicle", "crc", "counter", "wrong-dlc", "second-controller")),
)


def window(name: str) -> Window:
    return next(w for w in WINDOWS if w.name == name)


class ControlHost:
    """The experiment host: ``HGS_Control`` every ``period`` s with the current request.

    The runtime withdraws the enable request when the control message goes silent
    (``watchdog.control_timeout_s``), so the host keeps sending, as a real one does.
    :meth:`reset_edge` raises the fault-reset bit for ``hold`` s."""

    def __init__(self, bus: can.BusABC, proto: Proto, period: float = 0.05):
        import threading

        self.bus = bus
        self.proto = proto
        self.period = period
        self.enable = True
        self.reset = False
        self.sent = 0
        self.failed = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hil-control-host", daemon=True)

    def start(self) -> "ControlHost":
        self._send()
        self._thread.start()
        return self

    def _send(self) -> None:
        with self._lock:
            msg = self.proto.control_frame(self.enable, self.reset)
            try:
                self.bus.send(msg)
                self.sent += 1
            except can.CanError:  # e.g. ENOBUFS while the queue is full: the next one goes
                self.failed += 1

    def _run(self) -> None:
        # the experiment host is a machine of its own: its heartbeat must not starve behind
        # the real-time processes of the guest
        renice(HOST_NICE)
        while not self._stop.wait(self.period):
            self._send()

    def set(self, enable: bool | None = None, reset: bool | None = None) -> None:
        with self._lock:
            if enable is not None:
                self.enable = enable
            if reset is not None:
                self.reset = reset
        self._send()

    def reset_edge(self, hold: float = 0.1) -> None:
        """Fault reset raised for ``hold`` s, then dropped for ``hold`` s (so that edges
        given back to back still reach the runtime's cycles as separate edges)."""
        self.set(reset=True)
        time.sleep(hold)
        self.set(reset=False)
        time.sleep(hold)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process so far (from /proc), or None."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def raise_priority(prio: int, tid: int = 0) -> bool:
    """SCHED_FIFO for a thread (0: the caller); False where refused."""
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
        return True
    except (OSError, AttributeError):
        return False


def renice(nice: int, tid: int = 0) -> bool:
    """Set the nice value of a thread (0: the caller; Linux keeps it per thread)."""
    import threading

    try:
        os.setpriority(os.PRIO_PROCESS, tid or threading.get_native_id(), nice)
        return True
    except (OSError, AttributeError):
        return False


def nominal_cycles(cycles: list["Cycle"]) -> int:
    """The runtime's own cycles (its nominal clock) spanned by a run of observed cycles:
    one per frame, plus the cycles it reported skipped in between (MissedCycles)."""
    n = 0
    for a, b in zip(cycles, cycles[1:]):
        skipped = (b.status.missed - a.status.missed) % 256 if a.status and b.status else 0
        n += 1 + skipped
    return n


def ramp_span(cycles: list["Cycle"]) -> tuple[float, list[tuple[int, float, float]]]:
    """How long a ramp-out took on the runtime's own clock, robust to stalls of its process.

    ``cycles`` starts with the last frame before the ramp-out and goes on past its end.
    Returns (seconds from the start to the first zero frame, counting only the cycles that
    carried torque: a stall that skips cycles ends the ramp on its first frame after it,
    because the ramp follows the runtime's clock) and the (cycle offset, bus time, torque)
    of each frame up to the first zero one, for diagnostics."""
    rows = []
    off = 0
    for i, c in enumerate(cycles):
        if i:
            a, b = cycles[i - 1], c
            off += 1 + ((b.status.missed - a.status.missed) % 256 if a.status and b.status else 0)
        rows.append((off, c.cmd.ts, c.cmd.torque))
        if i and c.cmd.torque == 0.0:
            break
    last_torque = max((o for o, _, t in rows[1:] if t != 0.0), default=0)
    return (last_torque + 1) * PERIOD, rows


def delivery_times(msgs: list[can.Message]) -> list[float]:
    """When each frame reached the sockets, at the earliest.

    A frame's kernel timestamp is taken when it is queued for loopback, but in the
    emulated guest the delivery to sockets can lag by tens of milliseconds, and frames
    from processes on different CPUs can reach the sockets out of timestamp order. A
    frame delivered after another cannot have reached any socket before that one's
    timestamp: the running maximum over the delivery order bounds it from below."""
    out = []
    latest = -math.inf
    for m in msgs:
        latest = max(latest, m.timestamp)
        out.append(latest)
    return out


class QueueJam:
    """A full transmit queue for the runtime's frames only (HGS_TorqueCommand, HGS_Status).

    vcan has no queue of its own. A prio qdisc with a CAN-ID filter (cls_basic + em_canid)
    puts the runtime's two IDs in a band of their own; jamming that band with the smoke
    tests' token bucket (1 kbit/s, one frame out at once, three waiting, then ENOBUFS)
    fills the queue for the runtime while the plant, the host and the observer go on as
    before, so the runtime's inputs stay fresh. The qdisc tree is set up before the
    timeline (`tc` is slow in the guest); during the window only the band's child changes.
    """

    def __init__(self, channel: str, ids: Iterable[int], nice: int = 0):
        self.channel = channel
        self.ids = tuple(ids)
        self.nice = nice
        self.ready = False
        self.error: str | None = None

    def tc(self, *args: str) -> None:
        run_cmd("tc", *args, nice=self.nice)

    def setup(self) -> bool:
        for mod in ("sch_prio", "sch_tbf", "cls_basic", "em_canid"):
            subprocess.run(["modprobe", mod], capture_output=True, timeout=60)
        dev = ("dev", self.channel)
        match = "canid(" + " ".join(f"sff 0x{i:x}" for i in self.ids) + ")"
        try:
            self.tc("qdisc", "replace", *dev, "root", "handle", "1:", "prio", "bands", "2",
                    "priomap", *(["1"] * 16))
            self.tc("qdisc", "replace", *dev, "parent", "1:1", "pfifo", "limit", "1000")
            self.tc("qdisc", "replace", *dev, "parent", "1:2", "pfifo", "limit", "1000")
            self.tc("filter", "add", *dev, "parent", "1:", "protocol", "all", "prio", "1", "basic",
                    "match", match, "flowid", "1:1")
        except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
            self.error = str(exc)
            self.clear()
            return False
        self.ready = True
        return True

    # (a new child grafted in place of the old one: a qdisc's kind cannot change under its handle)
    def jam(self) -> None:
        self.tc("qdisc", "replace", "dev", self.channel, "parent", "1:1", "tbf",
                "rate", "1kbit", "burst", "16", "limit", "48")

    def release(self) -> None:
        self.tc("qdisc", "replace", "dev", self.channel, "parent", "1:1", "pfifo", "limit", "1000")

    def clear(self) -> None:
        subprocess.run(["tc", "qdisc", "del", "dev", self.channel, "root"], capture_output=True, timeout=60)


class HeldUpDrainBus:
    """A python-can bus whose next cycle's drain is held up once: the first ``recv`` of the
    cycle after :meth:`arm` waits ``delay`` s (the loop delayed between its wake-up and its
    drain, as by preemption or a slow drain of a backlog); when that drain is done,
    ``on_drained`` is called. Everything else goes to the wrapped bus."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.delay = 0.0
        self.on_drained = None
        self._armed = False
        self._new_cycle = True
        self._holding = False

    def arm(self, delay: float, on_drained) -> None:
        self.delay, self.on_drained, self._armed = delay, on_drained, True

    def recv(self, timeout: float | None = None):
        if self._armed and self._new_cycle:
            self._armed, self._holding = False, True
            time.sleep(self.delay)
        m = self.bus.recv(timeout)
        self._new_cycle = m is None
        if m is None and self._holding:
            self._holding = False
            self.on_drained()
        return m

    def __getattr__(self, name: str):
        return getattr(self.bus, name)


class MutableBus:
    """A python-can bus whose sends are dropped until ``mute_until`` (time.monotonic())."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.mute_until = 0.0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if time.monotonic() < self.mute_until:
            return
        self.bus.send(msg, timeout)

    def __getattr__(self, name: str):
        return getattr(self.bus, name)
