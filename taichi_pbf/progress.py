"""The one progress bar: a line on stderr, redrawn at most every 0.1 s, only when stderr is a
terminal (runs count frames, sweeps count runs)."""

from __future__ import annotations

import sys
import time


class Progress:
    """`[#####     ] frame 120/420  41000 steps/s  ETA 1.2 s`. `skipped` items (a sweep's runs
    finished earlier) count as done but not in the rate; `update` takes a note to show."""

    def __init__(self, total: int, enabled: bool, label: str = "frame", *, skipped: int = 0):
        self.total, self.label, self.skipped = total, label, skipped
        self.enabled = enabled and sys.stderr.isatty()
        self.start = time.perf_counter()
        self._last = 0.0

    def update(self, done: int, note: str = "") -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self._last < 0.1 and done < self.total):
            return
        self._last = now
        elapsed = now - self.start
        ran = done - self.skipped
        eta = f"{elapsed / ran * (self.total - done):5.1f} s" if ran > 0 else "    ?"
        bar = "#" * int(30 * done / max(self.total, 1))
        skipped = f" ({self.skipped} skipped)" if self.skipped else ""
        sys.stderr.write(f"\r[{bar:<30}] {self.label} {done}/{self.total}{skipped}  {note}"
                         f"  ETA {eta}   ")
        sys.stderr.flush()

    def rate(self, count: int) -> float:
        """`count` per second since the start."""
        return count / max(time.perf_counter() - self.start, 1e-9)

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
