#!/usr/bin/env python3
"""Benchmarks of the control step and the live 120 Hz loop (printed figures, not tests).

1. Step cost in a hot loop (as replay runs it): median and p99 per call, on the
   frames of a 60 s lock-step simulation.
2. Live loop on python-can's virtual bus against the in-process emulator, for
   ``--duration`` seconds per variant, idle and with every core busy (one CPU-bound
   burner process per core, at normal priority): a naive ``time.sleep(period)`` loop
   (the baseline), absolute-deadline sleeping, sleep-then-spin at normal priority, and
   sleep-then-spin with SCHED_FIFO (the default where permitted). Lateness (median,
   p99, max), missed cycles, the first fault and the share of cycles with guidance
   ACTIVE, achieved rate, whole-cycle time (drain, decode, step, encode, send) and CPU
   use, side by side with ratios to the naive loop.

    python tools/bench_live.py              # 60 s per variant (about 10 minutes)
    python tools/bench_live.py --duration 10
    python tools/bench_live.py --step-only  # the step benchmark only
    python tools/bench_live.py --variants   # the step, compiled and pure side by side
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
import uuid

from hgs_runtime.configuration.startup import start_up
from hgs_runtime import _accel
from hgs_runtime.configuration.settings import load_config
from hgs_runtime.canbus.adapters import open_bus
from hgs_runtime.live.loop import LiveLoop, apply_realtime, undo_realtime
from hgs_runtime.logs import configure
from hgs_runtime.configuration.params import build_params
from hgs_runtime.live.session import RunMetrics
from hgs_runtime.sim.emulator import start_embedded_emulator
from hgs_runtime.sim.lockstep import simulate
from hgs_runtime.sim.node import build_node
from hgs_runtime.core.step import CycleInputs, initial_state, step
from benchrecord import add_record_option, run_recorded  # noqa: E402  (tools/, the script's folder)


def pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))] if s else float("nan")


def bench_step(seconds: float = 60.0) -> dict:
    cfg = load_config(None, None, ["sim.pulse=true"])
    params = build_params(cfg)
    node = build_node(start_up(cfg, simulated=True, params=params), condition="low-visibility")
    res = simulate(params, node, duration_s=seconds, keep_frames=True)
    T = params.period
    per_cycle: dict[int, list] = {}
    for f in res.frames:
        if f.is_rx:
            per_cycle.setdefault(round(f.timestamp / T), []).append(f)
    n = len(res.records)
    inputs = [CycleInputs(k, per_cycle.get(k, [])) for k in range(n)]
    del res
    gc.collect()
    gc.freeze()
    times = []
    pc = time.perf_counter
    for _ in range(3):
        st = initial_state(params)
        for k in range(n):
            a = pc()
            st, _out, _rec = step(params, st, inputs[k], k * T)
            times.append(pc() - a)
    gc.unfreeze()
    return {"calls": len(times), "median_us": pct(times, 0.5) * 1e6, "p99_us": pct(times, 0.99) * 1e6,
            "max_us": max(times) * 1e6}


def step_variants(seconds: float, rounds: int = 2) -> int:
    """The step benchmark under the compiled and the pure build, alternately; best of ``rounds`` each."""
    best: dict[str, dict] = {}
    for _ in range(rounds):
        for pure in (False, True):
            env = dict(os.environ)
            env.pop("HGS_PURE_PYTHON", None)
            if pure:
                env["HGS_PURE_PYTHON"] = "1"
            r = subprocess.run([sys.executable, __file__, "--json", "--step-seconds", str(seconds)], env=env,
                               capture_output=True, text=True, check=True)
            res = json.loads(r.stdout.strip().splitlines()[-1])
            key = "pure" if pure else "default"
            if key not in best or res["median_us"] < best[key]["median_us"]:
                best[key] = res
    print("\n== control step in a hot loop, both builds (best of %d, alternately) ==" % rounds)
    print(f"{'build':<10} {'median µs':>10} {'p99 µs':>10} {'max µs':>10}")
    for key in ("default", "pure"):
        b = best[key]
        print(f"{b['variant']:<10} {b['median_us']:10.1f} {b['p99_us']:10.1f} {b['max_us']:10.0f}")
    if best["default"]["variant"] == "compiled":
        print(f"pure / compiled: median {best['pure']['median_us'] / best['default']['median_us']:.2f}x, "
              f"p99 {best['pure']['p99_us'] / best['default']['p99_us']:.2f}x")
    else:
        print("(no usable compiled build: both ran pure Python)")
    print("targets: median ≤ 30 µs, p99 ≤ 100 µs")
    return 0


def naive_loop(duration: float, period: float) -> dict:
    """time.sleep(period) after the work: drifts, lateness measured against k·T."""
    t0 = time.perf_counter()
    late = []
    k = 0
    while True:
        now = time.perf_counter()
        if now - t0 >= duration:
            break
        late.append(now - (t0 + k * period))
        k += 1
        time.sleep(period)
    el = time.perf_counter() - t0
    return {"cycles": k, "rate_hz": k / el, "lateness": late}


def bare_spin_loop(duration: float, period: float) -> dict:
    """The platform's floor: sleep to 1 ms before each deadline, then busy-spin, with
    SCHED_FIFO where permitted, doing no work at all and with no other thread in the
    process. Whatever lateness this shows comes from the machine (its scheduler, its
    hypervisor), not from the runtime."""
    fifo = False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        fifo = True
    except (OSError, AttributeError):
        pass
    pc = time.perf_counter
    n = int(round(duration / period))
    late = []
    missed = 0
    t0 = (math.floor(pc() / period) + 1) * period
    w0 = pc()
    try:
        k = 0
        while k < n:
            deadline = t0 + k * period
            now = pc()
            if deadline - now > 0.001:
                time.sleep(deadline - now - 0.001)
            while pc() < deadline:
                pass
            lateness = pc() - deadline
            if lateness >= period:
                skip = int(lateness // period)
                missed += skip
                k += skip
                lateness -= skip * period
            late.append(lateness)
            k += 1
    finally:
        if fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return {"rate_hz": (len(late) + missed) / (pc() - w0), "lateness": late, "missed": missed, "fifo": fifo}


def live_variant(duration: float, spin_s: float, fifo: bool) -> dict:
    ch = f"bench-{uuid.uuid4().hex[:8]}"
    overrides = [f"bus.channel={ch}", f"live.spin_s={spin_s}",
                 f"live.sched_fifo_priority={40 if fifo else 'null'}"]  # 40: the default
    cfg = load_config(None, None, overrides)
    params = build_params(cfg)
    emu = start_embedded_emulator(start_up(cfg, simulated=True, params=params))
    bus = open_bus(cfg.bus, params.protocol)
    loop = LiveLoop(params, bus, cfg.live, cfg.watchdog.late_threshold_s)
    metrics = RunMetrics()
    loop.on_cycle = metrics.update
    rt = apply_realtime(cfg.live)
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    w0 = time.perf_counter()
    try:
        summary = loop.run(duration)
    finally:
        undo_realtime(rt)
        emu.stop()
        bus.shutdown()
    wall = time.perf_counter() - w0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    st = loop.stats
    return {
        "cycles": st.cycles,
        "rate_hz": (st.cycles + st.missed) / wall,
        "lateness": list(st.lateness),
        "compute": list(st.compute),
        "missed": st.missed,
        "cpu_percent": 100.0 * cpu / wall,
        "sched_fifo": "sched_fifo" in rt,
        "summary": summary,
        "first_fault": metrics.first_fault,
        "active_share": metrics.states.get("ACTIVE", 0) / max(1, st.cycles),
    }


def burners(n: int) -> list:
    """``n`` CPU-bound processes at normal priority."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per live variant")
    ap.add_argument("--step-seconds", type=float, default=60.0, help="simulated seconds for the step benchmark")
    ap.add_argument("--step-only", action="store_true", help="only the step benchmark (no live loop)")
    ap.add_argument("--variants", action="store_true",
                    help="step benchmark of the compiled and the pure-Python build side by side (alternately, "
                         "in subprocesses), with the ratio; implies --step-only")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # one JSON line (for --variants)
    add_record_option(ap)
    args = ap.parse_args()
    configure("console", "warning")
    if args.json:
        print(json.dumps({"variant": _accel.variant(), **bench_step(args.step_seconds)}))
        return 0
    print(f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, pid {os.getpid()}")
    if args.variants:
        return step_variants(args.step_seconds)
    print(f"hot modules: {_accel.describe()}")
    print("\n== control step in a hot loop (as replay runs it) ==")
    s = bench_step(args.step_seconds)
    print(f"calls {s['calls']}: median {s['median_us']:.1f} µs, p99 {s['p99_us']:.1f} µs, max {s['max_us']:.0f} µs"
          f"   (targets: median ≤ 30 µs, p99 ≤ 100 µs)")
    if args.step_only:
        return 0

    period = 1.0 / 120.0
    rows = []
    cores = os.cpu_count() or 1
    for load in ("idle", f"{cores} cores busy"):
        busy = burners(cores) if load != "idle" else []
        try:
            time.sleep(0.5)
            nv = naive_loop(args.duration, period)
            rows.append((load, "naive time.sleep(T)", nv["rate_hz"], nv["lateness"], None, 0, None, None))
            fl = bare_spin_loop(args.duration, period)
            rows.append((load, "floor: bare spin" + (" + FIFO" if fl["fifo"] else ""), fl["rate_hz"],
                         fl["lateness"], None, fl["missed"], None, None))
            for name, spin, fifo in (("absolute sleep", 0.0, False), ("sleep + spin", 0.001, False),
                                     ("sleep + spin + SCHED_FIFO", 0.001, True)):
                r = live_variant(args.duration, spin, fifo)
                label = name if (not fifo or r["sched_fifo"]) else name + " (refused)"
                rows.append((load, label, r["rate_hz"], r["lateness"], r["compute"], r["missed"],
                             r["cpu_percent"], r))
        finally:
            for b in busy:
                b.kill()
                b.wait()

    print(f"\n== live loop, {args.duration:.0f} s per variant, virtual bus + in-process emulator ==")
    hdr = (f"{'load':<14} {'variant':<28} {'rate Hz':>8} {'late med':>9} {'late p99':>9} {'late max':>9} "
           f"{'missed':>6} {'first fault':<22} {'ACTIVE':>6} {'cycle p99':>9} {'CPU %':>6} {'p99 vs naive':>12} "
           f"{'p99 / floor':>11}")
    print(hdr)
    print("-" * len(hdr))
    naive_p99 = {}
    floor_p99: dict = {}
    for load, name, rate, late, comp, missed, cpu, run in rows:
        med, p99, mx = pct(late, 0.5), pct(late, 0.99), max(late)
        if name.startswith("naive"):
            naive_p99[load] = p99
            # the naive loop's lateness grows without bound (drift): report its last value as max
        if name.startswith("floor"):
            floor_p99[load] = p99
        ratio = naive_p99[load] / p99 if p99 > 0 else float("inf")
        vs_floor = f"{p99 / floor_p99[load]:10.2f}×" if floor_p99.get(load) else f"{'-':>11}"
        cyc = f"{pct(comp, 0.99) * 1e3:8.3f}ms" if comp else f"{'-':>9}"
        cpu_s = f"{cpu:6.1f}" if cpu is not None else f"{'-':>6}"
        fault, active = "-", f"{'-':>6}"
        if run is not None:
            ff = run["first_fault"]
            fault = "none" if ff is None else f"{ff['fault']} @{ff['t_s']:.1f}s"
            active = f"{run['active_share'] * 100:5.1f}%"
        print(f"{load:<14} {name:<28} {rate:8.2f} {med * 1e3:8.3f}ms {p99 * 1e3:8.3f}ms {mx * 1e3:8.3f}ms "
              f"{missed:>6} {fault:<22} {active} {cyc} {cpu_s} {ratio:11.0f}× {vs_floor}")
    print("\nfloor: the same sleep-then-spin timing with no work and no other thread (SCHED_FIFO where"
          " permitted): the machine's own jitter, which no loop on it can beat.")
    print("lateness: wake time minus the cycle's absolute deadline t0 + k·T (the naive loop drifts, so its"
          " lateness grows through the run); cycle: drain + decode + step + encode + send.")
    print("targets: whole cycle p99 ≤ 1 ms; lateness idle p99 ≤ 20 µs and max ≤ 0.5 ms with SCHED_FIFO,"
          " p99 ≤ 0.3 ms without; no missed cycle.")
    return 0


if __name__ == "__main__":
    sys.exit(run_recorded(main))
