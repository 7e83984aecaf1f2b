"""What the commands print while and after they run: the live status line, the summary."""

from __future__ import annotations

import json
import sys

from ..supervisor import State


class StatusLine:
    """A live one-line status on stderr (a terminal only), refreshed every ``every`` cycles."""

    def __init__(self, enabled: bool = True, every: int = 12, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.every = every
        self.n = 0
        self.last = ""

    def update(self, rec, out, timing, received=(), sent=()) -> None:
        self.n += 1
        if self.enabled and self.n % self.every == 0:
            self.last = status_text(rec, out, timing)
            self.stream.write("\r" + self.last)
            self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.last:
            self.stream.write("\n")


def status_text(rec, out, timing) -> str:
    """One cycle as the status line shows it: time, state, torque, lateral error and offset, lateness."""
    return (f"t={rec.t_s:7.2f}s  {State(rec.state).name:<11} T={out.torque:+6.3f} N·m  "
            f"e_y={rec.e_y_m:+6.3f} m  offset={rec.lateral_offset_m:+6.3f} m  "
            f"late={timing[0] * 1e6:7.1f} µs")


def print_summary(summary: dict, as_json: bool = False, width: int = 32) -> None:
    """A run's summary as one JSON object, or one ``key value`` line per entry
    (lateness, compute time and input age in ms)."""
    if as_json:
        print(json.dumps(summary, default=float))
        return
    for k, v in summary.items():
        if isinstance(v, float):
            if k.endswith("_s") and ("lateness" in k or "compute" in k or "age" in k):
                print(f"{k:<{width}} {v * 1e3:10.3f} ms")
            else:
                print(f"{k:<{width}} {v:10.4f}")
        else:
            print(f"{k:<{width}} {v}")


def print_fields(summary: dict, width: int = 36) -> None:
    """One ``key value`` line per entry, floats to four decimals."""
    for k, v in summary.items():
        print(f"{k:<{width}} {v:.4f}" if isinstance(v, float) else f"{k:<{width}} {v}")
