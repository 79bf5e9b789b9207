"""Lesson 10: beyond the paper: a uniform grid (spatial hash) so that the work grows as n, not n^2.

What you will learn:
* why the all-pairs passes stop being "linear time" once the GPU runs out of lanes;
* how one cell size (the largest side of the ordinary boxes; the few boxes far
  larger than the median go on a list of their own) makes the 27 cells
  around a particle's cell hold every partner whose box can overlap its box;
* how a hash, one atomic increment and the stage-3 scan make a counting sort,
  and why a partner is accepted only if its own cell is the cell being visited;
* how hashing a row instead of a cell turns 27 lookups into 9 contiguous slices, and half the
  neighbourhood (a pair owned by the particle whose cell comes first) into 5;
* that the result is the same set as the paper's passes, and what it costs.
"""

# %% [markdown]
# Napkin math.  The balanced count does n(n-1)/2 box tests: 2.9e8 at 24K particles,
# 5e11 at a million.  Even at 1e12 tests per second that is half a second a frame at
# a million.  Why it looked linear in the paper: each of n threads does (n - 1) / 2
# tests, and while every thread has a lane of its own they run side by side, so the
# frame takes one thread's time, which grows as n.  Past that, threads queue for
# lanes and the time grows as n^2 / lanes.  An H100 or H200 has 132 x 128 = 17K
# FP32 lanes (it keeps up to 270K threads resident, but those hide latency; they do
# not add lanes).  The all-pairs line below bends a little above that, between 24K
# and 48K particles on an H200: a few threads a lane still hide each other's waits.
#
# A cloth particle only meets particles within one box side of it, so
# sort the particles into cells of that side: a particle's partners are then in the
# 27 cells around its own, a few dozen tests instead of n / 2.
#
# Why 27 cells suffice: boxes i and j overlap only if their centres are at most
# (w_i + w_j) / 2 <= h apart on every axis (w = box side, h = the largest side), so
# floor(c / h) differs by at most one per axis.  The kernel takes h as the largest
# side of the *ordinary* boxes: one particle that moved far would otherwise make
# every cell as large as its box.  The kernel sorts the box sides into power-of-two
# bins; a box whose bin lies more than two bins above the median's (so at least four
# times the median side) is *big*.  Big boxes go on a list that every particle tests
# directly, and h gets a 1e-6 margin so that rounding cannot push a pair two cells
# apart.

# %%
import numpy as np
from _common import Lesson, check, plt

import kernels
from kernels import reference as ref
from kernels.spatial_hash import bucket_of, bucket_table_size, neighbour_hits, walk_scan_emit, walk_scan_emit_tile
from validation.checks import assert_matches_reference
from validation.bench.fig12 import sheet_of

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
            "h = the largest side of the ordinary boxes; how many particles share a cell and its 26 neighbours.")
lo, hi = res.buffers["lo"], res.buffers["hi"]
h = (hi - lo).max()
print(f"the kernel's cell size {res.buffers['cell_size']:.6g}, big boxes {res.buffers['big']}; numpy: largest box side "
      f"{h:.6g} (= 2R + the largest motion; every box of this sheet is ordinary)")
check(res.buffers["big"] == 0 and abs(res.buffers["cell_size"] / h - 1) < 1e-5,
      "with no big box, h is the largest box side (and its 1e-6 margin)")


def cells_of(lo, hi, h):
    """Each box's cell: floor of its centre over h, per axis."""
    return np.floor(0.5 * (lo + hi) / h).astype(np.int64)


def cell_census(lo, hi, h):
    occupied, per_cell = np.unique(cells_of(lo, hi, h), axis=0, return_counts=True)
    near = np.array([per_cell[np.all(np.abs(occupied - c) <= 1, axis=1)].sum() for c in occupied[:200]])
    return occupied, per_cell, near


# the census at this lesson's n, and on a 2,000-particle sheet (numpy only), where the saving shows
for size in sorted({n, max(n, 2000)}):
    b0, b1, _, _ = sheet_of(size)
    blo, bhi = ref.swept_sphere_bounds(b0, b1, radius)
    occupied, per_cell, near = cell_census(blo, bhi, (bhi - blo).max())
    print(f"n = {len(b0):5d}: {len(occupied)} occupied cells, {per_cell.mean():.2f} particles per occupied cell, "
          f"max {per_cell.max()}; the 27 cells around a cell hold a median {np.median(near):.0f} particles "
          f"(all-pairs: {len(b0) // 2} partners a thread)")

# %% [markdown]
# The counting sort.  A cell (cx, cy, cz) is hashed into one of T buckets, T a power of two
# about n (``bucket_of``: three large primes, xor, and a mask).  One atomic increment per
# particle counts its bucket and hands the particle its rank inside it; the stage-3 scan
# turns the counts into bucket starts; particle i then goes to slot start[bucket] + rank.
# That sorts the particles by bucket in O(n) with no comparisons.  Two different cells
# can land in the same bucket, and a particle's 27 cells can even hash to one bucket
# twice, so the walk accepts a partner only if the partner's own cell is the cell it is
# visiting: otherwise that bucket's entries would be counted once per visit.

# %%
lesson.cell("The counting sort, by hand",
            "Bucket counts, their scan and the scatter in numpy; buckets that two cells share.")
cells = cells_of(lo - res.buffers["origin"], hi - res.buffers["origin"], res.buffers["cell_size"])
T = bucket_table_size(n)
bucket = bucket_of.py_func(cells[:, 0], cells[:, 1], cells[:, 2], T - 1).astype(np.int64)
count = np.bincount(bucket, minlength=T)
start = np.concatenate([[0], np.cumsum(count)])  # the exclusive scan, T + 1 entries
rank = np.zeros(n, np.int64)
seen = np.zeros(T, np.int64)
for i in range(n):  # what the atomic increment does; here in index order, on a GPU in whatever order threads arrive
    rank[i], seen[bucket[i]] = seen[bucket[i]], seen[bucket[i]] + 1
sorted_id = np.empty(n, np.int64)
sorted_id[start[bucket] + rank] = np.arange(n)
check(np.array_equal(sorted_id, np.argsort(bucket, kind="stable")), "the counting sort orders particles by bucket")
distinct = np.array([len(np.unique(cells[bucket == b], axis=0)) for b in np.flatnonzero(count)])
print(f"{T} buckets, {np.count_nonzero(count)} used, {np.sum(distinct > 1)} of them shared by two or more cells; "
      f"first buckets' counts {count[:8].tolist()} -> starts {start[:9].tolist()}")

# %% [markdown]
# Rows as runs.  With that hash the 27 cells around a particle are 27 unrelated buckets, and
# the walk is 27 chains of dependent loads (a bucket's start and end, then its entries): on a
# GPU that wait is most of a large frame.  The sort-based grid of particle codes numbers its
# cells densely, so the three cells of a row (one y and z, three x) sit side by side in its
# sorted array.  A hash can keep that property: hash the *row* (y, z) and add x,
# bucket = (row_hash(y, z) + x) mod T.  Then a row's cells are three consecutive buckets, and
# after the counting sort their entries are one slice of the sorted array, from
# start[b - 1] to start[b + 2]: nine slices a particle instead of 27 lookups.  Rows still
# share buckets, so the walk accepts an entry only if its row is the row being walked.
# And a pair needs finding once, not from both sides: let a pair in two cells belong to the
# particle whose cell comes first in (z, y, x) order, and a pair in one cell to the lower
# index.  Then a particle walks its own cell and the 13 after it: the own row from its own
# cell, the row above, and the three rows of the layer above, five slices
# (``kernels/spatial_hash_runs.py``, method ``spatial-hash-runs``; molecular dynamics codes
# call it a half shell).

# %%
lesson.cell("Rows as runs, by hand",
            "The row hash in numpy: a row's three cells are one slice of the sorted array.")
from kernels.spatial_hash_runs import run_bucket_of  # noqa: E402

run_bucket = run_bucket_of.py_func(cells[:, 0], cells[:, 1], cells[:, 2], T - 1).astype(np.int64)
run_start = np.concatenate([[0], np.cumsum(np.bincount(run_bucket, minlength=T))])
run_sorted = np.argsort(run_bucket, kind="stable")
firsts = run_bucket_of.py_func(cells[:, 0] - 1, cells[:, 1], cells[:, 2], T - 1).astype(np.int64)
busy = np.where(firsts + 3 <= T, np.bincount(run_bucket, minlength=T)[run_bucket], -1)
i = int(np.argmax(busy))  # a particle in a busy bucket whose own row's run does not wrap past T - 1
cx, cy, cz = map(int, cells[i])
first = int(firsts[i])
if first + 3 <= T:  # (a run that wraps, the kernel reads as two slices)
    in_slice = set(run_sorted[run_start[first]:run_start[first + 3]].tolist())
    in_row = {j for j in range(n) if cells[j, 1] == cy and cells[j, 2] == cz and abs(int(cells[j, 0]) - cx) <= 1}
    check(in_row <= in_slice, "the row's three cells are one slice of the sorted array")
    print(f"particle {i}, row (y, z) = ({cy}, {cz}): buckets {first}..{first + 2}, slots "
          f"{run_start[first]}..{run_start[first + 3] - 1}: {len(in_slice)} entries, {len(in_row)} of them in the row")
else:
    print(f"particle {i}'s run wraps past bucket {T - 1}: the kernel reads it as two slices")
runs_res = kernels.detect(x0, x1, radius, method="spatial-hash-runs", exclude=springs)
check(np.array_equal(runs_res.candidates, res.candidates) and np.array_equal(runs_res.toi, res.toi),
      "spatial-hash-runs finds the same candidates and times")
print("lookups a particle: 27 buckets (spatial-hash) against 5 runs (spatial-hash-runs, half the neighbourhood)")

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
            "Median frame time of the balanced passes and of the two grids at three sizes.")
sizes = [lesson.n // 4, lesson.n // 2, lesson.n] if kernels.IS_SIMULATOR else [2000, 8000, 24000, 96000]
table = kernels.ExclusionTable
rows = []
for size in sizes:
    a0, a1, s, _ = sheet_of(size)
    t = table(s, len(a0))
    for method in ("balanced-direct", "spatial-hash", "spatial-hash-runs"):
        kernels.detect(a0, a1, radius, method=method, exclude=t)  # warm-up
        runs = [kernels.detect(a0, a1, radius, method=method, exclude=t).timings for _ in range(3)]
        ms = float(np.median([r["total"] - r.get("upload", 0.0) for r in runs]))
        rows.append((method, len(a0), ms))
        print(f"{method:>16} n = {len(a0):6d}: {ms:9.3f} ms")
p = plt()
fig, ax = p.subplots(figsize=(6, 3.8))
for method in ("balanced-direct", "spatial-hash", "spatial-hash-runs"):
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
# 24K and 48K particles on an H200), while the grids stay near slope 1: their work per
# particle is the occupancy of 27 cells, a constant for cloth.  Whether the runs beat the
# 27 lookups is a GPU question (the simulator has no memory latency to hide); on a GPU
# this cell times both, and ``validation.bench`` times them at a million particles.  In
# the simulator the lines measure Python, not a GPU: there the grids are usually *slower*
# at these tiny sizes, because their extra launches (cell size, hashing, the bucket scan,
# the scatter) cost more than the few all-pairs tests they save (three runs each, on a
# CPU that may be busy: the order can flip).  The same is true on a GPU for small n:
# launch overhead, not arithmetic, is what a grid pays.  `python -m validation.bench`
# measures them against CuPy and Warp at 24K, 96K and a million particles by default
# (`--sizes` picks others).
