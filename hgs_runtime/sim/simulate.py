"""Simulated runs from start to end: a lock-step simulation, the emulator node on a bus.

:func:`run_sim` is ``hgs sim`` once the config is loaded: the closed loop of the control
step, plant and driver (:func:`~hgs_runtime.sim.lockstep.simulate`), its summary, and,
when asked, the trial folder with the frames as they would have crossed the bus.
:func:`run_emulator` is ``hgs emulate``: the plant as a CAN node on the config's bus
until its duration or a signal ends it.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import time
from pathlib import Path
from typing import Callable

from ..configuration.startup import StartUp
from ..canbus.adapters import open_bus
from ..logs import get_logger
from ..recording.crashtrace import CRASH_TRACE, CrashTrace
from ..recording.recorder import Recording, begin_trial
from ..recording.trial import record_sim
from .emulator import Emulator, udp_sender
from .lockstep import simulate, summarize
from .node import Injection, build_node

log = get_logger("hgs.emulate")


def sim_duration(cfg, requested_s: float | None) -> float | None:
    """``hgs sim``'s duration: the requested one (``--duration``), else ``sim.duration_s`` where the
    config gives it itself (its file, its preset, ``--set``), else None: to the end of the course.
    (The shipped default's, 100 s, is the emulated ``hgs run``'s; a simulation runs the whole course.)"""
    if requested_s is not None:
        return requested_s
    return cfg.sim.duration_s if cfg.gives("sim.duration_s") else None


def run_sim(boot: StartUp, *, condition: str | None = None, pulse: bool | None = None,
            duration_s: float | None = None, recording: Recording | None = None, progress=None,
            publish: Callable[[list], None] | None = None) -> dict:
    """Simulate and return the summary (with the course, condition, preset and pulse of the run).

    ``condition`` and ``pulse`` default to the config's ``sim.condition`` and ``sim.pulse``;
    ``duration_s`` to :func:`sim_duration`'s. With a ``recording`` the trial folder is
    written (frames, cycles, events, manifest, and the summary as ``summary.json``) and its
    path is the summary's ``trial``; its config gives the duration simulated as
    ``sim.duration_s``, so it simulates the same cycles again. ``publish``, when given, gets
    the run's cycle records once it has run and its trial folder is written (``hgs sim
    --telemetry``: :func:`hgs_runtime.live.telemetry.publish_records` at real time), so an
    interrupted publishing leaves the trial whole.
    """
    cfg, params = boot.config, boot.params
    node = build_node(boot, condition=condition, pulse=pulse)
    folder = Path(recording.folder) if recording is not None else None
    with CrashTrace(folder):
        if recording is not None:
            begin_trial(recording, "sim", {"crash_trace": CRASH_TRACE})  # a death while simulating is told
        start_time = time.time()
        res = simulate(params, node, sim_duration(cfg, duration_s), keep_frames=recording is not None,
                       progress=progress)
        summary = summarize(params, res)
        condition = condition or cfg.sim.condition
        pulse = cfg.sim.pulse if pulse is None else pulse
        summary.update({"course": params.course.name, "condition": condition,
                        "preset": cfg.preset, "pulse": pulse})
        if recording is not None:
            _record(recording, cfg, params, res, summary, start_time, boot.sources)
    if publish is not None:
        publish(res.records)
    return summary


def _record(recording: Recording, cfg, params, res, summary: dict, start_time: float, sources=None) -> None:
    """The trial folder of a finished simulation; its path goes into the summary as ``trial``."""
    folder = Path(recording.folder)
    simulated_s = len(res.records) * params.period
    if simulated_s > 0.0:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration_s=simulated_s))
    record_sim(
        folder, cfg, params, res, can_log=recording.can_log, argv=recording.argv, start_time=start_time,
        ids=dict(recording.ids), sources=sources,
        extra={"crash_trace": CRASH_TRACE,
               "sim": {"condition": summary["condition"], "pulse": summary["pulse"], "course": params.course.name,
                       "duration_s": simulated_s}},
        summary=summary,
    )
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    summary["trial"] = str(folder)


def run_emulator(boot: StartUp, *, injections: list[Injection] | None = None, condition: str | None = None,
                 duration_s: float | None = None) -> dict:
    """Run the emulator node on the config's bus (SIGINT/SIGTERM stop it); its summary, with the
    signal that stopped it (``interrupted_by``, None)."""
    cfg, params = boot.config, boot.params
    injections = list(injections or ())
    node = build_node(boot, condition=condition, injections=injections)
    bus = open_bus(cfg.bus)
    udp = udp_sender(cfg)
    emu = Emulator(node, bus, params.period, udp=udp)
    stopped_by: list[str] = []

    def stop(signum: int, _frame=None) -> None:
        stopped_by.append(signal.Signals(signum).name)
        emu.stop()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    log.info("emulator_started", channel=cfg.bus.channel, interface=cfg.bus.interface,
             injections=[i.kind for i in injections])
    try:
        emu.run(duration_s)
    finally:
        bus.shutdown()
        if udp is not None:
            udp.close()
    return {**emu.summary(), "interrupted_by": stopped_by[0] if stopped_by else None}
