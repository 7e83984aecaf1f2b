"""The trial recorder: the live path of a recording (the loop's hooks, the writer thread, each
file's tally of what was written and what was lost) and the simulated trial written at once.

:class:`TrialRecorder` writes a trial folder (its files: :mod:`hgs_runtime.recording.recorder`).
Live, the 120 Hz loop's ``on_cycle`` hook only puts a tuple on a ``queue.SimpleQueue``; a writer
thread formats and writes the frames and rows and flushes every file at least every
``flush_interval_s`` (0.5 s), so a SIGKILL loses at most the last flush interval. A full disk
stops the recording, never the run: each file is given up once, said as it happens, and the
manifest counts what was written and what was dropped. :func:`record_sim` writes a lock-step
simulation as a trial folder through the same recorder.
"""

from __future__ import annotations

import json
import math
import queue
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import can

from .. import __version__
from ..configuration.startup import Sources, sources_of
from ..logs import add_sink, cycle_fields, event_record, get_logger, remove_sink
from .recorder import (CAN_LOG_FORMATS, EVENTS_FILE, FRAMES_STEM, LIVE_COLUMNS, SIM_COLUMNS, utc_now, convert_log,
                       csv_to_parquet, file_hashes, format_row, git_commit, jsonable, log_flags, mark_for_log,
                       open_can_writer, write_config_yaml, write_json_atomic)

log = get_logger("hgs.record")
GIVEN_UP = "not written from now on; the run goes on"  # a file the recorder gave up
_STOP = object()


@dataclass
class FileTally:
    """What became of the items (cycle rows, frames, events) given to one file of a trial:
    ``written`` (flushed to the OS), ``pending`` (given to it since its last flush), ``dropped``
    (never written, or not known to be: lost with a write or flush that failed); ``error``: the
    OSError for which the recorder gave the file up (nothing is written to it from then on)."""

    file: str
    written: int = 0
    pending: int = 0
    dropped: int = 0
    error: str | None = None

    def flushed(self) -> None:
        self.written += self.pending
        self.pending = 0

    def given_up(self, error: BaseException) -> None:
        self.dropped += self.pending
        self.pending = 0
        self.error = str(error) or type(error).__name__


class TrialRecorder:
    """Writes one trial folder; live (``on_cycle`` hook + writer thread) or all at once.

    Live use::

        rec = TrialRecorder(folder, cfg, kind="run", ids=..., argv=sys.argv).start()
        loop = LiveLoop(..., on_cycle=rec.on_cycle); loop.on_final = rec.on_final
        summary = loop.run(...)
        rec.finish(summary)

    ``on_cycle`` never does I/O: it puts ``(record, lateness, compute, received, sent)``
    on a SimpleQueue that the writer thread drains.

    A file that cannot be written (a full disk: ENOSPC) is given up once, said as it happens
    (a ``recorder_error`` warning: the file, the error), and everything meant for it from then
    on is counted as dropped; the run and the other files go on. :meth:`finish` never raises for
    an OSError: its manifest says what was written and what was dropped, with ``complete: false``
    when anything was (:meth:`outcome`).
    """

    def __init__(self, folder: str | Path, cfg, *, kind: str = "run", can_log: str = "blf",
                 ids: Mapping[str, str | None] | None = None, argv: Sequence[str] | None = None,
                 columns: Sequence[str] | None = None, flush_interval_s: float = 0.5,
                 extra: Mapping[str, Any] | None = None, sources: Sources | None = None):
        if can_log not in CAN_LOG_FORMATS:
            raise ValueError(f"--can-log: expected one of {', '.join(CAN_LOG_FORMATS)}, got {can_log!r}")
        self.folder = Path(folder)
        self.cfg = cfg
        self.kind = kind
        # the files the trial's start-up read (None: those of cfg, resolved again)
        self.sources = sources if sources is not None else sources_of(cfg, simulated=kind == "sim")
        self.can_log = can_log
        self.live_format = "blf" if can_log == "mf4" else can_log
        self.ids = {k: (str(v) if v is not None else None) for k, v in (ids or {}).items()}
        self.argv = list(argv if argv is not None else sys.argv)
        self.columns = tuple(columns or (LIVE_COLUMNS if kind == "run" else SIM_COLUMNS))
        self.flush_interval = flush_interval_s
        self.extra = dict(extra or {})
        self.frames_path = self.folder / f"{FRAMES_STEM}.{self.live_format}"
        self.csv_path = self.folder / "cycles.csv"
        self.manifest_path = self.folder / "manifest.json"
        self.events_path = self.folder / EVENTS_FILE
        # the files and the CAN log writer: opened by start()
        self._events: Any = None
        self.manifest: dict = {}
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._writer: Any = None
        self._flush_writer: Any = None
        self._csv: Any = None
        self._rows: list[str] = []
        self.cycles_tally = FileTally(self.csv_path.name)
        self.frames_tally = FileTally(self.frames_path.name)
        self.events_tally = FileTally(self.events_path.name)
        self.errors: list[dict[str, str]] = []  # every error of the recorder, as the manifest lists them
        self.bad_frames = 0  # frames the CAN log writer could not encode (dropped)
        self._finished = False

    @property
    def cycles(self) -> int:
        """Cycle rows written (flushed) so far."""
        return self.cycles_tally.written

    @property
    def frames(self) -> int:
        """Frames written (flushed) to the CAN log so far."""
        return self.frames_tally.written

    @property
    def events(self) -> int:
        """Events written (flushed) to ``events.jsonl`` so far."""
        return self.events_tally.written

    # -- set-up ---------------------------------------------------------------------
    def start(self, threaded: bool = True) -> "TrialRecorder":
        self.folder.mkdir(parents=True, exist_ok=True)
        write_config_yaml(self.folder, self.cfg)
        self.manifest = {
            "format": "hgs-trial/1",
            "kind": self.kind,
            "ids": {k: self.ids.get(k) for k in ("participant", "condition", "trial")},
            "start_utc": utc_now(),
            "stop_utc": None,
            "host": socket.gethostname(),
            "command_line": self.argv,
            "package_version": __version__,
            "git_commit": git_commit(),
            "python": sys.version.split()[0],
            "python_can": can.__version__,
            "rate_hz": self.cfg.rate_hz,
            "config_source": self.cfg.source,
            "files": file_hashes(self.sources),
            "frames": {"file": self.frames_path.name, "format": self.live_format,
                       "requested_format": self.can_log},
            "cycles_file": self.csv_path.name,
            "events_file": self.events_path.name,
            "columns": list(self.columns),
            "complete": False,
            **self.extra,
            "config": self.cfg.to_dict(),
        }
        write_json_atomic(self.manifest_path, self.manifest)
        self._writer, self._flush_writer = open_can_writer(self.frames_path, self.live_format,
                                                           channel=str(self.cfg.bus.channel))
        self._csv = open(self.csv_path, "w", newline="", buffering=1 << 20)
        self._csv.write(",".join(self.columns) + "\n")
        self._csv.flush()
        self._events = open(self.events_path, "w", buffering=1 << 16)
        if threaded:
            self._thread = threading.Thread(target=self._run, name="hgs-recorder", daemon=True)
            self._thread.start()
            add_sink(self.on_event)
        return self

    def note(self, **fields) -> None:
        """Add entries to the manifest (written at :meth:`finish`)."""
        self.manifest.update(fields)

    # -- the hooks (loop thread: no I/O) ---------------------------------------------
    def on_cycle(self, record, outputs, timing, received, sent) -> None:
        self._q.put((record, timing[0], timing[1], received, sent))

    def on_final(self, sent) -> None:
        self._q.put((None, 0.0, 0.0, (), sent))

    def on_event(self, event: dict) -> None:
        """A log event (any thread; no I/O): written to ``events.jsonl`` by the writer thread."""
        self._q.put(event)

    # -- writer thread ------------------------------------------------------------------
    def _run(self) -> None:
        q = self._q
        get = q.get
        last = time.monotonic()
        interval = self.flush_interval
        try:
            while True:
                try:
                    item = get(timeout=min(0.1, interval))
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    self._write_item(item)
                now = time.monotonic()
                if now - last >= interval:
                    self._flush()
                    last = now
        except BaseException as e:  # never let the recorder take the loop down
            self._stopped_writing(e)
            return
        self._flush()

    def _stopped_writing(self, error: BaseException) -> None:
        """The writer thread failed on something other than a file's OSError: every file is given
        up, and the queue is drained (so that it does not grow without bound), counting the drops."""
        for tally in (self.cycles_tally, self.frames_tally, self.events_tally):
            if tally.error is None:
                self._give_up(tally, error)
        while True:
            item = self._q.get()
            if item is _STOP:
                return
            self._count_dropped(item)

    def _count_dropped(self, item) -> None:
        if isinstance(item, dict):
            self.events_tally.dropped += 1
            return
        rec, _lateness, _compute, received, sent = item
        self.frames_tally.dropped += len(received) + len(sent)
        self.cycles_tally.dropped += rec is not None

    def _write_item(self, item) -> None:
        if isinstance(item, dict):
            self.write_event(item)
            return
        rec, lateness, compute, received, sent = item
        for msgs, rx in ((received, True), (sent, False)):
            for m in msgs:
                m.is_rx = rx
                mark_for_log(m)
                self._log_frame(m)
        if rec is not None:
            self._add_row(format_row((*rec, lateness, compute)))

    def _add_row(self, row: str) -> None:
        tally = self.cycles_tally
        if tally.error is not None:
            tally.dropped += 1
            return
        self._rows.append(row)
        tally.pending += 1

    def write_row(self, values: Sequence) -> None:
        """A row for the synchronous use (``hgs sim``)."""
        self._add_row(format_row(values))
        if len(self._rows) >= 4096:
            self._attempt(self.cycles_tally, self._write_rows)

    def _write_rows(self) -> None:
        rows, self._rows = self._rows, []  # gone either way: written, or counted as dropped
        self._csv.write("".join(rows))

    def write_event(self, event: Mapping) -> None:
        """An event's record (:func:`hgs_runtime.logs.event_record`) as a line of ``events.jsonl``
        (the writer thread's, or the synchronous use's)."""
        tally = self.events_tally
        if tally.error is not None:
            tally.dropped += 1
            return
        line = json.dumps(jsonable(dict(event))) + "\n"
        try:
            self._events.write(line)
        except OSError as e:
            tally.dropped += 1
            self._give_up(tally, e)
            return
        tally.pending += 1

    def write_message(self, msg: can.Message) -> None:
        mark_for_log(msg)
        self._log_frame(msg)

    def _log_frame(self, msg: can.Message) -> None:
        """One frame to the CAN log (flags already set): a frame the writer cannot encode is
        dropped (said once), an OSError gives the log up."""
        tally = self.frames_tally
        if tally.error is not None:
            tally.dropped += 1
            return
        try:
            self._writer.on_message_received(msg)
        except OSError as e:
            tally.dropped += 1
            self._give_up(tally, e)
            return
        except (struct.error, ValueError, TypeError, OverflowError) as e:
            tally.dropped += 1
            self._bad_frame(msg, e)
            return
        tally.pending += 1

    def _bad_frame(self, msg: can.Message, error: BaseException) -> None:
        self.bad_frames += 1
        if self.bad_frames == 1:
            self._error(self.frames_tally.file, f"a frame could not be logged ({type(error).__name__}: {error}; "
                                                f"id {msg.arbitration_id:#x}, {len(msg.data)} bytes)",
                        effect="that frame is not in the log (and any other such frame: frames_dropped)")

    def _flush(self) -> None:
        def flush_csv() -> None:
            if self._rows:
                self._write_rows()
            self._csv.flush()

        self._flush_file(self.cycles_tally, flush_csv)
        self._flush_file(self.events_tally, self._events.flush)
        self._flush_file(self.frames_tally, self._flush_writer)

    def _flush_file(self, tally: FileTally, flush) -> None:
        if self._attempt(tally, flush):
            tally.flushed()

    def _attempt(self, tally: FileTally, action, effect: str = GIVEN_UP) -> bool:
        """``action()``, a write, flush or close of ``tally``'s file, unless the file was given up;
        an OSError gives it up. Whether it was done."""
        if tally.error is not None:
            return False
        try:
            action()
        except OSError as e:
            self._give_up(tally, e, effect)
            return False
        return True

    def _give_up(self, tally: FileTally, error: BaseException, effect: str = GIVEN_UP) -> None:
        """``tally``'s file is not written from now on; said once, as it happens."""
        tally.given_up(error)
        self._error(tally.file, str(tally.error), effect)

    def _error(self, file: str, error: str, effect: str) -> None:
        """An error of the recorder: kept for the manifest, and a warning line and event now."""
        self.errors.append({"file": file, "error": error})
        try:
            log.warning("recorder_error", file=str(self.folder / file), error=error, effect=effect)
        except Exception:  # noqa: BLE001 - a broken console must not stop the recorder counting
            pass

    # -- the end -----------------------------------------------------------------------
    def finish(self, summary: Mapping | None = None, **fields) -> dict:
        """Stop the writer thread, close the files, write Parquet (and MF4), finish the manifest.

        An OSError on the way is recorded, never raised; a manifest that cannot be written is said
        on the console (the folder keeps the first one, ``complete: false``)."""
        if self._finished:
            return self.manifest
        self._finished = True
        remove_sink(self.on_event)
        if self._thread is not None:
            self._q.put(_STOP)
            self._thread.join()
        else:
            self._flush()
        self._close_files()
        parquet = self._write_parquet()
        if self.can_log == "mf4":
            self._convert_mf4()
        outcome = self.outcome()
        if not outcome["complete"]:
            self._say_incomplete(outcome)
        self.manifest.update({"stop_utc": utc_now(), **outcome, "cycles_parquet": parquet})
        if summary is not None:
            self.manifest["summary"] = dict(summary)
        self.manifest.update(fields)
        # keep the bulky config last
        cfg = self.manifest.pop("config")
        self.manifest["config"] = cfg
        self._write_manifest()
        return self.manifest

    def _close_files(self) -> None:
        """The CAN log (its header finalised), the CSV and the events file closed; a file given up
        is closed without a word (its buffer is lost, and counted)."""
        writer = self._writer
        self._close_file(self.frames_tally, writer.stop)
        self._close_file(self.cycles_tally, self._csv.close)
        self._close_file(self.events_tally, self._events.close)
        for f in (writer.file, self._csv, self._events):
            try:
                f.close()
            except (OSError, ValueError):  # a file given up: already said
                pass

    def _close_file(self, tally: FileTally, close) -> None:
        if self._attempt(tally, close, effect="the file may end early (its last write or header is missing)"):
            tally.flushed()

    def _write_parquet(self) -> str | None:
        try:
            return csv_to_parquet(self.csv_path).name
        except Exception as e:  # noqa: BLE001 - the CSV is the record; analyze and replay regenerate it
            self.manifest["parquet_error"] = str(e)
            log.warning("parquet_not_written", file=str(self.folder / "cycles.parquet"), error=str(e),
                        effect="hgs analyze and hgs replay read cycles.csv and write it")
            return None

    def _convert_mf4(self) -> None:
        mf4 = self.folder / f"{FRAMES_STEM}.mf4"
        try:
            convert_log(self.frames_path, mf4)
            self.manifest["frames"] = {"file": mf4.name, "format": "mf4",
                                       "live_file": self.frames_path.name, "requested_format": "mf4"}
        except Exception as e:  # noqa: BLE001 - asammdf missing, ...
            self.manifest["frames"]["mf4_error"] = f"{type(e).__name__}: {e}"

    def outcome(self) -> dict:
        """The manifest's account of the recording: cycles, frames and events written (flushed) and
        dropped (whatever was not known to be written), the recorder's errors, and ``complete``:
        nothing dropped and no error."""
        c, f, e = self.cycles_tally, self.frames_tally, self.events_tally
        dropped = {"cycles_dropped": c.dropped + c.pending, "frames_dropped": f.dropped + f.pending,
                   "events_dropped": e.dropped + e.pending}
        return {"cycles": c.written, "frames_logged": f.written, "events_logged": e.written, **dropped,
                "recorder_errors": list(self.errors), "complete": not self.errors and not any(dropped.values())}

    def _say_incomplete(self, outcome: Mapping) -> None:
        log.warning("trial_incomplete", folder=str(self.folder), cycles_dropped=outcome["cycles_dropped"],
                    frames_dropped=outcome["frames_dropped"], events_dropped=outcome["events_dropped"],
                    recorder_errors=len(outcome["recorder_errors"]))

    def _write_manifest(self) -> None:
        try:
            write_json_atomic(self.manifest_path, self.manifest)
        except OSError as e:
            log.error("manifest_not_written", file=str(self.manifest_path), error=str(e),
                      effect="the folder keeps the manifest of the trial's start (complete: false)",
                      cycles=self.manifest.get("cycles"), cycles_dropped=self.manifest.get("cycles_dropped"))


def record_sim(folder: str | Path, cfg, params, result, *, can_log: str = "blf", ids=None, argv=None,
               extra: Mapping | None = None, summary: Mapping | None = None,
               start_time: float | None = None, sources: Sources | None = None) -> dict:
    """Write a lock-step simulation (``simulate(..., keep_frames=True)``) as a trial folder.

    Frame timestamps are ``start_time + t`` (wall-clock start of the trial); the node's
    frames are logged as received (``is_rx=True``), the runtime's as sent. The step's events
    (``result.events``) are written to ``events.jsonl`` as a live run writes them, each with
    its cycle, ``t_s`` and the timestamp ``start_time + t_s``.
    """
    rec = TrialRecorder(folder, cfg, kind="sim", can_log=can_log, ids=ids, argv=argv, extra=extra, sources=sources)
    rec.start(threaded=False)
    t0 = time.time() if start_time is None else start_time
    t0 = int(t0 * 1000) / 1000  # BLF keeps the start to the millisecond
    Message = can.Message
    write = rec._log_frame
    for f in result.frames:
        channel, fd = log_flags(f.arbitration_id, f.is_extended_id, f.data)
        write(Message(timestamp=t0 + f.timestamp, arbitration_id=f.arbitration_id, is_extended_id=f.is_extended_id,
                      data=f.data, dlc=f.dlc, is_rx=f.is_rx, is_fd=fd, bitrate_switch=fd, channel=channel))
    period = cfg.period_s
    for k, events in result.events:
        for name, fields in events:
            rec.write_event(event_record(name, cycle_fields(k, period, fields), at=t0 + k * period))
    offs = result.true_offsets
    for i, r in enumerate(result.records):
        rec.write_row((*r, offs[i] if i < len(offs) else math.nan))
    return rec.finish(summary, sim_start_timestamp=t0)
