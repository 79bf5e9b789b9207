"""``hierarchy``: the paper's preprocessing (Fig. 5): a quadtree over the cloth grid flags the particles that can
collide at all; Algorithm 1 and the direct emit then run on that set only (``kernels.hierarchy``).
"""

from __future__ import annotations

import numpy as np

from ..count import count_balanced_mapped
from ..emit import emit_direct_mapped
from ..hierarchy import GridTree, colliding_set, gather_particles
from .base import Method


class Hierarchy(Method):
    name = "hierarchy"
    order = 5
    graphable = False  # the flagged set's size, read on the host, sizes the passes' launches
    needs_grid = True
    summary = "quadtree culling over the cloth grid (Fig. 5), then Algorithm 1 on the flagged set | direct"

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


METHOD = Hierarchy()
