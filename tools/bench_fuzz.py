#!/usr/bin/env python3
"""The invariant fuzz's speed per unit profile: the harness now beside the harness of an earlier
revision, on the compiled build and on pure Python.

    tools/bench_fuzz.py                      # 10⁴ cycles a profile, both builds, every profile
    tools/bench_fuzz.py --cycles 20000 --units reference honda-lkas
    tools/bench_fuzz.py --variants compiled --before 896c846

For each build (a child process each: the build is chosen per process, ``HGS_PURE_PYTHON``)
and each profile it times :func:`run_fuzz` of ``tests/fuzzkit.py`` as it is now and as it was
at ``--before`` (read with ``git show``), the same seed and number of cycles, and the control
step alone over inputs recorded from the harness now (the floor no harness can go below). It
prints the process's CPU seconds per 10⁴ cycles (on a shared machine the wall clock
stretches with the others' load, CPU time much less), the least of ``--repeat`` runs, ``before / now`` and ``now / step alone`` (what the harness
costs on top of the step), and what the normal run's cycles then take per profile.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchrecord import add_record_option, run_recorded  # tools/, the script's folder

REPO = Path(__file__).resolve().parents[1]
TESTS = REPO / "tests"
BEFORE = "896c846"  # tests/fuzzkit.py before the harness was made faster
SEED = 14


def _load_fuzzkit(rev: str | None, tmp: Path):
    """tests/fuzzkit.py now (rev None) or at ``rev``, as a module of its own."""
    if rev is None:
        path = TESTS / "fuzzkit.py"
        name = "fuzzkit"
    else:
        text = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:tests/fuzzkit.py"], check=True,
                              capture_output=True, text=True).stdout
        path = tmp / "fuzzkit_before.py"
        path.write_text(text)
        name = "fuzzkit_before"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _time_fuzz(kit, unit: str, cycles: int) -> float:
    cfg = kit.profile_config(unit)
    params = kit.build_params(cfg)
    t0 = time.process_time()
    kit.run_fuzz(cfg, seed=SEED, cycles=cycles, params=params)
    return time.process_time() - t0


def _time_step_alone(kit, unit: str, cycles: int) -> float:
    """The step over the harness's inputs, recorded beforehand (the mode the unit reports does
    not follow the requests here: a floor, not the same run)."""
    from hgs_runtime.core.step import initial_state, step

    params = kit.build_params(kit.profile_config(unit))
    fz = kit.Fuzzer(params, SEED)
    recorded = [fz.inputs() for _ in range(cycles)]
    state = initial_state(params)
    t0 = time.process_time()
    for inputs, t in recorded:
        state, _out, _rec = step(params, state, inputs, t)
    return time.process_time() - t0


def worker(args) -> None:
    sys.path[:0] = [str(REPO), str(TESTS)]
    from hgs_runtime import _accel

    with tempfile.TemporaryDirectory() as tmp:
        now = _load_fuzzkit(None, Path(tmp))
        before = _load_fuzzkit(args.before, Path(tmp))
        units = args.units or now.unit_profiles()
        rows = []
        for unit in units:
            row = {"unit": unit, "step": math.inf, "before": math.inf, "now": math.inf}
            for _ in range(args.repeat):  # interleaved, the least of each: load swings hit all alike
                row["step"] = min(row["step"], _time_step_alone(now, unit, args.cycles))
                row["before"] = min(row["before"], _time_fuzz(before, unit, args.cycles))
                row["now"] = min(row["now"], _time_fuzz(now, unit, args.cycles))
            rows.append(row)
    print(json.dumps({"variant": _accel.describe(), "rows": rows}))


def _run_variant(variant: str, args) -> dict:
    env = dict(os.environ)
    env.pop("HGS_PURE_PYTHON", None)
    if variant == "pure":
        env["HGS_PURE_PYTHON"] = "1"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--cycles", str(args.cycles),
           "--before", args.before, "--repeat", str(args.repeat), *(["--units", *args.units] if args.units else [])]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=10_000)
    ap.add_argument("--units", nargs="*", help="unit profiles (default: every shipped one)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each, the least CPU time kept")
    ap.add_argument("--variants", default="compiled,pure", help="compiled, pure or both (comma-separated)")
    ap.add_argument("--before", default=BEFORE, help=f"the revision to compare with (default {BEFORE})")
    ap.add_argument("--normal", default="100000,20000",
                    help="the normal run's cycles per profile, compiled,pure (for the last column)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    add_record_option(ap)
    args = ap.parse_args()
    if args.worker:
        worker(args)
        return
    normal = dict(zip(("compiled", "pure"), (int(n) for n in args.normal.split(","))))
    per = 10_000 / args.cycles
    print(f"invariant fuzz, {args.cycles} cycles a profile, seed {SEED}; s per 10⁴ cycles "
          f"(harness before = {args.before}), CPU time, least of {args.repeat}; load average {os.getloadavg()[0]:.2f}")
    for variant in args.variants.split(","):
        res = _run_variant(variant, args)
        print(f"\n{variant}: {res['variant']}")
        print(f"{'profile':<12} {'step alone':>10} {'before':>8} {'now':>8} {'before/now':>10} "
              f"{'now/step':>9} {'normal run (' + str(normal[variant]) + ')':>20}")
        for r in res["rows"]:
            s, b, n = r["step"] * per, r["before"] * per, r["now"] * per
            print(f"{r['unit']:<12} {s:10.2f} {b:8.2f} {n:8.2f} {b / n:9.2f}x {n / s:8.2f}x "
                  f"{n * normal[variant] / 10_000:19.1f}s")
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end (2 cores; other work stretches the figures)")


if __name__ == "__main__":
    sys.exit(run_recorded(main))
