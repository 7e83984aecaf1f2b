"""A trial folder on a full disk: the recorder says so as it happens (once per file), the run goes
on, the summary prints, and the manifest says what was written and what was lost.

A full disk without root: the recorder's files are put on a :class:`FullDisk` (a few KiB free),
whose files keep what is written until a flush, write what fits, and raise ENOSPC for the rest, at
the flush and at the close that flushes (as a full disk does to a buffered file)."""

from __future__ import annotations

import errno
import json
import os

import can
import pytest
from structlog.testing import capture_logs

from hgs_runtime.configuration.settings import load_config
from hgs_runtime.core.step import RECORD_FIELDS
from hgs_runtime.recording import recorder as recording
from hgs_runtime.recording import trial
from hgs_runtime.recording.recorder import load_cycles
from hgs_runtime.recording.trial import TrialRecorder

from clikit import hgs
from livekit import new_channel


class FullDisk:
    """A disk with ``free`` bytes left, shared by the files on it."""

    def __init__(self, free: int) -> None:
        self.free = free

    def file(self, real) -> "DiskFile":
        return DiskFile(real, self)


class DiskFile:
    """A buffered file on a :class:`FullDisk`."""

    def __init__(self, real, disk: FullDisk) -> None:
        self.real = real
        self.disk = disk
        self.kept: list = []

    @property
    def closed(self) -> bool:
        return self.real.closed

    def write(self, data):
        self.kept.append(data)
        return len(data)

    def flush(self) -> None:
        if not self.kept:
            return
        data = self.kept[0][:0].join(self.kept)
        self.kept = []
        fits = data[:self.disk.free]
        self.real.write(fits)
        self.real.flush()
        self.disk.free -= len(fits)
        if len(fits) < len(data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self.real.close()

    def seekable(self) -> bool:
        return self.real.seekable()

    def tell(self) -> int:
        self.flush()
        return self.real.tell()

    def seek(self, *args) -> int:
        self.flush()
        return self.real.seek(*args)


def on_full_disk(rec: TrialRecorder, disk: FullDisk) -> TrialRecorder:
    """``rec`` (started) with its CSV, its events file and its CAN log on ``disk``."""
    rec._csv = disk.file(rec._csv)
    rec._events = disk.file(rec._events)
    rec._writer.file = disk.file(rec._writer.file)
    return rec


KINDS = recording.column_kinds(RECORD_FIELDS)


def _record(k: int) -> tuple:
    """A cycle record's values (of each field's type)."""
    return tuple(False if kind == "bool" else k if kind == "int" else k / 120 for kind in KINDS.values())


def _frame(k: int) -> can.Message:
    return can.Message(arbitration_id=0x100, data=bytes([k % 256] * 8), timestamp=1.0 + k / 120)


def _run_recorder(rec: TrialRecorder, cycles: int) -> None:
    for k in range(cycles):
        rec.on_cycle(_record(k), None, (0.0, 0.0, 0), [_frame(k)], [_frame(k)])
        rec.on_event({"event": "tick", "cycle": k})


def test_a_full_disk_is_said_once_per_file_and_the_manifest_says_what_was_lost(tmp_path):
    rec = TrialRecorder(tmp_path / "t", load_config(None), kind="run", flush_interval_s=0.01)
    with capture_logs() as logged:
        on_full_disk(rec.start(), FullDisk(20_000))
        _run_recorder(rec, 1200)
        manifest = rec.finish({"cycles": 1200})  # a close that fails (ENOSPC) does not raise
    warnings = [e for e in logged if e["event"] == "recorder_error"]
    files = sorted(os.path.basename(e["file"]) for e in warnings)
    assert files == sorted(set(files)) and "cycles.csv" in files  # one line per file, not per cycle
    assert all("No space left" in e["error"] and e["log_level"] == "warning" for e in warnings)
    assert [e["event"] for e in logged].count("trial_incomplete") == 1
    on_disk = json.loads((tmp_path / "t" / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(recording.jsonable(manifest)))
    assert on_disk["complete"] is False and on_disk["stop_utc"] is not None
    assert {e["file"] for e in on_disk["recorder_errors"]} == set(files)
    assert on_disk["cycles_dropped"] > 0 and on_disk["cycles"] + on_disk["cycles_dropped"] == 1200
    assert on_disk["frames_logged"] + on_disk["frames_dropped"] == 2400
    assert on_disk["events_logged"] + on_disk["events_dropped"] == 1200
    # what was written is readable: whole rows, as many as the manifest says (or more: a row of a
    # failed flush may have reached the disk before it filled)
    cycles, _ = load_cycles(tmp_path / "t", regenerate=False)
    assert on_disk["cycles"] <= cycles["cycle"].size < 1200


def test_a_manifest_that_cannot_be_written_is_said_on_the_console(tmp_path, monkeypatch):
    rec = TrialRecorder(tmp_path / "t", load_config(None), kind="run", flush_interval_s=0.01).start()
    _run_recorder(rec, 50)

    def full(path, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(trial, "write_json_atomic", full)
    with capture_logs() as logged:
        rec.finish({"cycles": 50})
    said = [e for e in logged if e["event"] == "manifest_not_written"]
    assert len(said) == 1 and said[0]["file"] == str(tmp_path / "t" / "manifest.json")
    assert "No space left" in said[0]["error"] and said[0]["log_level"] == "error"
    # the folder keeps the manifest of the start: not complete
    assert json.loads((tmp_path / "t" / "manifest.json").read_text())["complete"] is False


@pytest.fixture
def full_disk_recorder(monkeypatch):
    """Every recorder started from now on writes on a disk with 30 KiB free."""
    start = TrialRecorder.start

    def started_on_full_disk(self, threaded=True):
        return on_full_disk(start(self, threaded), FullDisk(30_000))

    monkeypatch.setattr(TrialRecorder, "start", started_on_full_disk)


def test_hgs_run_on_a_full_disk_goes_on_and_prints_its_summary(tmp_path, capsys, full_disk_recorder):
    trial = tmp_path / "trial"
    rc = hgs(["run", "--duration", "2", "--no-status", "--json", "--out", str(trial),
              "--set", f"bus.channel={new_channel()}", "--set", "watchdog.deadline_misses_to_fault=120"])
    out, err = capsys.readouterr()
    assert rc in (1, 3), err  # 1: its trial is incomplete; 3: the run ended in FAULT (a deadline fault of a loaded machine)
    assert "Traceback" not in err
    summary = json.loads(out)  # the summary, printed after the recorder failed
    assert summary["trial_complete"] is False
    if rc == 1:
        assert err.rstrip().splitlines()[-1] == (f"hgs run: the trial in {trial} is incomplete: the recorder dropped "
                                                 "part of it (its manifest.json says what, complete: false)")
    errors = [ln for ln in err.splitlines() if " recorder_error " in ln]
    assert 1 <= len(errors) <= 3  # once per file, as it happened: not once per cycle
    assert any("cycles.csv" in ln and "No space left" in ln for ln in errors)
    assert sum("trial_incomplete" in ln for ln in err.splitlines()) == 1
    manifest = json.loads((trial / "manifest.json").read_text())
    assert manifest["complete"] is False and manifest["cycles_dropped"] > 0
    assert manifest["cycles"] + manifest["cycles_dropped"] == summary["cycles"]
    assert manifest["summary"]["cycles"] == summary["cycles"]
