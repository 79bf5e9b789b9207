"""Stage 2: how many partners each primitive's AABB overlaps (the paper's pass 1).

Both variants walk the same sequence of partners ``j = (i + k) mod n`` for
``k = 1 .. num_partners(i, n)``; only ``num_partners`` differs:

* ``count_unbalanced`` (Fig. 3): thread i tests every j > i, i.e. ``n - 1 - i``
  partners.  Thread 0 does n - 1 tests, thread n - 1 none: the slowest thread
  sets the time and half of the machine idles.
* ``count_balanced`` (Fig. 4, Algorithm 1): thread i tests the next (n - 1) / 2
  primitives, wrapping around.  Pair (i, j) lands on ``min(i, j)`` when
  ``|i - j| <= (n - 1) / 2`` and on ``max(i, j)`` otherwise.  For even n the
  offset n / 2 joins i and i + n / 2 from *both* ends; only threads
  ``i < n / 2`` take it, so it is tested exactly once.

Pairs listed in the exclusion table (cloth springs, say) are skipped; the table
is CSR: the excluded partners of i are ``excl_nbr[excl_off[i]:excl_off[i + 1]]``,
sorted, so a binary search finds them.
"""

from __future__ import annotations

from numba import cuda

from .example_args import i64

TPB_COUNT = 128


@cuda.jit(device=True, inline=True)
def aabb_overlap(lo, hi, i, j):
    """Closed-interval box test: boxes that only touch do overlap."""
    return (lo[i, 0] <= hi[j, 0] and lo[j, 0] <= hi[i, 0]
            and lo[i, 1] <= hi[j, 1] and lo[j, 1] <= hi[i, 1]
            and lo[i, 2] <= hi[j, 2] and lo[j, 2] <= hi[i, 2])


@cuda.jit(device=True)
def is_excluded(excl_off, excl_nbr, i, j):
    left = excl_off[i]
    right = excl_off[i + 1]
    while left < right:
        mid = (left + right) // 2
        v = excl_nbr[mid]
        if v == j:
            return True
        if v < j:
            left = mid + 1
        else:
            right = mid
    return False


@cuda.jit(device=True, inline=True)
def num_partners_unbalanced(i, n):
    return n - 1 - i


@cuda.jit(device=True, inline=True)
def num_partners_balanced(i, n):
    k = (n - 1) // 2
    if n % 2 == 0 and i < n // 2:
        k += 1  # the shared offset n/2 of even n, taken by the lower half only
    return k


@cuda.jit(device=True, inline=True)
def partner(i, k, n):
    j = i + k
    if j >= n:
        j -= n
    return j


@cuda.jit(device=True, inline=True)
def is_candidate(lo, hi, excl_off, excl_nbr, i, j):
    return aabb_overlap(lo, hi, i, j) and not is_excluded(excl_off, excl_nbr, i, j)


@cuda.jit(device=True)
def count_hits(lo, hi, excl_off, excl_nbr, i, n_partners):
    n = lo.shape[0]
    hits = 0
    for k in range(1, n_partners + 1):
        if is_candidate(lo, hi, excl_off, excl_nbr, i, partner(i, k, n)):
            hits += 1
    return hits


@cuda.jit
def count_unbalanced(lo, hi, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i < n:
        counts[i] = count_hits(lo, hi, excl_off, excl_nbr, i, num_partners_unbalanced(i, n))


@cuda.jit
def count_balanced(lo, hi, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i < n:
        counts[i] = count_hits(lo, hi, excl_off, excl_nbr, i, num_partners_balanced(i, n))


@cuda.jit
def work_per_thread(balanced, work):
    """Lesson/test harness: how many pair tests each thread would do (Figs. 3 and 4)."""
    i = cuda.grid(1)
    n = work.shape[0]
    if i < n:
        work[i] = num_partners_balanced(i, n) if balanced else num_partners_unbalanced(i, n)


@cuda.jit
def list_partners(balanced, partners):
    """Test harness: row i lists the partners thread i tests, padded with -1."""
    i = cuda.grid(1)
    n = partners.shape[0]
    if i < n:
        k_max = num_partners_balanced(i, n) if balanced else num_partners_unbalanced(i, n)
        for k in range(partners.shape[1]):
            partners[i, k] = partner(i, k + 1, n) if k < k_max else -1


# --- the same balanced pass on a compacted subset (method "hierarchy") ---------------------------
# Row k of lo/hi is particle ids[k] of the cloth; the exclusion table stays in the cloth's numbering,
# so the table never has to be rebuilt for the subset.

@cuda.jit(device=True, inline=True)
def is_candidate_mapped(lo, hi, ids, excl_off, excl_nbr, i, j):
    return aabb_overlap(lo, hi, i, j) and not is_excluded(excl_off, excl_nbr, ids[i], ids[j])


@cuda.jit
def count_balanced_mapped(lo, hi, ids, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i < n:
        hits = 0
        for k in range(1, num_partners_balanced(i, n) + 1):
            if is_candidate_mapped(lo, hi, ids, excl_off, excl_nbr, i, partner(i, k, n)):
                hits += 1
        counts[i] = hits


def compile_examples() -> dict:
    """Example arguments of this module's kernels that no method launches (the lessons' harnesses), for
    ``validation.bench.compile_check``."""
    return {work_per_thread: (True, i64(4)), list_partners: (True, i64(4, 3))}
