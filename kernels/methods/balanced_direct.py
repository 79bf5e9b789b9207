"""``balanced-direct``: Algorithm 1's count, then an emit with one thread per primitive (no repeated tests)."""

from __future__ import annotations

from ..count import count_balanced
from ..emit import emit_direct
from .base import Method


class BalancedDirect(Method):
    name = "balanced-direct"
    order = 2
    summary = "Algorithm 1 | one thread per primitive writes all its hits from its scan offset"

    def count(self, frame, counts):
        frame.launch(count_balanced, frame.n, frame.tpb["count"], frame.lo, frame.hi, frame.excl_off,
                     frame.excl_nbr, counts)

    def emit(self, frame, offsets, m, pairs, toi):
        frame.launch(emit_direct, frame.n, frame.tpb["emit"], frame.lo, frame.hi, frame.x0, frame.x1, frame.radius,
                     frame.excl_off, frame.excl_nbr, offsets, pairs, toi, frame.status)


METHOD = BalancedDirect()
