"""Lesson 13: certified float32: why the device can never miss a pair that float64 finds.

What you will learn:
* that float32 keeps about seven digits of a coordinate's *magnitude*, so where the
  origin sits decides how precise the whole frame is, and why the origin is a median;
* how each comparison the device makes is widened by a bound on its own rounding
  error (boxes rounded outward, contact distances inflated), so that no pair is lost;
* what that costs: a few extra pairs and slightly early times of impact, each within
  its own pair's bound, which the checker enforces pair by pair;
* that the checker can fail: the same near-touching scene run without the pads
  misses pairs, and the checker says which.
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
