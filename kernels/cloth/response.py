"""Collision response: inelastic contact at the time of impact, solved as position projections on the candidates.

For a candidate pair (i, j) with relative start position p0 and end position p1 (so relative motion
dv = p1 - p0 over the step), the spheres first touch at the time t at which |p0 + t dv| reaches the
contact distance r (``kernels.toi``).  An inelastic impact removes the approaching part of the
relative velocity along the contact normal n = (p0 + t dv) / r for the rest of the step, so the end
position moves by ``-(1 - t) (dv . n) n``: the pair then slides on each other instead of passing
through.  The move is shared by inverse mass.  A pair whose end positions are still closer than r
(rounding, or a second contact) is pushed apart to r along its end direction.

Each particle may sit in several contacts.  All projections of a round are computed from the same
positions (Jacobi) and accumulated per particle as a small least-squares system (``least_squares_move``,
which ``apply_projection`` applies, or the tiled sweep of ``kernels.cloth.sweep_tiled`` as it loads the next round):
with one contact that is the contact's correction; with several it satisfies all of them where they
agree, where a plain average (position-based dynamics' usual choice) would close only a fraction of a
resting particle's pocket per round.  The cloth step (``validation.sim.cloth``) interleaves these rounds
with strain-limiting sweeps, so that neither undoes the other, and runs a fixed number of them on a
candidate list detected once per step with an inflated radius; a pair that began the step closer than
r is moved apart along its start direction, at most ``SEPARATE_PER_STEP`` r a step.

The contact distance carries a small safety factor (``CONTACT_SAFETY``): projecting to exactly r would
leave pairs at r that the certified detection (which inflates r by its own float32 pad, see
``kernels.precision``) still reports.

What it does not guarantee on its own: a projection can push a particle into a third one the
candidate list does not hold; the cloth step therefore detects again after the rounds (exactly, with
R), and a particle still colliding then keeps its start position for the step (the fail-safe).
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda

from ..inputs import stride_launch
from ..precision import ONE as _ONE
from ..precision import ZERO as _ZERO
from ..toi import NO_CONTACT, toi_from_relative
from ..example_args import POINTS, RADII, f32, i8, i64

TPB_RESPONSE = 128
# project to r (1 + this): clear of the detection's float32 pad (a few 1e-6 r) and of what the strain sweep that
# follows a round moves back (a fraction of a percent of r)
CONTACT_SAFETY = 1e-2
SEPARATE_PER_STEP = 0.1  # a pair that began the step overlapping is moved apart by at most this times r a step
LEAST_SQUARES_EPS = 1e-2
# float32 constants (kernels.precision.ZERO and ONE say why)
_CONTACT_SCALE = np.float32(1.0 + CONTACT_SAFETY)
_SEPARATE = np.float32(SEPARATE_PER_STEP)
_EPS = np.float32(LEAST_SQUARES_EPS)


@cuda.jit(device=True, inline=True)
def add_contact(normal_sum, rhs, p, share, cx, cy, cz):
    """Particle p must move by ``share * c`` along c's direction: n n^T into its normal matrix, share |c| n into
    its right-hand side (the least-squares system ``apply_projection`` solves)."""
    c = math.sqrt(cx * cx + cy * cy + cz * cz)
    nx = cx / c
    ny = cy / c
    nz = cz / c
    cuda.atomic.add(normal_sum, (p, 0), nx * nx)
    cuda.atomic.add(normal_sum, (p, 1), ny * ny)
    cuda.atomic.add(normal_sum, (p, 2), nz * nz)
    cuda.atomic.add(normal_sum, (p, 3), nx * ny)
    cuda.atomic.add(normal_sum, (p, 4), nx * nz)
    cuda.atomic.add(normal_sum, (p, 5), ny * nz)
    m = share * c
    cuda.atomic.add(rhs, (p, 0), m * nx)
    cuda.atomic.add(rhs, (p, 1), m * ny)
    cuda.atomic.add(rhs, (p, 2), m * nz)


@cuda.jit(device=True, inline=True)
def push(normal_sum, rhs, inv_mass, i, j, px, py, pz):
    """The relative correction p of (i - j), shared by inverse mass between the two particles' systems."""
    wi = inv_mass[i]
    wj = inv_mass[j]
    w = wi + wj
    if w == 0.0:
        return
    if wi > 0.0:
        add_contact(normal_sum, rhs, i, wi / w, px, py, pz)
    if wj > 0.0:
        add_contact(normal_sum, rhs, j, wj / w, -px, -py, -pz)


@cuda.jit
def project_contacts(x0, x1, pairs, m_of, inv_mass, radius, normal_sum, rhs):
    """One projection of every candidate slot k < m (m = ``m_of[m_of.shape[0] - 1]``: the scan's total, read
    on the device, so a captured step needs no host read)."""
    for k in range(cuda.grid(1), min(m_of[m_of.shape[0] - 1], pairs.shape[0]), cuda.gridsize(1)):
        project_pair(x0, x1, pairs, inv_mass, radius, normal_sum, rhs, k)


@cuda.jit(device=True, inline=True)
def project_pair(x0, x1, pairs, inv_mass, radius, normal_sum, rhs, k):
    i = pairs[k, 0]
    j = pairs[k, 1]
    r = (radius[i] + radius[j]) * _CONTACT_SCALE
    p0x = x0[i, 0] - x0[j, 0]
    p0y = x0[i, 1] - x0[j, 1]
    p0z = x0[i, 2] - x0[j, 2]
    p1x = x1[i, 0] - x1[j, 0]
    p1y = x1[i, 1] - x1[j, 1]
    p1z = x1[i, 2] - x1[j, 2]
    dvx = p1x - p0x
    dvy = p1y - p0y
    dvz = p1z - p0z
    d0 = math.sqrt(p0x * p0x + p0y * p0y + p0z * p0z)
    if d0 < r:
        # within the contact shell at the start (or overlapping): contact at t = 0 along the start direction.
        # Removing the motion's approaching part along that fixed normal keeps p(t) . n, and so |p(t)|, from
        # falling below d0 anywhere on the step's straight path
        t = np.float32(0.0)
        if d0 == 0.0:
            return  # coincident: no direction to separate along
        nx = p0x / d0
        ny = p0y / d0
        nz = p0z / d0
    else:
        t = toi_from_relative(p0x, p0y, p0z, dvx, dvy, dvz, r)
        nx = _ZERO
        ny = _ZERO
        nz = _ZERO
        if t != NO_CONTACT:  # (inf times a zero component would be NaN)
            nx = (p0x + t * dvx) / r
            ny = (p0y + t * dvy) / r
            nz = (p0z + t * dvz) / r
    cx = _ZERO
    cy = _ZERO
    cz = _ZERO
    if t != NO_CONTACT:
        closing = dvx * nx + dvy * ny + dvz * nz
        if closing < 0.0:
            s = -(_ONE - t) * closing
            cx = s * nx
            cy = s * ny
            cz = s * nz
    ex = p1x + cx
    ey = p1y + cy
    ez = p1z + cz
    if d0 < r:
        # began within the shell: out along the fixed start normal, to r, or by SEPARATE_PER_STEP r this step
        along = ex * nx + ey * ny + ez * nz
        goal = min(r, d0 + _SEPARATE * r)
        if along < goal:
            cx += (goal - along) * nx
            cy += (goal - along) * ny
            cz += (goal - along) * nz
    else:
        d1 = math.sqrt(ex * ex + ey * ey + ez * ez)
        if 0.0 < d1 < r:  # still overlapping at the end: out to the contact distance along the end direction
            s = (r - d1) / d1
            cx += s * ex
            cy += s * ey
            cz += s * ez
    if cx != 0.0 or cy != 0.0 or cz != 0.0:
        push(normal_sum, rhs, inv_mass, i, j, cx, cy, cz)


@cuda.jit(device=True, inline=True)
def has_contacts(normal_sum, i):
    """Whether particle i was given a contact this round.  Each contact adds a unit normal's n n^T, whose trace
    is 1, so a zero trace is none.  (One diagonal entry is not enough: a contact straight along y or z has
    n_x = 0 exactly, as a grid cloth falling onto a particle below it does.)"""
    return normal_sum[i, 0] + normal_sum[i, 1] + normal_sum[i, 2] != 0.0


@cuda.jit(device=True, inline=True)
def least_squares_move(normal_sum, rhs, i):
    """(touched, dx, dy, dz): particle i's least-squares solution of its contacts, (A + eps I) d = b with
    A = sum n n^T, b = sum (share |c|) n; touched is False where it has no contact this round (then, and where
    the solve fails, d = 0).

    With one contact this is the contact's own correction; with several it satisfies them all where they
    agree (a particle resting in a pocket of four spheres goes straight up), which a plain average of the
    corrections does only a little per round.  eps keeps A invertible (one or two contacts are rank one
    or two) and damps each correction by about eps."""
    if not has_contacts(normal_sum, i):
        return False, _ZERO, _ZERO, _ZERO
    a00 = normal_sum[i, 0] + _EPS
    a11 = normal_sum[i, 1] + _EPS
    a22 = normal_sum[i, 2] + _EPS
    a01 = normal_sum[i, 3]
    a02 = normal_sum[i, 4]
    a12 = normal_sum[i, 5]
    b0 = rhs[i, 0]
    b1 = rhs[i, 1]
    b2 = rhs[i, 2]
    # A + eps I is positive definite with condition up to (contacts + eps) / eps, so it is solved by L D L^T
    # (no pivoting needed), whose float32 error grows with that condition.  The adjugate, which this replaced,
    # forms a determinant of size eps^2 from entries of size 1 and lost four digits of a lone contact's move
    # (measured: 1.9e-4 relative at worst against 9.4e-6; figures/PERF_NOTES.md)
    d0 = a00
    l10 = a01 / d0
    l20 = a02 / d0
    d1 = a11 - l10 * a01
    m12 = a12 - l20 * a01
    l21 = m12 / d1
    d2 = a22 - l20 * a02 - l21 * m12
    if d1 > _ZERO and d2 > _ZERO:
        y1 = b1 - l10 * b0
        y2 = b2 - l20 * b0 - l21 * y1
        z2 = y2 / d2
        z1 = y1 / d1 - l21 * z2
        z0 = b0 / d0 - l10 * z1 - l20 * z2
        return True, z0, z1, z2
    return True, _ZERO, _ZERO, _ZERO


@cuda.jit(device=True, inline=True)
def clear_contacts(normal_sum, rhs, i):
    """Particle i's accumulators back to zero for the next round."""
    for c in range(6):
        normal_sum[i, c] = 0.0
    for c in range(3):
        rhs[i, c] = 0.0


@cuda.jit
def apply_projection(x1, normal_sum, rhs):
    """Each particle moves by the least-squares solution of its contacts (``least_squares_move``); then the
    accumulators back to zero for the next round."""
    for i in range(cuda.grid(1), x1.shape[0], cuda.gridsize(1)):
        touched, dx, dy, dz = least_squares_move(normal_sum, rhs, i)
        if touched:
            x1[i, 0] += dx
            x1[i, 1] += dy
            x1[i, 2] += dz
            clear_contacts(normal_sum, rhs, i)


def launch_project_contacts(stream, x0, x1, pairs, m_of, inv_mass, radius, normal_sum, rhs, slots: int) -> None:
    """Every candidate slot projected into the accumulators (``project_contacts``), over ``slots`` threads'
    worth of slots, of which the first ``m_of[-1]`` are read."""
    stride_launch(project_contacts, slots, TPB_RESPONSE, stream, x0, x1, pairs, m_of, inv_mass, radius, normal_sum,
                  rhs)


def launch_contact_round(stream, x0, x1, pairs, m_of, inv_mass, radius, normal_sum, rhs, slots: int) -> None:
    """One contact round on ``stream``: every candidate slot projected (``launch_project_contacts``), then each
    particle's least-squares move (``apply_projection``, which leaves the accumulators at zero).  The cloth
    step's colour-by-colour path and the tests launch a round through this one function (the tiled sweep applies
    the moves itself; lesson 9 launches the two kernels apart, to print the sums between)."""
    launch_project_contacts(stream, x0, x1, pairs, m_of, inv_mass, radius, normal_sum, rhs, slots)
    stride_launch(apply_projection, x1.shape[0], TPB_RESPONSE, stream, x1, normal_sum, rhs)


@cuda.jit
def freeze_colliding(x0, pairs, toi, m_of, inv_mass, radius, frozen):
    """Fail-safe: mark both particles of every slot that still collides (toi <= 1) after the rounds, among the
    pairs that were apart at the start (pairs that began the step overlapping are being separated by the
    rounds, a step at a time)."""
    for k in range(cuda.grid(1), min(m_of[m_of.shape[0] - 1], pairs.shape[0]), cuda.gridsize(1)):
        if toi[k] <= 1.0:
            i = pairs[k, 0]
            j = pairs[k, 1]
            r = radius[i] + radius[j]
            d0 = _ZERO
            for a in range(3):
                u = x0[i, a] - x0[j, a]
                d0 += u * u  # (u ** 2 of a float32 compiles to a generic power loop)
            if d0 >= r * r:
                if inv_mass[i] > 0.0:
                    frozen[i] = 1
                if inv_mass[j] > 0.0:
                    frozen[j] = 1


@cuda.jit
def apply_freeze(x0, x1, frozen, stats, slot):
    """Frozen particles keep their start position (zero motion was collision-free); counts them in stats."""
    for i in range(cuda.grid(1), x1.shape[0], cuda.gridsize(1)):
        if frozen[i]:
            for a in range(3):
                x1[i, a] = x0[i, a]
            frozen[i] = 0
            cuda.atomic.add(stats, slot, 1)


@cuda.jit
def count_end_overlaps(x0, x1, pairs, m_of, radius, stats, slot):
    """Pairs among the candidates that were apart at the start and overlap at the end (must stay 0)."""
    for k in range(cuda.grid(1), min(m_of[m_of.shape[0] - 1], pairs.shape[0]), cuda.gridsize(1)):
        i = pairs[k, 0]
        j = pairs[k, 1]
        r = radius[i] + radius[j]
        d0 = _ZERO
        d1 = _ZERO
        for a in range(3):
            u = x0[i, a] - x0[j, a]
            w = x1[i, a] - x1[j, a]
            d0 += u * u
            d1 += w * w
        if d0 >= r * r and d1 < r * r:
            cuda.atomic.add(stats, slot, 1)


def compile_examples() -> dict:
    """Example arguments of the contact response's kernels (the cloth's), for ``validation.bench.compile_check``."""
    pts, rad, pairs = POINTS, RADII, i64(3, 2)
    return {
        project_contacts: (pts, pts, pairs, i64(5), rad, rad, f32(4, 6), pts),
        apply_projection: (pts, f32(4, 6), pts),
        freeze_colliding: (pts, pairs, f32(3), i64(5), rad, rad, i8(4)),
        apply_freeze: (pts, pts, i8(4), i64(4), 0),
        count_end_overlaps: (pts, pts, pairs, i64(5), rad, i64(4), 1),
    }
