"""Beyond the paper: a uniform-grid broad phase (spatial hash + counting sort), O(n) work per frame.

The paper's passes test all n(n - 1) / 2 pairs; with n threads that is linear
time only while the GPU has n idle lanes.  Cloth particles only ever meet
particles a few cells away, so this method tests only those:

0. ``reset_frame_counters``: the frame's counters and both scans' look-back
   state start at zero (so a frame cut short before, by an error, leaves
   nothing behind for the next);
1. ``bounds_and_cell_size`` (one launch): the swept boxes, exactly as stage 1,
   and a histogram of their sides by power of two (with each bin's largest
   side as a fixed-point integer: integer maxima are native atomics).  The last
   block to finish finds the median side's bin; boxes more than
   ``BIG_BIN_GAP`` bins above it (at least 4x the median side) are *big*, and
   the cell size h is the largest side of the others;
2. ``hash_cells``: a small box's centre c falls in cell floor(c / h); the cell
   is hashed into one of T buckets (T a power of two, about 2n), and one atomic
   increment both counts the bucket and gives the particle its rank inside it.
   A big box goes to the big list instead;
3. stage 3's single-pass scan turns bucket counts into bucket starts;
4. ``scatter_to_buckets``: particle i goes to slot ``start[bucket] + rank``
   (a counting sort, no comparison sort needed), with its cell and its box, so
   that a walk reads a bucket's entries from consecutive memory;
5. ``walk_scan_emit`` (passes 1, 3 and 2 in one launch): each small particle
   visits the 27 cells around its own and tests the partners j > i found
   there; then *every* particle tests the big list (a small particle owns all
   its pairs with big ones, a big one its pairs with bigger-indexed big ones).
   The walk remembers its first hits; the block scans its counts, looks back
   for its tiles' prefix (``kernels.scan``), and writes the remembered pairs
   from that offset.  The same closed box test and exclusions as the other
   methods, the same emit contract, so the output is the same set of slots.
   ``walk_scan_emit_layers`` (method ``spatial-hash-layers``) is the same launch
   with three threads a particle, one per layer of the 27 cells, and
   ``walk_scan_emit_rows`` (``spatial-hash-rows``) with nine, one per row of
   three cells, for sizes where one thread a particle leaves the GPU mostly
   idle (24K particles are a tenth of an H100's resident threads).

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

Napkin math: a frame reads and writes about n x 150 bytes in its O(n) stages
(150 MB at a million: about 50 us at 3 TB/s) and does about 27 n cell lookups.
The walk is the costly part: each lookup is a dependent load (bucket start,
then the entries), so a walk is latency-bound, which is why it runs once (its
hits remembered for the emit) rather than once to count and once to write,
reads sorted boxes from consecutive memory through unsigned indices (a signed
one costs three 64-bit instructions per load for Python's negative indexing),
and keeps a particle's own box and excluded partners in registers. Six launches
a frame, captured as one CUDA graph by ``kernels.frame_graph``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda, float64

from .backend import IS_SIMULATOR, jit_kernel, register_cap
from .bounds import write_swept_bounds
from .count import is_excluded
from .emit import check_found, write_pair
from .scan import block_exclusive_scan, block_tile_prefix
from .status import STATUS_OVERFLOW, STATUS_TOTAL

# block size of the fused bounds + histogram launch; the simulator pays per barrier and per thread,
# so it gets small blocks
TPB_HASH = 32 if IS_SIMULATOR else 128
TPB_WALK = 32 if IS_SIMULATOR else 128  # the fused walk + scan + emit launch (its shared scan buffer is this long)
LAYERS = 3  # walk_scan_emit_layers: threads a particle, one per layer of its 27 cells
TPB_LAYERS = 30 if IS_SIMULATOR else 192  # a multiple of LAYERS
ROWS = 9  # walk_scan_emit_rows: threads a particle, one per row of three cells (a fixed dz and dy)
TPB_ROWS = 36 if IS_SIMULATOR else 288  # a multiple of ROWS: 32 particles a block on a GPU
# the one- and three-thread walks need 69 registers a thread (validation.bench.kernel_resources); capped at 64, the
# one-thread walk fits 8 blocks of 128 an SM instead of 7 for 12 spilled bytes, the three-thread one 5 of 192
# instead of 4 for 16/48 (the 1M walk waits on its loads: more warps hide more of the wait).
# KERNELS_WALK_MAX_REGISTERS=0 lifts the cap (the other side of the measurement), another value sets it
WALK_MAX_REGISTERS = register_cap("KERNELS_WALK_MAX_REGISTERS", 64)
CACHED_HITS = 16  # hits a walk remembers for its emit; a particle with more walks again (never on a cloth so far)
EXCL_LOCAL = 16  # excluded partners kept in registers (a cloth particle has 12 springs)
WALK_COUNT, WALK_WRITE = 0, 1
CODE_SCALE = float(1 << 24)  # a side's fixed-point fraction within its power-of-two bin
CODE_LIMIT = 1 << 25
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
    """T: the power of two >= BUCKETS_PER_PARTICLE * n (at least 4, so that a run of three consecutive buckets,
    ``kernels.spatial_hash_runs``, never meets itself modulo T)."""
    return 1 << max(2, int(BUCKETS_PER_PARTICLE * max(n, 1) - 1).bit_length())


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


@cuda.jit(device=True, inline=True)
def side_code(side, b):
    """A box side as an integer that orders like the side within its bin: ceil((side / 2^e - 1) 2^24),
    e = b - SIDE_BIN_ZERO.  Integer maxima are native atomics; ``code_side`` decodes to a value >= side."""
    if not side > 0.0:
        return 0
    frac = side / math.ldexp(1.0, b - SIDE_BIN_ZERO) - 1.0
    return min(CODE_LIMIT, max(0, int(math.ceil(frac * CODE_SCALE))))


@cuda.jit(device=True, inline=True)
def code_side(code, b):
    return math.ldexp(1.0, b - SIDE_BIN_ZERO) * (1.0 + code / CODE_SCALE)


@cuda.jit
def reset_frame_counters(counters, bin_count, bin_code, scan_tiles_a, scan_ticket_a, scan_tiles_b, scan_ticket_b):
    """The frame's counters and both scans' look-back state to zero, before anything uses them."""
    g = cuda.grid(1)
    stride = cuda.gridsize(1)
    for b in range(g, SIDE_BINS, stride):
        bin_count[b] = 0
        bin_code[b] = 0
    for t in range(g, scan_tiles_a.shape[0], stride):
        scan_tiles_a[t] = 0
    for t in range(g, scan_tiles_b.shape[0], stride):
        scan_tiles_b[t] = 0
    if g == 0:
        for c in range(counters.shape[0]):
            counters[c] = 0
        scan_ticket_a[0] = 0
        scan_ticket_b[0] = 0


@cuda.jit(device=True)
def block_maximum(shared, tid, value):
    """Maximum of ``value`` over the block (tree reduction in ``shared``; blockDim a power of two)."""
    shared[tid] = value
    cuda.syncthreads()
    step = cuda.blockDim.x // 2
    while step > 0:
        if tid < step:
            shared[tid] = max(shared[tid], shared[tid + step])
        cuda.syncthreads()
        step //= 2
    top = shared[0]
    cuda.syncthreads()  # shared is reused by the next reduction
    return top


@cuda.jit(device=True)
def median_bin_and_cell(bin_count, bin_code, n, shared_i, shared_f, tid):
    """Last block: (first big bin, cell size h) from the global histogram, all threads sharing the work
    (each owns SIDE_BINS / blockDim consecutive bins).  Every thread of the block must call it."""
    per = SIDE_BINS // cuda.blockDim.x
    mine = np.int64(0)
    for k in range(per):
        mine += bin_count[tid * per + k]
    before, _ = block_exclusive_scan(shared_i, tid, mine)
    half = (n + 1) // 2  # the median's rank: the bin where the running count first reaches it
    seen = before
    for k in range(per):
        b = tid * per + k
        if seen < half <= seen + bin_count[b]:
            shared_i[0] = b  # exactly one thread finds it
        seen += bin_count[b]
    cuda.syncthreads()
    big_bin = shared_i[0] + BIG_BIN_GAP + 1
    cuda.syncthreads()
    h = 0.0
    for k in range(per):
        b = tid * per + k
        if b < big_bin and bin_count[b] > 0:
            h = max(h, code_side(bin_code[b], b))
    return big_bin, block_maximum(shared_f, tid, h)


@cuda.jit
def bounds_and_cell_size(x0, x1, radius, lo, hi, status, counters, bin_count, bin_code, grid, bucket_count):
    """Stage 1, the side histogram, and (last block) the big-box threshold and the cell size h; also zeroes the
    bucket counts that ``hash_cells`` increments."""
    block_count = cuda.shared.array(SIDE_BINS, dtype=np.int32)
    block_code = cuda.shared.array(SIDE_BINS, dtype=np.int32)
    shared_i = cuda.shared.array(TPB_HASH, dtype=np.int64)
    shared_f = cuda.shared.array(TPB_HASH, dtype=np.float64)
    is_last = cuda.shared.array(1, dtype=np.int32)
    tid = cuda.threadIdx.x
    for b in range(tid, SIDE_BINS, cuda.blockDim.x):
        block_count[b] = 0
        block_code[b] = 0
    cuda.syncthreads()
    i = cuda.grid(1)
    n = x0.shape[0]
    if i < n:
        write_swept_bounds(x0, x1, radius, lo, hi, i, status)
        side = box_side(lo, hi, i)
        b = side_bin(side)
        cuda.atomic.add(block_count, b, 1)
        cuda.atomic.max(block_code, b, side_code(side, b))
    for b in range(i, bucket_count.shape[0], cuda.gridsize(1)):
        bucket_count[b] = 0
    cuda.syncthreads()
    for b in range(tid, SIDE_BINS, cuda.blockDim.x):
        if block_count[b] > 0:  # a block's boxes fill a few bins: a few global atomics per block
            cuda.atomic.add(bin_count, b, block_count[b])
            cuda.atomic.max(bin_code, b, block_code[b])
    cuda.threadfence()  # publish this block's bins before taking a ticket
    cuda.syncthreads()
    if tid == 0:
        is_last[0] = 1 if cuda.atomic.add(counters, COUNTER_DONE, 1) == cuda.gridDim.x - 1 else 0
    cuda.syncthreads()
    if is_last[0]:
        cuda.threadfence()
        big_bin, h = median_bin_and_cell(bin_count, bin_code, n, shared_i, shared_f, tid)
        if tid == 0:
            grid[GRID_CELL] = h * CELL_MARGIN if h > 0.0 else 1.0
            grid[GRID_BIG_BIN] = big_bin


@cuda.jit
def hash_cells(lo, hi, grid, cells, bucket, rank, bucket_count, big_ids, counters):
    """Small boxes: cell, bucket and rank in the bucket; big boxes: a slot in the big list (bucket -1)."""
    h = grid[GRID_CELL]
    for i in range(cuda.grid(1), lo.shape[0], cuda.gridsize(1)):
        if side_bin(box_side(lo, hi, i)) >= grid[GRID_BIG_BIN]:
            big_ids[cuda.atomic.add(counters, COUNTER_BIG, 1)] = i
            bucket[i] = -1
            continue
        for a in range(3):
            cells[i, a] = cell_coordinate(lo[i, a], hi[i, a], h)
        b = bucket_of(cells[i, 0], cells[i, 1], cells[i, 2], bucket_count.shape[0] - 1)
        bucket[i] = b
        rank[i] = cuda.atomic.add(bucket_count, b, 1)  # the old value: this particle's place in its bucket


@cuda.jit
def scatter_to_buckets(bucket, rank, bucket_start, cells, lo, hi, sorted_id, sorted_cells, sorted_boxes):
    """The counting sort: each small particle's id, cell and box to its slot, so a walk reads a bucket's
    entries from consecutive memory."""
    for i in range(cuda.grid(1), bucket.shape[0], cuda.gridsize(1)):
        if bucket[i] < 0:
            continue
        slot = bucket_start[bucket[i]] + rank[i]
        sorted_id[slot] = i
        for a in range(3):
            sorted_cells[slot, a] = cells[i, a]
            sorted_boxes[slot, a] = lo[i, a]
            sorted_boxes[slot, 3 + a] = hi[i, a]


# --- the walk ----------------------------------------------------------------------------------------------

@cuda.jit(device=True, inline=True)
def box_meets(lx, ly, lz, hx, hy, hz, ox, oy, oz, px, py, pz):
    """Closed box test of (l, h) against (o, p): the same comparisons as ``count.aabb_overlap``."""
    return lx <= px and ox <= hx and ly <= py and oy <= hy and lz <= pz and oz <= hz


@cuda.jit(device=True, inline=True)
def excluded_local(excl_local, n_local, excl_off, excl_nbr, i, j):
    """Is (i, j) excluded?  i's excluded partners sit in registers when there are at most EXCL_LOCAL of them
    (a cloth particle has twelve springs); a longer list is searched in the CSR table."""
    if n_local <= EXCL_LOCAL:
        for k in range(n_local):
            if excl_local[k] == j:
                return True
        return False
    return is_excluded(excl_off, excl_nbr, i, j)


@cuda.jit(device=True, inline=True)
def record_hit(mode, i, j, hits, cache, first_slot, end_slot, pairs):
    """Mode WALK_COUNT: remember j in the cache (the first CACHED_HITS of them); WALK_WRITE: write the slot's
    pair, its time of impact left to the caller (False if it would pass end_slot: the count disagreed)."""
    if mode == WALK_COUNT:
        if hits < CACHED_HITS:
            cache[hits] = j
        return True
    slot = first_slot + hits
    if slot >= end_slot:
        return False
    pairs[slot, 0] = min(i, j)
    pairs[slot, 1] = max(i, j)
    return True


@cuda.jit(device=True)
def neighbour_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids, counters,
                   excl_off, excl_nbr, excl_local, n_local, first_slot, end_slot, pairs, cache, mode, row_first,
                   row_last, with_big):
    """Candidates i owns: (i, j > i) in the cells around a small i's (the rows row_first..row_last of the 27,
    a row being three cells of one dz and dy, numbered (dz + 1) * 3 + dy + 1: 0..8 for all of them), then, if
    with_big, i against the big list.  Rows in order, and dx in order within a row, are the one walk's order
    whatever the split.

    Returns the number found (and, by mode, caches them or writes their pairs into slots first_slot...), or -1
    if writing would pass end_slot.  The times of impact are the caller's: computed inside this loop, their
    registers would add to the walk's.
    """
    lx = lo[i, 0]
    ly = lo[i, 1]
    lz = lo[i, 2]
    hx = hi[i, 0]
    hy = hi[i, 1]
    hz = hi[i, 2]
    hits = 0
    small = bucket[i] >= 0
    if small:
        mask = bucket_start.shape[0] - 2  # bucket_start holds T + 1 entries
        cx = cells[i, 0]
        cy = cells[i, 1]
        cz = cells[i, 2]
        for row in range(row_first, row_last + 1):
            dz = np.int32(row >= 3) + np.int32(row >= 6) - 1  # row // 3 - 1 without a signed division
            qz = cz + dz
            qy = cy + (row - (dz + 1) * 3 - 1)
            for dx in range(-1, 2):
                qx = cx + dx
                if max(abs(qx), abs(qy), abs(qz)) > CELL_LIMIT:
                    continue  # beyond the clamp: no particle lives there
                # unsigned indices: Numba wraps every signed one for Python's negative indexing (three 64-bit
                # instructions per load), and this loop runs for every entry of 27 buckets
                b = np.uint64(bucket_of(qx, qy, qz, mask))
                for q_signed in range(bucket_start[b], bucket_start[b + np.uint64(1)]):
                    q = np.uint64(q_signed)
                    j = sorted_id[q]
                    # own cell first (two cells may share a bucket), then the box, then the exclusions
                    if (j > i and sorted_cells[q, 0] == qx and sorted_cells[q, 1] == qy
                            and sorted_cells[q, 2] == qz
                            and box_meets(lx, ly, lz, hx, hy, hz, sorted_boxes[q, 0], sorted_boxes[q, 1],
                                          sorted_boxes[q, 2], sorted_boxes[q, 3], sorted_boxes[q, 4],
                                          sorted_boxes[q, 5])
                            and not excluded_local(excl_local, n_local, excl_off, excl_nbr, i, j)):
                        if not record_hit(mode, i, j, hits, cache, first_slot, end_slot, pairs):
                            return -1
                        hits += 1
    if not with_big:
        return hits
    return big_list_hits(i, small, lx, ly, lz, hx, hy, hz, lo, hi, big_ids, counters, excl_off, excl_nbr, excl_local,
                         n_local, first_slot, end_slot, pairs, cache, mode, hits)


@cuda.jit(device=True, inline=True)
def big_list_hits(i, small, lx, ly, lz, hx, hy, hz, lo, hi, big_ids, counters, excl_off, excl_nbr, excl_local,
                  n_local, first_slot, end_slot, pairs, cache, mode, hits):
    """i (box (l, h)) against the big list, after ``hits`` found in the cells: the new total, or -1 if writing
    would pass end_slot.  Every walk ends with it, whatever its cells."""
    for q in range(counters[COUNTER_BIG]):
        j = big_ids[q]
        # a small particle owns its pairs with every big one; a big one those with bigger-indexed big ones
        if (j != i and (small or j > i)
                and box_meets(lx, ly, lz, hx, hy, hz, lo[j, 0], lo[j, 1], lo[j, 2], hi[j, 0], hi[j, 1], hi[j, 2])
                and not excluded_local(excl_local, n_local, excl_off, excl_nbr, i, j)):
            if not record_hit(mode, i, j, hits, cache, first_slot, end_slot, pairs):
                return -1
            hits += 1
    return hits


@cuda.jit(device=True)
def walk_scan_emit_tile(shared, layers, hits_of, lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes,
                        bucket, big_ids, counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets, pairs, toi,
                        status, tiles, ticket):
    """One block of the fused walk, with ``layers`` threads a particle (1: all 27 cells; 3: one layer of 9 each,
    dz = -1, 0, +1; 9: one row of 3 each; the last thread also tests the big list).  ``shared`` is the block's
    scan buffer (blockDim long, a multiple of ``layers``).  The look-back is the scan's v3 (``kernels.scan``).
    ``hits_of`` is the walk, a device function with ``neighbour_hits``' arguments (``kernels.spatial_hash_runs``
    passes its own): Numba compiles the tile once for each, so the choice costs nothing at run time.

    The block scan runs over the threads' counts in thread order, which is particle order and, within a
    particle, the walk's own order, so on the same sorted grid every pair lands in the same slot whatever
    ``layers`` is.  The counting sort scatters with atomics, so on a GPU two frames of the same input may order a
    cell's particles differently: a particle's slot range (its count and offset) is the same every time, the
    order of the pairs inside it follows the sort (in the simulator, whose atomics run in one order, it is fixed).  After the scan ``shared`` holds the inclusive prefixes, so a particle's count is its last
    thread's inclusive prefix less its first thread's exclusive one.
    """
    tile_of_block = cuda.shared.array(1, dtype=np.int32)
    tid = cuda.threadIdx.x
    if tid == 0:
        tile_of_block[0] = cuda.atomic.add(ticket, 0, 1)
    cuda.syncthreads()
    tile = tile_of_block[0]
    layer = tid % layers
    span = 9 // layers  # rows of three cells a thread walks
    row_first = layer * span
    row_last = row_first + span - 1
    last_layer = layer == layers - 1
    i = tile * (cuda.blockDim.x // layers) + tid // layers
    n = lo.shape[0]
    cache = cuda.local.array(CACHED_HITS, dtype=np.int32)
    excl_local = cuda.local.array(EXCL_LOCAL, dtype=np.int32)
    hits = 0
    n_local = 0
    if i < n:
        start = excl_off[i]
        n_local = excl_off[i + 1] - start
        if n_local <= EXCL_LOCAL:
            for k in range(n_local):
                excl_local[k] = excl_nbr[start + k]
        hits = hits_of(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids,
                       counters, excl_off, excl_nbr, excl_local, n_local, 0, 0, pairs, cache, WALK_COUNT,
                              row_first, row_last, last_layer)
    before, total = block_exclusive_scan(shared, tid, hits)
    exclusive = block_tile_prefix(tiles, tile, total)  # every thread: the look-back reads a window at a time
    if i >= n:
        return
    first = exclusive + before
    end = first + hits
    if layer == 0:
        counts[i] = shared[tid + layers - 1] - before
        offsets[i] = first
    if i == n - 1 and last_layer:
        offsets[n] = end
        status[STATUS_TOTAL] = end
    capacity = pairs.shape[0]
    if end > capacity:
        status[STATUS_OVERFLOW] = 1
    if hits <= CACHED_HITS:
        for k in range(hits):
            if first + k < capacity:
                write_pair(x0, x1, radius, i, cache[k], first + k, pairs, toi)
    else:  # more hits than the cache holds (rare on cloth): walk again, writing
        found = hits_of(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket,
                        big_ids, counters, excl_off, excl_nbr, excl_local, n_local, first, min(end, capacity),
                               pairs, cache, WALK_WRITE, row_first, row_last, last_layer)
        check_found(status, found, first, end, min(end, capacity))
        # the times of impact after the walk, not inside it: the walk's live registers and the time of impact's
        # do not add up, so the kernel needs fewer registers a thread and more of its blocks fit an SM
        written = found if found >= 0 else min(end, capacity) - first
        for s in range(first, first + written):
            write_pair(x0, x1, radius, pairs[s, 0], pairs[s, 1], s, pairs, toi)


@jit_kernel(WALK_MAX_REGISTERS)
def walk_scan_emit(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids, counters,
                   excl_off, excl_nbr, x0, x1, radius, counts, offsets, pairs, toi, status, tiles, ticket):
    """Passes 1, 3 and 2 in one launch: walk once (counting, remembering the first hits), scan the counts with
    a decoupled look-back (``kernels.scan``'s v3), then write the slots from the remembered hits.

    Tiles are taken in ticket order, so the look-back only ever waits on a block that has started.  The
    counts and offsets are written too (for lessons and checks).  Slots past the output's capacity are not
    written (overflow flag); the last particle's thread publishes m.  ``tiles`` and ``ticket`` must be zero.
    One thread a particle (``walk_scan_emit_tile``).
    """
    shared = cuda.shared.array(TPB_WALK, dtype=np.int64)
    walk_scan_emit_tile(shared, 1, neighbour_hits, lo, hi, cells, bucket_start, sorted_id, sorted_cells,
                        sorted_boxes, bucket, big_ids, counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets,
                        pairs, toi, status, tiles, ticket)


@jit_kernel(WALK_MAX_REGISTERS)
def walk_scan_emit_layers(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids,
                          counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets, pairs, toi, status, tiles,
                          ticket):
    """``walk_scan_emit`` with three threads a particle, one per layer of its 27 cells (the last also tests the
    big list).  A walk is a chain of dependent loads, and at 24K particles one thread each fills a tenth of an
    H100; three threads a walk of a third the length keep three times as many loads in flight.  On the same
    grid every pair lands in the slot ``walk_scan_emit`` gives it (between frames a bucket's order follows its
    atomics, in both).  ``tiles`` and ``ticket`` must be zero (one tile a block).
    """
    shared = cuda.shared.array(TPB_LAYERS, dtype=np.int64)
    walk_scan_emit_tile(shared, LAYERS, neighbour_hits, lo, hi, cells, bucket_start, sorted_id, sorted_cells,
                        sorted_boxes, bucket, big_ids, counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets,
                        pairs, toi, status, tiles, ticket)


@cuda.jit
def walk_scan_emit_rows(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids,
                        counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets, pairs, toi, status, tiles,
                        ticket):
    """``walk_scan_emit`` with nine threads a particle, one per row of three cells (the last also tests the big
    list): nine times the loads in flight of one thread a particle, for frames so small that even three threads
    a particle leave most of the GPU idle.  Each thread still loads its particle's box and excluded partners (a
    ninefold read of what one thread would read once: the price of the parallelism).  The same slot ranges as
    ``walk_scan_emit``; ``tiles`` and ``ticket`` must be zero (one tile a block).
    """
    shared = cuda.shared.array(TPB_ROWS, dtype=np.int64)
    walk_scan_emit_tile(shared, ROWS, neighbour_hits, lo, hi, cells, bucket_start, sorted_id, sorted_cells,
                        sorted_boxes, bucket, big_ids, counters, excl_off, excl_nbr, x0, x1, radius, counts, offsets,
                        pairs, toi, status, tiles, ticket)
