"""Lesson 2: from triangles to particles, and why R >= (sqrt(2)/4) L catches the worst case.

What you will learn:
* the paper's primitive: a sphere of radius R <= L/2 around every particle, and the
  AABB of its sweep over a step (the textures tex_ABmin / tex_ABmax);
* the geometry of Fig. 9: an edge crossing a grid edge at right angles, or a vertex
  through a triangle, passes L/sqrt(2) from the nearest particles, so the spheres
  meet only if 2R >= L/sqrt(2);
* how to find that threshold numerically with the detector itself.
"""

# %% [markdown]
# One sphere per particle instead of one box per triangle: n primitives instead of
# 2n, and one exact test (two moving spheres, a quadratic) instead of fifteen cubics.
# The price: the surface between particles is covered only if the spheres are big
# enough, and big spheres hold layers apart.

# %%
import numpy as np
from _common import Lesson, check, plt

from numba import cuda

from kernels import reference as ref
from kernels.bounds import TPB_BOUNDS, swept_sphere_bounds, write_swept_bounds
from kernels.inputs import blocks_for
from kernels.status import new_status
from validation.worst_cases import CLAIMED, section_sqrt2

lesson = Lesson(__doc__, default_n=9)

# %%
lesson.cell("Stage 1: swept-sphere boxes on the device",
            "One thread per particle writes min(x0, x1) - R and max(x0, x1) + R on each axis: tex_ABmin, tex_ABmax.")
lesson.show_kernel(swept_sphere_bounds, write_swept_bounds, reference=ref.swept_sphere_bounds)
rng = np.random.default_rng(2)
n = lesson.n
x0 = rng.uniform(0, 1, (n, 3))
x1 = x0 + rng.normal(0, 0.1, (n, 3))
R = rng.uniform(0.02, 0.05, n)
lo = cuda.device_array((n, 3), np.float32)
hi = cuda.device_array((n, 3), np.float32)
swept_sphere_bounds[blocks_for(n, TPB_BOUNDS), TPB_BOUNDS](cuda.to_device(x0.astype(np.float32)),
                                                          cuda.to_device(x1.astype(np.float32)),
                                                          cuda.to_device(R.astype(np.float32)), lo, hi,
                                                          new_status())
want_lo, want_hi = ref.swept_sphere_bounds(x0, x1, R)
print("tex_ABmin (first 3):\n", lo.copy_to_host()[:3], "\ntex_ABmax (first 3):\n", hi.copy_to_host()[:3])
# the device rounds each box outward by a few float32 ulps of the particle's magnitude (kernels.precision),
# so that no overlap float64 sees can be lost: the boxes contain the reference's and exceed it by less than 1e-6
grow_lo, grow_hi = want_lo - lo.copy_to_host(), hi.copy_to_host() - want_hi
check(grow_lo.min() >= 0 and grow_hi.min() >= 0 and max(grow_lo.max(), grow_hi.max()) < 1e-6,
      "boxes contain the float64 reference's, within 1e-6")

# %%
lesson.cell("The worst cases of Fig. 9, solved by bisection on the detector",
            "The smallest R/L at which an edge crossing an edge, or a vertex through a face, still makes spheres meet.")
found = section_sqrt2()
print(f"smallest R/L that catches: edge-edge {found['edge_edge']:.4f}, vertex-face {found['vertex_face']:.4f}; "
      f"claimed sqrt(2)/4 = {CLAIMED:.4f}")
check(abs(found["edge_edge"] - CLAIMED) < 1e-3 and abs(found["vertex_face"] - CLAIMED) < 1e-3,
      "both worst cases need exactly sqrt(2)/4")

# %%
lesson.cell("Fig. 9, drawn", "A grid cell seen from above, an edge of the other layer crossing it at right angles.")
p = plt()
fig, axes = p.subplots(1, 2, figsize=(8, 4))
for ax, r in zip(axes, (0.3, CLAIMED)):
    for cx, cy in ((0, 0), (1, 0)):
        ax.add_patch(p.Circle((cx, cy), r, alpha=0.3, color="C0"))
    for cx, cy in ((0.5, -0.5), (0.5, 0.5)):
        ax.add_patch(p.Circle((cx, cy), r, alpha=0.3, color="C1"))
    ax.plot([0, 1], [0, 0], "C0-", lw=2, label="edge A (lower layer)")
    ax.plot([0.5, 0.5], [-0.5, 0.5], "C1-", lw=2, label="edge B (upper layer, crossing)")
    ax.set_title(f"R = {r:.3f} L: spheres {'meet' if 2 * r >= np.sqrt(0.5) - 1e-9 else 'miss'}")
    ax.set_aspect("equal")
    ax.set_xlim(-0.6, 1.6)
    ax.set_ylim(-1, 1)
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
axes[0].legend(fontsize=7, loc="lower left")
lesson.save(fig, "02_fig9_orthogonal_edges.png")

# %% [markdown]
# At the crossing the four particles sit L/sqrt(2) apart pairwise across the layers,
# so spheres of radius 0.3 L leave a gap and the edges pass through each other
# unseen; at sqrt(2)/4 L = 0.354 L they just touch.  The paper's Table 1 calls
# 0.3 L..0.4 L "good": the report measures what that means for real cloth.
