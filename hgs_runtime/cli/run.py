"""``hgs run``: the 120 Hz guidance loop on a CAN bus, recorded as a trial folder."""

from __future__ import annotations

import sys

from ..configuration.settings import load_config
from ..configuration.startup import start_up
from ..live.session import run_live
from .recording import recording_from_args
from .status import StatusLine, print_summary

EXIT_FAULT = 3  # the run ended in FAULT (hgs_runtime.cli's exit statuses)


def run_cli(args) -> int:
    cfg = load_config(args.config, args.preset, args.overrides)
    boot = start_up(cfg)
    status = StatusLine(enabled=not args.no_status and not args.json)
    try:
        summary = run_live(boot, args.duration, recording=recording_from_args(args),
                           on_cycle=status.update)
    finally:
        status.close()
    print_summary(summary, args.json, period_s=cfg.period_s)
    sys.stdout.flush()
    if summary.get("final_state") == "FAULT":
        print(f"hgs: {fault_line(summary)}", file=sys.stderr)
        return EXIT_FAULT
    return 0


def fault_line(summary: dict) -> str:
    """The last line of a run that ended in FAULT: its first fault, cycle and time."""
    first = summary.get("first_fault") or {}
    return (f"the run ended in FAULT; first fault {first.get('fault', '?')} at cycle {first.get('cycle', '?')} "
            f"(t = {first.get('t_s', float('nan')):.3f} s)")
