"""The ``hgs`` command line."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from . import __version__
from .config import ConfigError, load_config, to_yaml
from .logs import configure, get_logger

EXIT_CONFIG = 2


def _common(p: argparse.ArgumentParser, config_required: bool = False) -> None:
    p.add_argument("--config", "-c", default=None, required=config_required,
                   help="config file (default: config/default.yaml)")
    p.add_argument("--preset", default=None, help="preset merged over the config (config/presets/NAME.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set guidance.gains.k1=0.5 (repeatable)")
    p.add_argument("--log-format", choices=("console", "json"), default="console")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hgs", description="Haptic guidance steering runtime")
    ap.add_argument("--version", action="version", version=f"hgs_runtime {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run the 120 Hz guidance loop on a CAN bus")
    _common(p)
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--no-status", action="store_true", help="no live one-line status")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _recording(p)

    p = sub.add_parser("check-config", help="validate a config file and print it resolved")
    p.add_argument("file", nargs="?", default=None)
    p.add_argument("--preset", default=None)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    p = sub.add_parser("dbc", help="print the protocol (mapped messages and signals) as a table")
    p.add_argument("--config", "-c", default=None)

    p = sub.add_parser("sim", help="lock-step simulation: control step + plant + driver, no bus")
    _common(p)
    p.add_argument("--course", default=None, help="course name (config/courses) or file")
    p.add_argument("--condition", default=None,
                   choices=("normal", "low-visibility", "declined-attention", "hands-off"))
    p.add_argument("--pulse", action=argparse.BooleanOptionalAction, default=None,
                   help="the 1 N·m, 2 s torque pulse on the straight at sim.pulse_start_s (default: sim.pulse)")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: to the end of the course)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-progress", action="store_true")
    _recording(p)

    p = sub.add_parser("emulate", help="emulated steering unit + simulator as a CAN node")
    _common(p)
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--condition", default=None,
                   choices=("normal", "low-visibility", "declined-attention", "hands-off"))
    p.add_argument("--inject", action="append", default=[], metavar="FAULT[@T[:DURATION]]",
                   help="fault injection, e.g. crc@5, drop-steering@5:1, stall@8, flood@2:3, "
                        "second-controller@4, wrong-dlc@5, counter@5, delay@5:1 (repeatable)")

    p = sub.add_parser("replay", help="feed a recorded CAN log through the control step (or play it onto a bus)")
    p.add_argument("log", help="a CAN log (.blf, .asc, .log, .mf4) or a trial folder")
    p.add_argument("--config", "-c", default=None,
                   help="config (default: the trial's recorded config.yaml, else config/default.yaml)")
    p.add_argument("--preset", default=None, help="merge this preset over the config (a what-if)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="what-if override, e.g. --set guidance.gains.k1=0.5 (repeatable)")
    p.add_argument("--compare", action="store_true",
                   help="report max torque difference and the first diverging cycle")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--out", default=None,
                   help="folder for the recomputed cycles.csv and replay.json (default: replays/<name>-<time>)")
    p.add_argument("--no-out", action="store_true", help="write no files")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--realtime", action="store_true", help="play the log onto a bus with its timing instead")
    p.add_argument("--speed", type=_positive_float, default=1.0, help="--realtime speed factor (default 1)")
    p.add_argument("--channel", default=None, help="--realtime: bus channel (default: the config's)")
    p.add_argument("--interface", default=None, help="--realtime: python-can interface (default: the config's)")
    p.add_argument("--all-frames", action="store_true",
                   help="--realtime: play the runtime's own frames too (default: only the received ones)")
    p.add_argument("--log-format", choices=("console", "json"), default="console")
    p.add_argument("--log-level", default="warning", choices=("debug", "info", "warning", "error"))

    p = sub.add_parser("analyze", help="driving-performance and shared-control metrics of trials")
    p.add_argument("trials", nargs="+", help="trial folders")
    p.add_argument("--by", default="condition", choices=("condition", "participant", "trial", "preset", "course",
                                                          "kind", "none"),
                   help="grouping of the box plots (default: condition)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument("--out", default=None, help="folder for metrics.csv/.json and the plots "
                                               "(default: analysis/<time>)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--parts", action="store_true", help="also one row per named course part (study III)")
    return ap


def _positive_float(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError("expected a number > 0")
    return v


def _recording(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("recording")
    g.add_argument("--out", default=None,
                   help="trial folder (default: trials/<YYYYmmdd-HHMMSS>[-<participant>-<condition>-<trial>])")
    g.add_argument("--can-log", default="blf", choices=("blf", "asc", "log", "mf4"),
                   help="CAN log format (default blf; mf4 is recorded as BLF and converted at the end)")
    g.add_argument("--participant", default=None, help="participant id (manifest, folder name)")
    g.add_argument("--condition-id", default=None, help="condition id (manifest, folder name)")
    g.add_argument("--trial", default=None, help="trial id (manifest, folder name)")
    g.add_argument("--no-record", action="store_true", help="write no trial folder")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure(getattr(args, "log_format", "console"), getattr(args, "log_level", "info"))
    try:
        return COMMANDS[args.command](args)
    except ConfigError as e:
        print(f"hgs: config error: {e}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        return 130


def cmd_check_config(args) -> int:
    from .runtime import build_params

    cfg = load_config(args.file, args.preset, args.overrides)
    build_params(cfg)  # DBC mapping, course, presets
    print(f"# {cfg.source}: valid" + (f" (preset {cfg.preset})" if cfg.preset else ""))
    print(to_yaml(cfg), end="")
    return 0


def cmd_dbc(args) -> int:
    from .protocol import describe
    from .runtime import load_protocol

    cfg = load_config(args.config)
    proto = load_protocol(cfg)
    rows = [("group", "message", "id", "logical", "signal", "bits", "SI/raw", "integrity")] + describe(proto)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for j, r in enumerate(rows):
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if j == 0:
            print("  ".join("-" * w for w in widths))
    print(f"\nDBC: {proto.dbc_path}")
    print("CRC: CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor 0xFF) over ID (LE) + payload with CRC cleared")
    print(f"Counter: +1 mod 2^n per frame; accepted step 1..{proto.max_counter_step}")
    return 0


def cmd_run(args) -> int:
    from .live import LiveLoop, apply_realtime, open_bus, undo_realtime
    from .runtime import build_params

    log = get_logger("hgs.run")
    cfg = load_config(args.config, args.preset, args.overrides)
    params = build_params(cfg)
    emulator = None
    duration = args.duration if args.duration is not None else cfg.live.duration_s
    if cfg.sim.emulate:
        if cfg.bus.interface != "virtual":
            raise ConfigError(cfg.source, "sim.emulate", "false unless bus.interface is 'virtual' "
                              "(run `hgs emulate` as its own process on a real bus)", True)
        from .sim.emulator import start_embedded_emulator

        emulator = start_embedded_emulator(cfg, params)
        if duration is None:
            duration = cfg.sim.duration_s
    recorder = None
    if not args.no_record:
        from .record import TrialRecorder, default_trial_dir

        folder = args.out or default_trial_dir(args.participant, args.condition_id, args.trial)
        recorder = TrialRecorder(
            folder, cfg, kind="run", can_log=args.can_log, argv=sys.argv,
            ids={"participant": args.participant, "condition": args.condition_id, "trial": args.trial},
            extra={"emulated": bool(cfg.sim.emulate),
                   "sim": {"condition": cfg.sim.condition} if cfg.sim.emulate else None},
        ).start()
    bus = open_bus(cfg.bus, params.protocol)
    status = StatusLine(enabled=not args.no_status and not args.json)
    loop = LiveLoop(params, bus, cfg.live, cfg.watchdog.late_threshold_s, on_cycle=status.update)
    relay = None
    if recorder is not None:
        relay = _ShutdownRelay(loop)
        loop.on_cycle = relay.hooks(status.update, recorder.on_cycle)
        loop.on_final = recorder.on_final
        relay.install()
    else:
        loop.install_signal_handlers()
    rt = apply_realtime(cfg.live)
    log.info("run_started", config=cfg.source, preset=cfg.preset, duration_s=duration, realtime=rt,
             trial=str(recorder.folder) if recorder else None)
    summary = {}
    try:
        summary = loop.run(duration)
    finally:
        undo_realtime(rt)
        status.close()
        if emulator is not None:
            emulator.stop()
        bus.shutdown()
        if recorder is not None:
            summary.update(status.summary())
            if emulator is not None:
                summary.update(emulator.summary())
            after = relay.after
            if after is None and loop.first_shutdown_cycle is not None:
                after = loop.first_shutdown_cycle - 1  # the timed ramp-out at the end of --duration
            recorder.finish(summary, shutdown_after_cycle=after)
    if recorder is None:
        summary.update(status.summary())
        if emulator is not None:
            summary.update(emulator.summary())
    else:
        summary["trial"] = str(recorder.folder)
    _print_summary(summary, args.json)
    return 0


class _ShutdownRelay:
    """SIGINT/SIGTERM handling that makes the shutdown request replayable.

    The signal only marks the request; the on_cycle hook of cycle k passes it on to the
    loop, so the step sees ``shutdown`` from the next cycle on and the manifest can
    record ``shutdown_after_cycle = k`` exactly (a signal landing between the loop's
    check and its hook would otherwise make the cycle ambiguous).
    """

    def __init__(self, loop):
        self.loop = loop
        self.pending = False
        self.after: int | None = None

    def request(self, *_args) -> None:
        self.pending = True

    def install(self) -> None:
        import signal

        signal.signal(signal.SIGINT, self.request)
        signal.signal(signal.SIGTERM, self.request)

    def hooks(self, *hooks):
        loop = self.loop

        def on_cycle(rec, out, timing, received=(), sent=()):
            for h in hooks:
                h(rec, out, timing, received, sent)
            if self.pending and self.after is None:
                self.after = rec.cycle
                loop.request_shutdown()

        return on_cycle


class StatusLine:
    """A live one-line status on stderr, refreshed ~10 times a second, plus run metrics."""

    def __init__(self, enabled: bool = True, every: int = 12):
        self.enabled = enabled and sys.stderr.isatty()
        self.every = every
        self.n = 0
        self.max_abs_offset = 0.0
        self.peak_torque = 0.0
        self.sum_sq_offset = 0.0
        self.n_offset = 0
        self.states: dict[str, int] = {}
        self.last = ""

    def update(self, rec, out, timing, received=(), sent=()) -> None:
        from .supervisor import State

        self.n += 1
        name = State(rec.state).name
        self.states[name] = self.states.get(name, 0) + 1
        if not math.isnan(rec.lateral_offset_m) and rec.new_vehicle_sample:
            self.max_abs_offset = max(self.max_abs_offset, abs(rec.lateral_offset_m))
            self.sum_sq_offset += rec.lateral_offset_m ** 2
            self.n_offset += 1
        self.peak_torque = max(self.peak_torque, abs(out.torque))
        if self.enabled and self.n % self.every == 0:
            line = (f"t={rec.t_s:7.2f}s  {name:<11} T={out.torque:+6.3f} N·m  "
                    f"e_y={rec.e_y_m:+6.3f} m  offset={rec.lateral_offset_m:+6.3f} m  "
                    f"late={timing[0] * 1e6:7.1f} µs")
            sys.stderr.write("\r" + line)
            sys.stderr.flush()
            self.last = line

    def close(self) -> None:
        if self.enabled and self.last:
            sys.stderr.write("\n")

    def summary(self) -> dict:
        return {
            "max_abs_lateral_offset_m": self.max_abs_offset,
            "rms_lateral_offset_m": math.sqrt(self.sum_sq_offset / self.n_offset) if self.n_offset else math.nan,
            "peak_guidance_torque_nm": self.peak_torque,
            "cycles_by_state": self.states,
        }


def _print_summary(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, default=float))
        return
    for k, v in summary.items():
        if isinstance(v, float):
            if k.endswith("_s") and ("lateness" in k or "compute" in k or "age" in k):
                print(f"{k:<32} {v * 1e3:10.3f} ms")
            else:
                print(f"{k:<32} {v:10.4f}")
        else:
            print(f"{k:<32} {v}")


def cmd_sim(args) -> int:
    from .sim.lockstep import run_cli

    return run_cli(args)


def cmd_emulate(args) -> int:
    from .sim.emulator import run_cli

    return run_cli(args)


def cmd_replay(args) -> int:
    from .replay import run_cli

    return run_cli(args)


def cmd_analyze(args) -> int:
    from .analysis.trial import run_cli

    return run_cli(args)


COMMANDS = {
    "replay": cmd_replay,
    "analyze": cmd_analyze,
    "run": cmd_run,
    "check-config": cmd_check_config,
    "dbc": cmd_dbc,
    "sim": cmd_sim,
    "emulate": cmd_emulate,
}


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
