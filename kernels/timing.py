"""Per-stage timing: CUDA events on a GPU, host clock (after a sync) in the simulator.

Events are recorded on the default stream between stages, so a stage's time is
device time for the work it queued.  The simulator's events carry no meaningful
time, so there we synchronise and read ``time.perf_counter`` instead: those
numbers measure Python, not a GPU, and are labelled as such by callers.
"""

from __future__ import annotations

import time

from numba import cuda

from .backend import IS_SIMULATOR


class StageTimer:
    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self._marks: list[tuple[str, object]] = []
        self._start = None

    def _now(self):
        if IS_SIMULATOR:
            return time.perf_counter()
        event = cuda.event(timing=True)
        event.record()
        return event

    def start(self):
        if self.enabled:
            self._start = self._now()

    def mark(self, stage: str):
        """Close the stage that began at the previous mark (or start)."""
        if self.enabled:
            self._marks.append((stage, self._now()))

    def result(self) -> dict[str, float]:
        if not self.enabled or self._start is None:
            return {}
        out: dict[str, float] = {}
        prev = self._start
        if not IS_SIMULATOR:
            self._marks[-1][1].synchronize()
        for stage, mark in self._marks:
            if IS_SIMULATOR:
                ms = (mark - prev) * 1e3
            else:
                ms = prev.elapsed_time(mark)
            out[stage] = out.get(stage, 0.0) + ms
            prev = mark
        out["total"] = sum(v for k, v in out.items())
        return out
