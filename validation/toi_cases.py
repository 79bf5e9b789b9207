"""Far-closing, grazing swept-sphere pairs, and the device's certified time of impact judged against float64.

One path for the tests (``tests/test_toi.py``) and the device certification (``validation.bench.certify``):

* ``closing_cases(rng, n)``: the cases, in float64;
* ``as_device_inputs(cases)``: the float32 rows the device sees (and, widened back, what the judge compares on);
* ``judge(got, cases32)``: per case, whether the device missed a contact float64 sees within the step, timed it
  later than float64's first root beyond ``TOI_SLACK``, or reported one before even the spheres inflated by the
  pair's contact bound touch (``validation.checks``' rules, exact rational arithmetic where float64 is unsure).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernels.precision import contact_bound, magnitudes
from validation.checks import _late_and_early, spheres_touch_by


def closing_cases(rng, n: int):
    """n pairs that approach from up to 1000 r away and pass within r (1 - 1e-9 .. 1 - 1e-3) of each other at a
    time in [0, 1.5], at coordinate magnitudes 1e-3 to 1e3 and radii 1e-5 to 1e-1 of them: (x0i, x1i, x0j, x1j, R)
    in float64; the grazing, far-closing kind of case where a float32 root lands late or misses."""
    m = 10.0 ** rng.uniform(-3, 3, n)
    radius = m * 10.0 ** rng.uniform(-5, -1, n)
    r = 2 * radius
    x0i = m[:, None] * rng.uniform(-1, 1, (n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    w = np.cross(u, rng.normal(size=(n, 3)))
    w /= np.linalg.norm(w, axis=1)[:, None]
    closest = r * (1 - 10.0 ** rng.uniform(-9, -3, n))
    t_closest = rng.uniform(0.0, 1.5, n)
    speed = r * 10.0 ** rng.uniform(0, 3, n) / np.maximum(t_closest, 1e-3)
    d0 = closest[:, None] * u - (t_closest * speed)[:, None] * w
    dv = speed[:, None] * w
    x1i = x0i + rng.normal(0, 0.5, (n, 3)) * speed[:, None]
    return x0i, x1i, x0i - d0, x1i - (d0 + dv), radius


def as_device_inputs(cases, scale: float = 1.0):
    """The cases (times ``scale``) rounded to float32, as the device reads them: (x0i, x1i, x0j, x1j, R)."""
    return tuple(np.asarray(v * scale, np.float32) for v in cases)


@dataclass
class Verdict:
    """Per case (rows of the float32 cases): what float64 says and where the device's time breaks the promise."""

    touches: np.ndarray  # float64 (exact where unsure): the spheres of R_i + R_j touch for some t in [0, 1]
    hit: np.ndarray  # the device reported a time in [0, 1]
    missed: np.ndarray  # touches, and the device reported none
    late: np.ndarray  # a device time after float64's first contact + TOI_SLACK
    early: np.ndarray  # a device time before even the spheres inflated by the contact bound touch (- TOI_SLACK)
    beyond_bound: np.ndarray  # a device hit where even the inflated spheres never touch

    def counts(self) -> dict:
        return {k: int(getattr(self, k).sum()) for k in ("touches", "hit", "missed", "late", "early", "beyond_bound")}


def judge(got, cases32) -> Verdict:
    """The device's times ``got`` (one a row, inf for none) of the float32 cases ``cases32`` against float64 on the
    same float32 inputs (widened exactly)."""
    x0i, x1i, x0j, x1j, radius = (np.asarray(v, np.float64) for v in cases32)
    got = np.asarray(got, np.float64)
    n = len(got)
    d0, dv = x0i - x0j, (x1i - x0i) - (x1j - x0j)
    contact = 2 * radius
    reach = contact + contact_bound(magnitudes(x0i, x1i, radius), magnitudes(x0j, x1j, radius))
    touches = spheres_touch_by(d0, dv, contact, np.ones(n))
    hit = np.isfinite(got) & (got <= 1.0)
    late, early = _late_and_early(np.where(hit, got, 1.0), d0, dv, contact, reach)
    beyond = hit & ~spheres_touch_by(d0, dv, reach, np.ones(n))
    return Verdict(touches, hit, touches & ~hit, hit & late, hit & early, beyond)
