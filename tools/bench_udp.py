#!/usr/bin/env python3
"""Benchmark of the network feed beside the CAN feed (printed figures, not tests).

1. Drain cost per cycle, in one process, alternating CAN and UDP round by round:
   * the shell's drain: the frames of one cycle pending (CAN: the steering-unit frame and
     the two vehicle-state frames on python-can's virtual bus; UDP: the steering-unit frame
     on the bus and one vehicle-state datagram on a loopback socket), then the loop's own
     drain (``LiveLoop._drain``: ``recv(timeout=0)`` until empty, then the UDP sockets);
   * the step's drain phase (``feeds.drain``) on those frames, and the whole step.
2. The live loop with each feed against the in-process emulator for ``--duration`` seconds
   each, alternating (``--rounds``): lateness median / p99 / max, missed cycles.

Every figure is printed with the UDP / CAN ratio.

    python tools/bench_udp.py                 # 2 rounds of 20 s per feed (about 2 minutes)
    python tools/bench_udp.py --duration 60 --rounds 3
    python tools/bench_udp.py --drain-only
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
import uuid
from pathlib import Path

import can

from hgs_runtime.configuration.startup import start_up
from hgs_runtime import _accel
from hgs_runtime.configuration.settings import load_config
from hgs_runtime.core.feeds import drain, initial_feeds
from hgs_runtime.live.loop import LiveLoop
from hgs_runtime.logs import configure
from hgs_runtime.configuration.params import build_params
from hgs_runtime.live.session import run_live
from hgs_runtime.sim.node import build_node
from hgs_runtime.core.step import CycleInputs, initial_state, step
from hgs_runtime.netfeed.receiver import UdpSender, open_udp_source

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' loopback helper
from udpkit import free_udp_port  # noqa: E402
from benchrecord import add_record_option, run_recorded  # noqa: E402  (tools/, the script's folder)


def pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))] if s else float("nan")


def config(feed: str, port: int, *extra: str):
    return load_config(overrides=[f"bus.channel=bench-{uuid.uuid4()}", f"vehicle_feed={feed}",
                                  f"udp.vehicle_port={port}", *extra])


class DrainRig:
    """One feed's shell drain and step drain, a cycle at a time."""

    def __init__(self, feed: str) -> None:
        self.feed = feed
        self.cfg = config(feed, free_udp_port())
        self.params = build_params(self.cfg)
        self.node = build_node(start_up(self.cfg, simulated=True, params=self.params))
        self.bus = can.Bus(interface="virtual", channel=self.cfg.bus.channel, receive_own_messages=False)
        self.peer = can.Bus(interface="virtual", channel=self.cfg.bus.channel, receive_own_messages=False)
        self.udp = open_udp_source(self.cfg)
        self.sender = UdpSender("127.0.0.1", self.cfg.udp.vehicle_port) if self.udp is not None else None
        self.loop = LiveLoop(self.params, self.bus, self.cfg.live, self.cfg.watchdog.late_threshold_s, udp=self.udp)
        self.state = initial_state(self.params)
        self.feeds = initial_feeds(self.params.tables.feeds)
        self.k = 0
        self.shell: list[float] = []
        self.phase: list[float] = []
        self.step: list[float] = []

    def cycle(self) -> None:
        t = self.k * self.params.period
        for f in self.node.frames(t):
            if f.dlc > 8:
                self.sender.send(f.data)
            else:
                self.peer.send(can.Message(arbitration_id=f.arbitration_id, data=f.data, dlc=f.dlc,
                                           is_extended_id=f.is_extended_id))
        self.node.advance(self.params.period)
        deadline = time.perf_counter() + 0.0005  # the datagram crosses the loopback
        while time.perf_counter() < deadline:
            pass
        pc = time.perf_counter
        a = pc()
        frames, _ = self.loop._drain()
        b = pc()
        p = self.params
        self.feeds, _drained = drain(p.config.feeds, p.tables.feeds, self.feeds, frames, t, [])
        c = pc()
        self.state, out, _rec = step(p, self.state, CycleInputs(self.k, frames), t)
        d = pc()
        self.node.receive(p.protocol.command.frame_id, out.command, len(out.command), t)
        expected = 3 if self.feed == "can" else 2
        if len(frames) == expected:  # a datagram not yet through the loopback: left out
            self.shell.append(b - a)
            self.phase.append(c - b)
            self.step.append(d - c)
        self.k += 1

    def close(self) -> None:
        self.bus.shutdown()
        self.peer.shutdown()
        if self.udp is not None:
            self.udp.close()
            self.sender.close()


def bench_drain(cycles: int, rounds: int) -> dict:
    rigs = {"can": DrainRig("can"), "udp": DrainRig("udp")}
    gc.collect()
    gc.freeze()
    try:
        for _ in range(rounds):
            for rig in rigs.values():
                for _ in range(cycles):
                    rig.cycle()
    finally:
        gc.unfreeze()
        for rig in rigs.values():
            rig.close()
    out = {}
    for name, rig in rigs.items():
        out[name] = {f"{what}_{q}_us": pct(getattr(rig, what), v) * 1e6
                     for what in ("shell", "phase", "step") for q, v in (("median", 0.5), ("p99", 0.99))}
        out[name]["cycles"] = len(rig.shell)
    return out


def bench_live(duration: float, rounds: int) -> dict:
    runs: dict[str, list[dict]] = {"can": [], "udp": []}
    for _ in range(rounds):
        for feed in runs:
            cfg = config(feed, free_udp_port())
            s = run_live(start_up(cfg), duration)
            runs[feed].append(s)
    out = {}
    for feed, ss in runs.items():
        out[feed] = {"lateness_median_us": pct([s["lateness_median_s"] for s in ss], 0.5) * 1e6,
                     "lateness_p99_us": pct([s["lateness_p99_s"] for s in ss], 0.5) * 1e6,
                     "lateness_max_us": max(s["lateness_max_s"] for s in ss) * 1e6,
                     "missed_cycles": sum(s["missed_cycles"] for s in ss),
                     "compute_p99_us": pct([s["compute_p99_s"] for s in ss], 0.5) * 1e6,
                     "active_cycles": sum(s["cycles_by_state"].get("ACTIVE", 0) for s in ss)}
    return out


def table(title: str, res: dict) -> None:
    print(f"\n{title}")
    keys = list(res["can"])
    print(f"  {'':<22} {'CAN':>12} {'UDP':>12} {'UDP / CAN':>10}")
    for k in keys:
        c, u = res["can"][k], res["udp"][k]
        ratio = f"{u / c:10.2f}" if c else f"{'-':>10}"
        fmt = (lambda v: f"{v:12.2f}") if isinstance(c, float) else (lambda v: f"{v:12d}")
        print(f"  {k:<22} {fmt(c)} {fmt(u)} {ratio}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of live loop per feed and round")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--cycles", type=int, default=3000, help="drain cycles per feed and round")
    ap.add_argument("--drain-only", action="store_true")
    add_record_option(ap)
    args = ap.parse_args()
    configure("console", "warning")
    print(f"build: {_accel.describe()}")
    table(f"drain per cycle (µs; {args.rounds} rounds of {args.cycles} cycles, alternating)",
          bench_drain(args.cycles, args.rounds))
    if not args.drain_only:
        table(f"live loop against the emulator ({args.rounds} rounds of {args.duration:g} s per feed; "
              "medians over rounds, max of maxima)", bench_live(args.duration, args.rounds))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_recorded(main))
