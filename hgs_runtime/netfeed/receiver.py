"""The network feed's socket shell: UDP datagrams in, frames for the step out.

:class:`UdpSource` holds the non-blocking sockets of the vehicle-state port and, when
configured, the control port. The live loop's drain calls :meth:`UdpSource.drain` in its
own thread right after the CAN drain (no thread, no blocking call): every pending
datagram becomes a ``can.Message`` on the reserved identifier of its port
(:mod:`hgs_runtime.protocol.datagrams`), CAN FD with the record as its data, time stamped when it
was taken, on a log channel of its own. The step judges it; the recorder logs it like
any received frame, so the trial replays as it ran.

Security: bound to 127.0.0.1 by default. Datagrams from a sender that is not in
``udp.allowed_senders`` (when that list is given, which it must be for any other bind
address) are counted per address and never reach the step, so a foreign sender cannot
move the vehicle the runtime sees. A port already in use is a config error naming it.

:class:`UdpSender` is the sending side for the emulator and ``hgs feed``.
"""

from __future__ import annotations

import ipaddress
import socket
import time

import can

from ..configuration.settings import ConfigError
from ..protocol.datagrams import UDP_CONTROL_ID, UDP_LOG_CHANNEL, UDP_VEHICLE_ID, record_of

RECV_BYTES = 4096  # a longer datagram is cut (and then rejected: not a record)
RECV_BUFFER = 1 << 20  # bytes asked for the receive buffer
MAX_PER_DRAIN = 1024  # datagrams per port and drain: a flood leaves the rest to the next cycle


def _bind(address: str, port: int, file, key: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET6 if ":" in address else socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((address, port))
    except OSError as e:
        sock.close()
        raise ConfigError(file, key, f"a free UDP port on {address} ({e.strerror or e})", port) from None
    sock.setblocking(False)
    try:  # room for a burst or a flood between two drains (the kernel caps it at net.core.rmem_max)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER)
    except OSError:
        pass
    return sock


class UdpSource:
    """The feed's sockets; :meth:`drain` appends each pending datagram as a frame."""

    def __init__(self, *, vehicle: socket.socket | None, control: socket.socket | None,
                 allowed: frozenset[str] | None) -> None:
        self.ports = [(s, fid, fid == UDP_CONTROL_ID) for s, fid in ((vehicle, UDP_VEHICLE_ID),
                                                                      (control, UDP_CONTROL_ID)) if s is not None]
        self.allowed = allowed  # None: any sender (bound to loopback without a list)
        self.datagrams = 0
        self.foreign = 0
        self.foreign_senders: dict[str, int] = {}

    def drain(self, frames: list) -> int:
        """Append every pending datagram from an allowed sender to ``frames`` (oldest first per
        port); the number appended."""
        n = 0
        allowed = self.allowed
        for sock, fid, control in self.ports:
            recv = sock.recvfrom
            for _ in range(MAX_PER_DRAIN):
                try:
                    data, addr = recv(RECV_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP errors reported on the socket: nothing to read
                    break
                if allowed is not None and addr[0] not in allowed:
                    self.foreign += 1
                    self.foreign_senders[addr[0]] = self.foreign_senders.get(addr[0], 0) + 1
                    continue
                record = record_of(data, control)
                frames.append(can.Message(timestamp=time.time(), arbitration_id=fid, is_extended_id=True,
                                          is_fd=True, data=record, dlc=len(record), channel=UDP_LOG_CHANNEL))
                n += 1
        self.datagrams += n
        return n

    def summary(self) -> dict:
        return {"udp_datagrams": self.datagrams, "udp_foreign_datagrams": self.foreign,
                "udp_foreign_senders": dict(self.foreign_senders)}

    def close(self) -> None:
        for sock, _fid, _c in self.ports:
            sock.close()


def allowed_senders(cfg) -> frozenset[str] | None:
    """The sender addresses taken: the configured list; any sender on a loopback bind without one."""
    u = cfg.udp
    if u.allowed_senders:
        return frozenset(str(ipaddress.ip_address(a)) for a in u.allowed_senders)
    return None  # config.validate_udp refuses an empty list on any other bind address


def open_udp_source(cfg) -> UdpSource | None:
    """The feed's sockets for ``cfg`` (None when neither the vehicle state nor the control comes
    over the network); a port in use is a ConfigError naming it."""
    u = cfg.udp
    wants_vehicle, wants_control = cfg.vehicle_feed == "udp", u.control_port is not None
    if not (wants_vehicle or wants_control):
        return None
    vehicle = _bind(u.bind_address, u.vehicle_port, cfg.source, "udp.vehicle_port") if wants_vehicle else None
    try:
        control = _bind(u.bind_address, u.control_port, cfg.source, "udp.control_port") if wants_control else None
    except ConfigError:
        if vehicle is not None:
            vehicle.close()
        raise
    return UdpSource(vehicle=vehicle, control=control, allowed=allowed_senders(cfg))


class UdpSender:
    """Sends records (or any datagram) to one address and port, never blocking."""

    def __init__(self, address: str, port: int, source: str | None = None) -> None:
        self.target = (address, port)
        self.sock = socket.socket(socket.AF_INET6 if ":" in address else socket.AF_INET, socket.SOCK_DGRAM)
        if source is not None:
            self.sock.bind((source, 0))
        self.sock.setblocking(False)
        self.sent = 0
        self.errors = 0

    def send(self, datagram: bytes) -> bool:
        try:
            self.sock.sendto(datagram, self.target)
        except OSError:  # a full buffer, nobody listening (ECONNREFUSED after an ICMP reply)
            self.errors += 1
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self.sock.close()
