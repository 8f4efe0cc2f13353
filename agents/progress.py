"""Line progress for long library loops (the expert's roll-outs, DAgger): one line a while on stderr.

Shared by the CLI (``plmr expert``) and the trainer's imitation phase (``plmr train --init imitation``), so that
long work reports itself on a terminal and in a log alike.
"""
from __future__ import annotations

import math
import os
import sys
import time


class LineProgress:
    """A ``progress(done, total)`` callback for long library loops: one line on stderr about every
    ``$PLMR_PROGRESS_EVERY`` seconds (30; 5 on a terminal) with done/total, rate and ETA."""

    def __init__(self, what: str, unit: str) -> None:
        self.what, self.unit, self._time = what, unit, time.perf_counter
        self._stream = sys.stderr
        default = 5.0 if self._stream.isatty() else 30.0
        try:
            every = float(os.environ.get("PLMR_PROGRESS_EVERY", default))
        except ValueError:
            every = default
        self.every = every if math.isfinite(every) and every > 0 else default
        self._t0 = self._last = self._time()

    def __call__(self, done: int, total: int) -> None:
        now = self._time()
        if now - self._last < self.every and done < total:
            return
        self._last = now
        rate = done / (now - self._t0) if now > self._t0 else 0.0
        eta = f"{(total - done) / rate:.0f} s" if rate > 0 else "unknown"
        pct = 100.0 * done / total if total else 100.0
        print(f"{self.what}: {done}/{total} {self.unit} ({pct:.0f}%), {rate:.2f} {self.unit}/s, ETA {eta}",
              file=self._stream, flush=True)

