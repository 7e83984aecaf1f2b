#!/usr/bin/env python3
"""Lock-step simulation speed, as a multiple of real time, with the per-cycle cost split.

    tools/bench_sim.py            # chapter4 (whole course) and study3 (24 km, 40 km/h, ~36 min)
    tools/bench_sim.py --quick    # chapter4 30 s and study3 300 s of driving
    tools/bench_sim.py --json     # one JSON object per course on stdout as well

Each course is simulated once with :func:`hgs_runtime.sim.lockstep.simulate`, exactly as
``hgs sim`` runs it (same config, preset, condition; records and true offsets kept). In the
same run the calls the loop makes are timed separately with ``time.perf_counter``:

* ``step``            the runtime's control step (decode, lane errors, guidance, limiter,
                      supervisor, encode) -- the part that also runs live;
* ``node.frames``     the plant node encoding the steering-unit and vehicle frames;
* ``node.receive``    the node decoding and checking the command frame;
* ``node.advance``    split into the driver's lane errors, ``Driver.step``, ``Plant.step``
                      and the rest of ``advance``;
* ``loop``            what is left: the loop itself, the ``Frame`` / record objects and the
                      true-offset projection of the lock-step simulator.

Timing a call costs a wrapper and two clock reads; that overhead is calibrated at start-up
and printed (it is included in the measured speed, so the speed is slightly pessimistic).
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
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO))

from hgs_runtime import _accel  # noqa: E402
from hgs_runtime.config import load_config  # noqa: E402
from hgs_runtime.runtime import build_params  # noqa: E402
from hgs_runtime.sim import lockstep  # noqa: E402
from hgs_runtime.sim import node as node_mod  # noqa: E402
from hgs_runtime.sim.node import build_node  # noqa: E402
from hgs_runtime.sim.plant import Plant  # noqa: E402

TARGET_X = 500.0
QUICK_S = {"chapter4": 30.0, "study3": 300.0}
SPLIT_LABELS = {
    "step": "step (control step)",
    "node.frames": "node.frames (encode)",
    "node.receive": "node.receive (decode)",
    "node.advance": "node.advance",
    "node.advance.lane_errors": "  driver's lane errors",
    "node.advance.driver": "  Driver.step",
    "node.advance.plant": "  Plant.step",
    "node.advance.rest": "  rest of advance",
    "loop": "loop (records, truth offset)",
}
PROGRESS_MIN_SIM_S = 300.0  # show progress for runs at least this long (simulated time)


# ---------------------------------------------------------------------------------------
# Instrumentation


@dataclass
class Slot:
    seconds: float = 0.0
    calls: int = 0


@dataclass
class Timers:
    slots: dict[str, Slot] = field(default_factory=dict)

    def wrap(self, name: str, fn):
        slot = self.slots.setdefault(name, Slot())
        pc = time.perf_counter

        def timed(*args, **kwargs):
            t0 = pc()
            try:
                return fn(*args, **kwargs)
            finally:
                slot.seconds += pc() - t0
                slot.calls += 1

        return timed

    def get(self, name: str) -> float:
        s = self.slots.get(name)
        return s.seconds if s else 0.0


def calibrate_wrapper(n: int = 200_000) -> float:
    """Seconds a timing wrapper adds to one call (best of 5)."""
    def f(a, b):
        return a

    t = Timers()
    w = t.wrap("x", f)
    best_plain = best_wrapped = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            f(1, 2)
        best_plain = min(best_plain, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _ in range(n):
            w(1, 2)
        best_wrapped = min(best_wrapped, time.perf_counter() - t0)
    return max(0.0, (best_wrapped - best_plain) / n)


@contextmanager
def instrumented(node, timers: Timers):
    """Time the calls the lock-step loop and the node make, then restore everything."""
    saved_step = lockstep.step
    saved_lane = node_mod.lane_errors
    plant = node.plant
    saved_plant_cls = type(plant)

    try:
        class TimedPlant(saved_plant_cls):  # Plant has __slots__: swap the class, not the method
            __slots__ = ()
            step = timers.wrap("plant", saved_plant_cls.step)
    except TypeError:  # a compiled Plant cannot be subclassed in Python
        TimedPlant = saved_plant_cls

    lockstep.step = timers.wrap("step", saved_step)
    node_mod.lane_errors = timers.wrap("lane", saved_lane)
    node.frames = timers.wrap("frames", node.frames)
    node.receive = timers.wrap("receive", node.receive)
    node.advance = timers.wrap("advance", node.advance)
    # compiled (mypyc) Driver and Plant are native classes: their methods cannot be wrapped, so
    # with the compiled build Driver.step and Plant.step stay in "rest of advance"
    if _accel.variant() != "compiled":
        node.driver.step = timers.wrap("driver", node.driver.step)
    if _accel.variant() != "compiled":
        plant.__class__ = TimedPlant
    try:
        yield
    finally:
        lockstep.step = saved_step
        node_mod.lane_errors = saved_lane
        if type(plant) is TimedPlant:
            plant.__class__ = saved_plant_cls
        for name in ("frames", "receive", "advance"):
            node.__dict__.pop(name, None)
        if hasattr(node.driver, "__dict__"):
            node.driver.__dict__.pop("step", None)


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


def bench_course(course: str, duration_s: float | None, args, wrapper_cost: float) -> dict:
    overrides = [f"course={course}"] + list(args.overrides)
    cfg = load_config(args.config, args.preset, overrides)
    params = build_params(cfg)
    node = build_node(cfg, params, condition=args.condition, pulse=args.pulse or None)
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

    timers = Timers()
    with instrumented(node, timers):
        c0 = time.process_time()
        t0 = time.perf_counter()
        res = lockstep.simulate(params, node, duration_s, progress=progress)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
    summary = lockstep.summarize(params, res)

    n = len(res.records)
    sim = n * params.period
    us = 1e6 / max(n, 1)
    step_s, frames_s, recv_s, adv_s = (timers.get(k) for k in ("step", "frames", "receive", "advance"))
    lane_s, drv_s, plant_s = timers.get("lane"), timers.get("driver"), timers.get("plant")
    calls = sum(s.calls for s in timers.slots.values())
    # each timed call carries its own wrapper cost; nested wrappers add theirs to the parent
    overhead = calls * wrapper_cost
    split = {
        "step": step_s * us,
        "node.frames": frames_s * us,
        "node.receive": recv_s * us,
        "node.advance": adv_s * us,
        "node.advance.lane_errors": lane_s * us,
        "node.advance.driver": drv_s * us,
        "node.advance.plant": plant_s * us,
        "node.advance.rest": (adv_s - lane_s - drv_s - plant_s) * us,
        "loop": (wall - step_s - frames_s - recv_s - adv_s) * us,
    }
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
        "instrumentation_us_per_cycle": overhead * us,
        "x_real_time_without_instrumentation_est": sim / max(wall - overhead, 1e-12),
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
    print(f"  timing wrappers ~{r['instrumentation_us_per_cycle']:.2f} us/cycle (included above;"
          f" without them ~{r['x_real_time_without_instrumentation_est']:.0f} x)", file=out)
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
    ap.add_argument("--check", action="store_true", help="exit 1 if a course is below the target")
    args = ap.parse_args(argv)

    wrapper_cost = calibrate_wrapper()
    print(f"lock-step simulation benchmark (Python {sys.version.split()[0]}); target >= {TARGET_X:.0f} x real time;"
          f" timing wrapper {wrapper_cost * 1e9:.0f} ns/call")
    from hgs_runtime import _accel

    print(f"hot modules: {_accel.describe()}  (HGS_PURE_PYTHON=1 runs the pure-Python build)")
    results = []
    for course in args.courses:
        dur = args.duration
        if dur is None and args.quick:
            dur = QUICK_S.get(Path(course).stem, 60.0)
        r = bench_course(course, dur, args, wrapper_cost)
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
    sys.exit(main())
