"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Lock-step simulation: the runtime's own control step and the plant in one process.

No bus and no clock: cycle ``k`` happens at ``t = k·T``. Each cycle the plant node
encodes the frames a steering unit and a simulator would send (with the DBC of
the config), the control step consumes them exactly as it does live, and the
node takes the encoded command frame back and advances the plant by ``T``. The
frames both sides sent can be kept and written as a CAN log, so a simulated
trial replays like a live one; the step's events (state changes, faults, preset
changes, the unit's lifecycle, ...) are kept with their cycle, for the trial's
``events.jsonl`` as a live run keeps them.
"""

from __future__ import annotations

import gc
import math
from dataclasses import dataclass, field
from typing import Callable

from ..core.conventions import rad_to_deg
from ..course import Locator
from ..core.frames import Frame, make_frame
from ..core.step import CycleInputs, CycleRecord, initial_state, step
from .node import PlantNode



@dataclass
class SimResult:
    records: list[CycleRecord]
    frames: list[Frame] = field(default_factory=list)  # every frame on the bus, time stamped; is_rx False: the runtime's
    true_offsets: list[float] = field(default_factory=list)
    events: list[tuple[int, tuple]] = field(default_factory=list)  # (cycle, the step's events of that cycle)


def simulate(params, node: PlantNode, duration_s: float | None = None, keep_frames: bool = False,
             progress=None, end_margin_m: float = 30.0,
             observe: Callable[[int, PlantNode], None] | None = None) -> SimResult:
    """Run the closed loop until ``duration_s`` or the end of the course.

    ``observe(k, node)``, when given, is called after cycle ``k`` has advanced the plant
    (to record, say, the plant's true state: the compiled build's node and plant are
    native classes whose methods cannot be wrapped).

    The cyclic garbage collector is paused for the run: the loop makes no reference
    cycles, and collecting while the record list grows costs about a tenth of the time.
    The true lateral offset (``SimResult.true_offsets``) is the plant's own position
    projected on the course after each cycle.
    """
    T: float = params.period
    course = params.course
    speed = node.plant.state.speed
    if duration_s is None:
        duration_s = max(0.0, (course.length - end_margin_m) / max(speed, 0.1))
    n = int(round(duration_s / T))
    state = initial_state(params)
    cmd = params.protocol.command
    cmd_id, cmd_len = cmd.frame_id, cmd.length
    extra = [(c.frame_id, c.is_extended, c.length) for c in params.protocol.command_extra]
    records: list[CycleRecord] = []
    frames_log: list[Frame] = []
    true_off: list[float] = []
    events: list[tuple[int, tuple]] = []
    hint: float | None = None
    every = max(1, n // 200)
    plant = node.plant
    loc: Locator = course.locator
    st = off = math.nan
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for k in range(n):
            t = k * T
            sent = node.frames(t)
            state, out, rec = step(params, state, CycleInputs(k, sent), t)
            if out.events:  # rare: an empty tuple in almost every cycle
                events.append((k, out.events))
            if out.command:  # (empty: the command messages are not due this cycle)
                node.receive(cmd_id, out.command, cmd_len, t)
                if extra:
                    for j in range(len(extra)):
                        node.receive(extra[j][0], out.extra[j], extra[j][2], t, extra[j][1])
            if keep_frames:
                frames_log.extend(sent)
                _log_sent(frames_log, params.protocol, out, extra, t)
            node.advance(T)
            if observe is not None:
                observe(k, node)
            records.append(rec)
            ps = plant.state
            found = False
            if hint is not None:  # course.project's own local search, without its Projection
                found, st, off, _, _, _ = loc.search(ps.x, ps.y, hint)
            if not found:
                pr = course.project(ps.x, ps.y, hint)
                st, off = pr.station, pr.offset
            hint = st
            true_off.append(off)
            if progress is not None and k % every == 0:
                progress.update(k / n)
    finally:
        if gc_was_enabled:
            # everything made meanwhile would be "young": the first collection after
            # enabling would walk every record (about 1 us a cycle). Frozen and unfrozen,
            # it is old instead, and left to the (rare) full collections.
            gc.freeze()
            gc.unfreeze()
            gc.enable()
    if progress is not None:
        progress.close()
    return SimResult(records, frames_log, true_off, events)


def _log_sent(frames_log: list[Frame], protocol, out, extra: list, t: float) -> None:
    """The runtime's frames of one cycle, as the bus carries them: the command and its further
    messages (when due), the status."""
    cmd = protocol.command
    if out.command:
        frames_log.append(make_frame(cmd.frame_id, out.command, cmd.length, cmd.is_extended, t, False))
        for j in range(len(extra)):
            frames_log.append(make_frame(extra[j][0], out.extra[j], extra[j][2], extra[j][1], t, False))
    st_codec = protocol.status
    if out.status is not None and st_codec is not None:
        frames_log.append(make_frame(st_codec.frame_id, out.status, st_codec.length, st_codec.is_extended, t, False))


def summarize(params, result: SimResult) -> dict:
    """Lateral error on straights and curves, peaks, and a stability verdict (SI keys)."""
    course = params.course
    recs = result.records
    secs = course.sections()
    kinds = []
    for r in recs:
        s = r.station_m
        kind = "other"
        for sec in secs:
            if sec.start_s <= s < sec.end_s:
                kind = sec.kind
                break
        kinds.append(kind)
    off = result.true_offsets or [r.lateral_offset_m for r in recs]

    def stats(kind):
        vals = [abs(o) for o, k in zip(off, kinds) if k == kind and math.isfinite(o)]
        if not vals:
            return math.nan, math.nan
        return max(vals), math.sqrt(sum(v * v for v in vals) / len(vals))

    mx_s, rms_s = stats("straight")
    mx_c, rms_c = stats("curve")
    finite = all(math.isfinite(o) for o in off)
    max_all = max((abs(o) for o in off if math.isfinite(o)), default=math.nan)
    wa = [abs(r.wheel_angle_rad) for r in recs if math.isfinite(r.wheel_angle_rad)]
    tq = [abs(r.guidance_torque_nm) for r in recs]
    stable = finite and max_all < course.lane_width
    return {
        "duration_s": len(recs) * params.period,
        "cycles": len(recs),
        "max_abs_lateral_error_straight_m": mx_s,
        "rms_lateral_error_straight_m": rms_s,
        "max_abs_lateral_error_curve_m": mx_c,
        "rms_lateral_error_curve_m": rms_c,
        "max_abs_lateral_error_m": max_all,
        "peak_wheel_angle_deg": rad_to_deg(max(wa)) if wa else math.nan,
        "peak_guidance_torque_nm": max(tq) if tq else 0.0,
        "stable": bool(stable),
    }

