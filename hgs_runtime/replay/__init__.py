"""Replay of CAN logs through the control step, and real-time playback onto a bus.

One module per job:

==============  ======================================================================
``logfiles``    reading a log: :func:`read_log` (BLF, ASC, candump ``.log``, MF4), errors
``blf``         the replay's own BLF parser (:func:`read_blf`), read up to any damage
``logdata``     :class:`LogData` (frames, directions, time stamps, damage), :class:`LogError`
``layout``      what the replay reads from the step's parameters, in one place
``cycles``      the frames cut into control cycles (:func:`reconstruct`, :class:`Cycles`)
``engine``      :func:`replay`: the cycles through the step, compared with the recording
``audit``       the checker's rules over the recorded command frames (``--check``)
``summary``     the report (log damage, time stamps, IDs, faults, config), as JSON too
``output``      the recomputed ``cycles.csv`` and ``replay.json``
``play``        :func:`play`: the log onto a bus on its own schedule
``source``      a trial folder or a log file, its recorded config, file-hash warnings
==============  ======================================================================

``hgs replay`` itself is :mod:`hgs_runtime.cli.replay`.

May import: ``core``, ``protocol``, ``configuration``, ``recording``, ``files``, ``progress``, ``logs``.
"""

from __future__ import annotations

from .audit import Audit, audit
from .blf import read_blf
from .cycles import Cycles, reconstruct
from .logdata import LogData, LogError
from .logfiles import LOG_KINDS, read_log
from .output import write_outputs, write_records_csv
from .play import frames_to_play, play
from .summary import BACKWARDS_TOL_S, JUMP_S, ConfigMismatch, add_config_report, report_json
from .engine import ReplayResult, replay
from .source import ReplaySource, hash_warnings, load_replay_config, load_trial_config, resolve_source

__all__ = [
    "Audit", "audit", "BACKWARDS_TOL_S", "JUMP_S", "LOG_KINDS", "ConfigMismatch", "Cycles", "LogData", "LogError", "ReplayResult",
    "ReplaySource", "add_config_report", "frames_to_play", "hash_warnings", "load_replay_config",
    "load_trial_config", "play", "read_blf", "read_log", "reconstruct", "replay", "report_json",
    "resolve_source", "write_outputs", "write_records_csv",
]
