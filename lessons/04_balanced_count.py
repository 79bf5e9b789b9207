"""Lesson 4: the balanced count pass (Algorithm 1, Fig. 4), odd and even n.

What you will learn:
* the wrap-around rule: thread T tests T against (T + k) mod n for k = 1..(n-1)/2;
* why every pair is still tested exactly once, and the care even n needs (offset
  n/2 joins T and T + n/2 from both ends: only the lower half takes it);
* that the counts move between threads but their total does not.
"""

# %% [markdown]
# Pair (i, j) goes to thread min(i, j) if |i - j| <= (n - 1)/2, else to max(i, j).
# Every thread then does (n - 1)/2 tests (even n: the lower half one more), so the
# slowest thread does half of what it did in lesson 3.

# %%
import numpy as np
from _common import Lesson, check, plt

from numba import cuda

from kernels import reference as ref
from kernels.count import (TPB_COUNT, count_balanced, count_unbalanced, list_partners, num_partners_balanced,
                           work_per_thread)
from kernels.inputs import blocks_for, exclusion_csr

lesson = Lesson(__doc__, default_n=40, gpu_n=4096, min_n=2, why_min="a pair needs two primitives")

# %%
lesson.cell("Every pair exactly once, for an odd and an even n",
            "Thread T's partners are (T + k) mod n, k = 1..(n-1)/2; for even n only the lower half takes k = n/2.")
for n in (7, 8):
    d_partners = cuda.device_array((n, n), np.int64)
    list_partners[1, n](True, d_partners)
    partners = d_partners.copy_to_host()
    print(f"n = {n}: thread -> partners")
    for t in range(n):
        print(f"  {t}: {[int(j) for j in partners[t] if j >= 0]}")
    seen = sorted((min(t, j), max(t, j)) for t in range(n) for j in partners[t] if j >= 0)
    check(seen == [(i, j) for i in range(n) for j in range(i + 1, n)], f"n = {n}: every pair once")

# %%
lesson.cell("Same boxes as lesson 3, balanced", "The counts move between threads; their total, m, does not.")
lesson.show_kernel(count_balanced, num_partners_balanced, reference=(ref.counts, ref.tests_per_thread))
n = lesson.n
rng = np.random.default_rng(3)
x0 = rng.uniform(0, 1, (n, 3)) * (n / 40) ** (1 / 3)
x1 = x0 + rng.normal(0, 0.05, (n, 3))
lo, hi = ref.swept_sphere_bounds(x0, x1, 0.08)
off, nbr = exclusion_csr(np.zeros((0, 2), np.int64), n)
args = [cuda.to_device(a) for a in (lo.astype(np.float32), hi.astype(np.float32), off, nbr)]
counts = {}
for name, kernel in (("unbalanced", count_unbalanced), ("balanced", count_balanced)):
    d = cuda.device_array(n, np.int32)
    kernel[blocks_for(n, TPB_COUNT), TPB_COUNT](*args, d)
    counts[name] = d.copy_to_host()
    check(np.array_equal(counts[name], ref.counts(lo, hi, name == "balanced")), f"{name} counts equal the reference")
print("balanced hits per thread:", counts["balanced"][:20])
check(counts["balanced"].sum() == counts["unbalanced"].sum(), "same total m either way")

# %%
lesson.cell("Work per thread, both splits (Figs. 3 and 4)", "The unbalanced staircase against the balanced flat line.")
work = {}
for balanced in (False, True):
    d = cuda.device_array(n, np.int64)
    work_per_thread[blocks_for(n, TPB_COUNT), TPB_COUNT](balanced, d)
    work[balanced] = d.copy_to_host()
print(f"longest thread: unbalanced {work[False].max()}, balanced {work[True].max()} tests")
p = plt()
fig, ax = p.subplots(figsize=(6, 3.5))
ax.bar(np.arange(n), work[False], width=1.0, alpha=0.4, label="unbalanced (Fig. 3)")
ax.bar(np.arange(n), work[True], width=1.0, alpha=0.8, label="balanced (Fig. 4)")
ax.set_xlabel("thread index")
ax.set_ylabel("AABB tests per thread")
ax.set_title(f"Work per thread, n = {n}")
ax.legend()
lesson.save(fig, "04_balanced_work.png")

# %% [markdown]
# The balanced bars are flat: no thread waits for another.  On an H200 at n = 24,000
# this made the count pass 1.8x faster (figures/gpu_check_NVIDIA_H200.json).
