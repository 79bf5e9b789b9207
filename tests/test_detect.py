"""``kernels.detect`` end to end: every method against the float64 reference, edge cases, bad input."""

import numpy as np
import pytest

import kernels
from kernels import reference
from validation.checks import assert_matches_reference
from validation.grids import flat_grid, grid_springs

from conftest import random_motion, sparse_box


def run_all(x0, x1, r, exclude=None, **kw):
    results = [kernels.detect(x0, x1, r, method=m, exclude=exclude, **kw) for m in kernels.METHODS]
    first = results[0]
    for res in results[1:]:
        np.testing.assert_array_equal(res.candidates, first.candidates, err_msg=res.method)
        np.testing.assert_array_equal(res.pairs, first.pairs, err_msg=res.method)
        np.testing.assert_array_equal(res.toi, first.toi, err_msg=res.method)
    for res in results:
        assert_matches_reference(res, x0, x1, r, exclude)
    return first


def test_methods_listed():
    assert set(kernels.METHODS) >= {"unbalanced", "balanced", "balanced-direct"}


@pytest.mark.parametrize("n", [2, 3, 33, 64, 129, 251])
def test_random_clouds(rng, n):
    for _ in range(10):  # redraw the rare sample without both hits and AABB-only candidates
        x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.4), step=0.05)
        cand, pairs, _toi = reference.detect(x0, x1, 0.05)
        if n < 10 or 0 < len(pairs) < len(cand):
            break
    res = run_all(x0, x1, 0.05)
    assert len(res.candidates) > 0
    assert n < 10 or 0 < len(res.pairs) < len(res.candidates)


def test_exclusion_of_springs(rng):
    nx, ny = 9, 7
    x0 = flat_grid(nx, ny, spacing=0.1) + rng.normal(0, 0.01, (nx * ny, 3))
    x1 = x0 + rng.normal(0, 0.02, x0.shape)
    springs = grid_springs(nx, ny)
    res = run_all(x0, x1, 0.05, exclude=springs)
    keys = set(map(tuple, np.sort(springs, axis=1).tolist()))
    assert not keys & set(map(tuple, res.candidates.tolist()))
    unexcluded = kernels.detect(x0, x1, 0.05)
    assert len(unexcluded.candidates) > len(res.candidates)


def test_two_sheets_passing_through_each_other(rng):
    nx, ny = 6, 5
    a = flat_grid(nx, ny, 0.1, z=0.05)
    b = flat_grid(nx, ny, 0.1, z=-0.05) + [0.05, 0.05, 0.0]
    x0 = np.concatenate([a, b])
    x1 = np.concatenate([a - [0, 0, 0.1], b + [0, 0, 0.1]])  # they swap sides during the step
    res = run_all(x0, x1, 0.04, exclude=np.concatenate([grid_springs(nx, ny), grid_springs(nx, ny) + nx * ny]))
    across = res.pairs[(res.pairs[:, 0] < nx * ny) & (res.pairs[:, 1] >= nx * ny)]
    assert len(across) >= nx * ny  # every particle of sheet a meets sheet b
    # a and b pass within 2R exactly at mid-step in z; the first touch is a bit before
    assert np.all(res.toi[np.isin(res.pairs[:, 0], np.arange(nx * ny))] <= 0.5 + 1e-6)


def test_duplicate_positions(rng):
    x0 = np.repeat(rng.uniform(0, 1, (20, 3)), 3, axis=0)  # every point three times
    x1 = x0.copy()
    res = run_all(x0, x1, 0.01)
    dup = {(3 * k + a, 3 * k + b) for k in range(20) for a in range(3) for b in range(a + 1, 3)}
    assert dup <= set(map(tuple, res.pairs.tolist()))
    assert np.all(res.toi[[tuple(p) in dup for p in res.pairs.tolist()]] == 0.0)


def test_large_coordinates(rng):
    x0, x1 = random_motion(rng, 97, box=sparse_box(97), step=0.05)
    # on a grid of 2^-20: adding 100, the median and the centring are then exact in float64, so the two clouds
    # reach the device as the same float32 numbers (off the grid, 0.2% of seeds round one coordinate apart)
    x0, x1 = np.round(x0 * 2**20) / 2**20, np.round(x1 * 2**20) / 2**20
    near = run_all(x0, x1, 0.05)
    far = run_all(x0 + 100.0, x1 + 100.0, 0.05)
    np.testing.assert_array_equal(near.pairs, far.pairs)
    # centred, the far cloud is the near one: the same float32 inputs, so the same times to the last bit
    for a, b in ((x0, x0 + 100.0), (x1, x1 + 100.0)):
        np.testing.assert_array_equal((a - near.origin).astype(np.float32), (b - far.origin).astype(np.float32))
    np.testing.assert_array_equal(near.toi, far.toi)


def test_huge_motions(rng):
    n = 31
    x0 = rng.uniform(-1, 1, (n, 3))
    x1 = -x0 + rng.normal(0, 0.01, (n, 3))  # everything flies through the centre
    res = run_all(x0, x1, 0.02)
    assert len(res.candidates) > n  # the swept boxes are enormous


def test_touching_boxes_count(rng):
    # neighbours exactly 2R apart on a grid of spacing 1 (dyadic, exact in float32)
    x0 = flat_grid(5, 3, spacing=1.0)
    res = run_all(x0, x0.copy(), 0.5)
    assert [0, 1] in res.candidates.tolist() and [0, 1] in res.pairs.tolist()
    assert [0, 2] not in res.candidates.tolist()


@pytest.mark.parametrize("tpb", [1, 32, 33, 256])
def test_independent_of_block_size(rng, tpb):
    x0, x1 = random_motion(rng, 77, box=sparse_box(77), step=0.05)
    base = kernels.detect(x0, x1, 0.05)
    for m in kernels.METHODS:
        res = kernels.detect(x0, x1, 0.05, method=m, threads_per_block=tpb)
        np.testing.assert_array_equal(res.candidates, base.candidates)
        np.testing.assert_array_equal(res.pairs, base.pairs)
        np.testing.assert_array_equal(res.toi, base.toi)


@pytest.mark.parametrize("n", [0, 1])
def test_trivial_sizes(n):
    for m in kernels.METHODS:
        res = kernels.detect(np.zeros((n, 3)), np.zeros((n, 3)), 0.1, method=m)
        assert res.candidates.shape == (0, 2) and res.pairs.shape == (0, 2) and res.toi.shape == (0,)


def test_float32_input_and_lists(rng):
    x0, x1 = random_motion(rng, 41, box=0.4)
    a = kernels.detect(x0.astype(np.float32), x1.astype(np.float32), 0.05)
    b = kernels.detect(x0.astype(np.float32).tolist(), x1.astype(np.float32).tolist(), 0.05)
    np.testing.assert_array_equal(a.pairs, b.pairs)
    assert a.candidates.dtype == np.int64 and a.pairs.dtype == np.int64


def test_timings_and_buffers(rng):
    x0, x1 = random_motion(rng, 30, box=0.3)
    res = kernels.detect(x0, x1, 0.05, keep_buffers=True)
    assert {"bounds", "count", "scan", "emit", "total"} <= set(res.timings)
    assert all(v >= 0 for v in res.timings.values())
    b = res.buffers
    assert b["offsets"][-1] == len(res.candidates) == b["counts"].sum()


GOOD = np.zeros((4, 3)) + np.arange(4)[:, None]


@pytest.mark.parametrize("kwargs, message", [
    (dict(x0=np.zeros((4, 2)), x1=np.zeros((4, 2))), "shape"),
    (dict(x0=np.zeros(12), x1=np.zeros(12)), "shape"),
    (dict(x1=np.zeros((5, 3))), "same shape"),
    (dict(x0=np.where(np.eye(4, 3) > 0, np.nan, GOOD)), "NaN"),
    (dict(x1=np.where(np.eye(4, 3) > 0, np.inf, GOOD)), "NaN or inf"),
    (dict(x0=np.full((4, 3), "a")), "real numbers"),
    (dict(radius=0.0), "radius"),
    (dict(radius=-1.0), "radius"),
    (dict(radius=np.nan), "radius"),
    (dict(radius=np.inf), "radius"),
    (dict(radius=[0.1, 0.2]), "radius"),
    (dict(radius="0.1"), "radius"),
    (dict(exclude=[[0, 4]]), "exclude"),
    (dict(exclude=[[-1, 2]]), "exclude"),
    (dict(exclude=[[0.0, 1.0]]), "exclude"),
    (dict(exclude=[0, 1, 2]), "exclude"),
    (dict(method="fastest"), "method"),
    (dict(threads_per_block=0), "threads_per_block"),
])
def test_bad_input(kwargs, message):
    args = dict(x0=GOOD, x1=GOOD + 0.1, radius=0.3)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        kernels.detect(args.pop("x0"), args.pop("x1"), args.pop("radius"), **args)


def test_prepared_exclusion_table(rng):
    x0, x1 = random_motion(rng, 45, box=sparse_box(45, per_50=0.3), step=0.05)
    pairs = rng.integers(0, 45, (30, 2))
    table = kernels.ExclusionTable(pairs, 45)
    a = kernels.detect(x0, x1, 0.05, exclude=pairs)
    b = kernels.detect(x0, x1, 0.05, exclude=table)
    np.testing.assert_array_equal(a.candidates, b.candidates)
    assert_matches_reference(b, x0, x1, 0.05, pairs)
    with pytest.raises(ValueError, match="prepared for 45"):
        kernels.detect(x0[:40], x1[:40], 0.05, exclude=table)


def test_per_particle_radii(rng):
    n = 90
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.4), step=0.05)
    radii = rng.uniform(0.02, 0.08, n)
    res = run_all(x0, x1, radii)
    assert len(res.pairs) > 0
    # a uniform array is the same as the scalar
    same = kernels.detect(x0, x1, np.full(n, 0.05))
    np.testing.assert_array_equal(same.pairs, kernels.detect(x0, x1, 0.05).pairs)


@pytest.mark.parametrize("radius, message", [
    (np.full(3, 0.1), r"shape \(4,\)"),
    (np.array([0.1, 0.1, 0.0, 0.1]), r"radius\[2\]"),
    (np.array([0.1, np.nan, 0.1, 0.1]), r"radius\[1\]"),
    (np.full((4, 1), 0.1), "shape"),
])
def test_bad_per_particle_radii(radius, message):
    with pytest.raises(ValueError, match=message):
        kernels.detect(GOOD, GOOD + 0.1, radius)


def test_a_method_from_a_temporary_package_needs_no_other_file(tmp_path, monkeypatch, rng):
    """Issue 30: a method with a new kernel is its kernel and its method, nothing else edited.  One written into a
    temporary package and registered: ``detect`` with it matches the float64 reference (and the other methods),
    ``threads_per_block`` reaches its own block-size key (its debug buffer says which size its count ran with),
    the compile check's discovery finds its kernel's example, and the benchmark knows it is all-pairs.  The
    registry is as before afterwards."""
    import importlib

    from kernels.detect import block_sizes
    from kernels.methods import REGISTRY, registered
    from validation.bench.compile_check import cases
    from validation.bench.frames import Frame
    from validation.bench.timing import is_all_pairs, time_method, validate

    from conftest import tiny_method_package

    monkeypatch.syspath_prepend(str(tmp_path))
    tiny = importlib.import_module(tiny_method_package(tmp_path))
    before = dict(REGISTRY)
    n = 60
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.4), step=0.05)
    springs = np.array([[0, 1], [1, 2], [5, 9], [10, 40]])
    with registered(tiny.METHOD):
        res = kernels.detect(x0, x1, 0.05, method="pairs-above", exclude=springs, keep_buffers=True)
        assert_matches_reference(res, x0, x1, 0.05, springs)
        want = kernels.detect(x0, x1, 0.05, method="balanced", exclude=springs)
        np.testing.assert_array_equal(res.candidates, want.candidates)
        np.testing.assert_array_equal(res.toi, want.toi)
        assert res.buffers["pairs_above_block"] == 64 and len(res.candidates) > 0
        small = kernels.detect(x0, x1, 0.05, method="pairs-above", exclude=springs, keep_buffers=True,
                               threads_per_block=16)
        assert small.buffers["pairs_above_block"] == 16
        np.testing.assert_array_equal(small.candidates, res.candidates)
        assert block_sizes(None)["pairs_above"] == 64 and block_sizes(None, tiny.METHOD) == {
            "bounds": 128, "pairs_above": 64, "emit": 128}
        assert cases()[tiny.count_pairs_above] == tiny.METHOD.compile_examples()[tiny.count_pairs_above]
        assert is_all_pairs("pairs-above") and not is_all_pairs("spatial-hash")
        frame = Frame("folded", 40, settle=0)
        rec = time_method(frame, "pairs-above", validate(frame, False)[0], 1)
        assert rec["count_tests"] == frame.n * (frame.n - 1) / 2 and rec["candidates"] > 0
    assert REGISTRY == before and "pairs_above" not in block_sizes(None)
    with pytest.raises(ValueError, match="pairs-above"):
        kernels.detect(x0, x1, 0.05, method="pairs-above")


def test_the_registry_refuses_a_taken_name_and_a_block_key_with_another_default():
    from kernels.methods import Method, get, register

    with pytest.raises(ValueError, match="already registered"):
        register(get("balanced"))

    class Clashing(Method):
        name = "clashing"
        block_sizes = {"count": 7}

    with pytest.raises(ValueError, match="other defaults"):
        register(Clashing())
