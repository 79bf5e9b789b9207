"""The swept-sphere time-of-impact device function against closed forms and the float64 reference."""

import numpy as np
import pytest
from numba import cuda

import kernels
from kernels import reference as ref
from kernels.precision import TOI_SLACK, relative_toi_rounding
from kernels.toi import certified_toi, toi_kernel
from validation.checks import toi_outside_window
from validation.toi_cases import as_device_inputs, closing_cases, judge  # the device certification's cases too (validation.bench.certify)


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
    n = 901  # (301 drew as few as 9 mid-step contacts on some seeds, under the 10 asserted below)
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


# --- the contact pad: large enough where smaller ones miss ------------------------------------------------------
#
# A float32 model of the device's time of impact (``swept_sphere_toi`` with ``contact_distance_certified``), op
# for op in numpy float32: bit for bit the kernel in the simulator (checked below), so it can run the million
# cases a pad needs to show its margin, which the simulator's one Python thread a case cannot.

def _float32_toi(x0i, x1i, x0j, x1j, ri, rj, pad):
    """The device's time of impact for pairs (rows) in float32, with the contact pad ``pad`` (a float32 multiple
    of u; the kernels use ``precision.CONTACT_PAD``); NO_CONTACT is inf."""
    from kernels.precision import TOI_LIMIT

    f32 = np.float32
    mi = np.maximum(np.abs(x0i).max(1), np.abs(x1i).max(1)) + ri  # particle_magnitude: max over both ends
    mj = np.maximum(np.abs(x0j).max(1), np.abs(x1j).max(1)) + rj
    r = ri + rj + pad * (mi + mj)
    d0 = x0i - x0j
    dv = (x1i - x0i) - (x1j - x0j)
    # every length over the power of two 2^e with max(|d0_k|, |dv_k|, r) in [2^(e-1), 2^e): exact
    scale = np.ldexp(f32(1), -np.maximum(np.frexp(np.maximum(np.abs(np.hstack([d0, dv])).max(1), r))[1], -125))
    d0, dv, r = d0 * scale[:, None], dv * scale[:, None], r * scale
    (d0x, d0y, d0z), (dvx, dvy, dvz) = d0.T, dv.T
    with np.errstate(all="ignore"):
        dist0 = np.sqrt(d0x * d0x + d0y * d0y + d0z * d0z)
        c = (dist0 - r) * (dist0 + r)
        b = d0x * dvx + d0y * dvy + d0z * dvz
        a = dvx * dvx + dvy * dvy + dvz * dvz
        cx, cy, cz = d0y * dvz - d0z * dvy, d0z * dvx - d0x * dvz, d0x * dvy - d0y * dvx
        cross = np.sqrt(cx * cx + cy * cy + cz * cz)
        speed = np.sqrt(a)
        disc = (r * speed - cross) * (r * speed + cross)
        t = c / (-b + np.sqrt(np.maximum(disc, f32(0))))
    t = np.where((b >= 0) | (disc < 0) | (t > TOI_LIMIT), np.inf, np.minimum(t, f32(1)))
    return np.where(c <= 0, f32(0), t)


def _misses_and_late(cases, pad):
    """Pairs float64 sees touching within the step that the float32 model misses, and those it times late."""
    x0i, x1i, x0j, x1j, radius = cases
    d0, dv = x0i - x0j, (x1i - x0i) - (x1j - x0j)
    a, b, c = (dv * dv).sum(1), (d0 * dv).sum(1), (d0 * d0).sum(1) - (2 * radius) ** 2
    with np.errstate(all="ignore"):
        root = (-b - np.sqrt(b * b - a * c)) / a
    want = np.where(c <= 0, 0.0, np.where((b >= 0) | (b * b - a * c < 0) | (root > 1), np.inf, root))
    f = [np.asarray(v, np.float32) for v in (x0i, x1i, x0j, x1j, radius, radius)]
    got = _float32_toi(*f, pad)
    hit = np.isfinite(want)
    return int((hit & ~np.isfinite(got)).sum()), int((hit & np.isfinite(got) & (got > want + TOI_SLACK)).sum())


@pytest.mark.skipif(not kernels.IS_SIMULATOR,
                    reason="bit-for-bit float32 model holds only in the CUDA simulator: a GPU contracts to FMA")
def test_the_float32_model_is_the_device_time_of_impact(rng):
    """The model, bit for bit, against the kernel (simulator) on cases of the kind below, pads included, at their
    own scale and scaled by 2^-90 and 2^90 (the scale-free root: the same bits at every scale)."""
    from kernels.precision import CONTACT_PAD

    n = 700
    x0i, x1i, x0j, x1j, radius = (np.asarray(v, np.float32) for v in closing_cases(rng, n))
    want = _float32_toi(x0i, x1i, x0j, x1j, radius, radius, CONTACT_PAD)
    assert np.isfinite(want).sum() > n // 3 and (want > 0).sum() > n // 3  # hits, not only starting in contact
    np.testing.assert_array_equal(certified_toi(x0i, x1i, x0j, x1j, radius), want)
    for k in (-90, 90):
        scaled = [np.ldexp(v, k).astype(np.float32) for v in (x0i, x1i, x0j, x1j, radius)]
        np.testing.assert_array_equal(_float32_toi(*scaled, scaled[-1], CONTACT_PAD), want, err_msg=f"2^{k}")
    some = slice(0, 120)  # the simulator's kernel at the two scales, on fewer rows
    for k in (-90, 90):
        scaled = [np.ldexp(v[some], k).astype(np.float32) for v in (x0i, x1i, x0j, x1j, radius)]
        np.testing.assert_array_equal(certified_toi(*scaled), want[some], err_msg=f"2^{k}")


@pytest.mark.parametrize("power", [0, -12, 12])
def test_the_device_time_of_impact_is_certified_against_float64(rng, power):
    """What the model test above checks bit for bit in the simulator, checked on whatever runs the kernel (a GPU
    too, which contracts to FMA and so rounds differently): against float64 on the same float32 inputs, at the
    cases' own scale and at 1e-12 and 1e12 times it, no pair float64 sees touching is missed, no time is later
    than float64's first root (+ TOI_SLACK), and none comes before the first contact of the spheres inflated by the
    pair's contact bound."""
    n = 700
    cases = as_device_inputs(closing_cases(rng, n), 10.0 ** power)
    got = certified_toi(*cases)
    v = judge(got, cases)
    assert v.touches.sum() > n // 3 and (v.hit & (got > 0)).sum() > n // 3  # hits, not only starting in contact
    assert not v.missed.any(), "missed"
    assert not v.beyond_bound.any(), "a contact beyond the bound"
    assert not v.late.any(), "later than float64's first contact"
    assert not v.early.any(), "before the inflated spheres' first contact"


def test_the_contact_pad_holds_where_smaller_pads_miss():
    """A million far-closing, grazing pairs: with 1 ulp of (M_i + M_j) the float32 root misses about a hundred
    and times some fifty late; with 2 ulps it misses a few in about one draw of a million in three (this fixed
    draw is one: 3 misses); with 4, and with the kernels' 16, none.  So a pad cut to 2 in ``kernels.precision``
    fails here, where the property test only tries 0."""
    from kernels.precision import CONTACT_PAD, U32

    cases = closing_cases(np.random.default_rng(20261219), 1_000_000)
    assert _misses_and_late(cases, CONTACT_PAD) == (0, 0)
    assert _misses_and_late(cases, np.float32(4 * U32)) == (0, 0)
    assert sum(_misses_and_late(cases, np.float32(2 * U32))) > 0
    assert sum(_misses_and_late(cases, np.float32(U32))) > 50
