"""Mass-spring cloth kernels: spring forces, symplectic Euler, strain limiting (one thread per particle).

Forces are *gathered* (particle i loops over its own springs in a CSR table)
rather than scattered with atomics: every spring is visited twice, but the
result is deterministic and needs no float atomics.

Explicit integration with stiff springs needs tiny steps; instead the springs
are moderately stiff and a few Jacobi iterations of strain limiting (Provot
1995) clamp each limited spring to within ``limit`` of its rest length, which is
what keeps a collision from slipping between two stretched-apart particles.
"""

from __future__ import annotations

import math

from numba import cuda

TPB_CLOTH = 128


@cuda.jit
def spring_forces(x, v, spr_off, spr_nbr, spr_rest, spr_k, spr_damp, f):
    i = cuda.grid(1)
    if i >= x.shape[0]:
        return
    fx = 0.0
    fy = 0.0
    fz = 0.0
    for e in range(spr_off[i], spr_off[i + 1]):
        j = spr_nbr[e]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length > 0.0:
            dx /= length
            dy /= length
            dz /= length
            closing = (v[j, 0] - v[i, 0]) * dx + (v[j, 1] - v[i, 1]) * dy + (v[j, 2] - v[i, 2]) * dz
            mag = spr_k[e] * (length - spr_rest[e]) + spr_damp[e] * closing
            fx += mag * dx
            fy += mag * dy
            fz += mag * dz
    f[i, 0] = fx
    f[i, 1] = fy
    f[i, 2] = fz


@cuda.jit
def symplectic_euler(x, v, f, inv_mass, gx, gy, gz, dt, drag, x_new, v_new):
    """v += dt (f/m + g), damped by ``drag`` per step; x_new = x + dt v.  Pinned (inv_mass 0) stay put."""
    i = cuda.grid(1)
    if i >= x.shape[0]:
        return
    w = inv_mass[i]
    if w == 0.0:
        for a in range(3):
            v_new[i, a] = 0.0
            x_new[i, a] = x[i, a]
        return
    keep = 1.0 - drag
    vx = (v[i, 0] + dt * (f[i, 0] * w + gx)) * keep
    vy = (v[i, 1] + dt * (f[i, 1] * w + gy)) * keep
    vz = (v[i, 2] + dt * (f[i, 2] * w + gz)) * keep
    v_new[i, 0] = vx
    v_new[i, 1] = vy
    v_new[i, 2] = vz
    x_new[i, 0] = x[i, 0] + dt * vx
    x_new[i, 1] = x[i, 1] + dt * vy
    x_new[i, 2] = x[i, 2] + dt * vz


# Jacobi over-relaxation factor: each particle moves by RELAX / (its number of
# limited springs) times the sum of its springs' corrections.  Dividing by the
# fixed degree, not by the number of springs that happen to be violated, keeps
# the update continuous in x (a spring crossing its limit by one ulp changes
# nothing), so float32 on the device tracks a float64 reference.
STRAIN_RELAX = 2.0


@cuda.jit
def strain_limit(x_in, spr_off, spr_nbr, spr_rest, spr_limit, inv_mass, x_out):
    """One Jacobi sweep pulling limited springs back inside [1 - l, 1 + l] x rest length."""
    i = cuda.grid(1)
    if i >= x_in.shape[0]:
        return
    wi = inv_mass[i]
    cx = 0.0
    cy = 0.0
    cz = 0.0
    degree = 0
    if wi > 0.0:
        for e in range(spr_off[i], spr_off[i + 1]):
            lim = spr_limit[e]
            if lim <= 0.0:
                continue
            degree += 1
            j = spr_nbr[e]
            wj = inv_mass[j]
            dx = x_in[j, 0] - x_in[i, 0]
            dy = x_in[j, 1] - x_in[i, 1]
            dz = x_in[j, 2] - x_in[i, 2]
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            rest = spr_rest[e]
            target = min(max(length, rest * (1.0 - lim)), rest * (1.0 + lim))
            if length > 0.0:
                share = wi / (wi + wj) * (length - target) / length
                cx += share * dx
                cy += share * dy
                cz += share * dz
    scale = STRAIN_RELAX / degree if degree > 0 else 0.0
    x_out[i, 0] = x_in[i, 0] + scale * cx
    x_out[i, 1] = x_in[i, 1] + scale * cy
    x_out[i, 2] = x_in[i, 2] + scale * cz


@cuda.jit
def velocity_from_positions(x0, x1, inv_dt, v):
    i = cuda.grid(1)
    if i < x0.shape[0]:
        for a in range(3):
            v[i, a] = (x1[i, a] - x0[i, a]) * inv_dt
