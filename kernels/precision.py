"""Certified float32: the error bound of every quantity the device compares, and how it is rounded outward.

The device computes in float32; the reference (and the truth a user means) is the float64 input.
Instead of hoping the two agree, every comparison the device makes is widened by a bound on its own
rounding error, so that **the device never misses a pair that float64 finds**, on any method.  The
price is a few extra pairs, each within a bound that depends only on its own two particles.

Notation: ``u = 2^-24`` (the unit roundoff of float32), ``y`` a centred float64 coordinate
(``x - origin``), ``a = fl32(y)`` its rounding, ``rho = fl32(R)``.  Each float32 operation
rounds to nearest, so ``fl(a op b) = (a op b)(1 + d)`` with ``|d| <= u``.

**The magnitude of a particle.**  Every bound below is a multiple of

    M_i = max(|a0_i|, |a1_i|) over the three axes  +  rho_i,

the largest coordinate the particle's arithmetic touches.  It is computed on the device from the
float32 values themselves (``particle_magnitude``); the checker recomputes it in float64
(``magnitudes``); the two differ by at most ``2u M_i``, which the slack below absorbs.

**Box bounds (stage 1).**  The exact box is ``lo_T = min(y0, y1) - R``.  Rounding the inputs costs
``|a - y| <= u|y|`` and ``|rho - R| <= u R``.  The kernel widens the radius by a pad
``p = BOX_PAD_ULPS u M`` (a power of two times u, so that product is exact), ``reach = fl(rho + p)``,
and stores ``lo = fl(min(a0, a1) - reach)``: two more roundings, each ``<= u M (1 + 8u)``.  All four
errors together are at most ``4u M`` (to first order), so with ``BOX_PAD_ULPS = 8`` the stored
``lo`` lies at least ``4u M`` *below* ``lo_T`` and at most ``12u M`` below it.  The same holds above
``hi``.  The box test itself (``lo_i <= hi_j``) compares stored floats exactly, so

    true boxes overlap  =>  device boxes overlap                (no false negative)
    device boxes overlap, true ones do not  =>  gap <= 12u (M_i + M_j) < BOX_BOUND_ULPS u (M_i + M_j)

**Sphere contact and time of impact (stage 4).**  The relative trajectory ``d(t) = d0 + t dv`` is
built from the rounded coordinates with a handful of subtractions: each component of ``d0`` is off
by at most ``3u (M_i + M_j)``, each of ``dv`` by ``6u (M_i + M_j)``, so over t in [0, 1] the
computed trajectory is within ``E <= 9 sqrt(3) u (M_i + M_j) ~ 16u (M_i + M_j)`` of the true one
(all errors aligned; typically a few u).  The root finder (``kernels.toi``: the discriminant by
Lagrange's identity, the citardauq root, ``c`` as a product) has no cancellation, so to first order
its rounding moves the answer as a change of the contact distance by a few ``u (M_i + M_j)``.  One
case is not first order: a pair that grazes at contact distance with a tiny relative speed, where
``c``, ``b`` and the discriminant are all rounding noise; there the computed root can land anywhere
in the window where the spheres are within a few ulps of touching (seen: t = 0.105 for a pair whose
closest approach is at t = 0.0001, 2e-9 outside contact).  Inflating the contact distance turns such
a pair into one that clearly touches (``c < 0`` at the start, or a discriminant far above its noise),
which is why the pad must exceed the noise, not merely the trajectory error.  The device solves with

    r' = rho_i + rho_j + q,    q = CONTACT_PAD_ULPS u (M_i + M_j),   CONTACT_PAD_ULPS = 16,

which covers the worst-case trajectory error E and, measured on 3.6 million adversarial near-contact
cases in a float32 model of ``kernels.toi`` (``figures/PERF_NOTES.md``, precision), holds where pads
of 1 and 2 ulps miss pairs and return late times, with a factor of four to spare.  A larger sphere
touches no later, so:

    true spheres meet at t_ref   =>  device reports the pair, with t_dev <= t_ref (+ rounding of t)
    device reports the pair      =>  true closest approach <= R_i + R_j + 2q
    t_dev >= t_ref(R_i + R_j + 2q), the first contact time of spheres inflated by 2q

The first and last lines are what ``validation.checks`` enforces per pair: misses are never
allowed; an extra pair, an early time, a late time each only within their own pair's bound.  The
time of impact is therefore *conservative*: it may come early, by the time the pair needs to close
2q, never late (beyond ``TOI_SLACK``, the rounding of the final division).  A root that lands in
(1, 1 + TOI_SLACK] is reported as t = 1.

**What it costs.**  A cloth centred near the origin with coordinates up to 1 m has ``M ~ 1``:
boxes grow by ``8u ~ 5e-7`` m and contact distances by ``2 x 16u ~ 2e-6`` m, against R of a few
millimetres.  A particle parked 1e6 m away has ``M ~ 1e6``: its own bounds grow to about 0.5 m and
2 m, and nobody else's change: an outlier loses its own precision only (the origin is a robust
centre of the bulk, ``kernels.frame.robust_centre``).

**The range.**  Coordinates farther than ``FLOAT32_RANGE`` from the origin, or radii beyond it, are
refused on the host (``kernels.frame``); on the device a particle whose magnitude passes
``MAGNITUDE_LIMIT`` sets a status flag.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

U32 = 2.0 ** -24  # unit roundoff of float32 (half an ulp of 1)
BOX_PAD_ULPS = 8
BOX_BOUND_ULPS = 16  # what the checker allows per particle for an extra candidate (12 derived, plus slack)
CONTACT_PAD_ULPS = 16
CONTACT_BOUND_ULPS = 2 * CONTACT_PAD_ULPS  # an extra pair's closest approach beyond R_i + R_j, per unit M_i + M_j
TOI_SLACK = 2.0 ** -20  # rounding of the final division of the root (t <= 1): about 16u
# Largest |coordinate| after centring, and largest radius, the host accepts; the device flags a particle whose
# magnitude M (coordinate plus radius) passes twice that.  Boxes and their sides then stay finite in float32.
FLOAT32_RANGE = 1.0e37
MAGNITUDE_LIMIT = np.float32(2 * FLOAT32_RANGE)

# float32 zero and one for kernels: Numba types a bare 0.0 or 1.0 as float64, which turns float32 arithmetic
# into float64 on a GPU (validation.bench.compile_check refuses it), while the simulator under NumPy 2 keeps float32
ZERO = np.float32(0.0)
ONE = np.float32(1.0)

BOX_PAD = np.float32(BOX_PAD_ULPS * U32)  # exact powers of two: multiplying by them does not round
CONTACT_PAD = np.float32(CONTACT_PAD_ULPS * U32)
TOI_LIMIT = np.float32(1.0 + TOI_SLACK)


@cuda.jit(device=True, inline=True)
def particle_magnitude(x0, x1, radius, i):
    """M_i: the largest |coordinate| of particle i at either end of the step, plus its radius (float32)."""
    m = abs(x0[i, 0])
    for a in range(3):
        m = max(m, max(abs(x0[i, a]), abs(x1[i, a])))
    return m + radius[i]


@cuda.jit(device=True, inline=True)
def contact_distance_certified(x0, x1, radius, i, j):
    """R_i + R_j inflated by the pair's contact pad q_ij: what the device solves the time of impact with."""
    return radius[i] + radius[j] + CONTACT_PAD * (particle_magnitude(x0, x1, radius, i)
                                                 + particle_magnitude(x0, x1, radius, j))


# --- the same bounds on the host, in float64, for the checker ------------------------------------------

def magnitudes(x0c, x1c, radius) -> np.ndarray:
    """M_i in float64 from centred coordinates (the checker's twin of ``particle_magnitude``)."""
    r = np.broadcast_to(np.asarray(radius, np.float64), (len(x0c),))
    return np.maximum(np.abs(x0c).max(axis=1), np.abs(x1c).max(axis=1)) + r


def box_bound(m_i, m_j):
    """Largest true box gap of a pair the device may still report as a candidate."""
    return BOX_BOUND_ULPS * U32 * (m_i + m_j)


def contact_bound(m_i, m_j):
    """Largest closest approach beyond R_i + R_j of a pair the device may still report as colliding (2q)."""
    return CONTACT_BOUND_ULPS * U32 * (m_i + m_j)


def relative_toi_rounding(d0, dv, r):
    """Per row, a change of the contact distance that covers ``toi_from_relative``'s own float32 rounding when it
    is given the relative start d0 and motion dv (float32 rows) and contact distance r: the contact pad's
    ``CONTACT_PAD_ULPS`` units of the largest magnitude it touches (the module docstring derives the pad for
    this noise).  Its root then lies between the first contacts at r + this and at r - this."""
    return CONTACT_PAD_ULPS * U32 * (np.abs(d0).max(axis=1) + np.abs(dv).max(axis=1) + r)
