"""Stage 1: per-particle swept-sphere AABBs (the paper's ``tex_ABmin`` / ``tex_ABmax``).

A sphere of radius R whose centre moves linearly from x0 to x1 stays inside the
box ``min(x0, x1) - R .. max(x0, x1) + R`` on every axis.  R may differ per
particle (``radius`` is an (n,) array; a single R is passed as a constant array).  Two particles whose
boxes are disjoint cannot touch this step: that is all the culling there is.

Two things beyond the paper, both in the one device function every bounds kernel calls:

* the box is rounded *outward* by ``BOX_PAD_ULPS`` float32 ulps of the particle's magnitude
  (``kernels.precision``), so a box computed in float32 always contains the exact float64 box
  and no overlap float64 sees can be lost;
* the inputs are checked where they are read: a NaN or inf position, a radius outside the
  certified domain (``kernels.precision``: 2^-100 to 1e37), or a particle whose magnitude passes
  ``MAGNITUDE_LIMIT`` sets a flag in the frame's status buffer (``kernels.status``), so device
  arrays are checked on the device, for free.
"""

from __future__ import annotations

import math

from numba import cuda

from .precision import BOX_PAD, MAGNITUDE_LIMIT, RADIUS_MAX32, RADIUS_MIN32, particle_magnitude
from .status import STATUS_BAD_RADIUS, STATUS_BAD_RANGE, STATUS_BAD_X0, STATUS_BAD_X1, flag

TPB_BOUNDS = 128


@cuda.jit(device=True, inline=True)
def check_inputs(x0, x1, radius, i, magnitude, status):
    r = radius[i]
    if not (RADIUS_MIN32 <= r <= RADIUS_MAX32):  # the certified domain (kernels.precision); NaN fails it too
        flag(status, STATUS_BAD_RADIUS)
    for a in range(3):
        if not math.isfinite(x0[i, a]):
            flag(status, STATUS_BAD_X0)
        if not math.isfinite(x1[i, a]):
            flag(status, STATUS_BAD_X1)
    if not magnitude <= MAGNITUDE_LIMIT:
        flag(status, STATUS_BAD_RANGE)


@cuda.jit(device=True, inline=True)
def write_swept_bounds(x0, x1, radius, lo, hi, i, status):
    """Row i of lo/hi, rounded outward; shared with the kernels that fuse other work into the bounds pass."""
    magnitude = particle_magnitude(x0, x1, radius, i)
    check_inputs(x0, x1, radius, i, magnitude, status)
    reach = radius[i] + BOX_PAD * magnitude
    for axis in range(3):
        a = x0[i, axis]
        b = x1[i, axis]
        lo[i, axis] = min(a, b) - reach
        hi[i, axis] = max(a, b) + reach


@cuda.jit
def swept_sphere_bounds(x0, x1, radius, lo, hi, status):
    i = cuda.grid(1)
    if i < x0.shape[0]:
        write_swept_bounds(x0, x1, radius, lo, hi, i, status)
