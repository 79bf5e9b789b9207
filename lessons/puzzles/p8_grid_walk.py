"""Puzzle 8: the spatial hash's 27-cell walk (lesson 10): the count pass of the uniform grid.

The host has already sorted the particles into cells of side h = the largest box side: particle i's
cell is ``cells[i]`` (three integers), cells are hashed into T buckets
(``bucket_of(cx, cy, cz, mask)`` from ``kernels.spatial_hash``, mask = T - 1 = bucket_start.shape[0]
- 2), and the particles of bucket b are ``sorted_id[bucket_start[b]:bucket_start[b + 1]]``, with
their cells in ``sorted_cells`` at the same positions.

Boxes that overlap have centres at most h apart on every axis, so their cells differ by at most one
per axis: thread i visits the 27 cells around its own, walks each visited cell's bucket and counts
the partners j > i there whose boxes overlap its own and which are not excluded
(``is_candidate(lo, hi, excl_off, excl_nbr, i, j)`` from ``kernels.count``).  Two cells may share
a bucket: count j only if its own cell is the cell being visited, or a pair is counted twice.

The kernel keeps the project's signature (``kernels.spatial_hash.count_grid``): ``x0``, ``x1``,
``radius``, ``unused_pairs`` and ``unused_toi`` are there for its emit pass and are not needed here.

Spec: ``counts[i]`` = the number of j > i with overlapping boxes, not excluded: exactly the
unbalanced count (``kernels.reference.counts(lo, hi, balanced=False, exclude)``), found in O(1) cells
instead of n - 1 - i tests.  Threads >= n write nothing.
"""

import numpy as np
from numba import cuda

from kernels import reference as ref
from kernels import spatial_hash as solution
from kernels.count import is_candidate  # noqa: F401  (yours to call)
from kernels.spatial_hash import CELL_MARGIN, bucket_of, bucket_table_size  # noqa: F401  (bucket_of: yours)
from lessons.puzzles._check import Case, Puzzle, awkward_sizes, random_frame

BLOCK = 8


@cuda.jit
def count_grid(lo, hi, cells, bucket_start, sorted_id, sorted_cells, excl_off, excl_nbr, x0, x1, radius,
               unused_pairs, unused_toi, counts):
    i = cuda.grid(1)
    # FILL ME IN, roughly 16 lines: for i < n, the 27 cells (dx, dy, dz in -1, 0, 1) around cells[i]; each
    # cell's bucket; its particles j > i whose own cell is that cell and which are candidates
    pass


def grid_of(lo, hi):
    """The host's side of the grid, in numpy: cell size, cells, buckets and the counting sort."""
    lo64, hi64 = lo.astype(np.float64), hi.astype(np.float64)
    h = (hi64 - lo64).max() * CELL_MARGIN
    cells = np.floor(0.5 * (lo64 + hi64) / h).astype(np.int32)
    table = bucket_table_size(len(lo))
    bucket = np.array([bucket_of.py_func(*map(int, c), table - 1) for c in cells], np.int64)
    order = np.argsort(bucket, kind="stable")
    bucket_start = np.concatenate([[0], np.cumsum(np.bincount(bucket, minlength=table))]).astype(np.int64)
    return cells, bucket_start, order.astype(np.int32), cells[order]


def make_case(rng, n):
    f = random_frame(rng, n, overlaps_per_particle=3.0)
    cells, bucket_start, sorted_id, sorted_cells = grid_of(f["lo"], f["hi"])
    args = dict(lo=f["lo"], hi=f["hi"], cells=cells, bucket_start=bucket_start, sorted_id=sorted_id,
                sorted_cells=sorted_cells, excl_off=f["excl_off"], excl_nbr=f["excl_nbr"], x0=f["x0"], x1=f["x1"],
                radius=f["radius"], unused_pairs=np.zeros((1, 2), np.int64), unused_toi=np.zeros(1, np.float32),
                counts=np.full(n, -1, np.int32))
    occupied = len(np.unique(cells, axis=0))
    return Case(n, args, ("counts",), threads=n, block=BLOCK,
                what=f"n = {n} in {occupied} cells, {len(bucket_start) - 1} buckets", extra={"exclude": f["exclude"]})


def spec(case):
    a = case.args
    return {"counts": ref.counts(a["lo"].astype(np.float64), a["hi"].astype(np.float64), False,
                                 case.extra["exclude"]).astype(np.int32)}


PUZZLE = Puzzle(
    name="grid_walk", title="the spatial hash's 27-cell walk",
    kernel=count_grid, solution=solution.count_grid,
    make_case=make_case, spec=spec,
    visible=lambda: [make_case(np.random.default_rng(8), 9)],
    sizes=lambda rng: awkward_sizes(rng, 17, 45, BLOCK),
    explain="counts[i] = partners j > i in the 27 cells around i's own cell, boxes overlapping, not excluded",
)
