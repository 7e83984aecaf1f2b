"""A process that dies leaves a trace, and the trial it was writing says so when next read.

The shells (``hgs run``, ``hgs sim``, ``hgs replay``) run inside :class:`CrashTrace`:
Python's :mod:`faulthandler` writes the traceback of every thread into the trial folder's
``crash-trace.txt`` when the process receives a fatal signal (SIGSEGV, SIGFPE, SIGABRT,
SIGBUS, SIGILL), or to standard error when there is no folder. A run that ends normally
leaves no trace file behind (an empty one is removed).

A trial folder is *dead* when its trace file holds a trace: the process died writing it
(its manifest then says ``complete: false``, as the recorder left it). :func:`notice_death`
is what a reader (``hgs analyze``, ``hgs replay``) calls: it returns the one line to show
and records the finding in the manifest under ``died`` (once), so the folder tells anyone
who opens it later.
"""

from __future__ import annotations

import datetime as _dt
import faulthandler
import json
import sys
from pathlib import Path
from typing import IO

from ..files import file_text

__all__ = ["CRASH_TRACE", "CrashTrace", "death_line", "notice_death", "trace_to_stderr"]

CRASH_TRACE = "crash-trace.txt"
"""The trace file of a trial folder (the manifest's ``crash_trace`` names it too)."""

_MAX_FATAL_LINE = 200  # characters of the trace's first line that a report quotes


def trace_to_stderr() -> None:
    """faulthandler into standard error (the process's own, where ``sys.stderr`` is replaced by
    something without a file descriptor, as under a test runner's capture)."""
    for stream in (sys.stderr, sys.__stderr__):
        if stream is None:  # no standard error at all
            continue
        try:
            faulthandler.enable(file=stream, all_threads=True)
            return
        except (AttributeError, ValueError, OSError):  # io.UnsupportedOperation is both
            continue


class CrashTrace:
    """Route :mod:`faulthandler` into ``folder/crash-trace.txt`` (or stderr) while it is entered.

    On exit faulthandler writes to standard error again, an empty trace file is removed, and
    so is the folder when this made it and nothing else was written there."""

    def __init__(self, folder: str | Path | None):
        self.folder = Path(folder) if folder is not None else None
        self.path = self.folder / CRASH_TRACE if self.folder is not None else None
        self._file: IO[str] | None = None
        self._made_folder = False

    def __enter__(self) -> "CrashTrace":
        if self.folder is None or self.path is None:
            trace_to_stderr()
            return self
        self._made_folder = not self.folder.exists()
        self.folder.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w")
        faulthandler.enable(file=self._file, all_threads=True)
        return self

    def __exit__(self, *exc) -> None:
        trace_to_stderr()
        if self._file is None or self.path is None:
            return
        self._file.close()
        self._file = None
        try:
            if self.path.stat().st_size == 0:
                self.path.unlink()
            if self._made_folder and self.folder is not None and not any(self.folder.iterdir()):
                self.folder.rmdir()  # nothing was written beside the trace: leave no empty folder
        except OSError:
            pass


def _trace_of(folder: Path) -> tuple[Path, str] | None:
    """(trace file, its first line) when the folder holds a non-empty trace."""
    path = folder / CRASH_TRACE
    try:
        with open(path, errors="replace") as f:
            first = f.readline(_MAX_FATAL_LINE).strip()
    except OSError:
        return None
    return (path, first) if first else None


def _said(folder: str | Path, path: Path, first: str) -> str:
    return f"{folder}: the process writing this trial died ({first}); its trace is in {path}"


def death_line(folder: str | Path) -> str | None:
    """One line saying the process writing ``folder`` died, naming the trace file; None if it did not."""
    found = _trace_of(Path(folder))
    return _said(folder, *found) if found is not None else None


def notice_death(folder: str | Path) -> str | None:
    """:func:`death_line`, and the death recorded in the folder's manifest (``died``) if it is not yet.

    The manifest is rewritten atomically; a folder that cannot be written is only reported."""
    found = _trace_of(Path(folder))
    if found is None:
        return None
    line = _said(folder, *found)
    man_path = Path(folder) / "manifest.json"
    try:
        manifest = json.loads(file_text(man_path))
    except (OSError, ValueError):
        return line
    if not isinstance(manifest, dict) or manifest.get("died"):
        return line
    manifest["complete"] = False
    manifest["died"] = {"trace_file": CRASH_TRACE, "fatal": found[1],
                        "noticed_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    from .recorder import write_json_atomic  # here: the recorder's module is heavy to import

    try:
        write_json_atomic(man_path, manifest)
    except OSError:
        pass
    return line
