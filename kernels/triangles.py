"""The naive ("traditional") triangle workload: swept triangle AABBs, all pairs, count + scan + emit.

This is the starting point the paper argues against.  Its primitive is a
triangle, its box covers all three vertices at t0 and t1, and a candidate pair
still has to go through 15 elementary CCD tests (9 edge-edge, 6 vertex-face),
each a cubic root find, before anyone knows whether it collides.  Triangles
that share a vertex always overlap and are skipped (adjacency).

The passes reuse the particle pipeline's balanced split and scan, so the only
new code is the primitive.  The points go through the same input boundary as
``detect``'s (``kernels.frame``: checked, centred, rounded once), and the boxes
are rounded outward by the same float32 bound (``kernels.precision``), so no
pair float64 finds is lost.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

from .bounds import TPB_BOUNDS
from .count import TPB_COUNT, aabb_overlap, num_partners_balanced, partner
from .emit import TPB_EMIT
from .example_args import POINTS, f32, i32, i64
from .frame import frame_points
from .inputs import as_number, blocks_for
from .precision import BOX_PAD
from .scan import exclusive_scan
from .timing import StageTimer
from .workspace import Workspace


@cuda.jit
def swept_triangle_bounds(x0, x1, faces, thickness, lo, hi):
    """Box of face f over both ends of the step, grown by thickness and rounded outward (``kernels.precision``:
    the magnitude is the largest |coordinate| of its three vertices plus the thickness)."""
    f = cuda.grid(1)
    if f < faces.shape[0]:
        magnitude = thickness
        for c in range(3):
            v = faces[f, c]
            for axis in range(3):
                magnitude = max(magnitude, max(abs(x0[v, axis]), abs(x1[v, axis])) + thickness)
        reach = thickness + BOX_PAD * magnitude
        for axis in range(3):
            a = x0[faces[f, 0], axis]
            b = a
            for c in range(3):
                v = faces[f, c]
                a = min(a, min(x0[v, axis], x1[v, axis]))
                b = max(b, max(x0[v, axis], x1[v, axis]))
            lo[f, axis] = a - reach
            hi[f, axis] = b + reach


@cuda.jit(device=True, inline=True)
def share_a_vertex(faces, f, g):
    for a in range(3):
        for b in range(3):
            if faces[f, a] == faces[g, b]:
                return True
    return False


@cuda.jit(device=True, inline=True)
def is_triangle_candidate(lo, hi, faces, f, g):
    return aabb_overlap(lo, hi, f, g) and not share_a_vertex(faces, f, g)


@cuda.jit
def count_triangles_balanced(lo, hi, faces, counts):
    f = cuda.grid(1)
    n = lo.shape[0]
    if f < n:
        hits = 0
        for k in range(1, num_partners_balanced(f, n) + 1):
            if is_triangle_candidate(lo, hi, faces, f, partner(f, k, n)):
                hits += 1
        counts[f] = hits


@cuda.jit
def emit_triangles_direct(lo, hi, faces, offsets, pairs):
    f = cuda.grid(1)
    n = lo.shape[0]
    if f < n:
        s = offsets[f]
        for k in range(1, num_partners_balanced(f, n) + 1):
            g = partner(f, k, n)
            if is_triangle_candidate(lo, hi, faces, f, g):
                pairs[s, 0] = min(f, g)
                pairs[s, 1] = max(f, g)
                s += 1


class TriangleResult:
    def __init__(self, candidates, timings):
        self.candidates = candidates
        self.timings = timings


def as_faces(faces, n_vertices: int) -> np.ndarray:
    arr = np.asarray(faces)
    if arr.size == 0:
        return np.zeros((0, 3), np.int32)
    if not np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_:
        raise ValueError(f"faces must hold integer vertex indices, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"faces must have shape (f, 3), got {arr.shape}")
    if arr.min() < 0 or arr.max() >= n_vertices:
        raise ValueError(f"face indices must lie in [0, {n_vertices}), found range [{arr.min()}, {arr.max()}]")
    degenerate = (arr[:, 0] == arr[:, 1]) | (arr[:, 1] == arr[:, 2]) | (arr[:, 0] == arr[:, 2])
    if degenerate.any():
        raise ValueError(f"face {int(np.argmax(degenerate))} repeats a vertex: {arr[np.argmax(degenerate)].tolist()}")
    return arr.astype(np.int32)


def detect_triangles(x0, x1, faces, thickness: float = 0.0) -> TriangleResult:
    """Face pairs (f < g, sorted) whose swept triangle AABBs (grown by thickness) overlap, skipping neighbours.

    x0, x1: (n, 3) host vertex positions (checked, centred and rounded as ``detect`` does); faces: (f, 3)
    vertex indices; thickness: a non-negative number added to every box.
    """
    thickness = as_number("thickness", thickness, positive=False)
    timer = StageTimer()
    timer.start()
    n, d_x0, d_x1, _origin, on_device = frame_points(x0, x1, Workspace())
    if on_device:
        raise ValueError("detect_triangles takes host arrays x0 and x1 (numpy), not device arrays")
    faces = as_faces(faces, n)
    nf = len(faces)
    if nf < 2:
        return TriangleResult(np.zeros((0, 2), np.int64), {})
    d_faces = cuda.to_device(faces)
    timer.mark("upload")
    d_lo = cuda.device_array((nf, 3), np.float32)
    d_hi = cuda.device_array((nf, 3), np.float32)
    swept_triangle_bounds[blocks_for(nf, TPB_BOUNDS), TPB_BOUNDS](d_x0, d_x1, d_faces,
                                                                        np.float32(thickness), d_lo, d_hi)
    timer.mark("bounds")
    d_counts = cuda.device_array(nf, np.int32)
    count_triangles_balanced[blocks_for(nf, TPB_COUNT), TPB_COUNT](d_lo, d_hi, d_faces, d_counts)
    timer.mark("count")
    d_offsets = exclusive_scan(d_counts, nf)
    timer.mark("scan")
    m = int(d_offsets[nf:nf + 1].copy_to_host()[0])
    timer.mark("read_total")
    d_pairs = cuda.device_array((max(m, 1), 2), np.int64)
    if m:
        emit_triangles_direct[blocks_for(nf, TPB_EMIT), TPB_EMIT](d_lo, d_hi, d_faces, d_offsets, d_pairs)
    timer.mark("emit")
    pairs = d_pairs.copy_to_host()[:m]
    timer.mark("download")
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    timer.mark("host_sort")
    return TriangleResult(pairs, timer.result())


def compile_examples() -> dict:
    """Example arguments of this module's kernels (the naive triangle workload), for
    ``validation.bench.compile_check``."""
    boxes, faces = f32(2, 3), i32(2, 3)
    return {swept_triangle_bounds: (POINTS, POINTS, faces, np.float32(0.1), boxes, boxes),
            count_triangles_balanced: (boxes, boxes, faces, i32(2)),
            emit_triangles_direct: (boxes, boxes, faces, i64(3), i64(1, 2))}
