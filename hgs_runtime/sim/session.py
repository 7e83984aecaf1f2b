"""Simulated runs from start to end: a lock-step simulation, the emulator node on a bus.

:func:`run_sim` is ``hgs sim`` once the config is loaded: the closed loop of the control
step, plant and driver (:func:`~hgs_runtime.sim.lockstep.simulate`), its summary, and,
when asked, the trial folder with the frames as they would have crossed the bus.
:func:`run_emulator` is ``hgs emulate``: the plant as a CAN node on the config's bus
until its duration or a signal ends it.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

from ..live import open_bus
from ..logs import get_logger
from ..record import Recording, record_sim
from .emulator import Emulator, udp_sender
from .lockstep import simulate, summarize
from .node import Injection, build_node

log = get_logger("hgs.emulate")


def run_sim(cfg, params, *, condition: str | None = None, pulse: bool | None = None,
            duration_s: float | None = None, recording: Recording | None = None, progress=None) -> dict:
    """Simulate and return the summary (with the course, condition, preset and pulse of the run).

    ``condition`` and ``pulse`` default to the config's ``sim.condition`` and ``sim.pulse``;
    ``duration_s`` to the end of the course. With a ``recording`` the trial folder is
    written (frames, cycles, manifest, and the summary as ``summary.json``) and its path
    is the summary's ``trial``.
    """
    node = build_node(cfg, params, condition=condition, pulse=pulse)
    start_time = time.time()
    res = simulate(params, node, duration_s, keep_frames=recording is not None, progress=progress)
    summary = summarize(params, res)
    condition = condition or cfg.sim.condition
    pulse = cfg.sim.pulse if pulse is None else pulse
    summary.update({"course": params.course.name, "condition": condition,
                    "preset": cfg.preset, "pulse": pulse})
    if recording is not None:
        folder = Path(recording.folder)
        record_sim(
            folder, cfg, params, res, can_log=recording.can_log, argv=recording.argv, start_time=start_time,
            ids=dict(recording.ids),
            extra={"sim": {"condition": condition, "pulse": pulse, "course": params.course.name,
                           "duration_s": len(res.records) * params.period}},
            summary=summary,
        )
        (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        summary["trial"] = str(folder)
    return summary


def run_emulator(cfg, params, *, injections: list[Injection] | None = None, condition: str | None = None,
                 duration_s: float | None = None) -> dict:
    """Run the emulator node on the config's bus (SIGINT/SIGTERM stop it); its summary."""
    injections = list(injections or ())
    node = build_node(cfg, params, condition=condition, injections=injections)
    bus = open_bus(cfg.bus)
    udp = udp_sender(cfg)
    emu = Emulator(node, bus, params.period, udp=udp)
    signal.signal(signal.SIGTERM, lambda *_: emu.stop())
    signal.signal(signal.SIGINT, lambda *_: emu.stop())
    log.info("emulator_started", channel=cfg.bus.channel, interface=cfg.bus.interface,
             injections=[i.kind for i in injections])
    try:
        emu.run(duration_s)
    finally:
        bus.shutdown()
        if udp is not None:
            udp.close()
    return emu.summary()
