"""Peer: the sort-based uniform grid, the standard particle approach (Green, "Particle Simulation using CUDA", 2008),
written in NVIDIA Warp 1.0.2 (peer ``warp-sort``).

No ``from __future__ import annotations`` here: Warp reads the kernels' annotations as types, not strings.

Per frame, after the swept boxes (``peers_warp.boxes_kernel``):

1. **a cell index a particle**: the centre's cell in a dense grid laid over the extent of the frame the grid was
   sized from (``ceil(extent / cell) + 1`` cells an axis, at most 2048, at most ``MAX_CELLS`` in all), each
   coordinate clamped into the grid, so a particle that leaves it lands in a border cell and is still found;
2. **a radix sort by cell**: ``wp.utils.radix_sort_pairs(keys, values, n)`` (CUB's ``DeviceRadixSort`` on a GPU,
   Warp's own on its CPU device), keys the cells and values the particles.  Its arrays must hold 2n entries: the
   second half is CUB's double buffer, and the sorted result is copied back into the first half;
3. **cell start and end**: ``cell_start[c]`` and ``cell_end[c]`` from the sorted keys (a key differing from its
   left or right neighbour), both tables zeroed first so an empty cell is an empty range; the boxes are copied in
   cell order at the same time, so that the walk reads its partners contiguously;
4. **a walk of the neighbouring cells**: thread k takes the k-th particle in cell order and walks every cell the
   cube of half-side 2 h_max (the tight query of ``peers_warp``) around its centre covers, testing the partners'
   boxes (j > i, springs excluded) in a count pass and again in the emit pass after Warp's scan.

The cell width is a factor times the query radius, swept per frame with the best kept, as for the hash grid.
Warp's ``HashGrid`` is this same algorithm inside (a cell a point, a radix sort, cell start and end); the
differences are the dense clamped grid (no modulo: nothing folds), the boxes in cell order, and a walk cut to the
boxes' reach.

Why Warp and not CuPy, which the issue suggested for CUB's sort: CuPy is not installed on the CPU machines, so a CuPy
peer could not be checked there, and CuPy allocates from its memory pool inside its calls, which a stream capture
records fragilely (an allocation during capture, or a pool that frees a block a graph still points to).  Warp's
radix sort runs on its CPU device (so the peer is tested on every machine, exactly, against the float64 reference)
and is captured with ``wp.capture_begin`` / ``wp.capture_end`` as one graph with the rest of the frame.  Its
scratch buffer is one per CUDA context, shared with ``HashGrid.build`` and grown on demand: the eager frame before
the capture sorts the same n, so the capture allocates nothing (a larger sort after it would free what the graph
points to: a graph here is replayed before any larger frame is sorted).
"""

import math

import numpy as np
import warp as wp

from validation.bench.peers_warp import WarpFrame, boxes_meet, grid_dims, not_excluded, tight_reach

MAX_CELLS = 1 << 25  # the two tables are 4 bytes a cell each: 256 MB at most


@wp.func
def cell_coord(p: float, origin: float, inv: float, d: int):
    return wp.clamp(int(wp.floor((p - origin) * inv)), 0, d - 1)


@wp.kernel
def cells_kernel(centre: wp.array(dtype=wp.vec3), origin: wp.vec3, inv: float, dx: int, dy: int, dz: int,
                 keys: wp.array(dtype=wp.int32), values: wp.array(dtype=wp.int32)):
    i = wp.tid()
    c = centre[i]
    x = cell_coord(c[0], origin[0], inv, dx)
    y = cell_coord(c[1], origin[1], inv, dy)
    z = cell_coord(c[2], origin[2], inv, dz)
    keys[i] = (z * dy + y) * dx + x
    values[i] = i


@wp.kernel
def cell_ranges_kernel(keys: wp.array(dtype=wp.int32), values: wp.array(dtype=wp.int32), n: int,
                       lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3), cell_start: wp.array(dtype=wp.int32),
                       cell_end: wp.array(dtype=wp.int32), lo_sorted: wp.array(dtype=wp.vec3),
                       hi_sorted: wp.array(dtype=wp.vec3)):
    k = wp.tid()
    c = keys[k]
    if k == 0:
        cell_start[c] = k
    elif keys[k - 1] != c:
        cell_start[c] = k
    if k == n - 1:
        cell_end[c] = k + 1
    elif keys[k + 1] != c:
        cell_end[c] = k + 1
    i = values[k]
    lo_sorted[k] = lo[i]
    hi_sorted[k] = hi[i]


@wp.func
def walk(k: int, values: wp.array(dtype=wp.int32), centre: wp.array(dtype=wp.vec3), lo_sorted: wp.array(dtype=wp.vec3),
         hi_sorted: wp.array(dtype=wp.vec3), origin: wp.vec3, inv: float, dx: int, dy: int, dz: int, reach: float,
         cell_start: wp.array(dtype=wp.int32), cell_end: wp.array(dtype=wp.int32), off: wp.array(dtype=wp.int64),
         nbr: wp.array(dtype=wp.int32), offsets: wp.array(dtype=int), pairs: wp.array2d(dtype=int), write: int):
    """Particle k (in cell order) against every particle of the cells its query covers; returns its count, and
    with ``write`` stores the pairs from ``offsets[k]`` on (up to the capacity)."""
    i = int(values[k])
    c = centre[i]
    a = lo_sorted[k]
    b = hi_sorted[k]
    x0 = cell_coord(c[0] - reach, origin[0], inv, dx)
    x1 = cell_coord(c[0] + reach, origin[0], inv, dx)
    y0 = cell_coord(c[1] - reach, origin[1], inv, dy)
    y1 = cell_coord(c[1] + reach, origin[1], inv, dy)
    z0 = cell_coord(c[2] - reach, origin[2], inv, dz)
    z1 = cell_coord(c[2] + reach, origin[2], inv, dz)
    count = int(0)
    s = int(0)
    if write != 0:
        s = offsets[k]
    for z in range(z0, z1 + 1):
        for y in range(y0, y1 + 1):
            row = (z * dy + y) * dx
            for x in range(x0, x1 + 1):
                for t in range(int(cell_start[row + x]), int(cell_end[row + x])):
                    j = int(values[t])
                    if j > i and boxes_meet(a, b, lo_sorted[t], hi_sorted[t]) and not_excluded(off, nbr, i, j):
                        if write != 0:
                            if s < pairs.shape[0]:
                                pairs[s, 0] = i
                                pairs[s, 1] = j
                            s += 1
                        count += 1
    return count


@wp.kernel
def sort_count_kernel(values: wp.array(dtype=wp.int32), centre: wp.array(dtype=wp.vec3),
                      lo_sorted: wp.array(dtype=wp.vec3), hi_sorted: wp.array(dtype=wp.vec3), origin: wp.vec3,
                      inv: float, dx: int, dy: int, dz: int, reach: float, cell_start: wp.array(dtype=wp.int32),
                      cell_end: wp.array(dtype=wp.int32), off: wp.array(dtype=wp.int64), nbr: wp.array(dtype=wp.int32),
                      offsets: wp.array(dtype=int), pairs: wp.array2d(dtype=int), counts: wp.array(dtype=int)):
    k = wp.tid()
    counts[k] = walk(k, values, centre, lo_sorted, hi_sorted, origin, inv, dx, dy, dz, reach, cell_start, cell_end,
                     off, nbr, offsets, pairs, 0)


@wp.kernel
def sort_emit_kernel(values: wp.array(dtype=wp.int32), centre: wp.array(dtype=wp.vec3),
                     lo_sorted: wp.array(dtype=wp.vec3), hi_sorted: wp.array(dtype=wp.vec3), origin: wp.vec3,
                     inv: float, dx: int, dy: int, dz: int, reach: float, cell_start: wp.array(dtype=wp.int32),
                     cell_end: wp.array(dtype=wp.int32), off: wp.array(dtype=wp.int64), nbr: wp.array(dtype=wp.int32),
                     offsets: wp.array(dtype=int), pairs: wp.array2d(dtype=int)):
    k = wp.tid()
    walk(k, values, centre, lo_sorted, hi_sorted, origin, inv, dx, dy, dz, reach, cell_start, cell_end, off, nbr,
         offsets, pairs, 1)


def sort_grid_dims(extent, cell: float, max_cells: int = MAX_CELLS) -> tuple[tuple[int, int, int], float]:
    """The dense grid's cells per axis and its cell width: ``grid_dims``, the cell widened until the grid holds at
    most ``max_cells`` (a frame spread far wider than its boxes)."""
    dims = grid_dims(extent, cell)
    while math.prod(dims) > max_cells:
        cell *= 1.25
        dims = grid_dims(extent, cell)
    return dims, cell


class WarpSortGrid(WarpFrame):
    """The standard particle grid (module docstring); dims and origin from the first frame, as a simulation would
    size its grid once."""

    name = "warp-sort"

    def __init__(self, x0, x1, radius, excl_off, excl_nbr, cell_factor: float = 1.0, device: str = "cuda"):
        super().__init__(x0, x1, radius, excl_off, excl_nbr, device)
        n = self.n
        self.cell_factor = float(cell_factor)
        self.reach = tight_reach(self.first.h_max, self.first.magnitude)
        self.dims, self.cell = sort_grid_dims(self.first.extent, self.cell_factor * self.reach)
        self.origin = wp.vec3(*(float(v) for v in self.first.least))
        cells = math.prod(self.dims)
        self.keys = wp.zeros(2 * n, dtype=wp.int32, device=device)  # radix_sort_pairs: 2n, its double buffer
        self.values = wp.zeros(2 * n, dtype=wp.int32, device=device)
        self.cell_start = wp.zeros(cells, dtype=wp.int32, device=device)
        self.cell_end = wp.zeros(cells, dtype=wp.int32, device=device)
        self.lo_sorted = wp.empty(n, dtype=wp.vec3, device=device)
        self.hi_sorted = wp.empty(n, dtype=wp.vec3, device=device)

    def config(self) -> dict:
        dims = "x".join(map(str, self.dims))
        return {"structure": "sort-based uniform grid (wp.utils.radix_sort_pairs)", "dims": list(self.dims),
                "cell_width": self.cell, "query_radius": self.reach,
                "query": "2*h_max (+8 float32 ulps of the frame's magnitude)", "cell_factor": self.cell_factor,
                "h_max": self.first.h_max, "extent": self.first.extent.tolist(),
                "text": f"sort-based uniform grid {dims} (Warp radix sort), query 2*h_max, cell "
                        f"{self.cell / self.reach:.3g} x the query radius"}

    def prepare_eager(self):
        h = self.read_stats()
        if h.h_max > self.first.h_max:  # the boxes grew: a wider query (the cells stay as sized)
            self.reach = tight_reach(h.h_max, h.magnitude)
        self.sort()

    def prepare_capture(self):
        pass  # the query radius and the grid stay as the first frame sized them; replay() refuses a frame beyond it

    def prepare_replay(self):
        self.sort()

    def sort(self):
        d = self.dims
        wp.launch(cells_kernel, dim=self.n, inputs=[self.centre, self.origin, 1.0 / self.cell, d[0], d[1], d[2],
                                                    self.keys, self.values], device=self.device)
        wp.utils.radix_sort_pairs(self.keys, self.values, self.n)
        self.cell_start.zero_()
        self.cell_end.zero_()
        wp.launch(cell_ranges_kernel, dim=self.n, inputs=[self.keys, self.values, self.n, self.lo, self.hi,
                                                          self.cell_start, self.cell_end, self.lo_sorted,
                                                          self.hi_sorted], device=self.device)

    def walk_inputs(self):
        d = self.dims
        return [self.values, self.centre, self.lo_sorted, self.hi_sorted, self.origin, 1.0 / self.cell, d[0], d[1],
                d[2], self.reach, self.cell_start, self.cell_end, self.off, self.nbr, self.offsets]

    def count(self):
        wp.launch(sort_count_kernel, dim=self.n, inputs=self.walk_inputs() + [self.pairs, self.counts],
                  device=self.device)

    def emit(self, pairs):
        wp.launch(sort_emit_kernel, dim=self.n, inputs=self.walk_inputs() + [pairs], device=self.device)
