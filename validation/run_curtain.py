"""Run a cloth scene with detection and response on, report time per step and per detection stage.

    python -m validation.run_curtain [--scene curtain] [--nx 160 --ny 150] [--steps 300] [--out DIR]

Writes ``DIR/<scene>_run.json`` (device, date, sizes, medians) and a picture of
the last frame, ``DIR/<scene>_final.png``.
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

import kernels
from validation import cli, scenes


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=sorted(scenes.SCENES), default="curtain")
    ap.add_argument("--nx", type=cli.grid_side, default=None)
    ap.add_argument("--ny", type=cli.grid_side, default=None)
    ap.add_argument("--steps", type=cli.positive_int, default=300)
    ap.add_argument("--radius-over-L", type=cli.radius_over_L, default=0.4, help="R / L, in (0, 0.5]")
    ap.add_argument("--method", choices=kernels.METHODS + kernels.TOPOLOGY_METHODS, default="balanced-direct")
    ap.add_argument("--out", type=Path, default=Path("figures"))
    args = ap.parse_args(argv)
    cli.check_output_folder(ap, args.out)
    print(kernels.backend_description())
    size = {k: v for k, v in (("nx", args.nx), ("ny", args.ny)) if v is not None}
    cloth = scenes.SCENES[args.scene](radius_over_L=args.radius_over_L, method=args.method, **size)
    for _ in tqdm(range(args.steps), desc=f"{args.scene} n={cloth.n}", mininterval=2.0):
        cloth.step()
    hist = cloth.history[min(5, len(cloth.history) - 1):]  # the first steps include compilation
    stages = sorted({k for h in hist for k in h["detect_stage_ms"]})
    per_stage = {s: float(np.median([h["detect_stage_ms"].get(s, 0.0) for h in hist])) for s in stages}
    out = {"device": kernels.device_name(), "date": datetime.date.today().isoformat(), "simulator": kernels.IS_SIMULATOR,
           "scene": args.scene, "n": cloth.n, "steps": args.steps, "method": args.method,
           "radius_over_L": args.radius_over_L,
           "step_ms_median": float(np.median([h["step_ms"] for h in hist])),
           "detect_ms_median_per_step": float(np.median([h["detect_ms"] for h in hist])),
           "detect_rounds_median": float(np.median([h["rounds"] for h in hist])),
           "pairs_median": float(np.median([h["pairs"] for h in hist])),
           "pairs_max": int(max(h["pairs"] for h in cloth.history)),
           "frozen_total": int(sum(h.get("frozen", 0) for h in cloth.history)),
           "detect_stage_ms_median_per_step": per_stage,
           "max_strain": float(np.abs(cloth.strain()).max())}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.scene}_run.json").write_text(json.dumps(out, indent=1))
    cloth.render(args.out / f"{args.scene}_final.png",
                 title=f"{args.scene}, {cloth.n} particles, step {cloth.step_index} ({out['device']})")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
