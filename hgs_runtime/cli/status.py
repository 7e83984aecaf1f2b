"""What the commands print while and after they run: the live status line, the summary."""

from __future__ import annotations

import json

from ..logs import CONSOLE, Console
from ..supervisor import State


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


def print_summary(summary: dict, as_json: bool = False, width: int = 32) -> None:
    """A run's summary as one JSON object (SI values, as in the manifest), or one line per entry
    (see :func:`summary_line`)."""
    if as_json:
        print(json.dumps(summary, default=float))
        return
    for k, v in summary.items():
        print(summary_line(k, v, width))


def print_fields(summary: dict, width: int = 36) -> None:
    """One line per entry (see :func:`summary_line`)."""
    for k, v in summary.items():
        print(summary_line(k, v, width))
