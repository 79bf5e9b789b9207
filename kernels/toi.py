"""Swept-sphere time of impact, as a CUDA device function.

Two spheres of radius R move linearly over one step, centres ``x0 -> x1``.  Their
relative position is ``d(t) = d0 + t dv`` with ``d0 = x0_i - x0_j`` and
``dv = (x1_i - x0_i) - (x1_j - x0_j)``.  They touch when ``|d(t)| = r`` with
``r = 2R``: a quadratic ``a t^2 + 2 b t + c = 0`` with

    a = dv.dv,   b = d0.dv,   c = d0.d0 - r^2.

The textbook ``(-b - sqrt(b^2 - a c)) / a`` loses every digit in float32 when
the spheres start far apart compared with r (b^2 and a c are both huge and
nearly equal).  Two rewrites keep it stable:

* the discriminant by Lagrange's identity, ``b^2 - a c = r^2 a - |d0 x dv|^2``,
  factored as ``(r|dv| - |d0 x dv|)(r|dv| + |d0 x dv|)``: no large terms cancel;
* the smaller root in the "citardauq" form ``t = c / (-b + sqrt(disc))``: for an
  approaching pair ``b < 0``, so the denominator adds two positive numbers;
* ``c`` itself as ``(|d0| - r)(|d0| + r)``.

Those are products of up to four lengths, which float32 cannot hold at every scale: in metres they
overflow above about 1e9 and lose their digits (then flush to zero) below about 1e-9, where a zero
discriminant turned the root into ``c / (-b)``, about twice the true time.  So every length is first
divided by a power of two near the largest of them (``s = max(|d0_k|, |dv_k|, r)``, scaled into
[1/2, 1)).  Multiplying by a power of two is exact, so the scaled pair is the same pair, and the root,
a ratio, is unchanged; every intermediate then lies between the rounding noise that matters and 16,
whatever the scene's size: the time of impact is the same float32 number at every power-of-two scale
of the scene (``kernels.precision``, "Scale").
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda

from .precision import ONE as _ONE
from .precision import TOI_LIMIT, contact_distance_certified
from .precision import ZERO as _ZERO

NO_CONTACT = np.float32(np.inf)  # toi value meaning "the spheres do not meet in [0, 1]"
# the scale 2^-e stays a finite float32 (2^125 at most) for lengths below the domain too (kernels.precision: there
# s >= 2^-99), whose results the status flags refuse anyway
_SMALLEST_EXPONENT = -125


@cuda.jit(device=True)
def toi_from_relative(d0x, d0y, d0z, dvx, dvy, dvz, r):
    """First t in [0, 1] with |d0 + t dv| = r; 0 if already touching; NO_CONTACT if never."""
    # every length over a power of two near the largest (exact): no square overflows or underflows at any scale
    s = max(max(max(abs(d0x), abs(d0y)), max(abs(d0z), r)), max(max(abs(dvx), abs(dvy)), abs(dvz)))
    _, e = math.frexp(s)  # s = m 2^e, m in [1/2, 1)
    shift = -max(e, _SMALLEST_EXPONENT)
    p = np.float32(math.ldexp(_ONE, shift))  # 2^-e, exact
    d0x *= p
    d0y *= p
    d0z *= p
    dvx *= p
    dvy *= p
    dvz *= p
    r *= p
    dist0 = math.sqrt(d0x * d0x + d0y * d0y + d0z * d0z)
    c = (dist0 - r) * (dist0 + r)
    if c <= _ZERO:
        return _ZERO  # touching or overlapping at the start of the step
    b = d0x * dvx + d0y * dvy + d0z * dvz
    if b >= _ZERO:
        return NO_CONTACT  # not approaching (also covers dv = 0)
    a = dvx * dvx + dvy * dvy + dvz * dvz
    cx = d0y * dvz - d0z * dvy
    cy = d0z * dvx - d0x * dvz
    cz = d0x * dvy - d0y * dvx
    cross = math.sqrt(cx * cx + cy * cy + cz * cz)
    speed = math.sqrt(a)
    disc = (r * speed - cross) * (r * speed + cross)
    if disc < _ZERO:
        return NO_CONTACT  # closest approach stays outside r
    t = c / (-b + math.sqrt(disc))
    if t > TOI_LIMIT:
        return NO_CONTACT
    return min(t, _ONE)  # a root within the division's rounding past 1 is a contact at the step's end


@cuda.jit(device=True)
def swept_sphere_toi(x0, x1, i, j, r):
    """Time of impact of particles i and j (rows of x0, x1); r is the contact distance R_i + R_j."""
    d0x = x0[i, 0] - x0[j, 0]
    d0y = x0[i, 1] - x0[j, 1]
    d0z = x0[i, 2] - x0[j, 2]
    dvx = (x1[i, 0] - x0[i, 0]) - (x1[j, 0] - x0[j, 0])
    dvy = (x1[i, 1] - x0[i, 1]) - (x1[j, 1] - x0[j, 1])
    dvz = (x1[i, 2] - x0[i, 2]) - (x1[j, 2] - x0[j, 2])
    return toi_from_relative(d0x, d0y, d0z, dvx, dvy, dvz, r)


@cuda.jit
def toi_kernel(d0, dv, r, out):
    """Test harness: one time of impact per row of relative positions/motions."""
    k = cuda.grid(1)
    if k < d0.shape[0]:
        out[k] = toi_from_relative(d0[k, 0], d0[k, 1], d0[k, 2], dv[k, 0], dv[k, 1], dv[k, 2], r)


@cuda.jit
def certified_toi_of_pairs(x0, x1, radius, out):
    """Harness: ``out[k]`` = the time of impact the detection kernels report for particles 2k and 2k + 1
    (``swept_sphere_toi`` with ``contact_distance_certified``, as every method's emit computes it)."""
    k = cuda.grid(1)
    if k < out.shape[0]:
        out[k] = swept_sphere_toi(x0, x1, 2 * k, 2 * k + 1, contact_distance_certified(x0, x1, radius, 2 * k, 2 * k + 1))


TPB_PAIRS = 128


def certified_toi(x0i, x1i, x0j, x1j, radius) -> np.ndarray:
    """The device's certified time of impact of each row's pair (float32 rows; ``radius`` one a row, both spheres),
    as float32 on the host; inf where the spheres do not meet in [0, 1]."""
    n = len(x0i)
    x0, x1 = np.empty((2 * n, 3), np.float32), np.empty((2 * n, 3), np.float32)
    x0[0::2], x0[1::2], x1[0::2], x1[1::2] = x0i, x0j, x1i, x1j
    out = cuda.device_array(max(n, 1), np.float32)
    if n:
        certified_toi_of_pairs[(n + TPB_PAIRS - 1) // TPB_PAIRS, TPB_PAIRS](
            cuda.to_device(x0), cuda.to_device(x1), cuda.to_device(np.repeat(np.asarray(radius, np.float32), 2)),
            out)
    return out.copy_to_host()[:n]


def compile_examples() -> dict:
    """Example arguments of this module's test harnesses, for ``validation.bench.compile_check``."""
    f32 = lambda *shape: np.zeros(shape, np.float32)  # noqa: E731
    return {toi_kernel: (f32(4, 3), f32(4, 3), np.float32(0.1), f32(4)),
            certified_toi_of_pairs: (f32(4, 3), f32(4, 3), f32(4), f32(2))}
