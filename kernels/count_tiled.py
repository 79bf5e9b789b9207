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
v3    ``count_balanced_tiled_x2`` (this module)   register blocking: each thread owns two
                                                  primitives a block apart and tests each
                                                  partner it reads from the tile against
                                                  both, so a shared-memory read serves
                                                  two tests
v4    ``count_balanced_tiled_x4`` (this module)   every thread of the block reads the same
                                                  tile element at once (a broadcast, not
                                                  32 addresses), and tests it against the
                                                  four consecutive primitives it owns; a
                                                  range test only in tiles that straddle
                                                  an owner's range ends
v5    ``count_balanced_tiled_x4_aos``             v4 with the tile as rows of six floats
      (this module)                               read through unsigned indices: one
                                                  address per partner, no negative-index
                                                  wrap; the partner's index computed only
                                                  on a hit
v6    ``count_balanced_tiled_x4_split``           v5 with each owner block's tiles split
      (this module)                               over several blocks (a 2D grid; partial
                                                  counts added atomically), so that mid-
                                                  size frames fill the GPU
====  ==========================================  =========================================

Why tiles work for the balanced rule: thread i tests partners i + 1 .. i + K_i
(wrapping), so the threads of a block b0 .. b0 + B - 1 together need the
contiguous run b0 + 1 .. b0 + B - 1 + K.  The block loads that run B boxes at
a time (one per thread, coalesced) and each thread tests the part of the tile
that falls in its own range: every partner box is read from global memory once
per block instead of once per thread.  The tile is the block size (dynamic
shared memory, 24 bytes a thread), so the block size can be swept.

What each version was predicted to do and did is in ``figures/PERF_NOTES.md`` (measurements live there,
with their device and date, not here).  In short:

v2's tile saves little: v1's partner loads are already coalesced (a warp reads 32
consecutive boxes for each k) and hit L1.  v4 was predicted to reach half the roofline
and did no better than v1.  The PTX says why
(``NUMBA_ENABLE_CUDASIM=0 python -m validation.bench.ptx_inner_loop`` compiles for sm_90
without a GPU):
Numba wraps every *signed* index for Python's negative indexing, a shift, an and
and an add in 64 bits per load, so v4 spends 51 instructions (39 of them 64-bit)
loading each tile partner before it tests it against its four owners, as many as
the four tests themselves (about 13 each).  v5 reads the tile through unsigned
indices: 14 instructions (3 of them 64-bit) per partner, the six loads at fixed
offsets from one address.  With four tests of about 13, a partner then costs
about 66 PTX instructions for four tests, 16.5 a test against the roofline's 19.4,
so v5 is predicted to be bound by its comparisons, as the roofline is (the roofline
has no branches; v5 branches once a test), once the GPU is full.

v6 is v5 for frames too small to fill the GPU: with four owners a thread and 128
threads a block, 96K particles make 188 blocks for 132 SMs, one or two blocks (four to
eight warps) an SM, too few to hide the latency of shared memory and of the loop.  v6
splits each owner block's tiles into S shares on a second grid axis (S chosen so that
the grid holds about eight blocks an SM) and adds the partial counts with atomics: the
same loads and tests per tile, S times the warps.

v3-v6 are not methods of ``detect`` (pass 2 would need the same blocking);
they are checked against the reference counts in ``tests/test_tuned.py`` and
timed beside v1 and v2 by ``validation.bench`` (``count_versions``), after the
same check; v5's instruction counts are checked on its PTX by the same tests.

Napkin math for v4 (why broadcast plus four owners): the roofline's test is
about 18 instructions (6 additions standing in for loads, 6 comparisons, 5 ands,
1 add).  v2 issues 6 shared loads per test, each touching 32 addresses; an SM
serves one such warp-wide load per clock against four arithmetic instructions,
so its loads alone cost as much as the whole roofline test.  v4 issues the same
6 loads for 4 tests, and each is a broadcast, so the loads fall to 1.5 per test
and the comparisons dominate, as in the roofline.  What this missed is the
address arithmetic around each load, which v5 removes.

``emit_balanced_tiled`` is the direct emit (one thread per primitive, writing
from its scan offset) with the same tiles.
"""

from __future__ import annotations

import numpy as np
from numba import cuda, uint32

from .count import count_balanced, is_excluded, num_partners_balanced
from .emit import check_found, writable_end, write_pair
from .backend import IS_SIMULATOR
from .inputs import blocks_for
from .example_args import BOXES, COUNTS, EXCLUSIONS

TPB_TILED = 128
TILE_FIELDS = 6  # lo x, y, z, hi x, y, z


def tile_bytes(threads_per_block: int) -> int:
    """Dynamic shared memory a tiled launch needs."""
    return TILE_FIELDS * threads_per_block * 4


@cuda.jit(device=True)
def load_tile(lo, hi, tile, base, tid, size, n):
    """Thread tid stages partner position base + tid (wrapped) in the block's tile, structure of arrays;
    returns once the whole tile is loaded."""
    j = (base + tid) % n
    tile[tid] = lo[j, 0]
    tile[size + tid] = lo[j, 1]
    tile[2 * size + tid] = lo[j, 2]
    tile[3 * size + tid] = hi[j, 0]
    tile[4 * size + tid] = hi[j, 1]
    tile[5 * size + tid] = hi[j, 2]
    cuda.syncthreads()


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
        load_tile(lo, hi, tile, base, tid, size, n)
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
def emit_balanced_tiled(lo, hi, excl_off, excl_nbr, x0, x1, radius, offsets, pairs, toi, status):
    i = cuda.grid(1)
    n = lo.shape[0]
    first = offsets[min(i, n)]
    full_end = offsets[min(i + 1, n)]
    end = full_end
    if i < n:
        end = writable_end(offsets, i, n, pairs, status)
    found = tiled_walk(lo, hi, excl_off, excl_nbr, x0, x1, radius, first, end, pairs, toi, True)
    if i < n:
        check_found(status, found, first, full_end, end)


@cuda.jit(device=True, inline=True)
def tile_range(i, k, base, size):
    """The part [first, end) of the tile starting at partner position ``base`` that primitive i (k partners)
    tests; (size, 0) when there is none, so that min/max over several ranges ignore it."""
    first = max(0, i + 1 - base)
    end = min(size, i + k + 1 - base)
    if end <= first:
        return size, 0
    return first, end


@cuda.jit
def count_balanced_tiled_x2(lo, hi, excl_off, excl_nbr, counts):
    """Pass 1, v3: thread t of block b owns primitives b * 2B + t and b * 2B + t + B (B = block size)."""
    tile = cuda.shared.array(0, dtype=np.float32)
    size = cuda.blockDim.x
    tid = cuda.threadIdx.x
    b0 = cuda.blockIdx.x * 2 * size
    n = lo.shape[0]
    i0 = b0 + tid
    i1 = i0 + size
    k0 = num_partners_balanced(i0, n) if i0 < n else 0
    k1 = num_partners_balanced(i1, n) if i1 < n else 0
    r0 = min(i0, n - 1)  # inactive owners read a valid row and test nothing (k = 0)
    r1 = min(i1, n - 1)
    ax, ay, az = lo[r0, 0], lo[r0, 1], lo[r0, 2]
    bx, by, bz = hi[r0, 0], hi[r0, 1], hi[r0, 2]
    cx, cy, cz = lo[r1, 0], lo[r1, 1], lo[r1, 2]
    dx, dy, dz = hi[r1, 0], hi[r1, 1], hi[r1, 2]
    k_max = num_partners_balanced(0, n)
    reach = min(b0 + 2 * size, n) - 1 + k_max
    hits0 = 0
    hits1 = 0
    base = b0 + 1
    while base <= reach:
        load_tile(lo, hi, tile, base, tid, size, n)
        s0, e0 = tile_range(i0, k0, base, size)
        s1, e1 = tile_range(i1, k1, base, size)
        for e in range(min(s0, s1), max(e0, e1)):
            plx = tile[e]
            ply = tile[size + e]
            plz = tile[2 * size + e]
            phx = tile[3 * size + e]
            phy = tile[4 * size + e]
            phz = tile[5 * size + e]
            if s0 <= e < e0:
                if ((ax <= phx) & (plx <= bx) & (ay <= phy) & (ply <= by) & (az <= phz) & (plz <= bz)):
                    j = base + e
                    if j >= n:
                        j -= n
                    if not is_excluded(excl_off, excl_nbr, i0, j):
                        hits0 += 1
            if s1 <= e < e1:
                if ((cx <= phx) & (plx <= dx) & (cy <= phy) & (ply <= dy) & (cz <= phz) & (plz <= dz)):
                    j = base + e
                    if j >= n:
                        j -= n
                    if not is_excluded(excl_off, excl_nbr, i1, j):
                        hits1 += 1
        cuda.syncthreads()
        base += size
    if i0 < n:
        counts[i0] = hits0
    if i1 < n:
        counts[i1] = hits1


OWNED_X4 = 4  # consecutive primitives a thread owns in v4 and v5 (owner_box, store_owned_counts: four)


@cuda.jit(device=True, inline=True)
def owned_hit(ax, ay, az, bx, by, bz, plx, ply, plz, phx, phy, phz, i, k, p, j, excl_off, excl_nbr, check_range):
    """1 if owned box (a, b) of primitive i (k partners) and tile box (pl, ph) at unwrapped partner position p
    (index j) are a candidate pair, else 0.  check_range=False where the whole tile lies in i's range."""
    d = p - i
    in_range = True
    if check_range:
        in_range = (d >= 1) & (d <= k)
    if in_range & (ax <= phx) & (plx <= bx) & (ay <= phy) & (ply <= by) & (az <= phz) & (plz <= bz):
        if not is_excluded(excl_off, excl_nbr, i, j):
            return 1
    return 0


@cuda.jit(device=True, inline=True)
def owner_box(lo, hi, i, n):
    """(k, box) of owned primitive i: its partner count and its six bounds.  An owner past the end (i >= n)
    reads a valid row and owns no partners (k = 0), so it tests nothing but still reaches every barrier."""
    k = num_partners_balanced(i, n) if i < n else 0
    r = min(i, n - 1)
    return k, lo[r, 0], lo[r, 1], lo[r, 2], hi[r, 0], hi[r, 1], hi[r, 2]


@cuda.jit(device=True, inline=True)
def store_owned_counts(counts, i0, n, h0, h1, h2, h3):
    """The counts of the four consecutive owners i0 .. i0 + 3 that exist."""
    if i0 < n:
        counts[i0] = h0
    if i0 + 1 < n:
        counts[i0 + 1] = h1
    if i0 + 2 < n:
        counts[i0 + 2] = h2
    if i0 + 3 < n:
        counts[i0 + 3] = h3


@cuda.jit(device=True, inline=True)
def whole_tile_in_range(i, k, base, size):
    return (base >= i + 1) & (base + size - 1 <= i + k)


@cuda.jit
def count_balanced_tiled_x4(lo, hi, excl_off, excl_nbr, counts):
    """Pass 1, v4: thread t of block b owns the four consecutive primitives b * 4B + 4t .. + 3, and every
    thread of the block reads the same tile element at the same time (a shared-memory broadcast)."""
    tile = cuda.shared.array(0, dtype=np.float32)
    size = cuda.blockDim.x
    tid = cuda.threadIdx.x
    b0 = cuda.blockIdx.x * OWNED_X4 * size
    n = lo.shape[0]
    i0 = b0 + OWNED_X4 * tid
    i1 = i0 + 1
    i2 = i0 + 2
    i3 = i0 + 3
    k0, a0x, a0y, a0z, b0x, b0y, b0z = owner_box(lo, hi, i0, n)
    k1, a1x, a1y, a1z, b1x, b1y, b1z = owner_box(lo, hi, i1, n)
    k2, a2x, a2y, a2z, b2x, b2y, b2z = owner_box(lo, hi, i2, n)
    k3, a3x, a3y, a3z, b3x, b3y, b3z = owner_box(lo, hi, i3, n)
    reach = min(b0 + OWNED_X4 * size, n) - 1 + num_partners_balanced(0, n)
    h0 = 0
    h1 = 0
    h2 = 0
    h3 = 0
    base = b0 + 1
    while base <= reach:
        load_tile(lo, hi, tile, base, tid, size, n)
        # the common case: the whole tile lies inside all four owners' partner ranges, so no range tests
        full = (whole_tile_in_range(i0, k0, base, size) & whole_tile_in_range(i3, k3, base, size)
                & whole_tile_in_range(i1, k1, base, size) & whole_tile_in_range(i2, k2, base, size))
        for e in range(size):
            plx = tile[e]
            ply = tile[size + e]
            plz = tile[2 * size + e]
            phx = tile[3 * size + e]
            phy = tile[4 * size + e]
            phz = tile[5 * size + e]
            p = base + e
            j = p - n if p >= n else p
            # the two branches differ only in the literal check_range: each inlines to its own loop body,
            # so the common one carries no range test at all (a runtime flag would leave it in)
            if full:
                h0 += owned_hit(a0x, a0y, a0z, b0x, b0y, b0z, plx, ply, plz, phx, phy, phz, i0, k0, p, j,
                                excl_off, excl_nbr, False)
                h1 += owned_hit(a1x, a1y, a1z, b1x, b1y, b1z, plx, ply, plz, phx, phy, phz, i1, k1, p, j,
                                excl_off, excl_nbr, False)
                h2 += owned_hit(a2x, a2y, a2z, b2x, b2y, b2z, plx, ply, plz, phx, phy, phz, i2, k2, p, j,
                                excl_off, excl_nbr, False)
                h3 += owned_hit(a3x, a3y, a3z, b3x, b3y, b3z, plx, ply, plz, phx, phy, phz, i3, k3, p, j,
                                excl_off, excl_nbr, False)
            else:
                h0 += owned_hit(a0x, a0y, a0z, b0x, b0y, b0z, plx, ply, plz, phx, phy, phz, i0, k0, p, j,
                                excl_off, excl_nbr, True)
                h1 += owned_hit(a1x, a1y, a1z, b1x, b1y, b1z, plx, ply, plz, phx, phy, phz, i1, k1, p, j,
                                excl_off, excl_nbr, True)
                h2 += owned_hit(a2x, a2y, a2z, b2x, b2y, b2z, plx, ply, plz, phx, phy, phz, i2, k2, p, j,
                                excl_off, excl_nbr, True)
                h3 += owned_hit(a3x, a3y, a3z, b3x, b3y, b3z, plx, ply, plz, phx, phy, phz, i3, k3, p, j,
                                excl_off, excl_nbr, True)
        cuda.syncthreads()
        base += size
    store_owned_counts(counts, i0, n, h0, h1, h2, h3)


# --- v5: v4 with its index arithmetic cut down ------------------------------------------------------


@cuda.jit(device=True, inline=True)
def load_tile_aos(lo, hi, tile, base, tid, n):
    """Thread tid stages partner position base + tid (wrapped) as the six floats tile[6 tid .. 6 tid + 5]."""
    j = (base + tid) % n
    q = uint32(TILE_FIELDS) * uint32(tid)
    tile[q] = lo[j, 0]
    tile[q + uint32(1)] = lo[j, 1]
    tile[q + uint32(2)] = lo[j, 2]
    tile[q + uint32(3)] = hi[j, 0]
    tile[q + uint32(4)] = hi[j, 1]
    tile[q + uint32(5)] = hi[j, 2]
    cuda.syncthreads()


@cuda.jit(device=True, inline=True)
def owned_hit_at(ax, ay, az, bx, by, bz, plx, ply, plz, phx, phy, phz, i, k, p, n, excl_off, excl_nbr, check_range):
    """``owned_hit``, but the partner's index is worked out from its unwrapped position p only on a hit."""
    in_range = True
    if check_range:
        d = p - i
        in_range = (d >= 1) & (d <= k)
    if in_range & (ax <= phx) & (plx <= bx) & (ay <= phy) & (ply <= by) & (az <= phz) & (plz <= bz):
        j = p - n if p >= n else p
        if not is_excluded(excl_off, excl_nbr, i, j):
            return 1
    return 0


@cuda.jit
def count_balanced_tiled_x4_aos(lo, hi, excl_off, excl_nbr, counts):
    """Pass 1, v5: v4's ownership and broadcasts, with the tile as rows of six floats read through unsigned
    indices (one address a partner, the six loads at fixed offsets from it) and the partner's index
    computed only on a hit."""
    tile = cuda.shared.array(0, dtype=np.float32)
    size = cuda.blockDim.x
    tid = cuda.threadIdx.x
    b0 = cuda.blockIdx.x * OWNED_X4 * size
    n = lo.shape[0]
    i0 = b0 + OWNED_X4 * tid
    i1 = i0 + 1
    i2 = i0 + 2
    i3 = i0 + 3
    k0, a0x, a0y, a0z, b0x, b0y, b0z = owner_box(lo, hi, i0, n)
    k1, a1x, a1y, a1z, b1x, b1y, b1z = owner_box(lo, hi, i1, n)
    k2, a2x, a2y, a2z, b2x, b2y, b2z = owner_box(lo, hi, i2, n)
    k3, a3x, a3y, a3z, b3x, b3y, b3z = owner_box(lo, hi, i3, n)
    reach = min(b0 + OWNED_X4 * size, n) - 1 + num_partners_balanced(0, n)
    h0 = 0
    h1 = 0
    h2 = 0
    h3 = 0
    base = b0 + 1
    while base <= reach:
        load_tile_aos(lo, hi, tile, base, tid, n)
        full = (whole_tile_in_range(i0, k0, base, size) & whole_tile_in_range(i3, k3, base, size)
                & whole_tile_in_range(i1, k1, base, size) & whole_tile_in_range(i2, k2, base, size))
        for e in range(size):
            # an unsigned index: Numba wraps a signed one for Python's negative indexing (a shift, an and
            # and an add in 64 bits per load), which cost v4 more instructions than its tests
            q = uint32(TILE_FIELDS) * uint32(e)
            plx = tile[q]
            ply = tile[q + uint32(1)]
            plz = tile[q + uint32(2)]
            phx = tile[q + uint32(3)]
            phy = tile[q + uint32(4)]
            phz = tile[q + uint32(5)]
            p = base + e
            if full:
                h0 += owned_hit_at(a0x, a0y, a0z, b0x, b0y, b0z, plx, ply, plz, phx, phy, phz, i0, k0, p, n,
                                   excl_off, excl_nbr, False)
                h1 += owned_hit_at(a1x, a1y, a1z, b1x, b1y, b1z, plx, ply, plz, phx, phy, phz, i1, k1, p, n,
                                   excl_off, excl_nbr, False)
                h2 += owned_hit_at(a2x, a2y, a2z, b2x, b2y, b2z, plx, ply, plz, phx, phy, phz, i2, k2, p, n,
                                   excl_off, excl_nbr, False)
                h3 += owned_hit_at(a3x, a3y, a3z, b3x, b3y, b3z, plx, ply, plz, phx, phy, phz, i3, k3, p, n,
                                   excl_off, excl_nbr, False)
            else:
                h0 += owned_hit_at(a0x, a0y, a0z, b0x, b0y, b0z, plx, ply, plz, phx, phy, phz, i0, k0, p, n,
                                   excl_off, excl_nbr, True)
                h1 += owned_hit_at(a1x, a1y, a1z, b1x, b1y, b1z, plx, ply, plz, phx, phy, phz, i1, k1, p, n,
                                   excl_off, excl_nbr, True)
                h2 += owned_hit_at(a2x, a2y, a2z, b2x, b2y, b2z, plx, ply, plz, phx, phy, phz, i2, k2, p, n,
                                   excl_off, excl_nbr, True)
                h3 += owned_hit_at(a3x, a3y, a3z, b3x, b3y, b3z, plx, ply, plz, phx, phy, phz, i3, k3, p, n,
                                   excl_off, excl_nbr, True)
        cuda.syncthreads()
        base += size
    store_owned_counts(counts, i0, n, h0, h1, h2, h3)


# --- v6: v5 with each owner block's partner range split across several blocks -----------------------------


@cuda.jit
def count_balanced_tiled_x4_split(lo, hi, excl_off, excl_nbr, counts):
    """Pass 1, v6: v5's inner loop, but block (b, s) of a 2D grid takes only the s-th of gridDim.y equal
    shares of owner block b's tiles and adds its four owners' partial counts atomically (counts start at
    zero: ``zero_counts`` first).  At 96K particles v5 has 188 blocks for 132 SMs, too few warps to hide the
    shared-memory latency; v6 multiplies the blocks by the split without changing any thread's work per
    tile."""
    tile = cuda.shared.array(0, dtype=np.float32)
    size = cuda.blockDim.x
    tid = cuda.threadIdx.x
    b0 = cuda.blockIdx.x * OWNED_X4 * size
    n = lo.shape[0]
    i0 = b0 + OWNED_X4 * tid
    i1 = i0 + 1
    i2 = i0 + 2
    i3 = i0 + 3
    k0, a0x, a0y, a0z, b0x, b0y, b0z = owner_box(lo, hi, i0, n)
    k1, a1x, a1y, a1z, b1x, b1y, b1z = owner_box(lo, hi, i1, n)
    k2, a2x, a2y, a2z, b2x, b2y, b2z = owner_box(lo, hi, i2, n)
    k3, a3x, a3y, a3z, b3x, b3y, b3z = owner_box(lo, hi, i3, n)
    reach = min(b0 + OWNED_X4 * size, n) - 1 + num_partners_balanced(0, n)
    tiles = (reach - b0 + size - 1) // size  # tiles from b0 + 1 to reach
    share = (tiles + cuda.gridDim.y - 1) // cuda.gridDim.y
    first_tile = cuda.blockIdx.y * share
    h0 = 0
    h1 = 0
    h2 = 0
    h3 = 0
    base = b0 + 1 + first_tile * size
    end = min(reach, b0 + (first_tile + share) * size)
    while base <= end:
        load_tile_aos(lo, hi, tile, base, tid, n)
        full = (whole_tile_in_range(i0, k0, base, size) & whole_tile_in_range(i3, k3, base, size)
                & whole_tile_in_range(i1, k1, base, size) & whole_tile_in_range(i2, k2, base, size))
        for e in range(size):
            q = uint32(TILE_FIELDS) * uint32(e)
            plx = tile[q]
            ply = tile[q + uint32(1)]
            plz = tile[q + uint32(2)]
            phx = tile[q + uint32(3)]
            phy = tile[q + uint32(4)]
            phz = tile[q + uint32(5)]
            p = base + e
            if full:
                h0 += owned_hit_at(a0x, a0y, a0z, b0x, b0y, b0z, plx, ply, plz, phx, phy, phz, i0, k0, p, n,
                                   excl_off, excl_nbr, False)
                h1 += owned_hit_at(a1x, a1y, a1z, b1x, b1y, b1z, plx, ply, plz, phx, phy, phz, i1, k1, p, n,
                                   excl_off, excl_nbr, False)
                h2 += owned_hit_at(a2x, a2y, a2z, b2x, b2y, b2z, plx, ply, plz, phx, phy, phz, i2, k2, p, n,
                                   excl_off, excl_nbr, False)
                h3 += owned_hit_at(a3x, a3y, a3z, b3x, b3y, b3z, plx, ply, plz, phx, phy, phz, i3, k3, p, n,
                                   excl_off, excl_nbr, False)
            else:
                h0 += owned_hit_at(a0x, a0y, a0z, b0x, b0y, b0z, plx, ply, plz, phx, phy, phz, i0, k0, p, n,
                                   excl_off, excl_nbr, True)
                h1 += owned_hit_at(a1x, a1y, a1z, b1x, b1y, b1z, plx, ply, plz, phx, phy, phz, i1, k1, p, n,
                                   excl_off, excl_nbr, True)
                h2 += owned_hit_at(a2x, a2y, a2z, b2x, b2y, b2z, plx, ply, plz, phx, phy, phz, i2, k2, p, n,
                                   excl_off, excl_nbr, True)
                h3 += owned_hit_at(a3x, a3y, a3z, b3x, b3y, b3z, plx, ply, plz, phx, phy, phz, i3, k3, p, n,
                                   excl_off, excl_nbr, True)
        cuda.syncthreads()
        base += size
    add_owned_counts(counts, i0, n, h0, h1, h2, h3)


@cuda.jit(device=True, inline=True)
def add_owned_counts(counts, i0, n, h0, h1, h2, h3):
    """v6's partial counts of the four owners, added (a split's share); zeros are not added."""
    if i0 < n and h0:
        cuda.atomic.add(counts, i0, h0)
    if i0 + 1 < n and h1:
        cuda.atomic.add(counts, i0 + 1, h1)
    if i0 + 2 < n and h2:
        cuda.atomic.add(counts, i0 + 2, h2)
    if i0 + 3 < n and h3:
        cuda.atomic.add(counts, i0 + 3, h3)


@cuda.jit
def zero_counts(counts):
    i = cuda.grid(1)
    if i < counts.shape[0]:
        counts[i] = 0


# blocks v6 aims for: enough to keep every SM's warp slots busy (8 resident blocks of 128 threads per SM)
SPLIT_TARGET_BLOCKS_PER_SM = 8


def split_of(n: int, threads_per_block: int) -> int:
    """How many shares v6 splits each owner block's tiles into, for this GPU (2 in the simulator)."""
    owner_blocks = blocks_for(n, OWNED_X4 * threads_per_block)
    if IS_SIMULATOR:
        return 2
    sms = cuda.get_current_device().MULTIPROCESSOR_COUNT
    tiles = max(1, (num_partners_balanced_host(n) + OWNED_X4 * threads_per_block) // threads_per_block)
    return int(max(1, min(tiles, (SPLIT_TARGET_BLOCKS_PER_SM * sms + owner_blocks - 1) // owner_blocks)))


def num_partners_balanced_host(n: int) -> int:
    return (n - 1) // 2 + (1 if n % 2 == 0 else 0)


def launch_count_version(version: str, d_lo, d_hi, d_off, d_nbr, d_counts, threads_per_block: int = TPB_TILED):
    """Run pass 1 as one of ``COUNT_VERSIONS`` on prepared boxes (the harness behind tests and ``validation.bench``)."""
    n = d_lo.shape[0]
    tpb = int(threads_per_block)
    if version == "v1":
        count_balanced[blocks_for(n, tpb), tpb](d_lo, d_hi, d_off, d_nbr, d_counts)
    elif version == "v2":
        if not _UNUSED:  # v2's one-walk kernel takes the emit pass's arguments; made once, never written
            _UNUSED.extend([cuda.device_array(1, np.float32), cuda.device_array((1, 2), np.int64),
                            cuda.device_array(1, np.float32)])
        radius, pairs, toi = _UNUSED
        count_balanced_tiled[blocks_for(n, tpb), tpb, 0, tile_bytes(tpb)](
            d_lo, d_hi, d_off, d_nbr, d_lo, d_lo, radius, pairs, toi, d_counts)
    elif version == "v3":
        count_balanced_tiled_x2[blocks_for(n, 2 * tpb), tpb, 0, tile_bytes(tpb)](d_lo, d_hi, d_off, d_nbr,
                                                                                 d_counts)
    elif version == "v4":
        count_balanced_tiled_x4[blocks_for(n, OWNED_X4 * tpb), tpb, 0, tile_bytes(tpb)](d_lo, d_hi, d_off, d_nbr,
                                                                                      d_counts)
    elif version == "v5":
        count_balanced_tiled_x4_aos[blocks_for(n, OWNED_X4 * tpb), tpb, 0, tile_bytes(tpb)](d_lo, d_hi, d_off,
                                                                                          d_nbr, d_counts)
    elif version == "v6":
        zero_counts[blocks_for(n, 256), 256](d_counts)
        count_balanced_tiled_x4_split[(blocks_for(n, OWNED_X4 * tpb), split_of(n, tpb)), tpb, 0, tile_bytes(tpb)](
            d_lo, d_hi, d_off, d_nbr, d_counts)
    else:
        raise ValueError(f"version must be one of {COUNT_VERSIONS}, got {version!r}")


COUNT_VERSIONS = ("v1", "v2", "v3", "v4", "v5", "v6")
_UNUSED: list = []


def compile_examples() -> dict:
    """Example arguments of this module's kernels that no method launches (v3-v6 of ``COUNT_VERSIONS``), for
    ``validation.bench.compile_check``."""
    count_args = (BOXES, BOXES, *EXCLUSIONS, COUNTS)
    return {count_balanced_tiled_x2: count_args, count_balanced_tiled_x4: count_args,
            count_balanced_tiled_x4_aos: count_args, count_balanced_tiled_x4_split: count_args, zero_counts: (COUNTS,)}
