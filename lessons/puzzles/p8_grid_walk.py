"""Puzzle 8: the spatial hash's 27-cell walk (lesson 10): the count pass of the uniform grid.

The host has already sorted the particles into cells of side h, the largest side of the *small*
boxes: small particle i's cell is ``cells[i]`` (three integers), cells are hashed into T buckets
(``bucket_of(cx, cy, cz, mask)`` from ``kernels.spatial_hash``, mask = T - 1 =
bucket_start.shape[0] - 2), and the particles of bucket b are
``sorted_id[bucket_start[b]:bucket_start[b + 1]]``, with their cells in ``sorted_cells`` at the same
positions, and their boxes in ``sorted_boxes`` (lo then hi: six floats, so a walk reads a bucket's
boxes from consecutive memory); ``bucket[i]`` is i's bucket.  A box more than four times the median
side is *big*: it has no cell (``bucket[i] = -1``) and is listed in ``big_ids[0:counters[1]]``
instead, so that one fast particle cannot make every cell huge.

Thread i (small): boxes that overlap have centres at most h apart on every axis, so their cells
differ by at most one per axis: visit the 27 cells around i's own, walk each visited cell's bucket
and count the partners j > i there whose boxes overlap i's and which are not excluded
(``is_candidate(lo, hi, excl_off, excl_nbr, i, j)`` from ``kernels.count``).  Two cells may share
a bucket: count j only if its own cell is the cell being visited, or a pair is counted twice.
Then every thread tests the big list: a small i owns its pairs with every big j, a big i those with
the big j > i.

The project's walk (``kernels.spatial_hash.neighbour_hits``) runs inside ``walk_scan_emit``, which
also scans and emits in the same launch; the solution here is a thin kernel that calls it in its
counting mode (``lessons/puzzles/_solutions.py``).

Spec: ``counts[i]`` = the candidate pairs i owns: (i, j > i) when both are small, the small one's when
one is big, the smaller index's when both are.  Threads >= n write nothing.
"""

import numpy as np
from numba import cuda

from kernels import reference as ref
from kernels.count import is_candidate  # noqa: F401  (yours to call)
from kernels.spatial_hash import CELL_MARGIN, COUNTER_BIG, bucket_of, bucket_table_size  # noqa: F401
from lessons.puzzles import _solutions as solution
from lessons.puzzles._check import Case, Puzzle, awkward_sizes, random_frame

BLOCK = 8
BIG_SIDE = 4.0  # a box this many times the median side is big (the project bins sides by powers of two)


@cuda.jit
def count_grid(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids, counters,
               excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    # FILL ME IN, roughly 22 lines: for i < n: if i is small, the 27 cells (dx, dy, dz in -1, 0, 1) around
    # cells[i], each cell's bucket, its particles j > i whose own cell is that cell and which are candidates;
    # then the big list, j owned as the spec says
    pass


def grid_of(lo, hi):
    """The host's side of the grid, in numpy: big boxes, cell size, cells, buckets and the counting sort."""
    lo64, hi64 = lo.astype(np.float64), hi.astype(np.float64)
    side = (hi64 - lo64).max(axis=1)
    big = side > BIG_SIDE * np.median(side)
    h = side[~big].max() * CELL_MARGIN
    cells = np.floor(0.5 * (lo64 + hi64) / h).astype(np.int32)
    cells[big] = 0  # big boxes have no cell
    table = bucket_table_size(len(lo))
    bucket = np.array([bucket_of.py_func(*map(int, c), table - 1) for c in cells], np.int32)
    bucket[big] = -1
    small = np.flatnonzero(~big)
    order = small[np.argsort(bucket[small], kind="stable")]
    bucket_start = np.concatenate([[0], np.cumsum(np.bincount(bucket[small], minlength=table))]).astype(np.int64)
    big_ids = np.full(len(lo), -1, np.int32)
    big_ids[:big.sum()] = np.flatnonzero(big)[::-1]  # any order: the device's atomics give one
    counters = np.zeros(2, np.int32)
    counters[COUNTER_BIG] = big.sum()
    sorted_id = np.full(len(lo), -1, np.int32)
    sorted_id[:len(order)] = order
    sorted_cells = np.zeros((len(lo), 3), np.int32)
    sorted_cells[:len(order)] = cells[order]
    sorted_boxes = np.zeros((len(lo), 6), np.float32)
    sorted_boxes[:len(order)] = np.concatenate([lo, hi], axis=1)[order]
    return dict(cells=cells, bucket_start=bucket_start, sorted_id=sorted_id, sorted_cells=sorted_cells,
                sorted_boxes=sorted_boxes, bucket=bucket, big_ids=big_ids, counters=counters), big


def make_case(rng, n, fast=None):
    """n particles; with ``fast`` (the random cases) one or two of them move far: big boxes."""
    fast = True if fast is None else fast
    f = random_frame(rng, n, overlaps_per_particle=3.0)
    if fast:
        for k in rng.choice(n, int(rng.integers(1, 3)), replace=False):
            direction = rng.normal(0.0, 1.0, 3)
            step = direction / np.linalg.norm(direction) * rng.uniform(1.5, 3.0)  # ten times a box side: big
            f["x1"][k] = f["x0"][k] + step.astype(np.float32)
        f["lo"], f["hi"] = (b.astype(np.float32) for b in ref.swept_sphere_bounds(f["x0"], f["x1"], f["radius"]))
    walk, big = grid_of(f["lo"], f["hi"])
    args = dict(lo=f["lo"], hi=f["hi"], **walk, excl_off=f["excl_off"], excl_nbr=f["excl_nbr"],
                counts=np.full(n, -1, np.int32))
    occupied = len(np.unique(walk["cells"][~big], axis=0))
    return Case(n, args, ("counts",), threads=n, block=BLOCK,
                what=f"n = {n} in {occupied} cells, {len(walk['bucket_start']) - 1} buckets, {big.sum()} big",
                extra={"exclude": f["exclude"], "big": big})


def spec(case):
    a = case.args
    big = case.extra["big"]
    pairs = ref.candidate_pairs(a["lo"].astype(np.float64), a["hi"].astype(np.float64), case.extra["exclude"])
    i, j = pairs[:, 0], pairs[:, 1]  # i < j
    owner = np.where(big[i] & ~big[j], j, i)  # the small one owns a pair with a big one
    return {"counts": np.bincount(owner, minlength=case.n).astype(np.int32)}


PUZZLE = Puzzle(
    name="grid_walk", title="the spatial hash's 27-cell walk (and its list of big boxes)",
    kernel=count_grid, solution=solution.count_grid,
    make_case=make_case, spec=spec,
    visible=lambda: [make_case(np.random.default_rng(8), 9, fast=False)],
    sizes=lambda rng: awkward_sizes(rng, 17, 45, BLOCK),
    explain="counts[i] = partners j > i in the 27 cells around i's own cell, boxes overlapping, not excluded; "
            "then the big boxes",
)
