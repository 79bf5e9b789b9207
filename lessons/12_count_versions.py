"""Lesson 12: tuning the count pass, and the instructions you did not write.

What you will learn:
* how far the balanced count pass (lesson 04) is from the GPU's ceiling: the AABB-test
  roofline, a kernel that does only box tests on data in registers;
* six versions of the same pass side by side (v1-v6, ``kernels/count_tiled.py``):
  shared-memory tiles, register blocking, broadcasts, a split over more blocks, and one
  checker that every version must pass before it is timed;
* how to read the PTX that Numba generates, without a GPU, to see where a kernel's
  instructions go, and why v4, predicted to reach half the roofline, reached a fifth:
  Numba wraps every signed index for Python's negative indexing;
* the fix (unsigned indices, one address per partner) in v5.
"""

# %% [markdown]
# Napkin math.  The balanced pass does n(n-1)/2 box tests: 4.6e9 at n = 96K.  The
# roofline kernel (``kernels/roofline.py``) measured 1.8e12 tests/s on an H100 and an
# H200, so at the ceiling that is 2.6 ms.  The benchmark measured v1 (the paper's
# Algorithm 1) at 13.3 ms on the H200: 19% of the ceiling.  The bytes are no excuse:
# 96K boxes are 2.3 MB and live in L2.  So the question is what the SM issues per test.
# The roofline's test is about 19 PTX instructions: 6 additions standing in for the
# partner's 6 loads, 6 comparisons, 5 ands, a select and an add.

# %%
import numpy as np
from _common import Lesson, check, plt
from numba import cuda

import kernels
from kernels import reference
from kernels.count_tiled import (COUNT_VERSIONS, TPB_TILED, count_balanced_tiled_x4_aos, launch_count_version,
                                 load_tile_aos, owned_hit_at)
from validation.bench.sweeps import roofline
from validation.bench.timing import event_ms
from validation.bench.fig12 import sheet_of
from validation.bench.ptx_inner_loop import counts_from_a_fresh_interpreter

lesson = Lesson(__doc__, default_n=97, gpu_n=4001, min_n=8,  # the check runs the float64 reference: O(n^2) on the CPU
                why_min="the smallest folded sheet has 8 particles")
radius = 0.4 * 0.01
REPEATS = 1 if kernels.IS_SIMULATOR else 20
# the simulator runs each CUDA thread in Python and pays a switch per thread at each barrier: small blocks there
TPB = 32 if kernels.IS_SIMULATOR else TPB_TILED

# %%
lesson.cell("Step 1: the ceiling", "The roofline kernel: box tests on data in registers, nothing else.")
peak = roofline(max(3, REPEATS))
if kernels.IS_SIMULATOR:
    print(f"roofline kernel: {peak['tests_per_s']:.3e} AABB tests/s of simulated threads: not a GPU's ceiling, "
          "so this run reports no fraction of it")
else:
    print(f"roofline: {peak['tests_per_s']:.3e} AABB tests/s ({kernels.device_name()})")

# %%
lesson.cell("Step 2: one checker for every version",
            "Every version must give the float64 reference's counts before it is timed.")
lesson.show_kernel(count_balanced_tiled_x4_aos, load_tile_aos, owned_hit_at, reference=reference.counts)
# Each version must give, for every primitive, the number of its balanced partners
# (lesson 04) whose boxes overlap and which are not springs: the float64 reference's
# counts.  The output is poisoned with -1 first, so a version that skips an entry fails.
x0, x1, springs, _ = sheet_of(lesson.n)
n = len(x0)
res = kernels.detect(x0, x1, radius, exclude=springs, keep_buffers=True)
lo = (res.buffers["lo"] - res.buffers["origin"]).astype(np.float32)
hi = (res.buffers["hi"] - res.buffers["origin"]).astype(np.float32)
want = reference.counts(lo.astype(np.float64), hi.astype(np.float64), True, springs)
table = kernels.ExclusionTable(springs, n)
d_lo, d_hi = cuda.to_device(lo), cuda.to_device(hi)
for version in COUNT_VERSIONS:
    d_counts = cuda.to_device(np.full(n, -1, np.int32))
    launch_count_version(version, d_lo, d_hi, table.d_off, table.d_nbr, d_counts, TPB)
    check(np.array_equal(d_counts.copy_to_host(), want), f"{version} gives the reference counts at n = {n}")
check(want.sum() > 0, f"the frame has candidates to count ({want.sum()})")

# %%
lesson.cell("Step 3: where the instructions go (PTX, compiled on the CPU)",
            "v3-v5 compiled for sm_90 without a GPU: the instructions each spends loading one tile partner.")
# ``validation.bench.ptx_inner_loop`` compiles v3-v5 for sm_90 without a GPU and counts the
# instructions each spends, per tile partner, before its first box test.  It runs in a
# fresh interpreter because PTX needs the real compiler, not the simulator.
counts, table_text = counts_from_a_fresh_interpreter()
print(table_text)
# v4's 51 instructions for six loads: for ``tile[3 * size + e]`` with a signed e, Numba
# emits the check Python's ``a[-1]`` needs (if the index is negative, add the length):
# a shift, an and and an add, all in 64 bits, before every load.  v5 indexes with
# ``uint32``, which cannot be negative, so Numba emits no wrap and LLVM folds the six
# loads into one address plus fixed offsets.
check(counts["v5"]["instructions"] * 2 < counts["v4"]["instructions"],
      "v5 spends less than half of v4's instructions loading a partner")
versions = [v for v in ("v3", "v4", "v5") if v in counts]
p = plt()
fig, ax = p.subplots(figsize=(6, 3.6))
wide = [counts[v]["wide"] for v in versions]
narrow = [counts[v]["instructions"] - counts[v]["wide"] for v in versions]
ax.bar(versions, wide, label="64-bit integer (index wrap, addresses)")
ax.bar(versions, narrow, bottom=wide, label="other: the 6 shared loads, 32-bit arithmetic")
ax.axhline(4 * 13, color="k", ls="--", lw=1, label="v4/v5: the four box tests that follow (about 13 each)")
ax.set_ylabel("PTX instructions per tile partner\nbefore its first test")
ax.set_title("Loading one partner from the tile (sm_90 PTX)", fontsize=9)
ax.set_ylim(0, 1.5 * max(max(counts[v]["instructions"] for v in versions), 4 * 13))  # room for the legend
ax.legend(fontsize=7, loc="upper right")
lesson.save(fig, "12_ptx_per_partner.png")

# %%
lesson.cell("Benchmark: every version against the ceiling",
            "On a GPU: each version's AABB tests per second as a fraction of the roofline.  In the simulator: only "
            "its Python time, because a fraction of a simulated roofline is not a GPU number.")
sizes = [n] if kernels.IS_SIMULATOR else [24000, 96000, 384000]
rows = {v: [] for v in COUNT_VERSIONS}
for size in sizes:
    a0, a1, s, _ = sheet_of(size)
    r = kernels.detect(a0, a1, radius, exclude=s, keep_buffers=True)
    b_lo = cuda.to_device((r.buffers["lo"] - r.buffers["origin"]).astype(np.float32))
    b_hi = cuda.to_device((r.buffers["hi"] - r.buffers["origin"]).astype(np.float32))
    t = kernels.ExclusionTable(s, len(a0))
    out = cuda.device_array(len(a0), np.int32)
    tests = len(a0) * (len(a0) - 1) / 2
    for version in COUNT_VERSIONS:
        run = lambda: launch_count_version(version, b_lo, b_hi, t.d_off, t.d_nbr, out, TPB)  # noqa: E731
        if not kernels.IS_SIMULATOR:
            run()  # warm-up: the first launch compiles
        ms = float(np.median([event_ms(run) for _ in range(REPEATS)]))
        rows[version].append((len(a0), ms, tests / (ms * 1e-3) / peak["tests_per_s"]))
        if kernels.IS_SIMULATOR:
            print(f"n = {len(a0):7d} {version}: {ms:9.1f} ms of simulated threads (the simulator: not a GPU time)")
        else:
            print(f"n = {len(a0):7d} {version}: {ms:9.3f} ms, {100 * rows[version][-1][2]:6.2f}% of the roofline")
fig, ax = p.subplots(figsize=(6, 3.8))
if kernels.IS_SIMULATOR:
    ax.bar(list(COUNT_VERSIONS), [rows[v][0][1] for v in COUNT_VERSIONS])
    ax.set_xlabel(f"count pass version (n = {sizes[0]}, one launch each)")
    ax.set_ylabel("SIMULATOR wall time, ms\n(simulated threads: not a GPU time)")
    ax.set_title("Count pass versions in the CUDA simulator: no roofline fraction, these are not GPU numbers",
                 fontsize=8)
else:
    for version in COUNT_VERSIONS:
        ax.semilogx([q[0] for q in rows[version]], [100 * q[2] for q in rows[version]], "o-", label=version)
    ax.set_xlabel("particles n (folded sheet)")
    ax.set_ylabel("% of the AABB-test roofline")
    ax.set_title(f"Count pass versions ({kernels.device_name()})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
lesson.save(fig, "12_count_versions.png")

# %% [markdown]
# In the simulator the bars say only how long Python took to imitate each version (v3-v5
# pay for their barriers there); they are not GPU times and no fraction of a roofline can
# be made of them, so none is printed.  On a GPU the plot is the fraction; read it
# against the stored runs (``figures/bench.json``, curtain frames, 2026-12-13, H200):
# at 24K every version is far from the ceiling, because 24K threads (6K for the versions
# that own four primitives a thread) do not fill 132 SMs for long; at 96K v1 reached
# 19%, v2 17%, v3 18% and v4 20%.  v4 removed the shared-memory traffic it was designed
# to remove and gained nothing, because the instructions around each load, not the
# loads, were the cost: the PTX count above shows it.  v5 was written from that count,
# after the run; its prediction, from 16.5 instructions a test against the roofline's
# 19.4, is at least half the ceiling from 96K on.  It has not yet run on a GPU: this
# lesson on a GPU, or ``python -m validation.bench``, measures it.
