"""A live run from start to end: the loop on its bus, the embedded emulator, the recorder.

:func:`run_live` is what ``hgs run`` does once the config is loaded: it starts the
emulated steering unit and simulator when ``sim.emulate`` asks for them, records the
trial when asked to, runs :class:`~hgs_runtime.live.loop.LiveLoop` until its duration, a
signal or a fault stops it, and returns the run's summary (the loop's statistics, the
lateral-offset and torque figures of :class:`RunMetrics`, how it ended (a signal, the
final zero frame), the emulator's counters and the trial folder).
"""

from __future__ import annotations

import dataclasses
import math
import signal
from typing import Callable

from ..commission import commissioning_warning
from ..configuration.settings import check_emulation
from ..configuration.startup import StartUp
from ..recording.crashtrace import CRASH_TRACE, CrashTrace
from ..canbus.adapters import open_bus
from .loop import LiveLoop, apply_realtime, fifo_refused, undo_realtime
from ..logs import get_logger
from ..recording.recorder import Recording
from ..recording.trial import TrialRecorder
from ..sim.emulator import start_embedded_emulator
from ..core.supervisor import Fault, State
from ..netfeed.receiver import open_udp_source

log = get_logger("hgs.run")


class RunMetrics:
    """Figures of a live run gathered cycle by cycle: lateral offset, guidance torque, states and
    its first fault (code, cycle, time). The state it ended in and its last command are the loop's
    own figures (``final_state``, ``last_command_torque_nm``: they hold when a hook failed)."""

    def __init__(self) -> None:
        self.max_abs_offset = 0.0
        self.peak_torque = 0.0
        self.sum_sq_offset = 0.0
        self.n_offset = 0
        self.states: dict[str, int] = {}
        self.first_fault: dict | None = None

    def update(self, rec, out, timing=None, received=(), sent=()) -> None:
        name = State(rec.state).name
        self.states[name] = self.states.get(name, 0) + 1
        if rec.fault and self.first_fault is None:
            self.first_fault = {"fault": Fault(rec.fault).name, "cycle": rec.cycle, "t_s": rec.t_s}
        if not math.isnan(rec.lateral_offset_m) and rec.new_vehicle_sample:
            self.max_abs_offset = max(self.max_abs_offset, abs(rec.lateral_offset_m))
            self.sum_sq_offset += rec.lateral_offset_m ** 2
            self.n_offset += 1
        self.peak_torque = max(self.peak_torque, abs(out.torque))

    def summary(self) -> dict:
        return {
            "max_abs_lateral_offset_m": self.max_abs_offset,
            "rms_lateral_offset_m": math.sqrt(self.sum_sq_offset / self.n_offset) if self.n_offset else math.nan,
            "peak_guidance_torque_nm": self.peak_torque,
            "cycles_by_state": self.states,
            "first_fault": self.first_fault,
        }


class ShutdownRelay:
    """SIGINT/SIGTERM handling that makes the shutdown request replayable.

    The signal only marks the request; the on_cycle hook of cycle k passes it on to the
    loop, so the step sees ``shutdown`` from the next cycle on and the manifest can
    record ``shutdown_after_cycle = k`` exactly (a signal landing between the loop's
    check and its hook would otherwise make the cycle ambiguous).
    """

    def __init__(self, loop: LiveLoop):
        self.loop = loop
        self.pending = False
        self.after: int | None = None

    def request(self) -> None:
        self.pending = True

    def hooks(self, *hooks: Callable) -> Callable:
        """One on_cycle hook calling ``hooks`` in order, then passing a pending request on."""
        loop = self.loop

        def on_cycle(rec, out, timing, received=(), sent=()):
            for h in hooks:
                h(rec, out, timing, received, sent)
            if self.pending and self.after is None:
                self.after = rec.cycle
                loop.request_shutdown()

        return on_cycle

    def shutdown_after_cycle(self) -> int | None:
        """The last cycle before the step saw ``shutdown``: a signal's, else the end of the duration's."""
        if self.after is not None:
            return self.after
        first = self.loop.first_shutdown_cycle
        return first - 1 if first is not None else None  # the timed ramp-out at the end of the duration


class Interruption:
    """The SIGINT/SIGTERM handler of a run: remembers the first signal's name and passes every
    one on to ``request`` (the loop's ``request_shutdown``, or a :class:`ShutdownRelay`'s)."""

    def __init__(self, request: Callable[[], None]) -> None:
        self.request = request
        self.signal: str | None = None  # "SIGINT", "SIGTERM" (None: no signal stopped the run)
        self.saved: dict = {}  # the handlers it replaced

    def __call__(self, signum: int, _frame=None) -> None:
        if self.signal is None:
            self.signal = signal.Signals(signum).name
        self.request()

    def install(self) -> None:
        self.saved = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore(self) -> None:
        """The handlers it replaced, back (once the run, its trial folder included, is finished)."""
        for s, previous in self.saved.items():
            signal.signal(s, previous)


class FinalFrame:
    """The loop's ``on_final`` hook: whether its final zero, disabled frame reached the bus, then
    ``then(sent)`` (the recorder's)."""

    def __init__(self, then: Callable | None = None) -> None:
        self.then = then
        self.sent = False

    def __call__(self, sent) -> None:
        self.sent = bool(sent)  # the frames it sent: none when the bus refused every attempt
        if self.then is not None:
            self.then(sent)


def ending(interruption: Interruption, final: FinalFrame) -> dict:
    """How the run ended, for its summary: the signal that stopped it, whether the final zero frame
    went out."""
    return {"interrupted_by": interruption.signal, "final_zero_frame_sent": final.sent}


def all_of(*hooks: Callable) -> Callable:
    """One on_cycle hook calling ``hooks`` in order."""

    def on_cycle(rec, out, timing, received=(), sent=()):
        for h in hooks:
            h(rec, out, timing, received, sent)

    return on_cycle


def input_counts(counts) -> dict:
    """The step's rejected input frames by reason, and the datagrams' sequence jumps."""
    from ..protocol import RejectReason

    return {"rejected_by_reason": {RejectReason(i).name: n for i, n in enumerate(counts.by_reason) if n},
            "sequence_jumps": counts.jumps}


def live_duration(cfg, requested_s: float | None) -> float | None:
    """The run's duration: the requested one, else ``live.duration_s``, else (emulated) ``sim.duration_s``."""
    if requested_s is not None:
        return requested_s
    if cfg.live.duration_s is not None:
        return cfg.live.duration_s
    return cfg.sim.duration_s if cfg.sim.emulate else None


def start_recorder(boot: StartUp, recording: Recording) -> TrialRecorder:
    """A started recorder of a live trial (``kind="run"``) of the start-up ``boot``."""
    cfg = boot.config
    return TrialRecorder(
        recording.folder, cfg, kind="run", can_log=recording.can_log, sources=boot.sources,
        argv=recording.argv, ids=dict(recording.ids),
        extra={"crash_trace": CRASH_TRACE, "emulated": bool(cfg.sim.emulate),
               "sim": {"condition": cfg.sim.condition} if cfg.sim.emulate else None},
    ).start()


def realtime_settings(live_cfg):
    """The live settings to apply: ``live_cfg``, without SCHED_FIFO where it is not permitted
    (said in one line; the loop then runs at normal priority)."""
    refused = fifo_refused(live_cfg.sched_fifo_priority)
    if refused is None:
        return live_cfg
    log.warning("realtime_not_permitted", priority=live_cfg.sched_fifo_priority, error=refused,
                effect="normal scheduling: a busy machine can make the loop miss deadlines",
                remedy="CAP_SYS_NICE or an rtprio limit (ulimit -r), or live.sched_fifo_priority: null")
    return dataclasses.replace(live_cfg, sched_fifo_priority=None)


def run_live(boot: StartUp, duration_s: float | None = None, *, recording: Recording | None = None,
             on_cycle: Callable | None = None) -> dict:
    """Run the loop on the config's bus and return the summary (see the module docstring).

    ``on_cycle(record, outputs, timing, received, sent)`` is called in the loop thread
    after every cycle (a status line, say). Without a recording, SIGINT and SIGTERM ask
    the loop to shut down directly; with one, through a :class:`ShutdownRelay` (either way the
    ramp-out, then the final zero frame). The summary says how the run ended: ``interrupted_by``
    (the signal's name, None), ``final_zero_frame_sent`` and ``last_command_torque_nm`` (0 after a
    completed ramp-out). ``boot`` is the run's :class:`~hgs_runtime.configuration.startup.StartUp`.
    """
    cfg, params = boot.config, boot.params
    check_emulation(cfg)
    log.info("started_from", **boot.fields())  # which config, unit, DBC, course (and models) are in force
    uncommissioned = commissioning_warning(cfg)
    if uncommissioned is not None:
        log.warning("unit_not_commissioned", **uncommissioned)
    duration = live_duration(cfg, duration_s)
    udp = open_udp_source(cfg)  # first: a port in use stops the run before anything started
    if udp is not None and udp.key_file is not None:
        log.info("udp_control_authenticated", key_file=udp.key_file)
    bus = emulator = None
    try:
        bus = open_bus(cfg.bus, params.protocol)  # a bus that does not open leaves no trial folder
        live_cfg = realtime_settings(cfg.live)
        emulator = (start_embedded_emulator(dataclasses.replace(boot, config=dataclasses.replace(cfg, live=live_cfg)))
                    if cfg.sim.emulate else None)
        recorder = start_recorder(boot, recording) if recording is not None else None
    except BaseException:  # what was opened before the failure is closed again (a recorder that cannot start)
        if emulator is not None:
            emulator.stop()
        if bus is not None:
            bus.shutdown()
        if udp is not None:
            udp.close()
        raise
    metrics = RunMetrics()
    hooks = (metrics.update,) if on_cycle is None else (metrics.update, on_cycle)
    loop = LiveLoop(params, bus, cfg.live, cfg.watchdog.late_threshold_s, udp=udp)
    relay = None
    final = FinalFrame(recorder.on_final if recorder is not None else None)
    loop.on_final = final
    if recorder is not None:
        relay = ShutdownRelay(loop)
        loop.on_cycle = relay.hooks(*hooks, recorder.on_cycle)
        interruption = Interruption(relay.request)
    else:
        loop.on_cycle = all_of(*hooks)
        interruption = Interruption(loop.request_shutdown)
    interruption.install()
    rt = apply_realtime(live_cfg)
    log.info("run_started", config=cfg.source, preset=cfg.preset, duration_s=duration, realtime=rt,
             trial=str(recorder.folder) if recorder else None)
    summary: dict = {}
    with CrashTrace(recorder.folder if recorder is not None else None):
        try:
            summary = loop.run(duration)
        finally:
            undo_realtime(rt)
            if emulator is not None:
                emulator.stop()
            bus.shutdown()
            summary.update(metrics.summary())
            summary.update(ending(interruption, final))
            summary.update(input_counts(loop.state.counts))
            if udp is not None:
                udp.close()
                summary.update(udp.summary())
            if emulator is not None:
                summary.update(emulator.summary())
            if recorder is not None and relay is not None:  # (the relay is made with the recorder)
                shell_fault = {"complete": False} if "shell_fault" in summary else {}  # (see live.loop)
                written = recorder.finish(summary, shutdown_after_cycle=relay.shutdown_after_cycle(), **shell_fault)
                summary["trial_complete"] = bool(written.get("complete"))
            interruption.restore()
    if recorder is not None:
        summary["trial"] = str(recorder.folder)
    return summary
