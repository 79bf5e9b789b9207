"""The one checker every test, lesson and GPU run uses to compare ``detect`` with the float64 reference.

The device computes in float32, the reference in float64, so a pair whose boxes
(or spheres) miss or touch by less than a rounding error may legitimately land
on either side.  Such pairs are *ambiguous* and allowed to differ; any other
difference is a bug.  The band is a few float32 ulps of the scene's size, far
below any physically meaningful distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernels import reference as ref


@dataclass
class Comparison:
    n_candidates: int
    n_pairs: int
    candidate_diffs: int  # all differences, ambiguous or not
    pair_diffs: int
    bad_candidates: np.ndarray  # differences outside the ambiguity band: must be empty
    bad_pairs: np.ndarray
    max_toi_error: float
    bad_toi: np.ndarray

    @property
    def ok(self) -> bool:
        return len(self.bad_candidates) == 0 and len(self.bad_pairs) == 0 and len(self.bad_toi) == 0

    def summary(self) -> str:
        return (f"{self.n_candidates} candidates, {self.n_pairs} pairs; differences: {self.candidate_diffs} "
                f"candidates, {self.pair_diffs} pairs (all within the float32 band: {self.ok}); "
                f"max |toi - toi_ref| = {self.max_toi_error:.2e}")


def _keys(pairs, n):
    return pairs[:, 0].astype(np.int64) * n + pairs[:, 1]


def _sym_diff(a, b, n):
    ka, kb = _keys(a, n), _keys(b, n)
    d = np.setxor1d(ka, kb)
    return np.stack([d // n, d % n], axis=1) if len(d) else np.zeros((0, 2), np.int64)


def scene_scale(x0, x1) -> float:
    pts = np.concatenate([x0, x1])
    return float(max(1.0, np.abs(pts - pts.mean(0)).max()))


def compare_with_reference(result, x0, x1, radius, exclude=None, rel_band: float = 1e-5,
                           toi_tol: float = 1e-4) -> Comparison:
    x0 = np.asarray(x0, np.float64)
    x1 = np.asarray(x1, np.float64)
    n = len(x0)
    cand, pairs, toi = ref.detect(x0, x1, radius, exclude)
    band = rel_band * scene_scale(x0, x1) if n else 0.0

    for name, arr in (("candidates", result.candidates), ("pairs", result.pairs)):
        if len(arr) and (np.any(arr[:, 0] >= arr[:, 1]) or len(np.unique(_keys(arr, n))) != len(arr)):
            raise AssertionError(f"{name} must be unique pairs with i < j")
        if len(arr) > 1 and np.any(np.diff(_keys(arr, n)) <= 0):
            raise AssertionError(f"{name} must be sorted lexicographically")

    lo, hi = ref.swept_sphere_bounds(x0, x1, radius)
    dc = _sym_diff(result.candidates, cand, n)
    bad_c = dc[np.abs(ref.aabb_gap(lo, hi, dc[:, 0], dc[:, 1])) > band] if len(dc) else dc
    dp = _sym_diff(result.pairs, pairs, n)
    if len(dp):
        i, j = dp[:, 0], dp[:, 1]
        near_box = np.abs(ref.aabb_gap(lo, hi, i, j)) <= band
        contact = ref.contact_distance(radius, i, j)
        near_sphere = np.abs(ref.min_distance(x0[i], x1[i], x0[j], x1[j]) - contact) <= band
        bad_p = dp[~(near_box | near_sphere)]
    else:
        bad_p = dp

    # times of impact on the pairs both found
    kr, kp = _keys(result.pairs, n), _keys(pairs, n)
    common, ir, ip = np.intersect1d(kr, kp, return_indices=True)
    max_err, bad_t = 0.0, np.zeros((0, 2), np.int64)
    if len(common):
        err = np.abs(result.toi[ir] - toi[ip])
        max_err = float(err.max())
        i, j = common // n, common % n
        t = result.toi[ir][:, None]
        d = (x0[i] - x0[j]) + t * ((x1[i] - x0[i]) - (x1[j] - x0[j]))
        # a grazing contact's root is ill-conditioned: accept any time at which the
        # spheres are within the band of touching
        touching = np.abs(np.linalg.norm(d, axis=1) - ref.contact_distance(radius, i, j)) <= band
        started_overlapping = (toi[ip] == 0) & (result.toi[ir] == 0)
        bad = (err > toi_tol) & ~touching & ~started_overlapping
        bad_t = np.stack([i[bad], j[bad]], axis=1)
    if len(result.toi) and (np.any(result.toi < 0) or np.any(result.toi > 1)):
        raise AssertionError("toi must lie in [0, 1]")
    return Comparison(len(cand), len(pairs), len(dc), len(dp), bad_c, bad_p, max_err, bad_t)


def assert_matches_reference(result, x0, x1, radius, exclude=None, **kw) -> Comparison:
    cmp = compare_with_reference(result, x0, x1, radius, exclude, **kw)
    if not cmp.ok:
        raise AssertionError(
            f"detect({result.method}) disagrees with the float64 reference: {cmp.summary()}\n"
            f"  candidates outside the band: {cmp.bad_candidates[:10].tolist()}\n"
            f"  pairs outside the band: {cmp.bad_pairs[:10].tolist()}\n"
            f"  toi outside tolerance: {cmp.bad_toi[:10].tolist()}")
    return cmp
