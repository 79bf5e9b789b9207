"""kernels.memory: the estimate of a frame's device memory against what a real frame allocates (simulator), the
largest n that fits, and detect's clear error before a frame the device cannot hold."""

import re
from pathlib import Path

import numpy as np
import pytest
from numba import cuda

import kernels
from kernels import memory
from kernels.methods import get
from kernels.workspace import Workspace

ROOT = Path(__file__).resolve().parents[1]


def springs(n):
    return np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)  # a chain: n - 1 excluded pairs


def allocated(monkeypatch, call) -> int:
    """Device bytes allocated while ``call()`` runs: every ``cuda.device_array`` and ``cuda.to_device``."""
    total = [0]

    def counting(real):
        def wrapped(*args, **kwargs):
            arr = real(*args, **kwargs)
            total[0] += int(arr.nbytes)
            return arr
        return wrapped

    monkeypatch.setattr(cuda, "device_array", counting(cuda.device_array))
    monkeypatch.setattr(cuda, "to_device", counting(cuda.to_device))
    call()
    monkeypatch.undo()
    return total[0]


@pytest.mark.parametrize("method, grid", [("spatial-hash", None), ("spatial-hash-rows", None),
                                          ("balanced-direct", None), ("balanced-tiled", None), ("balanced", None),
                                          ("hierarchy", (5, 13))])
@pytest.mark.parametrize("scale", [1, 3])
def test_the_estimate_is_what_a_frame_allocates(monkeypatch, method, grid, scale):
    """n = 65 and 195 (one past a simulated scan tile, and three tiles and a bit): the estimate within 3% of the
    bytes a fresh workspace's frame allocates, and never an under-estimate by more than 1%."""
    rng = np.random.default_rng(scale)
    n = 65 * scale
    grid = (grid[0] * scale, grid[1]) if grid else None
    x0 = rng.uniform(0, 1, (n, 3)) * [scale, 1, 1]  # about four partners each: the hierarchy flags (nearly) all
    x1 = x0 + rng.normal(0, 0.05, (n, 3))
    ws = Workspace()
    found = {}

    def frame():
        found["r"] = kernels.detect(x0, x1, 0.1, method, springs(n), workspace=ws, grid=grid)

    got = allocated(monkeypatch, frame)
    m = len(found["r"].candidates)
    capacity = m if get(method).emit_needs_m else ws.capacity
    assert capacity == (m if method == "balanced" else memory.frame_capacity(n))  # no overflow: one try
    if grid:
        assert found["r"].buffers == {} and m > 0
    want = memory.bytes_needed(n, capacity, method, exclusions=n - 1, grid=grid)
    assert abs(want - got) <= 0.03 * got, (want, got)
    assert want >= 0.99 * got, (want, got)


def test_the_layout_and_constants_are_the_kernels():
    import importlib

    det = importlib.import_module("kernels.detect")
    from kernels import scan, spatial_hash

    assert memory.MIN_CAPACITY_SLOTS == det.MIN_CAPACITY and memory.SIDE_BINS == spatial_hash.SIDE_BINS
    for n in (0, 1, 5, 64, 1000):
        assert memory.bucket_table_size(n, memory.Layout.current()) == spatial_hash.bucket_table_size(n)
    # the GPU's layout: the else-branches of the constants, read from the source
    def gpu(module, name):
        text = Path(module.__file__).read_text()
        return int(re.search(rf"^{name} = \d+ if IS_SIMULATOR else (\d+)", text, re.M).group(1))

    assert memory.GPU.scan_tile == gpu(scan, "TPB_SCAN") * gpu(scan, "ITEMS_PER_THREAD")
    assert memory.GPU.buckets_per_particle == gpu(spatial_hash, "BUCKETS_PER_PARTICLE")
    assert memory.GPU.walk_particles == {1: gpu(spatial_hash, "TPB_WALK"),
                                         spatial_hash.LAYERS: gpu(spatial_hash, "TPB_LAYERS") // spatial_hash.LAYERS,
                                         spatial_hash.ROWS: gpu(spatial_hash, "TPB_ROWS") // spatial_hash.ROWS}


def test_largest_n_is_the_largest_that_fits():
    for method in ("spatial-hash", "balanced", "hierarchy"):
        for free in (10**5, 10**8, 80 * 10**9):
            n = memory.largest_n(free, method, 4)
            assert n > 0
            assert memory.bytes_needed(n, memory.frame_capacity(n, 4), method) <= free
            assert memory.bytes_needed(n + 1, memory.frame_capacity(n + 1, 4), method) > free
    assert memory.largest_n(100, "spatial-hash") == 0  # not even an empty frame


def test_a_frame_the_device_cannot_hold_raises_a_clear_error(monkeypatch):
    """200K particles with 5 MB free: FrameMemoryError (a MemoryError) naming n, the estimate, the free memory and
    the largest n that fits in the free memory and what the frame already holds (its points, radii, exclusions)."""
    rng = np.random.default_rng(0)
    n, free = 200_000, 5_000_000
    x0 = rng.uniform(0, 1, (n, 3))
    monkeypatch.setattr(memory, "free_memory", lambda: free)
    ws = Workspace()
    with pytest.raises(MemoryError) as err:
        kernels.detect(x0, x0 + 0.01, 0.01, "spatial-hash", workspace=ws)
    assert isinstance(err.value, memory.FrameMemoryError)
    text = str(err.value)
    estimate = memory.bytes_needed(n, memory.frame_capacity(n), "spatial-hash")
    assert estimate > 4 * free
    assert "n = 200,000 particles" in text and f"an estimated {estimate / 1e6:,.1f} MB" in text, text
    assert "only 5.0 MB is free" in text, text
    fits = int(re.search(r"largest n that would fit is about ([\d,]+)", text).group(1).replace(",", ""))
    held = memory.held_bytes(ws) + 8 * (n + 1) + 4  # the points and radii, and the empty exclusion table
    need = lambda k: memory.bytes_needed(k, memory.frame_capacity(k), "spatial-hash")  # noqa: E731
    assert 0 < fits < n and need(fits) <= free + held < need(fits + 1), (fits, held)


@pytest.mark.parametrize("short", [1, 0])
def test_the_check_refuses_exactly_what_does_not_fit(monkeypatch, short):
    """Free memory one byte short of what the frame has still to allocate raises; exactly that much runs."""
    rng = np.random.default_rng(1)
    n = 40
    x0 = rng.uniform(0, 1, (n, 3))
    probe = Workspace()
    monkeypatch.setattr(memory, "free_memory", lambda: 0)
    with pytest.raises(memory.FrameMemoryError):
        kernels.detect(x0, x0 + 0.01, 0.05, "spatial-hash", workspace=probe)
    still = memory.bytes_needed(n, memory.frame_capacity(n), "spatial-hash") - memory.held_bytes(probe) - 8 * (n + 1) - 4
    assert still > 0
    monkeypatch.setattr(memory, "free_memory", lambda: still - short)
    if short:
        with pytest.raises(memory.FrameMemoryError):
            kernels.detect(x0, x0 + 0.01, 0.05, "spatial-hash", workspace=Workspace())
    else:
        assert len(kernels.detect(x0, x0 + 0.01, 0.05, "spatial-hash", workspace=Workspace()).candidates) > 0


def test_the_readme_states_the_estimate():
    assert memory.readme_line() in (ROOT / "README.md").read_text()


# --- the same check where DetectGraph, the regrown output and the cloth allocate -----------------------------------

def fits_in_message(text: str) -> int:
    return int(re.search(r"largest n that would fit is about ([\d,]+)", text).group(1).replace(",", ""))


def test_detect_graph_refuses_at_construction(monkeypatch):
    """DetectGraph checks before its buffers: n, the estimate at its capacity, the free memory, the largest n."""
    from kernels.frame_graph import DetectGraph

    n, free = 150_000, 3_000_000
    monkeypatch.setattr(memory, "free_memory", lambda: free)
    with pytest.raises(memory.FrameMemoryError) as err:
        DetectGraph(n, 0.01, "spatial-hash")
    text = str(err.value)
    estimate = memory.bytes_needed(n, memory.frame_capacity(n), "spatial-hash")
    assert text.startswith("DetectGraph(method='spatial-hash')"), text
    assert "n = 150,000 particles" in text and f"an estimated {estimate / 1e6:,.1f} MB" in text, text
    assert "only 3.0 MB is free" in text and f"{memory.frame_capacity(n):,} output slots" in text, text
    assert 0 < fits_in_message(text) < n
    with pytest.raises(memory.FrameMemoryError, match="DetectGraph"):  # "auto" is checked with its first pick
        DetectGraph(n, 0.01, "auto")
    monkeypatch.setattr(memory, "free_memory", lambda: estimate)  # exactly enough: made
    assert DetectGraph(n, 0.01, "spatial-hash").capacity == memory.frame_capacity(n)


def crowded(rng, n):
    x0 = rng.uniform(0, 0.2, (n, 3))
    return x0, x0 + 0.001


def test_detect_graph_refuses_a_grown_capacity(rng, monkeypatch):
    """A frame that overflows the graph's capacity is checked before its bigger output: the message names the grown
    slots, and the graph keeps its old capacity."""
    from kernels.frame_graph import DetectGraph
    from kernels.status import grown_capacity

    n = 60
    x0, x1 = crowded(rng, n)
    m = len(kernels.detect(x0, x1, 0.05, "spatial-hash").candidates)
    assert m > 8
    graph = DetectGraph(n, 0.05, "spatial-hash", capacity=8)  # the simulator: never refused
    monkeypatch.setattr(memory, "free_memory", lambda: 1000)
    with pytest.raises(memory.FrameMemoryError) as err:
        graph.run(x0, x1)
    text = str(err.value)
    grown = grown_capacity(m, 8)
    estimate = memory.bytes_needed(n, grown, "spatial-hash")
    assert text.startswith("DetectGraph.run(method='spatial-hash')"), text
    assert f"n = {n} particles" in text and f"an estimated {estimate / 1e6:,.1f} MB" in text, text
    assert f"{grown:,} output slots" in text and "only 0.0 MB is free" in text, text
    assert graph.capacity == 8
    monkeypatch.setattr(memory, "free_memory", lambda: None)
    assert graph.run(x0, x1).m == m and graph.capacity == grown


def test_detect_refuses_a_regrown_output(rng, monkeypatch):
    """detect's own regrowth (a workspace whose capacity a smaller frame set) is checked before the bigger output."""
    n = 60
    x0, x1 = crowded(rng, n)
    ws = Workspace()
    ws.capacity = 4
    calls = []

    def free():  # enough for the first try (4 slots), not for the regrown output
        calls.append(1)
        return memory.bytes_needed(n, 4, "spatial-hash") if len(calls) == 1 else 1000
    monkeypatch.setattr(memory, "free_memory", free)
    with pytest.raises(memory.FrameMemoryError, match=r"^detect\(method='spatial-hash'\): a frame of n = 60"):
        kernels.detect(x0, x1, 0.05, "spatial-hash", workspace=ws)
    assert len(calls) == 2


def test_the_cloth_refuses_before_its_buffers(monkeypatch):
    from validation.sim.cloth import Cloth
    from validation.grids import flat_grid

    nx = ny = 8
    x = flat_grid(nx, ny, 0.01)
    monkeypatch.setattr(memory, "free_memory", lambda: 1000)
    with pytest.raises(memory.FrameMemoryError) as err:
        Cloth(x, nx, ny, 0.01)
    assert str(err.value).startswith("Cloth(method='spatial-hash'): a frame of n = 64 particles"), str(err.value)
    cloth = Cloth(x, nx, ny, 0.01, collisions=False)  # no detection: nothing to check
    with pytest.raises(memory.FrameMemoryError, match=r"^Cloth\(method="):
        cloth.collisions = True


def test_the_session_script_states_the_10m_estimate():
    """run_gpu_session.sh's scale-10M part: the frame's estimate in its header is kernels.memory's, on a GPU's
    layout, and the part times the captured spatial-hash walks at 10M with no float64 check."""
    n = 10_000_000
    need = memory.bytes_needed(n, memory.frame_capacity(n), "spatial-hash", layout=memory.GPU)
    text = (ROOT / "validation" / "bench" / "run_gpu_session.sh").read_text()
    assert f"{need:,} B ({need / 1e9:.2f} GB)" in text
    assert 'part scale-10M "${T_SCALE:-0}"' in text and "--sizes 10000000" in text
    part = text[text.index("part scale-10M"):]
    part = part[:part.index("--out")]
    assert "--check-up-to 1000000" in part and "--graphs spatial-hash,spatial-hash-layers,spatial-hash-rows" in part
