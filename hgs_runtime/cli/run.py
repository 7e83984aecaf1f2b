"""``hgs run``: the 120 Hz guidance loop on a CAN bus, recorded as a trial folder."""

from __future__ import annotations

from ..config import load_config
from ..runtime import build_params
from ..session import run_live
from .recording import recording_from_args
from .status import StatusLine, print_summary


def run_cli(args) -> int:
    cfg = load_config(args.config, args.preset, args.overrides)
    params = build_params(cfg)
    status = StatusLine(enabled=not args.no_status and not args.json)
    try:
        summary = run_live(cfg, params, args.duration, recording=recording_from_args(args),
                           on_cycle=status.update)
    finally:
        status.close()
    print_summary(summary, args.json)
    return 0
