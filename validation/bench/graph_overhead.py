"""Where the wall time of one captured frame goes beyond the GPU's own: ``DetectGraph.run()`` taken apart.

    python -m validation.bench.graph_overhead [--n 24000] [--methods spatial-hash,spatial-hash-rows] [--repeats 300]
                                        [--out DIR]

A 24K frame replays in well under 0.1 ms of GPU time, so the host's part of ``run()`` (launching the graph,
waiting for it, reading m and the flags from mapped memory, building the result) is a large share of what a
simulation loop waits for.  On the curtain frame of ``validation.bench``, interleaved round by round so that
clock drift touches every column alike, this times (medians, microseconds):

- ``run``: ``DetectGraph.run()``, what a caller pays;
- ``launch_wait``: the replay alone (``Captured.run``: one ``cuGraphLaunch`` and one ``cuStreamSynchronize``
  through the driver's handles);
- ``wrapped_launch_wait``: the same replay through cuda.core's ``Graph.launch`` and Numba's
  ``stream.synchronize()`` (the path before ``kernels.capture._Replay``), for the difference;
- ``launch_call``: the host time of the launch call alone;
- ``replay_gpu``: back-to-back replays timed with CUDA events, divided by their number: the GPU's own time.

``run - launch_wait`` is the Python after the sync; ``launch_wait - replay_gpu`` the launch call (of which
``launch_call`` is the host's share), the latency until the GPU starts, and the wake-up from the sync.  Writes ``DIR/overhead_<device>.json`` (added to what is there) and a table on stdout.
Needs a GPU (the simulator has no graphs): it says so and exits 2 otherwise.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np

from validation import cli

COLUMNS = ("run", "launch_wait", "wrapped_launch_wait", "launch_call", "replay_gpu")


def summarise(samples: dict[str, list[float]]) -> dict[str, float]:
    """Medians of each column (us) and the two differences the module docstring names."""
    missing = [c for c in COLUMNS if not samples.get(c)]
    if missing:
        raise ValueError(f"no samples for {missing}")
    med = {c: float(np.median(samples[c])) for c in COLUMNS}
    med["python_after_sync"] = med["run"] - med["launch_wait"]
    med["launch_latency_and_wake"] = med["launch_wait"] - med["replay_gpu"]
    return med


def measure(n_target: int, method: str, repeats: int) -> dict:
    """One method's columns on the curtain frame of about n_target particles (GPU only)."""
    from kernels.frame_graph import DetectGraph
    from validation.bench.frames import Frame
    from validation.bench.timing import graph_replay_ms

    frame = Frame("curtain", n_target, settle=30)
    graph = DetectGraph(frame.n, frame.radius, method, exclude=frame.table)
    graph.run(frame.d_x0, frame.d_x1)
    for _ in range(10):
        graph.run()
    captured = graph.captured
    if not captured.uses_graph:
        raise RuntimeError(f"the frame was not captured: {captured.why_eager}")
    replay, wrapped, core_stream = captured.replay, captured.graph, captured.core_stream
    samples = {c: [] for c in COLUMNS}
    k = 20
    for _ in range(repeats):
        t = time.perf_counter()
        graph.run()
        samples["run"].append((time.perf_counter() - t) * 1e6)
        t = time.perf_counter()
        replay.launch()
        replay.wait()
        samples["launch_wait"].append((time.perf_counter() - t) * 1e6)
        t = time.perf_counter()
        wrapped.launch(core_stream)
        captured.stream.synchronize()
        samples["wrapped_launch_wait"].append((time.perf_counter() - t) * 1e6)
        t = time.perf_counter()
        replay.launch()
        samples["launch_call"].append((time.perf_counter() - t) * 1e6)
        replay.wait()
        samples["replay_gpu"].append(graph_replay_ms(captured, 1, k) * 1e3)
    graph.run()  # the flags again consistent with the buffers
    return {"method": method, "n": frame.n, "frame": frame.label, "repeats": repeats, "us": summarise(samples)}


def table(records) -> str:
    lines = ["| method | n | " + " | ".join(COLUMNS) + " | python after sync | launch latency and wake |",
             "| --- | --- | " + " | ".join("---" for _ in COLUMNS) + " | --- | --- |"]
    for r in records:
        us = r["us"]
        cells = [f"{us[c]:.1f}" for c in COLUMNS] + [f"{us['python_after_sync']:.1f}",
                                                     f"{us['launch_latency_and_wake']:.1f}"]
        lines.append(f"| {r['method']} | {r['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m validation.bench.graph_overhead", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=cli.int_between(8, 10_000_000), default=24000, help="particles (about)")
    ap.add_argument("--methods", default="spatial-hash,spatial-hash-rows", help="comma-separated graphable methods")
    ap.add_argument("--repeats", type=cli.int_between(3, 100_000), default=300, metavar="N", help="rounds")
    ap.add_argument("--out", type=Path, default=Path("out"), help="folder for overhead_<device>.json")
    args = ap.parse_args(argv)
    import kernels

    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in kernels.GRAPH_METHODS]
    if not methods or bad:
        ap.error(f"--methods must name some of {kernels.GRAPH_METHODS}, got {args.methods!r}")
    cli.check_output_folder(ap, args.out)
    if kernels.IS_SIMULATOR:
        print("graph_overhead needs a CUDA GPU: the simulator has no graphs "
              f"({kernels.backend_description()})", file=sys.stderr)
        return 2
    device = kernels.device_name()
    date = datetime.datetime.now().isoformat(timespec="seconds")
    records = [dict(measure(args.n, m, args.repeats), device=device, date=date) for m in methods]
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"overhead_{cli.device_slug(device)}.json"
    old = json.loads(path.read_text()) if path.exists() else []
    path.write_text(json.dumps(old + records, indent=1))
    print(f"DetectGraph.run() taken apart ({device}, {date[:10]}, medians of {args.repeats} rounds, us):")
    print(table(records))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
