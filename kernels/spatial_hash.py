"""Beyond the paper: a uniform-grid broad phase (spatial hash + counting sort), O(n) work per frame.

The paper's passes test all n(n - 1) / 2 pairs; with n threads that is linear
time only while the GPU has n idle lanes.  Cloth particles only ever meet
particles a few cells away, so this method tests only those:

0. ``reset_frame_counters``: the frame's own counters start at zero (so a frame
   cut short before, by an error, leaves nothing behind for the next);
1. ``bounds_and_cell_size`` (one launch): the swept boxes, exactly as stage 1,
   and a histogram of their sides by power of two.  The last block to finish
   finds the median side's bin; boxes more than ``BIG_BIN_GAP`` bins above it
   (at least 4x the median side) are *big*, and the cell size h is the largest
   side of the others;
2. ``hash_cells``: a small box's centre c falls in cell floor(c / h); the cell
   is hashed into one of T buckets (T a power of two, about 2n), and one atomic
   increment both counts the bucket and gives the particle its rank inside it.
   A big box goes to the big list instead;
3. stage 3's scan turns bucket counts into bucket starts;
4. ``scatter_to_buckets``: particle i goes to slot ``start[bucket] + rank``
   (a counting sort, no comparison sort needed);
5. ``count_grid`` then ``emit_grid``: each small particle visits the 27 cells
   around its own and tests the partners j > i found there; then *every*
   particle tests the big list (a small particle owns all its pairs with big
   ones, a big one its pairs with bigger-indexed big ones).  The same closed box
   test and exclusion table as the other methods; stage 3's scan and the usual
   emit contract follow, so the output is the same set of slots.

Why it is exact.  Two small boxes that overlap have centres at most
(w_i + w_j) / 2 <= h apart on every axis, so their cells differ by at most one
per axis: the partner is in one of the 27 cells.  The centre and h are computed
in float64 (a sum of two float32 is exact there) and h carries a 1e-6 margin, so
rounding cannot push a pair two cells apart.  Two cells may share a bucket; a
partner counts only if its own cell is the cell being visited, so no pair is
counted twice.  Every pair with a big box is tested directly.  Cell coordinates
are clamped to +-2^30; the clamp is monotone and moves no two coordinates
further apart, so it keeps both properties.

Why big boxes are taken out.  One particle that moves far would otherwise make
h, and so every cell, as large as its box: still exact, but every walk would
scan a scene-sized cell, more work than all-pairs and unbalanced.  With the
split, the cell follows the bulk, and the b big boxes cost n x b extra box
tests, the same for every thread (a balanced pass of its own).  The threshold
is relative to the median, so at most half the boxes can ever be big.

Napkin math: a frame reads and writes about n x 120 bytes in its O(n) stages
and does about 27 n cell lookups; on a GPU that is microseconds of work for
24K particles, so a frame's time is the launches' (``kernels.frame_graph``
captures them as one CUDA graph).
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda, float64

from ._backend import IS_SIMULATOR
from .bounds import write_swept_bounds
from .count import is_candidate
from .emit import check_found, writable_end, write_pair

# block size of the fused bounds + histogram launch; the simulator pays per barrier and per thread,
# so it gets small blocks
TPB_HASH = 32 if IS_SIMULATOR else 128
CELL_LIMIT = 1 << 30
CELL_MARGIN = 1.0 + 1e-6
# large odd constants (Teschner et al. 2003) spread neighbouring cells over the buckets
HASH_X, HASH_Y, HASH_Z = 73856093, 19349663, 83492791
SIDE_BINS = 256  # box sides by power of two: bin = floor(log2(side)) + SIDE_BIN_ZERO, clamped
SIDE_BIN_ZERO = 128
BIG_BIN_GAP = 2  # big: the side's bin lies more than this above the median's (side >= 4x the median side)
# the frame's counters (``reset_frame_counters``): blocks finished, boxes per bin; and its grid parameters
COUNTER_DONE, COUNTER_BIG = 0, 1
GRID_CELL, GRID_BIG_BIN = 0, 1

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
    """floor(centre / h), clamped to +-CELL_LIMIT; a NaN (only from inputs the status flags refuse) goes to the
    lower clamp rather than to an undefined conversion."""
    q = (0.5 * (float64(lo) + float64(hi))) / h
    if not q >= -CELL_LIMIT:
        return np.int32(-CELL_LIMIT)
    if not q <= CELL_LIMIT:
        return np.int32(CELL_LIMIT)
    return np.int32(math.floor(q))


@cuda.jit(device=True, inline=True)
def box_side(lo, hi, i):
    """Largest side of box i in float64 (the difference of two float32 is exact there); 0 if not finite."""
    side = 0.0
    for a in range(3):
        side = max(side, float64(hi[i, a]) - float64(lo[i, a]))
    return side if math.isfinite(side) else 0.0


@cuda.jit(device=True, inline=True)
def side_bin(side):
    """The power-of-two bin of a box side (the same formula decides "big" in every kernel)."""
    if not side > 0.0:
        return 0
    return min(SIDE_BINS - 1, max(0, int(math.floor(math.log2(side))) + SIDE_BIN_ZERO))


@cuda.jit
def reset_frame_counters(counters, bin_count, bin_max):
    """One block: the frame's counters to zero, before anything uses them."""
    for b in range(cuda.threadIdx.x, SIDE_BINS, cuda.blockDim.x):
        bin_count[b] = 0
        bin_max[b] = 0.0
    if cuda.threadIdx.x == 0:
        for c in range(counters.shape[0]):
            counters[c] = 0


@cuda.jit
def bounds_and_cell_size(x0, x1, radius, lo, hi, status, counters, bin_count, bin_max, grid, bucket_count):
    """Stage 1, the side histogram, and (last block) the big-box threshold and the cell size h; also zeroes the
    bucket counts that ``hash_cells`` increments."""
    block_count = cuda.shared.array(SIDE_BINS, dtype=np.int32)
    block_max = cuda.shared.array(SIDE_BINS, dtype=np.float64)
    is_last = cuda.shared.array(1, dtype=np.int32)
    tid = cuda.threadIdx.x
    for b in range(tid, SIDE_BINS, cuda.blockDim.x):
        block_count[b] = 0
        block_max[b] = 0.0
    cuda.syncthreads()
    i = cuda.grid(1)
    n = x0.shape[0]
    if i < n:
        write_swept_bounds(x0, x1, radius, lo, hi, i, status)
        side = box_side(lo, hi, i)
        b = side_bin(side)
        cuda.atomic.add(block_count, b, 1)
        cuda.atomic.max(block_max, b, side)
    for b in range(i, bucket_count.shape[0], cuda.gridsize(1)):
        bucket_count[b] = 0
    cuda.syncthreads()
    for b in range(tid, SIDE_BINS, cuda.blockDim.x):
        if block_count[b] > 0:  # a block's boxes fill a few bins: a few global atomics per block
            cuda.atomic.add(bin_count, b, block_count[b])
            cuda.atomic.max(bin_max, b, block_max[b])
    cuda.threadfence()  # publish this block's bins before taking a ticket
    cuda.syncthreads()
    if tid == 0:
        is_last[0] = 1 if cuda.atomic.add(counters, COUNTER_DONE, 1) == cuda.gridDim.x - 1 else 0
    cuda.syncthreads()
    if is_last[0] and tid == 0:
        cuda.threadfence()
        # the median side's bin, then the first bin of big boxes and the largest side below it
        half = (n + 1) // 2
        seen = 0
        median_bin = 0
        for b in range(SIDE_BINS):
            seen += bin_count[b]
            if seen >= half:
                median_bin = b
                break
        big_bin = median_bin + BIG_BIN_GAP + 1
        h = 0.0
        for b in range(min(big_bin, SIDE_BINS)):
            h = max(h, bin_max[b])
        grid[GRID_CELL] = h * CELL_MARGIN if h > 0.0 else 1.0
        grid[GRID_BIG_BIN] = big_bin


@cuda.jit
def hash_cells(lo, hi, grid, cells, bucket, rank, bucket_count, big_ids, counters):
    """Small boxes: cell, bucket and rank in the bucket; big boxes: a slot in the big list (bucket -1)."""
    i = cuda.grid(1)
    if i >= lo.shape[0]:
        return
    if side_bin(box_side(lo, hi, i)) >= grid[GRID_BIG_BIN]:
        big_ids[cuda.atomic.add(counters, COUNTER_BIG, 1)] = i
        bucket[i] = -1
        return
    h = grid[GRID_CELL]
    for a in range(3):
        cells[i, a] = cell_coordinate(lo[i, a], hi[i, a], h)
    b = bucket_of(cells[i, 0], cells[i, 1], cells[i, 2], bucket_count.shape[0] - 1)
    bucket[i] = b
    rank[i] = cuda.atomic.add(bucket_count, b, 1)  # the old value: this particle's place in its bucket


@cuda.jit
def scatter_to_buckets(bucket, rank, bucket_start, cells, sorted_id, sorted_cells):
    i = cuda.grid(1)
    if i >= bucket.shape[0] or bucket[i] < 0:
        return
    slot = bucket_start[bucket[i]] + rank[i]
    sorted_id[slot] = i
    for a in range(3):
        sorted_cells[slot, a] = cells[i, a]


@cuda.jit(device=True, inline=True)
def record_hit(write, x0, x1, radius, i, j, slot, end_slot, pairs, toi):
    """With write, the pair's slot (False if it would pass end_slot: the count pass disagreed)."""
    if write:
        if slot >= end_slot:
            return False
        write_pair(x0, x1, radius, i, j, slot, pairs, toi)
    return True


@cuda.jit(device=True)
def neighbour_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, bucket, big_ids, counters,
                   excl_off, excl_nbr, x0, x1, radius, first_slot, end_slot, pairs, toi, write):
    """Candidates i owns: (i, j > i) in the 27 cells around a small i's, then i against the big list;
    with write, their slots from first_slot on.

    Returns the number found, or -1 if writing would pass end_slot (the count pass disagreed).
    """
    hits = 0
    small = bucket[i] >= 0
    if small:
        mask = bucket_start.shape[0] - 2  # bucket_start holds T + 1 entries
        cx = cells[i, 0]
        cy = cells[i, 1]
        cz = cells[i, 2]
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
                            if not record_hit(write, x0, x1, radius, i, j, first_slot + hits, end_slot, pairs, toi):
                                return -1
                            hits += 1
    for q in range(counters[COUNTER_BIG]):
        j = big_ids[q]
        # a small particle owns its pairs with every big one; a big one those with bigger-indexed big ones
        if j != i and (small or j > i) and is_candidate(lo, hi, excl_off, excl_nbr, i, j):
            if not record_hit(write, x0, x1, radius, i, j, first_slot + hits, end_slot, pairs, toi):
                return -1
            hits += 1
    return hits


@cuda.jit
def count_grid(lo, hi, cells, bucket_start, sorted_id, sorted_cells, bucket, big_ids, counters, excl_off, excl_nbr,
               x0, x1, radius, unused_pairs, unused_toi, counts):
    """Pass 1.  The emit pass's arguments are passed too (never written: write is False) so that
    both passes compile the one ``neighbour_hits`` walk with the same types."""
    i = cuda.grid(1)
    if i < lo.shape[0]:
        counts[i] = neighbour_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, bucket, big_ids, counters,
                                   excl_off, excl_nbr, x0, x1, radius, 0, 0, unused_pairs, unused_toi, False)


@cuda.jit
def emit_grid(lo, hi, cells, bucket_start, sorted_id, sorted_cells, bucket, big_ids, counters, excl_off, excl_nbr,
              x0, x1, radius, offsets, pairs, toi, status):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i >= n:
        return
    first = offsets[i]
    full_end = offsets[i + 1]
    end = writable_end(offsets, i, n, pairs, status)
    found = neighbour_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, bucket, big_ids, counters,
                           excl_off, excl_nbr, x0, x1, radius, first, end, pairs, toi, True)
    check_found(status, found, first, full_end, end)  # never silently: the caller discards the results
