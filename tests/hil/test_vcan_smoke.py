"""Smoke tests of python-can's socketcan interface on a real vcan interface.

They pin down the behaviours the runtime relies on (or must work around), as
observed on Linux 6.1 (Debian 12 kernel) with python-can 4.6:

* vcan delivers frames between sockets without loss and in order, as long as the
  receiving sockets are read; an unread socket drops frames silently once its
  receive buffer (rmem_default, 212992 bytes: 278 classic frames) is full. A reader
  thread in the sending process can fall that far behind a burst (seen in the
  emulated guest with 2 vCPUs: 925 of 1000 arrived), so bursts need flow control
  or a larger SO_RCVBUF (SO_RCVBUFFORCE as root).
* Every frame on vcan comes from a local socket, so python-can reports
  ``is_rx=False`` for all of them, also for frames sent by other sockets
  (it derives is_rx from MSG_DONTROUTE). On real hardware frames from the wire
  have ``is_rx=True``.
* ``local_loopback=False`` on a sender means nobody on vcan sees its frames (vcan
  has no wire: the CAN core's loopback is the only delivery).
* ``bus.state`` is always ``BusState.ACTIVE`` (python-can's socketcan does not
  implement it; setting it raises NotImplementedError); vcan never produces error
  frames itself, but an error frame sent by a socket is delivered to the others.
* vcan has no queue (qdisc noqueue, txqueuelen ignored) and never returns
  ENOBUFS by itself. With a full qdisc (as on real hardware when the controller
  is busy) ``send`` raises ``can.CanOperationError`` with ``error_code == 105``
  (ENOBUFS) at once, whatever its ``timeout``; with a full socket send buffer it
  raises ``can.CanOperationError("Transmit buffer full")`` (``error_code`` None)
  after ``timeout`` seconds.
"""

from __future__ import annotations

import errno
import signal
import socket
import statistics
import textwrap
import threading
import time

import can
import pytest

from .conftest import FrameRecorder, ScratchVcan

CAN_MTU = 16  # bytes of one classic CAN frame in the kernel (struct can_frame)


def frame(arbitration_id: int, seq: int, length: int = 4) -> can.Message:
    return can.Message(
        arbitration_id=arbitration_id,
        is_extended_id=False,
        data=seq.to_bytes(length, "little"),
    )


def seq_of(msg: can.Message) -> int:
    return int.from_bytes(msg.data, "little")


def drain(bus: can.BusABC, quiet: float = 0.3) -> list[can.Message]:
    got = []
    while (msg := bus.recv(quiet)) is not None:
        got.append(msg)
    return got


def try_send(bus: can.BusABC, msgs: list[can.Message], **kwargs: object) -> list[BaseException | None]:
    outcome: list[BaseException | None] = []
    for msg in msgs:
        try:
            bus.send(msg, **kwargs)  # type: ignore[arg-type]
            outcome.append(None)
        except can.CanError as exc:
            outcome.append(exc)
    return outcome


# ----------------------------------------------------------------- delivery
def send_windowed(bus: can.BusABC, peer: FrameRecorder, ids: list[int], window: int = 100) -> None:
    """Send frame i with ids[i] and seq i, never more than ``window`` ahead of the peer.

    Default socket buffers hold 278 frames; a reader thread that falls further
    behind loses frames (see the rcvbuf test), so the sender is flow-controlled.
    """
    base = peer.count()
    for i, arbitration_id in enumerate(ids):
        while i - (peer.count() - base) >= window:
            time.sleep(0.001)
        bus.send(frame(arbitration_id, i))


def test_two_buses_exchange_1000_frames_without_loss_in_order(make_bus, record_frames, hil_observe):
    a = make_bus()
    b = make_bus()
    at_b = record_frames(b, name="b")
    at_a = record_frames(a, name="a")
    n = 1000

    t0 = time.perf_counter()
    send_windowed(a, at_b, [0x100 + i % 8 for i in range(n)])
    got_b = at_b.wait_for(n, timeout=60)
    send_windowed(b, at_a, [0x200 + i % 8 for i in range(n)])
    got_a = at_a.wait_for(n, timeout=60)
    elapsed = time.perf_counter() - t0

    assert [seq_of(m) for m in got_b] == list(range(n))
    assert [m.arbitration_id for m in got_b] == [0x100 + i % 8 for i in range(n)]
    assert [seq_of(m) for m in got_a] == list(range(n))
    assert [m.arbitration_id for m in got_a] == [0x200 + i % 8 for i in range(n)]
    # Neither side sees its own frames back (receive_own_messages defaults to False).
    assert at_a.count() == n and at_b.count() == n
    stamps = [m.timestamp for m in got_b]
    assert stamps == sorted(stamps)
    assert not at_a.errors and not at_b.errors
    hil_observe("exchange 2x1000 frames (s)", f"{elapsed:.2f}")


def test_observer_sees_frames_from_both_buses(make_bus, observer_bus: FrameRecorder):
    a = make_bus()
    b = make_bus()
    for i in range(50):
        a.send(frame(0x101, i))
        b.send(frame(0x202, i))
    observer_bus.wait_for(100, timeout=30)

    from_a = observer_bus.by_id(0x101)
    from_b = observer_bus.by_id(0x202)
    assert [seq_of(m) for m in from_a] == list(range(50))
    assert [seq_of(m) for m in from_b] == list(range(50))
    # Interleaved exactly as sent: a0 b0 a1 b1 ...
    assert [m.arbitration_id for m in observer_bus.frames()] == [0x101, 0x202] * 50
    recs = observer_bus.records()
    assert [r.message.timestamp for r in recs] == sorted(r.message.timestamp for r in recs)
    assert [r.monotonic for r in recs] == sorted(r.monotonic for r in recs)
    assert all(m.channel == observer_bus.bus.channel for m in observer_bus.frames())


def test_receive_own_messages_false_is_not_received_back(make_bus, hil_observe):
    quiet = make_bus(receive_own_messages=False)
    echo = make_bus(receive_own_messages=True)
    peer = make_bus()

    quiet.send(frame(0x111, 1))
    assert seq_of(peer.recv(5.0)) == 1
    assert seq_of(echo.recv(5.0)) == 1  # from another socket: delivered
    assert quiet.recv(0.5) is None  # its own frame: not delivered back

    echo.send(frame(0x112, 2))
    own = echo.recv(5.0)
    assert own is not None and own.arbitration_id == 0x112
    other = peer.recv(5.0)
    assert other is not None and other.arbitration_id == 0x112
    assert seq_of(quiet.recv(5.0)) == 2

    # vcan quirk: every frame is locally generated, so is_rx is False for all of them.
    assert own.is_rx is False
    assert other.is_rx is False
    hil_observe("is_rx on vcan", "False for own and for other sockets' frames (MSG_DONTROUTE)")


def test_local_loopback_false_reaches_nobody_on_vcan(make_bus, hil_observe):
    mute = make_bus(local_loopback=False)
    peer = make_bus()
    mute.send(frame(0x120, 7))  # accepted without error ...
    assert peer.recv(0.5) is None  # ... but vcan has no wire: nobody receives it
    hil_observe("local_loopback=False on vcan", "send succeeds, no socket receives the frame")


def test_unread_socket_drops_frames_silently_when_rcvbuf_full(make_bus, hil_observe):
    sender = make_bus()
    lazy = make_bus()
    rcvbuf = lazy.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    n = 2000
    for i in range(n):
        sender.send(frame(0x130, i))  # never raises: the sender does not notice
    kept = [seq_of(m) for m in drain(lazy)]

    assert 0 < len(kept) < n
    assert kept == list(range(len(kept)))  # tail drop: the oldest frames are kept
    hil_observe("unread socket keeps (frames)", f"{len(kept)} of {n} (SO_RCVBUF {rcvbuf} B), rest dropped silently")


def test_observer_with_large_rcvbuf_keeps_an_unpaced_burst(make_bus, observer_bus: FrameRecorder, hil_observe):
    n = 2000
    if (observer_bus.rcvbuf or 0) < n * 1024:
        pytest.skip(f"observer rcvbuf only {observer_bus.rcvbuf} B: SO_RCVBUFFORCE needs root")
    sender = make_bus()
    for i in range(n):
        sender.send(frame(0x135, i))
    got = observer_bus.wait_for(n, timeout=120)
    assert [seq_of(m) for m in got] == list(range(n))
    hil_observe("observer rcvbuf", f"{observer_bus.rcvbuf} B (SO_RCVBUFFORCE 8 MiB): {n}-frame burst kept")


# ------------------------------------------------------------- state/errors
def test_bus_state_on_vcan(make_bus, observer_bus: FrameRecorder, hil_observe):
    a = make_bus()
    assert a.state is can.BusState.ACTIVE
    with pytest.raises(NotImplementedError):
        a.state = can.BusState.PASSIVE
    assert a.protocol is can.CanProtocol.CAN_20

    for i in range(200):
        a.send(frame(0x140, i))
    observer_bus.wait_for(200, timeout=30)
    assert a.state is can.BusState.ACTIVE
    assert not any(m.is_error_frame for m in observer_bus.frames())  # vcan makes none itself
    hil_observe("bus.state on vcan", "BusState.ACTIVE always (not implemented by socketcan; setter NotImplementedError)")


def test_error_frame_sent_by_a_socket_reaches_the_others(make_bus, hil_observe):
    injector = make_bus()
    listener = make_bus()  # python-can enables all error classes by default
    deaf = make_bus(ignore_rx_error_frames=True)

    err = can.Message(arbitration_id=0x004, is_error_frame=True, is_extended_id=False, data=bytes(8))
    injector.send(err)
    got = listener.recv(5.0)
    assert got is not None
    assert got.is_error_frame is True
    assert got.arbitration_id == 0x004
    assert deaf.recv(0.5) is None
    hil_observe("error frames on vcan", "none generated; injected ones (is_error_frame=True) are delivered")


# ---------------------------------------------------------- full tx queues
def test_full_qdisc_raises_enobufs(scratch_vcan: ScratchVcan, make_bus, hil_observe):
    """A full transmit queue -> CanOperationError, error_code 105 (ENOBUFS), at once.

    vcan itself never queues (noqueue), so a token bucket stands in for a busy CAN
    controller: 1 kbit/s, 16-byte bucket (one frame leaves at once), 48-byte queue
    (three frames wait; one leaves every 128 ms).
    """
    tx = make_bus(channel=scratch_vcan.name)
    rx = make_bus(channel=scratch_vcan.name)
    scratch_vcan.set_qdisc("tbf", "rate", "1kbit", "burst", str(CAN_MTU), "limit", str(3 * CAN_MTU))
    time.sleep(0.3)  # let the bucket fill

    t0 = time.monotonic()
    outcome = try_send(tx, [frame(0x150, i) for i in range(10)])
    loop = time.monotonic() - t0
    accepted = [i for i, e in enumerate(outcome) if e is None]
    failed = [e for e in outcome if e is not None]

    # 1 sent + 3 queued; one more per 128 ms the loop took (normally 0).
    slack = int(loop / 0.128) + (1 if loop > 0.05 else 0)
    assert 4 <= len(accepted) <= 4 + slack, (accepted, loop)
    assert accepted == list(range(len(accepted)))
    for exc in failed:
        assert type(exc) is can.CanOperationError
        assert exc.error_code == errno.ENOBUFS == 105
        assert isinstance(exc.__cause__, OSError) and exc.__cause__.errno == errno.ENOBUFS
        assert str(exc) == "Failed to transmit: No buffer space available [Error Code 105]"

    # send(timeout=...) does not wait for room in the qdisc: it fails just as fast.
    t0 = time.monotonic()
    with pytest.raises(can.CanOperationError) as info:
        tx.send(frame(0x150, 99), timeout=2.0)
    assert info.value.error_code == errno.ENOBUFS
    assert time.monotonic() - t0 < 1.0

    # The queued frames still go out, in order; then the queue takes frames again.
    delivered = [seq_of(m) for m in drain(rx, quiet=1.0)]
    assert delivered == accepted
    time.sleep(0.2)
    tx.send(frame(0x150, 100))
    again = rx.recv(5.0)
    assert again is not None and seq_of(again) == 100
    hil_observe(
        "full qdisc (ENOBUFS)",
        f"{len(accepted)} accepted, then CanOperationError error_code=105 str={str(failed[0])!r};"
        " no wait even with send(timeout=2)",
    )


def test_txqueuelen_and_tiny_sndbuf_do_not_fill_vcan(scratch_vcan: ScratchVcan, make_bus, hil_observe):
    scratch_vcan.run("ip", "link", "set", "dev", scratch_vcan.name, "txqueuelen", "1")
    scratch_vcan.down()
    scratch_vcan.up()
    assert "noqueue" in scratch_vcan.qdisc_stats()
    tx = make_bus(channel=scratch_vcan.name)
    tx.socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1)
    rx = make_bus(channel=scratch_vcan.name)
    rec = FrameRecorder(rx, name="rx").start()
    try:
        outcome = try_send(tx, [frame(0x160, i) for i in range(200)])
        assert outcome == [None] * 200
        assert [seq_of(m) for m in rec.wait_for(200, timeout=30)] == list(range(200))
    finally:
        rec.stop()
    hil_observe("vcan txqueuelen 1 / SO_SNDBUF min", "no effect: qdisc stays noqueue, frames leave at once")


def test_full_socket_sndbuf_raises_transmit_buffer_full(scratch_vcan: ScratchVcan, make_bus, hil_observe):
    """Frames held in a (very slow, long) qdisc count against the socket's send buffer.

    At 10 bit/s a queued frame leaves every ~13 s, so nothing drains during the test.
    """
    scratch_vcan.set_qdisc("tbf", "rate", "10bit", "burst", str(CAN_MTU), "limit", "100000")
    tx = make_bus(channel=scratch_vcan.name)
    tx.socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1)  # kernel minimum (4608 B)
    sndbuf = tx.socket.getsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF)
    time.sleep(0.3)

    outcome = try_send(tx, [frame(0x170, i) for i in range(30)])
    accepted = [i for i, e in enumerate(outcome) if e is None]
    failed = [e for e in outcome if e is not None]
    assert 1 <= len(accepted) <= 10
    assert accepted == list(range(len(accepted)))
    assert failed
    for exc in failed:
        assert type(exc) is can.CanOperationError
        assert str(exc) == "Transmit buffer full"
        assert exc.error_code is None
        assert exc.__cause__ is None

    t0 = time.monotonic()
    with pytest.raises(can.CanOperationError, match="Transmit buffer full"):
        tx.send(frame(0x170, 99), timeout=0.3)
    waited = time.monotonic() - t0
    assert 0.25 <= waited < 3.0
    hil_observe(
        "full socket sndbuf",
        f"{len(accepted)} accepted with SO_SNDBUF {sndbuf} B, then CanOperationError('Transmit buffer full'),"
        f" error_code=None; send(timeout=0.3) waited {waited:.2f} s",
    )


# -------------------------------------------------------------- link state
def test_link_down_and_removal_errors(scratch_vcan: ScratchVcan, make_bus, hil_observe):
    tx = make_bus(channel=scratch_vcan.name)
    rx = make_bus(channel=scratch_vcan.name)

    scratch_vcan.down()
    with pytest.raises(can.CanOperationError) as sent:
        tx.send(frame(0x180, 1))
    assert sent.value.error_code == errno.ENETDOWN
    # A bound socket gets one pending ENETDOWN on its next recv, then plain timeouts.
    with pytest.raises(can.CanOperationError) as received:
        rx.recv(1.0)
    assert received.value.error_code == errno.ENETDOWN
    assert rx.recv(0.2) is None
    # Opening a bus on a down interface works.
    make_bus(channel=scratch_vcan.name)

    scratch_vcan.up()
    tx.send(frame(0x180, 2))
    got = rx.recv(5.0)
    assert got is not None and seq_of(got) == 2

    scratch_vcan.delete()
    with pytest.raises(can.CanOperationError) as gone_rx:
        rx.recv(1.0)
    assert gone_rx.value.error_code == errno.ENODEV
    with pytest.raises(can.CanOperationError) as gone_tx:
        tx.send(frame(0x180, 3))
    assert gone_tx.value.error_code == errno.ENXIO

    # Opening a bus on a missing interface raises a plain OSError, not a CanError.
    with pytest.raises(OSError) as missing:
        make_bus(channel=scratch_vcan.name)
    assert not isinstance(missing.value, can.CanError)
    assert missing.value.errno == errno.ENODEV
    hil_observe(
        "link down / removed",
        "send ENETDOWN(100); recv one pending ENETDOWN; removed: recv ENODEV(19), send ENXIO(6);"
        " Bus() on missing iface: OSError ENODEV",
    )


# ----------------------------------------------------------------- timing
def test_round_trip_time(make_bus, hil_observe):
    """Ping-pong between two sockets. Loose bounds only: emulated guests are slow."""
    a = make_bus()
    b = make_bus()
    n = 300
    rtt = []
    one_way = []
    for i in range(n):
        t_wall = time.time()
        t0 = time.perf_counter()
        a.send(frame(0x190, i, 2))
        ping = b.recv(5.0)
        assert ping is not None and seq_of(ping) == i
        one_way.append(ping.timestamp - t_wall)
        b.send(frame(0x191, i, 2))
        pong = a.recv(5.0)
        rtt.append(time.perf_counter() - t0)
        assert pong is not None and seq_of(pong) == i
    rtt_ms = sorted(x * 1e3 for x in rtt)
    one_ms = sorted(x * 1e3 for x in one_way)
    p99 = rtt_ms[int(0.99 * (n - 1))]
    assert statistics.median(rtt_ms) < 50.0
    assert rtt_ms[-1] < 1000.0
    hil_observe(
        "round trip a->b->a (ms)",
        f"median {statistics.median(rtt_ms):.3f}, p99 {p99:.3f}, max {rtt_ms[-1]:.3f} (n={n})",
    )
    hil_observe("send -> kernel rx timestamp (ms)", f"median {statistics.median(one_ms):.3f}, max {one_ms[-1]:.3f}")


# ------------------------------------------------------------ subprocesses
CHILD_SENDER = textwrap.dedent(
    """
    import os, sys, time
    import can
    bus = can.Bus(interface="socketcan", channel=os.environ["HGS_VCAN_CHANNEL"])
    print("ready", flush=True)
    i = 0
    try:
        while True:
            bus.send(can.Message(arbitration_id=0x1A0, is_extended_id=False, data=i.to_bytes(4, "little")))
            i += 1
            time.sleep(0.01)
    finally:
        bus.shutdown()
    """
)


def test_child_process_sends_and_is_stopped(spawn_python, observer_bus: FrameRecorder, hil_observe):
    t0 = time.monotonic()
    child = spawn_python("-c", CHILD_SENDER, name="sender")
    # Importing python-can takes from seconds to minutes in an emulated guest.
    child.wait_for_line(r"^ready$", timeout=600)
    started = time.monotonic() - t0
    frames = observer_bus.wait_for(20, arbitration_id=0x1A0, timeout=30)
    seqs = [seq_of(m) for m in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))

    status = child.stop(timeout=10)
    assert not child.running()
    assert status == -signal.SIGTERM  # no handler in the child: SIGTERM's default action
    observer_bus.wait_quiet(quiet=0.5, timeout=10)
    n = observer_bus.count(0x1A0)
    time.sleep(0.5)
    assert observer_bus.count(0x1A0) == n  # nothing more after the stop
    hil_observe("child python start to 'ready' (s)", f"{started:.1f}")


def test_frame_recorder_thread_is_safe_with_concurrent_senders(make_bus, observer_bus: FrameRecorder):
    senders = [make_bus() for _ in range(3)]

    def blast(k: int) -> None:
        for i in range(50):  # 150 in all: below what one unread socket buffers
            senders[k].send(frame(0x1B0 + k, i))

    threads = [threading.Thread(target=blast, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    observer_bus.wait_for(150, timeout=30)
    for k in range(3):
        assert [seq_of(m) for m in observer_bus.by_id(0x1B0 + k)] == list(range(50))
