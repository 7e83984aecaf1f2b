"""The trial recorder's rules (``hgs_runtime.recording.trial``), one by one: the manifest of the start
and of the end, the synchronous writers and the writer thread of a live run (what the hooks put on
its queue, when it flushes), every way a file can fail (a write, a flush, a close, a frame the CAN log
cannot encode, the writer thread itself), each said once and counted, and a simulation written as
a trial (:func:`record_sim`).

A full disk without root: a file is replaced by :class:`NoSpace` (every write, flush and close fails
with ENOSPC) or by a :class:`Spy` of the real one (it keeps what is written and says when a line
arrives), so every test is deterministic and ends as soon as its writer thread has what it waits for.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import math
import os
import platform
import socket
import sys
import threading
import time
from types import SimpleNamespace

import can
import pytest
import structlog
from structlog.testing import capture_logs

from hgs_runtime import __version__, logs
from hgs_runtime.configuration.settings import load_config
from hgs_runtime.configuration.startup import start_up, sources_of
from hgs_runtime.core.step import RECORD_FIELDS
from hgs_runtime.logs import cycle_fields, event_record
from hgs_runtime.protocol.datagrams import UDP_VEHICLE_ID
from hgs_runtime.recording import recorder, trial
from hgs_runtime.recording.recorder import LIVE_COLUMNS, SIM_COLUMNS, format_row, jsonable, load_cycles
from hgs_runtime.recording.trial import GIVEN_UP, FileTally, TrialRecorder, record_sim

KINDS = recorder.column_kinds(RECORD_FIELDS)
NO_SPACE = str(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)))  # "[Errno 28] No space left on device"
ENDS_EARLY = "the file may end early (its last write or header is missing)"


@pytest.fixture(scope="module")
def cfg():
    return load_config(None)


class NoSpace:
    """A file on a disk with no space left: every write, flush and close fails (ENOSPC)."""

    closed = False

    def write(self, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def flush(self) -> None:
        self.write("")

    def close(self) -> None:
        self.write("")


class Spy:
    """The real file ``real``, keeping each ``write``'s text and counting the flushes; ``arrived``
    is set once a write holds ``marker``; ``fail_close``: its close fails (ENOSPC) every time."""

    def __init__(self, real, marker: str = "\0", fail_close: bool = False) -> None:
        self.real = real
        self.marker = marker
        self.fail_close = fail_close
        self.writes: list[str] = []
        self.flushes = 0
        self.arrived = threading.Event()

    def write(self, data):
        self.writes.append(data)
        if self.marker in data:
            self.arrived.set()
        return self.real.write(data)

    def flush(self) -> None:
        self.flushes += 1
        self.real.flush()

    def close(self) -> None:
        self.real.close()
        if self.fail_close:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _record(k: int) -> tuple:
    """A cycle record's values (of each field's type)."""
    return tuple(False if kind == "bool" else k if kind == "int" else k / 120 for kind in KINDS.values())


def _frame(k: int, size: int = 8, **kw) -> can.Message:
    return can.Message(arbitration_id=0x100 + k, data=bytes([k % 256] * size), timestamp=1.0 + k / 120, **kw)


def _manifest(folder) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def _lines(path) -> list[str]:
    return path.read_text().splitlines(keepends=True)


def _events(folder) -> list[dict]:
    return [json.loads(ln) for ln in (folder / "events.jsonl").read_text().splitlines()]


def _frames(path) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return list(reader)


def _said(logged, name: str) -> list[dict]:
    return [e for e in logged if e["event"] == name]


def _wait_for(done, what: str) -> None:
    """Wait until ``done()`` (a writer thread's work); a bound only, so that a broken recorder fails."""
    deadline = time.monotonic() + 10.0
    while not done():
        if time.monotonic() > deadline:
            pytest.fail(f"the writer thread did not {what}")
        time.sleep(0.002)


def _replace(rec: TrialRecorder, name: str, new):
    """``rec``'s file ``name`` (``_csv``, ``_events``) replaced by ``new``, the real one closed."""
    getattr(rec, name).close()
    setattr(rec, name, new)
    return new


# ---------------------------------------------------------------------------
# the tally of one file


def test_a_tally_counts_what_was_flushed_and_what_a_given_up_file_lost():
    tally = FileTally("cycles.csv", pending=3)
    tally.flushed()
    assert (tally.written, tally.pending, tally.dropped, tally.error) == (3, 0, 0, None)
    tally.pending = 2
    tally.given_up(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)))
    assert (tally.written, tally.pending, tally.dropped, tally.error) == (3, 0, 2, NO_SPACE)
    tally.given_up(MemoryError())  # an error without a text: its name
    assert tally.error == "MemoryError" and tally.dropped == 2


# ---------------------------------------------------------------------------
# the start


def test_an_unknown_can_log_format_is_refused_before_anything_is_written(tmp_path, cfg):
    with pytest.raises(ValueError) as refused:
        TrialRecorder(tmp_path / "t", cfg, can_log="pcap")
    assert str(refused.value) == "--can-log: expected one of blf, asc, log, mf4, got 'pcap'"
    assert not (tmp_path / "t").exists()


def test_the_recorders_defaults(tmp_path, cfg):
    rec = TrialRecorder(tmp_path / "t", cfg)
    assert rec.manifest == {} and rec.bad_frames == 0 and rec.errors == []
    assert (rec.kind, rec.can_log, rec.live_format, rec.flush_interval) == ("run", "blf", "blf", 0.5)
    assert rec.columns == LIVE_COLUMNS and rec.argv == sys.argv and rec.ids == {} and rec.extra == {}
    assert rec.frames_path == tmp_path / "t" / "frames.blf" and rec.csv_path == tmp_path / "t" / "cycles.csv"
    assert rec.events_path == tmp_path / "t" / "events.jsonl"
    assert rec.manifest_path == tmp_path / "t" / "manifest.json"
    assert [t.file for t in (rec.cycles_tally, rec.frames_tally, rec.events_tally)] == [
        "cycles.csv", "frames.blf", "events.jsonl"]
    assert TrialRecorder(tmp_path / "s", cfg, kind="sim").columns == SIM_COLUMNS
    assert TrialRecorder(tmp_path / "c", cfg, kind="sim", columns=("cycle", "t_s")).columns == ("cycle", "t_s")
    mf4 = TrialRecorder(tmp_path / "m", cfg, can_log="mf4")  # written live as BLF, converted at the end
    assert mf4.live_format == "blf" and mf4.frames_path.name == "frames.blf"
    asc = TrialRecorder(tmp_path / "a", cfg, can_log="asc")
    assert asc.live_format == "asc" and asc.frames_path.name == "frames.asc"


def test_the_manifest_of_the_start_says_what_the_trial_is(tmp_path, cfg, monkeypatch):
    monkeypatch.setattr(trial, "git_commit", lambda: "0123abcd")  # (the checkout's HEAD may move meanwhile)
    folder = tmp_path / "p01" / "t"  # its parents made too
    rec = TrialRecorder(folder, cfg, kind="run", ids={"participant": "p01", "trial": 3, "condition": None},
                        argv=["hgs", "run"], extra={"emulated": True})
    assert rec.ids == {"participant": "p01", "trial": "3", "condition": None}
    rec.start(threaded=False)
    try:
        on_disk = _manifest(folder)
        assert on_disk == json.loads(json.dumps(jsonable(rec.manifest)))
        assert list(on_disk) == [
            "format", "kind", "ids", "start_utc", "stop_utc", "host", "command_line", "package_version",
            "git_commit", "python", "python_can", "rate_hz", "config_source", "files", "frames", "cycles_file",
            "events_file", "columns", "complete", "emulated", "config"]
        assert on_disk["format"] == "hgs-trial/1" and on_disk["kind"] == "run"
        assert on_disk["ids"] == {"participant": "p01", "condition": None, "trial": "3"}
        assert on_disk["start_utc"] <= recorder.utc_now() and on_disk["stop_utc"] is None
        assert on_disk["host"] == socket.gethostname() and on_disk["command_line"] == ["hgs", "run"]
        assert on_disk["package_version"] == __version__ and on_disk["git_commit"] == "0123abcd"
        assert on_disk["python"] == platform.python_version() and on_disk["python_can"] == can.__version__
        assert on_disk["rate_hz"] == cfg.rate_hz and on_disk["config_source"] == jsonable(cfg.source)
        assert on_disk["files"] == jsonable(recorder.file_hashes(sources_of(cfg, simulated=False)))
        assert on_disk["frames"] == {"file": "frames.blf", "format": "blf", "requested_format": "blf"}
        assert on_disk["cycles_file"] == "cycles.csv" and on_disk["events_file"] == "events.jsonl"
        assert on_disk["columns"] == list(LIVE_COLUMNS) and on_disk["complete"] is False
        assert on_disk["emulated"] is True and on_disk["config"] == jsonable(cfg.to_dict())
        # the folder: the config, the CSV's header (on disk at once), an empty events file
        assert load_config(folder / "config.yaml").rate_hz == cfg.rate_hz
        assert (folder / "cycles.csv").read_text() == ",".join(LIVE_COLUMNS) + "\n"
        assert (folder / "events.jsonl").read_text() == ""
    finally:
        rec.finish()
    assert _manifest(folder)["ids"] == {"participant": "p01", "condition": None, "trial": "3"}


def test_the_manifest_hashes_every_file_the_start_up_read(tmp_path):
    """A trial's manifest names, with its SHA-256, each file its shell's start-up read: for a
    simulated trial the unit profile, the DBC, the course, the preset and the plant and driver
    files too (the model a simulated result depends on)."""
    boot = start_up(load_config(None), simulated=True)
    rec = TrialRecorder(tmp_path / "t", boot.config, kind="sim", sources=boot.sources).start(threaded=False)
    try:
        files = _manifest(tmp_path / "t")["files"]
    finally:
        rec.finish()
    assert set(files) == {"config", "unit", "dbc", "course", "preset", "plant", "driver"}
    assert files == jsonable(recorder.file_hashes(boot.sources))
    for part, path in boot.sources.files().items():
        with open(path, "rb") as f:
            digest = hashlib.sha256(f.read()).hexdigest()
        assert files[part] == {"path": path, "sha256": digest}
    assert files["unit"]["path"].endswith("config/units/reference.yaml")
    assert files["plant"]["path"].endswith("config/plant.yaml") and files["driver"]["path"].endswith("config/driver.yaml")
    # a recorder given no sources resolves the same files from its config
    assert sources_of(boot.config, simulated=True) == boot.sources


def test_a_recorder_hashes_the_sources_it_is_given_else_those_of_its_kind(tmp_path):
    """The manifest's files are the start-up's sources when the shell gives them (not the
    config's resolved again); a recorder given none resolves its config's, with the plant and
    driver files for a simulated trial only."""
    import dataclasses

    cfg = load_config(None)
    given = dataclasses.replace(sources_of(cfg, simulated=False), course=str(tmp_path / "elsewhere.yaml"))
    run = TrialRecorder(tmp_path / "given", cfg, kind="run", sources=given)
    assert run.sources is given
    assert set(TrialRecorder(tmp_path / "sim", cfg, kind="sim").sources.files()) >= {"plant", "driver"}
    assert not {"plant", "driver"} & set(TrialRecorder(tmp_path / "run", cfg, kind="run").sources.files())
    res = SimpleNamespace(frames=[], events=[], records=[], true_offsets=[])
    manifest = record_sim(tmp_path / "recorded", cfg, None, res, argv=["test"], sources=given)
    assert manifest["files"]["course"] == {"path": str(tmp_path / "elsewhere.yaml"), "sha256": None}


def test_without_ids_the_manifest_names_none(tmp_path, cfg):
    manifest = TrialRecorder(tmp_path / "t", cfg, argv=[]).start(threaded=False).finish()
    assert manifest["ids"] == {"participant": None, "condition": None, "trial": None}


# ---------------------------------------------------------------------------
# the synchronous use (hgs sim): rows, events and frames written as they come


def test_a_synchronous_trial_writes_its_rows_events_and_frames(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, kind="sim", argv=["t"]).start(threaded=False)
    rows = [(*_record(k), k / 10) for k in range(3)]
    for row in rows:
        rec.write_row(row)
    rec.write_event({"event": "trial_mark", "cycle": 1, "offset": math.nan, 2: (1, 2)})
    rec.write_message(_frame(0, 24, is_rx=False))  # 24 bytes without is_fd: logged as an FD frame
    rec.write_message(_frame(1, 8, is_rx=True))
    rec.note(shutdown_after_cycle=7)
    assert (rec.cycles, rec.frames, rec.events) == (0, 0, 0)  # nothing flushed before the end
    manifest = rec.finish({"cycles": 3}, sim_start_timestamp=1.5)
    assert (rec.cycles, rec.frames, rec.events) == (3, 2, 1)
    assert _lines(folder / "cycles.csv") == [",".join(SIM_COLUMNS) + "\n", *(format_row(r) for r in rows)]
    assert _events(folder) == [{"cycle": 1, "offset": None, "2": [1, 2], "event": "trial_mark"}]
    frames = _frames(folder / "frames.blf")
    assert [(m.arbitration_id, m.is_rx, m.is_fd, m.bitrate_switch, len(m.data)) for m in frames] == [
        (0x100, False, True, True, 24), (0x101, True, False, False, 8)]
    assert {k: manifest[k] for k in ("cycles", "frames_logged", "events_logged", "cycles_dropped", "frames_dropped",
                                     "events_dropped", "recorder_errors", "complete")} == {
        "cycles": 3, "frames_logged": 2, "events_logged": 1, "cycles_dropped": 0, "frames_dropped": 0,
        "events_dropped": 0, "recorder_errors": [], "complete": True}
    assert manifest["cycles_parquet"] == "cycles.parquet" and manifest["summary"] == {"cycles": 3}
    assert manifest["sim_start_timestamp"] == 1.5 and manifest["shutdown_after_cycle"] == 7
    assert manifest["start_utc"] <= manifest["stop_utc"]
    assert list(manifest)[-1] == "config"  # the bulky config last
    assert _manifest(folder)["config"] == jsonable(cfg.to_dict())
    assert _manifest(folder) == json.loads(json.dumps(jsonable(manifest)))
    cycles, source = load_cycles(folder, regenerate=False)
    assert source.endswith("cycles.parquet") and list(cycles["cycle"]) == [0, 1, 2]


def test_a_trial_is_finished_once(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, argv=[]).start(threaded=False)
    rec.write_row(_record(0) + (0.0, 0.0))
    first = rec.finish({"cycles": 1})
    written = (folder / "manifest.json").read_text()
    again = rec.finish({"cycles": 2}, late=True)
    assert again is first and again["summary"] == {"cycles": 1} and "late" not in again
    assert (folder / "manifest.json").read_text() == written


def test_rows_go_to_the_csv_in_batches_of_4096(tmp_path, cfg):
    rec = TrialRecorder(tmp_path / "t", cfg, kind="sim", argv=[]).start(threaded=False)
    spy = rec._csv = Spy(rec._csv)
    row = (*_record(1), 0.5)
    for _ in range(4095):
        rec.write_row(row)
    assert spy.writes == [] and rec.cycles_tally.pending == 4095
    rec.write_row(row)
    assert spy.writes == [format_row(row) * 4096]  # handed to the file at once, not yet flushed
    assert (rec.cycles_tally.pending, rec.cycles_tally.written, spy.flushes) == (4096, 0, 0)
    rec.write_row(row)
    assert len(spy.writes) == 1
    manifest = rec.finish()
    assert spy.writes[1:] == [format_row(row)] and manifest["cycles"] == 4097 and manifest["complete"] is True


def test_the_outcome_counts_what_is_not_yet_flushed_as_not_written(tmp_path, cfg):
    rec = TrialRecorder(tmp_path / "t", cfg, argv=[]).start(threaded=False)
    for k in range(2):
        rec.write_row(_record(k) + (0.0, 0.0))
    rec.write_event({"event": "a"})
    for k in range(3):
        rec.write_message(_frame(k))
    assert rec.outcome() == {"cycles": 0, "frames_logged": 0, "events_logged": 0, "cycles_dropped": 2,
                             "frames_dropped": 3, "events_dropped": 1, "recorder_errors": [], "complete": False}
    manifest = rec.finish()
    assert {k: manifest[k] for k in rec.outcome()} == {
        "cycles": 2, "frames_logged": 3, "events_logged": 1, "cycles_dropped": 0, "frames_dropped": 0,
        "events_dropped": 0, "recorder_errors": [], "complete": True}


def test_a_trial_goes_into_a_folder_made_before_it(tmp_path, cfg):
    folder = tmp_path / "t"
    recorder.begin_trial(recorder.Recording(folder, argv=[]), "sim")  # the first manifest of a simulation
    manifest = TrialRecorder(folder, cfg, kind="sim", argv=[]).start(threaded=False).finish()
    assert manifest["complete"] is True and _manifest(folder)["stop_utc"] is not None


def test_a_canutils_log_names_the_configured_bus(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, can_log="log", argv=[]).start(threaded=False)
    rec.write_message(_frame(0))
    assert rec.finish()["frames"]["file"] == "frames.log"
    [frame] = _frames(folder / "frames.log")
    assert (frame.arbitration_id, frame.channel) == (0x100, str(cfg.bus.channel))


# ---------------------------------------------------------------------------
# files that cannot be written: given up once, said as it happens, counted


def test_a_batch_of_rows_on_a_full_disk_is_dropped_and_the_csv_given_up(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, kind="sim", argv=[]).start(threaded=False)
    _replace(rec, "_csv", NoSpace())
    with capture_logs() as logged:
        for k in range(4100):
            rec.write_row((*_record(k), 0.0))
        manifest = rec.finish()  # its close fails too: not said again, not raised
    assert [(e["file"], e["error"], e["effect"], e["log_level"]) for e in _said(logged, "recorder_error")] == [
        (str(folder / "cycles.csv"), NO_SPACE, GIVEN_UP, "warning")]
    assert (manifest["cycles"], manifest["cycles_dropped"]) == (0, 4100)
    assert manifest["recorder_errors"] == [{"file": "cycles.csv", "error": NO_SPACE}]
    assert manifest["complete"] is False
    incomplete = _said(logged, "trial_incomplete")
    assert [{k: e[k] for k in ("folder", "cycles_dropped", "frames_dropped", "events_dropped", "recorder_errors",
                               "log_level")} for e in incomplete] == [
        {"folder": str(folder), "cycles_dropped": 4100, "frames_dropped": 0, "events_dropped": 0,
         "recorder_errors": 1, "log_level": "warning"}]
    assert _manifest(folder)["complete"] is False


def test_an_event_that_cannot_be_written_gives_the_events_file_up(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, argv=[]).start(threaded=False)
    rec.write_event({"event": "a"})
    rec.write_event({"event": "b"})
    _replace(rec, "_events", NoSpace())  # the disk fills: the two before were not flushed either
    with capture_logs() as logged:
        rec.write_event({"event": "c"})
        rec.write_event({"event": "d"})
        rec.write_row(_record(0) + (0.0, 0.0))
        manifest = rec.finish()
    assert [(e["file"], e["error"], e["effect"]) for e in _said(logged, "recorder_error")] == [
        (str(folder / "events.jsonl"), NO_SPACE, GIVEN_UP)]
    assert (manifest["events_logged"], manifest["events_dropped"]) == (0, 4)
    assert (manifest["cycles"], manifest["cycles_dropped"]) == (1, 0)  # the other files go on
    assert manifest["recorder_errors"] == [{"file": "events.jsonl", "error": NO_SPACE}]
    assert manifest["complete"] is False


def test_a_can_log_that_cannot_be_written_is_given_up(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, can_log="asc", argv=[]).start(threaded=False)
    rec._writer.file.close()
    rec._writer.file = NoSpace()
    with capture_logs() as logged:
        for k in range(3):
            rec.write_message(_frame(k))
        manifest = rec.finish()
    assert [(e["file"], e["error"], e["effect"]) for e in _said(logged, "recorder_error")] == [
        (str(folder / "frames.asc"), NO_SPACE, GIVEN_UP)]
    assert (manifest["frames_logged"], manifest["frames_dropped"]) == (0, 3)
    assert manifest["recorder_errors"] == [{"file": "frames.asc", "error": NO_SPACE}]


def test_a_flush_that_fails_gives_the_file_up_and_drops_what_it_held(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, argv=[]).start(threaded=False)
    spy = _replace(rec, "_events", Spy(open(os.devnull, "w")))
    rec.write_event({"event": "a"})
    spy.flush = NoSpace().flush  # the flush meets the full disk
    with capture_logs() as logged:
        manifest = rec.finish()
    assert [(e["file"], e["effect"]) for e in _said(logged, "recorder_error")] == [
        (str(folder / "events.jsonl"), GIVEN_UP)]
    assert (manifest["events_logged"], manifest["events_dropped"]) == (0, 1)


def test_a_close_that_fails_says_the_file_may_end_early(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, argv=[]).start(threaded=False)
    spy = rec._csv = Spy(rec._csv, fail_close=True)
    rec.write_row(_record(0) + (0.0, 0.0))
    with capture_logs() as logged:
        manifest = rec.finish()  # the CSV is closed twice (the second time quietly): neither raises
    assert [(e["file"], e["error"], e["effect"]) for e in _said(logged, "recorder_error")] == [
        (str(folder / "cycles.csv"), NO_SPACE, ENDS_EARLY)]
    assert spy.flushes == 1 and (manifest["cycles"], manifest["cycles_dropped"]) == (1, 0)
    assert manifest["recorder_errors"] == [{"file": "cycles.csv", "error": NO_SPACE}]
    assert manifest["complete"] is False


def test_a_frame_the_log_cannot_encode_is_dropped_and_said_once(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, argv=[]).start(threaded=False)
    too_long = [can.Message(arbitration_id=0x1_0000_0000 + k, is_extended_id=True, data=bytes(k + 2))
                for k in range(2)]  # an id beyond 29 bits: BLF cannot pack it
    with capture_logs() as logged:
        rec.write_message(_frame(0))
        rec.write_message(too_long[0])
        rec.write_message(too_long[1])
        rec.write_message(_frame(1))
        manifest = rec.finish()
    said = _said(logged, "recorder_error")
    assert len(said) == 1 and said[0]["file"] == str(folder / "frames.blf")
    assert said[0]["effect"] == "that frame is not in the log (and any other such frame: frames_dropped)"
    assert said[0]["error"].startswith("a frame could not be logged (error: ")
    assert said[0]["error"].endswith("; id 0x100000000, 2 bytes)")
    assert rec.bad_frames == 2 and (manifest["frames_logged"], manifest["frames_dropped"]) == (2, 2)
    assert manifest["recorder_errors"] == [{"file": "frames.blf", "error": said[0]["error"]}]
    assert manifest["complete"] is False
    assert [m.arbitration_id for m in _frames(folder / "frames.blf")] == [0x100, 0x101]  # the log goes on


def test_a_can_log_that_fills_after_a_bad_frame_counts_both(tmp_path, cfg):
    rec = TrialRecorder(tmp_path / "t", cfg, argv=[]).start(threaded=False)
    rec.write_message(can.Message(arbitration_id=0x1_0000_0000, is_extended_id=True, data=bytes(2)))
    rec._writer.file.close()
    rec._writer.file = NoSpace()  # the BLF writer writes a container to it once one is full
    good = 0
    while rec.frames_tally.error is None and good < 100_000:
        rec.write_message(_frame(good % 200))
        good += 1
    rec.write_message(_frame(0))
    manifest = rec.finish()
    assert rec.bad_frames == 1 and good > 1
    assert (manifest["frames_logged"], manifest["frames_dropped"]) == (0, 1 + good + 1)
    assert [e["file"] for e in manifest["recorder_errors"]] == ["frames.blf", "frames.blf"]
    assert manifest["recorder_errors"][1]["error"] == NO_SPACE


class BrokenConsole:
    """A logger whose every line fails (a console that went away)."""

    def warning(self, *args, **kw):
        raise BrokenPipeError(errno.EPIPE, "Broken pipe")


def test_a_broken_console_does_not_stop_the_recorder_counting(tmp_path, cfg, monkeypatch):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, argv=[]).start(threaded=False)
    _replace(rec, "_events", NoSpace())
    console = trial.log
    monkeypatch.setattr(trial, "log", BrokenConsole())
    rec.write_event({"event": "a"})
    rec.write_event({"event": "b"})
    assert rec.errors == [{"file": "events.jsonl", "error": NO_SPACE}] and rec.events_tally.dropped == 2
    monkeypatch.setattr(trial, "log", console)
    manifest = rec.finish()
    assert (manifest["events_dropped"], manifest["recorder_errors"]) == (2, rec.errors)


# ---------------------------------------------------------------------------
# the end: Parquet and MF4


def test_a_csv_that_gives_no_parquet_is_said_and_the_trial_keeps_its_csv(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, kind="sim", argv=[]).start(threaded=False)
    rec.write_row((1.5, *_record(1)[1:], 0.0))  # a cycle that is no whole number
    with capture_logs() as logged:
        manifest = rec.finish()
    said = _said(logged, "parquet_not_written")
    assert len(said) == 1 and said[0]["file"] == str(folder / "cycles.parquet")
    assert said[0]["effect"] == "hgs analyze and hgs replay read cycles.csv and write it"
    assert said[0]["log_level"] == "warning" and "expected whole numbers" in said[0]["error"]
    assert manifest["parquet_error"] == said[0]["error"] and manifest["cycles_parquet"] is None
    assert manifest["complete"] is True and not (folder / "cycles.parquet").exists()


def test_an_mf4_trial_is_converted_at_the_end(tmp_path, cfg):
    pytest.importorskip("asammdf")
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, can_log="mf4", argv=[]).start(threaded=False)
    rec.write_message(_frame(0))
    assert rec.manifest["frames"] == {"file": "frames.blf", "format": "blf", "requested_format": "mf4"}
    manifest = rec.finish()
    assert manifest["frames"] == {"file": "frames.mf4", "format": "mf4", "live_file": "frames.blf",
                                  "requested_format": "mf4"}
    assert [m.arbitration_id for m in _frames(folder / "frames.mf4")] == [0x100]


def test_an_mf4_that_cannot_be_written_leaves_the_blf(tmp_path, cfg, monkeypatch):
    def no_asammdf(src, dst):
        raise ModuleNotFoundError("No module named 'asammdf'")

    monkeypatch.setattr(trial, "convert_log", no_asammdf)
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, can_log="mf4", argv=[]).start(threaded=False)
    rec.write_message(_frame(0))
    manifest = rec.finish()
    assert manifest["frames"] == {"file": "frames.blf", "format": "blf", "requested_format": "mf4",
                                  "mf4_error": "ModuleNotFoundError: No module named 'asammdf'"}
    assert manifest["complete"] is True and [m.arbitration_id for m in _frames(folder / "frames.blf")] == [0x100]


def test_a_manifest_that_cannot_be_written_is_said_and_the_first_one_stays(tmp_path, cfg, monkeypatch):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, argv=[]).start(threaded=False)
    rec.write_row(_record(0) + (0.0, 0.0))

    def full(path, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(trial, "write_json_atomic", full)
    with capture_logs() as logged:
        manifest = rec.finish()  # not raised
    said = _said(logged, "manifest_not_written")
    assert [{k: e[k] for k in ("file", "error", "effect", "cycles", "cycles_dropped", "log_level")} for e in said] == [
        {"file": str(folder / "manifest.json"), "error": NO_SPACE, "cycles": 1, "cycles_dropped": 0,
         "effect": "the folder keeps the manifest of the trial's start (complete: false)", "log_level": "error"}]
    assert manifest["complete"] is True and _manifest(folder)["complete"] is False


def test_a_blf_trial_is_not_converted(tmp_path, cfg, monkeypatch):
    monkeypatch.setattr(trial, "convert_log", lambda src, dst: pytest.fail("converted"))
    manifest = TrialRecorder(tmp_path / "t", cfg, argv=[]).start(threaded=False).finish()
    assert manifest["frames"] == {"file": "frames.blf", "format": "blf", "requested_format": "blf"}


# ---------------------------------------------------------------------------
# the live path: the hooks put tuples on a queue, the writer thread writes and flushes them


def test_the_writer_thread_writes_what_the_hooks_put_and_flushes_while_the_run_goes_on(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, kind="run", argv=[], flush_interval_s=0.01).start()
    for k in range(3):  # the loop's frames: received ones marked here as received, sent ones as sent
        rec.on_cycle(_record(k), None, (k / 1000, 0.002, 0), [_frame(k, is_rx=False)], [_frame(10 + k, 24)])
    rec.on_final([_frame(99)])
    rec.on_event({"event": "tick", "cycle": 2})
    _wait_for(lambda: (rec.cycles, rec.frames, rec.events) == (3, 7, 1), "flush within its interval")
    manifest = rec.finish({"cycles": 3})
    rows = [format_row((*_record(k), k / 1000, 0.002)) for k in range(3)]
    assert _lines(folder / "cycles.csv") == [",".join(LIVE_COLUMNS) + "\n", *rows]
    assert _events(folder) == [{"event": "tick", "cycle": 2}]
    frames = [(m.arbitration_id, m.is_rx, m.is_fd) for m in _frames(folder / "frames.blf")]
    assert frames == [(0x100, True, False), (0x10A, False, True), (0x101, True, False), (0x10B, False, True),
                      (0x102, True, False), (0x10C, False, True), (0x100 + 99, False, False)]
    assert (manifest["cycles"], manifest["frames_logged"], manifest["events_logged"]) == (3, 7, 1)
    assert manifest["complete"] is True


def test_the_writer_thread_does_not_flush_before_its_interval(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, kind="run", argv=[], flush_interval_s=3600).start()
    spy = _replace(rec, "_events", Spy(open(folder / "events.jsonl", "w"), marker='"second"'))
    for k in range(3):
        rec.on_cycle(_record(k), None, (0.0, 0.0, 0), [_frame(k)], [])
    rec.on_event({"event": "first"})
    rec.on_event({"event": "second"})  # written after the writer decided whether to flush after "first"
    assert spy.arrived.wait(10.0), "the writer thread did not write the events"
    assert (rec.cycles, rec.frames, rec.events, spy.flushes) == (0, 0, 0, 0)
    assert (rec.cycles_tally.pending, rec.frames_tally.pending, rec.events_tally.pending) == (3, 3, 2)
    manifest = rec.finish()  # the last flush
    assert (manifest["cycles"], manifest["frames_logged"], manifest["events_logged"]) == (3, 3, 2)
    assert spy.flushes == 1 and manifest["complete"] is True
    assert [e["event"] for e in _events(folder)] == ["first", "second"]
    rows = [format_row((*_record(k), 0.0, 0.0)) for k in range(3)]
    assert _lines(folder / "cycles.csv") == [",".join(LIVE_COLUMNS) + "\n", *rows]


def test_a_live_recorder_keeps_the_runs_log_events_until_it_finishes(tmp_path, cfg):
    folder = tmp_path / "t"
    logs.configure(stream=io.StringIO())
    try:
        quiet = TrialRecorder(tmp_path / "sync", cfg, argv=[]).start(threaded=False)
        rec = TrialRecorder(folder, cfg, argv=[]).start()
        assert rec.on_event in logs._sinks and quiet.on_event not in logs._sinks
        assert quiet._thread is None and (rec._thread.name, rec._thread.daemon) == ("hgs-recorder", True)
        logs.get_logger("hgs.test").info("trial_mark", mark=3)
        rec.finish()
        quiet.finish()
        assert rec.on_event not in logs._sinks
    finally:
        structlog.reset_defaults()
    [mark] = _events(folder)
    assert (mark["event"], mark["mark"], mark["level"]) == ("trial_mark", 3, "info")
    assert _events(tmp_path / "sync") == []


def test_a_writer_thread_that_fails_gives_every_file_up_and_counts_the_rest(tmp_path, cfg):
    folder = tmp_path / "t"
    rec = TrialRecorder(folder, cfg, kind="run", argv=[], flush_interval_s=3600).start()
    _replace(rec, "_events", NoSpace())
    try:
        (*42,)  # type: ignore[misc]
    except TypeError as e:
        not_a_record = str(e)
    with capture_logs() as logged:
        rec.on_event({"event": "a"})  # the events file is given up first
        rec.on_cycle(_record(0), None, (0.0, 0.0, 0), [_frame(0)], [_frame(1)])
        rec.on_cycle(42, None, (0.0, 0.0, 0), [_frame(2)], [])  # no record: the writer thread fails
        rec.on_cycle(_record(1), None, (0.0, 0.0, 0), [_frame(3)], [_frame(4), _frame(5)])
        rec.on_cycle(_record(2), None, (0.0, 0.0, 0), [], [])
        rec.on_final([_frame(6)])
        rec.on_event({"event": "b"})
        manifest = rec.finish()
    assert [(os.path.basename(e["file"]), e["error"], e["effect"]) for e in _said(logged, "recorder_error")] == [
        ("events.jsonl", NO_SPACE, GIVEN_UP), ("cycles.csv", not_a_record, GIVEN_UP),
        ("frames.blf", not_a_record, GIVEN_UP)]
    assert manifest["recorder_errors"] == [{"file": "events.jsonl", "error": NO_SPACE},
                                           {"file": "cycles.csv", "error": not_a_record},
                                           {"file": "frames.blf", "error": not_a_record}]
    assert (manifest["cycles"], manifest["frames_logged"], manifest["events_logged"]) == (0, 0, 0)
    assert (manifest["cycles_dropped"], manifest["frames_dropped"], manifest["events_dropped"]) == (3, 7, 2)
    assert manifest["complete"] is False
    assert (folder / "cycles.csv").read_text() == ",".join(LIVE_COLUMNS) + "\n"


# ---------------------------------------------------------------------------
# a lock-step simulation written as a trial


def _simulation(records: int = 3) -> SimpleNamespace:
    """A ``simulate(..., keep_frames=True)`` result: frames (times from the start), events per cycle,
    records and the true offsets (one fewer than the records: the last row has none)."""
    frames = [can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(8), timestamp=0.0, is_rx=True),
              can.Message(arbitration_id=0x200, is_extended_id=False, data=bytes(range(24)), timestamp=1 / 120,
                          is_rx=False),
              can.Message(arbitration_id=UDP_VEHICLE_ID, is_extended_id=True, data=bytes(12), timestamp=0.02)]
    events = [(0, [("state_changed", {"to": "ACTIVE"})]), (2, [("trial_mark", {"mark": 1}), ("lane", {})])]
    return SimpleNamespace(frames=frames, events=events, records=[_record(k) for k in range(records)],
                           true_offsets=[0.25 * (k + 1) for k in range(records - 1)])


def test_a_simulation_is_written_as_a_trial(tmp_path, cfg):
    folder = tmp_path / "sim"
    result = _simulation()
    manifest = record_sim(folder, cfg, None, result, ids={"participant": "p1"}, argv=["hgs", "sim"],
                          extra={"condition": "hg"}, summary={"cycles": 3}, start_time=1_700_000_000.1239)
    t0 = manifest["sim_start_timestamp"]
    assert t0 == pytest.approx(1_700_000_000.123, abs=1e-7)  # BLF keeps the start to the millisecond
    assert manifest["kind"] == "sim" and manifest["columns"] == list(SIM_COLUMNS)
    assert manifest["ids"] == {"participant": "p1", "condition": None, "trial": None}
    assert manifest["command_line"] == ["hgs", "sim"] and manifest["condition"] == "hg"
    assert manifest["summary"] == {"cycles": 3} and manifest["frames"]["file"] == "frames.blf"
    assert (manifest["cycles"], manifest["frames_logged"], manifest["events_logged"]) == (3, 3, 3)
    assert manifest["complete"] is True and _manifest(folder) == json.loads(json.dumps(jsonable(manifest)))
    rows = [format_row((*_record(0), 0.25)), format_row((*_record(1), 0.5)), format_row((*_record(2), math.nan))]
    assert _lines(folder / "cycles.csv") == [",".join(SIM_COLUMNS) + "\n", *rows]
    assert rows[-1].endswith(",\n")  # no true offset: an empty cell
    period = cfg.period_s
    assert _events(folder) == [
        event_record("state_changed", cycle_fields(0, period, {"to": "ACTIVE"}), at=t0),
        event_record("trial_mark", cycle_fields(2, period, {"mark": 1}), at=t0 + 2 * period),
        event_record("lane", cycle_fields(2, period, {}), at=t0 + 2 * period)]
    frames = _frames(folder / "frames.blf")
    assert [(m.arbitration_id, m.is_extended_id, m.is_rx, m.is_fd, len(m.data)) for m in frames] == [
        (0x100, False, True, False, 8), (0x200, False, False, True, 24), (UDP_VEHICLE_ID, True, True, True, 12)]
    assert [m.timestamp for m in frames] == pytest.approx([t0, t0 + 1 / 120, t0 + 0.02], abs=1e-5)
    assert frames[1].bitrate_switch and frames[0].channel != frames[2].channel


def test_a_simulations_events_are_the_steps_not_the_consoles(tmp_path, cfg):
    result = _simulation()
    result.frames.append(can.Message(arbitration_id=0x1_0000_0000, is_extended_id=True, data=bytes(2)))
    logs.configure(stream=io.StringIO())
    try:
        manifest = record_sim(tmp_path / "sim", cfg, None, result, argv=[], start_time=1_700_000_000.0)
    finally:
        structlog.reset_defaults()
    assert [e["event"] for e in _events(tmp_path / "sim")] == ["state_changed", "trial_mark", "lane"]
    assert manifest["frames_dropped"] == 1 and manifest["recorder_errors"][0]["file"] == "frames.blf"


def test_a_simulated_frame_is_logged_with_its_own_dlc(tmp_path, cfg):
    short = SimpleNamespace(arbitration_id=0x300, is_extended_id=False, data=bytes(range(8)), dlc=6, timestamp=0.0,
                            is_rx=True)  # a frame whose DLC says fewer bytes than its buffer holds
    result = SimpleNamespace(frames=[short], events=[], records=[], true_offsets=[])
    record_sim(tmp_path / "sim", cfg, None, result, argv=[], start_time=1_700_000_000.0)
    [frame] = _frames(tmp_path / "sim" / "frames.blf")
    assert (frame.arbitration_id, frame.dlc, bytes(frame.data)) == (0x300, 6, bytes(range(6)))


def test_a_simulation_without_a_start_time_starts_now(tmp_path, cfg):
    before = time.time()
    manifest = record_sim(tmp_path / "sim", cfg, None, _simulation(1), can_log="asc", argv=[])
    after = time.time()
    assert int(before * 1000) / 1000 <= manifest["sim_start_timestamp"] <= after
    assert manifest["sim_start_timestamp"] * 1000 == pytest.approx(round(manifest["sim_start_timestamp"] * 1000))
    assert manifest["frames"]["file"] == "frames.asc" and manifest["command_line"] == []
    assert len(_frames(tmp_path / "sim" / "frames.asc")) == 3
