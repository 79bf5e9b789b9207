"""The captured frame (``kernels.frame_graph``) and the emit passes' status flags it relies on.

In the simulator ``DetectGraph`` launches its stages eagerly (no graphs there), so these
tests check the fixed-capacity pipeline, the overflow regrowth and the flags; the capture
itself is checked on a GPU only.
"""

import numpy as np
import pytest
from numba import cuda

import kernels
from kernels.emit import emit_direct, emit_paper
from kernels.status import STATUS_MISMATCH, STATUS_OVERFLOW, STATUS_TOTAL, new_status, raise_on_bad_status
from kernels.capture import Captured
from kernels.frame import OriginTracker
from kernels.frame_graph import GRAPH_METHODS, DetectGraph
from kernels.inputs import blocks_for

from validation.checks import assert_matches_reference

from conftest import fake_graph_capture, random_motion, skip_on_cudasim, sparse_box


def device_frame(rng, n, step=0.04):
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=step)
    return x0.astype(np.float32), x1.astype(np.float32)


def detect_on_device(x0, x1, radius, method, exclude=None):
    """What DetectGraph on device inputs must match: detect on the same float32 device inputs (used as given)."""
    return kernels.detect(cuda.to_device(x0), cuda.to_device(x1), radius, method=method, exclude=exclude,
                          output="device").to_host()


def detect_like(got, x0, x1, radius, method, exclude=None):
    """What DetectGraph on host inputs must match: detect on the same inputs, centred on the origin the graph used."""
    return kernels.detect(x0, x1, radius, method=method, exclude=exclude, origin=got.origin)


def assert_same(got, want):
    np.testing.assert_array_equal(got.candidates, want.candidates)
    np.testing.assert_array_equal(got.pairs, want.pairs)
    np.testing.assert_array_equal(got.toi, want.toi)


@pytest.mark.parametrize("method", GRAPH_METHODS)
def test_graph_frames_match_detect_and_grow_past_the_capacity(rng, method):
    n = int(rng.integers(70, 140)) | 1  # odd, and not a multiple of any block size
    radius = rng.uniform(0.04, 0.06, n).astype(np.float32)
    springs = np.stack([np.arange(0, n - 1, 3), np.arange(1, n, 3)], 1)
    graph = DetectGraph(n, radius, method, exclude=springs, capacity=3)  # far too small: must grow
    tracker = OriginTracker()  # the graph's rule for host inputs, followed here on its own
    for frame in range(2):
        x0, x1 = device_frame(rng, n)
        got = graph.run(x0, x1)
        want = detect_like(got, x0, x1, radius, "balanced", springs)
        assert len(want.candidates) > 3 * (frame + 1), "the frame must overflow the first capacity"
        assert got.m == len(want.candidates)
        assert_same(got.to_host(), want)
        assert_matches_reference(got.to_host(), x0, x1, radius, springs, origin=tracker(np.float64(x0), np.float64(x1)))
    assert graph.capacity >= len(want.candidates)


def test_graph_reruns_on_its_own_buffers_and_takes_device_inputs(rng):
    n = 101
    x0, x1 = device_frame(rng, n)
    graph = DetectGraph(n, 0.05, "spatial-hash")
    first = graph.run(cuda.to_device(x0), cuda.to_device(x1)).to_host()
    assert_same(first, detect_on_device(x0, x1, 0.05, "spatial-hash"))
    np.testing.assert_array_equal(first.origin, np.zeros(3))  # device inputs are used as given
    # a simulation loop writes the next positions straight into the graph's inputs
    x2 = (x1 + rng.normal(0, 0.03, x1.shape)).astype(np.float32)
    graph.x0.copy_to_device(x1)
    graph.x1.copy_to_device(x2)
    assert_same(graph.run().to_host(), detect_on_device(x1, x2, 0.05, "spatial-hash"))


def test_graph_rejects_what_it_cannot_capture(rng):
    with pytest.raises(ValueError, match="captures only"):
        DetectGraph(10, 0.1, "balanced")  # the paper's emit needs m threads: a host decision
    with pytest.raises(ValueError, match="captures only"):
        DetectGraph(10, 0.1, "hierarchy")
    with pytest.raises(ValueError, match="n must be"):
        DetectGraph(1, 0.1)
    with pytest.raises(ValueError, match="capacity"):
        DetectGraph(10, 0.1, capacity=0)
    with pytest.raises(ValueError, match="prepared for"):
        DetectGraph(10, 0.1, exclude=kernels.ExclusionTable([[0, 1]], 11))
    graph = DetectGraph(10, 0.1)
    with pytest.raises(ValueError, match=r"shape \(10, 3\)"):
        graph.run(np.zeros((9, 3)), np.zeros((9, 3)))
    with pytest.raises(ValueError, match="NaN or inf"):
        graph.run(np.full((10, 3), np.nan), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="x0 is a device array but x1 is a host array"):
        graph.run(cuda.to_device(np.zeros((10, 3), np.float32)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="both x0 and x1"):
        graph.run(np.zeros((10, 3)))


@pytest.mark.parametrize("offset", [1e4, 1e5])
def test_graph_centres_host_inputs_like_detect(rng, offset):
    """Host arrays far from the origin: the graph centres them (as detect does), so nothing is missed or invented
    beyond each pair's own bound, and the origin is kept for the next frame of the same bulk."""
    n = 121
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.3), step=0.04)
    graph = DetectGraph(n, 0.05, "spatial-hash")
    got = graph.run(x0 + offset, x1 + offset).to_host()
    cmp = assert_matches_reference(got, x0 + offset, x1 + offset, 0.05)
    assert np.abs(got.origin - offset).max() < 1.0 and cmp.n_candidates > 0
    assert_same(got, kernels.detect(x0 + offset, x1 + offset, 0.05, origin=got.origin))  # the same floats
    again = graph.run(x0 + offset + 0.01, x1 + offset + 0.01)
    np.testing.assert_array_equal(again.origin, got.origin)


# --- the flags every emit pass shares -------------------------------------------------------------

def _emit_with(offsets, capacity, lo, hi, x0, x1, radius, emit="direct"):
    """Run one emit pass (``emit_direct``, or ``emit_paper`` over ``offsets[n]`` slots) on given stage buffers."""
    n = lo.shape[0]
    status = new_status()
    pairs = cuda.to_device(np.full((capacity, 2), -7, np.int64))
    toi = cuda.to_device(np.full(capacity, -7.0, np.float32))
    off, nbr = kernels.ExclusionTable([], n).d_off, kernels.ExclusionTable([], n).d_nbr
    args = (cuda.to_device(lo), cuda.to_device(hi), cuda.to_device(x0), cuda.to_device(x1), cuda.to_device(radius),
            off, nbr, cuda.to_device(offsets))
    if emit == "direct":
        emit_direct[blocks_for(n, 32), 32](*args, pairs, toi, status)
    else:
        emit_paper[blocks_for(max(int(offsets[n]), 1), 32), 32](*args, True, pairs, toi, status)
    cuda.synchronize()
    return np.array(status), pairs.copy_to_host(), toi.copy_to_host()


def _stage_buffers(rng, n):
    x0, x1 = device_frame(rng, n, step=0.03)
    res = kernels.detect(cuda.to_device(x0), cuda.to_device(x1), 0.05, method="balanced", keep_buffers=True)
    b = res.buffers
    return b, x0, x1, np.full(n, 0.05, np.float32)


def test_emit_flags_an_overflow_and_writes_only_what_fits(rng):
    n = 97
    b, x0, x1, r = _stage_buffers(rng, n)
    m = int(b["offsets"][n])
    assert m > 10
    capacity = m // 2
    status, pairs, _ = _emit_with(b["offsets"], capacity, b["lo"].astype(np.float32),
                                         b["hi"].astype(np.float32), x0, x1, r)
    assert status[STATUS_OVERFLOW] == 1 and status[STATUS_MISMATCH] == 0 and status[STATUS_TOTAL] == m
    np.testing.assert_array_equal(pairs, b["slot_pairs"][:capacity])  # nothing past the capacity was attempted


@pytest.mark.parametrize("emit", ["direct", "paper"])
@pytest.mark.parametrize("counted", [+1, -1], ids=["one-hit-too-many", "one-hit-too-few"])
def test_emit_flags_a_count_that_pass_two_does_not_find(rng, emit, counted):
    """Pass 1's count for one primitive off by one either way, every other count right: the emit raises the
    mismatch flag (too few counted: it finds a hit with no slot, which it must not drop silently)."""
    n = 83
    b, x0, x1, r = _stage_buffers(rng, n)
    offsets = b["offsets"].copy()
    counts = np.diff(offsets)
    owner = int(np.flatnonzero(counts >= 2)[0])  # keeps a slot when one is taken away (see the next test)
    offsets[owner + 1:] += counted
    status, pairs, _ = _emit_with(offsets, int(offsets[n]), b["lo"].astype(np.float32), b["hi"].astype(np.float32),
                                  x0, x1, r, emit)
    assert status[STATUS_MISMATCH] == 1 and status[STATUS_OVERFLOW] == 0
    with pytest.raises(RuntimeError, match="different number"):
        raise_on_bad_status(status, f"balanced{'-direct' if emit == 'direct' else ''}")
    # the right counts raise nothing, and both emits then write every slot pass 1 counted
    status, pairs, _ = _emit_with(b["offsets"], int(b["offsets"][n]), b["lo"].astype(np.float32),
                                  b["hi"].astype(np.float32), x0, x1, r, emit)
    assert status[STATUS_MISMATCH] == 0
    np.testing.assert_array_equal(pairs, b["slot_pairs"])


def test_emit_direct_flags_a_primitive_counted_with_no_hit(rng):
    """A primitive with one hit that pass 1 counted as none has no slot, so the paper's per-slot emit has no
    thread to see it (``kernels/emit.py`` says so); the direct emit, one thread a primitive, flags it."""
    n = 83
    b, x0, x1, r = _stage_buffers(rng, n)
    offsets = b["offsets"].copy()
    owner = int(np.flatnonzero(np.diff(offsets) == 1)[0])
    offsets[owner + 1:] -= 1
    status, _, _ = _emit_with(offsets, int(offsets[n]), b["lo"].astype(np.float32), b["hi"].astype(np.float32),
                              x0, x1, r, "direct")
    assert status[STATUS_MISMATCH] == 1


@skip_on_cudasim
@pytest.mark.parametrize("method", GRAPH_METHODS)
def test_graph_is_captured_and_replayed_on_a_gpu(rng, method):
    n = 3001
    x0, x1 = device_frame(rng, n)
    graph = DetectGraph(n, 0.05, method, capacity=8)
    for _ in range(3):
        got = graph.run(x0, x1).to_host()
    assert graph.uses_graph, graph.why_eager
    print(f"{method}: captured through {graph.capture_api}")
    assert graph.captures == 1  # after the first frame, which overflowed and grew first
    assert_same(got, detect_like(got, x0, x1, 0.05, method))
    assert_matches_reference(got, x0, x1, 0.05)


@skip_on_cudasim
def test_driver_capture_route_matches_detect_on_a_gpu(rng, monkeypatch):
    """The fallback route (driver stream capture) on its own: the builder route is made to fail."""
    def no_builder(self):
        raise RuntimeError("builder route disabled by the test")
    monkeypatch.setattr(Captured, "_capture_with_builder", no_builder)
    n = 2087
    x0, x1 = device_frame(rng, n)
    graph = DetectGraph(n, 0.05, "spatial-hash", capacity=8)
    for _ in range(3):
        got = graph.run(x0, x1).to_host()
    assert graph.uses_graph, graph.why_eager
    assert graph.capture_api == "driver stream capture"
    assert_same(got, detect_like(got, x0, x1, 0.05, "spatial-hash"))


def test_a_frame_is_recorded_once_it_fits(rng, monkeypatch):
    """DetectGraph records its graph after the first frame that fits its output, not before: a first frame that
    overflows grows the output and is rerun, and only then recorded (one recording, not one thrown away); a later
    frame that overflows is recorded again once.  The recording is faked (a replay relaunches), so this runs
    wherever the simulator does; the real capture is ``test_graph_is_captured_and_replayed_on_a_gpu``."""
    fake_graph_capture(monkeypatch)
    n = 301
    x0, x1 = device_frame(rng, n)
    graph = DetectGraph(n, 0.05, "spatial-hash", capacity=8)
    graph.captured._device_api = "a graph API"  # as on a GPU: recording is possible
    for _ in range(3):
        got = graph.run(x0, x1).to_host()
    assert graph.uses_graph and graph.captures == 1 and graph.capacity > 8
    assert_same(got, detect_like(got, x0, x1, 0.05, "spatial-hash"))
    wider = graph.capacity
    got = graph.run(x0, x1 + 0.0).to_host()  # replayed: fits, no recording
    assert graph.captures == 1
    dense0, dense1 = x0 * 0.5, x1 * 0.5  # the same particles closer together: more pairs than the output holds
    got = graph.run(dense0, dense1).to_host()
    assert graph.capacity > wider and graph.captures == 2
    assert_same(got, detect_like(got, dense0, dense1, 0.05, "spatial-hash"))
