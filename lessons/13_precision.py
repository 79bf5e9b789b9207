"""Lesson 13: certified float32: why the device can never miss a pair that float64 finds.

What you will learn:
* that float32 keeps about seven digits of a coordinate's *magnitude*, so where the
  origin sits decides how precise the whole frame is, and why the origin is a median;
* how each comparison the device makes is widened by a bound on its own rounding
  error (boxes rounded outward, contact distances inflated), so that no pair is lost;
* what that costs: a few extra pairs and slightly early times of impact, each within
  its own pair's bound, which the checker enforces pair by pair;
* that the checker can fail: the same near-touching scene run without the pads
  misses pairs, and the checker says which;
* why the cloth step, which has no certified bound, is checked against its float64 twin within a
  tolerance of each particle's own, estimated by Monte Carlo arithmetic, and what a flat one let through;
* that a bare literal like ``1.0`` makes a kernel's arithmetic float64 on a GPU and not in
  the simulator, and how reading the PTX catches it.
"""

# %% [markdown]
# Napkin math.  float32 has a 24-bit significand: a coordinate x is stored to within
# u |x| with u = 2^-24 = 6e-8.  A cloth 1 m across, centred, is stored to 6e-8 m; the
# same cloth 1000 m from the origin to 6e-5 m, already 1.5% of a 4 mm radius.  So the
# kernels work on x - origin.  The box centre is a poor origin: one particle parked
# 1e6 m away puts the centre 5e5 m from the cloth.  The per-axis median stays with
# the bulk however far a few particles are.
#
# Rounding the origin right is not enough: two spheres exactly 2R apart are touching
# in float64 and, after rounding, either touching or not.  So every comparison is
# widened by its own error bound (kernels/precision.py derives them): boxes grow by
# 8 u M_i (M_i: the particle's largest |coordinate| plus R), contact distances by
# 16 u (M_i + M_j).  A pair can then only gain, never lose: the device reports every
# pair float64 does, plus pairs that miss by less than their bound.

# %%
import numpy as np
from _common import Lesson, check, plt

import kernels
import kernels.bounds
from kernels import precision
from kernels import reference as ref
from kernels.bounds import write_swept_bounds
from kernels.precision import contact_distance_certified, particle_magnitude
from kernels.frame import robust_centre
from validation.checks import compare_with_reference

MIN_N = 10  # measured: from 6 on, plain float32 misses a pair of this seed's clouds; 10 leaves a margin

lesson = Lesson(__doc__, default_n=40, gpu_n=4000, min_n=MIN_N,
                why_min="with fewer near-touching pairs all may round the safe way, and plain float32 shows no miss")
rng = np.random.default_rng(13)
R = 0.05


def near_touching_cloud(n):
    """Pairs (k, k + 1) a tiny fraction of a float32 ulp from touching: rounding decides their side."""
    x0 = rng.uniform(-0.6, 0.6, (n, 3))
    x1 = x0 + rng.normal(0, 0.03, (n, 3))
    for k in range(0, n - 1, 2):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        x0[k + 1] = x0[k] + (2 * R + rng.uniform(-1, 1) * 1e-9) * direction
        x1[k + 1] = x0[k + 1] + (x1[k] - x0[k])  # the same motion: the distance stays at the gap
    return x0, x1


# %%
lesson.cell("The origin: a median, not the box centre",
            "One particle parked at 1e6 drags the box centre away from the cloth; the per-axis median stays with it.")
x0, x1 = near_touching_cloud(lesson.n)
far0, far1 = np.vstack([x0, [1e6, 0, 0]]), np.vstack([x1, [1e6, 0, 0]])
box_centre = 0.5 * (np.minimum(far0.min(0), far1.min(0)) + np.maximum(far0.max(0), far1.max(0)))
median = robust_centre(far0, far1)
print(f"one particle parked at 1e6: box centre {box_centre.round(1).tolist()}, median {median.round(3).tolist()}")
for name, origin in (("box centre", box_centre), ("median", median)):
    m = precision.magnitudes(far0[:-1] - origin, far1[:-1] - origin, R)
    print(f"  origin at the {name}: the bulk's contact bound 32 u (M_i + M_j) up to "
          f"{precision.contact_bound(m.max(), m.max()):.2e} m (R = {R})")
check(np.abs(median).max() < 1.0, "the median stays with the bulk")

# %%
lesson.cell("Plain float32 misses pairs: the same kernels with the pads taken out",
            "Boxes rounded outward, contact distances inflated by their error bounds: no pair float64 finds is lost.")
lesson.show_kernel(write_swept_bounds, particle_magnitude, contact_distance_certified,
                   reference=(ref.swept_sphere_bounds, precision.box_bound, precision.contact_bound))
# (the simulator reads the pads as module constants each time a kernel runs, so they can be set to zero here;
# a GPU compiles them into its kernels, so on a GPU this comparison is left to the simulator)
plain_misses, certified_misses, extras = 0, 0, 0
saved = kernels.bounds.BOX_PAD, precision.CONTACT_PAD
for trial in range(3):
    x0, x1 = near_touching_cloud(lesson.n)
    if kernels.IS_SIMULATOR:
        kernels.bounds.BOX_PAD, precision.CONTACT_PAD = np.float32(0.0), np.float32(0.0)
        try:
            plain = compare_with_reference(kernels.detect(x0, x1, R), x0, x1, R)
        finally:
            kernels.bounds.BOX_PAD, precision.CONTACT_PAD = saved
        plain_misses += len(plain.missed_pairs) + len(plain.late_toi)
    certified = compare_with_reference(kernels.detect(x0, x1, R), x0, x1, R)
    certified_misses += len(certified.missed_pairs) + len(certified.missed_candidates) + len(certified.late_toi)
    extras += certified.extra_pairs
    if trial == 0:
        if kernels.IS_SIMULATOR:
            print("plain float32:", plain.summary())
        print("certified:    ", certified.summary())
print(f"over 3 clouds of {lesson.n // 2} near-touching pairs: plain float32 missed or was late on {plain_misses}, "
      f"the certified kernels on {certified_misses}, reporting {extras} extra pairs within their bounds")
if kernels.IS_SIMULATOR:
    print("(the simulator computes some steps in float64, e.g. math.sqrt, so plain float32 misses fewer pairs here "
          "than on a GPU)")
check(certified_misses == 0, "the certified kernels miss nothing float64 finds")
if kernels.IS_SIMULATOR:
    check(plain_misses > 0, "without the pads the same scenes lose pairs: the checker can fail, and did")

# %%
lesson.cell("What the bounds cost, and the plot",
            "Each pair's bound grows with its own magnitude: an outlier blurs only its own pairs.")
# Each bound grows with the pair's own magnitude.  The contact pad makes the time of impact come early by
# the pad over the closing speed; at 1 m and a closing speed of one radius a step that is about 1e-4.
magnitude = np.logspace(-2, 7, 50)
fig, ax = plt().subplots(figsize=(6.2, 3.8))
ax.loglog(magnitude, precision.box_bound(magnitude, magnitude), label="extra candidate: box gap bound")
ax.loglog(magnitude, precision.contact_bound(magnitude, magnitude), label="extra pair: contact distance bound")
ax.axhline(0.4 * 0.01, color="gray", ls=":", label="R = 0.4 L for a 1 cm cloth spacing")
ax.set_xlabel("particle magnitude M (m): largest |coordinate - origin| + R")
ax.set_ylabel("bound per pair (m)")
ax.set_title("Certified float32: how far an extra pair may be from float64's answer", fontsize=9)
ax.grid(True, which="both", alpha=0.3)
ax.legend(fontsize=8, loc="upper left")
lesson.save(fig, "13_precision.png")
crossing = magnitude[np.argmax(precision.contact_bound(magnitude, magnitude) > 0.004)]
print(f"the contact bound reaches R = 4 mm at a magnitude of about {crossing:.2g} m: keep coordinates within "
      "kilometres of the bulk's median, and an outlier beyond that only blurs its own pairs")
check(precision.contact_bound(1.0, 1.0) < 1e-5, "near the origin the bound is far below any radius")

# %% [markdown]
# Reading the plot: both bounds are straight lines of slope one, u times a small
# constant times the magnitude.  A cloth a metre across pays micrometres; a particle
# parked a million metres away pays metres, for its own pairs only.  That is why the
# origin is a median: it keeps M small for the particles that matter.

# %%
lesson.cell("The cloth step against float64: a tolerance per particle",
            "A step's rounding differs a thousandfold between particles, so one flat tolerance fits none of them.")
# The cloth step (lesson 9) has no certified answer to hold it to: it is hundreds of float32 projections in
# Gauss-Seidel chains and contact rounds, and a rigorous bound through them multiplies every projection's
# Lipschitz factor (up to about 4.5 in the max norm) until it says nothing.  So the tests compare the device's
# step with its float64 twin (validation/sim/twin.py) within a tolerance estimated per particle by Monte
# Carlo arithmetic: the twin runs 64 more times with every stage's moved particles perturbed by a random
# fraction of float32's unit roundoff (half the draws keep their fractions from stage to stage, as the roundings
# of an iteration that has converged repeat), and a particle may be off by 8 times (its largest deviation plus
# one unit roundoff of its coordinate).
# Napkin math for what it must separate: a particle at 0.04 m from the origin rounds by u x 0.04 = 2.4e-9 m;
# a 5% error in gravity moves a freely falling particle by 0.05 g dt^2 = 1.2e-5 m at dt = 1/200 s, and one
# that springs or contacts hold by less.
from validation.sim import scenes  # noqa: E402
from validation.sim import twin as cloth_reference

drape = scenes.drape(nx=4, ny=10, dt=1 / 200)
x, v, _ = cloth_reference.advance(drape, drape.x, drape.v, 12)  # the twin (numpy, fast) lands the layer on the table
drape.set_state(x=x, v=v)
x, v = drape.x.copy(), drape.v.copy()  # as the device holds them, in float32


want, stats = drape.reference_step(x, v)
tolerance = cloth_reference.step_tolerance(drape, cloth_reference.step_run(drape, x, v), seed=13, want=want)
_, got = drape.step()
err = np.abs(got - want).max(axis=1)
kept_gravity = drape.gravity
GRAVITY_ERROR = 0.05
drape.gravity = tuple((1 + GRAVITY_ERROR) * np.array(kept_gravity))
mutant, _ = drape.reference_step(x, v)
drape.gravity = kept_gravity
wrong = np.abs(mutant - want).max(axis=1)
rejected = cloth_reference.mismatches(mutant, want, tolerance)
FLAT = 2e-5  # the one number the step tests used before
print(f"a drape of {drape.n} particles, {stats['pairs']} colliding pairs this step: tolerance from "
      f"{tolerance.min():.1e} to {tolerance.max():.1e} m; the device is off by at most {err.max():.1e} m, "
      f"{(err / tolerance).max():.2f} of its own tolerance")
print(f"gravity {GRAVITY_ERROR:.0%} off moves particles by up to {wrong.max():.1e} m: {len(rejected)} particles "
      "beyond their own "
      f"tolerance, {int((wrong > FLAT).sum())} beyond a flat {FLAT:g}")
order = np.argsort(tolerance)
fig, ax = plt().subplots(figsize=(6.2, 3.8))
ax.semilogy(tolerance[order], "-", color="C0", label="tolerance: 8 x (rounding spread + unit roundoff)")
ax.semilogy(np.maximum(err[order], 1e-12), ".", color="C2", label="device minus twin (0 drawn at 1e-12)")
ax.semilogy(np.maximum(wrong[order], 1e-12), "x", color="C3", ms=4,
            label=f"gravity {GRAVITY_ERROR:.0%} off, minus twin")
ax.axhline(FLAT, color="gray", ls="--", label=f"flat {FLAT:g} (before)")
ax.set_xlabel("particle, by its tolerance")
ax.set_ylabel("distance from the float64 twin (m)")
ax.set_title("One step of a drape: each particle against its own rounding", fontsize=9)
ax.grid(True, which="both", alpha=0.3)
ax.legend(fontsize=7, loc="lower right")
lesson.save(fig, "13_step_tolerance.png")
check(stats["pairs"] > 0, "the compared step has contacts")
check(not len(cloth_reference.mismatches(got, want, tolerance)),
      "every particle of the device step is within its own tolerance")
check(len(rejected) > 0, f"the step with gravity {GRAVITY_ERROR:.0%} off is rejected")
check(not (wrong > FLAT).any(), "the flat tolerance accepted it")

# %% [markdown]
# Reading the plot: the tolerance climbs over more than three decades from left to right.  On the left are
# the table's pinned particles (the lower layer of the folded sheet), which the device and the mutant leave
# exactly where they were (drawn at the bottom).  Next comes the fold's first free row, out of contact.  Its
# springs to the pinned row sit at their strain limit, where the sweeps repeat the same roundings round after
# round, so its tolerance is a few 1e-7 m although the device is off there by a few 1e-10 m: the estimate is
# loose where it has to cover a converged iteration.  On the right are the rest of the fold and the falling
# layer, in contact or chained to it, with tolerances near 1e-6 m.  The wrong gravity (crosses) lands above
# the line on many of them and is rejected, while the device's errors (dots) stay an order of magnitude under
# it.  Everything sits below the dashed flat tolerance, which accepted the wrong step.

# %%
lesson.cell("One more float32 trap: a literal",
            "The GPU computes in the types Numba infers, the simulator in the types NumPy infers; they differ.")
# Numba types a bare Python literal such as 1.0 as float64, and float32 op float64 is float64.  So
# `min(x[i], 1.0 + limit)` on float32 data compiles to a conversion, a float64 add and a float64 compare on a
# GPU: half the float32 rate on an H100, 1/64 of it on many other cards, and a different rounding from the
# float32 the author meant.  The simulator runs the same line in NumPy 2, where a Python float takes the
# other operand's type, so it stays float32 and every test passes.  This project's cloth kernels (the strain
# sweeps and contact rounds) once ran in float64 on the GPU exactly this way (figures/PERF_NOTES.md has the
# count); the fix is a module-level np.float32 constant, and validation.bench.compile_check reads every kernel's PTX
# for `.f64`.
# Below, the same one-line kernel both ways, compiled for sm_90 in a fresh interpreter (no GPU needed: PTX is
# the compiler's output, not the card's).
TRAP = '''
import numpy as np
from numba import cuda, float32
from validation.bench.ptx import compile_without_a_gpu
from validation.bench.compile_check import float64_instructions
compile_without_a_gpu()
ONE = np.float32(1.0)

def clamp_with_a_literal(x, limit):
    for i in range(cuda.grid(1), x.shape[0], cuda.gridsize(1)):
        x[i] = min(x[i], 1.0 + limit)

def clamp_with_a_float32_constant(x, limit):
    for i in range(cuda.grid(1), x.shape[0], cuda.gridsize(1)):
        x[i] = min(x[i], ONE + limit)

for kernel in (clamp_with_a_literal, clamp_with_a_float32_constant):
    wide = float64_instructions(cuda.compile_ptx(kernel, (float32[:], float32), cc=(9, 0))[0])
    print(kernel.__name__, len(wide), " | ".join(" ".join(w.split()) for w in wide[:4]))
'''
import os
import subprocess
import sys
from pathlib import Path

root = Path(__file__).resolve().parents[1]
run = subprocess.run([sys.executable, "-c", TRAP], cwd=root, capture_output=True, text=True, timeout=300,
                     env=dict(os.environ, NUMBA_ENABLE_CUDASIM="0", PYTHONPATH=str(root)), stdin=subprocess.DEVNULL)
if run.returncode != 0:
    print(run.stderr[-2000:])
check(run.returncode == 0, "the two kernels compile for sm_90")
wide = {}
for line in run.stdout.splitlines():
    name, count, instructions = (line.split(" ", 2) + [""])[:3]
    wide[name] = int(count)
    print(f"{name}: {count} float64 PTX instructions" + (f", the first: {instructions} ..." if instructions else ""))
in_numpy = type(np.float32(0.5) + 1.0).__name__
print(f"and in NumPy, as the simulator computes it, float32 + 1.0 is {in_numpy}")
check(wide["clamp_with_a_literal"] > 0 and wide["clamp_with_a_float32_constant"] == 0,
      "the literal makes the GPU's arithmetic float64; the np.float32 constant keeps it float32")
check(in_numpy == "float32", "the simulator keeps float32 for the same line, so only the PTX shows the difference")

# %% [markdown]
# Reading it: the literal's kernel converts limit and each x[i] to float64, adds and takes the minimum
# there, and converts back (the compiler unrolled the loop, so the pattern repeats); the constant's kernel
# does the same work without leaving float32.  Nothing a simulator test
# checks can tell them apart, because the simulator never sees Numba's types.  So the rule lives where the
# types do: `tests/test_compile.py` compiles every kernel of the package to PTX and refuses a float64
# instruction, except in the two spatial-hash kernels that need exact float64 box sides and name that reason.
