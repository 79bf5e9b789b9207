"""Benchmark: every detection method and its peers on curtain frames from 4K to 1M particles (issue 5).

    python -m validation.bench [--sizes 4000,24000,96000,384000,1000000] [--repeats 20]
                               [--peers cupy,warp,ckdtree,ipctk,fcl] [--budget-s 45] [--out out/bench]

On a GPU, per size: one frame of ``scenes.curtain(nx, ny)`` (R = 0.4 L, springs
excluded) after ``--settle`` steps of closing the rail, so the folds move and
touch.  Then, in this order:

1. **validation before timing**: the spatial hash's result is checked against
   the float64 reference (``validation.checks``; a k-d tree reference above 6K
   particles), and every other method must return exactly the same slots;
2. **per method**: per-stage medians of ``--repeats`` calls after two warm-ups
   (CUDA events), ``device_ms`` (inputs already on the device, results left
   there, a ``Workspace`` reused: what a GPU simulation loop pays; CUDA events
   around the whole call, stage events off), ``total_ms`` (numpy in, sorted
   numpy out, wall clock), and AABB tests per second for the all-pairs count
   passes;
3. **captured frames**: the ``--graphs`` methods as one CUDA graph per frame
   (``kernels.frame_graph.DetectGraph``), checked against ``detect`` first:
   ``device_ms`` (events around ``run()``: replay, sync, read of m) and
   ``replay_ms`` (back-to-back replays: the GPU's own time per frame);
4. **peers**, same frame, same check of their candidate count: CuPy brute force
   and Warp's HashGrid on the GPU (wall clock after a synchronize), scipy's
   cKDTree, ipctk's LBVH and FCL's dynamic AABB tree on the CPU;
5. **the roofline**: the GPU's peak AABB-test rate (``kernels.roofline``), the
   cost of one launch, the count pass's versions v1-v3 on their own, a
   block-size sweep of the tiled count pass and a
   leaf-size sweep of the hierarchy (its depth parameter).

A method or peer whose predicted time for all its runs exceeds ``--budget-s``
(from its last size, scaled by n^2 for all-pairs and by n otherwise) is skipped
and the record says so.  Results: ``DIR/bench.json`` (records of other devices
kept), ``DIR/bench_<device>.png`` and a table on stdout.  On a CPU-only
machine it says so, runs the simulator at tiny sizes to prove the code path,
and writes to ``DIR/bench_simulator.json`` instead, never beside GPU numbers.
"""

from __future__ import annotations

import argparse
import datetime
import json
import time
from pathlib import Path

import numpy as np
from numba import cuda
from tqdm import tqdm

import kernels
from kernels.count_tiled import COUNT_VERSIONS
from kernels.frame import centred_float32
from kernels.methods import get
from kernels.roofline import TPB_PEAK, aabb_test_peak
from kernels.spatial_hash import WALK_MAX_REGISTERS
from validation import cli
from validation.bench import peers
from validation.checks import assert_matches_reference
from validation.sim.scenes import RAIL_LEAST_STEPS, curtain

GPU_SIZES = (24000, 96000, 1000000)  # the main table; 4K and 384K by --sizes
VERSION_SIZES = (96000, 384000)  # the count pass's versions alone, on folded sheets (--sweeps versions)
PEERS = ("cupy", "warp", "warp+graph", "warp-bvh", "warp-bvh+graph", "ckdtree", "ipctk", "fcl")
SIM_SIZES = (60, 150)
SHAPES = {4000: (64, 63), 24000: (160, 150), 96000: (320, 300), 384000: (640, 600), 1000000: (1000, 1000)}
SWEEPS = ("versions", "blocks", "leaves", "scans", "none")  # --sweeps: the extra measurements
SCAN_SIZES = (24000, 1000000)  # --sweeps scans: the spatial hash's bucket scan for frames of these sizes
METHODS = kernels.METHODS + kernels.TOPOLOGY_METHODS
RADIUS_OVER_L = 0.4


def is_all_pairs(method: str) -> bool:
    """Whether ``method``'s count pass tests all n(n-1)/2 pairs (``Method.all_pairs``: its registry entry says)."""
    return get(method).all_pairs


def shape_for(n: int) -> tuple[int, int]:
    if n in SHAPES:
        return SHAPES[n]
    nx = max(2, int(round(np.sqrt(n * 16 / 15))))
    return nx, max(2, n // nx)


class Frame:
    """One frame, centred and rounded to float32 as ``detect`` does, plus its topology.

    scene "curtain": a step of ``scenes.curtain(nx, ny)`` after ``settle`` steps of closing the rail (a
    real frame: folds apart, so few candidates beyond the neighbours); scene "folded": the Fig. 12 sheet
    (``fig12.sheet_of``), whose upper layer falls onto the lower one, so every particle has candidates.
    """

    def __init__(self, scene: str, n_target: int, settle: int):
        if scene == "curtain":
            nx, ny = shape_for(n_target)
            # the rail of the stored frames: closing over 220 steps at every size (the scene's default now spreads
            # a wide rail's close over more steps; a detection frame needs only its folds, not its strain)
            cloth = curtain(nx, ny, collisions=False, radius_over_L=RADIUS_OVER_L, close_steps=RAIL_LEAST_STEPS)
            for _ in range(settle):
                cloth.step()
            x0, x1 = cloth.step()
            self.grid, self.radius = (nx, ny), cloth.radius
            self.springs, self.faces, self.table = cloth.springs, cloth.faces, cloth.exclusion
        elif scene == "folded":
            from validation.bench.fig12 import sheet_of

            x0, x1, self.springs, self.faces = sheet_of(n_target)
            nx = max(2, int(round(np.sqrt(n_target / 2))))
            self.grid, self.radius = (nx, len(x0) // nx), RADIUS_OVER_L * 0.01
            self.table = kernels.ExclusionTable(self.springs, len(x0))
        else:
            raise ValueError(f"unknown scene {scene!r}")
        _, self.x0, self.x1 = centred_float32(x0, x1)
        self.scene, self.n = scene, len(x0)
        self.keys = peers.spring_keys(self.springs, self.n)
        self.d_x0, self.d_x1 = cuda.to_device(self.x0), cuda.to_device(self.x1)

    @property
    def label(self) -> str:
        return f"{self.scene} {self.grid[0]}x{self.grid[1]}"

    def kwargs(self, method: str) -> dict:
        return {"grid": self.grid} if method in kernels.TOPOLOGY_METHODS else {}


def event_ms(fn) -> float:
    """Milliseconds of ``fn()`` between two CUDA events (wall clock in the simulator)."""
    if kernels.IS_SIMULATOR:
        t = time.perf_counter()
        fn()
        return (time.perf_counter() - t) * 1e3
    start, stop = cuda.event(timing=True), cuda.event(timing=True)
    start.record()
    fn()
    stop.record()
    stop.synchronize()
    return cuda.event_elapsed_time(start, stop)


def graph_replay_ms(captured, repeats: int, replays: int = 20) -> float:
    """The GPU's own time for one replay of ``captured``'s graph: ``replays`` launched back to back between CUDA
    events on its stream (no sync between them), the median over ``repeats`` such runs, divided by ``replays``."""
    start, stop = cuda.event(timing=True), cuda.event(timing=True)
    times = []
    for _ in range(repeats):
        start.record(stream=captured.stream)
        captured.replay_only(replays)
        stop.record(stream=captured.stream)
        stop.synchronize()
        times.append(cuda.event_elapsed_time(start, stop))
    return float(np.median(times)) / replays


def _latest_by(records, key) -> dict:
    """The last record of each ``key(record)`` (records and runs are kept in order, so the latest measurement)."""
    latest = {}
    for r in records:
        latest[key(r)] = r
    return latest


def _wall_ms(fn) -> float:
    cuda.synchronize()
    t = time.perf_counter()
    fn()
    cuda.synchronize()
    return (time.perf_counter() - t) * 1e3


def validate(frame: Frame, check_reference: bool) -> tuple[np.ndarray, dict]:
    """The slots every method must return: the spatial hash's, checked against the float64 reference."""
    res = kernels.detect(frame.x0, frame.x1, frame.radius, method="spatial-hash", exclude=frame.table)
    summary = {"candidates": len(res.candidates), "pairs": len(res.pairs)}
    if check_reference:
        cmp = assert_matches_reference(res, frame.x0.astype(np.float64), frame.x1.astype(np.float64), frame.radius,
                                       frame.springs)
        summary["reference"] = cmp.summary()
        summary["reference_candidates"] = cmp.n_candidates
    return res, summary


def time_method(frame: Frame, method: str, expected, repeats: int) -> dict:
    ws = kernels.Workspace()
    kw = dict(method=method, exclude=frame.table, workspace=ws, **frame.kwargs(method))
    got = kernels.detect(frame.x0, frame.x1, frame.radius, **kw)
    same = (np.array_equal(got.candidates, expected.candidates) and np.array_equal(got.toi, expected.toi))
    if not same:
        raise AssertionError(f"{method} at n={frame.n} differs from the validated result: "
                             f"{len(got.candidates)} vs {len(expected.candidates)} candidates")
    on_device = lambda **extra: kernels.detect(frame.d_x0, frame.d_x1, frame.radius, output="device",  # noqa: E731
                                               **kw, **extra)
    for _ in range(0 if kernels.IS_SIMULATOR else 2):  # warm-up: compilation and first-touch stay out
        on_device()
    stages = [on_device().timings for _ in range(repeats)]
    stage_ms = {k: float(np.median([s[k] for s in stages])) for k in stages[0]}
    device_ms = float(np.median([event_ms(lambda: on_device(stage_timing=False)) for _ in range(repeats)]))
    wall_device_ms = float(np.median([_wall_ms(lambda: on_device(stage_timing=False)) for _ in range(repeats)]))
    total_ms = float(np.median([_wall_ms(lambda: kernels.detect(frame.x0, frame.x1, frame.radius, **kw,
                                                                stage_timing=False))
                                for _ in range(repeats)]))
    n = frame.n
    tests = n * (n - 1) / 2 if is_all_pairs(method) else None
    count_ms = stage_ms.get("count", 0.0)
    return {"method": method, "n": n, "stage_ms": stage_ms, "device_ms": device_ms, "wall_device_ms": wall_device_ms,
            "total_ms": total_ms, "count_tests": tests,
            "tests_per_s": tests / (count_ms * 1e-3) if tests and count_ms > 0 else None,
            "candidates": len(got.candidates), "pairs": len(got.pairs), "repeats": repeats}


def time_graph(frame: Frame, method: str, repeats: int) -> dict:
    """``method`` captured as one CUDA graph per frame (``kernels.frame_graph``), checked against
    ``detect`` on the same device inputs first.

    device_ms: CUDA events around ``run()`` (graph launch, sync, read of m and the flags) on the graph's
    stream, inputs already in its buffers: what a simulation loop pays.  replay_ms: back-to-back replays
    with no sync between them, the GPU's own time for a frame (the floor the host overhead sits on).
    """
    from kernels.frame_graph import DetectGraph

    graph = DetectGraph(frame.n, frame.radius, method, exclude=frame.table)
    got = graph.run(frame.d_x0, frame.d_x1).to_host()
    want = kernels.detect(frame.d_x0, frame.d_x1, frame.radius, method=method, exclude=frame.table,
                          output="device").to_host()
    if not (np.array_equal(got.candidates, want.candidates) and np.array_equal(got.toi, want.toi)):
        raise AssertionError(f"{method} as a graph at n={frame.n} differs from detect: "
                             f"{len(got.candidates)} vs {len(want.candidates)} candidates")
    for _ in range(0 if kernels.IS_SIMULATOR else 3):
        graph.run()

    def events_ms(fn):
        if kernels.IS_SIMULATOR:
            return _wall_ms(fn)
        start, stop = cuda.event(timing=True), cuda.event(timing=True)
        start.record(stream=graph.stream)
        fn()
        stop.record(stream=graph.stream)
        stop.synchronize()
        return cuda.event_elapsed_time(start, stop)

    device_ms = float(np.median([events_ms(graph.run) for _ in range(repeats)]))
    wall_device_ms = float(np.median([_wall_ms(graph.run) for _ in range(repeats)]))
    replay_ms = None
    if graph.uses_graph:
        replay_ms = graph_replay_ms(graph.captured, max(3, repeats // 4))
        graph.run()  # leave the buffers consistent with the flags
    total_ms = float(np.median([_wall_ms(lambda: graph.run(frame.x0, frame.x1).to_host()) for _ in range(repeats)]))
    return {"method": method + "+graph", "n": frame.n, "stage_ms": {"graph": device_ms}, "device_ms": device_ms,
            "wall_device_ms": wall_device_ms, "replay_ms": replay_ms, "total_ms": total_ms,
            "uses_graph": graph.uses_graph, "why_eager": graph.why_eager, "captures": graph.captures,
            "capture_api": graph.capture_api,
            "capacity": graph.capacity, "count_tests": None, "tests_per_s": None,
            "candidates": len(got.candidates), "pairs": len(got.pairs), "repeats": repeats}


def run_peer(name: str, frame: Frame, expected_candidates: int, repeats: int,
             reference_candidates: int | None = None) -> dict:
    """Time one peer; its candidate count must match ours (plus overlapping springs where it cannot exclude).

    With ``reference_candidates`` (the float64 reference's count, where the frame was checked) a count between it
    and ours agrees too: ours holds, besides the reference's, the extras within their certified float32 bounds
    (the checker's), which a peer testing the boxes as they are need not find."""
    n = frame.n
    springs = peers.overlapping_springs(frame.x0, frame.x1, frame.radius, frame.springs)
    raw = expected_candidates + springs
    least = expected_candidates if reference_candidates is None else reference_candidates
    if name == "cupy":
        import cupy as cp

        d_keys = cp.asarray(frame.keys)
        fn = lambda: int(peers.cupy_brute_force(frame.d_x0, frame.d_x1, frame.radius, d_keys)[0].shape[0])  # noqa
        want, gpu = expected_candidates, True
    elif name.startswith("warp"):
        from validation.bench.peers_warp import WarpBvh, WarpHashGrid

        peer = (WarpBvh if name.startswith("warp-bvh") else WarpHashGrid)(frame.x0, frame.x1, frame.radius,
                                                                           frame.table.off, frame.table.nbr)
        want, gpu = expected_candidates, True
        if name.endswith("+graph"):  # captured as one CUDA graph, reach and capacity fixed ahead, as DetectGraph
            m = peer.run()
            peer.capture(capacity=max(1024, 2 * m))
            fn = peer.replay
        else:
            fn = peer.run
    elif name == "ckdtree":
        fn = lambda: peers.ckdtree(frame.x0, frame.x1, frame.radius, frame.keys)  # noqa: E731
        want, gpu = expected_candidates, False
    elif name == "ipctk":
        fn = lambda: peers.ipctk_lbvh(frame.x0, frame.x1, frame.radius, frame.faces)  # noqa: E731
        want, gpu, least = raw, False, least + springs
    elif name == "fcl":
        fn = lambda: peers.fcl_manager(frame.x0, frame.x1, frame.radius)  # noqa: E731
        want, gpu, least = raw, False, least + springs
    else:
        raise ValueError(f"unknown peer {name!r}")
    found = fn()  # warm-up (Warp and CuPy compile here) and the check
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        if gpu:
            cuda.synchronize()
        times.append((time.perf_counter() - t) * 1e3)
    ms = float(np.median(times))
    return {"peer": name, "n": n, "total_ms": ms, "device_ms": ms if gpu else None, "on": "GPU" if gpu else "CPU",
            "candidates": int(found), "expected": int(want), "expected_at_least": int(least),
            "agrees": int(least) <= int(found) <= int(want),
            "repeats": repeats, "timing": "wall clock after a synchronize" if gpu else "wall clock"}


def roofline(repeats: int) -> dict:
    """Peak AABB tests per second on register-resident data (``kernels.roofline``)."""
    if kernels.IS_SIMULATOR:
        threads, rounds = TPB_PEAK, 4
    else:
        threads, rounds = cuda.get_current_device().MULTIPROCESSOR_COUNT * 2048 * 2, 2048
    rng = np.random.default_rng(0)
    lo = rng.uniform(-1, 1, (threads, 3))
    boxes = cuda.to_device(np.concatenate([lo, lo + rng.uniform(0.1, 0.5, (threads, 3))], 1).astype(np.float32))
    hits = cuda.device_array(threads, np.int64)
    blocks = (threads + TPB_PEAK - 1) // TPB_PEAK
    launch = lambda: aabb_test_peak[blocks, TPB_PEAK](boxes, rounds, hits)  # noqa: E731
    launch()
    ms = float(np.median([event_ms(launch) for _ in range(repeats)]))
    tests = threads * rounds * 4
    return {"threads": threads, "rounds": rounds, "tests": tests, "ms": ms, "tests_per_s": tests / (ms * 1e-3)}


def launch_cost(launches: int = 200) -> dict:
    """Microseconds per launch of a kernel that does nothing, with 1 and with 12 array arguments,
    launched back to back (the GPU waits on the host: what is timed is the launch path itself)."""
    from kernels.roofline import touch_one, touch_twelve

    arrays = [cuda.to_device(np.ones(4, np.float32)) for _ in range(12)]
    out = {}
    for name, kernel, args in (("1_arg", touch_one, arrays[:1]), ("12_args", touch_twelve, arrays)):
        kernel[1, 32](*args)
        ms = float(np.median([event_ms(lambda: [kernel[1, 32](*args) for _ in range(launches)])
                              for _ in range(5)]))
        out[name + "_us"] = 1e3 * ms / launches
    return out


def block_sweep(frame: Frame, repeats: int, sizes=(64, 128, 256, 512, 1024)) -> list[dict]:
    out = []
    ws = kernels.Workspace()
    for tpb in sizes:
        call = lambda: kernels.detect(frame.d_x0, frame.d_x1, frame.radius, method="balanced-tiled",  # noqa: E731
                                      exclude=frame.table, output="device", workspace=ws, threads_per_block=tpb)
        try:
            call()
        except Exception as exc:  # e.g. a block too large for the kernel's registers
            out.append({"n": frame.n, "threads_per_block": tpb, "error": f"{type(exc).__name__}: {exc}"[:200]})
            continue
        count = float(np.median([call().timings["count"] for _ in range(repeats)]))
        n = frame.n
        out.append({"n": n, "threads_per_block": tpb, "count_ms": count,
                    "tests_per_s": n * (n - 1) / 2 / (count * 1e-3)})
    return out


def device_boxes(frame: Frame):
    """The frame's swept boxes on the device, as stage 1 writes them (what a count pass alone starts from)."""
    from kernels.bounds import TPB_BOUNDS, swept_sphere_bounds
    from kernels.inputs import blocks_for
    from kernels.status import new_status

    d_r = cuda.to_device(np.full(frame.n, frame.radius, np.float32))
    d_lo, d_hi = cuda.device_array((frame.n, 3), np.float32), cuda.device_array((frame.n, 3), np.float32)
    swept_sphere_bounds[blocks_for(frame.n, TPB_BOUNDS), TPB_BOUNDS](frame.d_x0, frame.d_x1, d_r, d_lo, d_hi,
                                                                    new_status())
    return d_lo, d_hi


def count_versions(frame: Frame, repeats: int, peak_tests_per_s: float, versions=None) -> list[dict]:
    """Pass 1 alone as each of ``versions`` (default: every one in ``kernels.count_tiled.COUNT_VERSIONS``),
    llm.c-style: each checked against v1's counts (v1 is the validated ``balanced`` pass, always computed)
    before it is timed."""
    from kernels.count_tiled import launch_count_version

    versions = list(COUNT_VERSIONS if versions is None else versions)

    n = frame.n
    d_lo, d_hi = device_boxes(frame)
    off, nbr = frame.table.d_off, frame.table.d_nbr
    outputs, out = {}, []
    for version in ["v1"] + [v for v in versions if v != "v1"]:
        d_counts = cuda.to_device(np.full(n, -1, np.int32))
        launch_count_version(version, d_lo, d_hi, off, nbr, d_counts)
        outputs[version] = d_counts.copy_to_host()
        if version not in versions:
            continue  # v1 as the reference only
        if not np.array_equal(outputs[version], outputs["v1"]):
            out.append({"version": version, "n": n, "error": "counts differ from v1: not timed"})
            continue
        ms = float(np.median([event_ms(lambda: launch_count_version(version, d_lo, d_hi, off, nbr, d_counts))
                              for _ in range(repeats)]))
        tests = n * (n - 1) / 2
        out.append({"version": version, "scene": frame.scene, "n": n, "count_ms": ms,
                    "tests_per_s": tests / (ms * 1e-3), "roofline_fraction": tests / (ms * 1e-3) / peak_tests_per_s})
    return out


def scan_versions(repeats: int, frame_sizes=SCAN_SIZES) -> list[dict]:
    """The single-pass scans alone (``kernels.scan.SINGLE_PASS``: v2, one predecessor a look-back round; v3,
    LOOKBACK of them) on the bucket table of a frame of each size (random counts 0..3, as a cloth's buckets
    hold), each checked against numpy's cumulative sum before it is timed.

    Each version is captured as a graph with the launch that zeroes its look-back state (``kernels.capture``),
    and timed as 20 replays back to back between CUDA events: an eager launch from Python costs more than
    these kernels take (tens of microseconds), so events around one would time the launch.  ``scan_us``
    therefore holds the two nodes; ``zero_us``, timed the same way alone, is the zeroing's share."""
    from kernels import scan
    from kernels.capture import Captured
    from kernels.spatial_hash import bucket_table_size

    rng = np.random.default_rng(20261222)
    out = []
    for n_frame in frame_sizes:
        n = bucket_table_size(n_frame)
        values = rng.integers(0, 4, n).astype(np.int32)
        want = np.concatenate([[0], np.cumsum(values, dtype=np.int64)])
        d_values, d_out = cuda.to_device(values), cuda.device_array(n + 1, np.int64)
        tiles, ticket = cuda.device_array(scan.scan_tiles(n), np.int64), cuda.device_array(1, np.int32)
        zero_grid = min(tiles.shape[0], 64 * 256) // 256 + 1

        def per_replay_us(captured):
            captured.run()  # eager, then captured
            captured.run()  # replayed
            if kernels.IS_SIMULATOR or not captured.uses_graph:
                return float(np.median([event_ms(captured.run) for _ in range(repeats)])) * 1e3
            return graph_replay_ms(captured, repeats) * 1e3

        zero_us = per_replay_us(Captured(lambda stream: scan.zero_scan_state[zero_grid, 256, stream](tiles, ticket)))
        for version, kernel in scan.SINGLE_PASS.items():
            def launches(stream, kernel=kernel):
                scan.zero_scan_state[zero_grid, 256, stream](tiles, ticket)
                kernel[tiles.shape[0], scan.TPB_SCAN, stream](d_values, n, d_out, tiles, ticket)

            captured = Captured(launches)
            captured.run()
            if not np.array_equal(d_out.copy_to_host(), want):
                out.append({"version": f"v{version}", "frame_n": n_frame, "n_values": n,
                            "error": "differs from numpy: not timed"})
                continue
            us = per_replay_us(captured)
            if not np.array_equal(d_out.copy_to_host(), want):  # the replays too
                out.append({"version": f"v{version}", "frame_n": n_frame, "n_values": n,
                            "error": "its replays differ from numpy: not reported"})
                continue
            out.append({"version": f"v{version}", "frame_n": n_frame, "n_values": n, "tiles": int(tiles.shape[0]),
                        "scan_us": us, "zero_us": zero_us,
                        "timing": "graph replays" if captured.uses_graph else "eager (no graphs here)"})
    return out


def leaf_sweep(frame: Frame, repeats: int, sizes=(1, 2, 4, 8, 16)) -> list[dict]:
    """The hierarchy's depth parameter: device time per frame against the leaf block's side."""
    out = []
    ws = kernels.Workspace()
    for leaf in sizes:
        call = lambda: kernels.detect(frame.d_x0, frame.d_x1, frame.radius, method="hierarchy",  # noqa: E731
                                      exclude=frame.table, grid=frame.grid, leaf_size=leaf, output="device",
                                      workspace=ws, stage_timing=False)
        call()
        ms = float(np.median([event_ms(call) for _ in range(repeats)]))
        out.append({"scene": frame.scene, "n": frame.n, "leaf_size": leaf, "device_ms": ms})
    return out


def predicted_s(history: dict, key: str, n: int, runs: int) -> float:
    """Seconds that ``runs`` calls at size n would take, from the last measured size."""
    if key not in history:
        return 0.0
    n_prev, ms_prev, all_pairs = history[key]
    return ms_prev * 1e-3 * runs * (n / n_prev) ** (2 if all_pairs else 1)


def main(argv=None):
    from kernels.frame_graph import GRAPH_METHODS

    ap = argparse.ArgumentParser(prog="python -m validation.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=None, type=cli.as_text(cli.int_list(minimum=4)),
                    help="comma-separated particle counts, each at least 4 (default: 24K, 96K and 1M on a GPU)")
    ap.add_argument("--repeats", type=cli.positive_int, default=None,
                    help="timed runs per method (default 20; 1 in the simulator)")
    ap.add_argument("--peers", default=",".join(p for p in PEERS if p != "fcl"),
                    type=cli.as_text(cli.choice_list(PEERS, allow_empty=True)),
                    help=f"comma-separated peers from {','.join(PEERS)} (+graph: captured as one CUDA graph; '' for "
                         "none)")
    ap.add_argument("--sweeps", default="versions", type=cli.as_text(cli.choice_list(SWEEPS, allow_empty=True)),
                    help="extra measurements: versions (the count pass's versions alone at 96K and 384K), blocks "
                         "(block sizes of the tiled count), leaves (the hierarchy's leaf size), scans (the single-pass "
                         "scans alone on the bucket tables of 24K and 1M frames); 'none' for none")
    ap.add_argument("--versions", default=",".join(COUNT_VERSIONS),
                    type=cli.as_text(cli.choice_list(COUNT_VERSIONS)),
                    help="which count-pass versions the versions sweep times (each checked against v1's counts, "
                         "which are always computed)")
    ap.add_argument("--scenes", default="curtain,folded", type=cli.as_text(cli.choice_list(("curtain", "folded"))),
                    help="curtain (sparse contact), folded (dense)")
    ap.add_argument("--methods", default=",".join(METHODS), type=cli.as_text(cli.choice_list(METHODS)),
                    help=f"which of kernels' methods to time, of {', '.join(METHODS)}")
    ap.add_argument("--graphs", default="spatial-hash,balanced-direct",
                    type=cli.as_text(cli.choice_list(GRAPH_METHODS, allow_empty=True)),
                    help="methods also timed as one captured CUDA graph per frame (kernels.frame_graph), of "
                         f"{', '.join(GRAPH_METHODS)} ('' for none)")
    ap.add_argument("--budget-s", type=cli.positive_float, default=45.0,
                    help="skip what would take longer than this per size")
    ap.add_argument("--settle", type=cli.nonnegative_int, default=None,
                    help="cloth steps before the frame (default 30; 2 in sim)")
    ap.add_argument("--check-up-to", type=cli.nonnegative_int, default=1_000_000,
                    help="largest n checked against float64")
    ap.add_argument("--out", type=Path, default=Path("out") / "bench",
                    help="output folder (default out/bench: ignored by git; the committed runs in figures/ "
                         "are written there on purpose)")
    ap.add_argument("--merge", type=cli.existing_file, default=None,
                    help="merge the runs of another bench.json (a device call's) into --out's, then stop")
    args = ap.parse_args(argv)
    cli.check_output_folder(ap, args.out)
    if args.merge:
        print("\n".join(merge(json.loads(args.merge.read_text()), args.out)))
        return
    sim = kernels.IS_SIMULATOR
    print(kernels.backend_description())
    if sim:
        print("validation.bench: no GPU, so this only proves the code path at tiny sizes in the simulator; "
              "its times are Python's, not a GPU's")
    sizes = sorted(int(s) for s in args.sizes.split(",")) if args.sizes else sorted(SIM_SIZES if sim else GPU_SIZES)
    repeats = args.repeats or (1 if sim else 20)
    settle = args.settle if args.settle is not None else (2 if sim else 30)
    peer_names = [p for p in args.peers.split(",") if p]
    sweeps = set(args.sweeps.split(",")) - {"none", ""}
    device = kernels.device_name()
    date = datetime.date.today().isoformat()
    started = datetime.datetime.now().isoformat(timespec="seconds")
    records, skipped, history = [], [], {}
    sweep, leaves, versions, scans = [], [], [], []
    try:
        peak = roofline(max(3, repeats))
    except Exception as exc:
        print(f"FAILED: roofline: {type(exc).__name__}: {exc}")
        peak = {"tests_per_s": float("nan"), "ms": float("nan"), "tests": 0, "error": str(exc)[:300]}
    print(f"roofline: {peak['tests_per_s']:.3e} AABB tests/s ({peak['ms']:.3f} ms for {peak['tests']:.2e} tests)")
    launch = launch_cost(20 if sim else 200)
    print(f"launch cost: {launch}")
    def run_record():
        return {"device": device, "date": date, "started": started, "simulator": sim, "repeats": repeats,
                "settle_steps": settle, "scenes": args.scenes.split(","), "radius_over_L": RADIUS_OVER_L, "roofline": peak,
                "launch_cost": launch,
                "walk_max_registers": WALK_MAX_REGISTERS,
                "block_sweep": sweep, "leaf_sweep": leaves, "count_versions": versions, "scan_versions": scans,
                "skipped": skipped}

    def gpu_versions():  # the count pass alone at the sizes its targets name, on folded sheets
        for n_target in VERSION_SIZES:
            try:
                versions.extend(count_versions(Frame("folded", n_target, settle), repeats, peak["tests_per_s"],
                                               args.versions.split(",")))
            except Exception as exc:
                print(f"FAILED: count versions at n={n_target}: {type(exc).__name__}: {exc}")
        write(args.out, run_record(), records, sim, with_plot=False)

    if "scans" in sweeps:  # first: a few seconds, and the look-back's cost alone
        try:
            scans.extend(scan_versions(repeats, (200, 700) if sim else SCAN_SIZES))
            for v in scans:
                print(f"scan {v['version']}: " + (v["error"] if "error" in v else
                      f"{v['n_values']} values ({v['tiles']} tiles) in {v['scan_us']:.1f} us"))
        except Exception as exc:
            print(f"FAILED: scan versions: {type(exc).__name__}: {exc}")
    for job in tqdm(plan(sizes, args.scenes.split(","), "versions" in sweeps and not sim), desc="frames"):
        if job == VERSIONS_JOB:
            gpu_versions()
            continue
        scene, n_target = job
        frame = Frame(scene, n_target, settle)
        try:
            expected, summary = validate(frame, frame.n <= args.check_up_to)
        except Exception as exc:
            print(f"FAILED: validation of {frame.label}: {type(exc).__name__}: {exc}")
            skipped.append({"method": "all", "scene": scene, "n": frame.n,
                            "why": f"FAILED validation {type(exc).__name__}: {exc}"[:400]})
            continue
        print(f"{frame.label} (n={frame.n}): {summary}")
        def measure(label: str, predicted: float, why_skipped: str, fn, all_pairs: bool):
            """Time one method (or captured method) unless predicted too slow; record it or say why not."""
            if predicted > args.budget_s:
                skipped.append({"method": label, "scene": scene, "n": frame.n, "why": why_skipped})
                return
            try:
                rec = fn()
            except Exception as exc:  # recorded loudly, and the other methods still get measured
                print(f"FAILED: {label} on {frame.label}: {type(exc).__name__}: {exc}")
                skipped.append({"method": label, "scene": scene, "n": frame.n,
                                "why": f"FAILED {type(exc).__name__}: {exc}"[:400]})
                return
            rec.update(device=device, date=date, started=started, scene=scene, frame=frame.label)
            if rec["tests_per_s"]:
                rec["roofline_fraction"] = rec["tests_per_s"] / peak["tests_per_s"]
            records.append(rec)
            history[(scene, label)] = (frame.n, max(rec["total_ms"], rec["wall_device_ms"]), all_pairs)

        runs = 3 * repeats + 4
        for method in args.methods.split(","):
            measure(method, predicted_s(history, (scene, method), frame.n, runs),
                    f"predicted over {args.budget_s:.0f} s for its runs at this size (all-pairs work grows as n^2)",
                    lambda: time_method(frame, method, expected, repeats), is_all_pairs(method))
        for method in [m for m in args.graphs.split(",") if m]:
            label = method + "+graph"
            measure(label, max(predicted_s(history, (scene, method), frame.n, runs),
                               predicted_s(history, (scene, label), frame.n, runs)),
                    f"predicted over {args.budget_s:.0f} s for its runs at this size",
                    lambda: time_graph(frame, method, repeats), is_all_pairs(method))
        for name in peer_names:
            key = (scene, "peer:" + name)
            peer_repeats = repeats if name == "cupy" or name.startswith("warp") else max(3, min(repeats, 5))
            if name == "fcl" and frame.n > 100_000:
                skipped.append({"peer": name, "scene": scene, "n": frame.n, "why": "one Python object per particle"})
                continue
            if predicted_s(history, key, frame.n, peer_repeats + 1) > args.budget_s:
                skipped.append({"peer": name, "scene": scene, "n": frame.n,
                                "why": f"predicted over {args.budget_s:.0f} s"})
                continue
            try:
                rec = run_peer(name, frame, len(expected.candidates), peer_repeats,
                               summary.get("reference_candidates"))
            except Exception as exc:  # a peer that cannot run here is reported, not fatal
                skipped.append({"peer": name, "scene": scene, "n": frame.n,
                                "why": f"{type(exc).__name__}: {exc}"[:300]})
                continue
            rec.update(device=device, date=date, started=started, scene=scene, frame=frame.label)
            records.append(rec)
            history[key] = (frame.n, rec["total_ms"], name == "cupy")
        if "blocks" in sweeps and scene == "curtain" and (frame.n in (24000, 96000) or (sim and n_target == sizes[-1])):
            try:
                sweep += block_sweep(frame, repeats, sizes=(16, 32) if sim else (64, 128, 256, 512, 1024))
            except Exception as exc:
                print(f"FAILED: block sweep at n={frame.n}: {type(exc).__name__}: {exc}")
        if "versions" in sweeps and sim:
            try:
                versions += count_versions(frame, repeats, peak["tests_per_s"], args.versions.split(","))
            except Exception as exc:
                print(f"FAILED: count versions at n={frame.n}: {type(exc).__name__}: {exc}")
        if "leaves" in sweeps and "hierarchy" in args.methods.split(",") and (frame.n in (24000, 96000, 1000000)
                                                                                 or sim):
            try:
                leaves += leaf_sweep(frame, repeats, sizes=(1, 4) if sim else (1, 2, 4, 8, 16))
            except Exception as exc:
                print(f"FAILED: leaf sweep at n={frame.n}: {type(exc).__name__}: {exc}")
        write(args.out, run_record(), records, sim, with_plot=False)  # what is measured survives a cut-off run
        del frame
    path = write(args.out, run_record(), records, sim)
    print(f"wrote {path}")
    print(table(records))
    for s in skipped:
        print("skipped:", s)


VERSIONS_JOB = "count versions"


def plan(sizes, scenes, gpu_versions: bool) -> list:
    """The run's order: the smallest size first, every scene at it, then (on a GPU) the count versions at
    ``VERSION_SIZES``, then the larger sizes.  A run cut off by its time limit (``bench.json`` is written after
    every job) has then measured the small frames' and the count pass's targets before the 1M frames, whose
    float64 check alone takes a CPU many seconds."""
    sizes = sorted(sizes)
    jobs = [(scene, n) for n in sizes for scene in scenes]
    if gpu_versions:
        jobs.insert(len(scenes), VERSIONS_JOB)
    return jobs


def _record_key(r: dict) -> tuple:
    return r["device"], r.get("scene", "curtain"), _who(r), r["n"]


def write(out: Path, run: dict, records: list, sim: bool, with_plot: bool = True) -> Path:
    """bench.json keeps, per device, scene, method (or peer) and n, the latest record; every record keeps its
    date, and every run (with its roofline, launch cost and sweeps) is kept, so a short device call that
    re-times a few methods replaces only those.  The simulator writes its own file."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / ("bench_simulator.json" if sim else "bench.json")
    data = json.loads(path.read_text()) if path.exists() and not sim else {"runs": [], "records": []}
    same_run = lambda r: r["device"] == run["device"] and r["date"] == run["date"] and r.get("scenes") == run.get(  # noqa
        "scenes") and r.get("started") == run.get("started")
    data["runs"] = [r for r in data["runs"] if not same_run(r)] + [run]
    new = {_record_key(r) for r in records}
    data["records"] = [r for r in data["records"] if _record_key(r) not in new] + records
    path.write_text(json.dumps(data, indent=1))
    if with_plot:
        plot(data, out, run["device"], sim)
    return path


def merge(other: dict, out: Path) -> list[str]:
    """Write every run of ``other`` (a device call's bench.json) with its records into ``out``'s (``write``);
    returns a line per run."""
    lines = []
    for run in other["runs"]:
        recs = [r for r in other["records"] if r["device"] == run["device"] and r.get("scene") in run["scenes"]]
        path = write(out, run, recs, sim=False)
        lines.append(f"merged {len(recs)} records of {run['device']} ({', '.join(run['scenes'])}, {run['date']}) "
                     f"into {path}")
    return lines


def _who(r: dict) -> str:
    return r.get("method") or "peer " + r["peer"] + (" (CPU)" if r.get("on") == "CPU" else "")


def plot(data: dict, out: Path, device: str, sim: bool) -> Path:
    """Writes ``figure()`` to ``DIR/bench_<device>.png`` (``bench_simulator.png`` in the simulator)."""
    from validation.report.figures import save

    slug = "simulator" if sim else cli.device_slug(device)
    return save(figure(data, device, sim), out / f"bench_{slug}.png")


def figure(data: dict, device: str, sim: bool):
    """One row per scene: time per frame against n (methods solid, peers dashed), and the stages at 24K.
    Legends sit under their panels, off the data."""
    from validation.report.figures import plain_numbers, pyplot

    plt = pyplot()
    recs = [r for r in data["records"] if r["device"] == device]
    scenes = sorted({r["scene"] for r in recs}) or ["curtain"]
    fig, axes = plt.subplots(len(scenes), 2, figsize=(13, 6.2 * len(scenes)), squeeze=False, layout="constrained")
    where = "CUDA simulator: Python times, not GPU times" if sim else device
    colours = plt.get_cmap("tab20").colors
    for row, scene in enumerate(scenes):
        at_scene = [r for r in recs if r["scene"] == scene]
        ax = axes[row, 0]
        for k, name in enumerate(sorted({_who(r) for r in at_scene})):
            rs = sorted([r for r in at_scene if _who(r) == name], key=lambda r: r["n"])
            ys = [r["device_ms"] if r.get("device_ms") is not None else r["total_ms"] for r in rs]
            peer = name.startswith("peer")
            ax.plot([r["n"] for r in rs], ys, "--" if peer else "-", marker="s" if peer else "o",
                    color=colours[(2 * k) % 20 if k < 10 else (2 * k + 1) % 20], label=name)
        ax.set_xscale("log")
        ax.set_yscale("log")
        plain_numbers(ax.xaxis)
        plain_numbers(ax.yaxis)
        ax.set_xlabel("particles n")
        ax.set_ylabel("ms per frame (device_ms; CPU peers: wall clock)")
        ax.set_title(f"{scene} frames: detection time per frame ({where})", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.12))
        ax = axes[row, 1]
        methods = [r for r in at_scene if r.get("method")]
        ns = sorted({r["n"] for r in methods})
        n_bar = min(ns, key=lambda v: abs(np.log(v / 24000))) if ns else 0  # the curtain's size, or nearest
        at = sorted([r for r in methods if r["n"] == n_bar], key=lambda r: r["method"])
        stages = [k for k in ("graph", "upload", "bounds", "hash", "bucket_scan", "scatter", "refit", "traverse",
                              "compact", "count", "scan", "read_total", "emit", "check")
                  if any(k in r["stage_ms"] for r in at)]
        bottom = np.zeros(len(at))
        for c, k in enumerate(stages):
            v = np.array([r["stage_ms"].get(k, 0.0) for r in at])
            ax.bar([r["method"] for r in at], v, bottom=bottom, label="whole frame (one graph)" if k == "graph" else k,
                   color=colours[c % 20])
            bottom += v
        ax.set_xlabel("method")
        ax.set_ylabel("ms (stacked stage medians, CUDA events)")
        ax.set_title(f"{scene}: where the time goes at n = {n_bar} (inputs on the device)", fontsize=9)
        plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
        ax.legend(fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.3))
    return fig


def summary(data: dict, device: str) -> str:
    """What the run found, computed from its records (for the report), one line per scene and size."""
    recs = [r for r in data["records"] if r["device"] == device]
    runs = [r for r in data["runs"] if r["device"] == device]
    run = runs[-1]  # the latest: its roofline and launch cost
    lines = []
    for scene in sorted({r["scene"] for r in recs}):
        methods = [r for r in recs if r.get("method") and r["scene"] == scene]
        for n in sorted({r["n"] for r in methods}):
            # each method's latest record at this size, then the fastest of those
            at = list(_latest_by((r for r in methods if r["n"] == n), lambda r: r["method"]).values())
            best = min(at, key=lambda r: r["device_ms"])
            text = (f"{scene}, n = {n} ({at[0]['candidates']} candidates): best `{best['method']}`, "
                    f"{best['device_ms']:.3f} ms device time, {best['total_ms']:.2f} ms numpy to numpy")
            latest = _latest_by((r for r in recs if r.get("peer") and r.get("on") == "GPU" and r["n"] == n
                                 and r["scene"] == scene and r["device_ms"]), lambda r: r["peer"])
            latest = {k: r for k, r in latest.items() if r.get("agrees", True)}  # a peer's wrong count is no time
            cupy = latest.pop("cupy", None)
            if cupy:
                text += f"; {cupy['device_ms'] / best['device_ms']:.1f}x faster than cupy ({cupy['device_ms']:.2f} ms)"
            if latest:  # against the fastest of the others (Warp's, eager or captured), named
                p = min(latest.values(), key=lambda r: r["device_ms"])
                ratio = p["device_ms"] / best["device_ms"]
                text += (f"; {ratio:.1f}x faster than the fastest other GPU peer, {p['peer']} ({p['device_ms']:.2f} ms)"
                         if ratio >= 1 else f"; {1 / ratio:.1f}x slower than {p['peer']} ({p['device_ms']:.2f} ms)")
            lines.append(text)
    roof = run["roofline"]["tests_per_s"]
    for method in ("balanced", "balanced-tiled"):
        fr = [r for r in recs if r.get("method") == method and r.get("roofline_fraction")]
        if fr:
            top = max(fr, key=lambda r: r["roofline_fraction"])
            lines.append(f"`{method}` count pass: up to {100 * top['roofline_fraction']:.0f}% of the measured "
                         f"AABB-test roofline ({roof:.3g} tests/s), {top['tests_per_s']:.3g} tests/s at n = {top['n']}")
    latest_versions = _latest_by((v for r in runs for v in r.get("count_versions", [])),
                                 lambda v: (v["version"], v.get("scene"), v["n"]))
    for v in latest_versions.values():
        if "error" not in v:
            lines.append(f"count pass {v['version']} alone ({v['scene']}, n = {v['n']}): {v['count_ms']:.3f} ms, "
                         f"{100 * v['roofline_fraction']:.0f}% of the roofline")
    latest_graphs = _latest_by((r for r in recs if r.get("method", "").endswith("+graph") and r.get("replay_ms")),
                               lambda r: (r["method"], r["scene"], r["n"]))
    for r in latest_graphs.values():
        lines.append(f"`{r['method']}` ({r['scene']}, n = {r['n']}): {r['device_ms']:.3f} ms a frame with its "
                     f"sync and read of m; {r['replay_ms']:.3f} ms of GPU time when replayed back to back")
    if "launch_cost" in run:
        lc = run["launch_cost"]
        lines.append(f"one launch from Python costs {lc['1_arg_us']:.0f} us with one array argument and "
                     f"{lc['12_args_us']:.0f} us with twelve (empty kernels back to back)")
    return "\n".join(f"- {line}" for line in lines) if lines else "No benchmark records."


def _expected(peer: dict) -> str:
    """What a peer's count should have been: ours, or the range from the float64 reference's count to ours."""
    least = peer.get("expected_at_least", peer["expected"])
    return str(peer["expected"]) if least == peer["expected"] else f"{least} to {peer['expected']}"


def table(records: list) -> str:
    """Markdown table of the records; a date column when they come from more than one day's runs."""
    when = lambda r: r.get("started", r.get("date", ""))[:16].replace("T", " ")  # noqa: E731
    dated = len({when(r) for r in records}) > 1
    lines = ["| scene | who | n | device_ms | total_ms | count ms | tests/s | roofline | candidates |"
             + (" date |" if dated else ""), "|---" * (10 if dated else 9) + "|"]
    for r in sorted(records, key=lambda r: (r["scene"], r["n"], r.get("method") or "~" + r["peer"])):
        dev = f"{r['device_ms']:.3f}" if r.get("device_ms") is not None else "-"
        count = f"{r['stage_ms']['count']:.3f}" if "count" in r.get("stage_ms", {}) else "-"
        tps = f"{r['tests_per_s']:.2e}" if r.get("tests_per_s") else "-"
        roof = f"{100 * r['roofline_fraction']:.0f}%" if r.get("roofline_fraction") else "-"
        cand = str(r["candidates"]) + ("" if r.get("agrees", True) else f" (expected {_expected(r)})")
        lines.append(f"| {r['scene']} | {_who(r)} | {r['n']} | {dev} | {r['total_ms']:.3f} | {count} | {tps} | "
                     f"{roof} | {cand} |" + (f" {when(r)} |" if dated else ""))
    return "\n".join(lines)


if __name__ == "__main__":
    main()
