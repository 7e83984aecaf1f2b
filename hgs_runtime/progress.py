"""A small progress bar on stderr for long work (silent when stderr is not a terminal)."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: float, label: str = "", enabled: bool | None = None, stream=None,
                 min_interval_s: float = 0.2):
        self.total = max(total, 1e-12)
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.t0 = time.monotonic()
        self.last = 0.0
        self.min_interval = min_interval_s
        self.done = 0.0

    def update(self, done: float) -> None:
        self.done = done
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.last < self.min_interval and done < self.total:
            return
        self.last = now
        frac = min(1.0, done / self.total)
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        el = now - self.t0
        eta = el / frac - el if frac > 0 else float("inf")
        self.stream.write(f"\r{self.label} [{bar}] {frac * 100:5.1f}%  {el:6.1f}s elapsed, {eta:6.1f}s left")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.update(self.total)
            self.stream.write("\n")
            self.stream.flush()
