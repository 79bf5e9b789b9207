"""Lesson 1: the naive triangle workload, where the paper starts from.

What you will learn:
* what "traditional" self-collision detection does: one swept AABB per triangle,
  every pair of triangles, then 15 elementary CCD tests per surviving pair;
* why adjacent triangles must be skipped (they always touch);
* how the cost grows with n, measured.
"""

# %% [markdown]
# A triangle moving over a step is bounded by the box of its three vertices at t0 and
# t1.  Two triangles whose boxes overlap still need 6 vertex-face + 9 edge-edge
# tests, each a cubic root find.  A cloth of n particles has about 2n triangles:
# (2n)^2 / 2 box tests, then 15 expensive tests per candidate.

# %%
import time

import numpy as np
from _common import Lesson, check, plt

import kernels
from kernels import reference as ref
from kernels.triangles import count_triangles_balanced, is_triangle_candidate, share_a_vertex, swept_triangle_bounds
from validation.bench.fig12 import sheet_of

lesson = Lesson(__doc__, default_n=60, gpu_n=8000, min_n=8, why_min="the smallest folded sheet has 8 particles")

# %%
lesson.cell("A folded sheet", "Two layers of cloth, one falling onto the other: its triangles are the primitives.")
x0, x1, springs, faces = sheet_of(lesson.n)
print(f"{len(x0)} particles, {len(faces)} triangles (a folded two-layer sheet)")

# %%
lesson.cell("Swept triangle boxes, all pairs, skipping neighbours",
            "Every pair of triangle boxes is tested; pairs sharing a vertex are dropped, the rest need 15 CCD tests.")
lesson.show_kernel(swept_triangle_bounds, count_triangles_balanced, is_triangle_candidate, share_a_vertex,
                   reference=ref.triangle_candidates)
res = kernels.detect_triangles(x0, x1, faces)
print("first candidate face pairs:", res.candidates[:8].tolist())
print(f"{len(res.candidates)} candidates -> {15 * len(res.candidates)} elementary CCD tests")
check(np.array_equal(res.candidates, ref.triangle_candidates(x0, x1, faces)), "candidates equal brute force")
shared = [set(faces[f]) & set(faces[g]) for f, g in res.candidates]
check(not any(shared), "no candidate pair shares a vertex")

# %%
lesson.cell("Cost against n", "The same detection at half, once and twice the size: how the wall time grows.")
sizes = [lesson.n // 2, lesson.n, 2 * lesson.n]
rows = []
for n in sizes:
    a, b, _, f = sheet_of(n)
    kernels.detect_triangles(a, b, f)  # warm-up (compilation on a GPU)
    t = time.perf_counter()
    r = kernels.detect_triangles(a, b, f)
    rows.append((len(f), (time.perf_counter() - t) * 1e3, len(r.candidates)))
    print(f"{len(f):6d} triangles: {rows[-1][1]:8.2f} ms wall, {len(r.candidates)} candidates")
p = plt()
fig, ax = p.subplots(figsize=(5.5, 3.5))
ax.loglog([r[0] for r in rows], [r[1] for r in rows], "o-")
ax.set_xlabel("triangles")
ax.set_ylabel("detect_triangles wall time, ms" + (" (SIMULATOR: Python time)" if kernels.IS_SIMULATOR else ""))
ax.set_title(f"Naive triangle workload ({kernels.device_name()})", fontsize=9)
lesson.save(fig, "01_triangle_cost.png")

# %% [markdown]
# The box pass alone grows with the square of the triangle count once the device is
# full, and every candidate still costs 15 cubic solves.  In the simulator the times
# measure Python, not a GPU; run with a GPU and `--n 8000` for real numbers.  Lesson 2
# replaces the triangle by a particle.
