"""Stage 3: exclusive prefix sum of the counts, on the device, for any n.

``offsets[i]`` is the first output slot of primitive i and ``offsets[n]`` is the
total m, so the host needs at most one number to size the output (the paper read
the whole count buffer back instead).

Three versions, the same output:

====  ==========================  ===============================================================
ver.  function                    what it does
====  ==========================  ===============================================================
v1    ``exclusive_scan_levels``   the classic three-phase multi-block scan (the one lesson 5
                                  teaches): each block scans its TPB_SCAN elements in shared
                                  memory (Hillis-Steele, log2(TPB) steps) and writes its total;
                                  the totals are scanned by the same routine, recursively, until
                                  they fit in one block; ``add_block_offsets`` adds each block's
                                  scanned total back.  2 log_TPB(n) - 1 launches: 5 for 64K
                                  values, 8 above 16M.
v2    ``exclusive_scan``          single pass with decoupled look-back (Merrill & Garland 2016):
                                  one launch.  Each block takes the next tile (2048 values on a
                                  GPU) by an atomic ticket, so tiles are started in order; it
                                  scans its tile, publishes its aggregate, then walks back over
                                  its predecessors' published aggregates until it meets an
                                  inclusive prefix, and publishes its own.  No block waits on a
                                  block that has not started, so it cannot deadlock.  One thread
                                  walks back, one predecessor (one atomic round trip) at a time.
v3    ``exclusive_scan``          v2 with the look-back LOOKBACK predecessors wide: that many
      (``version=3``, the         threads read one predecessor's state each, in one round trip,
      default)                    and one thread sums the window up to the nearest inclusive
                                  prefix (Merrill & Garland's warp-wide look-back).  A block that
                                  finds its predecessors with aggregates only moves LOOKBACK tiles
                                  a round trip instead of one.
====  ==========================  ===============================================================

Napkin math for v2: a scan of n int32 reads 4n and writes 8n bytes, 12 MB at a million, about
4 us on an H100; v1 adds a launch per level and a second pass over the output.  v2's look-back
costs one atomic round trip (a few hundred cycles) per predecessor read: when the blocks of a
launch finish together, block k may read up to k predecessors before it meets a prefix; v3
divides those round trips by LOOKBACK.  Whether they are what a scan waits on is a measurement,
in ``figures/PERF_NOTES.md`` beside v2's and v3's times.  The fused walk of the spatial hash (``kernels.spatial_hash``) looks back the
same way, v3.  The look-back state (one int64 per tile, and the ticket) must be zero when a
scan starts: ``exclusive_scan`` zeroes it with a one-block launch of its own unless the caller
says it already did (``state_zeroed=True``: the spatial hash's frame zeroes every counter it
uses in its first kernel).
"""

from __future__ import annotations

import numpy as np
from numba import cuda

from .backend import IS_SIMULATOR
from .inputs import stride_launch
from .example_args import i32, i64

# The simulator runs each CUDA thread in Python and pays a switch per thread at every
# barrier, so it gets smaller blocks; results do not depend on the block size.
TPB_SCAN = 16 if IS_SIMULATOR else 256
ITEMS_PER_THREAD = 4 if IS_SIMULATOR else 8  # v2: values per thread; a tile is TPB_SCAN * ITEMS_PER_THREAD
TILE = TPB_SCAN * ITEMS_PER_THREAD
# a tile's published state, one int64: (value << 2) | flag
FLAG_NONE, FLAG_AGGREGATE, FLAG_PREFIX = 0, 1, 2
LOOKBACK = 32  # v3: predecessors one look-back round reads, a thread each (a warp's worth on a GPU)


# --- v1: three phases, recursive ------------------------------------------------------------------------

@cuda.jit
def scan_blocks(values, n_values, out, block_totals):
    """Exclusive scan of ``values[0:n_values]`` padded with one zero, per block.

    ``out`` has n_values + 1 entries, so the last one ends up as the total.
    """
    buf = cuda.shared.array(TPB_SCAN, dtype=np.int64)
    tmp = cuda.shared.array(TPB_SCAN, dtype=np.int64)
    tid = cuda.threadIdx.x
    g = cuda.blockIdx.x * TPB_SCAN + tid
    v = values[g] if g < n_values else 0
    buf[tid] = v
    cuda.syncthreads()
    step = 1
    while step < TPB_SCAN:
        if tid >= step:
            tmp[tid] = buf[tid] + buf[tid - step]
        else:
            tmp[tid] = buf[tid]
        cuda.syncthreads()
        buf[tid] = tmp[tid]
        cuda.syncthreads()
        step *= 2
    if g <= n_values:
        out[g] = buf[tid] - v  # inclusive -> exclusive
    if tid == TPB_SCAN - 1:
        block_totals[cuda.blockIdx.x] = buf[tid]


@cuda.jit
def add_block_offsets(out, block_offsets):
    g = cuda.grid(1)
    if g < out.shape[0]:
        out[g] += block_offsets[g // TPB_SCAN]


def _buffer(workspace, name, size, dtype):
    if workspace is None:
        return cuda.device_array(size, dtype=dtype)
    return workspace.array(name, size, dtype)


def exclusive_scan_levels(d_values, n_values, workspace=None, name: str = "offsets", stream=0):
    """v1: device array of n_values + 1 int64 offsets; ``[-1]`` is the sum. No host round trip."""
    d_out = _buffer(workspace, name, n_values + 1, np.int64)
    n_blocks = (n_values + 1 + TPB_SCAN - 1) // TPB_SCAN
    d_totals = _buffer(workspace, name + "/totals", n_blocks, np.int64)
    scan_blocks[n_blocks, TPB_SCAN, stream](d_values, n_values, d_out, d_totals)
    if n_blocks > 1:
        # block b's offset is the exclusive scan of the totals before it
        d_block_offsets = exclusive_scan_levels(d_totals, n_blocks, workspace, name + "/level", stream)
        add_block_offsets[n_blocks, TPB_SCAN, stream](d_out, d_block_offsets)
    return d_out


# --- v2: one pass, decoupled look-back -------------------------------------------------------------------

@cuda.jit(device=True)
def block_exclusive_scan(shared, tid, value):
    """Exclusive scan of one int64 per thread over the block (Hillis-Steele in ``shared``, TPB_SCAN long);
    returns (this thread's exclusive prefix, the block's total).  Every thread must call it."""
    shared[tid] = value
    cuda.syncthreads()
    step = 1
    while step < cuda.blockDim.x:
        add = shared[tid - step] if tid >= step else 0
        cuda.syncthreads()
        shared[tid] += add
        cuda.syncthreads()
        step *= 2
    inclusive = shared[tid]
    total = shared[cuda.blockDim.x - 1]
    cuda.syncthreads()  # shared is reused by the caller
    return inclusive - value, total


@cuda.jit(device=True)
def tile_prefix(tiles, tile, aggregate):
    """Publish tile's aggregate, look back to the nearest inclusive prefix, publish this tile's; returns the
    exclusive prefix of the tile.  One thread per block calls it.

    States only grow (none < aggregate < prefix in their encoding), so publishing is an atomic max and reading
    an atomic max with 0, which sees the latest value without a cache in between.
    """
    if tile == 0:
        cuda.atomic.max(tiles, 0, (aggregate << 2) | FLAG_PREFIX)
        return np.int64(0)
    cuda.atomic.max(tiles, tile, (aggregate << 2) | FLAG_AGGREGATE)
    exclusive = np.int64(0)
    p = tile - 1
    while True:
        state = cuda.atomic.max(tiles, p, 0)
        flag = state & 3
        if flag == FLAG_NONE:
            continue  # that block has started (its ticket is lower) but not yet published: wait for it
        exclusive += state >> 2
        if flag == FLAG_PREFIX:
            break
        p -= 1
    cuda.atomic.max(tiles, tile, ((exclusive + aggregate) << 2) | FLAG_PREFIX)
    return exclusive


@cuda.jit(device=True)
def block_tile_prefix(tiles, tile, aggregate):
    """v3's ``tile_prefix``, called by every thread of the block (``tile`` and ``aggregate`` the same in each):
    publish the aggregate, look back over windows of up to LOOKBACK predecessors, one thread reading each (one
    round trip a window), publish the inclusive prefix; returns the exclusive prefix of the tile to every thread.

    Thread 0 sums a window from the nearest predecessor outwards, up to and including the first inclusive
    prefix.  A predecessor that has not published yet (it has started: its ticket is lower) ends the sum there:
    what came before it is kept and the next window starts at it, so a block waits only on the one it needs.
    """
    window = cuda.shared.array(LOOKBACK, dtype=np.int64)
    walk = cuda.shared.array(3, dtype=np.int64)  # the exclusive prefix so far, the next window's first tile, done
    tid = cuda.threadIdx.x
    width = min(LOOKBACK, cuda.blockDim.x)
    if tid == 0:
        cuda.atomic.max(tiles, tile, (aggregate << 2) | (FLAG_PREFIX if tile == 0 else FLAG_AGGREGATE))
        walk[0] = 0
        walk[1] = tile - 1
        walk[2] = 1 if tile == 0 else 0
    cuda.syncthreads()
    while walk[2] == 0:
        nearest = walk[1]
        if tid < width:
            p = nearest - tid
            # a tile before the first reads as an empty prefix (never summed: tile 0 publishes a prefix first)
            window[tid] = cuda.atomic.max(tiles, p, 0) if p >= 0 else np.int64(FLAG_PREFIX)
        cuda.syncthreads()
        if tid == 0:
            total = np.int64(0)
            k = 0
            while k < width:
                state = window[k]
                flag = state & 3
                if flag == FLAG_NONE:
                    break  # not published yet: keep what is summed, start the next window at it
                total += state >> 2
                if flag == FLAG_PREFIX:
                    walk[2] = 1
                    break
                k += 1
            walk[0] += total
            walk[1] = nearest - k
        cuda.syncthreads()
    exclusive = walk[0]
    if tid == 0 and tile > 0:
        cuda.atomic.max(tiles, tile, ((exclusive + aggregate) << 2) | FLAG_PREFIX)
    return exclusive


@cuda.jit(device=True)
def scan_tile(values, n_values, out, tiles, ticket, wide_lookback):
    """One block of the single-pass scan: v2 (``wide_lookback`` False) or v3 (True)."""
    shared = cuda.shared.array(TPB_SCAN, dtype=np.int64)
    tile_of_block = cuda.shared.array(1, dtype=np.int32)
    carry = cuda.shared.array(1, dtype=np.int64)
    tid = cuda.threadIdx.x
    if tid == 0:
        tile_of_block[0] = cuda.atomic.add(ticket, 0, 1)  # tiles start in ticket order, whatever the scheduler does
    cuda.syncthreads()
    tile = tile_of_block[0]
    first = tile * TILE + tid * ITEMS_PER_THREAD
    mine = np.int64(0)
    for k in range(ITEMS_PER_THREAD):
        g = first + k
        if g < n_values:
            mine += values[g]
    before, total = block_exclusive_scan(shared, tid, mine)
    if wide_lookback:
        exclusive = block_tile_prefix(tiles, tile, total)
    else:
        if tid == 0:
            carry[0] = tile_prefix(tiles, tile, total)
        cuda.syncthreads()
        exclusive = carry[0]
    running = exclusive + before
    for k in range(ITEMS_PER_THREAD):
        g = first + k
        if g <= n_values:
            out[g] = running
            if g < n_values:
                running += values[g]


@cuda.jit
def scan_single_pass(values, n_values, out, tiles, ticket):
    """v2: ``out[0:n_values + 1]`` = exclusive scan of ``values`` padded with one zero (``out[n_values]`` = total).

    ``tiles`` (one int64 per tile) and ``ticket`` (int32) must be zero at launch."""
    scan_tile(values, n_values, out, tiles, ticket, False)


@cuda.jit
def scan_single_pass_wide(values, n_values, out, tiles, ticket):
    """v3: ``scan_single_pass`` with the look-back LOOKBACK predecessors wide (``block_tile_prefix``)."""
    scan_tile(values, n_values, out, tiles, ticket, True)


@cuda.jit
def zero_scan_state(tiles, ticket):
    for t in range(cuda.grid(1), tiles.shape[0], cuda.gridsize(1)):
        tiles[t] = 0
    if cuda.grid(1) == 0:
        ticket[0] = 0


def scan_tiles(n_values: int) -> int:
    """Tiles of v2 for n_values (plus the padding zero)."""
    return (n_values + 1 + TILE - 1) // TILE


def scan_state(workspace, name: str, n_values: int):
    """(tiles, ticket): v2's look-back state for a scan called ``name``, from the workspace."""
    return (_buffer(workspace, name + "/tiles", scan_tiles(n_values), np.int64),
            _buffer(workspace, name + "/ticket", 1, np.int32))


SINGLE_PASS = {2: scan_single_pass, 3: scan_single_pass_wide}


def exclusive_scan(d_values, n_values, workspace=None, name: str = "offsets", stream=0, state_zeroed=False,
                   version: int = 3):
    """v3 (or v2): device array of n_values + 1 int64 offsets; ``[-1]`` is the sum.  One launch (two unless
    ``state_zeroed``: the caller zeroed ``scan_state(workspace, name, n_values)`` already), no host round trip.

    With a ``Workspace`` (``kernels.workspace``) the buffers are reused between calls under ``name``;
    the launches go to ``stream`` (a graph under construction, for ``kernels.frame_graph``).
    """
    if version not in SINGLE_PASS:
        raise ValueError(f"version must be one of {tuple(SINGLE_PASS)} (the single-pass scans), got {version!r}")
    d_out = _buffer(workspace, name, n_values + 1, np.int64)
    tiles, ticket = scan_state(workspace, name, n_values)
    if not state_zeroed:
        stride_launch(zero_scan_state, min(tiles.shape[0], 64 * 256), 256, stream, tiles, ticket)
    SINGLE_PASS[version][tiles.shape[0], TPB_SCAN, stream](d_values, n_values, d_out, tiles, ticket)
    return d_out


def compile_examples() -> dict:
    """Example arguments of the scan's kernels (every method's frame launches them; they belong to none), for
    ``validation.bench.compile_check``."""
    return {scan_blocks: (i32(4), 4, i64(5), i64(1)), add_block_offsets: (i64(5), i64(1)),
            scan_single_pass: (i32(4), 4, i64(5), i64(1), i32(1)),
            scan_single_pass_wide: (i32(4), 4, i64(5), i64(1), i32(1)), zero_scan_state: (i64(1), i32(1))}
