"""``balanced``: the paper as written: Algorithm 1's balanced count (Fig. 4), Algorithm 2's emit (a thread a slot)."""

from __future__ import annotations

from ..count import TPB_COUNT, count_balanced
from ..emit import TPB_EMIT, emit_paper
from ..example_args import BOXES, COUNTS, EXCLUSIONS, OFFSETS, POINTS, RADII, SLOTS, STATUS
from .base import Method


class Balanced(Method):
    name = "balanced"
    order = 1
    graphable = False  # its emit needs m threads: a launch size only the host can choose, after reading m
    emit_needs_m = True
    all_pairs = True
    block_sizes = dict(Method.block_sizes, count=TPB_COUNT, emit=TPB_EMIT)
    count_pass = "the paper's Algorithm 1 (Fig. 4)"
    emit_pass = "the paper's (Algorithm 2), one thread per slot"
    work = "n(n-1)/2"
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

    def compile_examples(self):
        return {**super().compile_examples(), self.count_kernel: (BOXES, BOXES, *EXCLUSIONS, COUNTS),
                emit_paper: (BOXES, BOXES, POINTS, POINTS, RADII, *EXCLUSIONS, OFFSETS, True, *SLOTS, STATUS)}


METHOD = Balanced()
