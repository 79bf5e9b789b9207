"""Lesson 10: beyond the paper: a uniform grid (spatial hash) so that the work grows as n, not n^2.

What you will learn:
* why the all-pairs passes stop being "linear time" once the GPU runs out of lanes;
* how one cell size (the largest swept box side) makes the 27 cells around a
  particle's cell hold every partner whose box can overlap its box;
* how a hash, one atomic increment and the stage-3 scan make a counting sort,
  and why a partner is accepted only if its own cell is the cell being visited;
* that the result is the same set as the paper's passes, and what it costs.
"""

# %% [markdown]
# Napkin math.  The balanced count does n(n-1)/2 box tests: 2.9e8 at 24K particles,
# 5e11 at a million.  Even at 1e12 tests per second that is half a second a frame at
# a million.  A cloth particle only meets particles within one box side of it, so
# sort the particles into cells of that side: a particle's partners are then in the
# 27 cells around its own, a few dozen tests instead of n / 2.
#
# Why 27 cells suffice: boxes i and j overlap only if their centres are at most
# (w_i + w_j) / 2 <= h apart on every axis (w = box side, h = the largest side), so
# floor(c / h) differs by at most one per axis.

# %%
import numpy as np
from _common import Lesson, check, plt

import kernels
from kernels import reference as ref
from kernels.spatial_hash import bucket_of, bucket_table_size, neighbour_hits, walk_scan_emit, walk_scan_emit_tile
from validation.checks import assert_matches_reference
from validation.fig12 import sheet_of

lesson = Lesson(__doc__, default_n=60, gpu_n=20000, min_n=8, why_min="the smallest folded sheet has 8 particles")

# %%
lesson.cell("One frame through the grid",
            "A folded sheet detected with the spatial hash; the table has a power-of-two number of buckets.")
x0, x1, springs, _faces = sheet_of(lesson.n)
n, radius = len(x0), 0.4 * 0.01
res = kernels.detect(x0, x1, radius, method="spatial-hash", exclude=springs, keep_buffers=True)
print(f"folded sheet: {n} particles, R = 0.4 L; {len(res.candidates)} candidates, {len(res.pairs)} pairs")
print(f"hash table: {bucket_table_size(n)} buckets for {n} particles (a power of two)")

# %%
lesson.cell("The cell size and the cells",
            "h = the largest box side; how many particles share a cell and its 26 neighbours.")
lo, hi = res.buffers["lo"], res.buffers["hi"]
h = (hi - lo).max()
cells = np.floor(0.5 * (lo + hi - 2 * res.buffers["origin"]) / h).astype(int)
occupied, per_cell = np.unique(cells, axis=0, return_counts=True)
print(f"cell size h = largest box side = {h:.4g} (= 2R + the largest motion); "
      f"{len(occupied)} occupied cells, {per_cell.mean():.2f} particles per occupied cell, max {per_cell.max()}")
neighbours = np.array([per_cell[np.all(np.abs(occupied - c) <= 1, axis=1)].sum() for c in occupied[:200]])
print(f"particles in the 27 cells around a cell: median {np.median(neighbours):.0f} (all-pairs: {n // 2} partners)")

# %%
lesson.cell("Correctness: the same set as the paper's passes, and the float64 reference",
            "Each particle visits the 27 cells around its own and tests the j > i whose own cell is the one visited.")
lesson.show_kernel(walk_scan_emit, walk_scan_emit_tile, neighbour_hits, bucket_of, reference=ref.candidate_pairs)
cmp = assert_matches_reference(res, x0, x1, radius, springs)
print(cmp.summary())
paper = kernels.detect(x0, x1, radius, method="balanced", exclude=springs)
check(np.array_equal(paper.candidates, res.candidates) and np.array_equal(paper.toi, res.toi),
      "the spatial hash finds exactly the balanced passes' candidates and times")
check(len(res.candidates) > 0, "the frame has candidates, so the comparisons above compared something")

# %%
lesson.cell("Benchmark: time per frame against n, all-pairs against the grid",
            "Median frame time of the balanced passes and of the grid at three sizes.")
sizes = [lesson.n // 4, lesson.n // 2, lesson.n] if kernels.IS_SIMULATOR else [2000, 8000, 24000, 96000]
table = kernels.ExclusionTable
rows = []
for size in sizes:
    a0, a1, s, _ = sheet_of(size)
    t = table(s, len(a0))
    for method in ("balanced-direct", "spatial-hash"):
        kernels.detect(a0, a1, radius, method=method, exclude=t)  # warm-up
        runs = [kernels.detect(a0, a1, radius, method=method, exclude=t).timings for _ in range(3)]
        ms = float(np.median([r["total"] - r.get("upload", 0.0) for r in runs]))
        rows.append((method, len(a0), ms))
        print(f"{method:>16} n = {len(a0):6d}: {ms:9.3f} ms")
p = plt()
fig, ax = p.subplots(figsize=(6, 3.8))
for method in ("balanced-direct", "spatial-hash"):
    r = [x for x in rows if x[0] == method]
    ax.loglog([x[1] for x in r], [x[2] for x in r], "o-", label=method)
ax.set_xlabel("particles n")
ax.set_ylabel("ms per frame, excluding the upload" + (" (SIMULATOR: Python time)" if kernels.IS_SIMULATOR else ""))
ax.set_title(f"All pairs against the uniform grid ({kernels.device_name()})", fontsize=9)
ax.grid(True, which="both", alpha=0.3)
ax.legend()
lesson.save(fig, "10_spatial_hash.png")

# %% [markdown]
# On a GPU the all-pairs line bends towards slope 2 once every lane is busy (between
# 24K and 48K particles on an H200), while the grid stays near slope 1: its work per
# particle is the occupancy of 27 cells, a constant for cloth.  In the simulator the
# lines measure Python, not a GPU: there the grid is *slower* at these tiny sizes,
# because its extra launches (cell size, hashing, the bucket scan, the scatter) cost
# more than the few all-pairs tests they save.  The same is true on a GPU for small n:
# launch overhead, not arithmetic, is what the grid pays.  `python -m validation.bench`
# measures both against CuPy and Warp from 4K to a million particles.
