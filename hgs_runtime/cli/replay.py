"""``hgs replay``: feed a recorded CAN log through the control step, or play it onto a bus.

(Moved here from ``hgs_runtime/replay.py``; the library part stays in :mod:`hgs_runtime.replay`.)
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..replay import (ConfigMismatch, LogError, ReplaySource, hash_warnings, load_trial_config, play, read_log,
                      replay, resolve_source, write_records_csv)


def run_cli(args) -> int:
    import dataclasses
    import sys

    from ..config import ConfigError, load_config
    from ..progress import Progress
    from ..runtime import build_params

    def warn(msg: str) -> None:
        print(f"hgs replay: warning: {msg}", file=sys.stderr)

    try:
        src = resolve_source(args.log)
    except LogError as e:
        print(f"hgs replay: error: {e}", file=sys.stderr)
        return 1
    config_warnings: list[str] = []
    man = src.manifest or {}
    if args.config is not None:
        cfg = load_config(args.config, args.preset, args.overrides)
        if man:
            config_warnings += hash_warnings(man, cfg)
    elif src.trial is not None and (src.trial / "config.yaml").exists():
        cfg = load_trial_config(src.trial / "config.yaml", args.preset, args.overrides)
        if man:
            config_warnings += hash_warnings(man, cfg)
    else:
        cfg = load_config(None, args.preset, args.overrides)
        if src.trial is None:
            config_warnings.append("no trial manifest next to the log: using the default config "
                                   "(give --config to replay with the recorded one)")
    if man and abs(float(man.get("rate_hz", cfg.rate_hz)) - cfg.rate_hz) > 1e-9:
        config_warnings.append(f"the trial ran at {man.get('rate_hz')} Hz, the config says {cfg.rate_hz} Hz")
    params = build_params(cfg)

    if args.realtime:
        return _run_realtime(args, cfg, src, warn)

    show = not args.no_progress and not args.json
    try:
        prog = Progress(float(src.log_path.stat().st_size), f"read {src.log_path.name}",
                        enabled=None if show else False) if src.log_path.suffix.lower() == ".blf" else None
        log = read_log(src.log_path, prog)
        if prog is not None:
            prog.close()
    except LogError as e:
        print(f"hgs replay: error: {e}", file=sys.stderr)
        return 1
    shutdown_after = man.get("shutdown_after_cycle") if man else None
    t0 = time.perf_counter()
    prog = Progress(1.0, "replay", enabled=None if show else False)
    try:
        res = replay(params, log, shutdown_after_cycle=shutdown_after, progress=prog)
    except ConfigMismatch as e:
        prog.close()
        print(f"hgs replay: error: {e}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - t0
    rep = res.report
    rep["config"]["source"] = cfg.source
    rep["config"]["warnings"] = config_warnings
    rep["config"]["overrides"] = list(args.overrides)
    rep["config"]["preset"] = cfg.preset
    rep["warnings"] = config_warnings + rep["warnings"]
    rep["replay_s"] = elapsed
    rep["realtime_factor"] = (len(res.records) * params.period / elapsed) if elapsed > 0 else None
    out = None
    if not args.no_out:
        out = Path(args.out) if args.out else _default_out(src)
        out.mkdir(parents=True, exist_ok=True)
        write_records_csv(out / "cycles.csv", res)
        from ..record import write_json_atomic

        write_json_atomic(out / "replay.json", rep)
        rep["out"] = str(out)
    if args.json:
        from ..record import _jsonable

        print(json.dumps(_jsonable(rep)))
    else:
        _print_report(rep, args.compare)
    for w in rep["warnings"]:
        warn(w)
    return 0


def _default_out(src: ReplaySource) -> Path:
    import datetime as _dt

    name = src.trial.name if src.trial is not None else src.log_path.stem
    return Path("replays") / f"{name}-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}"


def _print_report(rep: dict, compare: bool) -> None:
    lg, cy, cmp_ = rep["log"], rep["cycles"], rep["compare"]
    print(f"log                      {lg['path']} ({lg['format']}, {lg['frames']} frames"
          f"{'' if lg['complete'] else ', DAMAGED'})")
    print(f"cycles                   {cy['count']} (index from the {cy['index_source']})")
    print(f"missed / late / tx-fail  {cy['missed_cycles']} / {cy['late_cycles']} / {cy['tx_failed_cycles']}")
    if rep.get("realtime_factor"):
        print(f"replay                   {rep['replay_s']:.2f} s, {rep['realtime_factor']:.0f}x real time")
    if rep["faults"]:
        for k, v in rep["faults"].items():
            print(f"fault                    {k}: {v['cycles']} cycles, first at cycle {v['first_cycle']}")
    if compare:
        print(f"commands compared        {cmp_['compared_commands']}")
        print(f"commands differing       {cmp_['differing_commands']}")
        md = cmp_["max_abs_torque_diff_nm"]
        print(f"max |torque difference|  {md if md is None else f'{md:.4f} N·m'}")
        fd = cmp_["first_divergence"]
        if fd:
            print(f"first divergence         cycle {fd['cycle']} (t={fd['t_s']:.3f} s): recorded "
                  f"{fd['recorded_torque_nm']:+.3f} N·m / {fd['recorded_state']}, replayed "
                  f"{fd['replayed_torque_nm']:+.3f} N·m / {fd['replayed_state']}")
        else:
            print("first divergence         none: identical commands" if cmp_["compared_commands"] else
                  "first divergence         (no recorded commands to compare)")
    if rep.get("out"):
        print(f"records                  {rep['out']}/cycles.csv")


def _run_realtime(args, cfg, src: ReplaySource, warn) -> int:
    import dataclasses
    import sys

    from ..live import open_bus
    from ..progress import Progress

    try:
        log = read_log(src.log_path)
    except LogError as e:
        print(f"hgs replay: error: {e}", file=sys.stderr)
        return 1
    if log.damage:
        warn(f"damaged log: {log.damage}; playing the {len(log.frames)} frames read")
    bus_cfg = cfg.bus
    if args.interface or args.channel:
        bus_cfg = dataclasses.replace(bus_cfg, interface=args.interface or bus_cfg.interface,
                                      channel=args.channel or bus_cfg.channel, options={})
    bus = open_bus(bus_cfg)
    n = len(log.frames) if args.all_frames else sum(log.rx)
    prog = Progress(float(n), f"play x{args.speed:g}",
                    enabled=False if args.no_progress or args.json else None)
    try:
        stats = play(log, bus, speed=args.speed, all_frames=args.all_frames, progress=prog)
    finally:
        bus.shutdown()
    if args.json:
        print(json.dumps(stats))
    else:
        for k, v in stats.items():
            print(f"{k:<24} {v:.6f}" if isinstance(v, float) else f"{k:<24} {v}")
    return 0
