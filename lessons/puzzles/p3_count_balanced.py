"""Puzzle 3: the balanced count (Algorithm 1, Fig. 4, lesson 4), for odd and even n.

Thread i tests the next (n - 1) // 2 primitives, wrapping around: j = (i + k) mod n for
k = 1 .. (n - 1) // 2.  For even n the offset k = n / 2 joins i and i + n / 2 from both ends, so
only the lower half (i < n / 2) takes it: every pair is tested exactly once.  You may call
``is_candidate(lo, hi, excl_off, excl_nbr, i, j)`` from ``kernels.count``.

Spec: ``kernels.reference.counts(lo, hi, balanced=True, exclude)``; threads >= n write nothing.
"""

import numpy as np
from numba import cuda

from kernels import count as solution
from kernels import reference as ref
from kernels.count import is_candidate  # noqa: F401  (yours to call)
from lessons.puzzles._check import Case, Puzzle, awkward_sizes, random_frame

BLOCK = 8


@cuda.jit
def count_balanced(lo, hi, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    n = lo.shape[0]
    # FILL ME IN, roughly 9 lines: how many partners thread i has (odd n, even n), then count its candidates
    pass


def make_case(rng, n):
    # an even n always has a candidate at the shared offset n / 2, so a kernel that skips it, or takes it
    # twice, always fails
    half = [(int(i), int(i) + n // 2) for i in rng.choice(n // 2, 2, replace=False)] if n % 2 == 0 else []
    f = random_frame(rng, n, touching=half)
    args = dict(lo=f["lo"], hi=f["hi"], excl_off=f["excl_off"], excl_nbr=f["excl_nbr"],
                counts=np.full(n, -1, np.int32))
    return Case(n, args, ("counts",), threads=n, block=BLOCK, what=f"n = {n} ({'even' if n % 2 == 0 else 'odd'})",
                extra={"exclude": f["exclude"]})


def spec(case):
    a = case.args
    return {"counts": ref.counts(a["lo"].astype(np.float64), a["hi"].astype(np.float64), True,
                                 case.extra["exclude"]).astype(np.int32)}


PUZZLE = Puzzle(
    name="count_balanced", title="the balanced count (Algorithm 1, Fig. 4), odd and even n",
    kernel=count_balanced, solution=solution.count_balanced,
    make_case=make_case, spec=spec,
    visible=lambda: [make_case(np.random.default_rng(3), 7), make_case(np.random.default_rng(14), 8)],
    sizes=lambda rng: awkward_sizes(rng, 9, 40, BLOCK),
    explain="thread i tests (i + k) mod n for k = 1 .. (n-1)//2, plus k = n/2 when n is even and i < n/2",
)
