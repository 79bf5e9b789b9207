"""``balanced``: the paper as written: Algorithm 1's balanced count (Fig. 4), Algorithm 2's emit (a thread a slot)."""

from __future__ import annotations

from ..count import count_balanced
from ..emit import emit_paper
from .base import Method


class Balanced(Method):
    name = "balanced"
    order = 1
    graphable = False  # its emit needs m threads: a launch size only the host can choose, after reading m
    emit_needs_m = True
    summary = "the paper's Algorithm 1 (Fig. 4) | the paper's (Algorithm 2), one thread per slot"
    count_kernel = staticmethod(count_balanced)
    balanced = True

    def count(self, frame, counts):
        frame.launch(self.count_kernel, frame.n, frame.tpb["count"], frame.lo, frame.hi, frame.excl_off,
                     frame.excl_nbr, counts)

    def emit(self, frame, offsets, m, pairs, toi):
        if m is None:
            raise RuntimeError(f"method {self.name!r} needs m before its emit (one thread per slot): not graphable")
        if m:
            frame.launch(emit_paper, m, frame.tpb["emit"], frame.lo, frame.hi, frame.x0, frame.x1, frame.radius,
                         frame.excl_off, frame.excl_nbr, offsets, self.balanced, pairs, toi, frame.status)


METHOD = Balanced()
