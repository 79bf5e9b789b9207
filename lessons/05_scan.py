"""Lesson 5: the scan, from counts to output slots (the paper's tex_Related, Fig. 6).

What you will learn:
* how an exclusive prefix sum turns per-thread hit counts into each thread's first
  output slot, and the total m into the size of the output;
* the relation table: for slot k, the owning primitive i and the rank B of the hit;
* why the multi-block scan needs a second level (block totals) for any n;
* the single pass with a decoupled look-back, and when reading 32 predecessors at once
  beats reading them one at a time (when the look-back's round trips are what a scan waits
  on, which for this project's bucket scan they turned out not to be).
"""

# %% [markdown]
# Counts [2, 0, 3, 1] scan to offsets [0, 2, 2, 5] and total 6: thread 2 writes its
# three pairs to slots 2, 3, 4.  The paper built this table on the CPU after reading
# the counts back; here it stays on the device and the host reads one number, m.

# %%
import numpy as np
from _common import Lesson, check

from numba import cuda

from kernels import reference as ref
from kernels.backend import concurrent_blocks
from kernels.scan import (LOOKBACK, TILE, TPB_SCAN, add_block_offsets, block_tile_prefix, exclusive_scan,
                          exclusive_scan_levels, scan_blocks, tile_prefix)

lesson = Lesson(__doc__, default_n=12)

# %%
lesson.cell("Counts to offsets",
            "An exclusive prefix sum on the device: offsets[i] is thread i's first slot, offsets[n] = m.")
lesson.show_kernel(scan_blocks, add_block_offsets, reference=ref.exclusive_scan)
rng = np.random.default_rng(5)
counts = rng.integers(0, 4, lesson.n).astype(np.int32)
offsets = exclusive_scan_levels(cuda.to_device(counts), lesson.n).copy_to_host()
print("counts :", counts)
print("offsets:", offsets[:-1], " m =", offsets[-1])
check(np.array_equal(offsets, ref.exclusive_scan(counts)), "offsets equal the float64 reference")

# %%
lesson.cell("The relation table: slot -> (owner i, rank B)",
            "The paper's tex_Related: slot k belongs to the last i with offsets[i] <= k, as its B-th hit.")
m = int(offsets[-1])
owner = np.searchsorted(offsets, np.arange(m), side="right") - 1
rank = np.arange(m) - offsets[owner]
print(" slot k | owner i | rank B")
for k in range(m):
    print(f"  {k:5d} | {owner[k]:7d} | {rank[k]:6d}")
check(np.array_equal(np.bincount(owner, minlength=lesson.n), counts), "each thread owns exactly its count of slots")

# %%
lesson.cell("Several levels: more elements than one block holds",
            "Each block scans its part and writes its total; the totals are scanned and added back.")
big = TPB_SCAN * 3 + 5
values = rng.integers(0, 100, big).astype(np.int32)
got = exclusive_scan_levels(cuda.to_device(values), big).copy_to_host()
check(np.array_equal(got, ref.exclusive_scan(values)), f"multi-block scan of {big} values ({TPB_SCAN} per block)")

# %% [markdown]
# Each block scans its part in shared memory, writes its total; the totals are
# scanned the same way and added back: this is ``exclusive_scan_levels``, the
# classic scan, 2 log_TPB(n) - 1 launches.  The pipeline itself calls
# ``kernels.scan.exclusive_scan``, a single pass with decoupled look-back (each
# block publishes its total and reads its predecessors'), one launch for any n, the
# same offsets.  Lesson 6 uses (owner, rank) to find pairs.

# %% [markdown]
# One launch instead of levels: each block takes the next tile by an atomic ticket,
# scans it, publishes its total (an *aggregate*), then looks back over its
# predecessors' published states, adding aggregates until it meets an *inclusive
# prefix*, and publishes its own prefix.  Napkin math: a look-back read is an atomic
# round trip to L2, a few hundred cycles.  When the blocks of a launch finish their
# tiles together, block k may meet only aggregates for a long way back, so v2 (one
# thread reading one predecessor a round trip) pays up to k round trips, while v3
# (``block_tile_prefix``: LOOKBACK threads each read one predecessor, and one thread
# sums the window up to the nearest prefix) pays k / LOOKBACK.  A predecessor that has
# not published yet ends a window early: what came before it is kept, and the next
# window starts at it.

# %%
lesson.cell("One pass, looking back one predecessor or a window at a time",
            f"v2 reads one predecessor a round trip, v3 a window of {LOOKBACK}; with blocks running at once "
            "(as on a GPU) both give the same offsets.")
lesson.show_kernel(tile_prefix, block_tile_prefix, reference=ref.exclusive_scan)
n_big = 9 * TILE + 7
values = rng.integers(0, 100, n_big).astype(np.int32)
for version in (2, 3):
    with concurrent_blocks(resident=4, seed=5):  # four blocks at once: some find their predecessor unpublished
        got = exclusive_scan(cuda.to_device(values), n_big, version=version).copy_to_host()
    check(np.array_equal(got, ref.exclusive_scan(values)),
          f"single-pass scan v{version} of {n_big} values in {-(-(n_big + 1) // TILE)} tiles, 4 blocks at once")

# %% [markdown]
# ``python -m validation.bench --sweeps scans`` times v2 and v3 alone on the bucket
# tables of 24K and 1M frames on a GPU (``figures/PERF_NOTES.md`` keeps the numbers);
# the spatial hash's walk (lesson 10) looks back the same way, v3, inside its one
# fused launch.
