"""``--record DIR`` for the benchmark tools: what a run prints, appended to a dated record.

    python tools/bench_sim.py --quick --record docs/measurements

runs the tool as it runs without the option (its output printed as it comes) and then appends
to ``DIR/<YYYY-MM-DD>.md`` (the day in UTC; the file is made when it does not exist) a section
naming the command, the commit, the machine and the exit status, with the printed output
verbatim. Figures are written by the tools into such records, never retyped into prose: the
docs link to the records (docs/measurements/).

A benchmark tool adds the option to its parser (:func:`add_record_option`, for ``--help``) and
runs its ``main`` through :func:`run_recorded`; with ``--record`` the tool runs again as a child
process of its own without the option, so whatever it prints, by whichever path, is recorded.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]


def add_record_option(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--record", metavar="DIR", default=None,
                    help="also append what this run prints to DIR/<YYYY-MM-DD>.md, a dated measurement record "
                         "(e.g. docs/measurements), with the command, commit and machine")


def split_record(argv: list[str]) -> tuple[str | None, list[str]]:
    """The ``--record`` folder of a command line (None without one) and the rest of it."""
    rest: list[str] = []
    folder = None
    it = iter(argv)
    for a in it:
        if a == "--record":
            folder = next(it, None)
            if folder is None:
                raise SystemExit("--record: expected a folder")
        elif a.startswith("--record="):
            folder = a.split("=", 1)[1]
        else:
            rest.append(a)
    return folder, rest


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def record_text(command: str, output: str, rc: int, now: datetime.datetime) -> str:
    """One section of a record."""
    commit = _git("rev-parse", "--short", "HEAD") or "unknown"
    if _git("status", "--porcelain", "--untracked-files=no"):
        commit += " with uncommitted changes"
    load = " / ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "unknown"
    return "\n".join([
        "", f"## `{command}`", "",
        f"- run: {now:%Y-%m-%d %H:%M} UTC, commit {commit}, exit status {rc}",
        f"- machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}, "
        f"load average {load} (1 / 5 / 15 min) when it ended",
        "", "```text", output.rstrip("\n"), "```", ""])


def append_record(folder: Path, command: str, output: str, rc: int) -> Path:
    now = datetime.datetime.now(datetime.timezone.utc)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{now:%Y-%m-%d}.md"
    head = "" if path.exists() else (
        f"# Measurements of {now:%Y-%m-%d}\n\nWritten by the benchmark tools (`--record`); each section names "
        "the command that printed it, from the repository's root, and the output is as printed.\n")
    with path.open("a") as f:
        f.write(head + record_text(command, output, rc, now))
    return path


def run_recorded(main: Callable[[], int | None]) -> int:
    """``main()``; with ``--record DIR`` on the command line, this tool once more as a child
    process without it, its standard output passed through and recorded."""
    folder, rest = split_record(sys.argv[1:])
    if folder is None:
        return main() or 0
    script = Path(sys.argv[0]).resolve()
    proc = subprocess.Popen([sys.executable, str(script), *rest], stdout=subprocess.PIPE, text=True, bufsize=1)
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        sys.stdout.write(line)
        sys.stdout.flush()
        lines.append(line)
    rc = proc.wait()
    try:
        shown = script.relative_to(REPO)
    except ValueError:
        shown = script
    command = " ".join(["python", str(shown), *rest])
    path = append_record(Path(folder), command, "".join(lines), rc)
    print(f"recorded in {path}", file=sys.stderr)
    return rc
