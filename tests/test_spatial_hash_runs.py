"""The row-run spatial hash (``kernels.spatial_hash_runs``): each row of three cells one run of buckets.

Every method also runs through ``test_detect.run_all`` and the certification and scale tests (all of
``kernels.METHODS``); these tests aim at what is particular to the runs: a run that wraps past the table's end,
rows that share buckets (the row check is what keeps a pair from being counted twice), the layered walk filling
the spatial-hash-runs slots, and the host-side picture of the table that the module docstring draws.
"""

import numpy as np
import pytest

import kernels
from kernels.spatial_hash import bucket_table_size, cell_coordinate
from kernels import spatial_hash_runs
from kernels.spatial_hash_runs import RUN, reach_cell, run_bucket_of
from validation.checks import assert_matches_reference
from validation.grids import flat_grid, grid_springs

from conftest import random_motion, sparse_box
from test_tuned import across_the_scene, same_result, slots_by_owner

RUNS = ("spatial-hash-runs", "spatial-hash-runs-layers")


FACTORS = [1, 2] if kernels.IS_SIMULATOR else [spatial_hash_runs.CELL_FACTOR]


SHAPES = ([(1, True), (1, False), (2, False)] if kernels.IS_SIMULATOR
          else [(spatial_hash_runs.CELL_FACTOR, spatial_hash_runs.HALF_SHELL)])


@pytest.fixture(params=SHAPES, ids=lambda p: f"cells {p[0]}h" + (", half shell" if p[0] == 1 and p[1] else ""))
def cell_factor(request, monkeypatch):
    """The walk's three shapes: cells as wide as the reach, half the neighbourhood (five runs) and all of it (nine
    runs of three), and cells twice as wide (four runs of two).  The simulator reads ``CELL_FACTOR`` and
    ``HALF_SHELL`` at every call, so all are tested here; a GPU compiles one a process (KERNELS_RUNS_CELL_FACTOR,
    KERNELS_RUNS_HALF_SHELL), which is the one its run tests.  Returns the factor."""
    factor, half = request.param
    monkeypatch.setattr(spatial_hash_runs, "CELL_FACTOR", factor)
    monkeypatch.setattr(spatial_hash_runs, "HALF_SHELL", half)
    return factor


def host_table(got, n, factor):
    """The frame's table on the host, with the kernels' own formulas: (cells (n, 3), bucket (n,), rows), rows[i]
    the (qy, qz, buckets of the run) of each row particle i walks, for T = bucket_table_size(n)."""
    lo, hi, h = got.buffers["lo_f32"], got.buffers["hi_f32"], got.buffers["cell_size"]
    mask = bucket_table_size(n) - 1
    w = h * factor
    cells = np.array([[cell_coordinate.py_func(lo[i, a], hi[i, a], w) for a in range(3)] for i in range(n)])
    bucket = np.array([run_bucket_of.py_func(*map(int, c), mask) for c in cells])
    rows = []
    half = factor == 1 and spatial_hash_runs.HALF_SHELL
    for i, c in enumerate(cells):
        if half:  # the own row from the own cell, then the rows after it: (dy, dz) = (1, 0), (-1..1, 1)
            cx, cy, cz = map(int, c)
            walked = [(cx, cy, cz, 2)] + [(cx - 1, cy + dy, cz + dz, RUN) for dy, dz in
                                          [(1, 0), (-1, 1), (0, 1), (1, 1)]]
            rows.append([(qy, qz, [(run_bucket_of.py_func(x, qy, qz, mask) + k) & mask for k in range(length)])
                         for x, qy, qz, length in walked])
            continue
        if factor == 1:
            first, length = c - 1, RUN
        else:
            down = [int(reach_cell.py_func(lo[i, a], hi[i, a], h, w) < c[a]) for a in range(3)]
            first, length = c - down, 2
        extent = 3 if factor == 1 else 2
        rows.append([(int(first[1]) + dy, int(first[2]) + dz,
                      [(run_bucket_of.py_func(int(first[0]), int(first[1]) + dy, int(first[2]) + dz, mask) + k) & mask
                       for k in range(length)])
                     for dz in range(extent) for dy in range(extent)])
    return cells, bucket, rows


@pytest.mark.parametrize("method", RUNS)
@pytest.mark.parametrize("scene", ["sparse", "one fast", "dense", "excluded grid", "spread wide"])
def test_runs_give_the_balanced_pairs(rng, scene, method, cell_factor):
    """The balanced pass's pairs and times, and float64's set, on the scenes that stress a grid: big boxes, a
    clump with more hits than a walk caches, springs excluded, and a spread far wider than the table (many rows
    sharing buckets); sizes not a multiple of any block."""
    n = {"sparse": 43, "one fast": 61, "dense": 37, "excluded grid": 42, "spread wide": 91}[scene]
    exclude, r = None, 0.05
    if scene == "excluded grid":
        x0 = flat_grid(7, 6, spacing=0.1) + rng.normal(0, 0.01, (n, 3))
        x1 = x0 + rng.normal(0, 0.02, x0.shape)
        exclude, r = grid_springs(7, 6), 0.11
    elif scene == "spread wide":
        x0 = rng.uniform(-30, 30, (n, 3))
        k = len(x0[1::3])
        x0[1::3] = x0[::3][:k] + rng.normal(0, 0.02, (k, 3))  # close partners, so that hits exist
        x1 = x0 + rng.normal(0, 0.01, x0.shape)
    else:
        x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.05 if scene == "dense" else 0.3), step=0.02)
        if scene == "one fast":
            x1[9] = across_the_scene(x0, x1, 9, 10)
    got = kernels.detect(x0, x1, r, method=method, exclude=exclude, keep_buffers=True)
    same_result(got, kernels.detect(x0, x1, r, method="balanced", exclude=exclude))
    assert_matches_reference(got, x0, x1, r, exclude)
    assert len(got.candidates) > 0 and len(np.unique(got.candidates, axis=0)) == len(got.candidates)
    if scene == "one fast":
        assert got.buffers["big"] == 1 and np.any(got.candidates == 9)
    if scene == "dense":  # some particle needed the second walk
        assert np.bincount(got.candidates[:, 0]).max() > kernels.spatial_hash.CACHED_HITS


def test_a_run_that_wraps_past_the_tables_end(rng, cell_factor):
    """A tiny frame has a table of a few buckets, so some runs wrap from T - 1 to 0 and are read as two ranges;
    a pair whose partner sits in the wrapped part is still found, and found once."""
    for seed in range(60):
        sub = np.random.default_rng(seed)
        n = 5
        x0 = sub.uniform(0, 0.3, (n, 3))
        x1 = x0 + sub.normal(0, 0.01, x0.shape)
        got = kernels.detect(x0, x1, 0.06, method="spatial-hash-runs", keep_buffers=True)
        _, bucket, rows = host_table(got, n, cell_factor)
        # a pair whose partner's bucket is in a run of the owner's that wraps (its first bucket above its last)
        wrapped = [(i, j) for i, j in got.candidates.tolist()
                   if any(run[0] > run[-1] and bucket[j] in run for _, _, run in rows[i])]
        if wrapped:
            break
    else:
        pytest.fail("no seed gave a pair found through a wrapped run")
    same_result(got, kernels.detect(x0, x1, 0.06, method="balanced"))
    assert_matches_reference(got, x0, x1, 0.06)


def collisions_that_would_count_twice(got, n, factor):
    """Pairs (i, j) found whose partner j also lies in the run of another of the rows i walks (a row j is not
    in): without the row check the walk would take j twice.  Returns the axes in which that other row differs
    from j's ("y", "z" or "yz") for each such pair."""
    cells, bucket, rows = host_table(got, n, factor)
    kinds = set()
    for i, j in got.candidates.tolist():
        for qy, qz, run in rows[i]:
            other = (qy != cells[j, 1], qz != cells[j, 2])
            if any(other) and bucket[j] in run:
                kinds.add("yz" if all(other) else "y" if other[0] else "z")
    return kinds


@pytest.mark.parametrize("eager", [True, False] if kernels.IS_SIMULATOR else [True])
def test_rows_that_share_buckets_count_each_pair_once(monkeypatch, eager, cell_factor):
    """Rows are hashed at random, so a run's buckets also hold other rows' entries: a partner can sit in the run of
    a row it is not in.  Only the row check keeps the walk from taking it twice.  Small clumps (a table of a few
    buckets) are searched until such partners exist with the other row differing in y only and in z only (so
    each half of the check is needed), and each such frame must give the balanced pass's pairs.  Both entry tests
    (``EAGER_ENTRY``; the simulator reads the global at every call, a GPU once a process)."""
    monkeypatch.setattr(spatial_hash_runs, "EAGER_ENTRY", eager)
    seen = set()
    for seed in range(400):
        sub = np.random.default_rng(seed)
        n = int(sub.integers(6, 14))
        x0 = sub.uniform(0, 0.25, (n, 3))
        x1 = x0 + sub.normal(0, 0.01, x0.shape)
        got = kernels.detect(x0, x1, 0.05, method="spatial-hash-runs", keep_buffers=True)
        kinds = collisions_that_would_count_twice(got, n, cell_factor) - seen
        if kinds & {"y", "z"}:
            same_result(got, kernels.detect(x0, x1, 0.05, method="balanced"))
            assert len(np.unique(got.candidates, axis=0)) == len(got.candidates)
            seen |= kinds
        if {"y", "z"} <= seen:
            return
    pytest.fail(f"found partners in another row's run only for {sorted(seen)}: the scenes test too little")


@pytest.mark.parametrize("scene", ["sparse", "one fast", "dense"])
def test_the_layered_runs_fill_the_same_slots(rng, scene, cell_factor):
    """Three threads a particle over the row runs: each particle's count and offset, and inside its range the
    same pairs and times, as one thread (in the simulator, the very same slots)."""
    n = {"sparse": 43, "one fast": 61, "dense": 37}[scene]
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.05 if scene == "dense" else 0.3), step=0.02)
    if scene == "one fast":
        x1[9] = across_the_scene(x0, x1, 9, 10)
    one = kernels.detect(x0, x1, 0.05, method="spatial-hash-runs", keep_buffers=True)
    got = kernels.detect(x0, x1, 0.05, method="spatial-hash-runs-layers", keep_buffers=True)
    same_result(got, one)
    for key in ("counts", "offsets"):
        np.testing.assert_array_equal(got.buffers[key], one.buffers[key], err_msg=key)
    for key, a, b in zip(("owner", "pairs", "toi"), slots_by_owner(got.buffers), slots_by_owner(one.buffers)):
        np.testing.assert_array_equal(a, b, err_msg=key)
    if kernels.IS_SIMULATOR:
        for key in ("slot_pairs", "slot_toi"):
            np.testing.assert_array_equal(got.buffers[key], one.buffers[key], err_msg=key)


def test_a_row_of_cells_is_a_run_of_buckets():
    """The property the method rests on: cells (cx, cy, cz) and (cx + 1, cy, cz) are consecutive buckets
    modulo T, for cells near the clamp too; and two rows do not simply shift onto each other."""
    from kernels.spatial_hash import CELL_LIMIT

    mask = (1 << 10) - 1
    for cy, cz in [(0, 0), (-3, 7), (CELL_LIMIT, -CELL_LIMIT), (12345, -678)]:
        for cx in (-CELL_LIMIT, -1, 0, 5, CELL_LIMIT - 1):
            b = run_bucket_of.py_func(cx, cy, cz, mask)
            assert 0 <= b <= mask
            assert run_bucket_of.py_func(cx + 1, cy, cz, mask) == (b + 1) & mask
    firsts = {run_bucket_of.py_func(0, cy, cz, mask) for cy in range(-4, 5) for cz in range(-4, 5)}
    assert len(firsts) > 60  # the 81 rows around a cell start at (mostly) different buckets


@pytest.mark.skipif(not kernels.IS_SIMULATOR, reason="a GPU compiles the setting in once a process; the simulator "
                                                     "reads the module's global at every call")
@pytest.mark.parametrize("eager", [True, False])
def test_both_entry_tests_give_the_same_pairs(rng, monkeypatch, eager, cell_factor):
    """The entry tested with & (the default) and with the chain of "and"s (KERNELS_RUNS_EAGER_ENTRY=0, the
    measurement's other side): the same pairs, excluded springs and big boxes included."""
    monkeypatch.setattr(spatial_hash_runs, "EAGER_ENTRY", eager)
    layer = flat_grid(9, 7, spacing=0.1)
    # two sheets a few cells apart in z, crumpled: rows differ in y and in z, so both halves of the row check count
    x0 = np.vstack([layer, layer + [0.03, 0.02, 0.25]]) + rng.normal(0, 0.04, (126, 3))
    x1 = x0 + rng.normal(0, 0.02, x0.shape)
    x1[5] = across_the_scene(x0, x1, 5, 6)
    springs = grid_springs(9, 7)
    got = kernels.detect(x0, x1, 0.06, method="spatial-hash-runs", exclude=springs, keep_buffers=True)
    same_result(got, kernels.detect(x0, x1, 0.06, method="balanced", exclude=springs))
    assert got.buffers["big"] >= 1 and len(got.candidates) > 0


def test_a_switch_takes_0_or_1_only(monkeypatch):
    from kernels.backend import switch

    monkeypatch.delenv("KERNELS_TEST_SWITCH", raising=False)
    assert switch("KERNELS_TEST_SWITCH", True) is True
    for text, want in (("0", False), ("1", True)):
        monkeypatch.setenv("KERNELS_TEST_SWITCH", text)
        assert switch("KERNELS_TEST_SWITCH", True) is want
    monkeypatch.setenv("KERNELS_TEST_SWITCH", "yes")
    with pytest.raises(ValueError, match="KERNELS_TEST_SWITCH must be 0 .* or 1"):
        switch("KERNELS_TEST_SWITCH", True)


@pytest.mark.skipif(not kernels.IS_SIMULATOR, reason="a GPU compiles the clamp in; the simulator reads it at each call")
def test_cells_clamped_near_the_walk_keep_every_pair(rng, monkeypatch, cell_factor):
    """With the clamp lowered to two cells from the origin, most particles sit in clamped cells (the walk's rows
    past the clamp skipped, its x runs reaching past it): still the balanced pass's pairs, once each.  Host inputs
    never reach the real clamp (their cells stay within about 1e6), so the clamp is tested this way."""
    from kernels import spatial_hash

    monkeypatch.setattr(spatial_hash, "CELL_LIMIT", 2)
    x0 = rng.uniform(-0.6, 0.6, (120, 3))
    x1 = x0 + rng.normal(0, 0.01, x0.shape)
    got = kernels.detect(x0, x1, 0.05, method="spatial-hash-runs", keep_buffers=True)
    cell = got.buffers["cell_size"] * cell_factor
    assert np.abs(np.floor((got.buffers["lo_f32"] + got.buffers["hi_f32"]) / 2 / cell)).max() > 2  # clamped
    same_result(got, kernels.detect(x0, x1, 0.05, method="balanced"))
    assert len(got.candidates) > 0


def test_a_choice_takes_only_its_values(monkeypatch):
    from kernels.backend import choice

    monkeypatch.delenv("KERNELS_TEST_CHOICE", raising=False)
    assert choice("KERNELS_TEST_CHOICE", 1, (1, 2)) == 1
    monkeypatch.setenv("KERNELS_TEST_CHOICE", "2")
    assert choice("KERNELS_TEST_CHOICE", 1, (1, 2)) == 2
    for bad in ("3", "two", ""):
        monkeypatch.setenv("KERNELS_TEST_CHOICE", bad)
        with pytest.raises(ValueError, match="KERNELS_TEST_CHOICE must be one of 1, 2"):
            choice("KERNELS_TEST_CHOICE", 1, (1, 2))
