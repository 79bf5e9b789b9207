"""Peer: NVIDIA Warp's ``HashGrid`` neighbour query, written as a Warp user would (validation.bench).

No ``from __future__ import annotations`` here: Warp reads the kernels' annotations as types, not strings.
Imported only where ``warp`` is installed (the GPU runs carry the
``warp-lang==1.0.2`` wheel).  Per frame: swept boxes and their centres, the
largest half-side (an atomic max, read back to size the query), the hash
grid build, a count pass over each particle's neighbours (the same closed box
test and spring exclusion as ``kernels``), Warp's scan, and an emit pass that
writes the candidate pairs.  Warp's query returns the points in the cells
around the query point; a pair of overlapping boxes has centres at most
sqrt(3) * 2 * (largest half-side) apart, so that is the query radius.
"""


import numpy as np
import warp as wp

wp.config.quiet = True
wp.init()


@wp.func
def is_candidate(lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3), off: wp.array(dtype=wp.int64),
                 nbr: wp.array(dtype=wp.int32), i: int, j: int):
    """The closed box test, then a binary search of j among i's excluded partners (as kernels.count)."""
    a = lo[i]
    b = hi[i]
    c = lo[j]
    d = hi[j]
    if not (a[0] <= d[0] and c[0] <= b[0] and a[1] <= d[1] and c[1] <= b[1] and a[2] <= d[2] and c[2] <= b[2]):
        return False
    left = int(off[i])
    right = int(off[i + 1])
    while left < right:
        mid = (left + right) // 2
        v = int(nbr[mid])
        if v == j:
            return False
        if v < j:
            left = mid + 1
        else:
            right = mid
    return True


@wp.kernel
def boxes_kernel(x0: wp.array(dtype=wp.vec3), x1: wp.array(dtype=wp.vec3), r: float,
                 lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3), centre: wp.array(dtype=wp.vec3),
                 half_max: wp.array(dtype=float)):
    i = wp.tid()
    a = x0[i]
    b = x1[i]
    l = wp.vec3(wp.min(a[0], b[0]) - r, wp.min(a[1], b[1]) - r, wp.min(a[2], b[2]) - r)
    h = wp.vec3(wp.max(a[0], b[0]) + r, wp.max(a[1], b[1]) + r, wp.max(a[2], b[2]) + r)
    lo[i] = l
    hi[i] = h
    centre[i] = 0.5 * (l + h)
    wp.atomic_max(half_max, 0, 0.5 * wp.max(h[0] - l[0], wp.max(h[1] - l[1], h[2] - l[2])))


@wp.kernel
def count_kernel(grid: wp.uint64, centre: wp.array(dtype=wp.vec3), lo: wp.array(dtype=wp.vec3),
                 hi: wp.array(dtype=wp.vec3), reach: float, off: wp.array(dtype=wp.int64),
                 nbr: wp.array(dtype=wp.int32), counts: wp.array(dtype=int)):
    tid = wp.tid()
    i = wp.hash_grid_point_id(grid, tid)
    query = wp.hash_grid_query(grid, centre[i], reach)
    j = int(0)
    count = int(0)
    while wp.hash_grid_query_next(query, j):
        if j > i and is_candidate(lo, hi, off, nbr, i, j):
            count += 1
    counts[i] = count


@wp.kernel
def emit_kernel(grid: wp.uint64, centre: wp.array(dtype=wp.vec3), lo: wp.array(dtype=wp.vec3),
                hi: wp.array(dtype=wp.vec3), reach: float, off: wp.array(dtype=wp.int64),
                nbr: wp.array(dtype=wp.int32), offsets: wp.array(dtype=int), pairs: wp.array2d(dtype=int)):
    tid = wp.tid()
    i = wp.hash_grid_point_id(grid, tid)
    query = wp.hash_grid_query(grid, centre[i], reach)
    j = int(0)
    s = offsets[i]
    while wp.hash_grid_query_next(query, j):
        if j > i and is_candidate(lo, hi, off, nbr, i, j):
            pairs[s, 0] = i
            pairs[s, 1] = j
            s += 1


class WarpHashGrid:
    """Buffers and the grid are made once per frame size, as a Warp simulation would."""

    def __init__(self, x0: np.ndarray, x1: np.ndarray, radius: float, excl_off: np.ndarray, excl_nbr: np.ndarray,
                 dims: int = 128, device: str = "cuda"):
        n = len(x0)
        self.n, self.radius, self.device = n, float(radius), device
        self.x0 = wp.array(x0.astype(np.float32), dtype=wp.vec3, device=self.device)
        self.x1 = wp.array(x1.astype(np.float32), dtype=wp.vec3, device=self.device)
        self.lo = wp.empty(n, dtype=wp.vec3, device=self.device)
        self.hi = wp.empty(n, dtype=wp.vec3, device=self.device)
        self.centre = wp.empty(n, dtype=wp.vec3, device=self.device)
        self.half_max = wp.zeros(1, dtype=float, device=self.device)
        self.off = wp.array(excl_off.astype(np.int64), dtype=wp.int64, device=self.device)
        self.nbr = wp.array(excl_nbr.astype(np.int32), dtype=wp.int32, device=self.device)
        self.counts = wp.zeros(n, dtype=int, device=self.device)
        self.offsets = wp.zeros(n, dtype=int, device=self.device)
        self.grid = wp.HashGrid(dims, dims, dims, device=self.device)

    def run(self) -> int:
        """One frame; returns the number of candidate pairs (the pairs stay on the device)."""
        n = self.n
        self.half_max.zero_()
        wp.launch(boxes_kernel, dim=n, inputs=[self.x0, self.x1, self.radius, self.lo, self.hi, self.centre,
                                               self.half_max])
        reach = float(2.0 * np.sqrt(3.0) * self.half_max.numpy()[0]) * (1 + 1e-6)
        self.grid.build(self.centre, reach)
        wp.launch(count_kernel, dim=n, inputs=[self.grid.id, self.centre, self.lo, self.hi, reach, self.off, self.nbr,
                                               self.counts])
        wp.utils.array_scan(self.counts, self.offsets, inclusive=False)
        last = self.offsets[n - 1:n].numpy()[0] + self.counts[n - 1:n].numpy()[0]
        pairs = wp.empty((max(int(last), 1), 2), dtype=int, device=self.device)
        wp.launch(emit_kernel, dim=n, inputs=[self.grid.id, self.centre, self.lo, self.hi, reach, self.off, self.nbr,
                                              self.offsets, pairs])
        wp.synchronize()
        self.pairs = pairs
        return int(last)
