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

**Scale.**  The bounds above are relative: they are multiples of ``u M``, and they hold at every size of
scene only if float32 behaves at every size as the model ``fl(a op b) = (a op b)(1 + d)`` says, which it
does not near the ends of its range: below 2^-126 numbers lose digits (subnormal) and flush to zero
below 2^-149; above 2^128 they overflow.  The time of impact multiplies up to four lengths
(``(r|dv| - |d0 x dv|)(r|dv| + |d0 x dv|)``), so formed directly it broke for lengths below about 1e-9
(the discriminant lost its digits, then was 0, and the root came out as ``c / (-b)``, about twice
the true time) and above about 1e9 (it overflowed: times of 0, pairs dropped).  ``kernels.toi`` therefore
first divides d0, dv and r by ``2^e``, the power of two with ``s = max(|d0_k|, |dv_k|, r)`` in
``[2^(e-1), 2^e)``.  Scaling by a power of two is exact (no rounding, for numbers that stay normal),
the root is a ratio of lengths and does not change, and the model's error analysis holds as it is
for the scaled pair, because after scaling

* every input lies in (-1, 1), so no intermediate exceeds 16 and nothing overflows;
* nothing that matters underflows.  With ``s <= 2 (M_i + M_j)`` and ``r >= q = 16u (M_i + M_j) >= 8u s``,
  the scaled ``r >= 4u = 2^-22``.  A pair whose relative motion over the step is below ``q / 4`` (scaled
  ``|dv| < 2^-24``) is settled by ``c``: if float64's spheres touch within the step, the device's start
  distance lies within ``q / 4`` plus its rounding (about 5u (M_i + M_j)) of R_i + R_j, inside the pad,
  so ``c <= 0`` and the time is 0; any other answer for such a pair is an extra within its bound, since
  the spheres inflated by ``2q`` already touch at the start.  Every other pair has ``r |dv| >= 2^-46`` and
  ``(r |dv|)^2 >= 2^-92``, far above 2^-126.  Smaller numbers (a component of d0 or dv near zero, a
  discriminant that cancels to near zero) may be subnormal or zero: each then carries an absolute error
  of at most 2^-150 (of the scaled pair), against rounding noise of at least ``u 2^-46 = 2^-70`` in the
  quantities it is compared with, which the contact pad was measured to cover.

So the computed time of impact of a pair is the same float32 number for the pair scaled by any power
of two inside the domain below, and the certificate, with its relative bounds, holds at every scale.
The other stages compare or round single coordinates (boxes, magnitudes, pads), which scale exactly
as long as they stay normal, which the domain guarantees.

**The domain.**  The certificate holds for

    |x - origin| <= COORDINATE_LIMIT = 1e37  (every coordinate, after centring),
    RADIUS_MIN = 2^-100 (about 7.9e-31) <= R <= RADIUS_MAX = 1e37,

checked where the inputs enter (``kernels.frame``: a ``ValueError`` naming the value) and, for device
arrays, on the device (``kernels.bounds``: a radius outside [RADIUS_MIN, RADIUS_MAX], a NaN or inf, or a
magnitude above ``MAGNITUDE_LIMIT = 2e37`` sets a status flag, and the frame raises ``ValueError``
naming the array).  The lower end keeps the pads normal numbers: ``M >= R >= 2^-100``, so the box pad
``8u M >= 2^-121`` and the contact pad ``16u (M_i + M_j) >= 2^-119`` (a subnormal pad would lose the digits
it is there to add).  A coordinate may still be tiny or zero: its rounding error (at most 2^-150 when
subnormal) is far below ``u M``.  The upper end keeps every box, difference and sum below float32's
largest number (``|dv_k| <= 4 M <= 8e37 < 3.4e38``).  Lengths from 1e-12 to 1e12, and anything a
simulation in metres meets, lie well inside.  The bounds stay relative to ``M``: a scene of size
1e-9 that sits 1 from the origin is certified to about ``u``, not ``u 1e-9`` (``detect`` centres host
inputs on their bulk; device inputs are taken as given).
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
# The certified domain (the module docstring's "The domain"): the largest |coordinate| after centring, and the
# radii, the host accepts; the device flags a radius outside [RADIUS_MIN, RADIUS_MAX] and a particle whose
# magnitude M (coordinate plus radius) passes MAGNITUDE_LIMIT.  Boxes and their sides then stay finite, and the
# pads normal numbers, in float32.
COORDINATE_LIMIT = 1.0e37
RADIUS_MIN = 2.0 ** -100
RADIUS_MAX = COORDINATE_LIMIT
FLOAT32_RANGE = COORDINATE_LIMIT  # (its former name)
MAGNITUDE_LIMIT = np.float32(COORDINATE_LIMIT + RADIUS_MAX)
RADIUS_MIN32 = np.float32(RADIUS_MIN)  # exact: a power of two
RADIUS_MAX32 = np.float32(RADIUS_MAX)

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
