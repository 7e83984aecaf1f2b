#!/usr/bin/env python3
"""This checkout's speed beside another checkout's, in one run: the control step and the lock-step.

    git worktree add ../hgs-before HEAD~5 && ../hgs-before/tools/setup   # once: the other build
    tools/bench_compare.py ../hgs-before                                 # 3 rounds, A B A B ...
    tools/bench_compare.py ../hgs-before --rounds 5 --sim-s 60

Each round runs, in this checkout and then in the other one, ``tools/bench_live.py --json``
(the step in a hot loop: median and p99 per call) and ``tools/bench_sim.py --json`` on the
chapter-4 course (lock-step speed as a multiple of real time). Each checkout runs in a
process of its own with its own build (its ``.venv`` when it has one, else this Python with
the checkout first on ``sys.path``). The machine's speed drifts between runs, so the rounds
alternate and the ratio is taken round by round; the table gives the median of each figure
and of the ratios. Both builds should be of the same kind (compiled, or both pure with
``HGS_PURE_PYTHON=1``): each row says which variant ran.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from benchrecord import add_record_option, run_recorded  # tools/, the script's folder

HERE = Path(__file__).resolve().parents[1]


def _python(checkout: Path) -> str:
    venv = checkout / ".venv" / "bin" / "python"
    return str(venv) if venv.exists() else sys.executable


def _run_json(checkout: Path, args: list[str]) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    r = subprocess.run([_python(checkout), *args], cwd=checkout, env=env, capture_output=True, text=True,
                       timeout=1800)
    if r.returncode != 0:
        raise SystemExit(f"{checkout}: {' '.join(args)} failed:\n{r.stderr[-2000:]}")
    return [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]


def measure(checkout: Path, step_s: float, sim_s: float) -> dict[str, float | str]:
    """One round's figures of one checkout."""
    step = _run_json(checkout, ["tools/bench_live.py", "--json", "--step-seconds", str(step_s)])[-1]
    sim = _run_json(checkout, ["tools/bench_sim.py", "--json", "--courses", "chapter4", "--duration", str(sim_s)])[-1]
    return {"variant": step.get("variant", "?"), "step_median_us": step["median_us"], "step_p99_us": step["p99_us"],
            "lockstep_x": sim["x_real_time"], "lockstep_us_per_cycle": sim["us_per_cycle"]}


FIGURES = (("step_median_us", "step median, µs", "lower"), ("step_p99_us", "step p99, µs", "lower"),
           ("lockstep_x", "lock-step, x real time", "higher"),
           ("lockstep_us_per_cycle", "lock-step, µs per cycle", "lower"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", type=Path, help="the other checkout (set up with its tools/setup)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--step-s", type=float, default=30.0, help="simulated seconds of the step benchmark")
    ap.add_argument("--sim-s", type=float, default=30.0, help="simulated seconds of the lock-step run")
    add_record_option(ap)
    args = ap.parse_args()
    other = args.other.resolve()
    rounds: list[tuple[dict, dict]] = []
    for i in range(args.rounds):
        a = measure(HERE, args.step_s, args.sim_s)
        b = measure(other, args.step_s, args.sim_s)
        rounds.append((a, b))
        print(f"round {i + 1}: this {a['variant']}: step {a['step_median_us']:.2f} µs, lock-step "
              f"{a['lockstep_x']:.0f}x | other {b['variant']}: step {b['step_median_us']:.2f} µs, lock-step "
              f"{b['lockstep_x']:.0f}x", file=sys.stderr, flush=True)
    print(f"this: {HERE}\nother: {other}\n{args.rounds} rounds, medians; ratio = this / other, round by round")
    print(f"{'figure':<26} {'this':>10} {'other':>10} {'ratio':>8}")
    for key, label, better in FIGURES:
        this = statistics.median(float(a[key]) for a, _ in rounds)
        that = statistics.median(float(b[key]) for _, b in rounds)
        ratio = statistics.median(float(a[key]) / float(b[key]) for a, b in rounds)
        print(f"{label:<26} {this:10.2f} {that:10.2f} {ratio:7.2f}x  ({better} is better)")
    return 0


if __name__ == "__main__":
    sys.exit(run_recorded(main))
