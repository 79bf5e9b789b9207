"""Timing one method, one captured method or one peer on a frame, after checking what it returns.

``event_ms`` (CUDA events around a call; wall clock in the simulator), ``wall_ms`` (wall clock between two
synchronizes) and ``graph_replay_ms`` (back-to-back replays of a captured graph) are the three clocks; ``validate``
gives the slots every method must return, checked against the float64 reference; ``time_method``,
``time_graph`` and ``run_peer`` each check and then time one candidate on a frame (``validation.bench.frames``).
"""

from __future__ import annotations

import time

import numpy as np
from numba import cuda

import kernels
from kernels.auto import AUTO, resolve
from kernels.methods import get
from validation.bench import peers
from validation.bench.frames import Frame
from validation.checks import assert_matches_reference


def is_all_pairs(method: str, n: int = 0, graph: bool = False) -> bool:
    """Whether ``method``'s count pass tests all n(n-1)/2 pairs (``Method.all_pairs``: its registry entry says);
    for ``"auto"``, whether the method it picks at n (a flat frame, eager or ``graph``) does."""
    return get(resolve(method, n, None, graph)).all_pairs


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


def wall_ms(fn) -> float:
    """Milliseconds of ``fn()`` by the wall clock, between two synchronizes."""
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
        summary["reference_pairs"] = cmp.reference_candidates  # the set itself, for the peers' exact check
    return res, summary


def time_method(frame: Frame, method: str, expected, repeats: int) -> dict:
    """``method`` (a registered method or ``"auto"``) eagerly, checked against ``expected`` first; an ``"auto"``
    record names the method auto ran in its timed calls (``picked``)."""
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
    wall_device_ms = float(np.median([wall_ms(lambda: on_device(stage_timing=False)) for _ in range(repeats)]))
    total_ms = float(np.median([wall_ms(lambda: kernels.detect(frame.x0, frame.x1, frame.radius, **kw,
                                                                stage_timing=False))
                                for _ in range(repeats)]))
    n = frame.n
    picked = on_device(stage_timing=False).method  # auto's pick at the timed calls (after a frame: its density)
    tests = n * (n - 1) / 2 if is_all_pairs(picked) else None
    count_ms = stage_ms.get("count", 0.0)
    extra = {"picked": picked} if method == AUTO else {}
    return {"method": method, **extra, "n": n, "stage_ms": stage_ms, "device_ms": device_ms,
            "wall_device_ms": wall_device_ms, "total_ms": total_ms, "count_tests": tests,
            "tests_per_s": tests / (count_ms * 1e-3) if tests and count_ms > 0 else None,
            "candidates": len(got.candidates), "pairs": len(got.pairs), "repeats": repeats}


def time_graph(frame: Frame, method: str, repeats: int) -> dict:
    """``method`` captured as one CUDA graph per frame (``kernels.frame_graph``), checked against
    ``detect`` on the same device inputs first.  ``method="auto"``: ``DetectGraph(method="auto")``, checked against
    ``detect`` with the method it picked, and recorded as ``auto+graph`` with that pick (``picked``, the pick at the
    timed frames: after the first frame the choice also knows the frame's density).

    device_ms: CUDA events around ``run()`` (graph launch, sync, read of m and the flags) on the graph's
    stream, inputs already in its buffers: what a simulation loop pays.  replay_ms: back-to-back replays
    with no sync between them, the GPU's own time for a frame (the floor the host overhead sits on).
    """
    from kernels.frame_graph import DetectGraph

    graph = DetectGraph(frame.n, frame.radius, method, exclude=frame.table)
    got = graph.run(frame.d_x0, frame.d_x1).to_host()
    want = kernels.detect(frame.d_x0, frame.d_x1, frame.radius, method=got.method, exclude=frame.table,
                          output="device").to_host()
    if not (np.array_equal(got.candidates, want.candidates) and np.array_equal(got.toi, want.toi)):
        raise AssertionError(f"{method} as a graph at n={frame.n} differs from detect: "
                             f"{len(got.candidates)} vs {len(want.candidates)} candidates")
    for _ in range(0 if kernels.IS_SIMULATOR else 3):
        graph.run()

    def events_ms(fn):
        if kernels.IS_SIMULATOR:
            return wall_ms(fn)
        start, stop = cuda.event(timing=True), cuda.event(timing=True)
        start.record(stream=graph.stream)
        fn()
        stop.record(stream=graph.stream)
        stop.synchronize()
        return cuda.event_elapsed_time(start, stop)

    device_ms = float(np.median([events_ms(graph.run) for _ in range(repeats)]))
    wall_device_ms = float(np.median([wall_ms(graph.run) for _ in range(repeats)]))
    replay_ms = None
    if graph.uses_graph:
        replay_ms = graph_replay_ms(graph.captured, max(3, repeats // 4))
        graph.run()  # leave the buffers consistent with the flags
    total_ms = float(np.median([wall_ms(lambda: graph.run(frame.x0, frame.x1).to_host()) for _ in range(repeats)]))
    extra = {"picked": graph.chosen} if method == AUTO else {}
    return {"method": method + "+graph", **extra, "n": frame.n, "stage_ms": {"graph": device_ms},
            "device_ms": device_ms, "wall_device_ms": wall_device_ms, "replay_ms": replay_ms, "total_ms": total_ms,
            "uses_graph": graph.uses_graph, "why_eager": graph.why_eager, "captures": graph.captures,
            "capture_api": graph.capture_api,
            "capacity": graph.capacity, "count_tests": None, "tests_per_s": None,
            "candidates": len(got.candidates), "pairs": len(got.pairs), "repeats": repeats}


def run_peer(name: str, frame: Frame, expected_candidates: int, repeats: int,
             reference_candidates: int | None = None, ours=None, reference_pairs=None) -> dict:
    """Time one peer; its candidate count must match ours (plus overlapping springs where it cannot exclude).

    With ``reference_candidates`` (the float64 reference's count, where the frame was checked) a count between it
    and ours agrees too: ours holds, besides the reference's, the extras within their certified float32 bounds
    (the checker's), which a peer testing the boxes as they are need not find.  The Warp peers return their pairs,
    so theirs is checked as a set (``validation.bench.peer_runs``): every pair of ``reference_pairs`` (the float64
    reference's) found, none beyond ``ours`` (our candidate pairs, each extra within its certified bound)."""
    n = frame.n
    if name.startswith("warp"):
        from validation.bench.peer_runs import run_warp_peer

        return run_warp_peer(name, frame, repeats, ours, reference_pairs)
    springs = peers.overlapping_springs(frame.x0, frame.x1, frame.radius, frame.springs)
    raw = expected_candidates + springs
    least = expected_candidates if reference_candidates is None else reference_candidates
    if name == "cupy":
        import cupy as cp

        d_keys = cp.asarray(frame.keys)
        fn = lambda: int(peers.cupy_brute_force(frame.d_x0, frame.d_x1, frame.radius, d_keys)[0].shape[0])  # noqa
        want, gpu = expected_candidates, True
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

