"""``hierarchy``: the paper's preprocessing (Fig. 5): a quadtree over the cloth grid flags the particles that can
collide at all; Algorithm 1 and the direct emit then run on that set only (``kernels.hierarchy``).
"""

from __future__ import annotations

import numpy as np

from ..count import TPB_COUNT, count_balanced_mapped
from ..emit import TPB_EMIT, emit_direct_mapped
from ..example_args import BOXES, COUNTS, EXCLUSIONS, OFFSETS, POINTS, RADII, SLOTS, STATUS, f32, i8, i64
from ..hierarchy import (GridTree, colliding_set, copy_leaves, flag_colliding, gather_particles, refit_level,
                         scatter_flagged)
from .base import Method


class Hierarchy(Method):
    name = "hierarchy"
    order = 5
    graphable = False  # the flagged set's size, read on the host, sizes the passes' launches
    needs_grid = True
    block_sizes = dict(Method.block_sizes, count=TPB_COUNT, emit=TPB_EMIT)
    count_pass = "quadtree culling over the cloth grid (Fig. 5), then Algorithm 1 on the flagged set"
    emit_pass = "direct"
    work = "needs `grid=`"

    def __init__(self):
        self._trees: dict[tuple, GridTree] = {}

    def tree(self, nx: int, ny: int, leaf_size: int) -> GridTree:
        """The fixed tree of a grid (built once per shape: only the boxes change between frames)."""
        key = (nx, ny, leaf_size)
        if key not in self._trees:
            self._trees.clear()  # one cloth at a time is the common case; keep the cache from growing
            self._trees[key] = GridTree(nx, ny, leaf_size)
        return self._trees[key]

    def prepare(self, frame):
        super().prepare(frame)
        ws = frame.ws
        nx, ny = frame.grid
        # the balanced passes then run on the potentially colliding set only, compacted on the device;
        # the exclusion table keeps the cloth's numbering (the kernels map through ids)
        ids, k = colliding_set(self.tree(nx, ny, frame.leaf_size), frame.lo, frame.hi, frame.excl_off,
                               frame.excl_nbr, frame.timer, workspace=ws)
        sub = [ws.array("sub_" + name, (max(k, 1), 3), np.float32) for name in ("x0", "x1", "lo", "hi")]
        sub.append(ws.array("sub_r", max(k, 1), np.float32))
        if k:
            frame.launch(gather_particles, k, frame.tpb["count"], ids, frame.x0, frame.x1, frame.lo, frame.hi,
                         frame.radius, *sub)
        frame.x0, frame.x1, frame.lo, frame.hi, frame.radius = (a[:k] for a in sub)
        frame.n, frame.ids = k, ids
        frame.timer.mark("compact")

    def count(self, frame, counts):
        frame.launch(count_balanced_mapped, frame.n, frame.tpb["count"], frame.lo, frame.hi, frame.ids,
                     frame.excl_off, frame.excl_nbr, counts)

    def emit(self, frame, offsets, m, pairs, toi):
        frame.launch(emit_direct_mapped, frame.n, frame.tpb["emit"], frame.lo, frame.hi, frame.x0, frame.x1,
                     frame.radius, frame.ids, frame.excl_off, frame.excl_nbr, offsets, pairs, toi, frame.status)

    def compile_examples(self):
        tree = (BOXES, BOXES, i64(3, 2), i64(4))  # the nodes' boxes, each level's (nx, ny) and first node
        return {**super().compile_examples(),
                copy_leaves: (BOXES, BOXES, BOXES, BOXES), refit_level: (*tree, 1),
                flag_colliding: (BOXES, BOXES, *EXCLUSIONS, *tree, 1, 0, 1, i8(4)),
                scatter_flagged: (i8(4), i64(5), i64(4)),
                gather_particles: (i64(2), POINTS, POINTS, BOXES, BOXES, RADII, f32(2, 3), f32(2, 3), f32(2, 3),
                                   f32(2, 3), f32(2)),
                count_balanced_mapped: (BOXES, BOXES, i64(4), *EXCLUSIONS, COUNTS),
                emit_direct_mapped: (BOXES, BOXES, POINTS, POINTS, RADII, i64(4), *EXCLUSIONS, OFFSETS, *SLOTS, STATUS)}


METHOD = Hierarchy()
