"""Puzzle 2: the unbalanced count (the paper's Fig. 3, lesson 3).

Thread i counts the partners j > i whose swept box overlaps its own and that the exclusion table
(cloth springs) does not list.  You may call ``is_candidate(lo, hi, excl_off, excl_nbr, i, j)``
from ``kernels.count``: the closed box test and the table lookup in one.

Spec: ``counts[i]`` = number of j in i+1 .. n-1 with overlapping boxes, not excluded
(``kernels.reference.counts(lo, hi, balanced=False, exclude)``).  More threads are launched than
there are primitives (n is never a multiple of the block): the extra ones must write nothing.
"""

import numpy as np
from numba import cuda

from kernels import count as solution
from kernels import reference as ref
from kernels.count import is_candidate  # noqa: F401  (yours to call)
from lessons.puzzles._check import Case, Puzzle, awkward_sizes, random_frame

BLOCK = 8


@cuda.jit
def count_unbalanced(lo, hi, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    n = lo.shape[0]
    # FILL ME IN, roughly 6 lines: if i is a primitive, count the candidates j = i+1 .. n-1 into counts[i]
    pass


def make_case(rng, n):
    f = random_frame(rng, n)
    args = dict(lo=f["lo"], hi=f["hi"], excl_off=f["excl_off"], excl_nbr=f["excl_nbr"],
                counts=np.full(n, -1, np.int32))  # poisoned: an entry never written fails
    return Case(n, args, ("counts",), threads=n, block=BLOCK, what=f"n = {n}", extra={"exclude": f["exclude"]})


def spec(case):
    a = case.args
    return {"counts": ref.counts(a["lo"].astype(np.float64), a["hi"].astype(np.float64), False,
                                 case.extra["exclude"]).astype(np.int32)}


PUZZLE = Puzzle(
    name="count_unbalanced", title="the unbalanced count (Fig. 3)",
    kernel=count_unbalanced, solution=solution.count_unbalanced,
    make_case=make_case, spec=spec,
    visible=lambda: [make_case(np.random.default_rng(2), 7)],
    sizes=lambda rng: awkward_sizes(rng, 9, 40, BLOCK),
    explain="counts[i] = candidates among j = i+1 .. n-1 (boxes overlap, not excluded); threads >= n write nothing",
)
