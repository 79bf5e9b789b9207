"""Stage 4: turn slots into pairs and times of impact (the paper's pass 2).

Two versions, same output:

* ``emit_paper`` (Algorithm 2, Fig. 6): one thread per *slot* s.  It finds the
  owner i of s (the last i with ``offsets[i] <= s``: the paper's ``tex_Related``
  G channel, found here by binary search in the scan instead of a stored table)
  and the rank ``B = s - offsets[i]`` (the B channel), then re-runs i's partner
  tests until the B-th hit, which names j.  It repeats pass 1's tests, as the
  paper admits, but every thread's work is bounded by (n - 1) / 2 tests.
* ``emit_direct``: one thread per *primitive* re-walks its partners once and
  writes every hit from its own offset.  No binary search, no repeated prefix of
  tests per slot; possible because a CUDA thread, unlike a 2008 fragment, can
  write many outputs.

Both check that they find exactly the hits pass 1 counted and raise a flag
otherwise (on a GPU an overrun would silently corrupt memory).  ``emit_direct``
sees both directions.  ``emit_paper`` sees a hit counted that is not there (a
slot's walk ends without its B-th hit) and, for a primitive with at least one
slot, a hit there that was not counted: the thread of its last slot walks on to
the end of its partners and flags any further hit, which keeps every thread
within the (n - 1) / 2 tests of one full walk.  A primitive pass 1 counted no
hit for has no slot, hence no thread; its missing hits stay unseen, as they would
in the paper's per-slot pass (seeing them means running pass 1 again).

The flags live in the frame's ``status`` buffer (``kernels.status``):
``status[STATUS_MISMATCH]`` = 1 if pass 2 disagrees with pass 1,
``status[STATUS_OVERFLOW]`` = 1 if a slot lies past the output's capacity
(``pairs.shape[0]``: a captured graph, ``kernels.frame_graph``, sizes its output
before it knows m; those slots are then not written), and the direct emits'
thread 0 writes ``status[STATUS_TOTAL]`` = m, so a caller that never read m
before the emit learns it with the flags.

Both run the swept-sphere test (``swept_sphere_toi``) with the pair's certified
contact distance (R_i + R_j plus its float32 pad, ``kernels.precision``), and
write the pair as (min, max) and its time of impact (``NO_CONTACT`` if the
spheres never meet: the slot is an AABB candidate but not a collision).
"""

from __future__ import annotations

from numba import cuda

from .count import is_candidate, is_candidate_mapped, num_partners_balanced, num_partners_unbalanced, partner
from .precision import contact_distance_certified
from .status import STATUS_MISMATCH, STATUS_OVERFLOW, STATUS_SIZE, STATUS_TOTAL  # noqa: F401  (re-exported)
from .toi import swept_sphere_toi

TPB_EMIT = 128


@cuda.jit(device=True, inline=True)
def writable_end(offsets, i, n, pairs, status):
    """End of primitive i's slots clamped to the output's capacity (flagging an overflow); thread 0
    also publishes the total m."""
    if i == 0:
        status[STATUS_TOTAL] = offsets[n]
    end = offsets[i + 1]
    if end > pairs.shape[0]:
        status[STATUS_OVERFLOW] = 1
        return pairs.shape[0]
    return end


@cuda.jit(device=True, inline=True)
def check_found(status, found, first, end, capacity_end):
    """Pass 2 found ``found`` hits for slots [first, end); a walk cut short by the capacity is not a mismatch."""
    if end == capacity_end and found != end - first:
        status[STATUS_MISMATCH] = 1


@cuda.jit(device=True)
def owner_of_slot(offsets, n, s):
    """Last i in [0, n) with offsets[i] <= s (primitives with no hits share offsets)."""
    left = 0
    right = n  # invariant: offsets[left] <= s < offsets[right]
    while right - left > 1:
        mid = (left + right) // 2
        if offsets[mid] <= s:
            left = mid
        else:
            right = mid
    return left


@cuda.jit(device=True)
def write_pair(x0, x1, radius, i, j, s, pairs, toi):
    a = min(i, j)
    b = max(i, j)
    pairs[s, 0] = a
    pairs[s, 1] = b
    toi[s] = swept_sphere_toi(x0, x1, a, b, contact_distance_certified(x0, x1, radius, a, b))


@cuda.jit
def emit_paper(lo, hi, x0, x1, radius, excl_off, excl_nbr, offsets, balanced, pairs, toi, status):
    """One thread per slot, so the caller launches offsets[n] threads: it has read m, and sized pairs to it."""
    s = cuda.grid(1)
    n = lo.shape[0]
    if s == 0:
        status[STATUS_TOTAL] = offsets[n]
    if s >= offsets[n]:
        return
    if s >= pairs.shape[0]:
        status[STATUS_OVERFLOW] = 1
        return
    i = owner_of_slot(offsets, n, s)
    rank = s - offsets[i]
    n_partners = num_partners_balanced(i, n) if balanced else num_partners_unbalanced(i, n)
    last_slot = s == offsets[i + 1] - 1
    hits = 0
    j = -1
    for k in range(1, n_partners + 1):
        candidate = partner(i, k, n)
        if is_candidate(lo, hi, excl_off, excl_nbr, i, candidate):
            if hits == rank:
                j = candidate
                if not last_slot:
                    break
            elif hits > rank:
                status[STATUS_MISMATCH] = 1  # a hit after i's last counted one: pass 1 counted too few
                break
            hits += 1
    if j < 0:
        status[STATUS_MISMATCH] = 1  # pass 1 counted a hit that pass 2 cannot find: never silently
        return
    write_pair(x0, x1, radius, i, j, s, pairs, toi)


@cuda.jit
def emit_direct(lo, hi, x0, x1, radius, excl_off, excl_nbr, offsets, pairs, toi, status):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i >= n:
        return
    s = offsets[i]
    first = s
    full_end = offsets[i + 1]
    end = writable_end(offsets, i, n, pairs, status)
    for k in range(1, num_partners_balanced(i, n) + 1):
        j = partner(i, k, n)
        if is_candidate(lo, hi, excl_off, excl_nbr, i, j):
            if s >= end:
                # more hits than pass 1 counted (or than the capacity holds): stop rather than overrun
                check_found(status, s - first + 1, first, full_end, end)
                return
            write_pair(x0, x1, radius, i, j, s, pairs, toi)
            s += 1
    check_found(status, s - first, first, full_end, end)


@cuda.jit
def emit_direct_mapped(lo, hi, x0, x1, radius, ids, excl_off, excl_nbr, offsets, pairs, toi, status):
    """``emit_direct`` on a compacted subset: pairs are written in the cloth's numbering (ids is sorted,
    so i < j survives the mapping)."""
    i = cuda.grid(1)
    n = lo.shape[0]
    if i >= n:
        return
    s = offsets[i]
    first = s
    full_end = offsets[i + 1]
    end = writable_end(offsets, i, n, pairs, status)
    for k in range(1, num_partners_balanced(i, n) + 1):
        j = partner(i, k, n)
        if is_candidate_mapped(lo, hi, ids, excl_off, excl_nbr, i, j):
            if s >= end:
                check_found(status, s - first + 1, first, full_end, end)
                return
            write_pair(x0, x1, radius, i, j, s, pairs, toi)
            pairs[s, 0] = ids[pairs[s, 0]]
            pairs[s, 1] = ids[pairs[s, 1]]
            s += 1
    check_found(status, s - first, first, full_end, end)
