"""Mass-spring cloth kernels: spring forces, integration, strain limiting, the step's own bookkeeping.

Forces are *gathered* (particle i loops over its own springs in a CSR table)
rather than scattered with atomics: every spring is visited twice, but the
result is deterministic and needs no float atomics.

Explicit integration with stiff springs needs tiny steps; instead the springs are moderately
stiff and strain limiting (Provot 1995) clamps each limited spring to within ``limit`` of its rest
length, which is what keeps a collision from slipping between two stretched-apart particles.  Two
kinds of constraint, both projections of positions:

* ``strain_limit_color``: Gauss-Seidel over the structural and shear springs of one colour (structural
  springs within the limit both ways, shear springs against stretch only: a curtain squeezed by its
  rail shears, and a shear spring that also refused to shorten makes the rows under the rail an
  infeasible set, whose residual the sweeps leave on a structural spring).  A grid's
  springs fall into eight colours (along x, along y and the two diagonals, each split by the parity
  of its first particle's column or row) such that no particle has two springs of one colour, so a
  colour's springs can be projected in parallel without atomics, each moving its two ends by their
  inverse-mass shares, and each colour sees the previous ones' result.  Launched this way a sweep is eight
  launches (``kernels.cloth.sweep_tiled`` does the same sweep in one); it converges several times faster per
  sweep than a Jacobi sweep over all springs;
* ``tether_limit``: each free particle stays within its rest distance (straight across the rest grid,
  which is the path length when the anchor is in the same column, as in a curtain) from its nearest
  pinned particle: a long-range attachment (Kim et al. 2012) at the rest distance, as they publish it
  (``TETHER_SLACK`` = 0).  A Gauss-Seidel sweep moves a correction about two rows (one colour of
  vertical springs, then the other), so below the reach of a step's sweeps a hanging cloth has nothing
  that says it hangs, and falls freely until its springs have used their allowance; the catch then
  lands on a few springs at once and overshoots the limit.  A tether with no slack catches the fall at
  once, in one launch; one that allows the limiters' stretch lets it happen (``figures/PERF_NOTES.md``).

``predict`` keeps the start state, gathers the spring forces and integrates (symplectic Euler), ``commit``
turns the step's end into the next state, ``max_strain`` measures the largest structural strain and
``publish_stats`` hands the step's counts to the host.  All kernels here
are grid-stride loops (``kernels.inputs.stride_launch``): a thread per item on a GPU, one small
block in the simulator.
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda

from ..precision import ONE as _ONE
from ..precision import ZERO as _ZERO
from ..example_args import POINTS, RADII, f32, i32, i64

TPB_CLOTH = 128
STRAIN_SCALE = 1e6  # strain as an integer (millionths) for an atomic maximum
# the limiters aim a little inside the scene's limit, so that what the contact rounds move back (they come last)
# stays within it
STRAIN_AIM = 0.7
# tethers allow no stretch along their path (see the module docstring)
TETHER_SLACK = 0.0
# float32 constants (kernels.precision.ZERO and ONE say why)
_STRAIN_CAP = np.float32(1e6)  # a NaN or runaway strain still fits the integer maximum
_STRAIN_SCALE = np.float32(STRAIN_SCALE)


@cuda.jit(device=True, inline=True)
def spring_force(x, v, spr_off, spr_nbr, spr_rest, spr_k, spr_damp, i):
    """(fx, fy, fz): the force of particle i's springs (row i of the CSR table) on it, damped along each spring."""
    fx = _ZERO
    fy = _ZERO
    fz = _ZERO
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
    # rounded as a float32 force buffer would hold it, so that the step does not depend on where the force lives
    return np.float32(fx), np.float32(fy), np.float32(fz)


@cuda.jit
def predict(x, v, spr_off, spr_nbr, spr_rest, spr_k, spr_damp, inv_mass, gx, gy, gz, dt, drag, group, rest, drive,
            x0, v0, x1):
    """The start of a step in one launch: keep the start state (x0, v0: the step can be redone), gather each free
    particle's spring force (``spring_force``) and integrate (symplectic Euler: v += dt (f/m + g), damped by
    ``drag``; x1 = x + dt v), and set driven particles to their targets.  The force needs only x and v, which
    this launch reads and never writes, so it needs no launch (nor buffer) of its own.

    ``group[i]`` >= 0 names particle i's drive; ``drive[g]`` is that group's affine map this step (3 x 4, in the
    cloth's centred coordinates), applied to the particle's rest position ``rest[i]``.  Pinned particles with
    no drive (inv_mass 0, group -1) stay put."""
    for i in range(cuda.grid(1), x.shape[0], cuda.gridsize(1)):
        for a in range(3):
            x0[i, a] = x[i, a]
            v0[i, a] = v[i, a]
        g = group[i]
        w = inv_mass[i]
        if g >= 0:
            for a in range(3):
                x1[i, a] = (drive[g, a, 0] * rest[i, 0] + drive[g, a, 1] * rest[i, 1] + drive[g, a, 2] * rest[i, 2]
                            + drive[g, a, 3])
        elif w == 0.0:
            for a in range(3):
                x1[i, a] = x[i, a]
        else:
            fx, fy, fz = spring_force(x, v, spr_off, spr_nbr, spr_rest, spr_k, spr_damp, i)
            keep = _ONE - drag
            x1[i, 0] = x[i, 0] + dt * ((v[i, 0] + dt * (fx * w + gx)) * keep)
            x1[i, 1] = x[i, 1] + dt * ((v[i, 1] + dt * (fy * w + gy)) * keep)
            x1[i, 2] = x[i, 2] + dt * ((v[i, 2] + dt * (fz * w + gz)) * keep)


@cuda.jit(device=True, inline=True)
def project_spring(x, a, b, wa, wb, rest, stretch, compress):
    """Move particles a and b of x (global or shared memory) by their inverse-mass shares so that their distance
    lies in [1 - compress, 1 + stretch] x rest.  The one projection every strain sweep uses."""
    w = wa + wb
    if w == 0.0:
        return
    dx = x[b, 0] - x[a, 0]
    dy = x[b, 1] - x[a, 1]
    dz = x[b, 2] - x[a, 2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length == 0.0:
        return
    target = min(max(length, rest * (_ONE - compress)), rest * (_ONE + stretch))
    if target == length:
        return
    s = (length - target) / (length * w)
    x[a, 0] += wa * s * dx
    x[a, 1] += wa * s * dy
    x[a, 2] += wa * s * dz
    x[b, 0] -= wb * s * dx
    x[b, 1] -= wb * s * dy
    x[b, 2] -= wb * s * dz


@cuda.jit
def strain_limit_color(x, springs, rest, stretch, compress, inv_mass):
    """Project every spring of one colour (no particle twice) into [1 - compress, 1 + stretch] x rest, in place."""
    for e in range(cuda.grid(1), springs.shape[0], cuda.gridsize(1)):
        a = springs[e, 0]
        b = springs[e, 1]
        project_spring(x, a, b, inv_mass[a], inv_mass[b], rest[e], stretch, compress)


@cuda.jit(device=True, inline=True)
def tether_to(x, i, px, py, pz, length, limit):
    """Particle i of x (global or shared memory) back within length (1 + limit) of its anchor at (px, py, pz)."""
    dx = x[i, 0] - px
    dy = x[i, 1] - py
    dz = x[i, 2] - pz
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    reach = length * (_ONE + limit)
    if d > reach:
        s = reach / d
        x[i, 0] = px + s * dx
        x[i, 1] = py + s * dy
        x[i, 2] = pz + s * dz


@cuda.jit
def tether_limit(x, anchor, length, limit):
    """Free particle i stays within length[i] (1 + limit) of its pinned anchor (anchor[i] < 0: none), in place."""
    for i in range(cuda.grid(1), x.shape[0], cuda.gridsize(1)):
        p = anchor[i]
        if p >= 0:
            tether_to(x, i, x[p, 0], x[p, 1], x[p, 2], length[i], limit)


@cuda.jit
def commit(x0, x1, inv_dt, x, v):
    """End of a step: the velocity is the step's displacement over dt; the end positions become the state."""
    for i in range(cuda.grid(1), x0.shape[0], cuda.gridsize(1)):
        for a in range(3):
            v[i, a] = (x1[i, a] - x0[i, a]) * inv_dt
            x[i, a] = x1[i, a]


@cuda.jit
def copy_points(src, dst):
    for i in range(cuda.grid(1), src.shape[0], cuda.gridsize(1)):
        for a in range(3):
            dst[i, a] = src[i, a]


@cuda.jit
def max_strain(x, springs, rest, stats, slot):
    """stats[slot] = max over the given springs of |length / rest - 1|, in millionths (an integer atomic maximum)."""
    for e in range(cuda.grid(1), springs.shape[0], cuda.gridsize(1)):
        a = springs[e, 0]
        b = springs[e, 1]
        dx = x[a, 0] - x[b, 0]
        dy = x[a, 1] - x[b, 1]
        dz = x[a, 2] - x[b, 2]
        strain = abs(math.sqrt(dx * dx + dy * dy + dz * dz) / rest[e] - _ONE)
        if not strain <= _STRAIN_CAP:  # a NaN too: min() would keep it in the simulator, drop it on a GPU
            strain = _STRAIN_CAP
        cuda.atomic.max(stats, slot, int(strain * _STRAIN_SCALE))


@cuda.jit
def publish_stats(stats, mapped):
    """The step's statistics, accumulated in device memory, copied once into mapped host memory for the host to
    read, and set back to zero for the next step (they start at zero, so no step needs a launch to clear them).
    Atomics on mapped memory cross the bus one by one: a maximum over 47K springs that way cost the H100 about
    55 ms a step."""
    for k in range(cuda.grid(1), stats.shape[0], cuda.gridsize(1)):
        mapped[k] = stats[k]
        stats[k] = 0


def compile_examples() -> dict:
    """Example arguments of the step's kernels (the cloth's, no method's), for ``validation.bench.compile_check``."""
    pts, rad = POINTS, RADII
    return {
        predict: (pts, pts, i64(5), i32(8), f32(8), f32(8), f32(8), rad, np.float32(0), np.float32(0),
                  np.float32(-9.8), np.float32(1e-3), np.float32(0.002), i32(4), pts, f32(1, 3, 4), pts, pts, pts),
        strain_limit_color: (pts, i32(2, 2), f32(2), np.float32(0.07), np.float32(1.0), rad),
        tether_limit: (pts, i32(4), f32(4), np.float32(0.1)),
        copy_points: (pts, pts),
        commit: (pts, pts, np.float32(400.0), pts, pts),
        max_strain: (pts, i32(2, 2), f32(2), i64(4), 2),
        publish_stats: (i64(4), i64(4)),
    }
