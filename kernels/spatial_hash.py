"""Beyond the paper: a uniform-grid broad phase (spatial hash + counting sort), O(n) work per frame.

The paper's passes test all n(n - 1) / 2 pairs; with n threads that is linear
time only while the GPU has n idle lanes (on an H200 that ends between 24K and
48K particles, ``figures/fig12_NVIDIA_H200.json``).  Cloth particles only ever
meet particles a few cells away, so this method tests only those:

1. ``bounds_and_cell_size`` (one launch): the swept boxes, exactly as stage 1,
   and the cell size h = the largest box side of the frame, reduced in the same
   launch (each block writes its maximum; the last block to finish reduces
   them, so no second launch and no host round trip);
2. ``hash_cells``: box centre c falls in cell floor(c / h); the cell is hashed
   into one of T buckets (T a power of two, about 2n), and one atomic increment
   both counts the bucket and gives the particle its rank inside it;
3. stage 3's scan turns bucket counts into bucket starts;
4. ``scatter_to_buckets``: particle i goes to slot ``start[bucket] + rank``
   (a counting sort, no comparison sort needed);
5. ``count_grid`` then ``emit_grid``: each particle visits the 27 cells around
   its own and tests the partners j > i found there with the same closed box
   test and exclusion table as the other methods; stage 3's scan and the usual
   emit contract follow, so the output is the same set of slots.

Why it is exact.  Boxes that overlap have centres at most (w_i + w_j) / 2 <= h
apart on every axis, so their cells differ by at most one per axis: the
partner is in one of the 27 cells.  The centre and h are computed in float64
(a sum of two float32 is exact there) and h carries a 1e-6 margin, so
rounding cannot push a pair two cells apart.  Two cells may share a bucket;
a partner counts only if its own cell is the cell being visited, so no pair is
counted twice.  Cell coordinates are clamped to +-2^30; the clamp is monotone
and moves no two coordinates further apart, so it keeps both properties.

Its cost depends on the motion: one particle that moves far makes h, and so
every cell, large; the result stays exact but the work grows towards all-pairs.

Measured (NVIDIA H100, ``figures/bench.json``, 2026-12-13): 5.6 ms a frame for a
million-particle curtain and 4.6 ms for a million-particle folded sheet; but
2.9 ms at 24K as well, because each of its ten launches costs about 0.15-0.3 ms
of Python whatever the size (the ``hash`` stage: 0.295 ms at 24K, 0.288 ms at 1M).
``kernels.frame_graph.DetectGraph`` runs the same stages as one captured CUDA
graph per frame, which removes that per-launch cost (lesson 11).  Measured on
an NVIDIA H200 (2026-12-13), with inputs on the device:

==================  ==============  ==============  =====================
frame               eager           one graph       Warp ``HashGrid``
==================  ==============  ==============  =====================
curtain 24K         2.00 ms         0.341 ms        0.569 ms
curtain 1M          5.08 ms         3.44 ms         6.25 ms
folded 24K (dense)  2.61 ms         0.355 ms        0.582 ms
folded 1M (dense)   3.19 ms         2.35 ms         7.01 ms
==================  ==============  ==============  =====================

Warp's query (``validation/peers_warp.py``) finds the same candidates; the
graph's time includes its sync and the read of m.
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda, float64

from ._backend import IS_SIMULATOR
from .bounds import write_swept_bounds
from .count import is_candidate
from .emit import check_found, writable_end, write_pair

# block size of the fused bounds + reduction launch (a power of two: its shared buffer and tree are sized
# by it); the simulator pays per barrier and per thread, so it gets small blocks
TPB_HASH = 32 if IS_SIMULATOR else 128
CELL_LIMIT = 1 << 30
CELL_MARGIN = 1.0 + 1e-6
# large odd constants (Teschner et al. 2003) spread neighbouring cells over the buckets
HASH_X, HASH_Y, HASH_Z = 73856093, 19349663, 83492791


# buckets per particle: 2 keeps most buckets to one cell on a GPU; the simulator scans the table
# slowly, and collisions cost it little, so it gets 1
BUCKETS_PER_PARTICLE = 1 if IS_SIMULATOR else 2


def bucket_table_size(n: int) -> int:
    """T: the power of two >= BUCKETS_PER_PARTICLE * n (at least 2)."""
    return 1 << max(1, int(BUCKETS_PER_PARTICLE * max(n, 1) - 1).bit_length())


@cuda.jit(device=True, inline=True)
def bucket_of(cx, cy, cz, mask):
    return ((np.int64(cx) * HASH_X) ^ (np.int64(cy) * HASH_Y) ^ (np.int64(cz) * HASH_Z)) & mask


@cuda.jit(device=True, inline=True)
def cell_coordinate(lo, hi, h):
    k = math.floor((0.5 * (float64(lo) + float64(hi))) / h)
    return np.int32(max(-CELL_LIMIT, min(CELL_LIMIT, k)))


@cuda.jit(device=True)
def block_maximum(shared, tid, value):
    """Maximum of ``value`` over the block (tree reduction in ``shared``); every thread must call it."""
    shared[tid] = value
    cuda.syncthreads()
    step = TPB_HASH // 2
    while step > 0:
        if tid < step:
            shared[tid] = max(shared[tid], shared[tid + step])
        cuda.syncthreads()
        step //= 2
    top = shared[0]
    cuda.syncthreads()  # shared is reused by the next reduction
    return top


@cuda.jit
def bounds_and_cell_size(x0, x1, radius, lo, hi, block_max, done, cell_size, bucket_count):
    """Stage 1 plus h = max box side (last-block reduction) plus zeroed bucket counts for ``hash_cells``."""
    shared = cuda.shared.array(TPB_HASH, dtype=np.float64)
    is_last = cuda.shared.array(1, dtype=np.int32)
    tid = cuda.threadIdx.x
    i = cuda.grid(1)
    n = x0.shape[0]
    side = 0.0
    if i < n:
        write_swept_bounds(x0, x1, radius, lo, hi, i)
        for a in range(3):
            side = max(side, float64(hi[i, a]) - float64(lo[i, a]))
    for b in range(i, bucket_count.shape[0], cuda.gridsize(1)):
        bucket_count[b] = 0
    top = block_maximum(shared, tid, side)
    if tid == 0:
        block_max[cuda.blockIdx.x] = top
        cuda.threadfence()  # publish this block's maximum before taking a ticket
        is_last[0] = 1 if cuda.atomic.add(done, 0, 1) == cuda.gridDim.x - 1 else 0
    cuda.syncthreads()
    if is_last[0]:
        side = 0.0
        for b in range(tid, cuda.gridDim.x, TPB_HASH):
            side = max(side, block_max[b])
        top = block_maximum(shared, tid, side)
        if tid == 0:
            cell_size[0] = top * CELL_MARGIN
            done[0] = 0  # ready for the next frame


@cuda.jit
def hash_cells(lo, hi, cell_size, cells, bucket, rank, bucket_count):
    i = cuda.grid(1)
    if i >= lo.shape[0]:
        return
    h = cell_size[0]
    for a in range(3):
        cells[i, a] = cell_coordinate(lo[i, a], hi[i, a], h)
    b = bucket_of(cells[i, 0], cells[i, 1], cells[i, 2], bucket_count.shape[0] - 1)
    bucket[i] = b
    rank[i] = cuda.atomic.add(bucket_count, b, 1)  # the old value: this particle's place in its bucket


@cuda.jit
def scatter_to_buckets(bucket, rank, bucket_start, cells, sorted_id, sorted_cells):
    i = cuda.grid(1)
    if i >= bucket.shape[0]:
        return
    slot = bucket_start[bucket[i]] + rank[i]
    sorted_id[slot] = i
    for a in range(3):
        sorted_cells[slot, a] = cells[i, a]


@cuda.jit(device=True)
def neighbour_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, excl_off, excl_nbr,
                   x0, x1, radius, first_slot, end_slot, pairs, toi, write):
    """Candidates (i, j > i) in the 27 cells around i's; with write, their slots from first_slot on.

    Returns the number found, or -1 if writing would pass end_slot (the count pass disagreed).
    """
    mask = bucket_start.shape[0] - 2  # bucket_start holds T + 1 entries
    cx = cells[i, 0]
    cy = cells[i, 1]
    cz = cells[i, 2]
    hits = 0
    for dz in range(-1, 2):
        qz = cz + dz
        for dy in range(-1, 2):
            qy = cy + dy
            for dx in range(-1, 2):
                qx = cx + dx
                if max(abs(qx), abs(qy), abs(qz)) > CELL_LIMIT:
                    continue  # beyond the clamp: no particle lives there
                b = bucket_of(qx, qy, qz, mask)
                for q in range(bucket_start[b], bucket_start[b + 1]):
                    j = sorted_id[q]
                    if (j > i and sorted_cells[q, 0] == qx and sorted_cells[q, 1] == qy
                            and sorted_cells[q, 2] == qz and is_candidate(lo, hi, excl_off, excl_nbr, i, j)):
                        if write:
                            if first_slot + hits >= end_slot:
                                return -1
                            write_pair(x0, x1, radius, i, j, first_slot + hits, pairs, toi)
                        hits += 1
    return hits


@cuda.jit
def count_grid(lo, hi, cells, bucket_start, sorted_id, sorted_cells, excl_off, excl_nbr, x0, x1, radius,
               unused_pairs, unused_toi, counts):
    """Pass 1.  The emit pass's arguments are passed too (never written: write is False) so that
    both passes compile the one ``neighbour_hits`` walk with the same types."""
    i = cuda.grid(1)
    if i < lo.shape[0]:
        counts[i] = neighbour_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, excl_off, excl_nbr,
                                   x0, x1, radius, 0, 0, unused_pairs, unused_toi, False)


@cuda.jit
def emit_grid(lo, hi, cells, bucket_start, sorted_id, sorted_cells, excl_off, excl_nbr, x0, x1, radius, offsets,
              pairs, toi, status):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i >= n:
        return
    first = offsets[i]
    full_end = offsets[i + 1]
    end = writable_end(offsets, i, n, pairs, status)
    found = neighbour_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, excl_off, excl_nbr,
                           x0, x1, radius, first, end, pairs, toi, True)
    check_found(status, found, first, full_end, end)  # never silently: the caller discards the results
