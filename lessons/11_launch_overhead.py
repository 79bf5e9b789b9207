"""Lesson 11: when the GPU waits on Python: launch overhead, and a frame captured as one CUDA graph.

What you will learn:
* how to measure what one kernel launch costs from Python, and why at small n it,
  not arithmetic, sets the time per frame;
* why ``detect`` must stop mid-frame to read the total m, and how a capacity and
  a status buffer in mapped memory remove that stop without ever returning a
  truncated result;
* how ``kernels.frame_graph.DetectGraph`` records a whole frame's launches into a
  CUDA graph once and replays it each frame, and that it finds the same set.
"""

# %% [markdown]
# Napkin math for the 24K-particle curtain with the spatial hash (lesson 10).  The
# frame reads and writes about 80 bytes a particle in its O(n) stages: 2 MB, about
# 1 us of H100 bandwidth; its walks do some 24K x 27 cell lookups.  The GPU's work is
# tens of microseconds.  But ``detect`` issues it as ten to fifteen launches from
# Python, plus small copies, plus one read of m in the middle; the H100 benchmark
# (``figures/bench.json``) measured 0.15-0.3 ms for stages that do a few microseconds
# of work, and 2.9 ms a frame.  A launch costs host time whatever the work: if each
# costs L and the frame makes K of them, the frame costs at least K x L.

# %%
import time

import numpy as np
from _common import Lesson, check, plt
from numba import cuda

import kernels
from kernels.frame_graph import DetectGraph
from kernels.roofline import touch_one, touch_twelve
from validation.bench.fig12 import sheet_of

lesson = Lesson(__doc__, default_n=40, gpu_n=24000, min_n=24,
                why_min="a smaller sheet has too few candidates to overflow the 16 slots the graph starts with")
radius = 0.4 * 0.01
REPEATS = 2 if kernels.IS_SIMULATOR else 20  # the simulator pays seconds a frame


def ms_of(fn, repeats=REPEATS):
    """Median wall time of fn() with the GPU idle before and after (what the caller waits)."""
    times = []
    for _ in range(repeats):
        cuda.synchronize()
        t = time.perf_counter()
        fn()
        cuda.synchronize()
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


# %%
lesson.cell("Step 1: the cost of a launch that does nothing",
            "An empty kernel, launched from Python, with one and with twelve array arguments.")
arrays = [cuda.to_device(np.ones(4, np.float32)) for _ in range(12)]
launches = 4 if kernels.IS_SIMULATOR else 200
touch_one[1, 32](arrays[0])
touch_twelve[1, 32](*arrays)
one = ms_of(lambda: [touch_one[1, 32](arrays[0]) for _ in range(launches)]) / launches
twelve = ms_of(lambda: [touch_twelve[1, 32](*arrays) for _ in range(launches)]) / launches
print(f"one empty launch: {1e3 * one:.1f} us with one array argument, {1e3 * twelve:.1f} us with twelve "
      f"({'simulator: simulated threads, not a GPU' if kernels.IS_SIMULATOR else kernels.device_name()})")

# %%
lesson.cell("Step 2: the same frame as one graph",
            "Output sized ahead, m and two flags in mapped memory, the capacity grown on overflow.")
# ``detect`` reads m after the scan to size the output.  A graph cannot stop for the
# host, so ``DetectGraph`` sizes the output first (``capacity`` slots).  The emit pass
# writes m and two flags into ``status`` (mapped host memory, three int64): a slot past
# the capacity sets OVERFLOW and is not written; pass 2 finding a different number of
# hits than pass 1 sets MISMATCH.  An overflowing frame is never returned: the capacity
# grows to fit, and the frame runs again.  We start far too small on purpose.
x0, x1, springs, _ = sheet_of(lesson.n)
n = len(x0)
x0, x1 = x0.astype(np.float32), x1.astype(np.float32)
table = kernels.ExclusionTable(springs, n)
graph = DetectGraph(n, radius, "spatial-hash", exclude=table, capacity=16)
res = graph.run(x0, x1)
how = f"replayed from a CUDA graph ({graph.capture_api})" if graph.uses_graph else "launched eagerly: " + graph.why_eager
print(f"folded sheet, n = {n}: m = {res.m} candidate slots; capacity grew from 16 to {graph.capacity}; {how}")

# %%
lesson.cell("Correctness: the same slots and times as detect on the same inputs",
            "The graph's frame, and a second frame on its own buffers, against detect.")
# (both centre host arrays before rounding them to float32; given the graph's origin, detect rounds the same way)
want = kernels.detect(x0, x1, radius, method="spatial-hash", exclude=table, origin=res.origin)
got = res.to_host()
check(res.m > 16, "the first frame overflowed the capacity it started with, so the regrowth ran")
check(np.array_equal(got.candidates, want.candidates) and np.array_equal(got.toi, want.toi),
      "DetectGraph's frame finds exactly detect's candidates and times of impact")
second = graph.run(x1, x0).to_host()  # the motion reversed: the same boxes, so the same candidates
check(np.array_equal(second.candidates, want.candidates), "a second frame on the graph's own buffers agrees")

# %%
lesson.cell("Benchmark: detect's launches against the replayed graph",
            "Milliseconds a frame, eager and as one graph, against n.")
sizes = [n // 2, n] if kernels.IS_SIMULATOR else [2000, 8000, 24000, 96000, 384000]
rows = []
for size in sizes:
    a0, a1, s, _ = sheet_of(size)
    a0, a1 = a0.astype(np.float32), a1.astype(np.float32)
    t = kernels.ExclusionTable(s, len(a0))
    d0, d1, ws = cuda.to_device(a0), cuda.to_device(a1), kernels.Workspace()
    eager = lambda: kernels.detect(d0, d1, radius, method="spatial-hash", exclude=t, output="device",  # noqa
                                   workspace=ws, stage_timing=False)
    g = DetectGraph(len(a0), radius, "spatial-hash", exclude=t)
    g.run(d0, d1)
    eager()
    rows.append((len(a0), ms_of(eager), ms_of(g.run)))
    print(f"n = {len(a0):7d}: detect {rows[-1][1]:8.3f} ms, DetectGraph.run {rows[-1][2]:8.3f} ms a frame")
p = plt()
fig, ax = p.subplots(figsize=(6, 3.8))
ax.loglog([r[0] for r in rows], [r[1] for r in rows], "o-", label="detect (one launch per stage)")
ax.loglog([r[0] for r in rows], [r[2] for r in rows], "s-", label="DetectGraph.run (one graph per frame)")
ax.set_xlabel("particles n (folded sheet)")
ax.set_ylabel("ms per frame, inputs on the device" + (" (SIMULATOR: Python time)" if kernels.IS_SIMULATOR else ""))
ax.set_title(f"Spatial hash: launches against a captured graph ({kernels.device_name()})", fontsize=9)
ax.grid(True, which="both", alpha=0.3)
ax.legend()
lesson.save(fig, "11_launch_overhead.png")

# %% [markdown]
# On a GPU the eager line is flat at small n: it is K launches times their host cost,
# and the frame's arithmetic hides beneath it.  The graph line starts far lower (one
# launch call, one sync, one read of mapped memory) and the two meet only once the
# GPU work outgrows the launch overhead, from a few hundred thousand particles on.
# ``python -m validation.bench`` times both on the benchmark frames (``+graph`` rows,
# with ``replay_ms``: replays back to back, the GPU's own time per frame).  In the
# simulator there are no graphs, so both lines measure the same Python launches.
#
# What the benchmark measured on an NVIDIA H200 (2026-12-13, ``figures/bench.json``):
# an empty launch costs 30-38 us from Python with one array argument and 134 us with
# twelve, so the eager 24K curtain frame took 2.00 ms, and as one graph 0.341 ms
# (5.9x).  Of those 0.341 ms, 0.191 ms is GPU time: more than the napkin math's tens
# of microseconds, because the frame is thirteen small kernels and each costs a few
# microseconds of latency even inside a graph.  At 1M the two are 5.08 and 3.44 ms:
# there the GPU's work is most of the frame, and the graph saves only the launches.
