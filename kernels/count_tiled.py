"""Stage 2 and 4, tuned: the balanced all-pairs passes with partner boxes staged in shared memory.

Versions side by side (same partners, same output; ``tests/test_tuned.py`` and
``validation.bench`` check every version against the float64 reference before
timing it):

====  ==========================================  =========================================
ver.  kernel                                      what it changes
====  ==========================================  =========================================
v1    ``count.count_balanced``                    the paper's Algorithm 1 as written: each
                                                  test loads both boxes from global memory
                                                  ((n, 3) rows) and short-circuits
v2    ``count_balanced_tiled`` (this module)      own box in registers; the block's
                                                  partners staged tile by tile in shared
                                                  memory (structure of arrays), read by
                                                  all its threads; the six comparisons
                                                  combined without branches
====  ==========================================  =========================================

Why tiles work for the balanced rule: thread i tests partners i + 1 .. i + K_i
(wrapping), so the threads of a block b0 .. b0 + B - 1 together need the
contiguous run b0 + 1 .. b0 + B - 1 + K.  The block loads that run B boxes at
a time (one per thread, coalesced) and each thread tests the part of the tile
that falls in its own range: every partner box is read from global memory once
per block instead of once per thread.  The tile is the block size (dynamic
shared memory, 24 bytes a thread), so the block size can be swept.

Measured (NVIDIA H100, ``figures/bench.json``, 2026-12-13): v2 beats v1 at 24K
particles (count 1.77 against 2.44 ms) but not at 96K (15.3 against 13.3 ms);
both stay at 16-25% of the AABB-test roofline.  v1's partner loads are already
coalesced (a warp reads 32 consecutive boxes for each k) and hit L1, so the tile
saves little traffic and adds barriers; what would pay next is register
blocking (each thread testing a loaded partner against several own boxes).

``emit_balanced_tiled`` is the direct emit (one thread per primitive, writing
from its scan offset) with the same tiles.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

from .count import is_excluded, num_partners_balanced
from .emit import write_pair

TPB_TILED = 128
TILE_FIELDS = 6  # lo x, y, z, hi x, y, z


def tile_bytes(threads_per_block: int) -> int:
    """Dynamic shared memory a tiled launch needs."""
    return TILE_FIELDS * threads_per_block * 4


@cuda.jit(device=True)
def tiled_walk(lo, hi, excl_off, excl_nbr, x0, x1, radius, first_slot, end_slot, pairs, toi, write):
    """Candidates of thread i among its balanced partners; with write, their slots from first_slot on.

    Every thread of the block must call this (it synchronises). Returns the
    number found (0 for threads past n), or -1 if writing would pass end_slot.
    """
    tile = cuda.shared.array(0, dtype=np.float32)
    size = cuda.blockDim.x
    tid = cuda.threadIdx.x
    b0 = cuda.blockIdx.x * size
    i = b0 + tid
    n = lo.shape[0]
    active = i < n
    k_i = 0
    lx = ly = lz = hx = hy = hz = np.float32(0.0)
    if active:
        k_i = num_partners_balanced(i, n)
        lx = lo[i, 0]
        ly = lo[i, 1]
        lz = lo[i, 2]
        hx = hi[i, 0]
        hy = hi[i, 1]
        hz = hi[i, 2]
    k_max = num_partners_balanced(0, n)  # thread 0 has the most partners; block-uniform bound
    reach = min(b0 + size, n) - 1 + k_max  # the furthest (unwrapped) partner of the block
    hits = 0
    overflow = False
    base = b0 + 1
    while base <= reach:
        j = (base + tid) % n
        tile[tid] = lo[j, 0]
        tile[size + tid] = lo[j, 1]
        tile[2 * size + tid] = lo[j, 2]
        tile[3 * size + tid] = hi[j, 0]
        tile[4 * size + tid] = hi[j, 1]
        tile[5 * size + tid] = hi[j, 2]
        cuda.syncthreads()
        if active and not overflow:
            e_first = max(0, i + 1 - base)
            e_end = min(size, i + k_i + 1 - base)
            for e in range(e_first, e_end):
                overlap = ((lx <= tile[3 * size + e]) & (tile[e] <= hx)
                           & (ly <= tile[4 * size + e]) & (tile[size + e] <= hy)
                           & (lz <= tile[5 * size + e]) & (tile[2 * size + e] <= hz))
                if overlap:
                    j = base + e
                    if j >= n:
                        j -= n
                    if not is_excluded(excl_off, excl_nbr, i, j):
                        if write:
                            if first_slot + hits >= end_slot:
                                overflow = True
                                break
                            write_pair(x0, x1, radius, i, j, first_slot + hits, pairs, toi)
                        hits += 1
        cuda.syncthreads()  # the tile is overwritten next round
        base += size
    if overflow:
        return -1
    return hits


@cuda.jit
def count_balanced_tiled(lo, hi, excl_off, excl_nbr, x0, x1, radius, unused_pairs, unused_toi, counts):
    """Pass 1, v2.  The emit pass's arguments are passed (never written) so both compile one walk."""
    hits = tiled_walk(lo, hi, excl_off, excl_nbr, x0, x1, radius, 0, 0, unused_pairs, unused_toi, False)
    i = cuda.grid(1)
    if i < lo.shape[0]:
        counts[i] = hits


@cuda.jit
def emit_balanced_tiled(lo, hi, excl_off, excl_nbr, x0, x1, radius, offsets, pairs, toi, mismatch):
    i = cuda.grid(1)
    n = lo.shape[0]
    first = offsets[min(i, n)]
    end = offsets[min(i + 1, n)]
    found = tiled_walk(lo, hi, excl_off, excl_nbr, x0, x1, radius, first, end, pairs, toi, True)
    if i < n and found != end - first:
        mismatch[0] = 1
