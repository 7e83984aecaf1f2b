"""``hgs run``: the 120 Hz guidance loop on a CAN bus, recorded as a trial folder."""

from __future__ import annotations

import sys

from ..configuration.settings import load_config
from ..configuration.startup import start_up
from ..live.session import all_of, run_live
from ..live.telemetry import TelemetrySender
from .exits import EXIT_DONE, EXIT_FAILED, EXIT_FAULT, EXIT_INTERRUPTED
from .recording import recording_from_args
from .status import StatusLine, print_summary


def run_cli(args) -> int:
    cfg = load_config(args.config, args.preset, args.overrides)
    boot = start_up(cfg)
    status = StatusLine(enabled=not args.no_status and not args.json)
    telemetry = TelemetrySender(boot.params, args.telemetry) if args.telemetry is not None else None
    if telemetry is not None and (args.participant or args.trial or args.condition_id):
        telemetry.set_session(args.participant, args.trial, None, args.condition_id)
    hook = status.update if telemetry is None else all_of(status.update, telemetry)
    try:
        summary = run_live(boot, args.duration, recording=recording_from_args(args), on_cycle=hook)
    finally:
        status.close()
        if telemetry is not None:
            telemetry.close()
    if telemetry is not None:
        summary.update(telemetry.summary())
    print_summary(summary, args.json, period_s=cfg.period_s)
    sys.stdout.flush()
    if summary.get("interrupted_by"):
        print(f"hgs run: {interrupted_line(summary)}", file=sys.stderr)
    if summary.get("shell_fault"):
        sf = summary["shell_fault"]
        final = ("the final zero frame was sent" if summary.get("final_zero_frame_sent")
                 else "the final zero frame was NOT sent (the bus refused it): check the unit")
        print(f"hgs: the run stopped on a fault of the runtime itself ({sf['error']}, in {sf['where']} at cycle "
              f"{sf['cycle']}); {final}", file=sys.stderr)
        return EXIT_FAULT
    if summary.get("final_state") == "FAULT":
        print(f"hgs: {fault_line(summary)}", file=sys.stderr)
        return EXIT_FAULT
    if summary.get("interrupted_by"):
        return EXIT_INTERRUPTED
    if summary.get("trial_complete") is False:
        print(f"hgs run: {incomplete_line(summary)}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_DONE


def incomplete_line(summary: dict) -> str:
    """The last line of a run whose trial folder lacks part of what the run produced."""
    return (f"the trial in {summary.get('trial')} is incomplete: the recorder dropped part of it "
            "(its manifest.json says what, complete: false)")


def fault_line(summary: dict) -> str:
    """The last line of a run that ended in FAULT: its first fault, cycle and time."""
    first = summary.get("first_fault") or {}
    return (f"the run ended in FAULT; first fault {first.get('fault', '?')} at cycle {first.get('cycle', '?')} "
            f"(t = {first.get('t_s', float('nan')):.3f} s)")


def interrupted_line(summary: dict) -> str:
    """The last line of a run a signal stopped: what became of the torque, as the run's summary
    shows it (the last command's torque, whether the final zero frame went out), and the trial."""
    torque = summary.get("last_command_torque_nm", 0.0)
    ramp = ("the guidance torque ramped out to 0 N·m" if torque == 0.0
            else f"the guidance torque did NOT reach 0 (last command {torque:+.3f} N·m)")
    final = ("the final zero frame was sent" if summary.get("final_zero_frame_sent")
             else "the final zero frame was NOT sent (the bus refused it): check the unit")
    trial = f"; trial in {summary['trial']}" if summary.get("trial") else ""
    return f"interrupted by {summary['interrupted_by']}: {ramp}, {final}{trial}"
