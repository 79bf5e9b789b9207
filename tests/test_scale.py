"""Certified at every scale (issue 32): the promise of ``kernels.precision`` from lengths of 1e-12 to 1e12 and beyond.

* a float64 reference that does not cancel when pairs start far apart, exact near its thresholds, and the
  checkers that read it, each shown to reject a planted error on far-apart pairs;
* the domain (``kernels.precision``, "The domain") refused outside, with a ValueError naming the value;
* property tests over scale: the same scene scaled by 2^k gives the same bits at every k across the domain (one
  method and ``DetectGraph``); scaled by powers of ten and translated, every method agrees with float64 on the
  same float64 inputs, within the certified bounds; the issue's own examples.

Sizes stay small for the simulator (tens to a few hundred particles); nothing here assumes it, so on a GPU
(``NUMBA_ENABLE_CUDASIM=0``) the same tests run there, except the puzzles' checker (simulator only, as the
puzzles are).
"""

import copy
from fractions import Fraction

import numpy as np
import pytest
from numba import cuda

import kernels
from kernels import precision
from kernels import reference as ref
from kernels.frame_graph import DetectGraph
from validation.checks import assert_matches_reference, compare_with_reference, spheres_touch_by

# --- scenes --------------------------------------------------------------------------------------------------

L = 0.01  # cloth spacing of the issue's geometry: R = 0.4 L, motion 1e-4 to 1e-2 a step


def contact_pairs(seed, pairs, ratio=0.4):
    """(x0, x1, R): ``pairs`` pairs (2k, 2k + 1) on a lattice 6 L apart (no pair meets another), each at contact
    distance 2R exactly, up to float64's rounding: head on (contact at a time in (0, 1]), grazing (closest
    approach 2R at a time in [0, 1]), touching at the start (sliding or parting), and, every fourth, a near miss
    (closest approach 2R (1 + 1e-3)), whose boxes still overlap.  Both particles move, by 1e-4 to 1e-2 a step."""
    rng = np.random.default_rng(seed)
    radius = ratio * L
    r = 2 * radius
    side = int(np.ceil(pairs ** (1 / 3)))
    lattice = np.stack(np.meshgrid(*(np.arange(side),) * 3, indexing="ij"), -1).reshape(-1, 3)[:pairs] * 6 * L
    x0, x1 = np.empty((2 * pairs, 3)), np.empty((2 * pairs, 3))
    for k in range(pairs):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        w = np.cross(u, rng.normal(size=3))
        w /= np.linalg.norm(w)
        speed = 10.0 ** rng.uniform(-4, -2)
        kind = k % 4
        if kind == 0:
            t_contact = rng.uniform(0.02, 1.0)
            d0, dv = (r + speed * t_contact) * u, -speed * u
        elif kind == 1:
            t_closest = rng.uniform(0.0, 1.0)
            d0, dv = r * u - t_closest * speed * w, speed * w
        elif kind == 2:
            d0, dv = r * u, speed * (w if rng.uniform() < 0.5 else u)
        else:
            d0, dv = r * (1 + 1e-3) * u - 0.5 * speed * w, speed * w
        base = lattice[k] + rng.uniform(-L, L, 3)
        common = rng.normal(0, speed, 3)
        x0[2 * k], x0[2 * k + 1] = base + d0, base
        x1[2 * k], x1[2 * k + 1] = base + d0 + common + dv, base + common
    return x0, x1, radius


def far_closing_pairs(seed, n, distance=1e6, miss=-1e-4, r=1.0):
    """(x0i, x1i, x0j, x1j, closest): n pairs that start ``distance`` r apart, close head on past each other and
    come within r (1 + miss) at t = 0.5, at coordinates up to 1e6 r: the case the textbook b^2 - a c loses."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    w = np.cross(u, rng.normal(size=(n, 3)))
    w /= np.linalg.norm(w, axis=1)[:, None]
    d0 = r * (1 + miss) * u - distance * r * w
    dv = 2 * distance * r * w
    base = rng.uniform(-1e6, 1e6, (n, 3)) * r
    return base + d0, base + d0 + dv, base, base.copy()


def textbook_toi(x0i, x1i, x0j, x1j, r):
    """The reference as it was: (-b - sqrt(b^2 - a c)) / a, which cancels when |d0| >> r."""
    d0, dv = x0i - x0j, (x1i - x0i) - (x1j - x0j)
    a, b, c = (dv * dv).sum(1), (d0 * dv).sum(1), (d0 * d0).sum(1) - r * r
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(b * b - a * c)) / a
    return np.where(c <= 0, 0.0, np.where((b < 0) & (b * b - a * c >= 0) & (t <= 1), t, np.inf))


def exact_touch(x0i, x1i, x0j, x1j, r):
    """Per row: do the spheres touch within [0, 1], in rational arithmetic on the float64 inputs themselves."""
    out = []
    for p0i, p1i, p0j, p1j, rr in zip(x0i, x1i, x0j, x1j, r):
        q = lambda v: [Fraction(float(x)) for x in v]  # noqa: E731
        p0i, p1i, p0j, p1j = q(p0i), q(p1i), q(p0j), q(p1j)
        d0 = [a - b for a, b in zip(p0i, p0j)]
        dv = [(a1 - a0) - (b1 - b0) for a0, a1, b0, b1 in zip(p0i, p1i, p0j, p1j)]
        a = sum(v * v for v in dv)
        t = Fraction(0) if a == 0 else min(max(-sum(x * v for x, v in zip(d0, dv)) / a, Fraction(0)), Fraction(1))
        out.append(sum((x + t * v) ** 2 for x, v in zip(d0, dv)) <= Fraction(float(rr)) ** 2)
    return np.array(out)


# --- the reference does not cancel, and decides its thresholds exactly ---------------------------------------

def test_the_reference_finds_far_apart_pairs_that_touch():
    """Pairs 1e6 r apart that touch by 1e-4 r: the textbook quadratic drops some of these 300, the reference none
    (and times them at t = 0.5 - sqrt(1 - (1 - 1e-4)^2) / 2e6); the same pairs missing by 1e-4 r are no contact."""
    r = 1.0
    hit = far_closing_pairs(32, 300)
    assert np.sum(~np.isfinite(textbook_toi(*hit, r))) > 0  # the scene is one where cancellation bites
    t = ref.swept_sphere_toi(*hit, r / 2)
    np.testing.assert_allclose(t, 0.5 - np.sqrt(1 - (1 - 1e-4) ** 2) / 2e6, atol=1e-9)
    near_miss = far_closing_pairs(32, 300, miss=1e-4)
    assert np.all(np.isinf(ref.swept_sphere_toi(*near_miss, r / 2)))
    cand, pairs, toi = ref.detect(np.vstack(hit[0::2]), np.vstack(hit[1::2]), r / 2)  # rows k and 300 + k
    assert {(k, 300 + k) for k in range(300)} <= set(map(tuple, pairs.tolist()))


# integer vectors (x, y, z) of integer length w: directions whose exact length float64 can only round
PYTHAGOREAN_QUADRUPLES = np.array([(1, 2, 2, 3), (2, 3, 6, 7), (1, 4, 8, 9), (4, 4, 7, 9), (2, 6, 9, 11), (6, 6, 7, 11),
                                   (3, 4, 12, 13), (2, 10, 11, 15), (1, 12, 12, 17), (8, 9, 12, 17)], np.float64)


def test_the_references_contact_decisions_are_exact_near_the_threshold():
    """Pairs at contact distance exactly, but for float64's rounding of their inputs: d0 = s q - t v p, dv = v p,
    with q a Pythagorean quadruple, p an integer vector at right angles to it and r = s |q| (so the closest approach,
    at time t, or at the start for a third of them, is r in exact arithmetic), at coordinates near 1.  Whether
    each touches is decided as rational arithmetic on the float64 inputs decides: the stable float64 formulas alone
    get about a tenth of them wrong, the textbook ones about a third."""
    rng = np.random.default_rng(7)
    n = 240
    pick = PYTHAGOREAN_QUADRUPLES[rng.integers(0, len(PYTHAGOREAN_QUADRUPLES), n)]
    q = pick[:, :3] * rng.choice([-1.0, 1.0], (n, 3))
    p = np.cross(q, rng.integers(-3, 4, (n, 3)).astype(np.float64))
    p[np.all(p == 0, axis=1)] = np.cross(q[np.all(p == 0, axis=1)], [1.0, 0, 0])
    s = rng.uniform(0.05, 0.2, n)
    speed = rng.uniform(0.5, 2.0, n)
    t = np.where(np.arange(n) % 3 == 0, 0.0, rng.uniform(0, 1, n))
    d0, dv = s[:, None] * q - (t * speed)[:, None] * p, speed[:, None] * p
    base = rng.uniform(-1, 1, (n, 3))
    x0i, x1i, x0j, x1j = base + d0, base + d0 + dv, base, base.copy()
    r = s * pick[:, 3]
    want = exact_touch(x0i, x1i, x0j, x1j, r)
    assert 0.2 * n < want.sum() < 0.8 * n
    assert np.sum(np.isfinite(textbook_toi(x0i, x1i, x0j, x1j, r)) != want) > n // 5  # a hard set
    np.testing.assert_array_equal(np.isfinite(ref.swept_sphere_toi(x0i, x1i, x0j, x1j, r / 2)), want)


def test_the_reference_keeps_its_shapes_and_edge_cases():
    """One pair (no row axis), rows against one broadcast point, rows with their own radii; closed forms."""
    assert ref.swept_sphere_toi([3.0, 0, 0], [-1.0, 0, 0], [0, 0, 0], [0, 0, 0], 0.5) == pytest.approx(0.5)
    assert np.shape(ref.swept_sphere_toi([3.0, 0, 0], [-1.0, 0, 0], [0, 0, 0], [0, 0, 0], 0.5)) == ()
    d0 = np.array([[3.0, 0, 0], [0.5, 0, 0], [2.0, 0, 0], [2.0, 0, 0], [2.0, 1.0, 0], [2.0, 0, 0]])
    dv = np.array([[-4.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0], [-4.0, 0, 0], [0.0, 0, 0]])
    got = ref.swept_sphere_toi(d0, d0 + dv, np.zeros(3), np.zeros(3), np.array([0.5, 0.5, 0.5, 0.5, 0.5, 1.0]))
    np.testing.assert_array_equal(got, [0.5, 0.0, np.inf, 1.0, 0.5, 0.0])


# --- every checker that reads the reference rejects a planted error on far-apart pairs -----------------------

def test_the_checker_rejects_a_dropped_pair_that_started_far_apart():
    """The issue's example: 1e5 away, closest approach 0.099989 < 0.1.  The device finds the pair; with it
    removed, the checker must say so (the textbook reference did not find it, so the checker accepted that)."""
    x0 = np.array([[-97014.25, 0, -24253.563], [-0.015, 0.077, 0.062]])
    x1 = np.array([-x0[0], x0[1]])
    radius = 0.05
    res = kernels.detect(x0, x1, radius)
    assert res.pairs.tolist() == [[0, 1]]
    assert_matches_reference(res, x0, x1, radius)
    dropped = copy.deepcopy(res)
    dropped.pairs, dropped.toi = res.pairs[:0], res.toi[:0]
    cmp = compare_with_reference(dropped, x0, x1, radius)
    assert not cmp.ok and cmp.missed_pairs.tolist() == [[0, 1]]


def test_the_checker_rejects_dropped_and_late_far_apart_pairs():
    """Pairs that start 1e4 r apart and touch by 1e-3 r, on a lattice far from each other (the device's pads
    grow with the coordinates, up to about 1e5 r here, but not enough to join pairs): every method finds all of
    them; a dropped one, and one whose time is moved later, are each rejected."""
    n = 24
    x0i, x1i, x0j, x1j = far_closing_pairs(3, n, distance=1e4, miss=-1e-3, r=0.1)
    offset = 1e4 * np.stack(np.meshgrid(*(np.arange(3),) * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    x0 = np.vstack([x0i - x0j + offset, offset])  # pair (k, n + k), around the lattice point k
    x1 = np.vstack([x1i - x1j + offset, offset])
    radius = 0.05
    res = kernels.detect(x0, x1, radius, method="spatial-hash")
    assert {(k, n + k) for k in range(n)} <= set(map(tuple, res.pairs.tolist()))
    assert_matches_reference(res, x0, x1, radius)
    for k in (0, 11, n - 1):
        row = int(np.flatnonzero((res.pairs[:, 0] == k) & (res.pairs[:, 1] == n + k))[0])
        dropped = copy.deepcopy(res)
        dropped.pairs, dropped.toi = np.delete(res.pairs, row, 0), np.delete(res.toi, row)
        assert compare_with_reference(dropped, x0, x1, radius).missed_pairs.tolist() == [[k, n + k]]
        late = copy.deepcopy(res)
        late.toi[row] += 0.01
        assert compare_with_reference(late, x0, x1, radius).late_toi.tolist() == [[k, n + k]]


@pytest.mark.skipif(not kernels.IS_SIMULATOR, reason="the puzzles' checker runs in the CUDA simulator")
def test_the_puzzles_time_checker_rejects_planted_errors_on_far_apart_pairs():
    """The emit puzzles' checker (``pair_times`` and ``certified_times_agree``, which read the reference) on pairs
    1e4 r apart: right times pass; a dropped pair, a late time and the exit time are each rejected."""
    from lessons.puzzles._check import certified_times_agree, pair_times

    n = 40
    r = 1e-3
    x0i, x1i, x0j, x1j = far_closing_pairs(5, n, distance=1e4, miss=-0.5, r=r)
    x0 = np.vstack([x0i - x0j, np.zeros((n, 3))])  # each pair's relative motion, against a particle at rest at 0
    x1 = np.vstack([x1i - x1j, np.zeros((n, 3))])
    radius = np.full(2 * n, r / 2)
    pairs = np.stack([np.arange(n), n + np.arange(n)], 1)
    t_ref, t_early, ambiguous = pair_times(x0, x1, radius, pairs)
    assert np.all(np.isfinite(t_ref)) and not ambiguous.any()
    assert len(certified_times_agree(t_ref, t_ref, t_early, ambiguous)) == 0
    for k in (0, 17, n - 1):
        for planted in (np.inf, t_ref[k] + 1e-3, 1.0 - t_ref[k]):  # dropped, late, the exit root (t = 1 - t_first)
            got = t_ref.copy()
            got[k] = planted
            assert certified_times_agree(got, t_ref, t_early, ambiguous).tolist() == [k], planted


# --- the domain, refused outside ---------------------------------------------------------------------------

POINTS = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])


@pytest.mark.parametrize("call, message", [
    (lambda: kernels.detect(POINTS * 1e-31, POINTS * 1e-31, 1e-31), r"radius = 1e-31 lies outside the certified"),
    (lambda: kernels.detect(POINTS, POINTS, [0.1, 7e-31, 0.1]), r"radius\[1\] = 7e-31 lies outside"),
    (lambda: kernels.detect(POINTS, POINTS, 2e37), r"radius = 2e\+37 lies outside"),
    (lambda: kernels.detect(POINTS * 2e37, POINTS * 2e37, 1.0), r"x0\[1\] = \[2e\+37, 0.0, 0.0\]"),
    (lambda: DetectGraph(3, 1e-35).run(POINTS, POINTS), r"radius = 1e-35 lies outside"),
    (lambda: kernels.detect(np.array([[2**53 + 1, 0, 0], [0, 0, 0]]), np.zeros((2, 3)), 0.1),
     r"x0\[0, 0\] = 9007199254740993 is an integer that float64 cannot hold exactly"),
    (lambda: kernels.detect(np.zeros((2, 3)), np.array([[0, 0, 0], [0, -(2**62) - 1, 0]]), 0.1),
     r"x1\[1, 1\] = -4611686018427387905"),
    (lambda: kernels.detect(POINTS, POINTS, 0.1, exclude=[[0, 1], [1]]), r"exclude must be an \(e, 2\) array"),
    (lambda: kernels.detect(POINTS, POINTS, 0.1, exclude=np.array([[0, 2**63 + 1]], np.uint64)),
     r"found range \[0, 9223372036854775809\]"),
])
def test_outside_the_domain_is_refused_naming_the_value(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_the_ends_of_the_domain_are_accepted():
    """R = 2^-100 and coordinates of 1e37 (after centring) are inside; integers of 2^53 and 2^62 (float64 numbers)
    too, as are uint64 exclusions below n; the hierarchy at n = 0 returns the empty result every method does."""
    tiny = 2.0**-100
    res = kernels.detect(POINTS * tiny, POINTS * tiny * 1.5, tiny)
    assert_matches_reference(res, POINTS * tiny, POINTS * tiny * 1.5, tiny)
    far = POINTS * 1e37
    assert_matches_reference(kernels.detect(far, far, 1e36), far, far, 1e36)
    exact = np.array([[2**53, 0, 0], [2**62, 0, 0], [2**53 + 2, 0, 0]])
    assert kernels.detect(exact, exact, 1.5, exclude=np.array([[0, 2]], np.uint64)).pairs.tolist() == []
    for method in kernels.METHODS + kernels.TOPOLOGY_METHODS:
        for grid in ((0, 0), (0, 4), (3, 0)):
            res = kernels.detect(np.zeros((0, 3)), np.zeros((0, 3)), 0.1, method=method, grid=grid)
            assert res.pairs.shape == (0, 2) and res.candidates.shape == (0, 2) and res.toi.shape == (0,)
        assert kernels.detect(np.zeros((0, 3)), np.zeros((0, 3)), 0.1, method="hierarchy", grid=(0, 0),
                              output="device").m == 0


def test_a_cloth_below_the_domain_is_refused_by_its_own_detection():
    """A cloth whose radius lies below 2^-100 is refused when it is made, naming the radius; and its detection,
    which takes device arrays, checks them on the device too: radii below the domain put there behind the host's
    back raise at the step, naming the radius, rather than detecting with pads float32 rounds to subnormals."""
    from validation.grids import flat_grid
    from validation.sim.cloth import Cloth

    spacing = 1e-31
    with pytest.raises(ValueError, match=r"radius .* lies outside the certified domain"):
        Cloth(flat_grid(3, 3, spacing=spacing), 3, 3, rest_length=spacing, use_graph=False)
    cloth = Cloth(flat_grid(3, 3, spacing=1e-2), 3, 3, rest_length=1e-2, use_graph=False)
    cloth.device.set_radius(cloth.model, 4e-32)
    with pytest.raises(ValueError, match=r"radius \(a device array\) must lie in the certified domain"):
        cloth.step()


# --- property: the same scene at every scale ------------------------------------------------------------------

PAIRS = 30  # 60 particles


def same_bits(got, want, what):
    np.testing.assert_array_equal(got.candidates, want.candidates, err_msg=what)
    np.testing.assert_array_equal(got.pairs, want.pairs, err_msg=what)
    np.testing.assert_array_equal(got.toi, want.toi, err_msg=what)


def test_the_same_scene_scaled_by_two_to_the_k_gives_the_same_bits_at_every_k():
    """The contact scene (coordinates up to about 0.1, R = 0.004) scaled by 2^k for k across the whole domain,
    from R = 2^-100 (k = -92) to coordinates near 1e35 (k = 120), every eighth k and both ends: the same candidates,
    the same pairs and the same float32 times of impact, bit for bit, from ``detect`` and from ``DetectGraph``;
    and at each k the checker's verdict against float64.  (Scaling by 2^k is exact in float64 and float32, and so
    are the origin, the pads and the scaled root: anything scale-dependent would show here.)"""
    x0, x1, radius = contact_pairs(1, PAIRS)
    base = kernels.detect(x0, x1, radius, method="spatial-hash")
    cmp = assert_matches_reference(base, x0, x1, radius)
    # exactly touching pairs: float64's rounding decides which touch; the device reports them all (within its pad)
    assert len(base.pairs) >= 0.7 * PAIRS and cmp.n_pairs >= PAIRS // 4
    assert len(base.candidates) > len(base.pairs)  # the near misses are box candidates only
    assert np.any((base.toi > 0.05) & (base.toi < 0.95))
    for k in sorted(set(range(-92, 121, 8)) | {-92, -40, 40, 120}):
        y0, y1, rk = np.ldexp(x0, k), np.ldexp(x1, k), float(np.ldexp(radius, k))
        got = kernels.detect(y0, y1, rk, method="spatial-hash")
        same_bits(got, base, f"detect at 2^{k}")
        np.testing.assert_array_equal(got.origin, np.ldexp(base.origin, k))
        assert_matches_reference(got, y0, y1, rk)
        same_bits(DetectGraph(len(x0), rk, "spatial-hash").run(y0, y1).to_host(), base, f"DetectGraph at 2^{k}")


@pytest.mark.parametrize("power", [-12, -6, 0, 6, 12])
def test_scaled_by_powers_of_ten_and_translated_float64s_pairs_are_all_found(power):
    """The contact scene scaled by 10^power (not exact: float64 rounds it, and the reference is the rounded
    scene) and translated by 0, 1e3 and 1e6 times its own size, centred by ``detect`` and, for 1e3, not (the
    caller's origin, zero: the pads then grow with the offset): every pair float64 finds on the same float64
    inputs is reported, none later, extras only within the certified bounds."""
    x0, x1, radius = contact_pairs(2, PAIRS)
    s = 10.0 ** power
    size = np.ptp(x0, axis=0).max() * s
    for offset, origin in ((0.0, None), (1e3, None), (1e3, np.zeros(3)), (1e6, None)):
        shift = offset * size * np.array([1.0, -0.7, 0.3])
        y0, y1, rs = x0 * s + shift, x1 * s + shift, radius * s
        res = kernels.detect(y0, y1, rs, method="balanced-tiled", origin=origin)
        cmp = assert_matches_reference(res, y0, y1, rs, origin=origin)
        assert len(res.pairs) >= 0.7 * PAIRS and cmp.n_pairs >= PAIRS // 4


@pytest.mark.parametrize("scale", [2.0**-40, 1e12])
def test_every_method_at_the_ends_of_the_lengths_people_use(scale):
    """Every method (the hierarchy included) and ``DetectGraph`` on the contact scene at lengths near 1e-12 (as
    2^-40) and 1e12: all agree with float64 within the certified bounds, and with each other."""
    x0, x1, radius = contact_pairs(3, PAIRS)
    x0, x1, radius = x0 * scale, x1 * scale, radius * scale
    first = None
    for method in kernels.METHODS + kernels.TOPOLOGY_METHODS:
        res = kernels.detect(x0, x1, radius, method=method, grid=(2, PAIRS) if method == "hierarchy" else None)
        assert_matches_reference(res, x0, x1, radius)
        first = first or res
        same_bits(res, first, method)
    same_bits(DetectGraph(len(x0), radius, "balanced-tiled").run(x0, x1).to_host(), first, "DetectGraph")


# --- the issue's examples -----------------------------------------------------------------------------------

ISSUE_EXAMPLES = {
    # name: (x0, x1, R, float64's first contact)
    "1e-9: touch at t = 1": ([[0, 0, 0], [2.00001e-9, 0, 0]], [[0, 0, 0], [2e-9, 0, 0]], 1e-9, 1.0),
    "1e-10: first root 0.49976": ([[0, 0, 0], [1.1558e-10] * 3], [[0, 0, 0], [1.1536e-10] * 3], 1e-10, 0.4997552822),
    "1e10: a grazing pass": ([[-1e10, 0, 0], [0, 1.9e9, 0]], [[1e10, 0, 0], [0, 1.9e9, 0]], 1e9, 0.46877501),
    "1e10: head on at 0.4": ([[-1e10, 0, 0], [0, 0, 0]], [[1e10, 0, 0], [0, 0, 0]], 1e9, 0.4),
}


@pytest.mark.parametrize("name", ISSUE_EXAMPLES)
def test_the_issues_examples_give_float64s_answer(name):
    """Each of the issue's two-particle examples, on every method and ``DetectGraph``: the pair is found, its time
    is float64's first contact or earlier within the certified bound (never later), as the checker enforces."""
    x0, x1, radius, first = ISSUE_EXAMPLES[name]
    x0, x1 = np.array(x0, np.float64), np.array(x1, np.float64)
    assert ref.swept_sphere_toi(x0[1], x1[1], x0[0], x1[0], radius) == pytest.approx(first, rel=1e-8)
    results = [kernels.detect(x0, x1, radius, method=m, grid=(2, 1)) for m in kernels.METHODS + kernels.TOPOLOGY_METHODS]
    results.append(DetectGraph(2, radius, "spatial-hash").run(x0, x1).to_host())
    for res in results:
        assert res.pairs.tolist() == [[0, 1]], res.method
        assert res.toi[0] <= first + precision.TOI_SLACK
        assert_matches_reference(res, x0, x1, radius)


@pytest.mark.parametrize("scale", [1e-9, 1e12])
def test_cloth_geometry_scaled_keeps_every_exactly_touching_pair(scale):
    """The issue's cloth geometry (R = 0.4 L, L = 0.01, motion 1e-4 to 1e-2 a step) scaled by 1e-9 and by 1e12: 400
    pairs at contact distance exactly (up to float64's rounding), head on, grazing, touching at the start, or just
    missing.  Before the scale-free root, 1e-9 missed 49 of them and timed 64 late, 1e12 missed 12; now none."""
    x0, x1, radius = contact_pairs(400, 400)
    x0, x1, radius = x0 * scale, x1 * scale, radius * scale
    cmp = assert_matches_reference(kernels.detect(x0, x1, radius, method="spatial-hash"), x0, x1, radius)
    assert cmp.n_pairs >= 100  # (float64's rounding decides which of the exactly touching pairs touch)
