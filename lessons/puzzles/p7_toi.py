"""Puzzle 7: the swept-sphere time of impact (lesson 6), stable in float32.

Two spheres move linearly over a step; their relative position is d(t) = d0 + t dv.  They touch
when |d(t)| = r (r = R_i + R_j).  Write the first t in [0, 1] at which they touch into ``out[k]``:
0 if they already touch or overlap at t = 0 (|d0| <= r), ``inf`` (``math.inf``) if they never do
(moving apart, closest approach beyond r, or contact only after t = 1; contact exactly at t = 1
counts).

The textbook root (-b - sqrt(b^2 - a c)) / a of a t^2 + 2 b t + c = 0 (a = dv.dv, b = d0.dv,
c = d0.d0 - r^2) loses every digit in float32 when the spheres start far apart compared with r:
b^2 and a c are then huge and nearly equal.  The checker tries such starts.  (Hints, in the order
they help: c as (|d0| - r)(|d0| + r); the discriminant by Lagrange's identity,
b^2 - a c = r^2 a - |d0 x dv|^2, factored; the root as c / (-b + sqrt(disc)).)

Spec: ``kernels.reference.swept_sphere_toi`` in float64; a time within 1e-4 (far starts: a relative
1e-5), inf exactly where the spec says inf, except within float32 rounding of touching or grazing.
"""

import math  # noqa: F401  (yours to use: math.sqrt, math.inf)

import numpy as np
from numba import cuda

from kernels import reference as ref
from kernels import toi as solution
from lessons.puzzles._check import Case, Puzzle, awkward_sizes, boundary_band, times_agree

BLOCK = 8


@cuda.jit
def toi_kernel(d0, dv, r, out):
    k = cuda.grid(1)
    # FILL ME IN, roughly 20 lines: for row k < d0.shape[0], the first t in [0, 1] with |d0 + t dv| = r
    pass


def _rows(rng, count):
    """Random rows of every kind: hits, misses, moving apart, overlapping at the start, and far starts."""
    d0 = rng.normal(0.0, 1.0, (count, 3))
    dv = rng.normal(0.0, 2.0, (count, 3))
    far = np.zeros(count, bool)
    k = max(1, count // 4)
    direction = rng.normal(0.0, 1.0, (k, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    distance = rng.uniform(300.0, 3000.0, (k, 1))
    arrive = rng.uniform(0.3, 0.95, (k, 1))  # reach contact at about this t
    d0[:k] = direction * distance
    dv[:k] = -direction * distance / arrive + rng.normal(0.0, 0.05, (k, 3))
    far[:k] = True
    d0[k] = 0.3 * d0[k] / np.linalg.norm(d0[k])  # overlapping at the start: 0
    order = rng.permutation(count)
    return d0[order], dv[order], far[order]


def make_case(rng, count, rows=None):
    d0, dv, far = rows if rows is not None else _rows(rng, count)
    r = np.float32(0.7)
    args = dict(d0=d0.astype(np.float32), dv=dv.astype(np.float32), r=r, out=np.full(len(d0), np.nan, np.float32))
    return Case(len(d0), args, ("out",), threads=len(d0), block=BLOCK, what=f"{len(d0)} relative motions",
                extra={"far": far})


def spec(case):
    d0 = case.args["d0"].astype(np.float64)
    dv = case.args["dv"].astype(np.float64)
    zero = np.zeros(3)
    return {"out": ref.swept_sphere_toi(d0, d0 + dv, zero, zero, float(case.args["r"]) / 2)}


def compare(case, name, got, want):
    d0 = case.args["d0"].astype(np.float64)
    dv = case.args["dv"].astype(np.float64)
    ambiguous = boundary_band(d0, dv, float(case.args["r"]))
    return times_agree(got, want, ambiguous & ~case.extra["far"], rel_far=1e-5, far=case.extra["far"])


def visible():
    rows = np.array([
        ([3.0, 0, 0], [-4.0, 0, 0]),      # head on: 3 - 4t = 0.7 at t = 0.575
        ([0.5, 0, 0], [1.0, 0, 0]),       # overlapping at the start: 0
        ([2.0, 0, 0], [1.0, 0, 0]),       # moving apart: inf
        ([2.0, 0.3, 0], [-4.0, 0, 0]),    # glancing hit
        ([2.0, 1.0, 0], [-4.0, 0, 0]),    # passes 1.0 > r away: inf
        ([2.0, 0, 0], [-0.5, 0, 0]),      # would touch only at t = 2.6: inf
        ([1000.0, 0, 0], [-1200.0, 0, 0]),  # a far start: t = (1000 - 0.7) / 1200
    ])
    far = np.array([False] * 6 + [True])
    return [make_case(None, 0, rows=(rows[:, 0], rows[:, 1], far))]


PUZZLE = Puzzle(
    name="toi", title="the swept-sphere time of impact, stable in float32",
    kernel=toi_kernel, solution=solution.toi_kernel,
    make_case=make_case, spec=spec, compare=compare, visible=visible,
    sizes=lambda rng: awkward_sizes(rng, 17, 45, BLOCK),
    explain="out[k] = first t in [0, 1] with |d0 + t dv| = r; 0 if touching at t = 0; inf if never",
)
