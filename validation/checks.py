"""The one checker every test, lesson and GPU run uses to compare ``detect`` with the float64 reference.

The device computes in float32 and rounds every comparison outward by its own error bound
(``kernels.precision``), so it promises, pair by pair:

* **no miss**: every candidate and every colliding pair float64 finds is reported;
* **extras only within their bound**: an extra candidate's float64 boxes are at most
  ``box_bound(M_i, M_j)`` apart; an extra colliding pair comes within ``contact_bound(M_i, M_j)``
  of touching; excluded pairs never appear;
* **the first time of impact, never late**: ``t_dev <= t_ref + TOI_SLACK`` and
  ``t_dev >= t_ref' - TOI_SLACK``, where ``t_ref'`` is the first contact of the same spheres
  inflated by the pair's contact bound (a later root, such as the exit time, is rejected);
* with ``keep_buffers`` results, **boxes that contain the exact box** and exceed it by at most
  the per-particle bound.

``M_i`` is the particle's magnitude measured from the origin the *caller* centred the frame on
(``origin=``: by default the one ``detect`` chooses for host inputs, this frame's robust centre;
device inputs are taken as given, so their callers pass zeros or their own point), never from
the result's own word: a result must report that same origin (``result.origin``), or it is
rejected.  So a result cannot widen its bounds by claiming a far origin, and a result computed
on uncentred coordinates but labelled as centred breaks the tighter bounds of the centred frame.
Every bound depends on the pair's own particles only: a far outlier widens its own pairs' bounds
and nobody else's.  Any difference outside these bounds is reported as bad and
``assert_matches_reference`` raises.

The expected pairs are ``kernels.reference.detect``'s, whose time of impact does not cancel when a pair
starts far apart and whose contact decisions are exact (rational arithmetic on the float64 inputs) where
float64 is within its rounding of touching: a pair the device drops is a miss at every distance and scale
(``tests/test_scale.py`` plants such errors on pairs 1e4 to 1e6 r apart).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from kernels import precision
from kernels import reference as ref
from kernels.frame import choose_origin


@dataclass
class Comparison:
    n_candidates: int  # the float64 reference's
    n_pairs: int
    extra_candidates: int  # reported beyond the reference, each within its pair's bound
    extra_pairs: int
    missed_candidates: np.ndarray  # reference candidates the result lacks: must be empty
    missed_pairs: np.ndarray
    bad_candidates: np.ndarray  # extras beyond their bound (or excluded pairs): must be empty
    bad_pairs: np.ndarray
    late_toi: np.ndarray  # pairs whose time of impact comes after the first root: must be empty
    early_toi: np.ndarray  # pairs whose time comes before the inflated spheres' first contact: must be empty
    max_toi_error: float  # max |toi - toi_ref| over the pairs both found (earliness is allowed within bounds)
    bad_boxes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # particles whose box breaks its bound
    reference_candidates: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))  # float64's own set

    @property
    def ok(self) -> bool:
        return not any(len(a) for a in (self.missed_candidates, self.missed_pairs, self.bad_candidates,
                                        self.bad_pairs, self.late_toi, self.early_toi, self.bad_boxes))

    def summary(self) -> str:
        return (f"{self.n_candidates} candidates, {self.n_pairs} pairs (float64); extras within their float32 "
                f"bounds: {self.extra_candidates} candidates, {self.extra_pairs} pairs; missed "
                f"{len(self.missed_candidates)} candidates, {len(self.missed_pairs)} pairs; outside the bounds: "
                f"{len(self.bad_candidates)} candidates, {len(self.bad_pairs)} pairs, {len(self.late_toi)} late and "
                f"{len(self.early_toi)} early times, "
                f"{len(self.bad_boxes)} boxes (all within the certified bounds: {self.ok}); "
                f"max |toi - toi_ref| = {self.max_toi_error:.2e}")


def _keys(pairs, n):
    return pairs[:, 0].astype(np.int64) * n + pairs[:, 1]


def _pairs_of(keys, n):
    return np.stack([keys // n, keys % n], axis=1) if len(keys) else np.zeros((0, 2), np.int64)


def _check_contract(name, arr, n):
    if len(arr) and (np.any(arr[:, 0] >= arr[:, 1]) or np.any(arr < 0) or np.any(arr >= n)
                     or len(np.unique(_keys(arr, n))) != len(arr)):
        raise AssertionError(f"{name} must be unique pairs (i, j) with 0 <= i < j < n")
    if len(arr) > 1 and np.any(np.diff(_keys(arr, n)) <= 0):
        raise AssertionError(f"{name} must be sorted lexicographically")


# --- the time of impact against the first root, decided without solving the quadratic -------------
# f(t) = |d0 + t dv|^2 - r^2 is convex, so "the spheres touch at some t in [0, tau]" holds exactly when
# f is <= 0 at the minimiser of f over [0, tau].  Evaluated in float64, confirmed in exact rational
# arithmetic where float64 cannot tell the sign.

def _touch_by_float(d0, dv, r, tau):
    a = np.sum(dv * dv, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(a > 0, -np.sum(d0 * dv, axis=1) / a, 0.0)
    t = np.clip(t_star, 0.0, np.maximum(tau, 0.0))
    d = d0 + t[:, None] * dv
    f = np.sum(d * d, axis=1) - r * r
    scale = np.sum(d0 * d0, axis=1) + a + r * r
    return f <= 0, np.abs(f) <= 1e-9 * scale  # (answer, whether float64 is unsure)


def _touch_exactly(d0, dv, r, tau) -> bool:
    d0 = [Fraction(float(v)) for v in d0]
    dv = [Fraction(float(v)) for v in dv]
    tau = max(Fraction(float(tau)), Fraction(0))
    a = sum(v * v for v in dv)
    t = Fraction(0) if a == 0 else min(max(-sum(p * v for p, v in zip(d0, dv)) / a, Fraction(0)), tau)
    return sum((p + t * v) ** 2 for p, v in zip(d0, dv)) <= Fraction(float(r)) ** 2


def spheres_touch_by(d0, dv, r, tau) -> np.ndarray:
    """Per row: do spheres at relative position d0 + t dv with contact distance r touch for some t in [0, tau]?"""
    answer, unsure = _touch_by_float(d0, dv, r, tau)
    for k in np.flatnonzero(unsure):
        answer[k] = _touch_exactly(d0[k], dv[k], r[k], tau[k])
    return answer


def _late_and_early(t, d0, dv, inner, outer):
    """Masks (late, early) of times of impact t in [0, 1]: late where spheres of contact distance ``inner`` had
    already touched before t - TOI_SLACK, early where even spheres of ``outer`` have not touched by t + TOI_SLACK.
    A later root, such as the exit time, is late."""
    slack = precision.TOI_SLACK
    late = (t - slack > 0) & spheres_touch_by(d0, dv, inner, t - slack)
    early = ~spheres_touch_by(d0, dv, outer, np.minimum(t + slack, 1.0))
    return late, early


def toi_outside_window(toi, d0, dv, r, dr) -> np.ndarray:
    """Rows whose time of impact ``toi`` (inf for a miss) is not a first contact within rounding of contact
    distance r: late or early against contact distances r - dr and r + dr (``_late_and_early``), or a miss
    where the r - dr spheres touch in the step, or not a time in [0, 1] at all.  ``dr`` is each row's own
    rounding (``kernels.precision.relative_toi_rounding``)."""
    toi, dr = np.asarray(toi, np.float64), np.asarray(dr, np.float64)
    r = np.broadcast_to(np.asarray(r, np.float64), toi.shape)
    hit = np.isfinite(toi)
    inner = np.maximum(r - dr, 0.0)
    late, early = _late_and_early(np.where(hit, toi, 1.0), d0, dv, inner, r + dr)
    missed = ~hit & spheres_touch_by(d0, dv, inner, np.ones(len(toi)))
    return np.flatnonzero((hit & (late | early)) | missed | ~((toi >= 0) & ((toi <= 1) | ~hit)))


def _relative(x0, x1, i, j):
    d0 = x0[i] - x0[j]
    return d0, (x1[i] - x0[i]) - (x1[j] - x0[j])


def expected_origin(x0, x1, origin=None) -> np.ndarray:
    """The point the caller centred the frame on: ``origin`` if given (a (3,) point), else the one ``detect``
    chooses for host inputs (``kernels.frame.choose_origin``, the rule itself; zeros for an empty frame)."""
    if origin is None and not len(x0):
        return np.zeros(3)
    return choose_origin(origin, x0, x1)


def compare_with_reference(result, x0, x1, radius, exclude=None, origin=None) -> Comparison:
    """Result of ``detect`` (host contract) against the float64 reference, pair by pair (see the module docstring).
    ``origin``: the point the caller had ``detect`` centre on (``expected_origin``); the result must report it."""
    x0 = np.asarray(x0, np.float64)
    x1 = np.asarray(x1, np.float64)
    n = len(x0)
    origin = expected_origin(x0, x1, origin)
    claimed = np.asarray(getattr(result, "origin", origin), np.float64)
    if claimed.shape != (3,) or not np.array_equal(claimed, origin):
        raise AssertionError(f"the result says it was centred on {claimed.tolist()}, but the caller centred the "
                             f"frame on {origin.tolist()}: bounds are taken from the caller's origin (pass origin= "
                             "for device inputs or a fixed or tracked origin)")
    cand, pairs, toi = ref.detect(x0, x1, radius, exclude)
    _check_contract("candidates", result.candidates, max(n, 1))
    _check_contract("pairs", result.pairs, max(n, 1))
    if len(result.toi) != len(result.pairs):
        raise AssertionError("toi must hold one time per pair")
    if len(result.toi) and (np.any(~(result.toi >= 0)) or np.any(~(result.toi <= 1))):
        raise AssertionError("toi must lie in [0, 1]")
    if len(result.pairs) and not np.all(np.isin(_keys(result.pairs, n), _keys(result.candidates, n))):
        raise AssertionError("every colliding pair must also be a candidate")
    mag = precision.magnitudes(x0 - origin, x1 - origin, radius)
    lo, hi = ref.swept_sphere_bounds(x0, x1, radius)

    # candidates: none missed; extras within the box bound; nothing excluded
    kr, kc = _keys(result.candidates, n), _keys(cand, n)
    missed_c = _pairs_of(np.setdiff1d(kc, kr), n)
    extra_c = _pairs_of(np.setdiff1d(kr, kc), n)
    i, j = extra_c[:, 0], extra_c[:, 1]
    excluded = np.isin(_keys(extra_c, n), ref.excluded_keys(exclude, n)) if len(extra_c) else np.zeros(0, bool)
    beyond = ref.aabb_gap(lo, hi, i, j) > precision.box_bound(mag[i], mag[j]) if len(extra_c) else excluded
    bad_c = extra_c[excluded | beyond]

    # colliding pairs: none missed; an extra comes within its contact bound of touching
    kp, kpr = _keys(result.pairs, n), _keys(pairs, n)
    missed_p = _pairs_of(np.setdiff1d(kpr, kp), n)
    extra_p = _pairs_of(np.setdiff1d(kp, kpr), n)
    bad_p = extra_p
    if len(extra_p):
        i, j = extra_p[:, 0], extra_p[:, 1]
        d0, dv = _relative(x0, x1, i, j)
        reach = ref.contact_distance(radius, i, j) + precision.contact_bound(mag[i], mag[j])
        bad_p = extra_p[~spheres_touch_by(d0, dv, reach, np.ones(len(i)))]

    # times of impact, on every reported pair: not after the first root, not before the inflated spheres touch
    late = early = np.zeros((0, 2), np.int64)
    max_err = 0.0
    if len(result.pairs):
        i, j = result.pairs[:, 0], result.pairs[:, 1]
        d0, dv = _relative(x0, x1, i, j)
        t = np.asarray(result.toi, np.float64)
        contact = ref.contact_distance(radius, i, j)
        # late against float64's spheres, early against the spheres inflated by the pair's contact bound
        is_late, is_early = _late_and_early(t, d0, dv, contact, contact + precision.contact_bound(mag[i], mag[j]))
        late, early = result.pairs[is_late], result.pairs[is_early]
        common, ir, ip = np.intersect1d(kp, kpr, return_indices=True)
        if len(common):
            max_err = float(np.max(np.abs(t[ir] - toi[ip])))
    bad_boxes = np.zeros(0, np.int64)
    buffers = getattr(result, "buffers", None) or {}
    if "lo_f32" in buffers and buffers.get("subset") is None:
        bad_boxes = check_boxes(buffers["lo_f32"], buffers["hi_f32"], x0, x1, radius, origin)
    return Comparison(len(cand), len(pairs), len(extra_c) - len(bad_c), len(extra_p) - len(bad_p), missed_c,
                      missed_p, bad_c, bad_p, late, early, max_err, bad_boxes, np.asarray(cand, np.int64))


def check_boxes(lo_dev, hi_dev, x0, x1, radius, origin) -> np.ndarray:
    """Particles whose device box (float32, centred on ``origin``) fails to contain the exact box, or exceeds it
    by more than half the pair bound of ``kernels.precision`` (the derived 12u M, plus slack)."""
    y0, y1 = np.asarray(x0, np.float64) - origin, np.asarray(x1, np.float64) - origin
    lo, hi = ref.swept_sphere_bounds(y0, y1, radius)
    allowed = (precision.box_bound(precision.magnitudes(y0, y1, radius), 0.0))[:, None]
    lo_dev, hi_dev = np.asarray(lo_dev, np.float64), np.asarray(hi_dev, np.float64)
    bad = (lo_dev > lo) | (hi_dev < hi) | (lo - lo_dev > allowed) | (hi_dev - hi > allowed)
    return np.flatnonzero(bad.any(axis=1))


def assert_matches_reference(result, x0, x1, radius, exclude=None, origin=None) -> Comparison:
    cmp = compare_with_reference(result, x0, x1, radius, exclude, origin)
    if not cmp.ok:
        raise AssertionError(
            f"detect({result.method}) disagrees with the float64 reference: {cmp.summary()}\n"
            f"  missed candidates: {cmp.missed_candidates[:10].tolist()}\n"
            f"  missed pairs: {cmp.missed_pairs[:10].tolist()}\n"
            f"  candidates beyond their bound: {cmp.bad_candidates[:10].tolist()}\n"
            f"  pairs beyond their bound: {cmp.bad_pairs[:10].tolist()}\n"
            f"  late times of impact: {cmp.late_toi[:10].tolist()}\n"
            f"  early times of impact: {cmp.early_toi[:10].tolist()}\n"
            f"  boxes beyond their bound: {cmp.bad_boxes[:10].tolist()}")
    return cmp
