"""Lesson 7: what a modern GPU removes: the direct emit, device-side totals, one read-back.

What you will learn:
* the direct emit: one thread per primitive writes all its pairs from its offset,
  so no slot re-walks a prefix of the tests;
* the host reads back one number (m) between the passes instead of every count;
* how to compare methods fairly: same inputs, warm-up first, medians, ratios.
"""

# %% [markdown]
# In the paper's emit, slot k re-tests up to (n-1)/2 partners to find one pair: for m
# slots that is up to m (n-1)/2 extra tests.  The direct emit walks each primitive
# once more, n (n-1)/2 tests in all, and writes every hit.

# %%
import numpy as np
from _common import Lesson, check, plt

import kernels
from kernels import reference as ref
from kernels.emit import emit_direct
from validation.bench.fig12 import sheet_of

lesson = Lesson(__doc__, default_n=60, gpu_n=24000, min_n=8, why_min="the smallest folded sheet has 8 particles")

# %%
lesson.cell("Every method on the same frame",
            "Warm-up first, then medians of each stage's time; every method must find the same pairs.")
lesson.show_kernel(emit_direct, reference=ref.detect)
x0, x1, springs, _ = sheet_of(lesson.n)
table = kernels.ExclusionTable(springs, len(x0))
R = 0.004
repeats = 3 if kernels.IS_SIMULATOR else 20
medians = {}
results = {}
for method in kernels.METHODS:
    kernels.detect(x0, x1, R, method=method, exclude=table)  # warm-up: compilation stays out of the numbers
    runs = [kernels.detect(x0, x1, R, method=method, exclude=table) for _ in range(repeats)]
    results[method] = runs[0]
    medians[method] = {k: float(np.median([r.timings[k] for r in runs])) for k in runs[0].timings}
    print(f"{method:>16}: " + "  ".join(f"{k} {v:.3f}" for k, v in medians[method].items() if k != "total"))
base = results["balanced"]
for method, r in results.items():
    check(np.array_equal(r.pairs, base.pairs) and np.array_equal(r.toi, base.toi), f"{method} finds the same pairs")
ratio = medians["balanced"]["emit"] / medians["balanced-direct"]["emit"]
print(f"emit: paper's / direct = {ratio:.2f}x  ({kernels.device_name()})")

# %%
lesson.cell("Stage times side by side", "Each method's median time per stage, in one bar chart.")
p = plt()
fig, ax = p.subplots(figsize=(6.5, 3.6))
stages = ["bounds", "count", "scan", "read_total", "emit", "download"]
# the methods built from the paper's passes; the spatial hash fuses its walk, scan and emit (lesson 10)
shown = [m for m in kernels.METHODS if {"count", "emit"} <= set(medians[m])]
for method in sorted(set(kernels.METHODS) - set(shown)):
    print(f"not in the chart: {method}, whose stages are {', '.join(k for k in medians[method] if k != 'total')}")
width = 0.8 / len(shown)
for k, method in enumerate(shown):
    # a stage a method does not have (the direct emits read no total before the emit) is drawn as 0
    ax.bar(np.arange(len(stages)) + width * (k - (len(shown) - 1) / 2), [medians[method].get(s, 0.0) for s in stages],
           width=width, label=method)
ax.set_xticks(range(len(stages)), stages)
ax.set_ylabel("median ms")
kind = "CUDA simulator: CPU time, not GPU time" if kernels.IS_SIMULATOR else "GPU, CUDA events"
ax.set_title(f"n = {len(x0)}, {kernels.device_name()} ({kind})", fontsize=9)
ax.legend(fontsize=8)
lesson.save(fig, "07_stage_times.png")

# %% [markdown]
# The paper's emit needs m before it can launch (one thread per slot), so its frame stops for one
# read of m (`read_total`).  The direct emit runs one thread per primitive: it writes into an output
# of fixed capacity and reports m, and any overflow, through the frame's status flags, so its frame
# never stops mid-way (a frame that overflows runs again with a larger output).  In the simulator the
# bars measure simulated threads in Python, so read the ratios only from a GPU run (`--n 24000`); the measured
# GPU numbers are in `figures/PERF_NOTES.md`.
