"""The swept-sphere time-of-impact device function against closed forms and the float64 reference."""

import numpy as np
import pytest
from numba import cuda

from kernels import reference as ref
from kernels.toi import toi_kernel


def device_toi(d0, dv, r):
    d0 = np.atleast_2d(np.asarray(d0, np.float32))
    dv = np.atleast_2d(np.asarray(dv, np.float32))
    out = cuda.device_array(len(d0), np.float32)
    toi_kernel[(len(d0) + 31) // 32, 32](cuda.to_device(d0), cuda.to_device(dv), np.float32(r), out)
    return out.copy_to_host().astype(np.float64)


@pytest.mark.parametrize("d0, dv, r, expected", [
    ([3.0, 0, 0], [-4.0, 0, 0], 1.0, 0.5),        # head on: 3 - 4t = 1
    ([0.5, 0, 0], [1.0, 0, 0], 1.0, 0.0),         # already overlapping at t = 0
    ([1.0, 0, 0], [1.0, 0, 0], 1.0, 0.0),         # exactly touching at t = 0 (closed)
    ([2.0, 0, 0], [0.0, 0, 0], 1.0, np.inf),      # no relative motion
    ([2.0, 0, 0], [1.0, 0, 0], 1.0, np.inf),      # moving apart
    ([2.0, 0, 0], [-1.0, 0, 0], 1.0, 1.0),        # contact exactly at t = 1 (closed)
    ([2.0, 0, 0], [-0.999, 0, 0], 1.0, np.inf),   # one thousandth short
    ([2.0, 1.0, 0], [-4.0, 0, 0], 1.0, 0.5),      # grazing: closest approach exactly r at t = 0.5
    ([2.0, 1.001, 0], [-4.0, 0, 0], 1.0, np.inf),  # near miss
    ([0.0, 0, 5.0], [0.0, 0, -8.0], 2.0, 0.375),  # along z: 5 - 8t = 2
])
def test_closed_forms(d0, dv, r, expected):
    got = device_toi(d0, dv, r)[0]
    if np.isinf(expected):
        assert np.isinf(got)
    else:
        assert got == pytest.approx(expected, abs=2e-4)


def test_far_start_is_stable():
    # Start 1e3 radii away and hit late in the step: the textbook formula in
    # float32 subtracts two numbers near 1e6 and loses the answer.
    d0, r = 1000.0, 1.0
    speed = 1000.0 / 0.999  # reaches |d| = 1 at t = 0.999 * (999/1000)
    got = device_toi([d0, 0, 0], [-speed, 0, 0], r)[0]
    expected = (d0 - r) / speed
    assert got == pytest.approx(expected, rel=1e-5)


def test_random_against_reference(rng):
    n = 333
    d0 = rng.normal(0, 1, (n, 3))
    dv = rng.normal(0, 2, (n, 3))
    r = 0.7
    got = device_toi(d0, dv, r)
    want = ref.swept_sphere_toi(d0, d0 + dv, np.zeros(3), np.zeros(3), r / 2)
    hit = np.isfinite(want)
    assert 20 < hit.sum() < n  # the sample has both hits and misses
    # a miss by more than rounding must be a miss and vice versa
    dmin = ref.min_distance(d0, d0 + dv, np.zeros(3), np.zeros(3))
    clear = np.abs(dmin - r) > 1e-5
    assert np.array_equal(np.isfinite(got)[clear], hit[clear])
    both = hit & np.isfinite(got)
    assert np.max(np.abs(got[both] - want[both])) < 1e-4
