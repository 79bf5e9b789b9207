"""``balanced-direct``: Algorithm 1's count, then an emit with one thread per primitive (no repeated tests)."""

from __future__ import annotations

from ..count import TPB_COUNT, count_balanced
from ..emit import TPB_EMIT, emit_direct
from ..example_args import BOXES, COUNTS, EXCLUSIONS, OFFSETS, POINTS, RADII, SLOTS, STATUS
from .base import Method


class BalancedDirect(Method):
    name = "balanced-direct"
    order = 2
    all_pairs = True
    block_sizes = dict(Method.block_sizes, count=TPB_COUNT, emit=TPB_EMIT)
    count_pass = "Algorithm 1"
    emit_pass = "one thread per primitive writes all its hits from its scan offset"
    work = "n(n-1)/2"

    def count(self, frame, counts):
        frame.launch(count_balanced, frame.n, frame.tpb["count"], frame.lo, frame.hi, frame.excl_off,
                     frame.excl_nbr, counts)

    def emit(self, frame, offsets, m, pairs, toi):
        frame.launch(emit_direct, frame.n, frame.tpb["emit"], frame.lo, frame.hi, frame.x0, frame.x1, frame.radius,
                     frame.excl_off, frame.excl_nbr, offsets, pairs, toi, frame.status)

    def compile_examples(self):
        return {**super().compile_examples(), count_balanced: (BOXES, BOXES, *EXCLUSIONS, COUNTS),
                emit_direct: (BOXES, BOXES, POINTS, POINTS, RADII, *EXCLUSIONS, OFFSETS, *SLOTS, STATUS)}


METHOD = BalancedDirect()
