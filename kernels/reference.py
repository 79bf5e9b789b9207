"""Float64 numpy reference for every stage of the particle pipeline.

Written for clarity and independence from the kernels: whole-array numpy, the
quadratic for the time of impact in forms that do not cancel (exact rational
arithmetic where float64 is within its rounding of a contact decision), and brute
force over all pairs (in row chunks, so 24K particles fit in memory).  Tests and the validation report
compare the GPU stages against these functions.
"""

from __future__ import annotations

import numpy as np


def _per_row(radius):
    """A scalar radius, or an (n,) array as an (n, 1) column that broadcasts over xyz."""
    r = np.asarray(radius, np.float64)
    return r[:, None] if r.ndim == 1 else r


def swept_sphere_bounds(x0, x1, radius):
    x0 = np.asarray(x0, np.float64)
    x1 = np.asarray(x1, np.float64)
    return np.minimum(x0, x1) - _per_row(radius), np.maximum(x0, x1) + _per_row(radius)


def contact_distance(radius, i, j):
    """R_i + R_j for index arrays i, j (2R for a single radius)."""
    r = np.asarray(radius, np.float64)
    return r[i] + r[j] if r.ndim == 1 else np.full(np.shape(i), 2.0 * r)


def aabb_gap(lo, hi, i, j):
    """Signed separation of boxes i and j: <= 0 means they overlap (closed)."""
    return np.max(np.maximum(lo[i] - hi[j], lo[j] - hi[i]), axis=-1)


def tests_per_thread(n: int, balanced: bool) -> np.ndarray:
    i = np.arange(n)
    if not balanced:
        return n - 1 - i
    k = np.full(n, (n - 1) // 2)
    if n % 2 == 0:
        k[: n // 2] += 1
    return k


def partner_lists(n: int, balanced: bool) -> list[np.ndarray]:
    """Partners each thread tests, in order: (i + k) mod n, k = 1..tests_per_thread."""
    return [(i + np.arange(1, k + 1)) % n for i, k in enumerate(tests_per_thread(n, balanced))]


def excluded_keys(exclude, n):
    """Sorted unique keys i * n + j (i < j) of the excluded pairs."""
    if exclude is None or len(exclude) == 0:
        return np.zeros(0, np.int64)
    e = np.sort(np.asarray(exclude, np.int64), axis=1)
    return np.unique(e[:, 0] * n + e[:, 1])


def candidate_pairs(lo, hi, exclude=None, chunk: int = 2048) -> np.ndarray:
    """All (i < j) whose closed boxes overlap, minus excluded pairs, sorted.

    Brute force up to ``BRUTE_FORCE_UP_TO`` boxes; above, the same set through a
    k-d tree (``_candidates_kdtree``), so that the checker scales to a million.
    """
    n = len(lo)
    if n > BRUTE_FORCE_UP_TO:
        pairs = _candidates_kdtree(lo, hi, chunk)
    else:
        pairs = _overlapping_rows(lo, hi, np.arange(n), chunk)
    pairs = pairs.astype(np.int64)
    keys = pairs[:, 0] * n + pairs[:, 1]
    pairs = pairs[~np.isin(keys, excluded_keys(exclude, n))]
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


BRUTE_FORCE_UP_TO = 6000


def _overlapping_rows(lo, hi, rows, chunk):
    """Overlapping pairs (i < j) with at least one end in ``rows``, each once."""
    n = len(lo)
    in_rows = np.zeros(n, bool)
    in_rows[rows] = True
    found = []
    for start in range(0, len(rows), chunk):
        r_idx = rows[start:start + chunk]
        ok = np.all((lo[r_idx, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[r_idx, None, :]), axis=2)
        # a pair inside rows is taken by its smaller index; a pair leaving rows by its row end
        ok &= (np.arange(n)[None, :] > r_idx[:, None]) | ~in_rows[None, :]
        r, c = np.nonzero(ok)
        found.append(np.stack([r_idx[r], c], axis=1))
    pairs = np.concatenate(found) if found else np.zeros((0, 2), np.int64)
    return np.sort(pairs, axis=1) if len(pairs) else pairs.reshape(0, 2)


def _candidates_kdtree(lo, hi, chunk):
    """Exact overlap pairs in float64: boxes overlap iff their centres are within the sum of their
    half-sides on every axis (a Chebyshev-metric ball query of radius 2 * the largest half-side
    finds them all).  Boxes much larger than typical are tested by brute force, so that one fast
    particle cannot make the query radius huge."""
    from scipy.spatial import cKDTree

    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    big = half.max(axis=1) > 4.0 * np.median(half.max(axis=1))
    small = np.flatnonzero(~big)
    found = []
    if len(small) > 1:
        tree = cKDTree(centre[small])
        reach = 2.0 * half[small].max()
        cand = tree.query_pairs(reach * (1 + 1e-12), p=np.inf, output_type="ndarray")
        i, j = small[cand[:, 0]], small[cand[:, 1]]
        ok = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
        found.append(np.sort(np.stack([i[ok], j[ok]], axis=1), axis=1))
    if big.any():
        found.append(_overlapping_rows(lo, hi, np.flatnonzero(big), chunk))
    return np.concatenate(found) if found else np.zeros((0, 2), np.int64)


def counts(lo, hi, balanced: bool, exclude=None) -> np.ndarray:
    """Per-thread hit counts under the unbalanced or the balanced split."""
    n = len(lo)
    pairs = candidate_pairs(lo, hi, exclude)
    i, j = pairs[:, 0], pairs[:, 1]
    if balanced:
        # pair (i, j) with i < j is owned by i if j - i <= (n-1)/2, by j otherwise;
        # for even n the distance n/2 goes to the lower index.
        owner = np.where((j - i) <= (n - 1) // 2, i, j)
        if n % 2 == 0:
            owner = np.where(j - i == n // 2, i, owner)
    else:
        owner = i
    return np.bincount(owner, minlength=n).astype(np.int64)


def exclusive_scan(values) -> np.ndarray:
    """n + 1 offsets; the last is the total."""
    return np.concatenate([[0], np.cumsum(np.asarray(values, np.int64))])


# Whether float64 is sure of a contact decision: the closest approach (or the start distance) is farther from
# the contact distance than this many units of the pair's scale.  float64's own error in either is a few 2^-52 of
# it; rows within the band are decided in exact rational arithmetic on the float64 inputs.
UNSURE_BAND = 2.0 ** -40
_NEXT, _AFTER = [1, 2, 0], [2, 0, 1]  # the cross product's index pattern


def swept_sphere_toi(x0i, x1i, x0j, x1j, radius) -> np.ndarray:
    """First t in [0, 1] with |d(t)| = 2R (0 if touching at t=0); inf if none. Vectorised.

    ``radius`` may be one value per row (then 2 * radius is that row's contact distance).

    The quadratic |d0 + t dv|^2 = r^2 is ``a t^2 + 2 b t + c = 0`` (a = dv.dv, b = d0.dv, c = d0.d0 - r^2), solved
    in forms that do not cancel when the spheres start far apart compared with r (the textbook b^2 - a c subtracts
    two numbers near (|d0| |dv|)^2 and kept nothing of a pair 1e6 r away that touches by 1e-4 r):
    ``c = (|d0| - r)(|d0| + r)``; the discriminant by Lagrange's identity, ``b^2 - a c = r^2 a - |d0 x dv|^2 =
    (r|dv| - |d0 x dv|)(r|dv| + |d0 x dv|)``; the first root as ``c / (-b + sqrt(b^2 - a c))`` (b < 0 for an
    approaching pair: a sum of two positive numbers).  Whether the spheres touch at the start, and within the
    step, is decided by the closest approach; where float64 is within ``UNSURE_BAND`` of the answer, in exact
    rational arithmetic on the float64 inputs (``_exact_contact``).
    """
    x0i, x1i, x0j, x1j = np.broadcast_arrays(*(np.asarray(v, np.float64) for v in (x0i, x1i, x0j, x1j)))
    shape = x0i.shape[:-1]
    x0i, x1i, x0j, x1j = (v.reshape(-1, 3) for v in (x0i, x1i, x0j, x1j))
    r = np.broadcast_to(2.0 * np.asarray(radius, np.float64), shape).reshape(-1)
    d0 = x0i - x0j
    move_i, move_j = x1i - x0i, x1j - x0j
    dv = move_i - move_j
    dot = lambda u, v: np.einsum("ij,ij->i", u, v)  # noqa: E731  (row-wise, faster than sum or norm here)
    a, b = dot(dv, dv), dot(d0, dv)
    dist0 = np.sqrt(dot(d0, d0))
    c = (dist0 - r) * (dist0 + r)
    cross = d0[:, _NEXT] * dv[:, _AFTER] - d0[:, _AFTER] * dv[:, _NEXT]  # d0 x dv
    speed_r = np.sqrt(a) * r
    cross = np.sqrt(dot(cross, cross))
    disc = (speed_r - cross) * (speed_r + cross)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = c / (-b + np.sqrt(np.maximum(disc, 0.0)))
        closest_t = np.clip(np.where(a > 0, -b / a, 0.0), 0.0, 1.0)
    nearest = d0 + closest_t[:, None] * dv
    closest = np.sqrt(dot(nearest, nearest))
    start, touch = dist0 <= r, closest <= r
    band = UNSURE_BAND * (dist0 + np.sqrt(dot(move_i, move_i)) + np.sqrt(dot(move_j, move_j)) + r)
    unsure = (np.abs(dist0 - r) <= band) | (np.abs(closest - r) <= band)
    for k in np.flatnonzero(unsure):
        start[k], touch[k], root[k] = _exact_contact(x0i[k], x1i[k], x0j[k], x1j[k], r[k])
    # a touching pair's root is in [0, 1] up to rounding; a grazing one whose float64 discriminant rounded below 0
    # touches at its closest approach
    t = np.where(np.isfinite(root), np.clip(root, 0.0, 1.0), closest_t)
    t = np.where(start, 0.0, np.where(touch, t, np.inf))
    return t.reshape(shape)


def _exact_contact(x0i, x1i, x0j, x1j, r) -> tuple[bool, bool, float]:
    """(touching at the start, touching within the step, the first root) of one pair, the decisions exact on the
    float64 inputs (rational arithmetic), the root from the exact a, b, c rounded once to float64."""
    from fractions import Fraction

    q = lambda v: [Fraction(float(x)) for x in v]  # noqa: E731
    p0i, p1i, p0j, p1j = q(x0i), q(x1i), q(x0j), q(x1j)
    d0 = [u - w for u, w in zip(p0i, p0j)]
    dv = [(u1 - u0) - (w1 - w0) for u0, u1, w0, w1 in zip(p0i, p1i, p0j, p1j)]
    rr = Fraction(float(r)) ** 2
    a = sum(v * v for v in dv)
    b = sum(u * v for u, v in zip(d0, dv))
    c = sum(u * u for u in d0) - rr
    t_star = Fraction(0) if a == 0 else min(max(-b / a, Fraction(0)), Fraction(1))
    touch = sum((u + t_star * v) ** 2 for u, v in zip(d0, dv)) <= rr
    disc = b * b - a * c
    if c <= 0 or not touch:
        return c <= 0, touch, (0.0 if c <= 0 else np.inf)
    return False, True, float(c) / (-float(b) + float(np.sqrt(float(disc))))


def min_distance(x0i, x1i, x0j, x1j) -> np.ndarray:
    """Closest approach of the two centres over t in [0, 1] (for ambiguity bands)."""
    d0 = np.asarray(x0i, np.float64) - x0j
    dv = (np.asarray(x1i, np.float64) - x0i) - (np.asarray(x1j, np.float64) - x0j)
    a = np.sum(dv * dv, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(np.where(a > 0, -np.sum(d0 * dv, axis=-1) / a, 0.0), 0.0, 1.0)
    return np.linalg.norm(d0 + t[..., None] * dv, axis=-1)


def detect(x0, x1, radius, exclude=None):
    """(candidates, pairs, toi) exactly as ``kernels.detect`` defines them, in float64."""
    x0 = np.asarray(x0, np.float64)
    x1 = np.asarray(x1, np.float64)
    if len(x0) < 2:
        z = np.zeros((0, 2), np.int64)
        return z, z.copy(), np.zeros(0)
    lo, hi = swept_sphere_bounds(x0, x1, radius)
    cand = candidate_pairs(lo, hi, exclude)
    i, j = cand[:, 0], cand[:, 1]
    toi = swept_sphere_toi(x0[i], x1[i], x0[j], x1[j], contact_distance(radius, i, j) / 2)
    hit = toi <= 1.0
    return cand, cand[hit], toi[hit]


def triangle_candidates(x0, x1, faces, thickness: float = 0.0) -> np.ndarray:
    """Face pairs f < g whose swept triangle boxes overlap and that share no vertex (brute force)."""
    faces = np.asarray(faces, np.int64)
    pts = np.concatenate([np.asarray(x0, np.float64)[faces], np.asarray(x1, np.float64)[faces]], axis=1)
    lo = pts.min(axis=1) - thickness
    hi = pts.max(axis=1) + thickness
    pairs = candidate_pairs(lo, hi)
    shared = (faces[pairs[:, 0]][:, :, None] == faces[pairs[:, 1]][:, None, :]).any(axis=(1, 2))
    return pairs[~shared]
