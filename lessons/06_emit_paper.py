"""Lesson 6: the emit pass as in the paper (Algorithm 2): recovering j, then the time of impact.

What you will learn:
* one thread per slot k: the owner i and rank B from the scan, then re-running i's
  partner tests up to the B-th hit names the partner j;
* the exact swept-sphere test: the first t in [0, 1] with |d0 + t dv| = 2R, and how to
  compute it stably in float32;
* that AABB candidates and real sphere contacts differ (toi = inf: boxes meet, spheres do not).
"""

# %% [markdown]
# Pass 2 repeats pass 1's tests: slot k of thread i walks i's partners again until
# it has seen B + 1 hits.  The paper accepts this because a 2008 fragment could write
# only one output.  Then the spheres: d(t) = d0 + t dv, solve |d(t)|^2 = (2R)^2.
#
# Two passes that must agree are also two chances to disagree (a bug, or the boxes
# changed between them).  A slot whose walk ends before its B-th hit raises the
# frame's mismatch flag; the thread of i's *last* slot walks on to the end of i's
# partners and raises it if it meets one more hit, which pass 1 failed to count.  That
# walk is at most (n - 1) / 2 tests, like every other thread's, so the balance holds.

# %%
import numpy as np
from _common import Lesson, check

import kernels
from kernels import precision
from kernels import reference as ref
from kernels.emit import emit_paper, owner_of_slot
from kernels.toi import toi_from_relative
from validation.checks import assert_matches_reference
from validation.demo import folded_sheet

lesson = Lesson(__doc__, default_n=5, gpu_n=100)

# %%
lesson.cell("Slots to pairs",
            "A folded sheet plus two particles placed so that their boxes meet and their spheres never do.")
lesson.show_kernel(emit_paper, owner_of_slot, reference=ref.detect)
x0, x1, springs = folded_sheet(lesson.n, 4, 0.1)
R = 0.04
# Two resting particles beside the sheet, 1.8 R apart on every axis: their boxes (side 2R) overlap by
# 0.2 R on each axis, but their centres are 1.8 R sqrt(3) = 3.1 R > 2R apart and never move, so the
# spheres can never meet.  The emit pass must still give them a slot, with toi = inf.
corner = x0.max(axis=0) + [1.0, 0.0, 0.0]
pair = np.array([corner, corner + 1.8 * R])
x0 = np.concatenate([x0, pair])
x1 = np.concatenate([x1, pair])
lone = (len(x0) - 2, len(x0) - 1)
res = kernels.detect(x0, x1, R, method="balanced", exclude=springs, keep_buffers=True)
b = res.buffers
owner = np.searchsorted(b["offsets"], np.arange(len(b["slot_pairs"])), side="right") - 1
print(" slot | owner i | rank B | pair (i, j) | toi")
for k, ((i, j), t) in enumerate(zip(b["slot_pairs"], b["slot_toi"])):
    print(f" {k:4d} | {owner[k]:7d} | {k - b['offsets'][owner[k]]:6d} | ({i:3d}, {j:3d})  | {t:.4f}")
cmp = assert_matches_reference(res, x0, x1, R, springs)
check(cmp.ok, "pairs and times of impact equal the float64 reference")

# %%
lesson.cell("A candidate that is not a collision", "Boxes meet, spheres never do: the slot is written with toi = inf.")
slot = [k for k, (i, j) in enumerate(b["slot_pairs"]) if (i, j) == lone]
check(len(slot) == 1, f"the resting pair {lone} got exactly one slot")
gap = ref.aabb_gap(*ref.swept_sphere_bounds(x0, x1, R), lone[0], lone[1])
closest = ref.min_distance(x0[lone[0]], x1[lone[0]], x0[lone[1]], x1[lone[1]])
print(f"pair {lone}: box gap {gap:.3f} (< 0: overlapping), closest approach {closest:.4f} against 2R = {2 * R}, "
      f"toi = {b['slot_toi'][slot[0]]}")
check(gap < 0 and closest > 2 * R and np.isinf(b["slot_toi"][slot[0]]), "boxes overlap, spheres never meet, toi = inf")
check(lone not in set(map(tuple, res.pairs)), "and it is not among the colliding pairs detect returns")
print(f"{len(b['slot_pairs'])} candidate slots, {len(res.pairs)} of them collisions")

# %%
lesson.cell("One time of impact by hand", "At the reported t the two centres are 2R apart, give or take the pad.")
lesson.show_kernel(toi_from_relative, reference=ref.swept_sphere_toi)
i, j = res.pairs[0]
t = res.toi[0]
d = (x0[i] - x0[j]) + t * ((x1[i] - x0[i]) - (x1[j] - x0[j]))
# The device solves with the contact distance inflated by its own rounding bound (lesson 13), so its t comes a
# little early, never late: at t the centres are between 2R and 2R plus that pair's certified bound apart.
m = precision.magnitudes(x0 - res.origin, x1 - res.origin, R)
pad = precision.contact_bound(m[i], m[j])
print(f"pair ({i}, {j}): at t = {t:.6f} the centres are {np.linalg.norm(d):.6f} apart; 2R = {2 * R}, the pad "
      f"{pad:.1e}")
check(t == 0.0 or -1e-6 * R <= np.linalg.norm(d) - 2 * R <= pad, "the spheres touch at the reported time")
t_ref = ref.swept_sphere_toi(x0[i], x1[i], x0[j], x1[j], R)
t_early = ref.swept_sphere_toi(x0[i], x1[i], x0[j], x1[j], R + pad / 2)
print(f"float64: t = {t_ref:.6f} at 2R, {t_early:.6f} at 2R + the pad")
check(t_early - precision.TOI_SLACK <= t <= t_ref + precision.TOI_SLACK,
      "the closed-form (float64) root agrees: never later, early by at most the pad's closing time")

# %% [markdown]
# The fold closes straight down, so every slot of the sheet is a collision; the resting
# pair beside it is the other kind of slot: an AABB candidate whose spheres never meet,
# kept with toi = inf so the count and emit passes agree, and dropped from ``res.pairs``.
# In a random cloud many candidates are of that kind.  Lesson 7 removes the repeated tests.
