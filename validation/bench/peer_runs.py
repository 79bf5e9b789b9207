"""The Warp peers checked and timed as ours are (issue 33): their pair sets checked exactly, their cell width swept
per frame with the best kept, and the same clocks.

Peers (``PEER_KINDS``; ``+graph``: captured as one CUDA graph per frame, as ``DetectGraph`` is):

* ``warp``: ``wp.HashGrid`` tuned (``peers_warp``: dims from the frame's extent, the tight 2 h_max query), the
  cell width swept over ``peers_warp.CELL_FACTORS`` times the query radius;
* ``warp-grid128``: the configuration the benchmark used until issue 33 (a 128^3 grid, query 2 sqrt(3) h_max),
  kept to reproduce the stored runs and to show what the setting costs (lesson 14);
* ``warp-bvh``: ``wp.Bvh`` over the swept boxes, refitted each frame;
* ``warp-sort``: the sort-based uniform grid (``peers_warp_sort``), the cell width swept over
  ``SORT_CELL_FACTORS`` times the query radius.

**The check** (``check_pairs``), before any timing, for every configuration tried: the peer's pairs are distinct,
each with i < j, every pair of the float64 reference's candidate set is among them (none missed) and none lies
outside ours (ours holds the reference's and the extras within their certified float32 bounds, which a peer
testing the float32 boxes as they are may or may not find).  A configuration that fails is an error, not a time.

**The clocks**, the statistic ours gets (``validation.bench.timing.time_graph``): ``device_ms`` is the median of
CUDA events around one frame on Warp's stream (for ``+graph``: the graph's launch, the synchronize and the read of
m from pinned memory; eager: the whole ``run()``); ``replay_ms`` the median of 20 replays back to back between two
events, divided by 20 (the GPU's own time a frame).  The events are Numba's, recorded on Warp's stream (both use
the device's primary context).  On Warp's CPU device (no GPU) the clock is the wall clock and there is no capture.

The output compared is the same as ours: candidate pairs (i < j, springs excluded).  Ours is timed with its time
of impact included; the peers compute none.
"""

from __future__ import annotations

import time

import numpy as np

import kernels

PEER_KINDS = ("warp", "warp-grid128", "warp-bvh", "warp-sort")
SORT_CELL_FACTORS = (0.5, 1.0, 1.5, 2.0, 3.0)
BACK_TO_BACK = 20
OUTPUT = "candidate pairs (i < j, springs excluded), no time of impact"


def kind_of(name: str) -> tuple[str, bool]:
    """(peer kind, captured as a graph) of a peer's name, e.g. ``warp-sort+graph`` -> (``warp-sort``, True)."""
    kind, graph = (name[: -len("+graph")], True) if name.endswith("+graph") else (name, False)
    if kind not in PEER_KINDS:
        raise ValueError(f"unknown Warp peer {name!r}: one of {', '.join(PEER_KINDS)}, each with or without +graph")
    return kind, graph


def cell_factors(kind: str) -> tuple:
    """The cell widths (over the query radius) a peer's sweep tries; (None,) where it has none to sweep."""
    from validation.bench.peers_warp import CELL_FACTORS

    return {"warp": CELL_FACTORS, "warp-sort": SORT_CELL_FACTORS}.get(kind, (None,))


def make_peer(kind: str, frame, factor, device: str):
    from validation.bench.peers_warp import WarpBvh, WarpHashGrid
    from validation.bench.peers_warp_sort import WarpSortGrid

    args = (frame.x0, frame.x1, frame.radius, frame.table.off, frame.table.nbr)
    if kind == "warp":
        return WarpHashGrid(*args, cell_factor=factor, device=device)
    if kind == "warp-grid128":
        return WarpHashGrid.grid128(*args, device=device)
    if kind == "warp-bvh":
        return WarpBvh(*args, device=device)
    return WarpSortGrid(*args, cell_factor=factor, device=device)


def keys_of(pairs: np.ndarray, n: int) -> np.ndarray:
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    return pairs[:, 0] * n + pairs[:, 1]


def check_pairs(got: np.ndarray, ours: np.ndarray, reference: np.ndarray | None, n: int) -> dict:
    """The peer's pairs against the float64 reference's set and ours (module docstring); ``ok`` says all held."""
    k = keys_of(got, n)
    mine = keys_of(ours, n)
    out = {"pairs": int(len(k)), "duplicates": int(len(k) - len(np.unique(k))),
           "not_i_below_j": int(np.count_nonzero(got[:, 0] >= got[:, 1])) if len(got) else 0,
           "beyond_ours": int(len(np.setdiff1d(k, mine))), "ours_not_found": int(len(np.setdiff1d(mine, k)))}
    if reference is not None:
        out["missed"] = int(len(np.setdiff1d(keys_of(reference, n), k)))
        out["checked_against"] = "the float64 reference (none missed) and ours (none beyond)"
    else:
        out["missed"] = out["ours_not_found"]  # no reference at this size: ours is the whole set to find
        out["checked_against"] = "ours only (the float64 reference was not run at this size)"
    out["ok"] = not (out["duplicates"] or out["not_i_below_j"] or out["beyond_ours"] or out["missed"])
    out["same_as_ours"] = out["beyond_ours"] == 0 and out["ours_not_found"] == 0
    return out


def event_clock(device: str):
    """A function timing ``fn()`` in ms: CUDA events on Warp's stream on a GPU, the wall clock on Warp's CPU."""
    if device == "cpu":
        def wall(fn):
            t = time.perf_counter()
            fn()
            return (time.perf_counter() - t) * 1e3
        return wall, "wall clock (Warp's CPU device)"
    import warp as wp
    from numba import cuda

    stream = cuda.external_stream(wp.get_stream(device).cuda_stream)

    def events(fn):
        start, stop = cuda.event(timing=True), cuda.event(timing=True)
        start.record(stream=stream)
        fn()
        stop.record(stream=stream)
        stop.synchronize()
        return cuda.event_elapsed_time(start, stop)
    return events, "CUDA events on Warp's stream"


def time_one(peer, graph: bool, repeats: int, clock) -> dict:
    """``device_ms`` (and for a graph ``replay_ms``) of one configured peer, after its warm-up."""
    fn = peer.replay if graph else peer.run
    for _ in range(2):
        fn()
    out = {"device_ms": float(np.median([clock(fn) for _ in range(repeats)])), "replay_ms": None}
    if graph:
        back = [clock(lambda: peer.replay_only(BACK_TO_BACK)) for _ in range(max(3, repeats // 4))]
        out["replay_ms"] = float(np.median(back)) / BACK_TO_BACK
        peer.replay()  # the buffers consistent with m again
    return out


def run_warp_peer(name: str, frame, repeats: int, ours=None, reference=None) -> dict:
    """Check and time one Warp peer on ``frame`` at every cell width its sweep tries; the record of the fastest,
    with its configuration, the widths tried and each one's time.  ``ours``: our candidate pairs (detect's, if
    None); ``reference``: the float64 reference's candidate pairs, where the frame was checked."""
    kind, graph = kind_of(name)
    device = "cpu" if kernels.IS_SIMULATOR else "cuda"
    if graph and device == "cpu":
        raise RuntimeError("a CUDA graph needs a GPU: Warp's CPU device has no capture")
    if ours is None:
        ours = kernels.detect(frame.x0, frame.x1, frame.radius, method="spatial-hash", exclude=frame.table).candidates
    clock, timing = event_clock(device)
    tries = []
    for factor in cell_factors(kind):
        peer = make_peer(kind, frame, factor, device)
        m = peer.run()
        checks = [check_pairs(peer.pairs_host(m), ours, reference, frame.n)]
        if graph:
            peer.capture(capacity=max(1024, 2 * m))
            m = peer.replay()
            checks.append(check_pairs(peer.pairs_host(m), ours, reference, frame.n))
        bad = [c for c in checks if not c["ok"]]
        if bad:
            raise AssertionError(f"{name} ({peer.config()['text']}) at n = {frame.n} disagrees: {bad[0]}")
        tries.append((time_one(peer, graph, repeats, clock), peer.config(), m, checks[-1]))
        del peer
    best, config, m, check = min(tries, key=lambda t: t[0]["device_ms"])
    if kind in ("warp", "warp-sort"):
        config = dict(config, cell_factors_swept=list(cell_factors(kind)), cell_factor_chosen=config["cell_factor"],
                      ms_by_cell_factor={f"{c['cell_factor']:g}": t["device_ms"] for t, c, _, _ in tries})
    what = ("one graph a frame: its launch, sync and read of m" if graph else "one eager run() a frame")
    return {"peer": name, "n": frame.n, "total_ms": best["device_ms"], "device_ms": best["device_ms"],
            "replay_ms": best["replay_ms"], "on": "CPU" if device == "cpu" else "GPU", "candidates": int(m),
            "expected": int(len(ours)), "expected_at_least": int(len(ours) if reference is None else len(reference)),
            "agrees": check["ok"], "check": {k: v for k, v in check.items() if k != "ok"}, "config": config,
            "output": OUTPUT, "repeats": repeats,
            "timing": f"{timing} around {what}, median of {repeats}"
                      + (f"; replay_ms: {BACK_TO_BACK} replays back to back" if graph else "")}
