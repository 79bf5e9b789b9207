"""The performance work: tiled count pass, spatial hash, device arrays in and out, the roofline harness.

Every method also runs through ``test_detect.run_all`` (all of ``kernels.METHODS``);
these tests aim at what is particular to each new piece.
"""

import numpy as np
import pytest
from numba import cuda

import kernels
from kernels import reference
from kernels.roofline import TPB_PEAK, aabb_test_peak, peak_hits_reference
from kernels.spatial_hash import CELL_LIMIT, bucket_table_size
from validation.checks import assert_matches_reference
from validation.grids import flat_grid, grid_springs

from conftest import random_motion, sparse_box


def same_result(a, b):
    np.testing.assert_array_equal(a.candidates, b.candidates)
    np.testing.assert_array_equal(a.pairs, b.pairs)
    np.testing.assert_array_equal(a.toi, b.toi)


@pytest.mark.parametrize("n, tpb", [(5, 4), (31, 8), (64, 32), (65, 32), (100, 7)])
def test_tiled_partners_across_tile_edges(rng, n, tpb):
    """Packed clouds, so that hits fall in the first, middle and last tile of many blocks."""
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.25), step=0.03)
    got = kernels.detect(x0, x1, 0.05, method="balanced-tiled", threads_per_block=tpb)
    assert_matches_reference(got, x0, x1, 0.05)
    same_result(got, kernels.detect(x0, x1, 0.05, method="balanced"))
    assert len(got.candidates) > 0


def test_tiled_exclusion(rng):
    nx, ny = 7, 6
    x0 = flat_grid(nx, ny, spacing=0.1) + rng.normal(0, 0.01, (nx * ny, 3))
    x1 = x0 + rng.normal(0, 0.02, x0.shape)
    springs = grid_springs(nx, ny)
    got = kernels.detect(x0, x1, 0.06, method="balanced-tiled", exclude=springs, threads_per_block=16)
    assert_matches_reference(got, x0, x1, 0.06, springs)


def across_the_scene(x0, x1, fast, partner):
    """The end of particle ``fast``'s crossing of the scene, (3, -2, 1) in one step, with ``partner`` set at rest
    halfway along its path, so that the fast particle meets someone whatever the seed (a sparse cloud alone left
    it without a partner for some seeds, seed 85 among them)."""
    end = x0[fast] + [3.0, -2.0, 1.0]
    x0[partner] = x1[partner] = 0.5 * (x0[fast] + end)
    return end


def test_spatial_hash_one_fast_particle_goes_to_the_big_list(rng):
    """A particle whose box spans the scene is tested against everyone directly; the cell stays the bulk's."""
    n = 60
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=0.02)
    far = across_the_scene(x0, x1, 7, 8)
    calm = kernels.detect(x0, x1, 0.05, method="spatial-hash", keep_buffers=True)
    x1[7] = far  # without the big list, the cells would become scene-sized
    got = kernels.detect(x0, x1, 0.05, method="spatial-hash", keep_buffers=True)
    assert_matches_reference(got, x0, x1, 0.05)
    same_result(got, kernels.detect(x0, x1, 0.05, method="balanced"))
    assert np.any(got.candidates == 7)
    assert got.buffers["big"] == 1 and calm.buffers["big"] == 0
    assert got.buffers["cell_size"] <= 1.5 * calm.buffers["cell_size"]  # the walk's cost does not grow


def test_spatial_hash_many_big_boxes_meet_each_other(rng):
    """Several fast particles crossing the scene: big-big pairs are found once, by the lower index."""
    n = 50
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=0.02)
    fast = [3, 17, 18, 40]
    direction = rng.normal(0, 1.0, (len(fast), 3))
    # at least 3 units along some axis: more than eight times the bulk's box side, so all four are big
    x1[fast] = x0[fast] + 3.0 * direction / np.abs(direction).max(axis=1, keepdims=True)
    x1[18] = x0[17] + (x1[17] - x0[17]) + 0.01  # 17 and 18 travel side by side: a big-big contact
    x0[18] = x0[17] + 0.01
    got = kernels.detect(x0, x1, 0.05, method="spatial-hash", keep_buffers=True)
    assert got.buffers["big"] == 4
    assert [17, 18] in got.pairs.tolist()
    assert_matches_reference(got, x0, x1, 0.05)
    same_result(got, kernels.detect(x0, x1, 0.05, method="balanced"))


def test_spatial_hash_counters_are_reset_inside_the_frame(rng):
    """A frame cut short leaves its counters wherever it stopped; the next frame must not inherit them."""
    n = 70
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=0.03)
    ws = kernels.Workspace()
    want = kernels.detect(x0, x1, 0.05, method="spatial-hash", workspace=ws)
    for name in ("hash_counters", "hash_bin_count"):  # what an aborted frame would leave behind
        buf = ws.array(name, 2 if name == "hash_counters" else 256, np.int32)
        buf.copy_to_device(np.full(buf.shape, 5, np.int32))
    same_result(kernels.detect(x0, x1, 0.05, method="spatial-hash", workspace=ws), want)


def test_spatial_hash_clamped_cells(rng):
    """Boxes far smaller than the coordinates (cell index beyond 2^30): clamped cells, same answer."""
    k = 12
    centres = np.stack([rng.choice([-1.0, 1.0], k) * 2.0e4, rng.uniform(-1, 1, k), rng.uniform(-1, 1, k)], 1)
    x0 = np.repeat(centres, 2, axis=0)  # each point twice: those pairs must be found
    radius = 1e-6
    assert np.abs(x0).max() / (4 * radius) > CELL_LIMIT
    got = kernels.detect(x0, x0.copy(), radius, method="spatial-hash")
    twins = {(2 * a, 2 * a + 1) for a in range(k)}
    assert twins <= set(map(tuple, got.pairs.tolist()))
    same_result(got, kernels.detect(x0, x0.copy(), radius, method="balanced"))


def test_spatial_hash_bucket_collisions(rng):
    """Far more cells than buckets' worth of spread: many cells share a bucket; no pair twice."""
    n = 90
    x0 = rng.uniform(-30, 30, (n, 3))
    x0[1::3] = x0[::3] + rng.normal(0, 0.02, (n // 3, 3))  # close partners so that hits exist
    x1 = x0 + rng.normal(0, 0.01, x0.shape)
    assert bucket_table_size(n) < 1000
    got = kernels.detect(x0, x1, 0.05, method="spatial-hash")
    assert_matches_reference(got, x0, x1, 0.05)
    assert len(np.unique(got.candidates, axis=0)) == len(got.candidates) > 0


def close_result(got, host, x0, x1, radius):
    """Device inputs are used as given (origin zero), host inputs centred on their robust centre: different
    roundings, so each is checked against float64 within its own bounds rather than against the other."""
    assert_matches_reference(got, x0, x1, radius, origin=np.zeros(3))
    assert_matches_reference(host, x0, x1, radius)


def test_device_inputs_and_outputs(rng):
    n = 70
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.4), step=0.05)
    x0, x1 = x0.astype(np.float32), x1.astype(np.float32)  # near the origin: no centring needed
    host = kernels.detect(x0, x1, 0.05)
    d_x0, d_x1 = cuda.to_device(x0), cuda.to_device(x1)
    ws = kernels.Workspace()
    for method in kernels.METHODS:
        got = kernels.detect(d_x0, d_x1, 0.05, method=method, workspace=ws)
        close_result(got, host, x0, x1, 0.05)
        dev = kernels.detect(d_x0, d_x1, 0.05, method=method, output="device", workspace=ws)
        assert isinstance(dev, kernels.DeviceDetectResult) and dev.m == len(got.candidates)
        close_result(dev.to_host(), host, x0, x1, 0.05)
    radii = cuda.to_device(np.full(n, 0.05, np.float32))
    close_result(kernels.detect(d_x0, d_x1, radii, method="spatial-hash"), host, x0, x1, 0.05)


def test_workspace_reuse_across_sizes(rng):
    ws = kernels.Workspace()
    for n in (80, 23, 80, 2):
        x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.4), step=0.05)
        for method in ("balanced-tiled", "spatial-hash"):
            got = kernels.detect(x0, x1, 0.05, method=method, workspace=ws)
            fresh = kernels.detect(x0, x1, 0.05, method=method)
            same_result(got, fresh)
            assert_matches_reference(got, x0, x1, 0.05)


def test_hierarchy_device_output(rng):
    nx, ny = 9, 7
    x0 = flat_grid(nx, ny, spacing=0.1)
    x0[: nx * 3, 2] += 0.03  # a fold: the first rows hover over the sheet
    x0[: nx * 3, :2] = x0[nx * 3: nx * 6, :2]
    x1 = x0 + rng.normal(0, 0.005, x0.shape)
    springs = grid_springs(nx, ny)
    host = kernels.detect(x0, x1, 0.04, method="balanced", exclude=springs)
    dev = kernels.detect(x0, x1, 0.04, method="hierarchy", exclude=springs, grid=(nx, ny), output="device")
    same_result(dev.to_host(), host)
    assert len(host.candidates) > 0


@pytest.mark.parametrize("bad, message", [
    (lambda a: cuda.to_device(a.astype(np.float64)), "float32"),
    (lambda a: cuda.to_device(a[:, :2].copy()), "shape"),
])
def test_bad_device_input(bad, message):
    a = np.random.default_rng(0).uniform(-1, 1, (10, 3)).astype(np.float32)
    with pytest.raises(ValueError, match=message):
        kernels.detect(bad(a), cuda.to_device(a), 0.1)


def test_bad_output_and_device_radius_with_host_points():
    a = np.random.default_rng(1).uniform(-1, 1, (10, 3))
    with pytest.raises(ValueError, match="output"):
        kernels.detect(a, a, 0.1, output="gpu")
    with pytest.raises(ValueError, match="device arrays x0 and x1"):
        kernels.detect(a, a, cuda.to_device(np.full(10, 0.1, np.float32)))


def test_roofline_kernel_counts_what_numpy_counts(rng):
    threads = TPB_PEAK + 37  # not a multiple of the block
    lo = rng.uniform(-1, 1, (threads, 3))
    boxes = np.concatenate([lo, lo + rng.uniform(0.1, 0.5, (threads, 3))], axis=1).astype(np.float32)
    rounds = 7
    hits = cuda.to_device(np.full(threads, -1, np.int64))
    aabb_test_peak[(threads + TPB_PEAK - 1) // TPB_PEAK, TPB_PEAK](cuda.to_device(boxes), rounds, hits)
    got = hits.copy_to_host()
    want = peak_hits_reference(boxes, rounds)
    np.testing.assert_array_equal(got, want)
    assert 0 < want.sum() < 4 * rounds * threads  # some tests hit and some miss


def test_reference_agrees_on_spatial_hash_scene_with_exclusions(rng):
    """A crumpled sheet with springs excluded: the cloth case the spatial hash is for."""
    nx, ny = 11, 9
    x0 = flat_grid(nx, ny, spacing=0.1)
    x0[:, 2] = 0.05 * np.sin(7 * x0[:, 0]) * np.cos(5 * x0[:, 1])
    x0[: nx * 4, :2] = x0[nx * 4: nx * 8, :2] + 0.02
    x0[: nx * 4, 2] += 0.06
    x1 = x0 + rng.normal(0, 0.01, x0.shape)
    springs = grid_springs(nx, ny)
    got = kernels.detect(x0, x1, 0.04, method="spatial-hash", exclude=springs)
    cand, pairs, toi = reference.detect(x0, x1, 0.04, springs)
    assert len(pairs) > 0
    assert_matches_reference(got, x0, x1, 0.04, springs)


def test_warp_peer_matches_spatial_hash():
    """The Warp HashGrid peer, where warp is installed (the GPU runs carry it): on Warp's CUDA device where
    there is a GPU (the device the benchmark times it on), else on Warp's CPU device."""
    pytest.importorskip("warp")
    from kernels.frame import centred_float32
    from validation.bench.fig12 import sheet_of
    from validation.bench.peers_warp import WarpBvh, WarpHashGrid

    x0, x1, springs, _ = sheet_of(300)
    _, a, b = centred_float32(x0, x1)
    table = kernels.ExclusionTable(springs, len(a))
    ours = kernels.detect(a, b, 0.004, method="spatial-hash", exclude=table)
    device = "cpu" if kernels.IS_SIMULATOR else "cuda"
    for peer in (WarpHashGrid, WarpBvh):
        grid = peer(a, b, 0.004, table.off, table.nbr, device=device)
        m = grid.run()
        got = grid.pairs.numpy()[:m]
        np.testing.assert_array_equal(got[np.lexsort((got[:, 1], got[:, 0]))], ours.candidates, err_msg=peer.__name__)
        assert m > 0
        if device == "cuda":  # the captured frame, measured as DetectGraph is: the same pairs
            grid.capture(capacity=2 * m)
            assert grid.replay() == m
            got = grid.pairs.numpy()[:m]
            np.testing.assert_array_equal(got[np.lexsort((got[:, 1], got[:, 0]))], ours.candidates)


@pytest.mark.parametrize("n, tpb", [(2, 4), (7, 4), (64, 16), (65, 16), (97, 8), (130, 32)])
def test_count_versions_against_the_reference(rng, n, tpb):
    """Every version of pass 1 (kernels.count_tiled.COUNT_VERSIONS) gives the float64 reference's balanced counts."""
    from kernels.count_tiled import COUNT_VERSIONS, launch_count_version

    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=0.04)
    springs = rng.integers(0, n, (n // 3, 2))
    res = kernels.detect(x0, x1, 0.05, exclude=springs, keep_buffers=True)
    lo, hi = res.buffers["lo_f32"], res.buffers["hi_f32"]
    table = kernels.ExclusionTable(springs, n)
    want = res.buffers["counts"]
    np.testing.assert_array_equal(want, reference.counts(lo.astype(np.float64), hi.astype(np.float64), True, springs))
    for version in COUNT_VERSIONS:
        d_counts = cuda.to_device(np.full(n, -1, np.int32))  # poisoned: every entry must be written
        launch_count_version(version, cuda.to_device(lo), cuda.to_device(hi), table.d_off, table.d_nbr, d_counts, tpb)
        np.testing.assert_array_equal(d_counts.copy_to_host(), want, err_msg=version)
    assert n < 10 or want.sum() > 0


def test_v5_and_the_hash_walk_spend_few_instructions_on_loading_a_partner():
    """v5's point, checked on the PTX itself (compiled for sm_90 without a GPU, in a fresh interpreter):
    the six loads of a tile partner share one address, where v4 wraps every signed index in 64 bits; the
    spatial hash's walk reads each bucket entry through unsigned indices too (signed ones: 3 wraps, 34
    instructions before the entry's first box test), and the row-run walk issues an entry's loads together."""
    from validation.bench.ptx_inner_loop import counts_from_a_fresh_interpreter

    counts, _ = counts_from_a_fresh_interpreter(timeout_s=240)
    assert counts["v4"]["shared_loads"] == counts["v5"]["shared_loads"] == 6
    assert counts["v5"]["instructions"] * 2 < counts["v4"]["instructions"]
    assert counts["v5"]["wide"] <= 4 < counts["v4"]["wide"]
    assert 12 < counts["roofline_per_test"] < 30
    walk = counts["walk"]
    assert walk["global_loads"] >= 5 and walk["sign_wraps"] == 0 and walk["instructions"] <= 28, walk
    # spatial-hash's "and" chain waits on each load before issuing the next; the row-run walk's & issues an
    # entry's id, row and six box sides together
    runs = counts["walk_runs"]
    assert walk["loads_before_branch"] == 1 and runs["loads_before_branch"] >= 9, (walk, runs)
    assert runs["sign_wraps"] == 0 and runs["instructions"] <= 28, runs


def test_spatial_hash_particles_with_more_hits_than_the_walk_remembers(rng):
    """A clump of 40 particles in one place: the first ones own over 16 pairs each, more than the fused walk
    caches, so they walk again to write; the slots still match the paper's passes."""
    from kernels.spatial_hash import CACHED_HITS

    clump = rng.normal(0, 0.01, (40, 3))
    rest, rest1 = random_motion(rng, 30, box=sparse_box(30, per_50=0.3), step=0.02)
    x0 = np.vstack([clump, rest + 1.0])
    x1 = np.vstack([clump + rng.normal(0, 0.005, clump.shape), rest1 + 1.0])
    got = kernels.detect(x0, x1, 0.05, method="spatial-hash", keep_buffers=True)
    assert got.buffers["counts"].max() > CACHED_HITS
    same_result(got, kernels.detect(x0, x1, 0.05, method="balanced"))
    assert_matches_reference(got, x0, x1, 0.05)


@pytest.mark.parametrize("method", ["balanced-direct", "spatial-hash"])
def test_eager_frames_grow_their_capacity(rng, method):
    """Eager frames of fixed-capacity methods write into the workspace's capacity; one that overflows is run
    again with room to spare, never returned short."""
    n = 90
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=0.05)
    ws = kernels.Workspace()
    ws.capacity = 3
    got = kernels.detect(x0, x1, 0.05, method=method, workspace=ws)
    assert len(got.candidates) > 3 and ws.capacity >= len(got.candidates)
    same_result(got, kernels.detect(x0, x1, 0.05, method="balanced"))


@pytest.mark.parametrize("method", ["spatial-hash-layers", "spatial-hash-rows"])
@pytest.mark.parametrize("scene", ["sparse", "one fast", "dense", "excluded grid"])
def test_split_walks_fill_the_same_slots(rng, scene, method):
    """Three threads a particle (one per layer of cells) or nine (one per row): the same pairs in the same slot
    ranges as the one-thread walk (each particle's count and offset, and inside its range the same pairs and
    times), including big boxes (the last thread's), particles with more hits than a walk caches (written by a
    second walk of their part) and exclusions; sizes not a multiple of the block's particles.  Inside a range
    the order follows the counting sort, whose atomics a GPU runs in no fixed order, so the test sorts each
    range; in the simulator the two walks fill the very same slots, which it checks too."""
    n = {"sparse": 43, "one fast": 61, "dense": 37, "excluded grid": 42}[scene]
    exclude = None
    if scene == "excluded grid":
        x0 = flat_grid(7, 6, spacing=0.1) + rng.normal(0, 0.01, (n, 3))
        x1 = x0 + rng.normal(0, 0.02, x0.shape)
        exclude, r = grid_springs(7, 6), 0.11  # contact at 0.22: the particles two apart, unless excluded
    else:
        x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.05 if scene == "dense" else 0.3), step=0.02)
        r = 0.05
        if scene == "one fast":
            x1[9] = across_the_scene(x0, x1, 9, 10)
    one = kernels.detect(x0, x1, r, method="spatial-hash", exclude=exclude, keep_buffers=True)
    got = kernels.detect(x0, x1, r, method=method, exclude=exclude, keep_buffers=True)
    same_result(got, one)
    for key in ("counts", "offsets"):  # each particle's slot range
        np.testing.assert_array_equal(got.buffers[key], one.buffers[key], err_msg=key)
    for key, a, b in zip(("owner", "pairs", "toi"), slots_by_owner(got.buffers), slots_by_owner(one.buffers)):
        np.testing.assert_array_equal(a, b, err_msg=key)
    if kernels.IS_SIMULATOR:  # one order of atomics: slot for slot
        for key in ("slot_pairs", "slot_toi"):
            np.testing.assert_array_equal(got.buffers[key], one.buffers[key], err_msg=key)
    assert_matches_reference(got, x0, x1, r, exclude)
    assert len(got.candidates) > 0
    if scene == "one fast":
        assert got.buffers["big"] == 1 and np.any(got.candidates == 9)
    if scene == "dense":  # some particle needed the second walk
        assert np.bincount(got.candidates[:, 0]).max() > kernels.spatial_hash.CACHED_HITS


def slots_by_owner(buffers):
    """(owner, pairs, toi) of every slot, each particle's range sorted by pair: what a walk promises whatever
    order its counting sort's atomics ran in."""
    counts = buffers["counts"]
    owner = np.repeat(np.arange(len(counts)), counts)
    pairs, toi = buffers["slot_pairs"][:len(owner)], buffers["slot_toi"][:len(owner)]
    order = np.lexsort((pairs[:, 1], pairs[:, 0], owner))
    return owner[order], pairs[order], toi[order]


def test_the_slot_range_check_sees_a_pair_moved_to_another_owner():
    """``slots_by_owner`` must tell two fillings apart that hold the same pairs in other particles' ranges."""
    one = {"counts": np.array([2, 1]), "slot_pairs": np.array([[0, 1], [0, 2], [1, 2]]), "slot_toi": np.zeros(3)}
    shuffled = {**one, "slot_pairs": one["slot_pairs"][[1, 0, 2]]}
    moved = {**one, "counts": np.array([1, 2])}
    assert all(np.array_equal(a, b) for a, b in zip(slots_by_owner(one), slots_by_owner(shuffled)))
    assert not all(np.array_equal(a, b) for a, b in zip(slots_by_owner(one), slots_by_owner(moved)))


@pytest.mark.skipif(not kernels.IS_SIMULATOR, reason="the simulator's own launch shapes are what it replaces")
@pytest.mark.parametrize("scene, concurrent", [("sparse", False), ("one fast", False), ("excluded grid", False),
                                               ("one fast", True), ("excluded grid", True)])
def test_the_spatial_hash_frame_at_the_gpus_launch_shapes(rng, monkeypatch, scene, concurrent):
    """The simulator launches the frame in small blocks (32 threads, a 64-long scan tile, one bucket a particle,
    grid-stride kernels in one block); a GPU launches 128 and 192 threads a block, a 256 x 8 scan tile, two buckets
    a particle and the grid-stride kernels across many blocks; the row walk 288 (the row-run walks 128 and 192).  The walks at the GPU's shapes must
    still give the balanced pass's pairs and times, on 150 particles: two walk blocks, three layer blocks and five
    row blocks, so the tiles' look-back runs between blocks, and with ``concurrent`` those blocks run at once
    (``concurrent_blocks``), so a block really waits for the one before and reads its partial totals."""
    import contextlib

    from kernels import scan
    from kernels.backend import concurrent_blocks
    from kernels import spatial_hash as sh
    from kernels.inputs import blocks_for
    from kernels.methods import base
    from kernels.methods import spatial_hash as method_sh
    from kernels.methods import spatial_hash_layers as method_layers
    from kernels.methods import spatial_hash_rows as method_rows
    from kernels import spatial_hash_runs as runs
    from kernels.methods import spatial_hash_runs as method_runs
    from kernels.methods import spatial_hash_runs_layers as method_runs_layers

    for module, name, value in [(sh, "TPB_HASH", 128), (method_sh, "TPB_HASH", 128), (sh, "TPB_WALK", 128),
                                (method_sh, "TPB_WALK", 128), (sh, "TPB_LAYERS", 192), (method_layers, "TPB_LAYERS", 192),
                                (sh, "TPB_ROWS", 288), (method_rows, "TPB_ROWS", 288), (runs, "TPB_RUNS", 128),
                                (method_runs, "TPB_RUNS", 128), (runs, "TPB_RUNS_LAYERS", 192),
                                (method_runs_layers, "TPB_RUNS_LAYERS", 192),
                                (sh, "BUCKETS_PER_PARTICLE", 2), (scan, "TPB_SCAN", 256), (scan, "ITEMS_PER_THREAD", 8),
                                (scan, "TILE", 256 * 8)]:
        monkeypatch.setattr(module, name, value)
    monkeypatch.setattr(method_sh, "stride_launch",
                        lambda kernel, items, tpb, stream, *args: kernel[blocks_for(items, tpb), tpb, stream](*args))
    launched = []
    launch = base.Frame.launch

    def recording_launch(self, kernel, threads, tpb, *args, **kw):
        launched.append((kernel.py_func.__name__, blocks_for(threads, tpb), tpb))
        return launch(self, kernel, threads, tpb, *args, **kw)

    monkeypatch.setattr(base.Frame, "launch", recording_launch)
    n, exclude, r = 150, None, 0.05
    if scene == "excluded grid":
        x0 = flat_grid(15, 10, spacing=0.1) + rng.normal(0, 0.01, (n, 3))
        x1 = x0 + rng.normal(0, 0.02, x0.shape)
        exclude, r = grid_springs(15, 10), 0.11
    else:
        x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=0.02)
        if scene == "one fast":
            x1[9] = across_the_scene(x0, x1, 9, 10)
    want = kernels.detect(x0, x1, r, method="balanced", exclude=exclude)
    for method in ("spatial-hash", "spatial-hash-layers", "spatial-hash-rows", "spatial-hash-runs",
                   "spatial-hash-runs-layers"):
        with concurrent_blocks(resident=2, seed=rng.integers(1 << 30)) if concurrent else contextlib.nullcontext():
            got = kernels.detect(x0, x1, r, method=method, exclude=exclude)
        same_result(got, want)
        assert_matches_reference(got, x0, x1, r, exclude)
    assert ("walk_scan_emit", 2, 128) in launched and ("walk_scan_emit_layers", 3, 192) in launched
    assert ("walk_scan_emit_rows", 5, 288) in launched
    assert ("walk_scan_emit_runs", 2, 128) in launched and ("walk_scan_emit_runs_layers", 3, 192) in launched
    assert len(want.candidates) > 0


def test_the_prose_counts_as_many_versions_as_the_code_has():
    """The versions tables of ``kernels/scan.py`` and ``kernels/count_tiled.py`` have a row per version the code has
    (``SINGLE_PASS`` plus the three-phase scan; ``COUNT_VERSIONS``), and the counts said in words (the scan's
    docstring, lesson 12's, the README's lesson table) are those numbers."""
    import re
    from pathlib import Path

    from kernels import count_tiled, scan

    root = Path(__file__).resolve().parents[1]
    words = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight", 9: "nine"}

    def rows(doc):  # the first column of the table's body: between its second and third rules
        rules = [k for k, line in enumerate(doc.splitlines()) if line.startswith("====")]
        body = doc.splitlines()[rules[1] + 1:rules[2]]
        return [line.split()[0] for line in body if re.match(r"v\d+\s", line)]

    scans = ["v1"] + [f"v{v}" for v in scan.SINGLE_PASS]
    assert rows(scan.__doc__) == scans
    assert f"{words[len(scans)].capitalize()} versions, the same output" in scan.__doc__
    assert rows(count_tiled.__doc__) == list(count_tiled.COUNT_VERSIONS)
    lesson = (root / "lessons" / "12_count_versions.py").read_text()
    assert f"* {words[len(count_tiled.COUNT_VERSIONS)]} versions of the same pass side by side" in lesson
    span = f"v1-{count_tiled.COUNT_VERSIONS[-1]}"
    assert f"({span}, ``kernels/count_tiled.py``)" in lesson
    assert f"`12_count_versions.py` | the count pass against its roofline; {span} side by side" in (
        root / "README.md").read_text()
