"""Peers: NVIDIA Warp's ``HashGrid`` neighbour query and its ``Bvh`` box query, each set up as its best user would.

No ``from __future__ import annotations`` here: Warp reads the kernels' annotations as types, not strings.
Imported only where ``warp`` is installed: the ``peers`` extra pins ``warp-lang==1.0.2``, whose wheel is 55 MB;
1.7 and later are 126-150 MB (``warp.so`` alone 110 MB compressed), over the 64 MiB a GPU run here carries
(``/work/shared/REFERENCES.md``), so the GPU runs carry 1.0.2 and these peers are written for its API.  On a CPU
they run on Warp's own CPU device (eager only: capture needs CUDA).

Every peer computes the same output as ours: the candidate pairs (i < j) whose closed float32 swept boxes meet,
springs excluded (a binary search of the exclusion table, as ``kernels.count``); ours is timed with its time of
impact included, the peers without.  Per frame: swept boxes and their centres with the largest half-side and the
centres' extent (atomics, ``boxes_kernel``), the structure, a count pass, Warp's scan, and an emit pass.

``WarpHashGrid`` (peer ``warp``), tuned as ``REFERENCES.md`` measured it (issue 33):

* **dims from the frame's extent**: ``ceil(extent / cell) + 1`` per axis, capped at 2048.  Warp wraps a cell's
  coordinates modulo the dims (``hash_grid_index``: ``x % dim_x``), so a grid smaller than the frame folds distant
  cells onto one physical cell and every query walks their points too;
* **the tight query**: two boxes meet only if their centres are within h_i + h_j <= 2 h_max on every axis, so the
  query's half-side is 2 h_max (plus a few float32 ulps of the frame's magnitude, so that rounded centres never
  drop a pair).  Warp's query returns every point of the cells the cube covers, with no distance filter;
* at most ``table_cells(n)`` cells in all (8n, at least 2^20: a cloth frame needs fewer, so the cap binds only on
  a cloud spread far wider than its boxes, which then wraps as a hash table does);
* **the cell width** is a factor times the query radius, swept per frame (``CELL_FACTORS``) with the best kept,
  the same best-of our methods get (``validation.bench.peer_runs``).

``WarpHashGrid.grid128`` (peer ``warp-grid128``) is the configuration the benchmark used until issue 33, kept so
that its stored runs can be reproduced and the lesson on fair benchmarks can show what it cost: a 128^3 grid and a
query of 2 sqrt(3) h_max (a sphere around the cube of half-side 2 h_max, though the query walks a cube anyway),
the cell width equal to the query radius.  At 1M particles a sheet's real cells fold ~40 onto each physical one.

``WarpBvh`` (peer ``warp-bvh``): a ``wp.Bvh`` over the swept boxes, built by Warp's GPU LBVH builder from the
frame's own boxes (so the tree is as good as a fresh build) and refitted every frame, as a simulation would
(1.0.2 has no rebuild); each particle queries its own swept box (``bvh_query_aabb``), which is already tight.
Checked the same way as the hash grid: nothing else in its setup scales with the frame, and the particles' order
(the sheet's rows) is already coherent.

All run as one CUDA graph per frame (``capture``), measured as ``DetectGraph`` is: the query radius, the grid and
the output capacity are fixed ahead from an eager first frame; m and the frame's largest half-side are read from
pinned host memory after one synchronize, and a frame whose boxes outgrew the radius fixed ahead is refused
rather than answered wrong.  The emit kernels stop at the capacity, so an overflow is seen, never written.
"""

import math

import numpy as np
import warp as wp

wp.config.quiet = True
wp.init()

CELL_FACTORS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)  # cell width over query radius: swept per frame, the best kept
MAX_DIM = 2048  # cells per axis, at most (Warp's hash_grid_index offsets by 2^20, so it must stay below 4096)
U32 = 2.0 ** -23  # float32's relative spacing
BIG = 3.0e38


@wp.func
def boxes_meet(a: wp.vec3, b: wp.vec3, c: wp.vec3, d: wp.vec3):
    """The closed box test of [a, b] against [c, d]."""
    return a[0] <= d[0] and c[0] <= b[0] and a[1] <= d[1] and c[1] <= b[1] and a[2] <= d[2] and c[2] <= b[2]


@wp.func
def not_excluded(off: wp.array(dtype=wp.int64), nbr: wp.array(dtype=wp.int32), i: int, j: int):
    """A binary search of j among i's excluded partners (as kernels.count)."""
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


@wp.func
def is_candidate(lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3), off: wp.array(dtype=wp.int64),
                 nbr: wp.array(dtype=wp.int32), i: int, j: int):
    return boxes_meet(lo[i], hi[i], lo[j], hi[j]) and not_excluded(off, nbr, i, j)


@wp.kernel
def boxes_kernel(x0: wp.array(dtype=wp.vec3), x1: wp.array(dtype=wp.vec3), r: float,
                 lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3), centre: wp.array(dtype=wp.vec3),
                 stats: wp.array(dtype=float)):
    """Swept boxes and centres; stats: the largest half-side, then the centres' least and largest coordinates."""
    i = wp.tid()
    a = x0[i]
    b = x1[i]
    l = wp.vec3(wp.min(a[0], b[0]) - r, wp.min(a[1], b[1]) - r, wp.min(a[2], b[2]) - r)
    h = wp.vec3(wp.max(a[0], b[0]) + r, wp.max(a[1], b[1]) + r, wp.max(a[2], b[2]) + r)
    lo[i] = l
    hi[i] = h
    c = 0.5 * (l + h)
    centre[i] = c
    wp.atomic_max(stats, 0, 0.5 * wp.max(h[0] - l[0], wp.max(h[1] - l[1], h[2] - l[2])))
    for k in range(3):
        wp.atomic_min(stats, 1 + k, c[k])
        wp.atomic_max(stats, 4 + k, c[k])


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


def tight_reach(h_max: float, magnitude: float) -> float:
    """The query's half-side for boxes of half-side at most ``h_max``: 2 h_max, widened by float32 rounding.

    Centres are rounded (0.5 (lo + hi)) and so are the query's ends (c -/+ r) and the cell coordinates; each costs at
    most an ulp of the frame's magnitude, so 8 ulps of it and a relative 2^-20 (the radius rounded to float32) keep
    every pair whose boxes meet inside the cells walked."""
    return 2.0 * h_max * (1.0 + 2.0 ** -20) + 8.0 * U32 * magnitude


def grid_dims(extent, cell: float, cap: int = MAX_DIM) -> tuple[int, int, int]:
    """Cells per axis covering the centres' extent: ceil(extent / cell) + 1, at least 1 and at most ``cap``."""
    return tuple(int(min(cap, max(1, math.ceil(float(e) / cell) + 1))) for e in extent)


def table_cells(n: int) -> int:
    """The most cells a hash grid's table gets for n points: 8n, and at least 2^20.  A cloth frame's extent needs
    fewer (a 1M sheet about 0.6 n at the tuned cell); a cloud spread far wider than its boxes would otherwise
    allocate cells by the hundred per point, so there the grid wraps instead, as a hash table does."""
    return max(1 << 20, 8 * n)


def fit_cells(dims, most: int) -> tuple[int, int, int]:
    """``dims`` with its longest axes shortened until the grid holds at most ``most`` cells."""
    dims = list(dims)
    while math.prod(dims) > most:
        k = int(np.argmax(dims))
        dims[k] = max(1, int(dims[k] * 0.8))
    return tuple(dims)


class FrameStats:
    """What ``boxes_kernel`` reduced, read back: the largest half-side and the centres' extent."""

    def __init__(self, values: np.ndarray):
        v = np.asarray(values, np.float64)
        self.h_max, self.least, self.most = float(v[0]), v[1:4].copy(), v[4:7].copy()

    @property
    def extent(self) -> np.ndarray:
        return self.most - self.least

    @property
    def magnitude(self) -> float:
        """The largest |coordinate| a query end can reach."""
        return float(max(np.abs(self.least).max(), np.abs(self.most).max()) + 2.0 * self.h_max)


class WarpFrame:
    """What every Warp peer shares: the frame's buffers, the eager run, and its capture as one CUDA graph."""

    name = "warp"

    def __init__(self, x0: np.ndarray, x1: np.ndarray, radius: float, excl_off: np.ndarray, excl_nbr: np.ndarray,
                 device: str = "cuda"):
        n = len(x0)
        self.n, self.radius, self.device = n, float(radius), device
        self.x0 = wp.array(np.asarray(x0, np.float32), dtype=wp.vec3, device=device)
        self.x1 = wp.array(np.asarray(x1, np.float32), dtype=wp.vec3, device=device)
        self.lo = wp.empty(n, dtype=wp.vec3, device=device)
        self.hi = wp.empty(n, dtype=wp.vec3, device=device)
        self.centre = wp.empty(n, dtype=wp.vec3, device=device)
        self.stats_init = wp.array(np.array([0.0] + [BIG] * 3 + [-BIG] * 3, np.float32), dtype=float, device=device)
        self.stats = wp.zeros(7, dtype=float, device=device)
        self.off = wp.array(np.asarray(excl_off, np.int64), dtype=wp.int64, device=device)
        self.nbr = wp.array(np.asarray(excl_nbr, np.int32), dtype=wp.int32, device=device)
        self.counts = wp.zeros(n, dtype=int, device=device)
        self.offsets = wp.zeros(n, dtype=int, device=device)
        self.total = wp.zeros(1, dtype=int, device=device)
        self.pairs = wp.empty((1, 2), dtype=int, device=device)
        self.graph = self.fixed = None
        self.boxes()
        self.first = self.read_stats()  # the frame the structure is sized from

    def boxes(self):
        wp.copy(self.stats, self.stats_init)
        wp.launch(boxes_kernel, dim=self.n, inputs=[self.x0, self.x1, self.radius, self.lo, self.hi, self.centre,
                                                    self.stats], device=self.device)

    def read_stats(self) -> FrameStats:
        return FrameStats(self.stats.numpy())

    def scan(self):
        wp.utils.array_scan(self.counts, self.offsets, inclusive=False)

    def run(self) -> int:
        """One eager frame; returns the number of candidate pairs (the pairs stay on the device)."""
        self.boxes()
        self.prepare_eager()
        self.count()
        self.scan()
        last = int(self.offsets[self.n - 1:self.n].numpy()[0] + self.counts[self.n - 1:self.n].numpy()[0])
        if last > self.pairs.shape[0]:
            self.pairs = wp.empty((last, 2), dtype=int, device=self.device)
        self.emit(self.pairs)
        wp.synchronize_device(self.device)
        return last

    def pairs_host(self, m: int) -> np.ndarray:
        """The first m pairs, as int64 rows (i, j) sorted the way ``detect`` returns its candidates."""
        got = self.pairs.numpy()[:m].astype(np.int64)
        return got[np.lexsort((got[:, 1], got[:, 0]))]

    def capture(self, capacity: int) -> None:
        """Record one frame (boxes .. emit, m and the largest half-side copied to pinned host memory) as a graph."""
        self.pairs = wp.empty((max(capacity, 1), 2), dtype=int, device=self.device)
        self.total_host = wp.zeros(1, dtype=int, device="cpu", pinned=True)
        self.stats_host = wp.zeros(7, dtype=float, device="cpu", pinned=True)
        self.boxes()
        self.fixed = self.read_stats()
        self.prepare_capture()
        wp.synchronize_device(self.device)
        wp.capture_begin(device=self.device)
        try:
            self.boxes()
            self.prepare_replay()
            self.count()
            self.scan()
            self.emit(self.pairs)
            wp.launch(total_kernel, dim=1, inputs=[self.offsets, self.counts, self.total], device=self.device)
            wp.copy(self.total_host, self.total)
            wp.copy(self.stats_host, self.stats)
        finally:
            self.graph = wp.capture_end(device=self.device)

    def replay_only(self, times: int = 1) -> None:
        for _ in range(times):
            wp.capture_launch(self.graph)

    def replay(self) -> int:
        """One captured frame: launch, synchronize, read m (from pinned memory, no copy call)."""
        wp.capture_launch(self.graph)
        wp.synchronize_device(self.device)
        m = int(self.total_host.numpy()[0])
        if m > self.pairs.shape[0]:
            raise RuntimeError(f"the captured frame found {m} pairs, more than its capacity {self.pairs.shape[0]}")
        h = float(self.stats_host.numpy()[0])
        if h > self.fixed.h_max:
            raise RuntimeError(f"the frame's largest half-side {h:.6g} outgrew the {self.fixed.h_max:.6g} its "
                               "query was fixed for at capture: capture again")
        return m

    def prepare_eager(self):
        raise NotImplementedError

    prepare_capture = prepare_replay = prepare_eager

    def count(self):
        raise NotImplementedError

    def emit(self, pairs):
        raise NotImplementedError


class WarpHashGrid(WarpFrame):
    """``wp.HashGrid`` with dims from the frame's extent (or given), a query radius, and a cell of ``cell_factor``
    times it.  The grid (and so its dims) is made once per frame size, as a Warp simulation would."""

    name = "warp"

    def __init__(self, x0, x1, radius, excl_off, excl_nbr, cell_factor: float = 2.0, dims=None, query: str = "tight",
                 device: str = "cuda"):
        super().__init__(x0, x1, radius, excl_off, excl_nbr, device)
        if query not in ("tight", "cube"):
            raise ValueError(f"query must be 'tight' (2 h_max) or 'cube' (2 sqrt(3) h_max), got {query!r}")
        self.query, self.cell_factor = query, float(cell_factor)
        self.reach = self.reach_for(self.first)
        self.dims = tuple(dims) if dims is not None else fit_cells(grid_dims(self.first.extent, self.cell_width),
                                                                   table_cells(self.n))
        self.grid = wp.HashGrid(*self.dims, device=device)

    @classmethod
    def grid128(cls, x0, x1, radius, excl_off, excl_nbr, device: str = "cuda"):
        """The configuration the benchmark used until issue 33 (peer ``warp-grid128``)."""
        peer = cls(x0, x1, radius, excl_off, excl_nbr, cell_factor=1.0, dims=(128, 128, 128), query="cube",
                   device=device)
        peer.name = "warp-grid128"
        return peer

    def reach_for(self, stats: FrameStats) -> float:
        if self.query == "cube":
            return float(2.0 * np.sqrt(3.0) * stats.h_max) * (1 + 1e-6)
        return tight_reach(stats.h_max, stats.magnitude)

    @property
    def cell_width(self) -> float:
        return self.cell_factor * self.reach

    def config(self) -> dict:
        query = "2*h_max (+8 float32 ulps of the frame's magnitude)" if self.query == "tight" else "2*sqrt(3)*h_max"
        dims = "x".join(map(str, self.dims))
        return {"structure": "wp.HashGrid", "dims": list(self.dims), "cell_width": self.cell_width,
                "query_radius": self.reach, "query": query, "cell_factor": self.cell_factor,
                "h_max": self.first.h_max, "extent": self.first.extent.tolist(),
                "text": f"Warp HashGrid {dims}, query {query}, cell {self.cell_factor:g} x the query radius"}

    def prepare_eager(self):
        self.reach = self.reach_for(self.read_stats())  # a read back mid-frame, to size the query
        self.grid.build(self.centre, self.cell_width)

    def prepare_capture(self):
        self.reach = self.reach_for(self.fixed)  # fixed ahead for the graph, from this (eager) frame
        self.grid.reserve(self.n)

    def prepare_replay(self):
        self.grid.build(self.centre, self.cell_width)

    def count(self):
        wp.launch(count_kernel, dim=self.n, inputs=[self.grid.id, self.centre, self.lo, self.hi, self.reach, self.off,
                                                    self.nbr, self.counts], device=self.device)

    def emit(self, pairs):
        wp.launch(emit_kernel, dim=self.n, inputs=[self.grid.id, self.centre, self.lo, self.hi, self.reach, self.off,
                                                   self.nbr, self.offsets, pairs], device=self.device)


class WarpBvh(WarpFrame):
    """A ``wp.Bvh`` over the swept boxes, built from the first frame's boxes and refitted on every one after."""

    name = "warp-bvh"

    def __init__(self, x0, x1, radius, excl_off, excl_nbr, device: str = "cuda"):
        super().__init__(x0, x1, radius, excl_off, excl_nbr, device)
        self.bvh = wp.Bvh(self.lo, self.hi)

    def config(self) -> dict:
        return {"structure": "wp.Bvh", "build": "Warp's LBVH builder on the frame's own boxes, refitted each frame",
                "query": "each particle's swept box (bvh_query_aabb)",
                "text": "Warp Bvh over the swept boxes, refitted each frame, queried with each swept box"}

    def prepare_eager(self):
        self.bvh.refit()

    prepare_capture = prepare_replay = prepare_eager

    def count(self):
        wp.launch(bvh_count_kernel, dim=self.n, inputs=[self.bvh.id, self.lo, self.hi, self.off, self.nbr,
                                                        self.counts], device=self.device)

    def emit(self, pairs):
        wp.launch(bvh_emit_kernel, dim=self.n, inputs=[self.bvh.id, self.lo, self.hi, self.off, self.nbr,
                                                       self.offsets, pairs], device=self.device)
