"""What the spatial hash's walks read, counted on the host: no GPU, no timing, the napkin math behind the row runs.

    python -m validation.bench.walk_reads [--sizes 24000,1000000] [--scenes flat,folded]

For a frame's boxes (R = 0.4 L, as the benchmark's; every box small, as on these sheets) it builds the tables the
kernels build on a GPU (``kernels.memory.GPU``'s buckets a particle, also in the simulator, which uses fewer), with their own hash functions (``kernels.spatial_hash.bucket_of``,
``kernels.spatial_hash_runs.run_bucket_of``, run element-wise on numpy arrays), and counts per particle:

* **lookups**: dependent chains before any entry (27 buckets for ``spatial-hash``; for ``spatial-hash-runs`` 5
  runs over half the neighbourhood, as built, 9 over all of it, 4 with cells twice the reach);
* **entries**: the bucket entries the walk reads (a bucket met twice among the 27 is read twice, as the walk
  does), of which the particle's own candidates are a handful;
* **bounds a warp**: the distinct ``bucket_start`` entries the 32 consecutive particles of a warp load (what L1
  can share between them);
* **scatter lines a warp**: the distinct 128-byte lines of the sorted id array that a warp's 32 consecutive
  particles write in the counting sort's scatter (1 is fully coalesced, 32 is one line a particle).

Counts are not times: what they predict (fewer chains, more entries) is for a GPU to weigh
(``figures/PERF_NOTES.md``, "The walk as five runs").  The flat sheet lies in the plane z = 0.3 L (inside a
layer of cells), its rows along x, with a small random motion; the folded one is the benchmark's
(``fig12.sheet_of``).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from kernels.memory import GPU, bucket_table_size
from kernels.spatial_hash import CELL_MARGIN, bucket_of
from kernels.spatial_hash_runs import run_bucket_of
from validation import cli

SPACING = 0.01  # L
RADIUS = 0.4 * SPACING
WARP = 32
LINE_IDS = 128 // 4  # int32 ids a 128-byte line holds


def frame(scene: str, n: int, seed: int = 2011) -> tuple[np.ndarray, np.ndarray]:
    """(x0, x1) of a flat or folded sheet of about n particles, in particle (row-major grid) order."""
    rng = np.random.default_rng(seed)
    if scene == "flat":
        nx = int(round(np.sqrt(n)))
        ny = max(1, n // nx)
        gx, gy = np.meshgrid(np.arange(nx) * SPACING, np.arange(ny) * SPACING)
        # off the cell boundaries at z = 0 (a sheet on one would straddle two layers of cells)
        x0 = np.stack([gx.ravel(), gy.ravel(), np.full(nx * ny, 0.3 * SPACING)], axis=1)
        x0 += rng.normal(0, 0.02 * SPACING, x0.shape)
        return x0, x0 + rng.normal(0, 0.05 * SPACING, x0.shape)
    if scene == "folded":
        from validation.bench.fig12 import sheet_of

        x0, x1, _springs, _faces = sheet_of(n)
        return x0, x1
    raise ValueError(f"unknown scene {scene!r} (flat or folded)")


def boxes(x0, x1, radius=RADIUS):
    return np.minimum(x0, x1) - radius, np.maximum(x0, x1) + radius


def table(bucket: np.ndarray, n_buckets: int):
    """(start (T + 1,), slot (n,)): the counting sort's bucket starts and each particle's slot (ranks in particle
    order, as the simulator's atomics give them)."""
    count = np.bincount(bucket, minlength=n_buckets)
    start = np.concatenate([[0], np.cumsum(count)])
    order = np.argsort(bucket, kind="stable")
    slot = np.empty(len(bucket), np.int64)
    slot[order] = np.arange(len(bucket))
    return start, slot


def run_entries(start, first, length, n_buckets):
    """Entries of the runs [first, first + length) modulo T: one range, or two where it wraps."""
    end = first + length
    wraps = end > n_buckets
    head = start[np.minimum(end, n_buckets)] - start[first]
    tail = np.where(wraps, start[np.where(wraps, end - n_buckets, 0)], 0)
    return head + tail


def per_warp_distinct(values: np.ndarray) -> float:
    """Mean over warps (32 consecutive particles) of the distinct values among their rows of ``values``."""
    n = values.shape[0] // WARP * WARP
    if n == 0:
        return float("nan")
    v = np.sort(values[:n].reshape(n // WARP, -1), axis=1)
    return float(np.mean(1 + np.count_nonzero(np.diff(v, axis=1), axis=1)))


def count(scene: str, n: int) -> list[dict]:
    x0, x1 = frame(scene, n)
    lo, hi = boxes(x0, x1)
    n = len(x0)
    h = float(np.max(hi - lo)) * CELL_MARGIN
    centre = 0.5 * (lo + hi)
    n_buckets = bucket_table_size(n, GPU)  # a GPU's table (2 buckets a particle), whatever runs this
    mask = n_buckets - 1
    rows = []
    # spatial-hash: 27 cells, each its own bucket
    cells = np.floor(centre / h).astype(np.int64)
    bucket = bucket_of.py_func(cells[:, 0], cells[:, 1], cells[:, 2], mask).astype(np.int64)
    start, slot = table(bucket, n_buckets)
    entries = np.zeros(n, np.int64)
    bounds = []
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                b = bucket_of.py_func(cells[:, 0] + dx, cells[:, 1] + dy, cells[:, 2] + dz, mask).astype(np.int64)
                entries += start[b + 1] - start[b]
                bounds += [b, b + 1]
    rows.append(dict(scene=scene, n=n, method="spatial-hash", lookups=27, entries=float(entries.mean()),
                     bounds_a_warp=per_warp_distinct(np.stack(bounds, axis=1)),
                     scatter_lines=per_warp_distinct((slot // LINE_IDS)[:, None])))
    for shape in ("half shell", "all 27 cells", "cells 2h"):
        factor = 2 if shape == "cells 2h" else 1
        w = h * factor
        cells = np.floor(centre / w).astype(np.int64)
        bucket = run_bucket_of.py_func(cells[:, 0], cells[:, 1], cells[:, 2], mask).astype(np.int64)
        start, slot = table(bucket, n_buckets)
        if shape == "half shell":  # the own row from the own cell, then (dy, dz) = (1, 0), (-1..1, 1)
            runs = [(0, 0, 0, 2)] + [(-1, dy, dz, 3) for dy, dz in ((1, 0), (-1, 1), (0, 1), (1, 1))]
            first = cells
        elif shape == "all 27 cells":
            runs = [(-1, dy, dz, 3) for dz in (-1, 0, 1) for dy in (-1, 0, 1)]
            first = cells
        else:  # two cells an axis, from one below where the query reaches down
            first = cells - (np.floor((centre - h) / w).astype(np.int64) < cells)
            runs = [(0, dy, dz, 2) for dz in (0, 1) for dy in (0, 1)]
        entries = np.zeros(n, np.int64)
        bounds = []
        for dx, dy, dz, length in runs:
            b = run_bucket_of.py_func(first[:, 0] + dx, first[:, 1] + dy, first[:, 2] + dz, mask).astype(np.int64)
            entries += run_entries(start, b, length, n_buckets)
            bounds += [b, np.minimum(b + length, n_buckets)]
        rows.append(dict(scene=scene, n=n, method=f"spatial-hash-runs, {shape}", lookups=len(runs),
                         entries=float(entries.mean()), bounds_a_warp=per_warp_distinct(np.stack(bounds, axis=1)),
                         scatter_lines=per_warp_distinct((slot // LINE_IDS)[:, None])))
    return rows


def markdown(rows: list[dict]) -> str:
    out = ["| frame | walk | lookups a particle | entries read a particle | bucket bounds a warp loads | "
           "scatter: id lines a warp writes |", "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        out.append(f"| {r['scene']} {r['n']} | {r['method']} | {r['lookups']} | {r['entries']:.1f} | "
                   f"{r['bounds_a_warp']:.0f} | {r['scatter_lines']:.1f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m validation.bench.walk_reads", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=cli.int_list(minimum=WARP), default=[24000, 1000000],
                    help="comma-separated particle counts")
    ap.add_argument("--scenes", default="flat,folded", help="comma-separated: flat, folded")
    args = ap.parse_args(argv)
    scenes = [s for s in args.scenes.split(",") if s]
    bad = [s for s in scenes if s not in ("flat", "folded")]
    if bad or not scenes:
        ap.error(f"argument --scenes: flat or folded, got {args.scenes!r}")
    rows = [r for scene in scenes for n in args.sizes for r in count(scene, n)]
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
