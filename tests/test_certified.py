"""Nothing silently wrong: certified float32, a checker that can fail, outliers, device-side input checks, bad input.

The promise (``kernels.precision``): no method misses a pair that float64 finds; an extra pair, an early
time of impact, a grown box each stays within its own pair's bound; a late time never happens.  The
checker (``validation.checks``) enforces that pair by pair, so first it is shown to reject every kind of
wrong result, then it is run over adversarial random scenes on every method and on ``DetectGraph``.
"""

import copy
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numba import cuda

import kernels
from kernels import precision
from kernels import reference as ref
from kernels.frame_graph import DetectGraph
from validation.sim import scenes
from validation.checks import assert_matches_reference, compare_with_reference
from validation.frames import export_mesh
from validation.grids import flat_grid, grid_springs

from conftest import random_motion, sparse_box

R = 0.05


def moving_cloud(rng, n=90):
    """A cloud with colliding pairs, AABB-only candidates and pairs whose spheres meet well inside the step."""
    for _ in range(20):
        x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.35), step=0.06)
        cand, pairs, toi = ref.detect(x0, x1, R)
        if len(pairs) >= 4 and len(cand) > len(pairs) and np.any((toi > 0.05) & (toi < 0.9)):
            return x0, x1
    raise AssertionError("could not draw a cloud with the pairs these tests need")


def rejects(result, x0, x1, exclude=None, field=None):
    cmp = compare_with_reference(result, x0, x1, R, exclude)
    assert not cmp.ok, "the checker accepted a deliberately wrong result"
    if field is not None:
        assert len(getattr(cmp, field)) > 0, cmp.summary()
    return cmp


# --- the checker can fail ------------------------------------------------------------------------------------

@pytest.fixture
def good(rng):
    x0, x1 = moving_cloud(rng)
    res = kernels.detect(x0, x1, R, keep_buffers=True)
    assert compare_with_reference(res, x0, x1, R).ok
    return res, x0, x1


def test_checker_rejects_the_exit_time(good):
    res, x0, x1 = good
    bad = copy.deepcopy(res)
    i, j = bad.pairs[:, 0], bad.pairs[:, 1]
    d0, dv = x0[i] - x0[j], (x1[i] - x0[i]) - (x1[j] - x0[j])
    a, b, c = (dv * dv).sum(1), (d0 * dv).sum(1), (d0 * d0).sum(1) - (2 * R) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        exit_time = (-b + np.sqrt(b * b - a * c)) / a  # the second root: the spheres part again
    moving = np.isfinite(exit_time) & (res.toi > 0)
    bad.toi = np.where(moving, np.clip(exit_time, 0.0, 1.0), bad.toi)
    cmp = rejects(bad, x0, x1, field="late_toi")
    assert len(cmp.late_toi) == int(np.sum(moving & (exit_time - res.toi > 1e-5)))


def test_checker_rejects_one_late_and_one_early_time(good):
    res, x0, x1 = good
    k = int(np.flatnonzero((res.toi > 0.05) & (res.toi < 0.9))[0])
    late = copy.deepcopy(res)
    late.toi[k] += 0.05
    assert rejects(late, x0, x1, field="late_toi").late_toi.tolist() == [res.pairs[k].tolist()]
    early = copy.deepcopy(res)
    early.toi[k] = 0.0  # they were still apart at the start
    assert rejects(early, x0, x1, field="early_toi").early_toi.tolist() == [res.pairs[k].tolist()]


def test_checker_rejects_a_dropped_candidate_and_a_dropped_pair(good):
    res, x0, x1 = good
    only_box = np.flatnonzero(~np.isin(res.candidates[:, 0] * 10**6 + res.candidates[:, 1],
                                       res.pairs[:, 0] * 10**6 + res.pairs[:, 1]))
    bad = copy.deepcopy(res)
    bad.candidates = np.delete(bad.candidates, only_box[0], axis=0)
    assert rejects(bad, x0, x1, field="missed_candidates").missed_candidates.tolist() == \
        [res.candidates[only_box[0]].tolist()]
    bad = copy.deepcopy(res)
    bad.pairs, bad.toi = bad.pairs[1:], bad.toi[1:]  # still a candidate, no longer a pair
    assert rejects(bad, x0, x1, field="missed_pairs").missed_pairs.tolist() == [res.pairs[0].tolist()]


def test_checker_rejects_invented_pairs(good):
    res, x0, x1 = good
    gap = ref.aabb_gap(*ref.swept_sphere_bounds(x0, x1, R), np.arange(len(x0))[:, None], np.arange(len(x0))[None, :])
    far = np.argwhere(np.triu(gap > 0.1, 1))[0]  # boxes a tenth apart: far beyond any float32 bound
    bad = copy.deepcopy(res)
    keys = np.concatenate([bad.candidates, [far]])
    bad.candidates = keys[np.lexsort((keys[:, 1], keys[:, 0]))]
    assert rejects(bad, x0, x1, field="bad_candidates").bad_candidates.tolist() == [far.tolist()]
    # a candidate whose spheres never meet, reported as colliding
    box_only = [c for c in res.candidates.tolist() if c not in res.pairs.tolist()][0]
    bad = copy.deepcopy(res)
    pairs = np.concatenate([bad.pairs, [box_only]])
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    bad.pairs, bad.toi = pairs[order], np.concatenate([bad.toi, [0.5]])[order]
    assert box_only in rejects(bad, x0, x1, field="bad_pairs").bad_pairs.tolist()


def test_checker_rejects_an_excluded_pair(good):
    res, x0, x1 = good
    springs = res.candidates[:3]  # exclude three pairs the result reports
    assert len(rejects(res, x0, x1, exclude=springs, field="bad_candidates").bad_candidates) == 3


def test_checker_takes_its_bounds_from_the_callers_origin_not_the_results(good):
    """An invented pair far beyond every float32 bound, in a result that also claims a far origin (which, if the
    checker believed it, would grow every bound until the pair fit): rejected for the claim itself, and, checked
    against the origin it claims, still rejected only if the caller says that origin."""
    res, x0, x1 = good
    gap = ref.aabb_gap(*ref.swept_sphere_bounds(x0, x1, R), np.arange(len(x0))[:, None], np.arange(len(x0))[None, :])
    far = np.argwhere(np.triu(gap > 0.1, 1))[0]
    bad = copy.deepcopy(res)
    keys = np.concatenate([bad.candidates, [far]])
    bad.candidates = keys[np.lexsort((keys[:, 1], keys[:, 0]))]
    bad.origin = np.array([1e7, 0.0, 0.0])
    with pytest.raises(AssertionError, match=r"says it was centred on \[10000000.0, 0.0, 0.0\]"):
        compare_with_reference(bad, x0, x1, R)
    # had the caller really centred on that point, its bounds (about 1 at magnitude 1e7) would be the right ones;
    # the kept boxes, rounded near the true origin, then give the claim away ...
    assert len(compare_with_reference(bad, x0, x1, R, origin=bad.origin).bad_boxes) == len(x0)
    # ... and without them the pair fits those wide bounds: what decides is the origin the caller states
    assert compare_with_reference(_with(bad, buffers=None), x0, x1, R, origin=bad.origin).ok
    # a result of device inputs (taken as given: origin zero) checked as if detect had centred it is refused too
    assert np.any(res.origin != 0)
    with pytest.raises(AssertionError, match="pass origin= for device inputs"):
        compare_with_reference(_with(res, origin=np.zeros(3)), x0, x1, R)
    with pytest.raises(ValueError, match="origin must be three finite numbers"):
        compare_with_reference(res, x0, x1, R, origin=[0.0, np.nan, 0.0])


def _with(res, **fields):
    out = copy.deepcopy(res)
    for k, v in fields.items():
        setattr(out, k, v)
    return out


def test_checker_rejects_results_that_break_the_contract(good):
    """The host contract before any bound: pairs unique, i < j, in range, sorted; one toi per pair, in [0, 1];
    every colliding pair also a candidate.  Each broken one way, on a result that is otherwise right."""
    res, x0, x1 = good
    n, c, p, t = len(x0), res.candidates, res.pairs, res.toi
    assert len(c) >= 3 and len(p) >= 2
    cases = {
        "candidates must be sorted": _with(res, candidates=c[::-1].copy()),
        "candidates must be unique pairs": _with(res, candidates=np.repeat(c, 2, axis=0)),
        "candidates must be unique pairs (i, j) with 0 <= i < j": _with(res, candidates=np.vstack(
            [c[:1, ::-1], c[1:]])),
        "candidates must be unique pairs (i, j) with 0 <= i < j < n": _with(res, candidates=np.vstack(
            [c, [[c[-1, 0], n]]])),
        "pairs must be sorted": _with(res, pairs=p[::-1].copy(), toi=t[::-1].copy()),
        "toi must hold one time per pair": _with(res, toi=t[:-1]),
        "toi must lie in [0, 1]": _with(res, toi=np.where(np.arange(len(t)) == 0, 1.5, t)),
        "toi must lie in [0, 1] ": _with(res, toi=np.where(np.arange(len(t)) == 0, np.nan, t)),
        "every colliding pair must also be a candidate": _with(res, candidates=c[~np.isin(
            c[:, 0] * n + c[:, 1], p[:1, 0] * n + p[:1, 1])]),
    }
    for message, bad in cases.items():
        with pytest.raises(AssertionError, match=re.escape(message.strip())):
            compare_with_reference(bad, x0, x1, R)


@pytest.mark.parametrize("how", ["shrunk", "shifted", "grown"])
def test_checker_rejects_a_box_beyond_its_bound(good, how):
    res, x0, x1 = good
    k = 11
    mag = precision.magnitudes(x0 - res.origin, x1 - res.origin, R)[k]
    step = 4 * precision.box_bound(mag, 0.0)  # four times what the box may grow: far outside the bound
    bad = copy.deepcopy(res)
    lo, hi = bad.buffers["lo_f32"].astype(np.float64), bad.buffers["hi_f32"].astype(np.float64)
    if how == "shrunk":
        lo[k, 0] += step
    elif how == "shifted":
        lo[k, 1] += step
        hi[k, 1] += step
    else:
        hi[k, 2] += step
    bad.buffers["lo_f32"], bad.buffers["hi_f32"] = lo, hi
    assert rejects(bad, x0, x1, field="bad_boxes").bad_boxes.tolist() == [k]


def test_checker_rejects_uncentred_results_labelled_as_centred(rng):
    """Computed on raw coordinates near 1e5 (as the graph path once did) but claiming the centred origin:
    its boxes are padded for magnitude 1e5, so it reports pairs far beyond the claimed bounds."""
    x0, x1 = moving_cloud(rng, n=120)
    far0, far1 = x0 + 1e5, x1 + 1e5
    honest = kernels.detect(far0, far1, R, origin=np.zeros(3))  # uncentred, and says so: loose but certified
    assert compare_with_reference(honest, far0, far1, R, origin=np.zeros(3)).ok
    centred = kernels.detect(far0, far1, R)
    lying = copy.deepcopy(honest)
    lying.origin = centred.origin
    rejects(lying, far0, far1, field="bad_candidates")


# --- outliers, offsets, the range ------------------------------------------------------------------------

@pytest.mark.parametrize("far", [1e5, 1e6])
def test_one_far_particle_costs_only_its_own_precision(rng, far):
    n = 121
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=0.04)
    alone = kernels.detect(x0, x1, R, method="spatial-hash")
    y0, y1 = np.vstack([x0, [far, 0, 0]]), np.vstack([x1, [far, 0.01, 0]])  # touches nothing
    for method in kernels.METHODS:
        res = kernels.detect(y0, y1, R, method=method)
        assert_matches_reference(res, y0, y1, R)
        np.testing.assert_array_equal(res.candidates, alone.candidates, err_msg=method)  # the bulk's answer holds
        np.testing.assert_array_equal(res.pairs, alone.pairs, err_msg=method)


@cuda.jit
def _magnitudes_on_the_device(x0, x1, radius, out):
    i = cuda.grid(1)
    if i < out.shape[0]:
        out[i] = precision.particle_magnitude(x0, x1, radius, i)


def test_the_device_magnitude_is_the_checkers_on_every_axis_and_either_end(rng):
    """M_i (the pads grow with it) on the device against ``precision.magnitudes``: each particle's largest
    coordinate put on each axis in turn, at the start or the end of the step, of either sign."""
    n = 3 * 2 * 2 * 7  # axis x end x sign, 7 of each: not a multiple of the block
    x0 = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    x1 = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    for k in range(n):
        axis, end, sign = k % 3, (k // 3) % 2, (k // 6) % 2
        (x0, x1)[end][k, axis] = np.float32((-1) ** sign * rng.uniform(10, 100))
    radius = rng.uniform(0.01, 0.1, n).astype(np.float32)
    out = cuda.to_device(np.zeros(n, np.float32))
    _magnitudes_on_the_device[(n + 31) // 32, 32](cuda.to_device(x0), cuda.to_device(x1), cuda.to_device(radius), out)
    np.testing.assert_allclose(out.copy_to_host(), precision.magnitudes(x0, x1, radius), rtol=2 * 2.0**-24)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_largest_coordinate_sets_the_pad_whichever_axis_it_lies_on(axis):
    """Near-touching pairs (the adversarial scene) moved together along one axis by up to 1e3 R, so that that
    axis holds every particle's largest coordinate: the pads grow with it on each axis alike.  (A magnitude
    that read only x and y still passed the property test, whose shifts move every axis at once; on z, this
    scene then misses pairs at 3 of its 6 seeds.)"""
    for seed in range(6):
        x0, x1 = adversarial_scene(seed, 8, 6)
        rng = np.random.default_rng(seed)
        shift = np.zeros_like(x0)
        shift[:, axis] = np.repeat(rng.uniform(-1e3, 1e3, (len(x0) + 1) // 2), 2)[: len(x0)] * R
        y0, y1 = x0 + shift, x1 + shift
        for method in ("balanced", "spatial-hash"):
            assert_matches_reference(kernels.detect(y0, y1, R, method=method), y0, y1, R)


@pytest.mark.parametrize("excluded", [15, 16, 17])
def test_a_particle_with_as_many_exclusions_as_the_walk_keeps_in_registers(excluded):
    """One particle excludes 15, 16 or 17 partners, all overlapping it: the spatial hash keeps up to
    ``EXCL_LOCAL`` (16) of them in registers and reads the rest from the table, so the boundary is where a
    register copy that stopped one short would leak an excluded pair.  Every method."""
    from kernels.spatial_hash import EXCL_LOCAL

    assert EXCL_LOCAL == 16
    rng = np.random.default_rng(excluded)
    n = 40
    x0 = rng.uniform(-0.06, 0.06, (n, 3))
    x1 = x0 + rng.normal(0, 0.01, (n, 3))
    exclude = np.array([[0, j] for j in range(1, excluded + 1)])
    for method in kernels.METHODS:
        res = kernels.detect(x0, x1, 0.05, method=method, exclude=exclude)
        assert_matches_reference(res, x0, x1, 0.05, exclude)
        assert not {(0, j) for j in range(1, excluded + 1)} & set(map(tuple, res.candidates.tolist())), method


def test_coordinates_far_from_the_origin_keep_their_precision(rng):
    x0, x1 = moving_cloud(rng, n=80)
    near = kernels.detect(x0, x1, R)
    for offset in (1e4, 1e6 * R, -3e5):
        far = kernels.detect(x0 + offset, x1 + offset, R)
        cmp = assert_matches_reference(far, x0 + offset, x1 + offset, R)
        np.testing.assert_array_equal(far.pairs, near.pairs)
        assert cmp.max_toi_error < 1e-3


def test_duplicate_points_and_exact_touching(rng):
    x0 = np.repeat(rng.uniform(-1, 1, (15, 3)), 2, axis=0)
    x0 = np.vstack([x0, flat_grid(4, 3, spacing=2 * R)])  # neighbours exactly 2R apart
    x1 = x0 + 0.001
    for method in kernels.METHODS:
        res = kernels.detect(x0, x1, R, method=method)
        assert_matches_reference(res, x0, x1, R)
        assert {(2 * k, 2 * k + 1) for k in range(15)} <= set(map(tuple, res.pairs.tolist()))


# --- device inputs are checked on the device, through the status flags --------------------------------------

@pytest.mark.parametrize("method", ["balanced", "spatial-hash", "hierarchy", "graph"])
@pytest.mark.parametrize("what, message", [
    ("nan_x0", r"x0 \(a device array\) holds NaN or inf"),
    ("inf_x1", r"x1 \(a device array\) holds NaN or inf"),
    ("zero_radius", "radius"),
    ("negative_radius", "radius"),
    ("huge", r"x0/x1 \(device arrays\) are too large"),
    ("tiny_radius", r"radius \(a device array\) must lie in the certified domain"),
])
# an inf coordinate makes the spatial hash's cell centre inf - inf: NaN, as on a GPU, but the simulator's numpy
# scalars also warn about it; the frame is refused all the same (what this test checks), so the warning is expected
@pytest.mark.filterwarnings("ignore:invalid value encountered in scalar add:RuntimeWarning")
def test_bad_device_inputs_are_refused(rng, method, what, message):
    nx, ny = 6, 5
    n = nx * ny
    x0 = (flat_grid(nx, ny, spacing=0.06) + rng.normal(0, 0.005, (n, 3))).astype(np.float32)
    x1 = (x0 + rng.normal(0, 0.01, x0.shape)).astype(np.float32)
    radius = np.full(n, 0.04, np.float32)
    if what == "nan_x0":
        x0[7, 1] = np.nan
    elif what == "inf_x1":
        x1[n - 1, 2] = np.inf
    elif what == "zero_radius":
        radius[3] = 0.0
    elif what == "negative_radius":
        radius[5] = -0.01
    elif what == "tiny_radius":
        radius[6] = 1e-45  # a float32 (subnormal), but below the domain's 2^-100, as the host refuses it
    else:
        x1[2, 0] = 3e38
    d_x0, d_x1, d_r = cuda.to_device(x0), cuda.to_device(x1), cuda.to_device(radius)
    with pytest.raises(ValueError, match=message):
        if method == "graph":
            DetectGraph(n, d_r, "spatial-hash").run(d_x0, d_x1)
        else:
            kernels.detect(d_x0, d_x1, d_r, method=method, grid=(nx, ny) if method == "hierarchy" else None)


# --- bad input is refused, naming the argument -------------------------------------------------------------

POINTS = flat_grid(3, 2)
ONE_FAR = POINTS.copy()
ONE_FAR[2, 0] = 1e39


@pytest.mark.parametrize("call, message", [
    (lambda: kernels.detect(POINTS, POINTS, 0.1, method="hierarchy", grid=(0, 6)), "grid"),
    (lambda: kernels.detect(POINTS, POINTS, 0.1, method="hierarchy", grid=(-2, -3)), "grid"),
    (lambda: kernels.detect(POINTS, POINTS, 0.1, method="hierarchy", grid=(3.9, 2.1)), "grid"),
    (lambda: kernels.detect(POINTS, POINTS, 0.1, method="hierarchy", grid=(3, 2, 1)), "grid"),
    (lambda: kernels.detect(POINTS, POINTS, 0.1, method="hierarchy", grid=(True, 6)), "grid"),
    (lambda: kernels.detect(POINTS, POINTS, 0.1, method="hierarchy", grid=(3, 2), leaf_size=2.0), "leaf_size"),
    (lambda: kernels.detect(POINTS, POINTS, 1e39), "radius"),
    (lambda: kernels.detect(POINTS, POINTS, 1e-46), "radius"),
    (lambda: kernels.detect(POINTS, ONE_FAR, 0.1), r"x1\[2\]"),
    (lambda: kernels.detect(ONE_FAR, POINTS, 0.1), r"x0\[2\]"),
    (lambda: kernels.detect(cuda.to_device(POINTS.astype(np.float32)), POINTS, 0.1),
     "x0 is a device array but x1 is a host array"),
    (lambda: kernels.detect(POINTS, cuda.to_device(POINTS.astype(np.float32)), 0.1),
     "x1 is a device array but x0 is a host array"),
    (lambda: kernels.detect(POINTS, POINTS, 0.1, origin=[0, np.nan, 0]), "origin"),
    (lambda: kernels.detect_triangles(POINTS, POINTS, [[0, 1, 3]], thickness="0.1"), "thickness"),
    (lambda: kernels.detect_triangles(POINTS, POINTS, [[0, 1, 3]], thickness=np.array([0.1])), "thickness"),
    (lambda: kernels.detect_triangles(POINTS, POINTS, [[0, 1, 3]], thickness=-1.0), "thickness"),
    (lambda: scenes.curtain(nx=1, ny=5), "nx"),
    (lambda: scenes.drape(nx=4, ny=1), "ny"),
    (lambda: scenes.twist(nx=4.5, ny=3), "nx"),
    (lambda: scenes.twist(nx=6, ny=3, dt=0), "dt"),
    (lambda: scenes.drape(nx=4, ny=10, dt=-1e-3), "dt"),
    (lambda: scenes.curtain(nx=6, ny=5, close_steps=0), "close_steps"),
    (lambda: scenes.drape(nx=4, ny=10, method="fastest"), "method"),
    (lambda: DetectGraph(5.5, 0.1), "n must be"),
    (lambda: DetectGraph(10, 0.1, capacity=True), "capacity"),
])
def test_bad_input_is_refused(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_export_mesh_refuses_faces_outside_the_points(tmp_path):
    with pytest.raises(ValueError, match="face indices"):
        export_mesh(tmp_path / "m.obj", POINTS, [[0, 1, 6]])
    with pytest.raises(ValueError, match="x"):
        export_mesh(tmp_path / "m.obj", np.full((6, 3), np.nan), [[0, 1, 2]])
    assert not (tmp_path / "m.obj").exists()


def test_a_tiny_radius_far_from_zero_still_gets_cells(rng):
    """R = 1e-6 on still particles at coordinates >= 32: in float32 the box would round to a point (cell size
    0); the outward rounding keeps every box a box, and the spatial hash answers like the rest."""
    x0 = np.repeat(32.0 + rng.uniform(0, 4, (10, 3)), 2, axis=0)
    base = kernels.detect(x0, x0.copy(), 1e-6, method="balanced", origin=np.zeros(3))
    got = kernels.detect(x0, x0.copy(), 1e-6, method="spatial-hash", origin=np.zeros(3))
    np.testing.assert_array_equal(got.pairs, base.pairs)
    assert len(got.pairs) == 10
    assert_matches_reference(got, x0, x0.copy(), 1e-6, origin=np.zeros(3))


# --- property: zero false negatives against float64, every method, the graph included ---------------------

def adversarial_scene(seed, nx, ny, duplicate=False, outliers=(), offset=0.0):
    """A random cloud where every other particle sits a small fraction of a float32 ulp from touching its
    neighbour (at the start, grazing past, or closing from afar), plus what else breaks float32: an offset,
    far outliers (``outliers``: powers of ten, in R), a duplicate point."""
    n = nx * ny
    rng = np.random.default_rng(seed)
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.35), step=0.05)
    for k in range(0, n - 1, 2):  # near-touching pairs (k, k + 1)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        gap = 2 * R + rng.uniform(-1, 1) * 1e-9  # far inside one float32 ulp: rounding decides the side
        x0[k + 1] = x0[k] + gap * direction
        kind = rng.integers(3)
        side = np.cross(direction, rng.normal(size=3))
        side *= 0.05 / np.linalg.norm(side)
        # 0: same motion (the distance stays at the gap); 1: sliding past (grazing); 2: closing from afar
        x1[k + 1] = x0[k + 1] + (x1[k] - x0[k]) + (0.0 if kind == 0 else side)
        if kind == 2:
            x0[k + 1] += 3 * R * direction  # they meet within the step, at contact distance plus rounding
    if duplicate and n > 2:
        x0[n - 1], x1[n - 1] = x0[0], x1[0]
    for power in outliers:
        row = int(rng.integers(0, n))
        far = 10.0 ** power * R * rng.choice([-1.0, 1.0])
        x0[row] += far
        x1[row] += far + rng.normal(0, 0.05, 3)
    return x0 + offset * R, x1 + offset * R


@st.composite
def adversarial_scenes(draw):
    nx, ny = draw(st.integers(2, 7)), draw(st.integers(1, 6))
    x0, x1 = adversarial_scene(draw(st.integers(0, 2**32 - 1)), nx, ny, draw(st.booleans()),
                               draw(st.lists(st.integers(3, 6), max_size=2)),
                               draw(st.sampled_from([0.0, 1.0, 1e2, 1e4, -1e5, 1e6])))
    return x0, x1, (nx, ny)


def check_every_method(x0, x1, grid):
    springs = grid_springs(*grid) if grid[1] > 1 else None
    for method in kernels.METHODS + kernels.TOPOLOGY_METHODS:
        res = kernels.detect(x0, x1, R, method=method, exclude=springs,
                             grid=grid if method in kernels.TOPOLOGY_METHODS else None)
        assert_matches_reference(res, x0, x1, R, springs)
    graph = DetectGraph(len(x0), R, "spatial-hash", exclude=springs)
    assert_matches_reference(graph.run(x0, x1).to_host(), x0, x1, R, springs)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(adversarial_scenes())
def test_no_method_misses_what_float64_finds(scene):
    check_every_method(*scene)


@pytest.mark.skipif(not kernels.IS_SIMULATOR, reason="patches module constants, which the CUDA simulator reads at each launch and a GPU compiles into "
                    "its kernels: simulator only")
def test_the_property_catches_kernels_that_do_not_round_outward(rng, monkeypatch):
    """Without the pads (plain float32), the same scenes make the device miss pairs: the property test can fail."""
    import kernels.bounds

    monkeypatch.setattr(kernels.bounds, "BOX_PAD", np.float32(0.0))
    monkeypatch.setattr(precision, "CONTACT_PAD", np.float32(0.0))
    misses = 0
    for _ in range(6):
        x0, x1 = adversarial_scene(int(rng.integers(2**32)), 6, 5)
        cmp = compare_with_reference(kernels.detect(x0, x1, R), x0, x1, R)
        misses += len(cmp.missed_candidates) + len(cmp.missed_pairs) + len(cmp.late_toi)
    assert misses > 0
