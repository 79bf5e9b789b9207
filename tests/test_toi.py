"""The swept-sphere time-of-impact device function against closed forms and the float64 reference."""

import numpy as np
import pytest
from numba import cuda

from kernels import reference as ref
from kernels.precision import TOI_SLACK, relative_toi_rounding
from kernels.toi import toi_kernel
from validation.checks import toi_outside_window


def device_toi(d0, dv, r):
    d0 = np.atleast_2d(np.asarray(d0, np.float32))
    dv = np.atleast_2d(np.asarray(dv, np.float32))
    out = cuda.device_array(len(d0), np.float32)
    toi_kernel[(len(d0) + 31) // 32, 32](cuda.to_device(d0), cuda.to_device(dv), np.float32(r), out)
    return out.copy_to_host().astype(np.float64)


def outside_window(got, d0, dv, r):
    """Rows of the device's times that are not a first contact within their own rounding (the inputs as the
    device saw them, in float32)."""
    d0 = np.atleast_2d(np.asarray(d0, np.float32)).astype(np.float64)
    dv = np.atleast_2d(np.asarray(dv, np.float32)).astype(np.float64)
    r = np.full(len(d0), float(np.float32(r)))
    return toi_outside_window(np.atleast_1d(got), d0, dv, r, relative_toi_rounding(d0, dv, r))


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
    assert np.isinf(got) == np.isinf(expected)
    assert not len(outside_window(got, d0, dv, r))  # within its own rounding of the first contact
    assert not len(outside_window(expected, d0, dv, r))  # (and the table's answer is one)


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
    # every time, hit or miss, within its own pair's rounding of the first contact
    assert not len(outside_window(got, d0, dv, r))


def test_the_time_window_rejects_wrong_times(rng):
    """The per-pair window the device's times are held to rejects a time 1e-3 late or early, the exit root, a
    mid-step contact reported at t = 0, the first contacts of a contact distance four times its rounding off
    either way (a window four times too wide would pass them), a clear hit reported as a miss and a clear miss
    as a hit, a time before the step and a NaN."""
    n = 301
    d0 = rng.normal(0, 1, (n, 3))
    dv = rng.normal(0, 2, (n, 3))
    r = 0.7
    d0, dv = d0.astype(np.float32).astype(np.float64), dv.astype(np.float32).astype(np.float64)
    want = ref.swept_sphere_toi(d0, d0 + dv, np.zeros(3), np.zeros(3), r / 2)
    assert not len(outside_window(want, d0, dv, r))
    mid = np.flatnonzero(np.isfinite(want) & (want > 0.01) & (want < 0.99))
    assert len(mid) > 10
    a, c, b = np.sum(dv * dv, 1), np.sum(d0 * d0, 1) - r * r, np.sum(d0 * dv, 1)
    exit_root = (-b + np.sqrt(np.maximum(b * b - a * c, 0))) / a
    k = mid[np.argmax(exit_root[mid] - want[mid])]
    dr = relative_toi_rounding(d0, dv, np.full(n, r))
    wide = {}
    for sign in (-1, 1):  # first contacts at r -+ 4 dr, where they are clearly apart from the true one
        t = ref.swept_sphere_toi(d0, d0 + dv, np.zeros(3), np.zeros(3), (r + 4 * sign * dr) / 2)
        rows = mid[np.isfinite(t[mid]) & (np.abs(t[mid] - want[mid]) > 4 * TOI_SLACK)]
        assert len(rows) > 10
        wide[sign] = (t[rows], rows)
    for name, t, row in (("late", want[mid] + 1e-3, mid), ("early", want[mid] - 1e-3, mid),
                         ("at the start", np.zeros(len(mid)), mid), ("exit root", exit_root[[k]], [k]),
                         ("4 dr late", *wide[-1]), ("4 dr early", *wide[1]),
                         ("miss for a hit", np.full(len(mid), np.inf), mid), ("before the step", -want[mid], mid),
                         ("NaN", np.full(len(mid), np.nan), mid)):
        assert len(outside_window(t, d0[row], dv[row], r)) == len(row), name
    clear_miss = np.flatnonzero(ref.min_distance(d0, d0 + dv, np.zeros(3), np.zeros(3)) > 1.01 * r)
    assert len(outside_window(np.full(len(clear_miss), 0.5), d0[clear_miss], dv[clear_miss], r)) == len(clear_miss)
