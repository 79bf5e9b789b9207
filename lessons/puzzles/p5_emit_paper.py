"""Puzzle 5: the paper's emit pass (Algorithm 2, Fig. 6, lesson 6): one thread per output slot.

Slot s belongs to the primitive i that owns it in the scan: the last i with ``offsets[i] <= s``
(find it by binary search: primitives with no hits share an offset), and it is i's B-th hit,
``B = s - offsets[i]`` (the paper's tex_Related, channels G and B).  Re-run i's partner walk
(j = partner(i, k, n) for k = 1 .. its number of partners, balanced or not as ``balanced`` says)
until the B-th candidate (counting from 0): that is j.  Then write the pair and its time of impact
with ``write_pair(x0, x1, radius, i, j, s, pairs, toi)``.

You may call, from ``kernels.count``: ``is_candidate``, ``partner``, ``num_partners_balanced``,
``num_partners_unbalanced``; from ``kernels.emit``: ``write_pair``.

Spec: slot s holds the s-th candidate in walk order (primitive by primitive, each in the order its
walk meets them) as (min, max), with the float64 time of impact (inf: the spheres never meet).
``status`` (``kernels.status``) holds two flags that must stay 0 here (``status[STATUS_MISMATCH]``: pass 2
could not find a hit pass 1 counted; ``status[STATUS_OVERFLOW]``: a slot past the output); the rest is not
checked.  ``write_pair`` solves with the pair's certified contact distance (``kernels.precision``), so a
time may come early by that pad, never late.  Exactly m threads
are launched, one per slot, rounded up to whole blocks.
"""

import numpy as np
from numba import cuda

from kernels import emit as solution
from kernels import reference as ref
from kernels.count import is_candidate, num_partners_balanced, num_partners_unbalanced, partner  # noqa: F401
from kernels.emit import write_pair  # noqa: F401  (yours to call)
from kernels.status import STATUS_MISMATCH, STATUS_OVERFLOW, STATUS_SIZE
from lessons.puzzles._check import (Case, Puzzle, awkward_sizes, certified_times_agree, exact, pair_times,
                                    random_frame, slots_in_walk_order)

BLOCK = 8


@cuda.jit
def emit_paper(lo, hi, x0, x1, radius, excl_off, excl_nbr, offsets, balanced, pairs, toi, status):
    s = cuda.grid(1)
    n = lo.shape[0]
    # FILL ME IN, roughly 20 lines: skip s >= offsets[n]; owner i by binary search; rank B = s - offsets[i];
    # walk i's partners to its B-th candidate j; write_pair(...)
    pass


def make_case(rng, n, balanced=None):
    balanced = bool(rng.integers(2)) if balanced is None else balanced
    f = random_frame(rng, n)
    lo64, hi64 = f["lo"].astype(np.float64), f["hi"].astype(np.float64)
    offsets = ref.exclusive_scan(ref.counts(lo64, hi64, balanced, f["exclude"]))
    m = int(offsets[-1])
    args = dict(lo=f["lo"], hi=f["hi"], x0=f["x0"], x1=f["x1"], radius=f["radius"], excl_off=f["excl_off"],
                excl_nbr=f["excl_nbr"], offsets=offsets, balanced=balanced,
                pairs=np.full((m, 2), -1, np.int64), toi=np.full(m, np.nan, np.float32),
                status=np.zeros(STATUS_SIZE, np.int64))
    return Case(n, args, ("pairs", "toi", "status"), threads=m, block=BLOCK,
                what=f"n = {n}, m = {m} slots, {'balanced' if balanced else 'unbalanced'} walk",
                extra={"exclude": f["exclude"]})


def spec(case):
    a = case.args
    pairs = slots_in_walk_order(a["lo"], a["hi"], case.extra["exclude"], a["balanced"])
    t, _, _ = pair_times(a["x0"], a["x1"], a["radius"], pairs)
    return {"pairs": pairs, "toi": t, "status": np.zeros(2, np.int64)}


def compare(case, name, got, want):
    if name == "status":
        return exact(got[[STATUS_MISMATCH, STATUS_OVERFLOW]], want)
    if name == "toi":
        a = case.args
        t_ref, t_early, ambiguous = pair_times(a["x0"], a["x1"], a["radius"], slots_in_walk_order(
            a["lo"], a["hi"], case.extra["exclude"], a["balanced"]))
        return certified_times_agree(got, t_ref, t_early, ambiguous)
    return exact(got, want)


PUZZLE = Puzzle(
    name="emit_paper", title="the paper's emit: owner by binary search, then the B-th hit (Algorithm 2)",
    kernel=emit_paper, solution=solution.emit_paper,
    make_case=make_case, spec=spec, compare=compare,
    visible=lambda: [make_case(np.random.default_rng(12), 7, balanced=True)],
    sizes=lambda rng: awkward_sizes(rng, 9, 30, BLOCK),
    explain="slot s: owner i = last i with offsets[i] <= s, rank B = s - offsets[i], j = i's B-th candidate",
)
