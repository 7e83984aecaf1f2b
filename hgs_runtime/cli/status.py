"""What the commands print while and after they run: the live status line, the summary."""

from __future__ import annotations

import json

from ..logs import CONSOLE, Console
from ..core.supervisor import State


class StatusLine:
    """A live one-line status below the log lines, refreshed every ``every`` cycles; only on a
    terminal (off a terminal there is no status line at all). It is drawn through
    :data:`hgs_runtime.logs.CONSOLE`, which prints every log line above it."""

    def __init__(self, enabled: bool = True, every: int = 12, stream=None):
        self.console = CONSOLE if stream is None else Console(stream)
        self.enabled = enabled and self.console.isatty()
        self.every = every
        self.n = 0
        self.last = ""

    def update(self, rec, out, timing, received=(), sent=()) -> None:
        self.n += 1
        if self.enabled and self.n % self.every == 0:
            self.last = status_text(rec, out, timing)
            self.console.show_status(self.last)

    def close(self) -> None:
        if self.enabled:
            self.console.end_status()


def status_text(rec, out, timing) -> str:
    """One cycle as the status line shows it: time, state, torque, lateral error and offset, lateness."""
    return (f"t={rec.t_s:7.2f}s  {State(rec.state).name:<11} T={out.torque:+6.3f} N·m  "
            f"e_y={rec.e_y_m:+6.3f} m  offset={rec.lateral_offset_m:+6.3f} m  "
            f"late={timing[0] * 1e6:7.1f} µs")


# figures kept in seconds (SI) and printed in milliseconds, with the label saying so
_MS_FIGURES = ("lateness", "compute", "input_age")
# a key's last word -> the unit its value is printed with
_UNITS = {"s": "s", "ms": "ms", "m": "m", "nm": "N·m", "hz": "Hz", "mps": "m/s", "deg": "°"}


def summary_line(key: str, value, width: int = 32) -> str:
    """One summary entry as ``label value unit``: the label names the unit the value is printed
    in (a time figure of the loop kept in seconds is printed as ``…_ms`` in milliseconds)."""
    if isinstance(value, float):
        unit = key.rsplit("_", 1)[-1] if "_" in key else ""
        if unit == "s" and key.startswith(_MS_FIGURES):
            return f"{key[:-2] + '_ms':<{width}} {value * 1e3:10.3f} ms"
        if unit in _UNITS:
            return f"{key:<{width}} {value:10.4f} {_UNITS[unit]}"
        return f"{key:<{width}} {value:10.4f}"
    if isinstance(value, bool) or value is None:
        return f"{key:<{width}} {'none' if value is None else str(value).lower():>10}"
    if isinstance(value, int):
        return f"{key:<{width}} {value:10d}"
    if isinstance(value, dict):
        value = ", ".join(f"{k} {v}" for k, v in value.items()) if value else "none"
    return f"{key:<{width}} {value}"


def summary_notes(summary: dict, period_s: float | None = None) -> dict[str, str]:
    """What an entry of a run's summary needs said beside it to be understood (the text output
    only; the JSON and the manifest keep the bare figures): a missed cycle is a deadline the loop
    skipped because it woke a whole period or more after it (:mod:`hgs_runtime.live.loop`), i.e. it was
    held up (the machine, another thread of the process), not a fault of the step."""
    notes = {}
    missed = summary.get("missed_cycles")
    if isinstance(missed, int) and not isinstance(missed, bool) and missed > 0:
        period = f" ({period_s * 1e3:.1f} ms)" if period_s else ""
        notes["missed_cycles"] = (f"deadlines skipped: the loop woke a whole period{period} or more late, "
                                  "held up by the machine or another thread")
    return notes


def print_summary(summary: dict, as_json: bool = False, width: int = 32, period_s: float | None = None) -> None:
    """A run's summary as one JSON object (SI values, as in the manifest), or one line per entry
    (see :func:`summary_line`), with a note where an entry needs one (:func:`summary_notes`;
    ``period_s``: the loop's period, which a note names)."""
    if as_json:
        print(json.dumps(summary, default=float))
        return
    notes = summary_notes(summary, period_s)
    for k, v in summary.items():
        line = summary_line(k, v, width)
        print(f"{line}   ({notes[k]})" if k in notes else line)


def print_fields(summary: dict, width: int = 36) -> None:
    """One line per entry (see :func:`summary_line`)."""
    for k, v in summary.items():
        print(summary_line(k, v, width))
