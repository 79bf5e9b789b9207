"""The ceiling of the count pass: how many AABB tests per second the GPU can do at all.

``aabb_test_peak`` does nothing but box tests on data that never leaves the
registers: each thread holds its own box and ``PARTNERS`` partner boxes, and
every round slides the partners by a per-thread step (six additions, standing
in for the six loads a real test needs) and tests all of them, combining the
six comparisons without branches, as the tuned count pass does.  Nothing is
loaded inside the loop, so the rate it reaches is the arithmetic ceiling; a
count pass is then reported as a fraction of it (``validation.bench``).

The hit count is written out so that the compiler cannot drop the tests.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

from .example_args import f32, i64

TPB_PEAK = 256
# partners start just clear of the own box (a gap of 0.45% of its side) and slide in by 0.1% a round,
# so tests miss for four rounds and hit after: both outcomes occur
START = np.float32(1.0045)
STEP = np.float32(1e-3)
PARTNERS = 4  # independent partner boxes per round: enough instruction-level parallelism to fill the pipes


@cuda.jit(device=True, inline=True)
def overlaps(alx, aly, alz, ahx, ahy, ahz, blx, bly, blz, bhx, bhy, bhz):
    return ((alx <= bhx) & (blx <= ahx) & (aly <= bhy) & (bly <= ahy) & (alz <= bhz) & (blz <= ahz))


@cuda.jit(device=True, inline=True)
def slide_and_test(lx, ly, lz, hx, hy, hz, px, py, pz, sx, sy, sz, wx, wy, wz):
    """Move partner lo by s (3 adds), rebuild its hi (3 adds), test it: returns (px, py, pz, hit)."""
    px += sx
    py += sy
    pz += sz
    return px, py, pz, overlaps(lx, ly, lz, hx, hy, hz, px, py, pz, px + wx, py + wy, pz + wz)


@cuda.jit
def aabb_test_peak(boxes, rounds, hits_out):
    """boxes: (n_threads, 6) float32 seeds (own box; partners start next to it). PARTNERS * rounds tests a thread.

    Every comparison depends on the round, so none can be hoisted out of the loop.
    """
    t = cuda.grid(1)
    if t >= boxes.shape[0]:
        return
    lx = boxes[t, 0]
    ly = boxes[t, 1]
    lz = boxes[t, 2]
    hx = boxes[t, 3]
    hy = boxes[t, 4]
    hz = boxes[t, 5]
    wx = hx - lx
    wy = hy - ly
    wz = hz - lz
    s = STEP
    fx = START * wx
    fy = START * wy
    fz = START * wz
    ax, ay, az = lx - fx, ly - fy, lz - fz
    bx, by, bz = lx + fx, ly + fy, lz + fz
    cx, cy, cz = lx - fx, ly + fy, lz - fz
    dx, dy, dz = lx + fx, ly - fy, lz + fz
    hits = 0
    for _ in range(rounds):
        ax, ay, az, h0 = slide_and_test(lx, ly, lz, hx, hy, hz, ax, ay, az, s * wx, s * wy, s * wz, wx, wy, wz)
        bx, by, bz, h1 = slide_and_test(lx, ly, lz, hx, hy, hz, bx, by, bz, -s * wx, -s * wy, -s * wz, wx, wy, wz)
        cx, cy, cz, h2 = slide_and_test(lx, ly, lz, hx, hy, hz, cx, cy, cz, s * wx, -s * wy, s * wz, wx, wy, wz)
        dx, dy, dz, h3 = slide_and_test(lx, ly, lz, hx, hy, hz, dx, dy, dz, -s * wx, s * wy, -s * wz, wx, wy, wz)
        hits += int(h0) + int(h1) + int(h2) + int(h3)
    hits_out[t] = hits


def peak_hits_reference(boxes: np.ndarray, rounds: int) -> np.ndarray:
    """float32 numpy replay of ``aabb_test_peak`` (the test of the harness itself)."""
    b = boxes.astype(np.float32)
    lo, hi = b[:, :3], b[:, 3:]
    w = (hi - lo).astype(np.float32)
    s = STEP
    signs = [(-1, -1, -1, 1, 1, 1), (1, 1, 1, -1, -1, -1), (-1, 1, -1, 1, -1, 1), (1, -1, 1, -1, 1, -1)]
    partners, steps = [], []
    for sg in signs:
        partners.append((lo + np.array(sg[:3], np.float32) * (START * w)).astype(np.float32))
        steps.append((np.array(sg[3:], np.float32) * s * w).astype(np.float32))
    hits = np.zeros(len(b), np.int64)
    for _ in range(rounds):
        for k in range(PARTNERS):
            partners[k] = (partners[k] + steps[k]).astype(np.float32)
            p = partners[k]
            q = (p + w).astype(np.float32)
            hits += np.all((lo <= q) & (p <= hi), axis=1)
    return hits


# --- the other ceiling: what one launch costs from Python ---------------------------------------

@cuda.jit
def touch_one(a):
    """Does (almost) nothing: timed back to back, it measures the cost of a launch itself."""
    if cuda.grid(1) == 0:
        a[0] = a[0]


@cuda.jit
def touch_twelve(a, b, c, d, e, f, g, h, i, j, k, m):
    """The same with twelve array arguments, as many as the emit kernels take."""
    if cuda.grid(1) == 0:
        a[0] = b[0] + c[0] + d[0] + e[0] + f[0] + g[0] + h[0] + i[0] + j[0] + k[0] + m[0]


def compile_examples() -> dict:
    """Example arguments of this module's kernels (the roofline and the launch cost), for
    ``validation.bench.compile_check``."""
    return {aabb_test_peak: (f32(4, 6), 8, i64(4)), touch_one: (f32(1),),
            touch_twelve: tuple(f32(1) for _ in range(12))}
