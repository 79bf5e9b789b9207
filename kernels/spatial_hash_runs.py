"""Beyond the paper: the spatial hash with each row of three cells stored as one run of consecutive buckets.

``kernels.spatial_hash`` hashes every cell on its own (three primes, xor), so the 27 cells around a particle
are 27 unrelated buckets, and its walk is 27 dependent chains: a bucket's start and end, then its entries.  On an
H100 that walk is about 80% of a 1M frame, waiting on its loads (``figures/PERF_NOTES.md``).  The sort-based
uniform grid, the standard particle method, does better there because its cells are numbered densely: the cells
of one row (a fixed y and z, three consecutive x) are consecutive in its sorted array, so a row is one range.

This module gets that property without a dense grid (whose size follows the frame's extent, not n):

    bucket(cx, cy, cz) = (row_hash(cy, cz) + cx) mod T

where ``row_hash`` mixes (cy * 19349663) xor (cz * 83492791) until its low bits are well spread.  So the cells
(cx - 1, cy, cz), (cx, cy, cz), (cx + 1, cy, cz) are the buckets b - 1, b, b + 1, and after the counting sort
their entries are one range of the sorted arrays, from ``bucket_start[b - 1]`` to ``bucket_start[b + 2]`` (two
ranges where the run wraps past T - 1; ``bucket_start[0]`` is 0, so the second starts at slot 0).  Over the 27
cells the walk is nine chains of two independent loads each, then a contiguous read, instead of 27 chains; over
half of them (the half shell below, as built) five; everything else (the boxes, the cell size, the big list, the counting sort, the fused scan and emit) is
``kernels.spatial_hash``'s, unchanged.

Why it is still exact, and counts each pair once (all 27 cells; the half shell's argument follows).  A partner
j whose box meets i's has its cell within one of
i's on every axis (``kernels.spatial_hash``), so its row (cy_j, cz_j) is one of i's nine and its cx_j one of
the three in that row's run: j's bucket is in the run, and j's slot in the run's range.  The walk accepts an
entry only if its row is the row being walked (two rows may share buckets, and a bucket may hold any row), so
j is accepted in exactly one of the nine rows, and within that row's run it appears once (T >= 4, so the run's
three buckets are distinct modulo T).  Its x needs no check: an entry of the right row but a far x (a row
longer than T cells, folded onto the run modulo T) has a box that meets nothing of i's, and the box test that
follows rejects it, as it rejects every near entry whose box does not meet.

Half the neighbourhood (``HALF_SHELL``, as built; KERNELS_RUNS_HALF_SHELL=0 walks all of it).  Every pair is
found by one of its two particles, so each need walk only half of the 27 cells, as molecular dynamics codes
walk a "half shell" of neighbour cells: a pair in two different cells belongs to the particle whose cell comes
first in (z, y, x) order, a pair in one cell to the lower index.  The cells after i's own are the 9 of the layer
above (three full runs), the 3 of the row above in its own layer (one run) and the one after it in its own row;
with its own cell that is five runs: the own row from cx (two cells, entries of its own cell owned only when
j > i, of any other x always: a far x of the same row fails the box test), then four runs of three.  Why each
pair is counted once: two particles whose boxes meet have cells d apart with every component in -1..1 (see
above); if d = 0 the lower index owns the pair; otherwise exactly one of d and -d comes after zero in (z, y, x)
order, so exactly one of the two walks visits the other's cell, and in that walk the partner is in one of the
five runs, in the right row, once.  A walk reads about half the entries (``validation.bench.walk_reads``), and
each pair is written by the particle that found it, so a particle's slots hold its half-shell pairs, not its
pairs with higher indices: the same set, in another arrangement of slots.

Cells twice the reach (``CELL_FACTOR`` 2, set by KERNELS_RUNS_CELL_FACTOR=2).  With cells w = 2h wide, a
partner's centre lies within h of i's on every axis, so in one of the two cells from floor((c - h) / w) to
floor((c + h) / w), which differ by at most one and include i's own cell; ``hash_cells_runs`` keeps, per axis,
whether that pair of cells starts one below i's cell (bit a of ``cells[i, 3]``), and the walk reads four rows of
two cells instead of nine of three (all of its window: the half shell is for cells of the reach only): fewer chains, each range about twice as full, and 8 w^3 = 64 h^3 of space
read instead of 27 h^3 (on a sheet, 16 h^2 of area instead of 9 h^2).  Warp's HashGrid was fastest with this
ratio of cell to query at every size issue 33 measured; which is faster here is for a GPU to say (the session
script's profile-runs-wide part).

The price: the hash of a row is random, so rows collide in the table as cells did before (the table has about
2n buckets), and a run's range may hold entries of other rows, read and rejected by the row check.

Napkin math, a flat 1M sheet, cell h about the box side (a particle a cell on average): the old walk reads 54
bucket bounds in 27 chains and visits about 27 x 0.5 entries; this one reads 18 bounds in 9 chains (two of
them independent, in flight together) and the same entries, each row's contiguous.  Not yet timed on a GPU:
``validation.bench`` times it beside ``spatial-hash`` (methods ``spatial-hash-runs`` and
``spatial-hash-runs-layers``, and their ``+graph`` frames).
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda, float64

from .backend import choice, jit_kernel, switch
from . import spatial_hash as grid  # CELL_LIMIT read through the module: one clamp, also where a test lowers it
from .spatial_hash import (COUNTER_BIG, GRID_BIG_BIN, GRID_CELL, HASH_Y, HASH_Z, LAYERS, TPB_LAYERS,
                           TPB_WALK, WALK_MAX_REGISTERS, big_list_hits, box_meets, box_side, cell_coordinate,
                           excluded_local, record_hit, side_bin, walk_scan_emit_tile)

RUN = 3  # cells a run: a row of three, dx = -1, 0, +1
ROW_MIX_1, ROW_MIX_2 = 0x5BD1E995, 0x27D4EB2D  # odd multipliers below 2^31 (MurmurHash2's m, and a second)
LOW31 = 0x7FFFFFFF
# an entry's tests combined with & (entry_meets), so that its loads leave together; KERNELS_RUNS_EAGER_ENTRY=0 tests
# it with spatial-hash's chain of "and"s instead: the other side of the measurement, what the runs alone buy
EAGER_ENTRY = switch("KERNELS_RUNS_EAGER_ENTRY", True)
# the cell's width over the reach h (the largest small side): 1, a query spans three cells an axis (nine runs of
# three); KERNELS_RUNS_CELL_FACTOR=2, cells 2h wide, two an axis (four runs of two, each twice as full): Warp's
# HashGrid was fastest with cells twice its query radius at every size it was measured at (issue 33)
CELL_FACTOR = choice("KERNELS_RUNS_CELL_FACTOR", 1, (1, 2))
CELL_COLUMNS = 4  # a particle's cells row: cx, cy, cz, and (cells 2h wide) the axes on which its query reaches down
# half the neighbourhood (cells of the reach only): a pair in two cells is owned by the particle whose cell comes
# first (z, then y, then x), a pair in one cell by the lower index, so a walk reads 5 runs (its own cell and the
# 13 cells after it) instead of 9; KERNELS_RUNS_HALF_SHELL=0 walks all 27 cells, owning the pairs j > i
HALF_SHELL = switch("KERNELS_RUNS_HALF_SHELL", True)
TPB_RUNS = TPB_WALK  # one thread a particle, the block of spatial-hash's walk
TPB_RUNS_LAYERS = TPB_LAYERS  # three threads a particle (one per layer dz), a multiple of LAYERS


@cuda.jit(device=True, inline=True)
def row_hash(cy, cz):
    """Row (cy, cz) to a 62-bit number whose low bits depend on every bit of both: the cell hash's primes, then two
    rounds of xor-shift and multiply on the low 31 bits, so that no product passes 2^62 (no overflow on a GPU, no
    NumPy overflow warning in the simulator).  Without the rounds the low bits that pick a bucket are a lattice
    of the rows (cy * 19349663 mod T), and a flat 24K sheet read 60% more entries (``validation.bench.walk_reads``)."""
    k = (np.int64(cy) * HASH_Y) ^ (np.int64(cz) * HASH_Z)
    k = ((k ^ (k >> 29)) & LOW31) * ROW_MIX_1
    k = ((k ^ (k >> 31)) & LOW31) * ROW_MIX_2
    return k ^ (k >> 31)


@cuda.jit(device=True, inline=True)
def run_bucket_of(cx, cy, cz, mask):
    """The bucket of cell (cx, cy, cz): its row (cy, cz) hashed, plus cx, modulo T = mask + 1 (a power of two)."""
    return (row_hash(cy, cz) + np.int64(cx)) & mask


@cuda.jit(device=True, inline=True)
def reach_cell(lo, hi, h, w):
    """floor((centre - h) / w), clamped as ``kernels.spatial_hash.cell_coordinate`` clamps: the cell where the
    query of half-side h around the centre begins (monotone in the centre, as the cells are)."""
    q = (0.5 * (float64(lo) + float64(hi)) - h) / w
    if not q >= -grid.CELL_LIMIT:
        return np.int32(-grid.CELL_LIMIT)
    if not q <= grid.CELL_LIMIT:
        return np.int32(grid.CELL_LIMIT)
    return np.int32(math.floor(q))


@cuda.jit
def hash_cells_runs(lo, hi, grid, cells, bucket, rank, bucket_count, big_ids, counters):
    """``kernels.spatial_hash.hash_cells`` with ``run_bucket_of`` and cells ``CELL_FACTOR`` h wide: each small
    box's cell, bucket and rank in the bucket (and with cells 2h wide, in ``cells[i, 3]``, bit a set where the
    query reaches the cell below on axis a rather than the one above); each big box a slot in the big list
    (bucket -1)."""
    h = grid[GRID_CELL]
    w = h * CELL_FACTOR
    for i in range(cuda.grid(1), lo.shape[0], cuda.gridsize(1)):
        if side_bin(box_side(lo, hi, i)) >= grid[GRID_BIG_BIN]:
            big_ids[cuda.atomic.add(counters, COUNTER_BIG, 1)] = i
            bucket[i] = -1
            continue
        down = 0
        for a in range(3):
            c = cell_coordinate(lo[i, a], hi[i, a], w)
            cells[i, a] = c
            if CELL_FACTOR == 2 and reach_cell(lo[i, a], hi[i, a], h, w) < c:
                down |= 1 << a
        cells[i, 3] = down
        b = run_bucket_of(cells[i, 0], cells[i, 1], cells[i, 2], bucket_count.shape[0] - 1)
        bucket[i] = b
        rank[i] = cuda.atomic.add(bucket_count, b, 1)  # the old value: this particle's place in its bucket


@cuda.jit(device=True, inline=True)
def entry_meets(owned, sorted_cells, sorted_boxes, q, qy, qz, lx, ly, lz, hx, hy, hz):
    """Slot q is a partner of the walking particle: ``owned`` (the walk's rule: j > i, or with the half shell a j
    in a cell after i's), in row (qy, qz), its box meeting (l, h) (``kernels.spatial_hash.box_meets``' closed
    comparisons), every test evaluated."""
    in_row = (sorted_cells[q, 1] == qy) & (sorted_cells[q, 2] == qz)
    meets = ((lx <= sorted_boxes[q, 3]) & (sorted_boxes[q, 0] <= hx) & (ly <= sorted_boxes[q, 4])
             & (sorted_boxes[q, 1] <= hy) & (lz <= sorted_boxes[q, 5]) & (sorted_boxes[q, 2] <= hz))
    return owned & in_row & meets


@cuda.jit(device=True, inline=True)
def row_run(row, cx, cy, cz, down):
    """Row ``row`` of the walk of cell (cx, cy, cz): (first cell's x, y, z, cells in the run, is it the own row).
    Half shell (cells of the reach): row 0 the own row from the own cell, 1 the row dy = +1, 2-4 the rows dz = +1.
    All 27 cells: rows (dz + 1) * 3 + dy + 1, each from x - 1.  Cells 2h wide: four rows of two from the corner
    the query reaches down to (``down``'s bits, ``hash_cells_runs``)."""
    if CELL_FACTOR == 2:
        return (cx - (down & 1), cy - ((down >> 1) & 1) + (row & 1), cz - ((down >> 2) & 1) + (row >> 1), 2,
                False)
    if HALF_SHELL:
        if row == 0:
            return cx, cy, cz, 2, True
        if row == 1:
            return cx - 1, cy + 1, cz, RUN, False
        return cx - 1, cy + (row - 3), cz + 1, RUN, False
    dz = np.int32(row >= 3) + np.int32(row >= 6)  # row // 3 without a signed division
    return cx - 1, cy - 1 + (row - dz * 3), cz - 1 + dz, RUN, False


@cuda.jit(device=True)
def run_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids, counters,
             excl_off, excl_nbr, excl_local, n_local, first_slot, end_slot, pairs, cache, mode, row_first, row_last,
             with_big):
    """``kernels.spatial_hash.neighbour_hits``' arguments and result (the pairs found, cached or written, or -1),
    walking each row as one run of buckets (module docstring).  ``row_first``..``row_last`` is the caller's share of
    nine rows, taken as the same share of the walk's own rows (five in the half shell, four with cells 2h wide,
    nine over all 27 cells).  Over all 27 cells a particle owns the pairs with j > i, as in spatial-hash (in
    another order: a row's entries come in slot order); in the half shell it owns those in the cells after its
    own, so counts and slots differ from spatial-hash's, the set of pairs is the same."""
    lx = lo[i, 0]
    ly = lo[i, 1]
    lz = lo[i, 2]
    hx = hi[i, 0]
    hy = hi[i, 1]
    hz = hi[i, 2]
    hits = 0
    small = bucket[i] >= 0
    if small:
        n_buckets = np.uint64(bucket_start.shape[0] - 1)  # bucket_start holds T + 1 entries
        mask = bucket_start.shape[0] - 2
        cx = cells[i, 0]
        cy = cells[i, 1]
        cz = cells[i, 2]
        down = cells[i, 3]
        # the caller's share of nine rows as the same share of this walk's: three threads' 0-2, 3-5 and 6-8 are
        # 0-1, 2-3 and 4 of the half shell's five, 0-1, 2 and 3 of the wide cells' four (one thread's 0-8 all)
        rows = 4 if CELL_FACTOR == 2 else (5 if HALF_SHELL else 9)
        first_row = (row_first * rows + 8) // 9
        last_row = ((row_last + 1) * rows + 8) // 9 - 1
        for row in range(first_row, last_row + 1):
            x_first, qy, qz, run_length, own_row = row_run(row, cx, cy, cz, down)
            if max(abs(qy), abs(qz)) > grid.CELL_LIMIT:
                continue  # beyond the clamp: no particle lives in this row
            first_bucket = np.uint64(run_bucket_of(x_first, qy, qz, mask))
            end_bucket = first_bucket + np.uint64(run_length)  # one past the run's last bucket, before wrapping
            # the two bounds do not depend on each other: both loads are in flight at once
            q_first = bucket_start[first_bucket]
            if end_bucket <= n_buckets:
                q_end = bucket_start[end_bucket]
                wrapped = 0
            else:  # the run wraps past T - 1: its tail is buckets 0.. (slots from bucket_start[0] = 0)
                q_end = bucket_start[n_buckets]
                wrapped = bucket_start[end_bucket - n_buckets]
            head = q_end - q_first
            for k in range(head + wrapped):
                q = np.uint64(q_first + k) if k < head else np.uint64(k - head)
                j = sorted_id[q]
                # the entry's id, row and box tested with & rather than "and": no test waits on the one before,
                # so the entry's loads are in flight together (a chain of "and"s issues them one by one,
                # each after the branch on the last); the exclusions, rarely reached, stay behind a branch
                # whose pair: j > i, or (half shell) any j in a cell after i's: a row after the own one, or the
                # own row's cell after i's (an x other than i's: a far x of the same row fails the box test)
                if EAGER_ENTRY:
                    if CELL_FACTOR == 1 and HALF_SHELL:
                        owned = (j > i) | (not own_row) | (sorted_cells[q, 0] != cx)
                    else:
                        owned = j > i
                    partner = entry_meets(owned, sorted_cells, sorted_boxes, q, qy, qz, lx, ly, lz, hx, hy, hz)
                else:
                    if CELL_FACTOR == 1 and HALF_SHELL:
                        owned = (not own_row) or j > i or sorted_cells[q, 0] != cx
                    else:
                        owned = j > i
                    partner = (owned and sorted_cells[q, 1] == qy and sorted_cells[q, 2] == qz
                               and box_meets(lx, ly, lz, hx, hy, hz, sorted_boxes[q, 0], sorted_boxes[q, 1],
                                             sorted_boxes[q, 2], sorted_boxes[q, 3], sorted_boxes[q, 4],
                                             sorted_boxes[q, 5]))
                if partner and not excluded_local(excl_local, n_local, excl_off, excl_nbr, i, j):
                    if not record_hit(mode, i, j, hits, cache, first_slot, end_slot, pairs):
                        return -1
                    hits += 1
    if not with_big:
        return hits
    return big_list_hits(i, small, lx, ly, lz, hx, hy, hz, lo, hi, big_ids, counters, excl_off, excl_nbr, excl_local,
                         n_local, first_slot, end_slot, pairs, cache, mode, hits)


@jit_kernel(WALK_MAX_REGISTERS)
def walk_scan_emit_runs(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids, counters,
                        excl_off, excl_nbr, x0, x1, radius, counts, offsets, pairs, toi, status, tiles, ticket):
    """``kernels.spatial_hash.walk_scan_emit`` (walk, scan and emit in one launch, one thread a particle) over row
    runs.  ``tiles`` and ``ticket`` must be zero."""
    shared = cuda.shared.array(TPB_RUNS, dtype=np.int64)
    walk_scan_emit_tile(shared, 1, run_hits, lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes,
                        bucket, big_ids, counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets, pairs, toi,
                        status, tiles, ticket)


@jit_kernel(WALK_MAX_REGISTERS)
def walk_scan_emit_runs_layers(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids,
                               counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets, pairs, toi, status,
                               tiles, ticket):
    """``walk_scan_emit_runs`` with three threads a particle, each a third of its rows (of the half shell's five
    runs two, two and one; of nine, a layer each; the last thread also tests the big list), for frames too small
    to fill the GPU with one thread each.  On the same grid every pair
    lands in the slot ``walk_scan_emit_runs`` gives it.  ``tiles`` and ``ticket`` must be zero."""
    shared = cuda.shared.array(TPB_RUNS_LAYERS, dtype=np.int64)
    walk_scan_emit_tile(shared, LAYERS, run_hits, lo, hi, cells, bucket_start, sorted_id, sorted_cells,
                        sorted_boxes, bucket, big_ids, counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets,
                        pairs, toi, status, tiles, ticket)
