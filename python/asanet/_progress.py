"""Progress of long work for the commands: one line on stderr, rewritten in place.

Below every command module (data, evaluation, demo), so each reports its progress the same way.
"""

from __future__ import annotations

import sys
import time


class ProgressLine:
    """Prints ``label: done/total (rate/s)`` on one stderr line, at most a few times a second."""

    def __init__(self, label: str, unit: str) -> None:
        self.label, self.unit = label, unit
        self.start = time.perf_counter()
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if done < total and now - self.last < 0.5:
            return
        self.last = now
        rate = done / max(now - self.start, 1e-9)
        end = "\n" if done >= total else ""
        print(f"\r{self.label}: {done}/{total} {self.unit} ({rate:.1f} {self.unit}/s)", end=end,
              file=sys.stderr, flush=True)
