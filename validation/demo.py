"""Demo of ``kernels.detect`` on a small folded cloth: prints every stage's buffers and the pairs found.

    python -m validation.demo [--nx 7] [--ny 5] [--method balanced]

A 7 x 5 sheet is folded over so that its upper half falls onto its lower half
during the step; springs are excluded, so every reported pair is a real
self-contact candidate between the two layers.
"""

from __future__ import annotations

import argparse

import numpy as np

import kernels
from validation import cli
from validation.checks import assert_matches_reference
from validation.grids import flat_grid, grid_springs


def folded_sheet(nx: int, ny: int, spacing: float = 0.1, gap: float = 0.12, fall: float = 0.1):
    """Two stacked copies of an nx x ny sheet (a fold), the top one falling by ``fall``."""
    lower = flat_grid(nx, ny, spacing)
    upper = flat_grid(nx, ny, spacing, z=gap) + [spacing / 2, 0.0, 0.0]
    x0 = np.concatenate([lower, upper])
    x1 = np.concatenate([lower, upper - [0.0, 0.0, fall]])
    springs = np.concatenate([grid_springs(nx, ny), grid_springs(nx, ny) + nx * ny])
    return x0, x1, springs


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m validation.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--nx", type=cli.grid_side, default=7, help="particles along x (at least 2)")
    ap.add_argument("--ny", type=cli.grid_side, default=5, help="particles along y (at least 2)")
    ap.add_argument("--method", choices=kernels.METHODS, default="balanced")
    ap.add_argument("--radius-over-L", type=cli.radius_over_L, default=0.4,
                    help="sphere radius R as a fraction of the spacing L, in (0, 0.5]")
    args = ap.parse_args(argv)
    print(kernels.backend_description())

    spacing = 0.1
    x0, x1, springs = folded_sheet(args.nx, args.ny, spacing)
    radius = args.radius_over_L * spacing
    n = len(x0)
    print(f"\n{n} particles, {len(springs)} springs excluded, R = {args.radius_over_L} L = {radius:.3f}")
    res = kernels.detect(x0, x1, radius, method=args.method, exclude=springs, keep_buffers=True)
    b = res.buffers
    np.set_printoptions(precision=3, suppress=True, linewidth=120)
    print("\nstage 1, bounds: swept-sphere AABBs (first 4 of", n, ")")
    print("  lo =", b["lo"][:4].round(4).tolist())
    print("  hi =", b["hi"][:4].round(4).tolist())
    print(f"\nstage 2, count ({args.method}): hits per thread\n ", b["counts"])
    print("\nstage 3, scan: first slot of each thread; the last entry is the total m\n ", b["offsets"])
    print(f"\nstage 4, emit: {len(b['slot_pairs'])} slots (pair, time of impact; inf = boxes meet, spheres do not)")
    for (i, j), t in list(zip(b["slot_pairs"], b["slot_toi"]))[:12]:
        print(f"  ({i:3d}, {j:3d})  t = {t:.4f}")
    print(f"\nresult: {len(res.candidates)} AABB candidates, {len(res.pairs)} colliding pairs")
    cmp = assert_matches_reference(res, x0, x1, radius, springs)
    print("check against the float64 reference:", cmp.summary())
    print("stage times (ms):", {k: round(v, 3) for k, v in res.timings.items()})
    if kernels.IS_SIMULATOR:
        print("(simulator: these are CPU times of the simulated kernels, not GPU times)")


if __name__ == "__main__":
    main()
