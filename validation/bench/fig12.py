"""The paper's Fig. 12: detection time per frame against particle count, per method and per stage.

    python -m validation.bench.fig12 [--sizes 1000,2000,...] [--repeats 10] [--out DIR]

Each size is the demo's folded sheet (two layers of a square grid, springs
excluded, R = 0.4 L), so the candidate count grows linearly with n like a real
cloth's.  Every method in ``kernels.METHODS`` and the naive triangle workload
(``kernels.detect_triangles`` on the same sheet's faces, about 2n triangles)
are timed: one warm-up call, then the median of ``--repeats`` calls' CUDA-event
stage times.  Results go to ``DIR/fig12_<device>.json``; on the simulator the
file is labelled as such and must never be plotted beside GPU numbers.
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

import kernels
from validation import cli
from validation.demo import folded_sheet
from validation.runs import frame_ms as device_ms, loglog_slope  # noqa: F401  (one copy, in validation.runs)
from validation.grids import flat_grid, triangulate_grid


def sheet_of(n: int, spacing: float = 0.01):
    """A folded two-layer sheet with about n particles, plus its faces.

    The two layers are one row-major grid of nx x 2ny particles as far as topology
    goes, which is what the hierarchy method needs.
    """
    nx = max(2, int(round(np.sqrt(n / 2))))
    ny = max(2, int(round(n / 2 / nx)))
    x0, x1, springs = folded_sheet(nx, ny, spacing, gap=1.2 * spacing, fall=spacing)
    layer = triangulate_grid(flat_grid(nx, ny, spacing), nx, ny)
    faces = np.concatenate([layer, layer + nx * ny])
    return x0, x1, springs, faces



# the methods whose work is n(n-1)/2 box tests on this sheet (the hierarchy flags every particle of a folded
# sheet, so it is all-pairs here too): ``run`` times them up to ``all_pairs_up_to`` only, where n^2 has taken over
ALL_PAIRS = ("unbalanced", "balanced", "balanced-direct", "balanced-tiled", "hierarchy")


def run(sizes, repeats: int, triangles_up_to: int, all_pairs_up_to: int | None = None):
    records = []
    for n_target in tqdm(sizes, desc="sizes"):
        x0, x1, springs, faces = sheet_of(n_target)
        n, radius = len(x0), 0.4 * 0.01
        table = kernels.ExclusionTable(springs, n)
        nx = max(2, int(round(np.sqrt(n_target / 2))))
        extra = {"hierarchy": dict(grid=(nx, n // nx))}
        for method in kernels.METHODS + kernels.TOPOLOGY_METHODS:
            if all_pairs_up_to is not None and method in ALL_PAIRS and n > all_pairs_up_to:
                continue
            kw = extra.get(method, {})
            kernels.detect(x0, x1, radius, method=method, exclude=table, **kw)
            runs = [kernels.detect(x0, x1, radius, method=method, exclude=table, **kw) for _ in range(repeats)]
            stage = {k: float(np.median([r.timings[k] for r in runs])) for k in runs[0].timings}
            records.append({"method": method, "n": n, "primitives": n, "stage_ms": stage,
                            "candidates": len(runs[0].candidates), "pairs": len(runs[0].pairs)})
        if n <= triangles_up_to:
            kernels.detect_triangles(x0, x1, faces)
            runs = [kernels.detect_triangles(x0, x1, faces) for _ in range(repeats)]
            stage = {k: float(np.median([r.timings[k] for r in runs])) for k in runs[0].timings}
            records.append({"method": "triangles", "n": n, "primitives": len(faces), "stage_ms": stage,
                            "candidates": len(runs[0].candidates)})
    return records


def slopes(records, stage: str | None = None) -> dict:
    """Fitted log-log slope against n, per method, of ``device_ms`` or of one stage's time."""
    out = {}
    for method in sorted({r["method"] for r in records}):
        rs = [r for r in records if r["method"] == method]
        ms = [device_ms(r) if stage is None else r["stage_ms"].get(stage, 0.0) for r in rs]
        out[method] = loglog_slope([r["n"] for r in rs], ms)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m validation.bench.fig12", description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,2000,4000,8000,16000,24000,48000", type=cli.as_text(cli.int_list(8)),
                    help="comma-separated particle counts, each at least 8")
    ap.add_argument("--repeats", type=cli.positive_int, default=10)
    ap.add_argument("--triangles-up-to", type=cli.nonnegative_int, default=24000,
                    help="time the triangle workload up to this n")
    ap.add_argument("--all-pairs-up-to", type=cli.nonnegative_int, default=None,
                    help="time the all-pairs methods (fig12.ALL_PAIRS) up to this n only (default: at every size)")
    ap.add_argument("--out", type=Path, default=Path("out") / "fig12",
                    help="output folder (default out/fig12: ignored by git; the committed runs in figures/ "
                         "are written there on purpose)")
    args = ap.parse_args(argv)
    cli.check_output_folder(ap, args.out)
    print(kernels.backend_description())
    sizes = [int(s) for s in args.sizes.split(",")]
    records = run(sizes, args.repeats, args.triangles_up_to, args.all_pairs_up_to)
    device = kernels.device_name()
    out = {"device": device, "date": datetime.date.today().isoformat(), "simulator": kernels.IS_SIMULATOR,
           "repeats": args.repeats, "scene": "folded sheet, R = 0.4 L, springs excluded", "records": records,
           "slopes": slopes(records)}
    args.out.mkdir(parents=True, exist_ok=True)
    slug = cli.device_slug(device)
    path = args.out / f"fig12_{slug}.json"
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")
    for r in records:
        s = r["stage_ms"]
        print(f"{r['method']:>16} n={r['n']:>6} total {s['total']:8.3f} ms  count {s.get('count', 0):7.3f}  "
              f"emit {s.get('emit', 0):7.3f}")
    print("log-log slopes of device time (total - upload):", out["slopes"])


if __name__ == "__main__":
    main()
