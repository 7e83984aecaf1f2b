"""``hgs sim``: a lock-step simulation (control step, plant, driver; no bus), recorded as a trial.

With ``--telemetry [PORT]`` the run's cycles go to ``hgs monitor`` once simulated (and recorded), at
``--speed`` times real time (default 1: the monitor shows the drive as if it were live;
:class:`hgs_runtime.live.telemetry.Paced`), then the summary is printed.
"""

from __future__ import annotations

import json
import sys

from ..configuration.settings import load_config
from ..configuration.startup import log_start, start_up
from ..live.telemetry import Paced, TelemetrySender, publish_records
from ..progress import Progress
from ..sim.simulate import run_sim
from .exits import EXIT_USAGE
from .recording import recording_from_args
from .status import print_fields


def run_cli(args) -> int:
    if args.speed is not None and args.telemetry is None:
        print("hgs sim: error: --speed goes with --telemetry (the pace the cycles are sent to hgs monitor at)",
              file=sys.stderr)
        return EXIT_USAGE
    overrides = list(args.overrides)
    if args.course:
        overrides.append(f"course={args.course}")
    cfg = load_config(args.config, args.preset, overrides)
    boot = start_up(cfg, simulated=True)
    log_start(boot)
    progress = None if args.no_progress else Progress(1.0, f"sim {boot.params.course.name}")
    sender = TelemetrySender(boot.params, args.telemetry) if args.telemetry is not None else None
    speed = 1.0 if args.speed is None else args.speed

    def publish(records, to: TelemetrySender) -> None:
        publish_records(records, Paced(to, speed), None if args.no_progress else Progress(1.0, f"telemetry x{speed:g}"))

    try:
        summary = run_sim(boot, condition=args.condition, pulse=args.pulse, duration_s=args.duration,
                          recording=recording_from_args(args), progress=progress,
                          publish=(lambda records: publish(records, sender)) if sender is not None else None)
    finally:
        if sender is not None:
            sender.close()
    if sender is not None:
        summary.update(sender.summary())
    if args.json:
        print(json.dumps(summary))
    else:
        print_fields(summary)
    return 0
