"""A CAN bus between processes for the host tests, where the kernel has no vcan: a hub speaking
socketcand's raw mode over TCP on 127.0.0.1 (python-can's ``socketcand`` interface connects to it).

Every frame one node sends is delivered to every other node (never back to its sender, as on a
real bus). The hub runs as a process of its own (:class:`HubProcess`, ``python tests/canhub.py``),
its threads SCHED_FIFO where permitted, so that neither a loaded machine nor the test process's
own threads stall the bus; the test watches it as one more node, an :class:`Observer` that keeps
the frames of the ids it is asked to keep, each with the time the hub forwarded it. A node's config
takes the hub with :meth:`HubProcess.options` (``bus.interface=socketcand``, any ``bus.channel``,
``bus.options.host``, ``bus.options.port`` and ``bus.options.tcp_tune=true``: no Nagle delay on the
node's small writes).

The protocol, as far as a node uses it: the hub greets ``< hi >``; the node asks ``< open CHANNEL >``
and ``< rawmode >``, each answered ``< ok >``; then the node sends ``< send ID DLC B0 B1 … >`` (hex)
and receives ``< frame ID SECONDS.MICROS HEXDATA >`` (an id of 3 hex digits is a standard one,
of 8 an extended one).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from typing import NamedTuple

READY_DELAY_S = 0.2  # after the last ``< ok >``: the node has read it alone before any frame follows
HUB_PRIORITY = 35  # SCHED_FIFO of the hub's threads where permitted: below the runtime's loop (40)
SEND_BUFFER = 1 << 22  # bytes a slow node may fall behind before the hub waits for it (minutes of frames)


def realtime(priority: int = HUB_PRIORITY) -> bool:
    """This thread (or a child process before its exec) at SCHED_FIFO ``priority``, where permitted:
    on a loaded machine the bus must not stall for longer than the runtime's loop does."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (AttributeError, OSError):
        return False


def messages(buffer: bytes) -> tuple[list[list[bytes]], bytes]:
    """The complete ``< … >`` messages at the start of ``buffer`` (each as its words) and the rest."""
    out = []
    while b">" in buffer:
        message, _, buffer = buffer.partition(b">")
        out.append(message.partition(b"<")[2].split())
    return out, buffer


class CanHub:
    """The hub itself: a listening socket and a thread per node."""

    def __init__(self) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(8)
        self.port = self.server.getsockname()[1]
        self.nodes: list[socket.socket] = []
        self.lock = threading.Lock()

    def serve(self) -> None:
        realtime()
        while True:
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
            threading.Thread(target=self._serve, args=(conn,), name="canhub-node", daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        realtime()
        buffer = b""
        try:
            conn.sendall(b"< hi >")
            while True:
                data = conn.recv(4096)
                if not data:
                    break
                said, buffer = messages(buffer + data)
                for words in said:
                    self._take(conn, words)
        except OSError:
            pass
        finally:
            with self.lock:
                if conn in self.nodes:
                    self.nodes.remove(conn)
            conn.close()

    def _take(self, conn: socket.socket, words: list[bytes]) -> None:
        if not words:
            return
        if words[0] == b"open":
            conn.sendall(b"< ok >")
        elif words[0] == b"rawmode":
            conn.sendall(b"< ok >")
            time.sleep(READY_DELAY_S)
            with self.lock:
                self.nodes.append(conn)
        elif words[0] == b"send" and len(words) >= 3:
            dlc = int(words[2], 16)
            payload = bytes(int(b, 16) for b in words[3:3 + dlc])
            line = f"< frame {words[1].decode()} {time.time():.6f} {payload.hex()} >".encode()
            with self.lock:
                others = [node for node in self.nodes if node is not conn]
            for node in others:
                try:
                    node.sendall(line)
                except OSError:
                    pass


class SeenFrame(NamedTuple):
    t: float  # time.time() when the hub forwarded it
    arbitration_id: int
    data: bytes


class Observer:
    """A node that only listens: keeps the frames of ``keep_ids`` as the hub forwarded them."""

    def __init__(self, port: int, keep_ids=()) -> None:
        self.keep_ids = set(keep_ids)
        self.kept: list[SeenFrame] = []
        self.frames = 0
        self.lock = threading.Lock()
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SEND_BUFFER)
        buffer = b""
        for ask in (None, b"< open hub >", b"< rawmode >"):
            if ask is not None:
                self.sock.sendall(ask)
            while b">" not in buffer:
                buffer += self.sock.recv(256)
            _, buffer = messages(buffer)
        self.sock.settimeout(None)
        self.thread = threading.Thread(target=self._run, args=(buffer,), name="canhub-observer", daemon=True)
        self.thread.start()

    def _run(self, buffer: bytes) -> None:
        try:
            while True:
                data = self.sock.recv(65536)
                if not data:
                    return
                said, buffer = messages(buffer + data)
                kept = []
                for words in said:
                    if len(words) >= 3 and words[0] == b"frame":
                        fid = int(words[1], 16)
                        if fid in self.keep_ids:
                            kept.append(SeenFrame(float(words[2]), fid, bytes.fromhex(words[3].decode())
                                                  if len(words) > 3 else b""))
                with self.lock:
                    self.frames += len(said)
                    self.kept.extend(kept)
        except OSError:
            return

    def seen(self, arbitration_id: int, since: float = 0.0) -> list[SeenFrame]:
        with self.lock:
            return [f for f in self.kept if f.arbitration_id == arbitration_id and f.t >= since]

    def close(self) -> None:
        self.sock.close()


class HubProcess:
    """``python tests/canhub.py`` as a process of its own; its port, and the ``--set``s of a node on it."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, __file__], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True)
        self.port = int(self.proc.stdout.readline())

    def options(self) -> list[str]:
        sets = ["bus.interface=socketcand", "bus.channel=hub", "bus.options.host=127.0.0.1",
                f"bus.options.port={self.port}", "bus.options.tcp_tune=true"]
        return [arg for s in sets for arg in ("--set", s)]

    def observer(self, keep_ids=()) -> Observer:
        return Observer(self.port, keep_ids)

    def close(self) -> None:
        self.proc.stdin.close()  # the hub ends when its input does
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def main() -> None:
    hub = CanHub()
    threading.Thread(target=hub.serve, name="canhub-accept", daemon=True).start()
    print(hub.port, flush=True)
    sys.stdin.read()  # until the test closes it (or dies)


if __name__ == "__main__":
    main()
