"""``balanced-tiled``: Algorithm 1 with the partners' boxes staged in shared-memory tiles, count and emit."""

from __future__ import annotations

import numpy as np

from ..count_tiled import TPB_TILED, count_balanced_tiled, emit_balanced_tiled, tile_bytes
from ..example_args import BOXES, COUNTS, EXCLUSIONS, OFFSETS, POINTS, RADII, SLOTS, STATUS
from .base import Method


class BalancedTiled(Method):
    name = "balanced-tiled"
    order = 3
    all_pairs = True
    block_sizes = dict(Method.block_sizes, tiled=TPB_TILED)
    count_pass = "Algorithm 1 with partner boxes staged in shared-memory tiles"
    emit_pass = "direct, same tiles"
    work = "n(n-1)/2"

    def count(self, frame, counts):
        unused_pairs, unused_toi = frame.ws.array("unused_pairs", (1, 2), np.int64), frame.ws.array("unused_toi", 1,
                                                                                                    np.float32)
        tpb = frame.tpb["tiled"]
        frame.launch(count_balanced_tiled, frame.n, tpb, frame.lo, frame.hi, frame.excl_off, frame.excl_nbr,
                     frame.x0, frame.x1, frame.radius, unused_pairs, unused_toi, counts, shared=tile_bytes(tpb))

    def emit(self, frame, offsets, m, pairs, toi):
        tpb = frame.tpb["tiled"]
        frame.launch(emit_balanced_tiled, frame.n, tpb, frame.lo, frame.hi, frame.excl_off, frame.excl_nbr,
                     frame.x0, frame.x1, frame.radius, offsets, pairs, toi, frame.status, shared=tile_bytes(tpb))

    def compile_examples(self):
        return {**super().compile_examples(),
                count_balanced_tiled: (BOXES, BOXES, *EXCLUSIONS, POINTS, POINTS, RADII, *SLOTS, COUNTS),
                emit_balanced_tiled: (BOXES, BOXES, *EXCLUSIONS, POINTS, POINTS, RADII, OFFSETS, *SLOTS, STATUS)}


METHOD = BalancedTiled()
