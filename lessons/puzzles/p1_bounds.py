"""Puzzle 1: swept-sphere bounds (stage 1, lesson 2): the paper's tex_ABmin / tex_ABmax.

A sphere of radius R whose centre moves linearly from x0 to x1 during the step stays inside the box
``min(x0, x1) - R .. max(x0, x1) + R`` on every axis.  One thread per particle writes row i of
``lo`` and ``hi`` (three axes each); ``radius`` holds one R per particle.

Spec: ``kernels.reference.swept_sphere_bounds`` in float64, matched to float32 rounding (a few
float32 units in the last place of the coordinates' magnitude: the project's kernel may round its
boxes outward by that much, so that no box is ever smaller than the float64 one).  Threads >= n
write nothing.
"""

import numpy as np
from numba import cuda

from kernels import bounds as solution
from kernels import reference as ref
from lessons.puzzles._check import Case, Puzzle, awkward_sizes

BLOCK = 8
ULPS = 16  # allowed rounding, in float32 units of the largest coordinate (a mistake costs R, far more)


@cuda.jit
def swept_sphere_bounds(x0, x1, radius, lo, hi):
    i = cuda.grid(1)
    # FILL ME IN, roughly 6 lines: for a particle i < n, lo[i, axis] and hi[i, axis] on the three axes
    pass


def make_case(rng, n):
    x0 = rng.uniform(-2.0, 2.0, (n, 3))
    x1 = x0 + rng.normal(0.0, 0.3, (n, 3))  # every axis moves, both ways
    r = rng.uniform(0.02, 0.08, n)
    args = dict(x0=x0.astype(np.float32), x1=x1.astype(np.float32), radius=r.astype(np.float32),
                lo=np.full((n, 3), np.nan, np.float32), hi=np.full((n, 3), np.nan, np.float32))
    return Case(n, args, ("lo", "hi"), threads=n, block=BLOCK, what=f"n = {n}")


def spec(case):
    a = case.args
    lo, hi = ref.swept_sphere_bounds(a["x0"].astype(np.float64), a["x1"].astype(np.float64),
                                     a["radius"].astype(np.float64))
    return {"lo": lo, "hi": hi}


def compare(case, name, got, want):
    a = case.args
    magnitude = np.maximum(np.abs(a["x0"]), np.abs(a["x1"])).astype(np.float64) + a["radius"][:, None]
    tolerance = ULPS * np.spacing(magnitude.astype(np.float32)).astype(np.float64)
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(got.astype(np.float64) - want) <= tolerance)  # NaN (never written) is bad
    return np.flatnonzero(bad.any(axis=1))


PUZZLE = Puzzle(
    name="bounds", title="swept-sphere bounds (tex_ABmin / tex_ABmax)",
    kernel=swept_sphere_bounds, solution=solution.swept_sphere_bounds,
    make_case=make_case, spec=spec, compare=compare,
    visible=lambda: [make_case(np.random.default_rng(1), 5)],
    sizes=lambda rng: awkward_sizes(rng, 9, 40, BLOCK),
    explain="lo[i] = min(x0[i], x1[i]) - radius[i], hi[i] = max(x0[i], x1[i]) + radius[i], per axis",
)
