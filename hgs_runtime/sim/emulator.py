"""The emulator node: the plant as a CAN node playing steering unit and simulator.

It runs the node's cycles at the loop's rate (120 Hz) on its own absolute-deadline
schedule: the vehicle-state frames go out every cycle, each steering message at its own
declared period (a profile's ``period_s``), in the first cycle at or after each point of
that period's grid (see :mod:`hgs_runtime.sim.node`: 50 Hz from 120 Hz cycles is 20 ms on
average, with gaps of 2 and 3 cycles). It applies the torque commands it receives (with
the steering unit's own safety, see :mod:`hgs_runtime.sim.node`) and can misbehave on
purpose (``--inject``) so the runtime's watchdog can be tested on a real bus.

``hgs emulate`` runs it as its own process (e.g. on ``vcan0`` beside ``hgs run``);
``hgs run`` with ``sim.emulate: true`` starts it in a thread on python-can's
virtual bus (the built-in default that needs no hardware).

With ``vehicle_feed: udp`` the node makes the vehicle state as the network feed's record
(:mod:`hgs_runtime.protocol.datagrams`) and the emulator sends it as a UDP datagram to
``udp.emulator_address`` and ``udp.vehicle_port`` instead of CAN frames (the injections
act on it alike: ``drop-vehicle``, ``vehicle-crc``, ``delay``, ``stall``).
"""

from __future__ import annotations

import heapq
import math
import os
import threading
import time

import can

from ..core.frames import is_fd_payload
from ..logs import get_logger
from ..protocol.datagrams import UDP_IDS
from ..netfeed.receiver import UdpSender
from .node import PlantNode, build_node

log = get_logger("hgs.emulate")

# An emulator thread beside the live loop in one process runs its cycles half a period
# after the loop's deadlines (both keep to a grid of whole periods of perf_counter), so
# the plant's python work never holds the GIL when the loop's deadline comes.
PHASE_EMBEDDED = 0.5


class Emulator:
    def __init__(self, node: PlantNode, bus: can.BusABC, period: float, clock=time.perf_counter,
                 fifo_priority: int | None = None, phase: float | None = None, udp: UdpSender | None = None):
        self.node = node
        self.udp = udp  # the vehicle-state datagrams' sender (vehicle_feed: udp)
        # None: the schedule starts now; a fraction of a period: cycles at (n + phase)·T of the clock
        self.phase = phase
        self.fifo_priority = fifo_priority  # SCHED_FIFO for this thread (embedded use beside a FIFO loop)
        self.bus = bus
        self.period = period
        self.clock = clock
        self.stop_event = threading.Event()
        self.cycles = 0
        self.send_errors = 0
        self._held: list = []  # (release_time, seq, msg) for the delay injection
        self._seq = 0

    def stop(self) -> None:
        self.stop_event.set()

    def run(self, duration_s: float | None = None) -> None:
        node, bus, T = self.node, self.bus, self.period
        if self.fifo_priority:
            # Same process as a SCHED_FIFO control loop: without this, the loop would wait for the
            # GIL held by a preempted, normal-priority emulator thread (priority inversion).
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0x40000000),
                                      os.sched_param(self.fifo_priority))
            except (OSError, AttributeError) as e:
                log.warning("emulator_sched_fifo_refused", error=str(e))
        cmd_ids = {c.frame_id for c in (node.protocol.command, *node.protocol.command_extra)}
        t0 = self.clock()
        if self.phase is not None:
            t0 = (math.floor(t0 / T) + 1 + self.phase) * T
        k = 0
        n_max = None if duration_s is None else int(round(duration_s / T))
        while not self.stop_event.is_set() and (n_max is None or k < n_max):
            deadline = t0 + k * T
            now = self.clock()
            if deadline > now:
                time.sleep(deadline - now)
            now = self.clock()
            skipped = 0
            if now - deadline >= T:  # overran: skip, as the runtime does
                skipped = int((now - deadline) // T)
                k += skipped
                node.advance(skipped * T)  # the vehicle kept moving through the skipped cycles
            t = k * T
            while True:
                m = bus.recv(timeout=0)
                if m is None:
                    break
                if m.arbitration_id in cmd_ids and not m.is_error_frame:
                    node.receive(m.arbitration_id, m.data, m.dlc, t, m.is_extended_id)
            delay = node._active("delay", t)
            for f in node.frames(t):
                fd = is_fd_payload(f.data)
                msg = can.Message(arbitration_id=f.arbitration_id, is_extended_id=f.is_extended_id,
                                  data=f.data[:f.dlc], dlc=f.dlc, is_fd=fd, bitrate_switch=fd)
                if delay:
                    self._seq += 1
                    heapq.heappush(self._held, (now + (delay.value or 0.1), self._seq, msg))
                else:
                    self._send(msg)
            while self._held and self._held[0][0] <= now:
                self._send(heapq.heappop(self._held)[2])
            node.advance(T)  # this cycle
            self.cycles += 1
            k += 1

    def _send(self, msg: can.Message) -> None:
        if self.udp is not None and msg.is_extended_id and msg.arbitration_id in UDP_IDS:
            if not self.udp.send(bytes(msg.data)):
                self.send_errors += 1
            return
        try:
            self.bus.send(msg, timeout=0)
        except (can.CanError, OSError):
            self.send_errors += 1

    def summary(self) -> dict:
        c = self.node.counters
        return {
            "emulator_cycles": self.cycles,
            "emulator_commands_ok": c.commands_ok,
            "emulator_commands_rejected": c.commands_rejected,
            "emulator_command_timeouts": c.timeouts,
            "emulator_send_errors": self.send_errors,
        }


class EmbeddedEmulator:
    """An emulator thread on the virtual bus of the same process."""

    def __init__(self, emulator: Emulator):
        self.emulator = emulator
        self.thread = threading.Thread(target=emulator.run, name="hgs-emulator", daemon=True)

    def start(self) -> "EmbeddedEmulator":
        self.thread.start()
        return self

    def stop(self) -> None:
        self.emulator.stop()
        self.thread.join(timeout=2.0)
        self.emulator.bus.shutdown()
        if self.emulator.udp is not None:
            self.emulator.udp.close()

    def summary(self) -> dict:
        return self.emulator.summary()


def start_embedded_emulator(boot, injections=None, condition=None) -> EmbeddedEmulator:
    """The emulated unit and simulator of a simulating start-up, on the config's virtual bus."""
    cfg, params = boot.config, boot.params
    bus = can.Bus(interface="virtual", channel=cfg.bus.channel, receive_own_messages=False)
    node = build_node(boot, condition=condition, injections=injections)
    prio = cfg.live.sched_fifo_priority
    return EmbeddedEmulator(Emulator(node, bus, params.period, fifo_priority=max(1, prio - 1) if prio else None,
                                     phase=PHASE_EMBEDDED, udp=udp_sender(cfg))).start()


def udp_sender(cfg) -> UdpSender | None:
    """The emulated simulator's datagram sender (None: the vehicle state goes on CAN)."""
    if cfg.vehicle_feed != "udp":
        return None
    return UdpSender(cfg.udp.emulator_address, cfg.udp.vehicle_port)

