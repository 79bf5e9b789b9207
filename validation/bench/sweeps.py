"""The benchmark's extra measurements: the GPU's own ceilings and the sweeps of one parameter at a time.

``roofline`` (the peak AABB-test rate, ``kernels.roofline``), ``launch_cost`` (one empty launch from Python),
``block_sweep`` (block sizes of the tiled count), ``count_versions`` (pass 1 alone as each of
``kernels.count_tiled.COUNT_VERSIONS``), ``scan_versions`` (the single-pass scans alone) and ``leaf_sweep``
(the hierarchy's leaf size).  Each checks what it times first.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

import kernels
from kernels.count_tiled import COUNT_VERSIONS
from kernels.roofline import TPB_PEAK, aabb_test_peak
from validation.bench.frames import Frame, device_boxes
from validation.bench.timing import event_ms, graph_replay_ms

SCAN_SIZES = (24000, 1000000)  # --sweeps scans: the spatial hash's bucket scan for frames of these sizes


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

