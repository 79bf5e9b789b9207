"""Stage 1: per-particle swept-sphere AABBs (the paper's ``tex_ABmin`` / ``tex_ABmax``).

A sphere of radius R whose centre moves linearly from x0 to x1 stays inside the
box ``min(x0, x1) - R .. max(x0, x1) + R`` on every axis.  R may differ per
particle (``radius`` is an (n,) array; a single R is passed as a constant array).  Two particles whose
boxes are disjoint cannot touch this step: that is all the culling there is.
"""

from __future__ import annotations

from numba import cuda

TPB_BOUNDS = 128


@cuda.jit(device=True, inline=True)
def write_swept_bounds(x0, x1, radius, lo, hi, i):
    """Row i of lo/hi; shared with the kernels that fuse other work into the bounds pass."""
    for axis in range(3):
        a = x0[i, axis]
        b = x1[i, axis]
        lo[i, axis] = min(a, b) - radius[i]
        hi[i, axis] = max(a, b) + radius[i]


@cuda.jit
def swept_sphere_bounds(x0, x1, radius, lo, hi):
    i = cuda.grid(1)
    if i < x0.shape[0]:
        write_swept_bounds(x0, x1, radius, lo, hi, i)
