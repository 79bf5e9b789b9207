"""Lesson 8: hierarchy culling: a quadtree over the cloth grid, refit, traversal (Fig. 5); when it pays.

What you will learn:
* why a fixed tree over the grid topology is enough: the mesh never changes, only
  the boxes do, so each step only refits the boxes bottom-up;
* how a particle's box walks the tree top-down and finds out whether it meets any
  partner at all, and how the flagged set shrinks the all-pairs passes;
* why the culling is exact, and when it costs more than it saves.
"""

# %% [markdown]
# The all-pairs passes test n(n-1)/2 pairs even when only a few particles are near
# another layer.  With a quadtree over the nx x ny grid (a node of level k = a
# 2^k x 2^k block), a particle's box descends only into nodes whose box it overlaps:
# for a flat, calm cloth that is its own neighbourhood, so it is dropped quickly.
# Napkin math: n log n box tests for the traversal, then (n_S)^2 / 2 for the passes,
# where n_S is the flagged set; it pays while n_S^2 << n^2.

# %%
import numpy as np
from _common import Lesson, check, plt

import kernels
from kernels.hierarchy import GridTree, box_meets_node, flag_colliding, refit_level
from validation.sim import scenes

lesson = Lesson(__doc__, default_n=4, gpu_n=64, min_n=3,
                why_min="a narrower drape's layers never meet within the steps the lesson runs")

# %%
lesson.cell("The tree over the grid",
            "A quadtree whose leaves are 2 x 2 blocks of particles; each level halves the grid.")
cloth = scenes.drape(nx=lesson.n, ny=2 * lesson.n, collisions=False, dt=1 / 200)
tree = GridTree(cloth.nx, cloth.ny, leaf_size=2)
print(f"{cloth.nx} x {cloth.ny} grid: {len(tree.dims)} levels, sizes {tree.dims.tolist()}, {tree.n_nodes} nodes")

# %%
lesson.cell("The flagged set as the upper layer comes down",
            "Each step: refit, walk the tree, run the passes on the flagged particles only; the all-pairs result.")
lesson.show_kernel(refit_level, flag_colliding, box_meets_node,
                   checked_against="kernels.detect with the all-pairs balanced passes (lesson 4), at every step")
STEPS = 18 if kernels.IS_SIMULATOR else 24  # the layers meet between steps 9 and 15
rows, agreed = [], 0
for step in range(STEPS):
    x0, x1 = cloth.step()
    res = kernels.detect(x0, x1, cloth.radius, method="hierarchy", exclude=cloth.exclusion,
                         grid=(cloth.nx, cloth.ny), leaf_size=2, keep_buffers=True)
    base = kernels.detect(x0, x1, cloth.radius, exclude=cloth.exclusion)
    if not np.array_equal(res.candidates, base.candidates) or not np.array_equal(res.pairs, base.pairs):
        check(False, f"step {step}: hierarchy finds exactly the all-pairs result")
    agreed += 1
    rows.append((step, len(res.buffers["subset"]), len(res.candidates)))
check(agreed == STEPS and max(r[2] for r in rows) > 0, "hierarchy found exactly the all-pairs candidates and pairs "
      "at every step, and the layers met (some step has candidates)")
print(" step | flagged particles | candidate pairs")
for step, flagged, cand in rows[::3]:
    print(f" {step:4d} | {flagged:17d} | {cand:15d}")

# %%
lesson.cell("Figure: the flagged fraction of the cloth, step by step",
            "How much of the cloth the all-pairs passes still run on.")
p = plt()
fig, ax = p.subplots(figsize=(6, 3.5))
ax.plot([r[0] for r in rows], [r[1] / cloth.n for r in rows], "o-", label="flagged particles / n")
ax.set_xlabel("step")
ax.set_ylabel("fraction of the cloth the passes run on")
ax.set_ylim(0, 1.05)
ax.set_title(f"Hierarchy culling on the drape ({cloth.n} particles)")
ax.legend()
lesson.save(fig, "08_flagged_fraction.png")

# %% [markdown]
# While the upper layer is still in the air nothing is flagged, and the passes run
# on nothing; while it crosses the table layer (response is off here, so it falls
# through), every particle near the other layer is flagged and the saving shrinks;
# once it is through, nothing is flagged again.  Exact, because a pair of overlapping boxes flags both of
# its particles.  Whether it pays in time is a GPU question: the traversal costs
# n log n box tests and several launches; compare the `hierarchy` line with the
# others in the Fig. 12 sweep (`python -m validation.bench.fig12` on a GPU).
