"""Puzzle 1: swept-sphere bounds (stage 1, lesson 2), rounded outward (lesson 13): tex_ABmin / tex_ABmax.

A sphere of radius R whose centre moves linearly from x0 to x1 during the step stays inside the box
``min(x0, x1) - R .. max(x0, x1) + R`` on every axis.  One thread per particle writes row i of
``lo`` and ``hi`` (three axes each); ``radius`` holds one R per particle.

In float32 that box is rounded to nearest, so it can come out a hair *smaller* than the exact one,
and two boxes that touch in float64 can miss in float32.  So grow the reach by a few ulps of the
particle's magnitude before subtracting and adding it:
``reach = radius[i] + BOX_PAD * particle_magnitude(x0, x1, radius, i)`` (both from
``kernels.precision``; BOX_PAD is 8 float32 units of roundoff, a power of two, so the product is exact).
``status`` is the frame's flag buffer (``kernels.status``): the project's kernel flags NaN or
infinite inputs there; these cases have none, so it must stay all zero.

Spec: ``kernels.reference.swept_sphere_bounds`` in float64; your box must *contain* it
(lo <= the float64 lo, hi >= the float64 hi) and exceed it by at most ``ULPS`` float32 ulps of the
particle's magnitude.  Threads >= n write nothing.
"""

import numpy as np
from numba import cuda

from kernels import bounds as solution
from kernels import reference as ref
from kernels.precision import BOX_PAD, particle_magnitude  # noqa: F401  (yours to use)
from kernels.status import STATUS_SIZE
from lessons.puzzles._check import Case, Puzzle, awkward_sizes

BLOCK = 8
ULPS = 16  # how far outside the float64 box yours may lie, in float32 ulps of the particle's magnitude


@cuda.jit
def swept_sphere_bounds(x0, x1, radius, lo, hi, status):
    i = cuda.grid(1)
    # FILL ME IN, roughly 7 lines: for a particle i < n, its reach (R plus the pad), then lo[i, axis] and
    # hi[i, axis] on the three axes
    pass


def make_case(rng, n):
    x0 = rng.uniform(-2.0, 2.0, (n, 3))
    x1 = x0 + rng.normal(0.0, 0.3, (n, 3))  # every axis moves, both ways
    r = rng.uniform(0.02, 0.08, n)
    args = dict(x0=x0.astype(np.float32), x1=x1.astype(np.float32), radius=r.astype(np.float32),
                lo=np.full((n, 3), np.nan, np.float32), hi=np.full((n, 3), np.nan, np.float32),
                status=np.zeros(STATUS_SIZE, np.int64))
    return Case(n, args, ("lo", "hi", "status"), threads=n, block=BLOCK, what=f"n = {n}")


def spec(case):
    a = case.args
    lo, hi = ref.swept_sphere_bounds(a["x0"].astype(np.float64), a["x1"].astype(np.float64),
                                     a["radius"].astype(np.float64))
    return {"lo": lo, "hi": hi, "status": np.zeros(STATUS_SIZE, np.int64)}


def compare(case, name, got, want):
    if name == "status":
        return np.flatnonzero(got != want)
    a = case.args
    magnitude = np.maximum(np.abs(a["x0"]), np.abs(a["x1"])).max(axis=1) + a["radius"]
    allowed = ULPS * np.spacing(magnitude.astype(np.float32)).astype(np.float64)[:, None]
    outward = (want - got.astype(np.float64)) if name == "lo" else (got.astype(np.float64) - want)
    with np.errstate(invalid="ignore"):
        bad = ~((outward >= 0) & (outward <= allowed))  # NaN (never written) is bad
    return np.flatnonzero(bad.any(axis=1))


PUZZLE = Puzzle(
    name="bounds", title="swept-sphere bounds (tex_ABmin / tex_ABmax), rounded outward",
    kernel=swept_sphere_bounds, solution=solution.swept_sphere_bounds,
    make_case=make_case, spec=spec, compare=compare,
    visible=lambda: [make_case(np.random.default_rng(1), 5)],
    sizes=lambda rng: awkward_sizes(rng, 9, 40, BLOCK),
    explain="lo[i] = min(x0[i], x1[i]) - reach, hi[i] = max(x0[i], x1[i]) + reach per axis, containing the float64 box",
)
