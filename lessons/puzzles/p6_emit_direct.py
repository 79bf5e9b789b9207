"""Puzzle 6: the direct emit (lesson 7): one thread per primitive writes all of its pairs.

Thread i walks its balanced partners (j = partner(i, k, n), k = 1 .. num_partners_balanced(i, n),
as in puzzle 3) once more and writes every candidate it meets, in that order, to consecutive slots
from ``offsets[i]`` on, with ``write_pair(x0, x1, radius, i, j, s, pairs, toi)``.  No binary search,
no slot re-walking a prefix of the tests: a CUDA thread, unlike a 2008 fragment, can write many
outputs.

You may call ``is_candidate``, ``partner``, ``num_partners_balanced`` (``kernels.count``) and
``write_pair`` (``kernels.emit``).

Spec: as puzzle 5 with the balanced walk: slot s holds the s-th candidate in walk order as
(min, max) with its time of impact (never late, early by at most the pair's certified float32 pad).
``status[STATUS_MISMATCH]`` and ``status[STATUS_OVERFLOW]`` must stay 0; the rest is not checked.  Threads
>= n write nothing.
"""

import numpy as np
from numba import cuda

from kernels import emit as solution
from kernels import reference as ref
from kernels.count import is_candidate, num_partners_balanced, partner  # noqa: F401  (yours to call)
from kernels.emit import write_pair  # noqa: F401  (yours to call)
from kernels.status import STATUS_MISMATCH, STATUS_OVERFLOW, STATUS_SIZE
from lessons.puzzles._check import (Case, Puzzle, awkward_sizes, certified_times_agree, exact, pair_times,
                                    random_frame, slots_in_walk_order)

BLOCK = 8


@cuda.jit
def emit_direct(lo, hi, x0, x1, radius, excl_off, excl_nbr, offsets, pairs, toi, status):
    i = cuda.grid(1)
    n = lo.shape[0]
    # FILL ME IN, roughly 9 lines: from slot offsets[i], write each candidate of i's balanced walk
    pass


def make_case(rng, n):
    f = random_frame(rng, n)
    lo64, hi64 = f["lo"].astype(np.float64), f["hi"].astype(np.float64)
    offsets = ref.exclusive_scan(ref.counts(lo64, hi64, True, f["exclude"]))
    m = int(offsets[-1])
    args = dict(lo=f["lo"], hi=f["hi"], x0=f["x0"], x1=f["x1"], radius=f["radius"], excl_off=f["excl_off"],
                excl_nbr=f["excl_nbr"], offsets=offsets,
                pairs=np.full((m, 2), -1, np.int64), toi=np.full(m, np.nan, np.float32),
                status=np.zeros(STATUS_SIZE, np.int64))
    return Case(n, args, ("pairs", "toi", "status"), threads=n, block=BLOCK, what=f"n = {n}, m = {m} slots",
                extra={"exclude": f["exclude"]})


def _slots(case):
    a = case.args
    return slots_in_walk_order(a["lo"], a["hi"], case.extra["exclude"], True)


def spec(case):
    a = case.args
    pairs = _slots(case)
    t, _, _ = pair_times(a["x0"], a["x1"], a["radius"], pairs)
    return {"pairs": pairs, "toi": t, "status": np.zeros(2, np.int64)}


def compare(case, name, got, want):
    if name == "status":
        return exact(got[[STATUS_MISMATCH, STATUS_OVERFLOW]], want)
    if name == "toi":
        a = case.args
        t_ref, t_early, ambiguous = pair_times(a["x0"], a["x1"], a["radius"], _slots(case))
        return certified_times_agree(got, t_ref, t_early, ambiguous)
    return exact(got, want)


PUZZLE = Puzzle(
    name="emit_direct", title="the direct emit: one thread per primitive writes its pairs from its offset",
    kernel=emit_direct, solution=solution.emit_direct,
    make_case=make_case, spec=spec, compare=compare,
    visible=lambda: [make_case(np.random.default_rng(14), 7)],
    sizes=lambda rng: awkward_sizes(rng, 9, 30, BLOCK),
    explain="thread i writes its balanced walk's candidates to slots offsets[i], offsets[i] + 1, ...",
)
