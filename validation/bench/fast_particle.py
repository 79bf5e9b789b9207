"""One particle that moves far: does the spatial hash's frame keep its cost? (issue 12's "no cliff")

    python -m validation.bench.fast_particle [--sizes 24000,1000000] [--repeats 20] [--move 1000] [--out DIR]

Per size, the Fig. 12 folded sheet (every particle in contact) twice: as is, and with one particle
moved ``--move`` spring lengths during the step.  Both frames are checked against the float64
reference first (``validation.checks``), then the spatial hash is timed on device inputs, eagerly
(``detect(..., output="device")``) and as a captured frame (``DetectGraph``), medians of CUDA events.
Without the big-box list the moved particle's box would set the cell size, so every walk would scan
a scene-sized cell; with it, the frame should cost at most about 1.5x the calm one.  Writes
``DIR/fast_particle_<device>.json``; in the simulator it runs tiny sizes and says its times are not
GPU times.
"""

from __future__ import annotations

import argparse
import datetime
import json
import time
from pathlib import Path

import numpy as np
from numba import cuda

import kernels
from kernels.frame import centred_float32
from kernels.frame_graph import DetectGraph
from validation import cli
from validation.checks import assert_matches_reference
from validation.bench.fig12 import sheet_of

SPACING = 0.01
RADIUS = 0.4 * SPACING


def _events_ms(fn, stream=0) -> float:
    if kernels.IS_SIMULATOR:
        t = time.perf_counter()
        fn()
        return (time.perf_counter() - t) * 1e3
    start, stop = cuda.event(timing=True), cuda.event(timing=True)
    start.record(stream=stream)
    fn()
    stop.record(stream=stream)
    stop.synchronize()
    return start.elapsed_time(stop)


def measure(n_target: int, move: float, repeats: int, check: bool) -> list[dict]:
    x0, x1, springs, _ = sheet_of(n_target)
    n = len(x0)
    table = kernels.ExclusionTable(springs, n)
    out = []
    for moved in (False, True):
        a0, a1 = x0.copy(), x1.copy()
        if moved:
            a1[n // 2] = a0[n // 2] + [move * SPACING, 0.0, 0.0]
        if check:
            assert_matches_reference(kernels.detect(a0, a1, RADIUS, method="spatial-hash", exclude=table), a0, a1,
                                     RADIUS, springs)
        _, f0, f1 = centred_float32(a0, a1)
        d0, d1 = cuda.to_device(f0), cuda.to_device(f1)
        ws = kernels.Workspace()
        eager = lambda: kernels.detect(d0, d1, RADIUS, method="spatial-hash", exclude=table, output="device",  # noqa
                                       workspace=ws, stage_timing=False)
        probe = kernels.detect(f0, f1, RADIUS, method="spatial-hash", exclude=table, keep_buffers=True)
        graph = DetectGraph(n, RADIUS, "spatial-hash", exclude=table)
        graph.run(d0, d1)
        for _ in range(0 if kernels.IS_SIMULATOR else 3):
            eager()
            graph.run()
        reps = max(2, repeats if not kernels.IS_SIMULATOR else 2)
        out.append({"n": n, "moved_L": move if moved else 0.0, "candidates": len(probe.candidates),
                    "cell_size": probe.buffers["cell_size"], "big_boxes": probe.buffers["big"],
                    "eager_ms": float(np.median([_events_ms(eager) for _ in range(reps)])),
                    "graph_ms": float(np.median([_events_ms(graph.run, graph.stream) for _ in range(reps)])),
                    "uses_graph": graph.uses_graph, "repeats": reps})
    calm, fast = out
    for key in ("eager_ms", "graph_ms"):
        fast[key.replace("_ms", "_ratio")] = fast[key] / calm[key]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m validation.bench.fast_particle", description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=cli.int_list(minimum=8), default=None,
                    help="comma-separated particle counts (default 24000,1000000 on a GPU, 200,600 in the simulator)")
    ap.add_argument("--move", type=cli.positive_float, default=1000.0, help="how far the one particle moves, in spring lengths")
    ap.add_argument("--repeats", type=cli.int_between(1, 1000), default=20, metavar="N", help="timed runs per frame")
    ap.add_argument("--no-check", action="store_true", help="skip the float64 check (it dominates at 1M on a CPU)")
    ap.add_argument("--out", type=Path, default=Path("out"), help="folder for fast_particle_<device>.json")
    args = ap.parse_args(argv)
    cli.check_output_folder(ap, args.out)
    print(kernels.backend_description())
    sizes = args.sizes or ([200, 600] if kernels.IS_SIMULATOR else [24000, 1000000])
    records = []
    for n in sizes:
        records += measure(n, args.move, args.repeats, not args.no_check)
        calm, fast = records[-2:]
        print(f"n = {calm['n']}: cell {calm['cell_size']:.4g} -> {fast['cell_size']:.4g}, big boxes "
              f"{fast['big_boxes']}; eager {calm['eager_ms']:.3f} -> {fast['eager_ms']:.3f} ms "
              f"({fast['eager_ratio']:.2f}x), graph {calm['graph_ms']:.3f} -> {fast['graph_ms']:.3f} ms "
              f"({fast['graph_ratio']:.2f}x)" + ("  [simulator: CPU times]" if kernels.IS_SIMULATOR else ""))
    args.out.mkdir(parents=True, exist_ok=True)
    slug = "simulator" if kernels.IS_SIMULATOR else cli.device_slug(kernels.device_name())
    path = args.out / f"fast_particle_{slug}.json"
    path.write_text(json.dumps({"device": kernels.device_name(), "simulator": kernels.IS_SIMULATOR,
                                "date": datetime.datetime.now().isoformat(timespec="seconds"),
                                "move_L": args.move, "records": records}, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
