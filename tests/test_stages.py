"""Each pipeline stage on its own against the float64 reference, at awkward sizes."""

import numpy as np
import pytest
from numba import cuda

from kernels import reference as ref
from kernels.bounds import swept_sphere_bounds
from kernels.count import count_balanced, count_unbalanced, list_partners, work_per_thread
from kernels.inputs import blocks_for as blocks, exclusion_csr
from kernels.scan import TILE, TPB_SCAN, exclusive_scan, exclusive_scan_levels, scan_state
from kernels.workspace import Workspace
from kernels.status import new_status
from validation.checks import check_boxes

from conftest import random_motion, sparse_box


@pytest.mark.parametrize("n", [1, 2, 3, 37, 130])
def test_bounds(rng, n):
    x0, x1 = random_motion(rng, n, box=3.0, step=0.5)
    r = rng.uniform(0.01, 0.2, n)  # one radius per particle
    lo = cuda.device_array((n, 3), np.float32)
    hi = cuda.device_array((n, 3), np.float32)
    swept_sphere_bounds[blocks(n, 32), 32](cuda.to_device(x0.astype(np.float32)),
                                           cuda.to_device(x1.astype(np.float32)),
                                           cuda.to_device(r.astype(np.float32)), lo, hi, new_status())
    # rounded outward, within the derived bound of kernels.precision (validation.checks.check_boxes)
    assert len(check_boxes(lo.copy_to_host(), hi.copy_to_host(), x0.astype(np.float32), x1.astype(np.float32), r,
                           np.zeros(3))) == 0
    assert np.all(hi.copy_to_host() > lo.copy_to_host())


@pytest.mark.parametrize("n", list(range(1, 14)) + [40, 41])
@pytest.mark.parametrize("balanced", [False, True])
def test_every_pair_tested_exactly_once(n, balanced):
    partners = cuda.device_array((n, n), np.int64)
    list_partners[blocks(n, 8), 8](balanced, partners)
    p = partners.copy_to_host()
    seen = [(min(i, j), max(i, j)) for i in range(n) for j in p[i] if j >= 0]
    assert all(i != j for i, j in seen)
    assert sorted(seen) == [(i, j) for i in range(n) for j in range(i + 1, n)]  # each once, none missing
    for i in range(n):
        np.testing.assert_array_equal(p[i][p[i] >= 0], ref.partner_lists(n, balanced)[i])


@pytest.mark.parametrize("n", [2, 7, 8, 101, 102])
def test_balanced_work_is_equal(n):
    work = cuda.device_array(n, np.int64)
    work_per_thread[blocks(n, 32), 32](True, work)
    w = work.copy_to_host()
    np.testing.assert_array_equal(w, ref.tests_per_thread(n, True))
    assert w.max() - w.min() <= 1  # even n: the lower half takes the shared offset n/2
    assert w.sum() == n * (n - 1) // 2
    work_per_thread[blocks(n, 32), 32](False, work)
    assert work.copy_to_host().max() == n - 1


@pytest.mark.parametrize("n", [2, 3, 50, 129, 200])
@pytest.mark.parametrize("balanced", [False, True])
def test_counts(rng, n, balanced):
    x0, x1 = random_motion(rng, n, box=sparse_box(n), step=0.05)
    r = 0.08
    exclude = rng.integers(0, n, (n // 3, 2))
    lo, hi = ref.swept_sphere_bounds(x0, x1, r)
    off, nbr = exclusion_csr(exclude, n)
    counts = cuda.device_array(n, np.int32)
    kernel = count_balanced if balanced else count_unbalanced
    # the boxes are given in float64 so the kernel sees exactly what the reference sees
    kernel[blocks(n, 32), 32](cuda.to_device(lo), cuda.to_device(hi), cuda.to_device(off), cuda.to_device(nbr),
                              counts)
    want = ref.counts(lo, hi, balanced, exclude)
    assert want.sum() > 0
    np.testing.assert_array_equal(counts.copy_to_host(), want)


@pytest.mark.parametrize("n", [1, 2, TPB_SCAN - 1, TPB_SCAN, TPB_SCAN + 1, TILE - 1, TILE, 3 * TILE + 17,
                               TPB_SCAN * TPB_SCAN + 3])
@pytest.mark.parametrize("version", ["levels", 2, 3])
def test_scan(rng, n, version):
    values = rng.integers(0, 1000, n).astype(np.int32)
    if version == "levels":
        got = exclusive_scan_levels(cuda.to_device(values), n).copy_to_host()
    else:
        got = exclusive_scan(cuda.to_device(values), n, version=version).copy_to_host()
    np.testing.assert_array_equal(got, ref.exclusive_scan(values))


@pytest.mark.parametrize("version, lookback", [(2, None), (3, None), (3, 2)])
@pytest.mark.parametrize("resident", [2, 5])
def test_single_pass_scan_with_its_blocks_at_once(rng, monkeypatch, resident, version, lookback):
    """The look-back on many tiles with blocks resident at once (``concurrent_blocks``), as on a GPU: a tile then
    finds the one before still without its aggregate (and waits) or with its aggregate but not yet its prefix
    (and looks further back), which one block after another never shows.  v3 with a window of two (the simulator
    reads the module's LOOKBACK when it runs) also ends windows of aggregates only, and windows cut short at a
    predecessor that has not published yet."""
    from kernels import scan
    from kernels.backend import concurrent_blocks

    if lookback is not None:
        monkeypatch.setattr(scan, "LOOKBACK", lookback)
    n = 11 * TILE + 5
    values = rng.integers(0, 1000, n).astype(np.int32)
    with concurrent_blocks(resident=resident, seed=int(rng.integers(1 << 30))):
        got = exclusive_scan(cuda.to_device(values), n, version=version).copy_to_host()
    np.testing.assert_array_equal(got, ref.exclusive_scan(values))


@cuda.jit
def _scan_that_writes_zeros(values, n_values, out, tiles, ticket):
    for g in range(cuda.grid(1), n_values + 1, cuda.gridsize(1)):
        out[g] = 0


def test_the_benchmarks_scan_sweep_checks_before_it_times(monkeypatch):
    """``validation.bench.sweeps.scan_versions`` times each single-pass scan only once it matched numpy; a wrong one is
    reported with its error and no time."""
    from kernels import scan
    from validation.bench.sweeps import scan_versions

    recs = scan_versions(1, (100,))
    assert [r["version"] for r in recs] == ["v2", "v3"] and all(r["scan_us"] > 0 for r in recs)
    monkeypatch.setitem(scan.SINGLE_PASS, 3, _scan_that_writes_zeros)
    recs = scan_versions(1, (100,))
    assert "scan_us" in recs[0] and recs[1] == {"version": "v3", "frame_n": 100, "n_values": recs[0]["n_values"],
                                                "error": "differs from numpy: not timed"}


def test_exclusive_scan_refuses_an_unknown_version():
    with pytest.raises(ValueError, match="version must be one of"):
        exclusive_scan(cuda.to_device(np.ones(4, np.int32)), 4, version=1)


def test_single_pass_scan_reuses_its_state(rng):
    """The look-back state is zeroed by every call (or by the caller who says so): a workspace reused across
    sizes, and a state left dirty on purpose, still give the reference."""
    ws = Workspace()
    for n in (5 * TILE + 3, 17, 2 * TILE):
        values = rng.integers(0, 50, n).astype(np.int32)
        tiles, ticket = scan_state(ws, "offsets", n)
        tiles.copy_to_device(np.full(tiles.shape, 7 << 2 | 2, np.int64))  # a dirty prefix everywhere
        got = exclusive_scan(cuda.to_device(values), n, workspace=ws).copy_to_host()
        np.testing.assert_array_equal(got, ref.exclusive_scan(values))


@pytest.mark.parametrize("n", [1, 2, 37, 301])
def test_exclusion_table_is_each_particles_sorted_unique_partners(rng, n):
    """Duplicates (both orders), self-pairs and particles without partners, against a set per particle."""
    pairs = rng.integers(0, n, (2 * n + 3, 2))
    pairs = np.concatenate([pairs, pairs[: n // 2, ::-1], pairs[: n // 3]])
    off, nbr = exclusion_csr(pairs, n)
    want = [set() for _ in range(n)]
    for a, b in pairs.tolist():
        if a != b:
            want[a].add(b)
            want[b].add(a)
    assert off[0] == 0 and len(off) == n + 1 and np.all(np.diff(off) >= 0)
    assert off[-1] == len(nbr) if off[-1] else nbr.tolist() == [-1]  # never empty on the device
    for i in range(n):
        assert nbr[off[i]:off[i + 1]].tolist() == sorted(want[i])
