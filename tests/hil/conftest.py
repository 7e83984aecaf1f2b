"""Fixtures for the hardware-in-the-loop tests on a real SocketCAN vcan interface.

All tests collected below this folder get the ``vcan`` marker, which the project's
default pytest options deselect; ``tools/vcan-test`` selects them (``-m vcan``) and
runs them where a vcan interface exists (natively, or in a QEMU guest).

Fixtures offered to HIL tests:

``vcan_channel``   name of the interface ("vcan0", or ``$HGS_VCAN_CHANNEL``); skips
                   when no socketcan bus can be opened on it (fails instead when
                   ``HGS_VCAN_REQUIRED=1``, which tools/vcan-test sets).
``make_bus``       factory ``make_bus(**kwargs)`` -> ``can.BusABC`` on the channel; all
                   buses are shut down at teardown.
``observer_bus``   a :class:`FrameRecorder`: its own socketcan bus (8 MiB receive
                   buffer) whose background thread records every frame (kernel
                   timestamp + host monotonic time); ``by_id()``, ``wait_for()``.
``record_frames``  factory ``record_frames(bus, name=..., rcvbuf=None)`` -> a started
                   :class:`FrameRecorder` around any bus.
``spawn_python``   factory ``spawn_python(*args)`` -> :class:`HilProcess`: the project
                   venv's python in its own process group, output captured, stopped
                   (SIGTERM, then SIGKILL) at teardown.
``scratch_vcan``   a private vcan interface for tests that change link state or the
                   qdisc (needs root: created and deleted around the test).
``hil_observe``    ``hil_observe(name, value)`` records an observed figure; all are
                   printed in a "HIL observations" section at the end of the run and
                   stored as junit test-suite properties.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

import can
import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CHANNEL = os.environ.get("HGS_VCAN_CHANNEL", "vcan0")
REQUIRED = os.environ.get("HGS_VCAN_REQUIRED") == "1"
IFF_UP = 0x1
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
OBSERVER_RCVBUF = 8 * 1024 * 1024

# Emulated guests are slow: imports take ~10 s, so waits are generous.
SLOW_FACTOR = float(os.environ.get("HGS_VCAN_SLOW_FACTOR", "1"))

_OBSERVATIONS: dict[str, str] = {}


# --------------------------------------------------------------------- hooks
@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test below tests/hil as ``vcan`` (before ``-m`` deselects)."""
    for item in items:
        if HERE == item.path.parent or HERE in item.path.parents:
            item.add_marker(pytest.mark.vcan)


def pytest_report_header(config: pytest.Config) -> list[str]:
    return [f"hil: channel={CHANNEL} kernel={os.uname().release} python-can={can.__version__}"]


RUN_NOTES: list[str] = []  # what a long scenario run noted (timings, transitions): shown if a test failed


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:  # type: ignore[no-untyped-def]
    if RUN_NOTES and exitstatus != 0:
        terminalreporter.section("HIL run notes (shown because a test failed)")
        for line in RUN_NOTES:
            terminalreporter.write_line(line[:2000])
    if not _OBSERVATIONS:
        return
    terminalreporter.section("HIL observations (vcan)")
    width = max(len(k) for k in _OBSERVATIONS)
    for key, value in _OBSERVATIONS.items():
        terminalreporter.write_line(f"{key:<{width}}  {value}")


# ------------------------------------------------------------------- helpers
def venv_python() -> str:
    """The project venv's python ($HGS_VENV or <repo>/.venv), else this interpreter."""
    venv = os.environ.get("HGS_VENV") or str(REPO / ".venv")
    candidate = Path(venv) / "bin" / "python"
    return str(candidate) if candidate.exists() else sys.executable


def _unavailable(reason: str) -> None:
    if REQUIRED:
        pytest.fail(f"{reason} (HGS_VCAN_REQUIRED=1)", pytrace=False)
    pytest.skip(reason)


def _link_flags(name: str) -> int | None:
    try:
        return int(Path(f"/sys/class/net/{name}/flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return None


def set_rcvbuf(bus: can.BusABC, size: int) -> int:
    """Enlarge a socketcan bus's receive buffer; return the size the kernel reports.

    An unread CAN_RAW socket holds only rmem_default (212992 B: 278 classic frames)
    and then drops frames silently. SO_RCVBUFFORCE (root) ignores rmem_max.
    """
    sock = bus.socket  # type: ignore[attr-defined]
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, size)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


class RecordedFrame(NamedTuple):
    message: can.Message
    """The frame; ``message.timestamp`` is the kernel's receive time (time.time() clock)."""
    monotonic: float
    """time.monotonic() when the recorder thread got it from the socket."""


class FrameRecorder:
    """Records every frame a bus receives, from a background thread.

    ``frames()``/``by_id()`` return copies; ``wait_for()`` blocks until enough frames
    have arrived. Receive errors are kept in ``errors`` rather than ending the thread.
    """

    def __init__(
        self,
        bus: can.BusABC,
        name: str = "recorder",
        poll: float = 0.05,
        rcvbuf: int | None = None,
    ) -> None:
        self.bus = bus
        self.name = name
        self._poll = poll
        self.rcvbuf = set_rcvbuf(bus, rcvbuf) if rcvbuf else None
        self._records: list[RecordedFrame] = []
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self.errors: list[BaseException] = []
        self._thread = threading.Thread(target=self._run, name=f"hil-{name}", daemon=True)

    def start(self) -> FrameRecorder:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(self._poll)
            except can.CanError as exc:
                self.errors.append(exc)
                time.sleep(self._poll)
                continue
            except (OSError, ValueError) as exc:  # socket closed under us
                if not self._stop.is_set():
                    self.errors.append(exc)
                return
            if msg is None:
                continue
            with self._cond:
                self._records.append(RecordedFrame(msg, time.monotonic()))
                self._cond.notify_all()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)

    def records(self, arbitration_id: int | None = None) -> list[RecordedFrame]:
        with self._cond:
            recs = list(self._records)
        if arbitration_id is None:
            return recs
        return [r for r in recs if r.message.arbitration_id == arbitration_id]

    def frames(self, arbitration_id: int | None = None) -> list[can.Message]:
        return [r.message for r in self.records(arbitration_id)]

    def by_id(self, arbitration_id: int) -> list[can.Message]:
        return self.frames(arbitration_id)

    def count(self, arbitration_id: int | None = None) -> int:
        return len(self.records(arbitration_id))

    def clear(self) -> None:
        with self._cond:
            self._records.clear()

    def wait_for(
        self,
        count: int,
        arbitration_id: int | None = None,
        timeout: float = 10.0,
    ) -> list[can.Message]:
        """Wait until at least ``count`` frames (of that id) are recorded; return them."""
        deadline = time.monotonic() + timeout * SLOW_FACTOR

        def enough() -> bool:
            if arbitration_id is None:
                return len(self._records) >= count
            n = 0
            for r in self._records:
                if r.message.arbitration_id == arbitration_id:
                    n += 1
            return n >= count

        with self._cond:
            while not enough():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(min(left, 0.5))
        got = self.frames(arbitration_id)
        if len(got) < count:
            what = "frames" if arbitration_id is None else f"frames with id 0x{arbitration_id:X}"
            raise AssertionError(
                f"{self.name}: {len(got)} of {count} {what} after {timeout * SLOW_FACTOR:.1f} s"
                f" (errors: {self.errors!r})"
            )
        return got

    def wait_quiet(self, quiet: float = 0.3, timeout: float = 10.0) -> None:
        """Wait until no frame has arrived for ``quiet`` seconds."""
        deadline = time.monotonic() + timeout * SLOW_FACTOR
        while time.monotonic() < deadline:
            recs = self.records()
            last = recs[-1].monotonic if recs else 0.0
            if time.monotonic() - last >= quiet:
                return
            time.sleep(quiet / 3)


class HilProcess:
    """A child process in its own session/process group, stdout+stderr captured."""

    def __init__(self, argv: list[str], env: dict[str, str], cwd: Path, name: str) -> None:
        self.argv = argv
        self.name = name
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.popen = subprocess.Popen(
            argv,
            cwd=cwd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, name=f"hil-{name}-out", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def running(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def wait_for_line(self, pattern: str | re.Pattern[str], timeout: float = 120.0) -> str:
        """Wait for an output line matching ``pattern`` (re.search); return it."""
        rx = re.compile(pattern) if isinstance(pattern, str) else pattern
        deadline = time.monotonic() + timeout * SLOW_FACTOR
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if rx.search(line):
                        return line
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or (self.popen.poll() is not None and not self._reader.is_alive()):
                    break
                self._cond.wait(min(left, 0.5))
        state = "still running" if self.running() else f"exited with {self.returncode}"
        raise AssertionError(
            f"{self.name}: no line matching {rx.pattern!r} ({state}); output:\n{self.output()[-4000:]}"
        )

    def wait(self, timeout: float = 60.0) -> int:
        return self.popen.wait(timeout=timeout * SLOW_FACTOR)

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM the process group, then SIGKILL after ``timeout``; return the exit status."""
        if self.popen.poll() is None:
            self._signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.kill()
        self._reader.join(timeout=5.0)
        return self.popen.returncode

    def kill(self) -> int:
        if self.popen.poll() is None:
            self._signal(signal.SIGKILL)
        self.popen.wait(timeout=30.0)
        return self.popen.returncode

    def _signal(self, sig: int) -> None:
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass


class ScratchVcan:
    """A private vcan interface (root only): link state and qdisc may be changed freely."""

    def __init__(self, name: str) -> None:
        self.name = name

    @staticmethod
    def run(*argv: str) -> str:
        proc = subprocess.run(list(argv), capture_output=True, text=True, timeout=60)
        if proc.returncode != 0:
            raise RuntimeError(
                f"{' '.join(argv)} -> {proc.returncode}: {proc.stderr.strip() or proc.stdout.strip()}"
            )
        return proc.stdout

    def up(self) -> None:
        self.run("ip", "link", "set", "up", self.name)

    def down(self) -> None:
        self.run("ip", "link", "set", "down", self.name)

    def set_qdisc(self, *spec: str) -> None:
        """``tc qdisc replace dev <name> root <spec...>``, e.g. ("pfifo", "limit", "0")."""
        self.run("tc", "qdisc", "replace", "dev", self.name, "root", *spec)

    def clear_qdisc(self) -> None:
        subprocess.run(["tc", "qdisc", "del", "dev", self.name, "root"], capture_output=True)

    def qdisc_stats(self) -> str:
        return self.run("tc", "-s", "qdisc", "show", "dev", self.name).strip()

    def delete(self) -> None:
        subprocess.run(["ip", "link", "del", "dev", self.name], capture_output=True)

    def exists(self) -> bool:
        return Path(f"/sys/class/net/{self.name}").exists()


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The vcan interface name; skips with a clear reason when it is not reachable."""
    flags = _link_flags(CHANNEL)
    if flags is None:
        _unavailable(f"no {CHANNEL} reachable: run tools/vcan-test (interface does not exist here)")
    if not flags & IFF_UP:
        _unavailable(f"no {CHANNEL} reachable: run tools/vcan-test ({CHANNEL} exists but is down)")
    try:
        bus = can.Bus(interface="socketcan", channel=CHANNEL)
    except (OSError, can.CanError, ImportError, AttributeError) as exc:
        _unavailable(f"no {CHANNEL} reachable: run tools/vcan-test ({type(exc).__name__}: {exc})")
    bus.shutdown()
    return CHANNEL


@pytest.fixture
def make_bus(vcan_channel: str) -> Iterator[Callable[..., can.BusABC]]:
    """Factory for socketcan buses on the channel; all shut down at teardown."""
    buses: list[can.BusABC] = []

    def factory(**kwargs: object) -> can.BusABC:
        kwargs.setdefault("channel", vcan_channel)
        bus = can.Bus(interface="socketcan", **kwargs)
        buses.append(bus)
        return bus

    yield factory
    for bus in reversed(buses):
        bus.shutdown()


@pytest.fixture
def record_frames() -> Iterator[Callable[..., FrameRecorder]]:
    """Factory: ``record_frames(bus, name=...)`` -> a started FrameRecorder (stopped at teardown)."""
    recorders: list[FrameRecorder] = []

    def factory(bus: can.BusABC, name: str = "recorder", rcvbuf: int | None = None) -> FrameRecorder:
        rec = FrameRecorder(bus, name=name, rcvbuf=rcvbuf).start()
        recorders.append(rec)
        return rec

    yield factory
    for rec in recorders:
        rec.stop()


@pytest.fixture
def observer_bus(make_bus: Callable[..., can.BusABC], record_frames) -> FrameRecorder:  # type: ignore[no-untyped-def]
    """A third bus on the channel recording every frame in a background thread.

    Its socket gets an 8 MiB receive buffer (as far as the kernel allows) so that it
    does not drop frames when its thread falls behind a burst.
    """
    return record_frames(make_bus(), name="observer", rcvbuf=OBSERVER_RCVBUF)


@pytest.fixture
def spawn_python(vcan_channel: str) -> Iterator[Callable[..., HilProcess]]:
    """Factory: ``spawn_python(*args, env=None, name=None)`` runs the venv's python.

    The child gets ``HGS_VCAN_CHANNEL``, ``PYTHONUNBUFFERED=1`` and the repository on
    ``PYTHONPATH``; it runs in its own process group and is stopped at teardown.
    """
    procs: list[HilProcess] = []

    def factory(*args: str, env: dict[str, str] | None = None, name: str | None = None) -> HilProcess:
        child_env = dict(os.environ)
        child_env.update(
            HGS_VCAN_CHANNEL=vcan_channel,
            PYTHONUNBUFFERED="1",
            PYTHONPATH=os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p),
        )
        if env:
            child_env.update(env)
        proc = HilProcess([venv_python(), *args], env=child_env, cwd=REPO, name=name or f"child{len(procs)}")
        procs.append(proc)
        return proc

    yield factory
    for proc in procs:
        proc.stop(timeout=5.0)


@pytest.fixture
def scratch_vcan(vcan_channel: str) -> Iterator[ScratchVcan]:
    """A fresh, up vcan interface of its own (needs root, ``ip`` and ``tc``)."""
    if os.geteuid() != 0:
        pytest.skip("needs root to create a vcan interface (tools/vcan-test's VM runs as root)")
    for tool in ("ip", "tc"):
        if shutil.which(tool) is None:
            pytest.skip(f"needs {tool} (iproute2)")
    scratch = ScratchVcan(f"hgst{os.getpid() % 100000}")
    scratch.delete()
    try:
        scratch.run("ip", "link", "add", "dev", scratch.name, "type", "vcan")
        scratch.up()
    except RuntimeError as exc:
        _unavailable(f"cannot create a scratch vcan interface: {exc}")
    yield scratch
    scratch.delete()


@pytest.fixture
def hil_observe(record_testsuite_property) -> Callable[[str, object], None]:  # type: ignore[no-untyped-def]
    """``hil_observe(name, value)``: report an observed behaviour or figure."""

    def observe(name: str, value: object) -> None:
        _OBSERVATIONS[name] = str(value)
        record_testsuite_property(name, str(value))

    return observe
