"""Lesson 3: the unbalanced count pass (the paper's Fig. 3).

What you will learn:
* how the paper's pass 1 counts, per primitive, the swept AABBs it overlaps;
* why giving thread i the pairs (i, j > i) wastes half the GPU: thread 0 does n - 1
  tests, thread n - 1 none, and a launch lasts as long as its slowest thread;
* how to check a kernel's output against a float64 reference.
"""

# %% [markdown]
# n primitives make n(n-1)/2 pairs.  The obvious split hands thread i every j > i.
# Napkin math: the total work is n(n-1)/2 tests, the mean thread does (n-1)/2, but
# the *longest* thread does n - 1, twice the mean.  On a GPU whose threads run in
# lock-step warps, the warp holding thread 0 sets the pace: about half of all lanes
# idle, on average, over the launch.

# %%
import numpy as np
from _common import Lesson, check, plt

from numba import cuda

from kernels import reference as ref
from kernels.count import (TPB_COUNT, count_hits, count_unbalanced, is_candidate, num_partners_unbalanced, partner,
                           work_per_thread)
from kernels.inputs import blocks_for, exclusion_csr

lesson = Lesson(__doc__, default_n=40, gpu_n=4096, min_n=2, why_min="a pair needs two primitives")

# %%
lesson.cell("Stage 1: the boxes", "Random swept-sphere boxes (stage 1 of the pipeline; lesson 2 explains them).")
n = lesson.n
rng = np.random.default_rng(3)
x0 = rng.uniform(0, 1, (n, 3)) * (n / 40) ** (1 / 3)
x1 = x0 + rng.normal(0, 0.05, (n, 3))
R = 0.08
lo, hi = ref.swept_sphere_bounds(x0, x1, R)
off, nbr = exclusion_csr(np.zeros((0, 2), np.int64), n)
print(f"{n} swept-sphere boxes, R = {R}")

# %%
lesson.cell("Stage 2: the unbalanced count", "Thread i walks j = i+1 .. n-1 and counts the boxes that overlap its own.")
lesson.show_kernel(count_unbalanced, count_hits, num_partners_unbalanced, partner, is_candidate,
                   reference=ref.counts)
d_counts = cuda.device_array(n, np.int32)
count_unbalanced[blocks_for(n, TPB_COUNT), TPB_COUNT](cuda.to_device(lo.astype(np.float32)),
                                                     cuda.to_device(hi.astype(np.float32)),
                                                     cuda.to_device(off), cuda.to_device(nbr), d_counts)
counts = d_counts.copy_to_host()
print("hits per thread:", counts[:20], "..." if n > 20 else "")
check(np.array_equal(counts, ref.counts(lo, hi, balanced=False)), "counts equal the float64 reference")

# %%
lesson.cell("How much work does each thread do?",
            "The tests each thread makes: the longest thread sets the launch's time.")
d_work = cuda.device_array(n, np.int64)
work_per_thread[blocks_for(n, TPB_COUNT), TPB_COUNT](False, d_work)
work = d_work.copy_to_host()
check(work.sum() == n * (n - 1) // 2, "the threads together test every pair once")
print(f"longest thread: {work.max()} tests, mean {work.mean():.1f}: "
      f"lanes busy on average {work.mean() / work.max():.0%} of the launch")

# %%
lesson.cell("The figure: Fig. 3 of the paper, measured", "Tests per thread against the thread index.")
p = plt()
fig, ax = p.subplots(figsize=(6, 3.5))
ax.bar(np.arange(n), work, width=1.0, color="C0")
ax.axhline(work.mean(), color="C3", ls="--", label=f"mean {work.mean():.1f}")
ax.set_xlabel("thread (primitive) index i")
ax.set_ylabel("AABB tests done by thread i")
ax.set_title(f"Unbalanced split, n = {n}: thread i tests every j > i (Fig. 3)")
ax.legend()
lesson.save(fig, "03_unbalanced_work.png")

# %% [markdown]
# The staircase is the problem: the left-most threads do almost all the work.  The
# dashed line is where every thread would be if the work were shared out evenly:
# lesson 4 does exactly that, without changing a single count.
