#!/usr/bin/env python3
"""Lock-step simulation speed, as a multiple of real time, with the per-cycle cost split.

    tools/bench_sim.py            # chapter4 (whole course) and study3 (24 km, 40 km/h, ~36 min)
    tools/bench_sim.py --quick    # chapter4 30 s and study3 300 s of driving
    tools/bench_sim.py --json     # one JSON object per course on stdout as well

Each course is simulated with :func:`hgs_runtime.sim.lockstep.simulate`, exactly as
``hgs sim`` runs it (same config, preset, condition; records and true offsets kept), and
nothing else in the way: that run gives the speed. A second run on a fresh node, of at most
``--split-s`` simulated seconds, makes the same calls from a loop of this tool's own with a
clock read around each, for the per-cycle split:

* ``step``            the runtime's control step (decode, lane errors, guidance, limiter,
                      supervisor, encode) -- the part that also runs live;
* ``node.frames``     the plant node encoding the steering-unit and vehicle frames;
* ``node.receive``    the node decoding and checking the command frame;
* ``node.advance``    the driver's lane errors, ``Driver.step`` and ``Plant.step``;
* ``loop``            the rest of the first run's time per cycle: the loop itself, the
                      ``Frame`` / record objects and the true-offset projection.

(The compiled build's node, driver and plant are native classes: their methods cannot be
wrapped, hence a loop of the tool's own rather than timers around ``simulate``'s calls.)
The wall-clock speed is the headline; the process CPU time and the load average are printed
beside it, because on a shared machine other processes stretch the wall clock.

The speed target is 500x real time (one 120 Hz cycle in at most 16.7 us). ``--check`` exits
with status 1 when a course is below it.

The simulated speed is the course's nominal speed (``speed_kmh`` of the course file). Should
the plant node start at another speed (an older node ignored the course's speed), the tool
sets the course speed on the plant before the run and says so (see ``--keep-node-speed``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO))

from hgs_runtime.configuration.startup import start_up
from hgs_runtime import _accel  # noqa: E402
from hgs_runtime.configuration.settings import load_config  # noqa: E402
from hgs_runtime.configuration.params import build_params  # noqa: E402
from hgs_runtime.sim import lockstep  # noqa: E402
from hgs_runtime.sim.node import build_node  # noqa: E402
from hgs_runtime.core.step import CycleInputs, initial_state, step  # noqa: E402
from benchrecord import add_record_option, run_recorded  # noqa: E402  (tools/, the script's folder)

TARGET_X = 500.0
QUICK_S = {"chapter4": 30.0, "study3": 300.0}
SPLIT_LABELS = {
    "step": "step (control step)",
    "node.frames": "node.frames (encode)",
    "node.receive": "node.receive (decode)",
    "node.advance": "node.advance (driver, plant)",
    "loop": "loop (records, truth offset)",
}
PROGRESS_MIN_SIM_S = 300.0  # show progress for runs at least this long (simulated time)


# ---------------------------------------------------------------------------------------
# Instrumentation


SPLIT_S = 120.0  # simulated seconds of the split run (at most)


def clock_cost(n: int = 200_000) -> float:
    """Seconds one timed call of the split loop adds: a clock read and the sum (best of 5)."""
    pc = time.perf_counter
    best = math.inf
    for _ in range(5):
        acc = 0.0
        t0 = pc()
        for _ in range(n):
            a = pc()
            acc += pc() - a
        best = min(best, pc() - t0)
    return best / n


def split_run(params, node, duration_s: float) -> dict[str, float]:
    """Seconds spent in each call of the lock-step loop, summed over ``duration_s``.

    The same calls as :func:`lockstep.simulate`, in the same order, each between two clock
    reads; also the number of cycles (``"cycles"``).
    """
    pc = time.perf_counter
    T = params.period
    cmd = params.protocol.command
    cmd_id, cmd_len = cmd.frame_id, cmd.length
    state = initial_state(params)
    n = int(round(duration_s / T))
    t_frames = t_step = t_recv = t_adv = 0.0
    for k in range(n):
        t = k * T
        a = pc()
        sent = node.frames(t)
        b = pc()
        inputs = CycleInputs(k, sent)
        c = pc()
        state, out, rec = step(params, state, inputs, t)
        d = pc()
        node.receive(cmd_id, out.command, cmd_len, t)
        e = pc()
        node.advance(T)
        f = pc()
        t_frames += b - a
        t_step += d - c
        t_recv += e - d
        t_adv += f - e
    return {"cycles": n, "frames": t_frames, "step": t_step, "receive": t_recv, "advance": t_adv}


# ---------------------------------------------------------------------------------------
# Progress


class LineProgress:
    """``simulate``'s progress protocol (update(fraction), close()) on stderr.

    On a terminal: one updating line. Otherwise: a line every 10 %.
    """

    def __init__(self, label: str, sim_s: float, stream=sys.stderr):
        self.label = label
        self.sim_s = sim_s
        self.stream = stream
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()
        self.next_tenth = 1
        self.last = 0.0

    def _line(self, frac: float) -> str:
        el = time.perf_counter() - self.t0
        x = frac * self.sim_s / el if el > 0 else math.nan
        left = el / frac - el if frac > 0 else math.inf
        return (f"{self.label}: {frac * 100:5.1f}%  {frac * self.sim_s:7.0f} s driven in {el:6.1f} s"
                f"  ({x:5.0f}x real time, ~{left:4.0f} s left)")

    def update(self, frac: float) -> None:
        if self.tty:
            now = time.perf_counter()
            if now - self.last >= 0.2:
                self.last = now
                self.stream.write("\r" + self._line(frac))
                self.stream.flush()
        elif frac * 10 >= self.next_tenth:
            self.next_tenth = int(frac * 10) + 1
            self.stream.write(self._line(frac) + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\r" + self._line(1.0) + "\n")
        else:
            self.stream.write(self._line(1.0) + "\n")
        self.stream.flush()


# ---------------------------------------------------------------------------------------
# One benchmark run


def bench_course(course: str, duration_s: float | None, args, clock_cost: float) -> dict:
    overrides = [f"course={course}"] + list(args.overrides)
    cfg = load_config(args.config, args.preset, overrides)
    params = build_params(cfg)
    node = build_node(start_up(cfg, simulated=True, params=params), condition=args.condition, pulse=args.pulse or None)
    notes = []
    nominal = params.course.speed
    got = node.plant.state.speed
    if nominal is not None and abs(got - nominal) > 1e-9 and not args.keep_node_speed:
        notes.append(f"plant node started at {got * 3.6:.1f} km/h, not the course's {nominal * 3.6:.1f} km/h;"
                     f" set to {nominal * 3.6:.1f} km/h for this run")
        node.plant.set_speed(nominal)
    speed = node.plant.state.speed
    if duration_s is None:
        sim_s = max(0.0, (params.course.length - 30.0) / speed)
    else:
        sim_s = duration_s
    progress = LineProgress(f"  {params.course.name}", sim_s) if sim_s >= PROGRESS_MIN_SIM_S else None

    c0 = time.process_time()
    t0 = time.perf_counter()
    res = lockstep.simulate(params, node, duration_s, progress=progress)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    summary = lockstep.summarize(params, res)

    n = len(res.records)
    sim = n * params.period
    us = 1e6 / max(n, 1)
    # the split, from a second run on a fresh node
    node2 = build_node(start_up(cfg, simulated=True, params=params), condition=args.condition, pulse=args.pulse or None)
    node2.plant.set_speed(speed)
    sp = split_run(params, node2, min(sim, args.split_s))
    per = 1e6 / max(sp["cycles"], 1)
    overhead = 4 * clock_cost * 1e6  # us per cycle: the split run's clock reads
    split = {
        "step": sp["step"] * per,
        "node.frames": sp["frames"] * per,
        "node.receive": sp["receive"] * per,
        "node.advance": sp["advance"] * per,
    }
    split["loop"] = wall * us - sum(split.values())
    return {
        "course": params.course.name,
        "course_length_m": params.course.length,
        "speed_kmh": speed * 3.6,
        "preset": cfg.preset,
        "condition": args.condition or cfg.sim.condition,
        "simulated_s": sim,
        "cycles": n,
        "wall_s": wall,
        "x_real_time": sim / wall if wall > 0 else math.inf,
        "cpu_s": cpu,
        "x_real_time_cpu": sim / cpu if cpu > 0 else math.inf,
        "load_average": os.getloadavg(),
        "target_x": TARGET_X,
        "meets_target": sim / wall >= TARGET_X if wall > 0 else True,
        "us_per_cycle": wall * us,
        "budget_us_per_cycle": params.period / TARGET_X * 1e6,
        "split_us_per_cycle": split,
        "split_simulated_s": sp["cycles"] * params.period,
        "split_clock_us_per_cycle": overhead,
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "stable": summary["stable"],
        "notes": notes,
    }


def print_result(r: dict, out=sys.stdout) -> None:
    verdict = "meets" if r["meets_target"] else "BELOW"
    print(f"\n{r['course']}: {r['course_length_m'] / 1000:.2f} km at {r['speed_kmh']:.0f} km/h,"
          f" preset {r['preset']}, driver {r['condition']}", file=out)
    for note in r["notes"]:
        print(f"  note: {note}", file=out)
    print(f"  simulated {r['simulated_s']:8.1f} s ({r['simulated_s'] / 60:.1f} min, {r['cycles']} cycles)"
          f" in {r['wall_s']:.2f} s wall", file=out)
    print(f"  speed     {r['x_real_time']:8.1f} x real time   target >= {r['target_x']:.0f} x  [{verdict}]",
          file=out)
    print(f"  (process CPU time {r['cpu_s']:.2f} s: {r['x_real_time_cpu']:.1f} x; load average"
          f" {r['load_average'][0]:.2f} on {os.cpu_count()} CPUs)", file=out)
    print(f"  per cycle {r['us_per_cycle']:8.2f} us            budget <= {r['budget_us_per_cycle']:.1f} us",
          file=out)
    tot = r["us_per_cycle"]
    for k, v in r["split_us_per_cycle"].items():
        label = SPLIT_LABELS.get(k, k)
        print(f"    {label:<30} {v:8.2f} us  {100 * v / tot:5.1f} %", file=out)
    print(f"  (split from a separate run of {r['split_simulated_s']:.0f} s; its clock reads add"
          f" ~{r['split_clock_us_per_cycle']:.2f} us/cycle there, not to the speed above)", file=out)
    print(f"  max RSS {r['max_rss_mb']:.0f} MB, run stable: {r['stable']}", file=out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help=f"shorter runs: {', '.join(f'{k} {v:g} s' for k, v in QUICK_S.items())}")
    ap.add_argument("--courses", nargs="+", default=["chapter4", "study3"],
                    help="course names or files (default: chapter4 study3)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds per course (default: the whole course; --quick: see above)")
    ap.add_argument("--config", default=None, help="config file (default: config/default.yaml)")
    ap.add_argument("--preset", default=None, help="preset (default: the config's)")
    ap.add_argument("--condition", default=None, help="driver condition (default: the config's)")
    ap.add_argument("--pulse", action="store_true", help="with the 1 N m, 2 s torque pulse")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, as for hgs")
    ap.add_argument("--keep-node-speed", action="store_true",
                    help="do not set the course's nominal speed on the plant node")
    ap.add_argument("--json", action="store_true", help="also print one JSON line per course")
    ap.add_argument("--split-s", type=float, default=SPLIT_S,
                    help=f"simulated seconds of the split run (default {SPLIT_S:g})")
    ap.add_argument("--check", action="store_true", help="exit 1 if a course is below the target")
    add_record_option(ap)
    args = ap.parse_args(argv)

    cc = clock_cost()
    print(f"lock-step simulation benchmark (Python {sys.version.split()[0]}); target >= {TARGET_X:.0f} x real time;"
          f" a timed call of the split costs {cc * 1e9:.0f} ns")
    from hgs_runtime import _accel

    print(f"hot modules: {_accel.describe()}  (HGS_PURE_PYTHON=1 runs the pure-Python build)")
    results = []
    for course in args.courses:
        dur = args.duration
        if dur is None and args.quick:
            dur = QUICK_S.get(Path(course).stem, 60.0)
        r = bench_course(course, dur, args, cc)
        results.append(r)
        print_result(r)
        if args.json:
            print(json.dumps(r))
        sys.stdout.flush()
    print("\nsummary:")
    for r in results:
        print(f"  {r['course']:<12} {r['x_real_time']:8.1f} x real time  (target {r['target_x']:.0f} x)"
              f"  {r['us_per_cycle']:7.2f} us/cycle, step {r['split_us_per_cycle']['step']:.2f} us"
              f"  {'ok' if r['meets_target'] else 'BELOW TARGET'}")
    if args.check and not all(r["meets_target"] for r in results):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(run_recorded(main))
