"""The live 120 Hz loop: a thin shell around :func:`hgs_runtime.core.step.step`.

Schedule: absolute deadlines ``t0 + k·T``. The loop sleeps until ``spin_s`` before
a deadline and then spins (yielding the GIL with ``sleep(0)``), so lateness stays
in the tens of microseconds without drift. A cycle that starts more than one
period late skips the cycles it missed (no catch-up burst); the skipped count goes
to the step, whose watchdog faults after ``deadline_misses_to_fault`` misses in
``deadline_miss_window_cycles``.

Each cycle drains every pending frame with ``recv(timeout=0)`` in this thread (no
Notifier thread on the control path), runs the step, and sends the command and
status frames, each when due (the command messages at their own period: an empty payload
from the step is a cycle in which they are not due), with a plain ``send`` — never the
kernel's periodic broadcast manager, which would keep repeating a stale torque if this loop
stalled. The final zero frame waits, if need be, for the command's period since the last. A
failed send (e.g. ENOBUFS, a full transmit queue) is counted and reported to the
next step, which faults; it is never retried in a burst. With the network feed
(``udp``: a :class:`hgs_runtime.netfeed.receiver.UdpSource`) the same drain then reads every
pending datagram from its non-blocking sockets, as frames after the CAN ones. A record
comes from the feed's sockets only: a CAN frame on a record's reserved id
(:data:`~hgs_runtime.protocol.datagrams.UDP_IDS`) is a foreign frame, counted
(``reserved_ids_from_bus``), reported by a ``reserved_id_from_bus`` event and never given to the
step (nor logged, so a replay of the trial steps as the live run did).

An exception in the shell is a *shell fault*, never a crash of the loop: one in an ``on_cycle``
hook (the recorder, a status line) drops that hook, and the loop ramps out as for a shutdown
request and stops; one anywhere else in a cycle (the drain, the step, a send) stops the loop at
once, the torque cut as for any fault. Either way the final zero frame goes out, a
``shell_fault`` error event names the exception, the cycle and where, and the summary carries it
(``hgs run`` then exits 1 and the trial's manifest says it is not complete).

The loop's events reach the log (the console, and a trial's ``events.jsonl`` through the
recorder's sink) from a thread of their own, :class:`EventLog`, and never more than
:data:`EVENTS_PER_NAME` of one name per :data:`EVENT_INTERVAL_S` (:class:`EventLimit`): a
flood of datagrams that each make an event (a new trial mark, say) costs the loop thread a
count per event and the log one ``events_suppressed`` line per name and interval.
"""

from __future__ import annotations

import gc
import math
import os
import queue
import sys
import threading
import time
from array import array
from dataclasses import dataclass, field
from typing import Any, Callable

import can

from ..logs import cycle_fields, get_logger
from ..core.command import encode_command, encode_extras
from ..core.frames import is_fd_payload
from ..core.step import CycleInputs, StepParams, initial_state, step
from ..core.supervisor import State
from ..protocol.datagrams import UDP_IDS

log = get_logger("hgs.live")


@dataclass
class LoopStats:
    """Per-cycle timing kept by the live loop (seconds)."""

    lateness: array = field(default_factory=lambda: array("d"))
    compute: array = field(default_factory=lambda: array("d"))
    input_age: array = field(default_factory=lambda: array("d"))
    missed: int = 0
    late: int = 0
    tx_failures: int = 0
    frames: int = 0
    cycles: int = 0
    events_suppressed: int = 0  # events the log left out (:class:`EventLimit`)
    reserved_from_bus: int = 0  # CAN frames on a network-feed record's reserved id: foreign, dropped
    last_torque: float = 0.0  # N·m, the last cycle's command (0 once a ramp-out or a fault cut it)
    last_state: int = -1  # the last cycle's supervisor state (-1: no cycle ran)

    def summary(self) -> dict:
        def pct(a, q):
            if not a:
                return math.nan
            s = sorted(a)
            return s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))]

        return {
            "cycles": self.cycles,
            "missed_cycles": self.missed,
            "late_cycles": self.late,
            "tx_failures": self.tx_failures,
            "frames_received": self.frames,
            "events_suppressed": self.events_suppressed,
            "reserved_ids_from_bus": self.reserved_from_bus,
            "final_state": State(self.last_state).name if self.last_state >= 0 else None,
            "last_command_torque_nm": self.last_torque,
            "lateness_median_s": pct(self.lateness, 0.5),
            "lateness_p99_s": pct(self.lateness, 0.99),
            "lateness_max_s": max(self.lateness) if self.lateness else math.nan,
            "compute_median_s": pct(self.compute, 0.5),
            "compute_p99_s": pct(self.compute, 0.99),
            "compute_max_s": max(self.compute) if self.compute else math.nan,
            "input_age_median_s": pct(self.input_age, 0.5),
            "input_age_p99_s": pct(self.input_age, 0.99),
        }


# SCHED_FIFO, and children (threads included) start at normal priority again
FIFO_POLICY = getattr(os, "SCHED_FIFO", 1) | getattr(os, "SCHED_RESET_ON_FORK", 0x40000000)


def fifo_refused(priority: int | None) -> str | None:
    """Why this thread may not run SCHED_FIFO at ``priority`` (None: permitted, or not asked for).
    Tried and undone at once."""
    if not priority:
        return None
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, FIFO_POLICY, os.sched_param(priority))
        os.sched_setscheduler(0, policy, param)
    except (OSError, AttributeError) as e:
        return str(e) or type(e).__name__
    return None


def apply_realtime(live_cfg) -> dict:
    """GC control, SCHED_FIFO (with SCHED_RESET_ON_FORK) and CPU affinity; harmless when refused."""
    done: dict[str, Any] = {}
    if live_cfg.gil_switch_interval_s:
        done["switch_interval"] = sys.getswitchinterval()
        sys.setswitchinterval(live_cfg.gil_switch_interval_s)
    if live_cfg.gc == "freeze":
        gc.collect()
        gc.freeze()
        done["gc"] = "frozen"
    elif live_cfg.gc == "disable":
        gc.collect()
        gc.disable()
        done["gc"] = "disabled"
    if live_cfg.cpu_affinity:
        try:
            os.sched_setaffinity(0, set(live_cfg.cpu_affinity))
            done["cpu_affinity"] = list(live_cfg.cpu_affinity)
        except (OSError, AttributeError, ValueError) as e:
            log.warning("cpu_affinity_refused", error=str(e))
    if live_cfg.sched_fifo_priority:
        try:
            os.sched_setscheduler(0, FIFO_POLICY, os.sched_param(live_cfg.sched_fifo_priority))
            done["sched_fifo"] = live_cfg.sched_fifo_priority
        except (OSError, AttributeError) as e:
            log.warning("sched_fifo_refused", error=str(e))
    return done


def undo_realtime(done: dict) -> None:
    if "switch_interval" in done:
        sys.setswitchinterval(done["switch_interval"])
    if done.get("gc") == "frozen":
        gc.unfreeze()
    elif done.get("gc") == "disabled":
        gc.enable()
    if "sched_fifo" in done:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


# of each event name, at most this many reach the log (the console and a trial's events.jsonl)
# per interval; the rest are counted and summarised (``events_suppressed``) once it is over
EVENTS_PER_NAME = 20
EVENT_INTERVAL_S = 1.0


class EventLimit:
    """The rule of how many events of one name reach the log: at most ``per_interval`` in an
    interval of ``interval_s`` (of ``clock``), the rest counted by name. Constant work per event
    (a look-up and a count), however many a sender makes the step report."""

    def __init__(self, per_interval: int = EVENTS_PER_NAME, interval_s: float = EVENT_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic):
        self.per_interval = per_interval
        self.interval_s = interval_s
        self.clock = clock
        self.total = 0  # events left out, of every name, since the start
        self._end = -math.inf  # the current interval's end
        self._passed: dict[str, int] = {}
        self._held: dict[str, int] = {}  # left out in the current interval, by name

    def admit(self, name: str) -> bool:
        """Whether this event of ``name`` reaches the log (else it is counted)."""
        n = self._passed.get(name, 0)
        if n < self.per_interval:
            self._passed[name] = n + 1
            return True
        self._held[name] = self._held.get(name, 0) + 1
        self.total += 1
        return False

    def ended(self) -> dict[str, int]:
        """When the current interval is over: the events it left out, by name (a new interval
        begins now); else nothing."""
        now = self.clock()
        if now < self._end:
            return {}
        self._end = now + self.interval_s
        self._passed.clear()
        return self.rest()

    def rest(self) -> dict[str, int]:
        """The events left out that no summary has said yet, by name (at the end)."""
        held, self._held = self._held, {}
        return held


class EventLog:
    """Logs the loop's events from a thread of its own, so a slow or broken stderr
    (a stalled pipe, a closed terminal) can never stall or kill the control loop.

    Every event of the loop comes through :meth:`put` (or :meth:`put_step`), the one place
    where :class:`EventLimit` is applied: an event left out costs the loop thread a count, and
    once its interval is over one ``events_suppressed`` warning per name says how many were
    left out (``name``, ``count``, ``interval_s``), at :meth:`close` too. A step event's record
    (:func:`~hgs_runtime.logs.cycle_fields`) is made by the event thread."""

    def __init__(self, limit: EventLimit | None = None) -> None:
        self.limit = limit if limit is not None else EventLimit()
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._run, name="hgs-events", daemon=True)
        self.thread.start()

    def put(self, name: str, fields: dict, level: str = "info") -> None:
        self._put(name, (name, fields, level, None, 0.0))

    def put_step(self, k: int, period_s: float, name: str, fields: dict) -> None:
        """A step event of cycle ``k``: logged with the cycle and its nominal time first."""
        self._put(name, (name, fields, "info", k, period_s))

    def _put(self, name: str, item: tuple) -> None:
        self._summarise(self.limit.ended())
        if self.limit.admit(name):
            self.queue.put(item)

    def tick(self) -> None:
        """Once a cycle: an interval that is over and left events out is summarised now, not
        only when the next event comes."""
        self._summarise(self.limit.ended())

    def _summarise(self, held: dict[str, int]) -> None:
        for name, count in held.items():
            self.queue.put(("events_suppressed", {"name": name, "count": count,
                                                  "interval_s": self.limit.interval_s}, "warning", None, 0.0))

    def _run(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            name, fields, level, k, period_s = item
            try:
                getattr(log, level)(name, **(fields if k is None else cycle_fields(k, period_s, fields)))
            except Exception:  # noqa: BLE001 - logging must never matter to the loop
                pass

    def close(self, timeout: float = 1.0) -> None:
        self._summarise(self.limit.rest())
        self.queue.put(None)
        self.thread.join(timeout)


class LiveLoop:
    """Runs the step at a fixed rate on a python-can bus."""

    def __init__(
        self,
        params: StepParams,
        bus: can.BusABC,
        live_cfg,
        late_threshold_s: float,
        on_cycle: Callable | None = None,
        clock: Callable[[], float] = time.perf_counter,
        udp=None,
    ):
        self.p = params
        self.udp = udp  # the network feed's sockets (netfeed.receiver.UdpSource), drained after the bus
        self.bus = bus
        self.cfg = live_cfg
        self.late_threshold = late_threshold_s
        # on_cycle(record, outputs, timing, received, sent): recorder, status line, tests.
        # ``timing`` = (lateness_s, compute_s, missed); ``received``: the can.Messages
        # drained this cycle in order; ``sent``: the can.Messages sent (timestamped).
        self.on_cycle = on_cycle
        self.clock = clock
        self.on_final: Callable | None = None  # (sent) -> None, for the final zero frame
        self.first_shutdown_cycle: int | None = None  # the first cycle the step saw ``shutdown``
        self.shell_fault: dict | None = None  # the first exception of the shell (see :meth:`run`)
        self.state = initial_state(params)
        self.stats = LoopStats()
        self._events: EventLog | None = None  # while run() runs: the loop thread never writes logs
        self._stop = threading.Event()
        self._shutdown_requested = threading.Event()
        proto = params.protocol
        cmd = proto.command
        self._cmd_id, self._cmd_ext = cmd.frame_id, cmd.is_extended
        self._extra_ids = tuple((c.frame_id, c.is_extended) for c in proto.command_extra)
        st = proto.status
        self._status_id = (st.frame_id, st.is_extended) if st is not None else None
        self._steer_id = proto.steering.frame_id

    # -- control from outside -------------------------------------------
    def request_shutdown(self, *_args) -> None:
        """Ramp out (≤ shutdown_ramp_s), send a final zero frame, return from run()."""
        self._shutdown_requested.set()

    def stop_now(self) -> None:
        self._stop.set()

    # -- the loop ----------------------------------------------------------
    def _send(self, arb_id: int, ext: bool, payload: bytes, sent: list | None = None) -> bool:
        fd = is_fd_payload(payload)
        msg = can.Message(arbitration_id=arb_id, is_extended_id=ext, data=payload, is_fd=fd, bitrate_switch=fd,
                          timestamp=time.time(), is_rx=False)
        try:
            self.bus.send(msg, timeout=0)
        except (can.CanError, OSError) as e:
            self.stats.tx_failures += 1
            self._event("send_failed", {"arbitration_id": hex(arb_id), "error": str(e)}, "error")
            return False
        if sent is not None:
            sent.append(msg)
        return True

    def _event(self, name: str, fields: dict, level: str = "info") -> None:
        """An event of the loop: through the event thread while it runs (so events keep the
        order in which they happened), else logged at once."""
        if self._events is not None:
            self._events.put(name, fields, level)
        else:
            getattr(log, level)(name, **fields)

    def run(self, duration_s: float | None = None) -> dict:
        """Run until ``duration_s`` (the last ``shutdown_ramp_s`` of it a ramp-out), a
        shutdown request (ramp-out, then stop) or :meth:`stop_now`; returns the summary."""
        p = self.p
        period = p.period
        stats = self.stats
        max_cycles = None if duration_s is None else int(round(duration_s / period))
        shutdown_cycles = int(math.ceil(self.cfg.shutdown_ramp_s / period))
        lc = p.config.lifecycle
        if lc is not None:  # a unit with a lifecycle is switched off after the ramp-out: that long at most
            shutdown_cycles += int(math.ceil(lc.shutdown_bound_s() / period))
        shutdown_left = None
        tx_failed = 0
        state = self.state
        k = 0
        log.info("loop_started", rate_hz=1.0 / period, interface=getattr(self.bus, "channel_info", "?"))
        events = self._events = EventLog()
        # deadlines on a grid of whole periods of the clock, so that an emulator in this
        # process can run half a period out of phase (sim.emulator.PHASE_EMBEDDED); the first
        # one chosen after the start-up above (the event thread's start alone takes 0.4–3 ms,
        # more on a loaded machine), which would otherwise count as the first cycle's lateness,
        # or as a missed cycle when it takes longer than the time left to that deadline + a period
        t0 = (math.floor(self.clock() / period) + 1) * period
        try:
            while not self._stop.is_set():
                wake = self._wait_until(t0 + k * period)
                k, lateness, missed = self._skip_missed(t0, k, wake)
                frames, newest_steer_ts = self._drain()
                k, missed = self._skip_held_up(t0, k, missed)
                # a timed run ramps out over its last shutdown_ramp_s, like a signalled stop
                shutdown = self._shutdown_requested.is_set() or (
                    max_cycles is not None and k >= max_cycles - shutdown_cycles)
                if shutdown and shutdown_left is None:
                    shutdown_left = shutdown_cycles
                    self.first_shutdown_cycle = k
                    events.put_step(k, period, "shutdown_requested", {})
                late = lateness > self.late_threshold
                inputs = CycleInputs(k, frames, missed=missed, late=late, tx_failed=tx_failed,
                                     bus_error=self._bus_in_error(), shutdown=shutdown)
                state, out, rec = step(p, state, inputs, k * period)
                tx_failed, sent = self._send_outputs(out)
                self._account(k, wake, lateness, missed, late, frames, newest_steer_ts, out, rec, sent)
                stats.cycles += 1
                k += 1
                if shutdown_left is not None:
                    shutdown_left -= 1
                    ramped_out = out.torque == 0.0 and rec.state != State.RAMP_OUT and (not out.enable or lc is not None)
                    if (ramped_out and out.unit_off) or shutdown_left <= 0:
                        break
                if max_cycles is not None and k >= max_cycles:
                    break
        except Exception as e:  # noqa: BLE001 - a fault of the shell itself: recorded, the torque cut at once
            self._shell_fault(e, k, "cycle")
        finally:
            self.state = state
            # its event after every event of the loop; no sooner than the command's period after the last
            sent_t, cmd_cfg = state.command.sent_t, p.config.command
            self._final_frame(tx_failed, not_before=t0 + sent_t + cmd_cfg.send_period
                              if sent_t is not None and cmd_cfg.every > 1 else 0.0)
            self._events = None
            events.close()
            stats.events_suppressed = events.limit.total
        summary = stats.summary()
        if self.shell_fault is not None:
            summary["shell_fault"] = self.shell_fault
        log.info("loop_stopped", **{k_: (round(v, 7) if isinstance(v, float) else v) for k_, v in summary.items()})
        return summary

    def _wait_until(self, deadline: float) -> float:
        """Sleep until ``spin_s`` before the deadline, then spin; the wake-up time."""
        clock = self.clock
        now = clock()
        if deadline - now > self.cfg.spin_s:
            time.sleep(deadline - now - self.cfg.spin_s)
        while clock() < deadline:
            time.sleep(0)
        return clock()

    def _skip_missed(self, t0: float, k: int, wake: float) -> tuple[int, float, int]:
        """A wake-up a period or more after its deadline skips the deadlines it missed:
        ``(cycle, lateness behind its own deadline, cycles skipped)``."""
        period = self.p.period
        lateness = wake - (t0 + k * period)
        missed = 0
        if lateness >= period:
            missed = int(lateness // period)
            k += missed
            lateness = wake - (t0 + k * period)
            self.stats.missed += missed
        if lateness > self.late_threshold:
            self.stats.late += 1
        return k, lateness, missed

    def _drain(self) -> tuple[list, float | None]:
        """The frames received since the last cycle (at most 4096: a flood leaves the rest for
        the next), and the newest steering frame's time stamp."""
        recv = self.bus.recv
        frames: list = []
        newest_steer_ts = None
        for _ in range(4096):
            m = recv(timeout=0)
            if m is None:
                break
            if m.is_extended_id and m.arbitration_id in UDP_IDS:
                self._reserved_from_bus(m)
                continue
            frames.append(m)
            if m.arbitration_id == self._steer_id:
                newest_steer_ts = m.timestamp
        if self.udp is not None:
            self.udp.drain(frames)
        self.stats.frames += len(frames)
        return frames, newest_steer_ts

    def _reserved_from_bus(self, m: can.Message) -> None:
        """A CAN frame on a network-feed record's id: not from the feed's sockets, so foreign."""
        self.stats.reserved_from_bus += 1
        self._event("reserved_id_from_bus", {"arbitration_id": hex(m.arbitration_id), "data": bytes(m.data).hex(),
                                             "count": self.stats.reserved_from_bus}, "warning")

    def _skip_held_up(self, t0: float, k: int, missed: int) -> tuple[int, int]:
        """The cycle is the moment its inputs were sampled: the end of the drain. A cycle held
        up before that (preemption, the GIL, a backlog) would otherwise date frames that
        arrived during the hold-up to its nominal start, and the next cycle would judge them
        older than they are (a false stale fault): a hold-up of a period or more skips."""
        period = self.p.period
        held = self.clock() - (t0 + k * period)
        if held >= period:
            extra = int(held // period)
            k += extra
            missed += extra
            self.stats.missed += extra
        return k, missed

    def _send_outputs(self, out) -> tuple[int, list]:
        """Send the command frames and the status frame, each when due (an empty command payload:
        the command messages are not due this cycle): ``(tx_failed bits, sent)``."""
        sent: list = []
        tx_failed = 0
        if out.command:
            tx_failed = 0 if self._send(self._cmd_id, self._cmd_ext, out.command, sent) else 1
            for (fid, ext), payload in zip(self._extra_ids, out.extra):  # the unit's further command messages
                if not self._send(fid, ext, payload, sent):
                    tx_failed |= 1
        if out.status is not None and self._status_id is not None:
            if not self._send(self._status_id[0], self._status_id[1], out.status, sent):
                tx_failed |= 2
        return tx_failed, sent

    def _account(self, k: int, wake: float, lateness: float, missed: int, late: bool, frames: list,
                 newest_steer_ts: float | None, out, rec, sent: list) -> None:
        """The cycle's timing figures, its events to the log thread (:class:`EventLog`), the on_cycle hook."""
        stats = self.stats
        compute = self.clock() - wake
        stats.last_torque, stats.last_state = out.torque, int(rec.state)
        stats.lateness.append(lateness)
        stats.compute.append(compute)
        if newest_steer_ts is not None:
            stats.input_age.append(max(0.0, time.time() - newest_steer_ts))
        events = self._events
        if events is not None:
            for name, fields in out.events:
                events.put_step(k, self.p.period, name, fields)
            events.tick()
        if self.on_cycle is not None:
            try:
                self.on_cycle(rec, out, (lateness, compute, missed), frames, sent)
            except Exception as e:  # noqa: BLE001 - a broken hook: control goes on, ramps out and stops
                self.on_cycle = None
                self._shell_fault(e, k, "on_cycle")
                self.request_shutdown()

    def _shell_fault(self, error: Exception, k: int, where: str) -> None:
        """An exception in the shell: the run's ``shell_fault`` (the first), an error event naming it."""
        fault = {"error": f"{type(error).__name__}: {error}", "where": where, "cycle": k,
                 "t_s": round(k * self.p.period, 6)}
        if self.shell_fault is None:
            self.shell_fault = fault
        self._event("shell_fault", fault, "error")

    def _final_frame(self, tx_failed: int = 0, attempts: int = 20, not_before: float = 0.0) -> None:
        """A zero, disabled command, whatever happened: retried every millisecond for up to
        ``attempts`` ms while the bus refuses it (e.g. a full transmit queue), with the
        counter a receiver expects (the failed last command's, if it never went out); sent no
        sooner than ``not_before`` on the loop's clock (the unit's spacing of command frames)."""
        if not_before > self.clock():
            self._wait_until(not_before)
        layout = self.p.tables.command
        counter = self.state.command.counter
        if tx_failed & 1 and layout.modulus > 0:
            counter = (counter - 1) % layout.modulus
        payload = encode_command(layout, 0.0, False, counter)
        extras = encode_extras(layout, False, counter)
        sent: list = []
        for _ in range(attempts):
            if self._send(self._cmd_id, self._cmd_ext, payload, sent):
                for (fid, ext), data in zip(self._extra_ids, extras):
                    self._send(fid, ext, data, sent)
                self._event("final_zero_frame_sent", {})
                break
            time.sleep(0.001)
        else:
            self._event("final_zero_frame_not_sent", {"attempts": attempts}, "error")
        if self.on_final is not None:
            try:
                self.on_final(sent)
            except Exception as e:  # noqa: BLE001 - the recorder must not hide the loop's own outcome
                self._event("on_final_failed", {"error": str(e)}, "error")

    def _bus_in_error(self) -> bool:
        try:
            return self.bus.state == can.BusState.ERROR
        except (NotImplementedError, AttributeError, can.CanError):
            return False
