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

# %%
import numpy as np
from _common import Lesson, check

import kernels
from kernels import reference as ref
from validation.checks import assert_matches_reference
from validation.demo import folded_sheet

lesson = Lesson(__doc__, default_n=5, gpu_n=100)
x0, x1, springs = folded_sheet(lesson.n, 4, 0.1)
R = 0.04
res = kernels.detect(x0, x1, R, method="balanced", exclude=springs, keep_buffers=True)
b = res.buffers
owner = np.searchsorted(b["offsets"], np.arange(len(b["slot_pairs"])), side="right") - 1
print(" slot | owner i | rank B | pair (i, j) | toi")
for k, ((i, j), t) in enumerate(zip(b["slot_pairs"], b["slot_toi"])):
    print(f" {k:4d} | {owner[k]:7d} | {k - b['offsets'][owner[k]]:6d} | ({i:3d}, {j:3d})  | {t:.4f}")
cmp = assert_matches_reference(res, x0, x1, R, springs)
check(cmp.ok, "pairs and times of impact equal the float64 reference")
lesson.pause("check the time of impact by hand")

# %% One time of impact by hand
i, j = res.pairs[0]
t = res.toi[0]
d = (x0[i] - x0[j]) + t * ((x1[i] - x0[i]) - (x1[j] - x0[j]))
print(f"pair ({i}, {j}): at t = {t:.6f} the centres are {np.linalg.norm(d):.6f} apart; 2R = {2 * R}")
check(abs(np.linalg.norm(d) - 2 * R) < 1e-5 or t == 0.0, "the spheres touch at the reported time")
t_ref = ref.swept_sphere_toi(x0[i], x1[i], x0[j], x1[j], R)
check(abs(t - t_ref) < 1e-5, "the closed-form (float64) root agrees")

# %% [markdown]
# Every slot here is also a collision because the fold closes straight down; in a
# random cloud many AABB candidates have toi = inf.  Lesson 7 removes the repeated
# tests.
