"""Run ``detect`` at full size on a real GPU, check it against the float64 reference, time each stage.

    python -m validation.bench.gpu_check [--nx 160 --ny 75] [--repeats 20] [--out DIR]

The scene is the demo's folded sheet at 2 x nx x ny particles (24,000 by
default, the size of the paper's curtain).  Each method is run once to compile,
checked against the chunked float64 reference, then timed ``--repeats`` times;
the medians of the CUDA-event stage times are printed and written to
``DIR/gpu_check.json`` with the device name and date.
"""

from __future__ import annotations

import argparse
import datetime
import json
import time
from pathlib import Path

import numpy as np

import kernels
from validation import cli
from validation.checks import assert_matches_reference
from validation.demo import folded_sheet


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m validation.bench.gpu_check", description=__doc__.splitlines()[0])
    ap.add_argument("--nx", type=cli.grid_side, default=160)
    ap.add_argument("--ny", type=cli.grid_side, default=75)
    ap.add_argument("--repeats", type=cli.positive_int, default=20)
    ap.add_argument("--radius-over-L", type=cli.radius_over_L, default=0.4, help="R / L, in (0, 0.5]")
    ap.add_argument("--out", type=Path, default=Path("out") / "gpu_check",
                    help="output folder (default out/gpu_check: ignored by git; the committed runs in figures/ "
                         "are written there on purpose)")
    args = ap.parse_args(argv)
    cli.check_output_folder(ap, args.out)
    print(kernels.backend_description())
    spacing = 0.01
    x0, x1, springs = folded_sheet(args.nx, args.ny, spacing, gap=1.2 * spacing, fall=spacing)
    rng = np.random.default_rng(12345)
    x0 = x0 + rng.normal(0, 0.05 * spacing, x0.shape)  # not a perfectly regular lattice
    x1 = x1 + rng.normal(0, 0.05 * spacing, x1.shape)
    radius = args.radius_over_L * spacing
    n = len(x0)
    records = []
    for method in kernels.METHODS:
        res = kernels.detect(x0, x1, radius, method=method, exclude=springs)  # compile + warm up
        t = time.perf_counter()
        cmp = assert_matches_reference(res, x0, x1, radius, springs)
        print(f"{method}: reference check passed in {time.perf_counter() - t:.1f} s: {cmp.summary()}")
        runs = [kernels.detect(x0, x1, radius, method=method, exclude=springs).timings for _ in range(args.repeats)]
        med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
        records.append({"method": method, "n": n, "candidates": int(cmp.n_candidates), "pairs": int(cmp.n_pairs),
                        "stage_ms_median": med, "repeats": args.repeats})
    out = {"device": kernels.device_name(), "date": datetime.date.today().isoformat(),
           "simulator": kernels.IS_SIMULATOR, "scene": f"folded sheet 2x{args.nx}x{args.ny}",
           "radius_over_L": args.radius_over_L, "records": records}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu_check.json").write_text(json.dumps(out, indent=1))
    stages = [k for k in records[0]["stage_ms_median"]]
    print(f"\n{out['device']}, n = {n}, median of {args.repeats} runs, ms")
    print(f"{'method':>16} " + " ".join(f"{s:>10}" for s in stages))
    for r in records:
        print(f"{r['method']:>16} " + " ".join(f"{r['stage_ms_median'][s]:10.3f}" for s in stages))


if __name__ == "__main__":
    main()
