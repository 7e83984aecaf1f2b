"""A crash leaves a trace: a trial whose process died says so, naming its trace file.

The shells route :mod:`faulthandler` into the trial folder (``crash-trace.txt``); a later
``hgs analyze`` or ``hgs replay`` of the folder says that the process died, names the file and
records the death in the manifest. The deaths here are real: a child process is sent SIGSEGV.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hgs_runtime.recording.crashtrace import CRASH_TRACE, CrashTrace, death_line, notice_death

HGS = [sys.executable, "-m", "hgs_runtime.cli"]


def _hgs(*args, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*HGS, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def _manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def _wait_for_rows(csv: Path, rows: int, timeout_s: float = 60.0) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if csv.exists() and csv.read_text().count("\n") > rows:
            return
        time.sleep(0.05)
    raise AssertionError(f"{csv} did not reach {rows} rows in {timeout_s} s")


def test_a_live_run_killed_by_sigsegv_is_named_by_analyze_and_replay(tmp_path):
    trial = tmp_path / "trial"
    child = subprocess.Popen([*HGS, "run", "--duration", "60", "--out", str(trial), "--no-status"],
                             cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_rows(trial / "cycles.csv", 60)
        os.kill(child.pid, signal.SIGSEGV)
        _, err = child.communicate(timeout=60)
    finally:
        child.kill()
    assert child.returncode == -signal.SIGSEGV
    trace = (trial / CRASH_TRACE).read_text()
    assert trace.startswith("Fatal Python error: Segmentation fault")
    assert "Thread" in trace or "thread" in trace  # every thread's stack
    assert "Segmentation fault" not in err, "the trace went into the trial folder, not to stderr"
    assert _manifest(trial)["complete"] is False and _manifest(trial)["crash_trace"] == CRASH_TRACE

    analyzed = _hgs("analyze", str(trial), "--out", str(tmp_path / "analysis"), "--no-plots", cwd=tmp_path)
    assert analyzed.returncode == 1
    assert "the process writing this trial died (Fatal Python error: Segmentation fault)" in analyzed.stderr
    assert str(trial / CRASH_TRACE) in analyzed.stderr
    assert "1 row(s)" in analyzed.stdout, "the cycles written before the death are analysed"
    died = _manifest(trial)["died"]
    assert died["trace_file"] == CRASH_TRACE and died["fatal"] == "Fatal Python error: Segmentation fault"

    replayed = _hgs("replay", str(trial), "--no-out", "--no-progress", cwd=tmp_path)
    assert replayed.returncode == 0
    assert f"warning: {trial}: the process writing this trial died" in replayed.stderr
    assert _manifest(trial)["died"] == died, "a death is recorded once"


DYING_SIM = """
import os, signal, sys
import hgs_runtime.cli.sim as sim_cli
from hgs_runtime.cli import main
from hgs_runtime.progress import Progress


class DyingProgress(Progress):
    def update(self, done):
        if done > 0.3:  # a third of the way through the simulation
            os.kill(os.getpid(), signal.SIGSEGV)


sim_cli.Progress = DyingProgress
sys.exit(main(["sim", "--out", sys.argv[1]]))
"""


def test_a_simulation_killed_by_sigsegv_leaves_a_folder_saying_so(tmp_path):
    trial = tmp_path / "sim-trial"
    script = tmp_path / "dying_sim.py"
    script.write_text(textwrap.dedent(DYING_SIM))
    ran = subprocess.run([sys.executable, str(script), str(trial)], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path)
    assert ran.returncode == -signal.SIGSEGV
    trace = (trial / CRASH_TRACE).read_text()
    assert re.search(rf'File "{re.escape(str(script))}", line \d+ in update', trace)  # where it died
    man = _manifest(trial)
    assert (man["kind"], man["complete"], man["crash_trace"]) == ("sim", False, CRASH_TRACE)
    analyzed = _hgs("analyze", str(trial), "--out", str(tmp_path / "analysis"), "--no-plots", cwd=tmp_path)
    assert analyzed.returncode == 1
    assert f"{trial}: the process writing this trial died (Fatal Python error: Segmentation fault); " \
           f"its trace is in {trial / CRASH_TRACE}" in analyzed.stderr
    assert _manifest(trial)["died"]["trace_file"] == CRASH_TRACE


def test_a_finished_simulation_and_replay_leave_no_trace_file(tmp_path):
    trial = tmp_path / "trial"
    assert _hgs("sim", "--duration", "3", "--out", str(trial), "--no-progress", cwd=tmp_path).returncode == 0
    assert not (trial / CRASH_TRACE).exists()
    man = _manifest(trial)
    assert man["complete"] is True and "died" not in man
    assert death_line(trial) is None and notice_death(trial) is None
    out = tmp_path / "replayed"
    assert _hgs("replay", str(trial), "--out", str(out), "--no-progress", cwd=tmp_path).returncode == 0
    assert (out / "cycles.csv").exists() and not (out / CRASH_TRACE).exists()
    checked = tmp_path / "checked"
    assert _hgs("replay", str(trial), "--check", "--out", str(checked), cwd=tmp_path).returncode == 0
    assert not checked.exists(), "a check writes no outputs, so it leaves no folder"


def test_crash_trace_removes_only_what_it_made_empty(tmp_path):
    kept = tmp_path / "kept"
    kept.mkdir()
    with CrashTrace(kept) as ct:
        assert ct.path == kept / CRASH_TRACE and ct.path.exists()
    assert kept.is_dir() and not (kept / CRASH_TRACE).exists()
    made = tmp_path / "made"
    with CrashTrace(made):
        (made / "result.txt").write_text("x")
    assert (made / "result.txt").exists() and not (made / CRASH_TRACE).exists()
    empty = tmp_path / "empty"
    with CrashTrace(empty):
        pass
    assert not empty.exists()
    with CrashTrace(None) as ct:
        assert ct.path is None


def test_a_trace_is_noticed_in_a_manifest_once_and_a_damaged_manifest_is_left(tmp_path):
    (tmp_path / CRASH_TRACE).write_text("Fatal Python error: Aborted\n\nThread 0x1 ...\n")
    (tmp_path / "manifest.json").write_text(json.dumps({"kind": "run", "complete": False}))
    line = notice_death(tmp_path)
    assert line == (f"{tmp_path}: the process writing this trial died (Fatal Python error: Aborted); "
                    f"its trace is in {tmp_path / CRASH_TRACE}")
    first = _manifest(tmp_path)["died"]
    assert first["fatal"] == "Fatal Python error: Aborted"
    assert notice_death(tmp_path) == line and _manifest(tmp_path)["died"] == first
    (tmp_path / "manifest.json").write_text("{not json")
    assert notice_death(tmp_path) == line
    assert (tmp_path / "manifest.json").read_text() == "{not json"


@pytest.mark.parametrize("content", ["", "\n\n"])
def test_an_empty_trace_is_no_death(tmp_path, content):
    (tmp_path / CRASH_TRACE).write_text(content)
    assert death_line(tmp_path) is None
