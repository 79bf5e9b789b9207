"""Collision response for the pairs ``detect`` reports: a position correction at the time of impact.

For a pair (i, j) that touches at time t with contact normal n (from j to i at
time t), the part of their relative motion along n that is left after t, if it
closes the gap, is removed, and a pair that already overlapped at the start is
pushed apart to the contact distance 2R.  The correction is shared by inverse
mass; a particle with several contacts moves by the *average* of its corrections
(Jacobi, as in position-based dynamics), which keeps stacked contacts stable.

What it does not guarantee: one round can push a particle into a third one, so
the driver re-runs detection and response for a few rounds; friction is ignored
(tangential motion is kept); and only particles are kept apart, so a fast
particle can still cross a triangle between spheres when R is small (that is
exactly what the radius sweep measures).
"""

from __future__ import annotations

import math

from numba import cuda

TPB_RESPONSE = 128


@cuda.jit
def accumulate_corrections(x0, x1, pairs, toi, inv_mass, contact_distance, dx, hits):
    k = cuda.grid(1)
    if k >= pairs.shape[0]:
        return
    i = pairs[k, 0]
    j = pairs[k, 1]
    wi = inv_mass[i]
    wj = inv_mass[j]
    w = wi + wj
    if w == 0.0:
        return
    t = toi[k]
    nx = (x0[i, 0] + t * (x1[i, 0] - x0[i, 0])) - (x0[j, 0] + t * (x1[j, 0] - x0[j, 0]))
    ny = (x0[i, 1] + t * (x1[i, 1] - x0[i, 1])) - (x0[j, 1] + t * (x1[j, 1] - x0[j, 1]))
    nz = (x0[i, 2] + t * (x1[i, 2] - x0[i, 2])) - (x0[j, 2] + t * (x1[j, 2] - x0[j, 2]))
    dist = math.sqrt(nx * nx + ny * ny + nz * nz)
    if dist == 0.0:
        return  # coincident centres: no normal to push along
    nx /= dist
    ny /= dist
    nz /= dist
    closing = ((x1[i, 0] - x0[i, 0]) - (x1[j, 0] - x0[j, 0])) * nx \
        + ((x1[i, 1] - x0[i, 1]) - (x1[j, 1] - x0[j, 1])) * ny \
        + ((x1[i, 2] - x0[i, 2]) - (x1[j, 2] - x0[j, 2])) * nz
    push = -min((1.0 - t) * closing, 0.0) + max(contact_distance - dist, 0.0)
    if push <= 0.0:
        return
    si = push * wi / w
    sj = push * wj / w
    cuda.atomic.add(dx, (i, 0), si * nx)
    cuda.atomic.add(dx, (i, 1), si * ny)
    cuda.atomic.add(dx, (i, 2), si * nz)
    cuda.atomic.add(dx, (j, 0), -sj * nx)
    cuda.atomic.add(dx, (j, 1), -sj * ny)
    cuda.atomic.add(dx, (j, 2), -sj * nz)
    cuda.atomic.add(hits, i, 1)
    cuda.atomic.add(hits, j, 1)


@cuda.jit
def apply_corrections(x1, dx, hits):
    i = cuda.grid(1)
    if i < x1.shape[0] and hits[i] > 0:
        for a in range(3):
            x1[i, a] += dx[i, a] / hits[i]
