"""The Warp peers (issue 33): each set up as its best user would, and each exact against the float64 reference.

On a CPU they run on Warp's own CPU device (eager: capture needs CUDA); on a GPU on Warp's CUDA device, where the
captured frame is checked too.  Skipped where ``warp`` is not installed (the ``peers`` extra)."""

import numpy as np
import pytest

import kernels
from conftest import skip_on_cudasim
from kernels import reference
from kernels.frame import centred_float32

wp = pytest.importorskip("warp")

from validation.bench import peer_runs  # noqa: E402
from validation.bench.peers_warp import (MAX_DIM, WarpBvh, WarpHashGrid, fit_cells, grid_dims, table_cells,  # noqa: E402
                                         tight_reach)
from validation.bench.peers_warp_sort import WarpSortGrid, sort_grid_dims  # noqa: E402

DEVICE = "cpu" if kernels.IS_SIMULATOR else "cuda"


def every_peer(a, b, r, table):
    """Each peer in each of its configurations the benchmark tries (a few of the cell widths)."""
    args = (a, b, r, table.off, table.nbr)
    return ([WarpHashGrid(*args, cell_factor=f, device=DEVICE) for f in (1.0, 2.0, 6.0)]
            + [WarpHashGrid.grid128(*args, device=DEVICE), WarpBvh(*args, device=DEVICE)]
            + [WarpSortGrid(*args, cell_factor=f, device=DEVICE) for f in (0.5, 1.0, 3.0)])


def sets_of(x0, x1, r, springs):
    """(frame in float32, its exclusion table, ours, the float64 reference's candidates)."""
    _, a, b = centred_float32(x0, x1)
    table = kernels.ExclusionTable(springs, len(a))
    ours = kernels.detect(a, b, r, method="spatial-hash", exclude=table).candidates
    ref = reference.detect(a.astype(np.float64), b.astype(np.float64), r, springs)[0]
    return a, b, table, ours, ref


def spread_cloud(rng, n=400):
    """Particles over a slab 10 m wide and 0.2 m thick, in clusters of touching particles: 128 cells of the old
    query are 3 m, so its grid wraps (distant cells share a physical one); the tuned grid's dims cover it."""
    centres = rng.uniform(-5, 5, (n // 4, 3)) * [1, 1, 0.02]
    x0 = np.repeat(centres, 4, axis=0) + rng.normal(0, 0.004, (n // 4 * 4, 3))
    x1 = x0 + rng.normal(0, 0.002, x0.shape)
    springs = np.stack([np.arange(0, len(x0), 4), np.arange(1, len(x0), 4)], axis=1)
    return x0, x1, 0.004, springs


@pytest.mark.parametrize("scene", ["folded sheet", "spread cloud"])
def test_every_warp_peer_finds_the_float64_set(scene, rng):
    """Every configuration finds every float64 candidate and nothing beyond ours (the check the benchmark runs
    before it times a peer), here both the same set; a second frame on the same structure agrees too."""
    if scene == "folded sheet":
        from validation.bench.fig12 import sheet_of

        x0, x1, springs, _ = sheet_of(500)
        r = 0.004
    else:
        x0, x1, r, springs = spread_cloud(rng)
    a, b, table, ours, ref = sets_of(x0, x1, r, springs)
    assert len(ref) > 20
    for peer in every_peer(a, b, r, table):
        text = peer.config()["text"]
        for _ in range(2):
            m = peer.run()
            check = peer_runs.check_pairs(peer.pairs_host(m), ours, ref, len(a))
            assert check["ok"] and check["missed"] == 0 and check["beyond_ours"] == 0, (text, check)
        np.testing.assert_array_equal(peer.pairs_host(m), ref, err_msg=text)
        if DEVICE == "cuda":  # the captured frame, as the benchmark times it: the same set
            peer.capture(capacity=2 * m + 16)
            assert peer.replay() == m, text
            np.testing.assert_array_equal(peer.pairs_host(m), ref, err_msg=text)
    if scene == "spread cloud":
        old = WarpHashGrid.grid128(a, b, r, table.off, table.nbr, device=DEVICE)
        tuned = WarpHashGrid(a, b, r, table.off, table.nbr, device=DEVICE)
        assert old.reach / (old.first.h_max * 2) == pytest.approx(np.sqrt(3), rel=1e-5)
        assert max(tuned.dims) > 128 and 128 * old.cell_width < 10  # the old grid wraps here, the tuned one not


def test_the_grids_are_sized_from_the_frame():
    """dims = ceil(extent / cell) + 1 an axis, capped; the query 2 h_max widened by a few ulps of the magnitude;
    the sort grid widens its cell rather than exceed its table."""
    assert grid_dims([10.0, 1.0, 0.0], 0.5) == (21, 3, 1)
    assert grid_dims([1e6, 1.0, 1.0], 1.0) == (MAX_DIM, 2, 2)
    assert fit_cells((1000, 1000, 3), 1 << 20) == fit_cells((1000, 1000, 3), table_cells(1000))
    assert np.prod(fit_cells((1000, 1000, 3), 1 << 20)) <= 1 << 20 and fit_cells((9, 9, 3), 1 << 20) == (9, 9, 3)
    h, mag = 0.01, 100.0
    assert 2 * h < tight_reach(h, mag) < 2 * h + 1e-4
    assert tight_reach(h, 2 * mag) > tight_reach(h, mag)
    dims, cell = sort_grid_dims([100.0, 100.0, 100.0], 0.1, max_cells=1 << 15)
    assert np.prod(dims) <= 1 << 15 and cell > 0.1 and dims == grid_dims([100.0] * 3, cell)


def test_the_check_catches_a_missed_pair_an_extra_and_a_duplicate():
    """``check_pairs``: the peer's set must hold every float64 pair and nothing beyond ours, each pair once."""
    ref = np.array([[0, 1], [2, 3]])
    ours = np.array([[0, 1], [1, 4], [2, 3]])  # ours: the reference's and one extra within its bound
    n = 5
    assert peer_runs.check_pairs(ref, ours, ref, n)["ok"]
    assert peer_runs.check_pairs(ours, ours, ref, n)["same_as_ours"]
    assert not peer_runs.check_pairs(ref[:1], ours, ref, n)["ok"]  # missed (2, 3)
    assert not peer_runs.check_pairs(np.array([[0, 1], [2, 3], [0, 4]]), ours, ref, n)["ok"]  # beyond ours
    assert not peer_runs.check_pairs(np.array([[0, 1], [0, 1], [2, 3]]), ours, ref, n)["ok"]  # a duplicate
    assert not peer_runs.check_pairs(np.array([[1, 0], [2, 3]]), ours, ref, n)["ok"]  # i > j
    assert not peer_runs.check_pairs(ref, ours, None, n)["ok"]  # no reference: ours is the whole set to find


def test_a_peer_record_names_its_configuration_and_its_sweep():
    """The benchmark's record of a grid peer: its configuration (dims, cell width, query radius), the cell widths
    swept and the one kept (the fastest), and the check; a graph on Warp's CPU device is refused, said."""
    from validation.bench.frames import Frame
    from validation.bench.timing import run_peer

    frame = Frame("folded", 60, settle=2)
    for name in ("warp", "warp-sort"):
        rec = run_peer(name, frame, 0, 1)
        cfg = rec["config"]
        assert rec["agrees"] and rec["peer"] == name and rec["output"].startswith("candidate pairs")
        assert {"dims", "cell_width", "query_radius", "cell_factors_swept", "cell_factor_chosen"} <= set(cfg)
        assert cfg["cell_factors_swept"] == list(peer_runs.cell_factors(name))
        times = cfg["ms_by_cell_factor"]
        assert times[f"{cfg['cell_factor_chosen']:g}"] == min(times.values()) == rec["device_ms"]
    assert "sort" in WarpSortGrid.name and run_peer("warp-grid128", frame, 0, 1)["config"]["dims"] == [128] * 3
    with pytest.raises(ValueError, match="unknown Warp peer"):
        peer_runs.kind_of("warp-octree")
    if DEVICE == "cpu":
        with pytest.raises(RuntimeError, match="needs a GPU"):
            run_peer("warp-sort+graph", frame, 0, 1)


@skip_on_cudasim
def test_a_captured_peer_refuses_a_frame_its_query_was_not_fixed_for():
    """The query radius is fixed ahead at capture; a frame whose boxes outgrew it is refused, not answered short."""
    from validation.bench.fig12 import sheet_of

    x0, x1, springs, _ = sheet_of(300)
    a, b, table, _, _ = sets_of(x0, x1, 0.004, springs)
    for peer in (WarpHashGrid(a, b, 0.004, table.off, table.nbr), WarpSortGrid(a, b, 0.004, table.off, table.nbr)):
        peer.capture(capacity=2 * peer.run())
        peer.replay()
        wp.copy(peer.x1, wp.array(b + 0.01, dtype=wp.vec3, device="cuda"))  # each particle moves farther
        with pytest.raises(RuntimeError, match="outgrew"):
            peer.replay()
