"""``hgs replay``: feed a recorded CAN log through the control step, or play it onto a bus.

Only the command line: the arguments go to :mod:`hgs_runtime.replay` (source, config,
reading, replay, report, outputs, playback) and its results are printed. Exit status: 0
replayed (also a damaged but readable log: read the warnings), 1 log unreadable, 2 config
error or a config that does not fit the log at all; with ``--check`` (the safety audit,
:mod:`hgs_runtime.replay.audit`) 3 when a recorded command frame breaks a checker rule; with
``--realtime`` 130 when SIGINT or SIGTERM stopped the playback (:mod:`.exits`).

With ``--telemetry [PORT]`` the replay steps at ``--speed`` times real time (default 1) and sends
each cycle's telemetry to ``hgs monitor`` as it steps (:class:`hgs_runtime.live.telemetry.Paced`),
so the monitor shows the replay, a what-if included, as if it were live.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import sys
from pathlib import Path

from ..recording.crashtrace import CrashTrace, notice_death
from ..progress import Progress
from ..replay import (Audit, ConfigMismatch, LogError, ReplaySource, add_config_report, audit, frames_to_play,
                      load_replay_config, play, read_log, replay, report_json, resolve_source, write_outputs)
from ..configuration.startup import start_up
from ..live.telemetry import Paced, TelemetrySender
from .exits import EXIT_FAILED as EXIT_UNREADABLE, EXIT_FAULT as EXIT_VIOLATION, EXIT_INTERRUPTED, \
    EXIT_USAGE as EXIT_MISMATCH
from .signals import StopSignal


def run_cli(args) -> int:
    if args.telemetry is not None and (args.realtime or args.check):
        print(f"hgs replay: error: --telemetry goes with a replay through the step, not with "
              f"{'--realtime (run hgs run --telemetry on that bus)' if args.realtime else '--check'}",
              file=sys.stderr)
        return EXIT_MISMATCH
    try:
        src = resolve_source(args.log)
    except LogError as e:
        return _error(e, EXIT_UNREADABLE)
    if src.trial is not None and (died := notice_death(src.trial)):
        _warn(died)
    cfg, config_warnings = load_replay_config(src, args.config, args.preset, args.overrides)
    params = start_up(cfg, simulated=False).params
    if args.realtime:
        return _run_realtime(args, cfg, src)
    out = None if args.no_out or args.check else (Path(args.out) if args.out else _default_out(src))
    with CrashTrace(out):  # a replay that dies leaves its trace beside its outputs
        return _replay(args, src, cfg, params, config_warnings, out)


def _replay(args, src: ReplaySource, cfg, params, config_warnings, out: Path | None) -> int:
    show = not args.no_progress and not args.json
    try:
        log = _read(src, show)
    except LogError as e:
        return _error(e, EXIT_UNREADABLE)
    if args.check:
        return _run_check(args, params, log)
    sender = TelemetrySender(params, args.telemetry) if args.telemetry is not None else None
    try:
        res = replay(params, log, shutdown_after_cycle=src.shutdown_after_cycle,
                     progress=Progress(1.0, "replay", enabled=None if show else False),
                     on_cycle=Paced(sender, args.speed) if sender is not None else None)
    except ConfigMismatch as e:
        return _error(e, EXIT_MISMATCH)
    finally:
        if sender is not None:
            sender.close()
    rep = add_config_report(res.report, cfg, config_warnings, args.overrides)
    if sender is not None:
        rep.update(sender.summary())
    if out is not None:
        write_outputs(out, res)
    if args.json:
        print(report_json(rep))
    else:
        _print_report(rep, args.compare)
    for w in rep["warnings"]:
        _warn(w)
    return 0


def _run_check(args, params, log) -> int:
    result: Audit = audit(params, log)
    if args.json:
        print(json.dumps({"log": log.summary(), "check": result.as_dict()}))
    else:
        _print_check(result)
    if log.damage:
        _warn(f"damaged log: {log.damage}; checked the {len(log.frames)} frames read")
    if result.foreign_commands:
        _warn(f"{result.foreign_commands} received frames with the command id (another controller's): judged "
              "against the envelope's bound only (FOREIGN_OVER_BOUND), not its rates")
    return EXIT_VIOLATION if result.findings else 0


def _print_check(result: Audit) -> None:
    env = result.envelope
    print(f"envelope                 {env['max_torque_nm']:g} N·m, {env['max_rate_up_nm_per_s']:g} N·m/s up, "
          f"{env['max_rate_down_nm_per_s']:g} N·m/s down")
    print(f"command frames checked   {result.frames_checked} (cycles from the {result.index_source})")
    print(f"violations               {len(result.findings)}"
          + "".join(f", {rule} {n}" for rule, n in result.by_rule().items()))
    for f in result.findings:
        torque = "unreadable" if f.torque_nm is None else f"{f.torque_nm:+.3f} N·m"
        state = f", state {f.state}" if f.state else ""
        detail = f" ({f.detail})" if f.detail else ""
        print(f"  cycle {f.cycle} t={f.t_s:.3f} s: {f.rule}{detail}: {torque}, enable {f.enable}, "
              f"previous {f.previous_nm:+.3f} N·m{state}")


def _warn(msg: str) -> None:
    print(f"hgs replay: warning: {msg}", file=sys.stderr)


def _error(e: Exception, status: int) -> int:
    print(f"hgs replay: error: {e}", file=sys.stderr)
    return status


def _read(src: ReplaySource, show: bool):
    """The log, with a progress bar over its bytes (BLF)."""
    if src.log_path.suffix.lower() != ".blf":
        return read_log(src.log_path)
    prog = Progress(float(src.log_path.stat().st_size), f"read {src.log_path.name}",
                    enabled=None if show else False)
    try:
        return read_log(src.log_path, prog)
    finally:
        prog.close()


def _default_out(src: ReplaySource) -> Path:
    name = src.trial.name if src.trial is not None else src.log_path.stem
    return Path("replays") / f"{name}-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}"


def _print_report(rep: dict, compare: bool) -> None:
    lg, cy = rep["log"], rep["cycles"]
    print(f"log                      {lg['path']} ({lg['format']}, {lg['frames']} frames"
          f"{'' if lg['complete'] else ', DAMAGED'})")
    print(f"cycles                   {cy['count']} (index from the {cy['index_source']})")
    print(f"missed / late / tx-fail  {cy['missed_cycles']} / {cy['late_cycles']} / {cy['tx_failed_cycles']}")
    if rep.get("realtime_factor"):
        print(f"replay                   {rep['replay_s']:.2f} s, {rep['realtime_factor']:.0f}x real time")
    if "telemetry_sent" in rep:
        print(f"telemetry                {rep['telemetry_sent']} records sent, {rep['telemetry_dropped']} dropped")
    for name, m in rep.get("integrity", {}).items():
        reasons = ", ".join(f"{r} {n}" for r, n in m["rejected_by_reason"].items())
        print(f"{'input ' + name:<24} {m['frames']} frames, {m['accepted']} accepted"
              + (f", {m['rejected']} rejected ({reasons})" if m["rejected"] else ""))
    for k, v in rep["faults"].items():
        print(f"fault                    {k}: {v['cycles']} cycles, first at cycle {v['first_cycle']}")
    if compare:
        _print_comparison(rep["compare"])
    if rep.get("out"):
        print(f"records                  {rep['out']}/cycles.csv")


def _print_comparison(cmp_: dict) -> None:
    print(f"commands compared        {cmp_['compared_commands']}")
    print(f"commands differing       {cmp_['differing_commands']}")
    md = cmp_["max_abs_torque_diff_nm"]
    print(f"max |torque difference|  {md if md is None else f'{md:.4f} N·m'}")
    fd = cmp_["first_divergence"]
    if fd:
        print(f"first divergence         cycle {fd['cycle']} (t={fd['t_s']:.3f} s): recorded "
              f"{fd['recorded_torque_nm']:+.3f} N·m / {fd['recorded_state']}, replayed "
              f"{fd['replayed_torque_nm']:+.3f} N·m / {fd['replayed_state']}")
    elif cmp_["compared_commands"]:
        print("first divergence         none: identical commands")
    else:
        print("first divergence         (no recorded commands to compare)")
    messages = cmp_.get("messages", {})
    if len(messages) > 1:  # a unit with several command messages: each on its own line
        width = max(24, *(len(name) + 9 for name in messages))
        for name, m in messages.items():
            line = f"{'message ' + name:<{width}} {m['id']}: {m['compared']} compared, {m['differing']} differing"
            first = m["first_divergence"]
            if first:
                line += (f", first at cycle {first['cycle']} (t={first['t_s']:.3f} s): recorded "
                         f"{first['recorded_payload']}, replayed {first['replayed_payload']} "
                         f"(bytes {', '.join(map(str, first['differing_bytes']))})")
            print(line)


def _record_senders(cfg) -> dict:
    """The network feed's records played as datagrams to the config's ports (its
    ``udp.emulator_address``: where a simulator would send them), by reserved identifier; the
    control records signed with the config's key, as the experiment host signs them."""
    from ..protocol.datagrams import UDP_CONTROL_ID, UDP_VEHICLE_ID
    from ..netfeed.receiver import UdpSender, control_sender

    u, out = cfg.udp, {}
    if u.control_port is not None:
        out[UDP_CONTROL_ID] = control_sender(cfg)
    if cfg.vehicle_feed == "udp":
        out[UDP_VEHICLE_ID] = UdpSender(u.emulator_address, u.vehicle_port)
    return out


def _run_realtime(args, cfg, src: ReplaySource) -> int:
    from ..canbus.adapters import open_bus

    try:
        log = read_log(src.log_path)
    except LogError as e:
        return _error(e, EXIT_UNREADABLE)
    if log.damage:
        _warn(f"damaged log: {log.damage}; playing the {len(log.frames)} frames read")
    bus_cfg = cfg.bus
    if args.interface or args.channel:
        bus_cfg = dataclasses.replace(bus_cfg, interface=args.interface or bus_cfg.interface,
                                      channel=args.channel or bus_cfg.channel, options={})
    senders = _record_senders(cfg)  # first: a bad key file is a config error before the bus opens
    bus = open_bus(bus_cfg)
    prog = Progress(float(len(frames_to_play(log, args.all_frames))), f"play x{args.speed:g}",
                    enabled=False if args.no_progress or args.json else None)
    stop = StopSignal()
    try:
        with stop.on_signals():
            stats = play(log, bus, speed=args.speed, all_frames=args.all_frames, progress=prog, stop=stop.event,
                         datagrams=(lambda fid, data: senders[fid].send(bytes(data)) if fid in senders else False)
                         if senders else None)
    finally:
        bus.shutdown()
        for s in senders.values():
            s.close()
    if args.json:
        print(json.dumps(stats))
    else:
        for k, v in stats.items():
            print(f"{k:<24} {v:.6f}" if isinstance(v, float) else f"{k:<24} {v}")
    if stop.signal is not None:
        print(f"hgs replay: {playback_interrupted_line(stop.signal, stats, args.all_frames)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def playback_interrupted_line(signal_name: str, stats: dict, all_frames: bool) -> str:
    """The last line of a playback a signal stopped; with the runtime's own frames played, that no
    zero frame followed them (a playback is no controller: it sends the log's frames as they are)."""
    line = f"interrupted by {signal_name}: the playback stopped after {stats.get('frames_sent', 0)} frames"
    if all_frames:
        line += ("; the log's command frames were played as recorded and no zero frame was sent: a unit on this "
                 "bus keeps the last played torque until its own command timeout")
    return line
