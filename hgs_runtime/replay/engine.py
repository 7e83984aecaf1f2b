"""The replay proper: the log's cycles through the control step, and the recomputed
command frames compared with the recorded ones: every command message, the torque command
and the further ones of a unit that has them (``protocol.command_extra``, e.g. SensoDrive's
mode request beside its torque), each counted and reported on its own.

The step gets what it got live: the received frames of each cycle, the cycle index and
time ``k · period``, the missed and late cycles and failed sends as the status frames
tell them (a failed command send only after a cycle whose step sent one: command messages
with a period of several cycles are not due in the others), and the shutdown request of a
run stopped with Ctrl-C/SIGTERM (not on the bus: the trial manifest's
``shutdown_after_cycle`` supplies it).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass

from ..core.step import CycleInputs, initial_state, step
from .cycles import Cycles, cut_cycles
from .layout import ReplayLayout, layout_of
from .logdata import LogData
from .nogc import gc_paused
from .summary import add_integrity_report, add_step_report, fault_name, log_report, state_name


@dataclass
class ReplayResult:
    records: list
    commands: list  # recomputed command payloads
    recorded_torque: list  # torque of the recorded command (NaN where none)
    report: dict


class _MessageComparison:
    """One command message's recorded frames against the recomputed ones."""

    def __init__(self, frame_id: int) -> None:
        self.frame_id = frame_id
        self.compared = 0
        self.differing = 0
        self.first: dict | None = None

    def summary(self) -> dict:
        return {"id": f"0x{self.frame_id:X}", "compared": self.compared, "differing": self.differing,
                "identical": self.compared > 0 and self.differing == 0, "first_divergence": self.first}


class _Comparison:
    """The recorded commands against the recomputed ones, every command message: counts per
    message, the cycles in which any differs, the largest torque difference and the first
    cycle where they differ."""

    def __init__(self, lay: ReplayLayout, cyc: Cycles) -> None:
        self.lay = lay
        self.cyc = cyc
        self.differ = 0  # cycles in which a command message differs
        self.max_diff = 0.0
        self.first: dict | None = None
        self._first_j = -1
        self._last_j = -1
        self.command = _MessageComparison(lay.command_id)
        self.extras = [_MessageComparison(fid) for fid in lay.extra_ids]

    def differs(self, j: int, k: int, recorded: bytes, out, rec) -> float:
        """Note cycle ``j``'s differing command; returns the recorded torque (NaN if unreadable)."""
        tr = self._recorded_torque(recorded)
        d = abs(tr - out.torque) if tr == tr else math.inf
        if d > self.max_diff:
            self.max_diff = d
        self._note(j, k, self.command, self.lay.command_name, recorded, out.command, out, rec)
        return tr

    def compare_extras(self, j: int, k: int, recorded: tuple, out, rec) -> None:
        """Cycle ``j``'s further command messages (``recorded``: their payloads, None where the
        log has none) against the recomputed ones (``out.extra``)."""
        for m, name, rp, op in zip(self.extras, self.lay.extra_names, recorded, out.extra):
            if rp is None:
                continue
            m.compared += 1
            if rp != op:
                self._note(j, k, m, name, rp, op, out, rec)

    def _recorded_torque(self, recorded: bytes | None) -> float:
        if recorded is None:
            return math.nan
        reason, vals, _c, _s = self.lay.command_check(recorded, len(recorded))
        return vals[self.lay.command_torque] if reason == 0 else math.nan

    def _note(self, j: int, k: int, m: _MessageComparison, name: str, recorded: bytes, replayed: bytes,
              out, rec) -> None:
        """Message ``name`` of cycle ``j`` differs: its counts, its first divergence, the cycle's."""
        t = k * self.lay.period
        m.differing += 1
        if m.first is None:
            m.first = {"cycle": k, "t_s": t, "recorded_payload": recorded.hex(), "replayed_payload": replayed.hex(),
                       "differing_bytes": differing_bytes(recorded, replayed)}
        if j != self._last_j:
            self._last_j = j
            self.differ += 1
        if self.first is not None:
            if j == self._first_j:
                self.first["messages"].append(name)
            return
        self._first_j = j
        recorded_cmd = self.cyc.cmd[j]
        self.first = {"cycle": k, "t_s": t, "recorded_torque_nm": self._recorded_torque(recorded_cmd),
                      "replayed_torque_nm": out.torque, "recorded_state": self._recorded_state(j),
                      "replayed_state": state_name(rec.state), "replayed_fault": fault_name(rec.fault),
                      "recorded_payload": recorded_cmd.hex() if recorded_cmd is not None else None,
                      "replayed_payload": out.command.hex(), "messages": [name]}

    def _recorded_state(self, j: int) -> str | None:
        s = self.cyc.status[j]
        if s is None or self.lay.status_check is None or self.lay.state_index < 0:
            return None
        reason, vals, _c, _s = self.lay.status_check(s, len(s))
        return state_name(int(vals[self.lay.state_index])) if reason == 0 else None

    def summary(self, compared: int) -> dict:
        """The comparison of ``compared`` recorded commands (those the hot loop counted):
        ``differing_commands`` the cycles in which any command message differs, ``messages``
        each command message's own counts and first divergence (torque command first)."""
        self.command.compared = compared
        messages = {self.lay.command_name: self.command.summary()}
        for name, m in zip(self.lay.extra_names, self.extras):
            messages[name] = m.summary()
        return {
            "compared_commands": compared,
            "differing_commands": self.differ,
            "identical": compared > 0 and self.differ == 0,
            "max_abs_torque_diff_nm": self.max_diff if compared else None,
            "first_divergence": self.first,
            "final_zero_frame_recorded": self.cyc.final_frame is not None,
            "messages": messages,
        }


def differing_bytes(recorded: bytes, replayed: bytes) -> list[int]:
    """The positions of the bytes in which two payloads differ (a length difference: the
    positions past the shorter one)."""
    n = max(len(recorded), len(replayed))
    return [i for i in range(n) if i >= len(recorded) or i >= len(replayed) or recorded[i] != replayed[i]]


def replay(params, log: LogData, *, shutdown_after_cycle: int | None = None, progress=None,
           keep_records: bool = True, on_cycle=None) -> ReplayResult:
    """Feed the log's cycles through the step; compare with the recorded commands.
    ``on_cycle(record, outputs)``, when given, is called after each cycle's step (``hgs replay
    --telemetry``: a paced telemetry sender).

    Raises ConfigMismatch (before any stepping) when the config does not fit the log at
    all. The report's ``replay_s`` is the time this took, ``realtime_factor`` the log's
    cycles' time over it."""
    t0 = time.perf_counter()
    try:
        with gc_paused():
            lay = layout_of(params)
            cyc = cut_cycles(lay, log)
            report = log_report(lay, log, cyc)
            res = _step_cycles(params, lay, cyc, shutdown_after_cycle, progress, keep_records, report, on_cycle)
    finally:
        if progress is not None:
            progress.close()
    elapsed = time.perf_counter() - t0
    report["replay_s"] = elapsed
    report["realtime_factor"] = len(cyc.k) * lay.period / elapsed if elapsed > 0 else None
    return res


def _step_cycles(params, lay: ReplayLayout, cyc: Cycles, shutdown_after_cycle, progress, keep_records,
                 report: dict, on_cycle=None) -> ReplayResult:
    """Every cycle through the step (the hot loop: one step call and a payload comparison
    per cycle and command message, anything else only on a differing command or a fault)."""
    n = len(cyc.k)
    T = lay.period
    state = initial_state(params)
    records: list = []
    commands: list = []
    rec_torque: list = []
    cmp_ = _Comparison(lay, cyc)
    compared = 0
    fault_first: dict[int, tuple] = {}
    fault_cycles: Counter = Counter()
    prev_fault = 0
    rejections: Counter = Counter()  # (message, reason) -> frames, as the step's drain judged them
    sd_after = shutdown_after_cycle if shutdown_after_cycle is not None else math.inf
    cyc_frames, cyc_cmd, ks, ms, ls, txs = cyc.frames, cyc.cmd, cyc.k, cyc.missed, cyc.late, cyc.tx_failed
    cyc_extra = cyc.extra if cyc.extra else None  # the further command messages, where the log has them
    every = max(1, n // 200)
    sent = True  # the previous cycle sent its command messages (a command send can fail only then)
    not_due_corrected = False
    for j in range(n):
        if progress is not None and j % every == 0:
            progress.update(j / n)
        k = ks[j]
        tx = txs[j]
        if tx & 1 and not sent:  # the previous cycle's command messages were not due: none failed
            tx = txs[j] = tx & 2
            not_due_corrected = True
        state, out, rec = step(params, state, CycleInputs(k, cyc_frames[j], missed=ms[j], late=ls[j], tx_failed=tx,
                                                          shutdown=k > sd_after), k * T)
        sent = bool(out.command)
        if keep_records:
            records.append(rec)
            commands.append(out.command)
        if on_cycle is not None:
            on_cycle(rec, out)
        if out.rejections:
            rejections.update(out.rejections)
        f = rec.fault
        if f:
            fault_cycles[f] += 1
            if f != prev_fault and f not in fault_first:
                fault_first[f] = (k, k * T)
        prev_fault = f
        if cyc_extra is not None:
            cmp_.compare_extras(j, k, cyc_extra[j], out, rec)
        rc = cyc_cmd[j]
        if rc is None:
            if keep_records:
                rec_torque.append(math.nan)
            continue
        compared += 1
        if rc == out.command:
            if keep_records:
                rec_torque.append(out.torque)
            continue
        tr = cmp_.differs(j, k, rc, out, rec)
        if keep_records:
            rec_torque.append(tr)
    if not_due_corrected:
        report["cycles"]["tx_failed_cycles"] = int(sum(txs))
    counts = state.counts
    add_step_report(report, cmp_.summary(compared), fault_cycles, fault_first, counts.rejected, rejections,
                    jumps=counts.jumps)
    add_integrity_report(report, params.tables.feeds, cyc_frames, rejections)
    return ReplayResult(records, commands, rec_torque, report)
