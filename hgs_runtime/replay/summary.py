"""The replay report: what is wrong with the log (damage, time stamps, IDs), how its
cycles were rebuilt, what the step did with them (faults, rejected frames, the comparison
with the recorded commands) and the config it ran with. Every problem is also a line in
``report["warnings"]``.
"""

from __future__ import annotations

import json
from collections import Counter

from ..core.feeds import FEED_CONTROL, FEED_STEERING, FEED_UDP_CONTROL, FEED_UDP_VEHICLE, FEED_VEHICLE
from ..core.frames import EXTENDED_KEY_BIT, frame_key
from .cycles import INDEX_FROM_STATUS, Cycles, frame_columns
from .layout import ReplayLayout
from .logdata import LogData

JUMP_S = 0.25  # a gap between consecutive frames larger than this is reported as a jump
BACKWARDS_TOL_S = 1e-6


class ConfigMismatch(Exception):
    """A config that does not fit the log at all (exit status 2)."""


def fault_name(code: int) -> str:
    from ..core.supervisor import Fault

    try:
        return Fault(code).name
    except ValueError:
        return str(code)


def state_name(code: int) -> str:
    from ..core.supervisor import State

    try:
        return State(code).name
    except ValueError:
        return str(code)


def _id_name(frame_id: int, extended: bool) -> str:
    return f"0x{frame_id:X}{'x' if extended else ''}"


# ---------------------------------------------------------------------------
# the log and its cycles (before any stepping)


def log_report(lay: ReplayLayout, log: LogData, cyc: Cycles) -> dict:
    """The report on the log and its cycles; ConfigMismatch when none of the config's
    steering and vehicle IDs occurs in the log."""
    warnings = damage_warnings(log)
    timestamps = timestamp_report(log, warnings)
    ids = id_counts(log)
    check_inputs_present(lay, log, ids)
    unknown = {_id_name(i, e): n for (i, e), n in ids.items() if not lay.is_mapped(i, e)}
    absent = [name for name, fid, ext in lay.inputs if ids.get((fid, ext), 0) == 0]
    warnings.extend(_frame_warnings(log, cyc, unknown, absent))
    mapped = sum(n for (i, e), n in ids.items() if lay.is_input(i, e))
    summary = log.summary()
    for entry in summary["skipped_objects"]:
        entry["name"] = object_name(entry["type"])
    return {
        "log": summary,
        "cycles": cycles_summary(cyc),
        "timestamps": timestamps,
        "ids": {"unknown_frames": sum(unknown.values()), "unknown": unknown, "absent_inputs": absent,
                "counts": {_id_name(i, e): n for (i, e), n in sorted(ids.items())}},
        "config": {"mapped_input_frames": mapped, "warnings": []},
        "warnings": warnings,
    }


def damage_warnings(log: LogData) -> list[str]:
    out = []
    if log.damage:
        last = f"{log.ts[-1]:.6f} s" if len(log.ts) else "-"
        out.append(f"damaged log: {log.damage}; read {len(log.frames)} frames "
                   f"({log.bytes_read} of {log.file_size} bytes, last time stamp {last})")
    elif log.format == "blf":
        out.extend(log.notes)
    if log.skipped_objects:
        out.append(skipped_objects_warning(log.skipped_objects))
    return out


def _backwards(ts, udp) -> tuple:
    """``(earlier, later)``: index pairs of consecutive frames of which the later one is dated
    before the earlier. The network feed's records (``udp``: a mask of them) are dated when the
    drain took them and the CAN frames by their senders' clock, so each is judged against the
    frames of its own kind (in a drain the records follow the CAN frames)."""
    import numpy as np

    if not udp.any():
        i = np.flatnonzero(np.diff(ts) < -BACKWARDS_TOL_S)
        return i, i + 1
    pairs = []
    for mask in (udp, ~udp):
        idx = np.flatnonzero(mask)
        bad = np.flatnonzero(np.diff(ts[idx]) < -BACKWARDS_TOL_S)
        pairs.append((idx[bad], idx[bad + 1]))
    earlier = np.concatenate([p[0] for p in pairs])
    order = np.argsort(earlier, kind="stable")
    return earlier[order], np.concatenate([p[1] for p in pairs])[order]


def object_name(object_type: int) -> str:
    from .blf import OBJECT_NAMES

    return OBJECT_NAMES.get(object_type, "unknown")


def skipped_objects_warning(skipped: dict[int, int]) -> str:
    """The log's objects that are not CAN frames, by type: named, never skipped silently."""
    kinds = ", ".join(f"type {t} ({object_name(t)}): {n}" for t, n in sorted(skipped.items()))
    return f"{sum(skipped.values())} objects of the log are not CAN frames and were not read ({kinds})"


def timestamp_report(log: LogData, warnings: list[str]) -> dict:
    """Time stamps going backwards or jumping by more than ``JUMP_S`` (warnings appended)."""
    import numpy as np

    from ..protocol.datagrams import UDP_IDS

    ts = np.frombuffer(log.ts, dtype=float) if len(log.ts) else np.zeros(0)
    d = np.diff(ts)
    ida, exa, _erra = frame_columns(log) if len(ts) == len(log.frames) else (np.zeros(len(ts), dtype=np.int64),
                                                                             np.zeros(len(ts), dtype=bool), None)
    back, back_next = _backwards(ts, np.isin(ida, UDP_IDS) & exa)
    jump = np.flatnonzero(d > JUMP_S)
    fb = ({"frame": int(back_next[0]), "t_s": float(ts[back_next[0]]), "previous_t_s": float(ts[back[0]])}
          if back.size else None)
    fj = {"frame": int(jump[0]) + 1, "t_s": float(ts[jump[0] + 1]), "gap_s": float(d[jump[0]])} if jump.size else None
    if fb:
        warnings.append(f"time stamps go backwards {back.size} times (first at frame {fb['frame']}: "
                        f"{fb['previous_t_s']:.6f} -> {fb['t_s']:.6f} s)")
    if fj:
        warnings.append(f"time stamps jump by more than {JUMP_S} s {jump.size} times (first at frame "
                        f"{fj['frame']}: a gap of {fj['gap_s']:.3f} s)")
    return {"backwards": int(back.size), "first_backwards": fb, "jumps": int(jump.size),
            "jump_threshold_s": JUMP_S, "first_jump": fj, "max_gap_s": float(d.max()) if d.size else 0.0}


def id_counts(log: LogData) -> dict[tuple[int, bool], int]:
    """Frames per (id, extended), error frames aside."""
    import numpy as np

    ida, exa, erra = frame_columns(log)
    keys, counts = np.unique((ida * 2 + exa)[~erra], return_counts=True)
    return {(int(k) >> 1, bool(k & 1)): int(c) for k, c in zip(keys.tolist(), counts.tolist())}


def check_inputs_present(lay: ReplayLayout, log: LogData, ids: dict) -> None:
    if any(ids.get((fid, ext), 0) for _name, fid, ext in lay.inputs):
        return
    wanted = ", ".join(f"0x{fid:X}" for _name, fid, _ext in lay.inputs)
    seen = ", ".join(sorted({f"0x{i:X}" for i, _ in ids})[:12])
    raise ConfigMismatch(f"{log.path}: the config does not match the log: expected frames with its steering "
                         f"and vehicle IDs ({wanted}), got only {seen or 'no IDs'}")


def _frame_warnings(log: LogData, cyc: Cycles, unknown: dict, absent: list) -> list[str]:
    out = []
    if not log.has_direction:
        out.append("the log has no direction flags (every frame marked received): frames with the command "
                   "or status ID are taken as the runtime's own; a foreign controller's command frames "
                   "cannot be told apart")
    if cyc.foreign_commands:
        out.append(f"{cyc.foreign_commands} received frames carry the command ID (another controller): "
                   "the step treats them as foreign commands, as live")
    if unknown:
        top = ", ".join(f"{k}: {v}" for k, v in sorted(unknown.items(), key=lambda kv: -kv[1])[:8])
        out.append(f"{sum(unknown.values())} frames with IDs the config does not map ({top})")
    if absent:
        out.append(f"no frames of {', '.join(absent)} in the log (the step faults or waits, as live)")
    if cyc.index_source != INDEX_FROM_STATUS:
        out.append(f"cycle index from the {cyc.index_source}")
    return out


def cycles_summary(cyc: Cycles) -> dict:
    return {
        "count": len(cyc.k),
        "index_source": cyc.index_source,
        "first_cycle": cyc.k[0] if cyc.k else None,
        "last_cycle": cyc.k[-1] if cyc.k else None,
        "missed_cycles": int(sum(cyc.missed)),
        "late_cycles": int(sum(cyc.late)),
        "tx_failed_cycles": int(sum(cyc.tx_failed)),
        "final_zero_frame": cyc.final_frame.hex() if cyc.final_frame is not None else None,
        "frames_after_last_cycle": cyc.trailing_frames,
        "other_runtime_frames": cyc.own_other,
    }


# ---------------------------------------------------------------------------
# what the step did


def add_step_report(report: dict, comparison: dict, fault_cycles: Counter, fault_first: dict,
                    rejected: int, rejections: Counter | None = None, jumps: int = 0) -> None:
    """The comparison, the faults the step raised and its rejected frames (with warnings):
    ``rejections`` the drain's, by (message, reason), as for :func:`add_integrity_report`."""
    report["compare"] = comparison
    report["faults"] = {fault_name(f): {"cycles": int(c), "first_cycle": fault_first.get(f, (None,))[0],
                                        "first_t_s": fault_first.get(f, (None, None))[1]}
                        for f, c in sorted(fault_cycles.items())}
    if report["faults"]:
        names = ", ".join(f"{k} (from cycle {v['first_cycle']}, t={v['first_t_s']:.3f} s, {v['cycles']} cycles)"
                          for k, v in report["faults"].items())
        report["warnings"].append(f"the step faulted: {names}")
    inputs = report["config"]["mapped_input_frames"]
    if inputs and rejected > 0.5 * inputs:
        report["warnings"].append(
            f"{rejected} of {inputs} mapped input frames were rejected (CRC, DLC, counter or range): "
            "does the config (DBC, integrity signals) match the log?")
    report["config"]["rejected_frames"] = rejected
    report["config"]["rejected_by_reason"] = by_reason = reason_counts(rejections or Counter())
    report["config"]["sequence_jumps"] = jumps
    if by_reason:
        names = ", ".join(f"{k}: {v}" for k, v in report["config"]["rejected_by_reason"].items())
        report["warnings"].append(f"{rejected} input frames rejected ({names})")


def reason_counts(rejections: Counter) -> dict[str, int]:
    """``{reason name: count}`` over every message of the drain's ``rejections`` by (message, reason)."""
    totals: Counter = Counter()
    for (_message, reason), n in rejections.items():
        totals[reason] += n
    return {reason: int(n) for reason, n in sorted(totals.items())}


INPUT_GROUPS = {FEED_STEERING: "steering", FEED_VEHICLE: "vehicle", FEED_CONTROL: "control",
                FEED_UDP_VEHICLE: "vehicle", FEED_UDP_CONTROL: "control"}


def add_integrity_report(report: dict, tables, cycle_frames, rejections: Counter) -> None:
    """Per input message the drain judges (``tables``: its :class:`~hgs_runtime.core.feeds.FeedTables`;
    steering, vehicle and control CAN messages, and the network feed's records as messages of
    their own): the frames the step was given, those it accepted, and those it rejected by
    reason (CRC, COUNTER, REPEATED, DLC, RANGE, SIZE, MAGIC, …), as its drain judged them
    (live and sim judge them in the same place)."""
    wanted = {key: route for key, route in tables.routes.items() if route.feed in INPUT_GROUPS}
    fed: Counter = Counter()
    for frames in cycle_frames:
        for f in frames:
            key = frame_key(f[0], bool(f[3]))
            if key in wanted and not f[4]:
                fed[key] += 1
    out = {}
    for key, route in wanted.items():
        by_reason = {reason: n for (name, reason), n in sorted(rejections.items()) if name == route.name}
        rejected = sum(by_reason.values())
        extended = bool(key & EXTENDED_KEY_BIT)
        out[route.name] = {"group": INPUT_GROUPS[route.feed], "id": _id_name(key & ~EXTENDED_KEY_BIT, extended),
                           "frames": fed[key], "accepted": fed[key] - rejected, "rejected": rejected,
                           "rejected_by_reason": by_reason}
    report["integrity"] = out


def add_config_report(report: dict, cfg, config_warnings: list[str], overrides) -> dict:
    """The config the replay ran with, and the warnings about it (first in the list)."""
    report["config"].update(source=cfg.source, warnings=list(config_warnings), overrides=list(overrides),
                            preset=cfg.preset)
    report["warnings"] = list(config_warnings) + report["warnings"]
    return report


# ---------------------------------------------------------------------------
# as JSON


def report_json(report: dict, indent: int | None = None) -> str:
    """The report as JSON (NaN and infinities as null)."""
    from ..recording.recorder import jsonable

    return json.dumps(jsonable(report), indent=indent)
