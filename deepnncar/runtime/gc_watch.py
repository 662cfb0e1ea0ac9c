"""How long the garbage collector stops an actor: every pause over a threshold is logged with its monotonic time, so
a missed deadline in a run's report can be matched against it; the totals are logged when the actor stops."""

from __future__ import annotations

import gc
import logging
import time
from typing import Any

LONG_PAUSE_S = 0.005  # a pause this long is a sixth of a 30 Hz frame: worth a line


class GcWatch:
    def __init__(self, log: logging.Logger, long_pause_s: float = LONG_PAUSE_S) -> None:
        self.log = log
        self.long_pause_s = long_pause_s
        self.count = [0, 0, 0]
        self.total_s = [0.0, 0.0, 0.0]
        self.max_s = [0.0, 0.0, 0.0]
        self._t0 = 0.0
        gc.callbacks.append(self._callback)

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        pause = time.perf_counter() - self._t0
        gen = int(info.get("generation", 0))
        self.count[gen] += 1
        self.total_s[gen] += pause
        self.max_s[gen] = max(self.max_s[gen], pause)
        if pause >= self.long_pause_s:
            self.log.warning("gc: generation %d paused %.1f ms at t=%.3f", gen, 1000 * pause, time.monotonic())

    def close(self) -> None:
        if self._callback in gc.callbacks:
            gc.callbacks.remove(self._callback)
        self.log.info(
            "gc: %s collections (gen 0/1/2), %s ms in all, longest %s ms; %d objects frozen",
            "/".join(str(c) for c in self.count),
            "/".join(f"{1000 * t:.1f}" for t in self.total_s),
            "/".join(f"{1000 * t:.1f}" for t in self.max_s),
            gc.get_freeze_count(),
        )
