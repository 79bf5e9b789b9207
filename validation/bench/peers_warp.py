"""Peers: NVIDIA Warp's ``HashGrid`` neighbour query and its ``Bvh`` box query, written as a Warp user would.

No ``from __future__ import annotations`` here: Warp reads the kernels' annotations as types, not strings.
Imported only where ``warp`` is installed (the GPU runs carry the ``warp-lang==1.0.2`` wheel).

``WarpHashGrid``, per frame: swept boxes and their centres, the largest half-side (an atomic max, read
back to size the query), the hash grid build, a count pass over each particle's neighbours (the same
closed box test and spring exclusion as ``kernels``), Warp's scan, and an emit pass that writes the
candidate pairs.  Warp's query returns the points in the cells around the query point; a pair of
overlapping boxes has centres at most sqrt(3) * 2 * (largest half-side) apart, so that is the query radius.

``WarpBvh``: the same count, scan and emit, with each particle's swept box queried against a ``wp.Bvh``
over all the swept boxes (built once for the frame size, refitted every frame, as a simulation would).

Both can also run as one CUDA graph per frame (``capture``), measured the same way as ``DetectGraph``:
the reach (hash grid) and the output capacity are fixed ahead, from an eager first frame, and m is read
from pinned host memory after one synchronize.  The emit kernels stop at the capacity, so an overflow is
seen (m larger than the capacity), never a write out of bounds.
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
            if s < pairs.shape[0]:
                pairs[s, 0] = i
                pairs[s, 1] = j
            s += 1


@wp.kernel
def total_kernel(offsets: wp.array(dtype=int), counts: wp.array(dtype=int), total: wp.array(dtype=int)):
    n = offsets.shape[0]
    total[0] = offsets[n - 1] + counts[n - 1]


@wp.kernel
def bvh_count_kernel(bvh: wp.uint64, lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3),
                     off: wp.array(dtype=wp.int64), nbr: wp.array(dtype=wp.int32), counts: wp.array(dtype=int)):
    i = wp.tid()
    query = wp.bvh_query_aabb(bvh, lo[i], hi[i])
    j = int(0)
    count = int(0)
    while wp.bvh_query_next(query, j):
        if j > i and is_candidate(lo, hi, off, nbr, i, j):
            count += 1
    counts[i] = count


@wp.kernel
def bvh_emit_kernel(bvh: wp.uint64, lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3),
                    off: wp.array(dtype=wp.int64), nbr: wp.array(dtype=wp.int32), offsets: wp.array(dtype=int),
                    pairs: wp.array2d(dtype=int)):
    i = wp.tid()
    query = wp.bvh_query_aabb(bvh, lo[i], hi[i])
    j = int(0)
    s = offsets[i]
    while wp.bvh_query_next(query, j):
        if j > i and is_candidate(lo, hi, off, nbr, i, j):
            if s < pairs.shape[0]:
                pairs[s, 0] = i
                pairs[s, 1] = j
            s += 1


class _WarpFrame:
    """What both peers share: the frame's buffers, the eager run, and its capture as one CUDA graph."""

    def __init__(self, x0: np.ndarray, x1: np.ndarray, radius: float, excl_off: np.ndarray, excl_nbr: np.ndarray,
                 device: str = "cuda"):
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
        self.total = wp.zeros(1, dtype=int, device=self.device)
        self.graph = None

    def boxes(self):
        self.half_max.zero_()
        wp.launch(boxes_kernel, dim=self.n, inputs=[self.x0, self.x1, self.radius, self.lo, self.hi, self.centre,
                                                    self.half_max], device=self.device)

    def passes(self, pairs):
        raise NotImplementedError

    def run(self) -> int:
        """One eager frame; returns the number of candidate pairs (the pairs stay on the device)."""
        self.boxes()
        self.prepare_eager()
        self.pairs = wp.empty((1, 2), dtype=int, device=self.device)
        self.count()
        wp.utils.array_scan(self.counts, self.offsets, inclusive=False)
        last = int(self.offsets[self.n - 1:self.n].numpy()[0] + self.counts[self.n - 1:self.n].numpy()[0])
        self.pairs = wp.empty((max(last, 1), 2), dtype=int, device=self.device)
        self.emit(self.pairs)
        wp.synchronize()
        return last

    def capture(self, capacity: int) -> None:
        """Record one frame (boxes .. emit, and m copied to pinned host memory) as a CUDA graph."""
        self.pairs = wp.empty((max(capacity, 1), 2), dtype=int, device=self.device)
        self.total_host = wp.zeros(1, dtype=int, device="cpu", pinned=True)
        self.boxes()
        self.prepare_capture()
        wp.synchronize()
        wp.capture_begin(device=self.device)
        try:
            self.boxes()
            self.prepare_replay()
            self.count()
            wp.utils.array_scan(self.counts, self.offsets, inclusive=False)
            self.emit(self.pairs)
            wp.launch(total_kernel, dim=1, inputs=[self.offsets, self.counts, self.total], device=self.device)
            wp.copy(self.total_host, self.total)
        finally:
            self.graph = wp.capture_end(device=self.device)

    def replay(self) -> int:
        """One captured frame: launch, synchronize, read m (from pinned memory, no copy call)."""
        wp.capture_launch(self.graph)
        wp.synchronize_device(self.device)
        m = int(self.total_host.numpy()[0])
        if m > self.pairs.shape[0]:
            raise RuntimeError(f"the captured frame found {m} pairs, more than its capacity {self.pairs.shape[0]}")
        return m


class WarpHashGrid(_WarpFrame):
    """Buffers and the grid are made once per frame size, as a Warp simulation would."""

    def __init__(self, x0, x1, radius, excl_off, excl_nbr, dims: int = 128, device: str = "cuda"):
        super().__init__(x0, x1, radius, excl_off, excl_nbr, device)
        self.grid = wp.HashGrid(dims, dims, dims, device=self.device)

    def _reach(self) -> float:
        return float(2.0 * np.sqrt(3.0) * self.half_max.numpy()[0]) * (1 + 1e-6)

    def prepare_eager(self):
        self.reach = self._reach()  # a read back mid-frame, to size the query
        self.grid.build(self.centre, self.reach)

    def prepare_capture(self):
        self.reach = self._reach()  # fixed ahead for the graph, from this (eager) frame
        self.grid.reserve(self.n)

    def prepare_replay(self):
        self.grid.build(self.centre, self.reach)

    def count(self):
        wp.launch(count_kernel, dim=self.n, inputs=[self.grid.id, self.centre, self.lo, self.hi, self.reach, self.off,
                                                    self.nbr, self.counts], device=self.device)

    def emit(self, pairs):
        wp.launch(emit_kernel, dim=self.n, inputs=[self.grid.id, self.centre, self.lo, self.hi, self.reach, self.off,
                                                   self.nbr, self.offsets, pairs], device=self.device)


class WarpBvh(_WarpFrame):
    """A ``wp.Bvh`` over the swept boxes, built on the first frame and refitted on every one after."""

    def __init__(self, x0, x1, radius, excl_off, excl_nbr, device: str = "cuda"):
        super().__init__(x0, x1, radius, excl_off, excl_nbr, device)
        self.boxes()
        self.bvh = wp.Bvh(self.lo, self.hi)

    def prepare_eager(self):
        self.bvh.refit()

    prepare_capture = prepare_replay = prepare_eager

    def count(self):
        wp.launch(bvh_count_kernel, dim=self.n, inputs=[self.bvh.id, self.lo, self.hi, self.off, self.nbr,
                                                        self.counts], device=self.device)

    def emit(self, pairs):
        wp.launch(bvh_emit_kernel, dim=self.n, inputs=[self.bvh.id, self.lo, self.hi, self.off, self.nbr,
                                                       self.offsets, pairs], device=self.device)
