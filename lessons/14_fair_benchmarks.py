"""Lesson 14: benchmarking fairly: the same peer, one grid setting changed, and the verdict moves 15x.

What you will learn:
* why a peer in a benchmark must be set up as its best user would set it up, and its
  configuration recorded beside its time;
* how NVIDIA Warp's ``HashGrid`` wraps cell coordinates modulo its dims, so a grid too
  small for the frame folds distant cells onto one and every query walks their points;
* how to check a peer's pair set against the float64 reference before timing it, so a
  fast wrong answer is never a time;
* how to read the stored H100 runs: the verdict "ours is 4x faster" against a 128^3 grid
  became "ours is 2x slower" at 1M against the same grid sized from the frame.
"""

# %% [markdown]
# Napkin math.  A 1M-particle sheet at spacing L = 0.01 is 10 m across.  With R = 0.35 L
# and the cloth's motion, a swept box's half-side h is about 0.004 m, and the benchmark
# used to query a cube of half-side 2 sqrt(3) h (0.014 m) in cells as wide: about 700
# cells across the sheet.  ``wp.HashGrid(128, 128, 128)`` has 128 cells an axis and takes
# a cell's coordinates modulo 128, so some 700 / 128 = 5.5 real cells an axis, 30 in the
# plane, land in each physical cell: a query meant for a few neighbours gets the points of
# thirty distant places too, and tests every one.  The query cube itself was also too big:
# two boxes overlap only when their centres are within h_i + h_j <= 2 h per axis, so a
# cube of half-side 2 h suffices, and its volume is (sqrt 3)^3 = 5.2 times smaller.
#
# Nothing was wrong with Warp: the pair set was exact either way (the wrapped points fail
# the box test).  Only the time was wrong, and with it every "x times faster" that quoted it.

# %%
import json
import time

import numpy as np
from _common import ROOT, Lesson, check, plt

import kernels
from kernels import reference
from kernels.frame import centred_float32
from validation.bench import records

lesson = Lesson(__doc__, default_n=1500, gpu_n=200000, min_n=200,
                why_min="a shorter ribbon is under about 128 of the old grid's cells long, so nothing wraps")
try:
    import warp as wp
except ImportError:  # the peers extra: pip install -e ".[peers]" (the test extra includes it)
    raise SystemExit("lesson 14 needs NVIDIA Warp: pip install -e '.[peers]'")
from validation.bench.peer_runs import check_pairs  # noqa: E402
from validation.bench.peers_warp import WarpHashGrid  # noqa: E402  (after warp: its kernels are Warp's)

wp.config.quiet = True
wp.init()
device = "cuda" if not kernels.IS_SIMULATOR and wp.is_cuda_available() else "cpu"
REPEATS = 5 if device == "cpu" else 50


def strip_of(n: int, spacing: float = 0.01, seed: int = 14):
    """A ribbon folded onto itself: two layers of a strip one particle wide, 0.6 L apart (so the layers' spheres,
    2R = 0.7 L across, meet), moving a little; n / 2 particles long, so that a 128-cell grid wraps along it.
    Returns x0, x1, radius and the springs along each layer (excluded pairs)."""
    rng = np.random.default_rng(seed)
    cols = n // 2
    u = np.arange(cols) * spacing
    layer = np.stack([u, np.zeros(cols), 0.1 * spacing * np.sin(u * 40.0)], axis=1)
    x0 = np.concatenate([layer, layer + [0.3 * spacing, 0.0, 0.6 * spacing]])
    x1 = x0 + rng.normal(0.0, 0.05 * spacing, x0.shape)
    ids = np.arange(2 * cols).reshape(2, cols)
    springs = np.stack([ids[:, :-1].ravel(), ids[:, 1:].ravel()], axis=1)
    return x0, x1, 0.35 * spacing, springs


def ms_of(peer) -> float:
    """Median wall time of one eager frame (``run`` synchronizes): the same clock for both settings."""
    peer.run()
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        peer.run()
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


# %%
lesson.cell("Step 1: one frame, two grids",
            "A ribbon folded onto itself; the same Warp HashGrid peer with 128^3 cells, then sized from the frame.")
x0, x1, radius, springs = strip_of(lesson.n)
_, x0, x1 = centred_float32(x0, x1)  # what every detector gets: centred on the frame, rounded to float32
n = len(x0)
table = kernels.ExclusionTable(springs, n)
off, nbr = table.off, table.nbr
old = WarpHashGrid.grid128(x0, x1, radius, off, nbr, device=device)
tuned = WarpHashGrid(x0, x1, radius, off, nbr, cell_factor=2.0, device=device)
for peer in (old, tuned):
    print(f"{peer.name:13s} {peer.config()['text']}")
cells_along = float(old.first.extent[0] / old.cell_width)
print(f"the ribbon is {old.first.extent[0]:.2f} m long: {cells_along:.0f} of the old grid's cells, folded onto 128 "
      f"({cells_along / 128:.1f} real cells a physical one along it)")

# %%
lesson.cell("Correctness: both settings find the float64 reference's pairs",
            "A peer's pair set is checked before it is timed; a fast wrong answer is no time.")
# The peer tests the float32 boxes as they are; the float64 reference tests exact ones.  A pair the two roundings
# disagree on is a grazing one: ours finds the reference's set and a certified margin around it, so the rule
# (``peer_runs.check_pairs``) is: every reference pair found, none beyond ours, no duplicate, each with i < j.
want = reference.detect(x0.astype(np.float64), x1.astype(np.float64), radius, springs)[0]
ours = kernels.detect(x0, x1, radius, method="spatial-hash", exclude=table).candidates
check(len(want) > n // 2, f"the folded layers meet: the reference finds {len(want)} candidate pairs")
for peer in (old, tuned):
    verdict = check_pairs(peer.pairs_host(peer.run()), ours, want, n)
    check(verdict["ok"], f"{peer.name}: {verdict['pairs']} pairs, {verdict['missed']} of the reference's missed, "
                         f"{verdict['beyond_ours']} beyond ours, {verdict['duplicates']} duplicates")

# %%
lesson.cell("Benchmark: the time the setting costs here",
            "The median of several eager frames each, on Warp's GPU device (or its CPU one without a GPU).")
t_old, t_tuned = ms_of(old), ms_of(tuned)
print(f"on Warp's {device.upper()} device, median of {REPEATS} frames each")
print(f"128^3 grid, wide query: {t_old:8.3f} ms a frame\nsized grid, tight query: {t_tuned:8.3f} ms a frame "
      f"({t_old / t_tuned:.1f}x)")
# (a time, not a check: how much slower depends on the machine; the pair sets above are what must hold)

# %% [markdown]
# The stored GPU runs tell the same story at full size.  ``figures/bench.json`` keeps the
# old peer's records, relabelled ``warp-grid128`` with their configuration and
# ``fair: false``, beside the tuned ``warp`` peer and ours.  The next cell reads the latest
# of each at every frame they share and prints the ratio a reader would have been told.

# %%
lesson.cell("The stored runs: the verdict against each setting",
            "Ours (its fastest captured method) over each Warp setting, from figures/bench.json.")
stored = ROOT / "figures" / "bench.json"
data = json.loads(stored.read_text()) if stored.exists() else {"records": []}
rows = records.fairness_rows(data["records"])
for r in rows:
    print(f"{r['device']}, {r['scene']} n = {r['n']:>7}: ours {r['ours_ms']:.3f} ms; 128^3 grid {r['old_ms']:.3f} ms "
          f"(ours {r['old_ms'] / r['ours_ms']:.1f}x faster); tuned grid {r['tuned_ms']:.3f} ms "
          f"(ours {r['tuned_ms'] / r['ours_ms']:.2f}x {'faster' if r['tuned_ms'] > r['ours_ms'] else 'as fast: slower'})")
if not rows:
    print("not measured: no device in figures/bench.json has both Warp settings and ours at one frame yet")
p = plt()
fig, ax = p.subplots(figsize=(6, 3.6))
if rows:
    labels = [f"{r['scene']}\n{r['n'] // 1000}K" for r in rows]
    xs = np.arange(len(rows))
    ax.bar(xs - 0.2, [r["old_ms"] / r["ours_ms"] for r in rows], 0.4, color="#999999",
           label="against Warp, 128^3 grid (mis-configured)")
    ax.bar(xs + 0.2, [r["tuned_ms"] / r["ours_ms"] for r in rows], 0.4, color="#1f77b4",
           label="against Warp, grid sized from the frame")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(xs, labels, fontsize=8)
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title(f"Our speed-up over the same peer, two settings ({rows[0]['device']})", fontsize=9)
else:
    ax.text(0.5, 0.5, "not measured yet", ha="center", transform=ax.transAxes)
ax.set_ylabel("peer ms / ours ms (above 1: ours faster)")
lesson.save(fig, "14_fair_benchmarks.png")

# %% [markdown]
# What the stored runs said before the peers were tuned (H100, 2026-12-22; the grey bars where the records are
# there): ours 2.9x faster than Warp's captured 128^3 `HashGrid` at 24K and 3.9-4.1x at 1M, published as "faster
# at every size".  One H100 run with the grid set up by the book (2026-12-23, recorded in issue 33; the blue bars
# once the benchmark has stored such a run): ours 1.7x faster at 24K, where its frame is one graph of small
# kernels tuned for that size, and 2.4x (flat) and 1.9x (folded) slower at 1M.  At 1M the old grid took 15x the
# tuned grid's time: one constructor argument moved the verdict that much.
#
# The rules the benchmark now follows:
#
# * set up each peer as its best user would, and sweep its knobs the way ours are swept
#   (``validation.bench.peer_runs``: the cell factor over 1 to 6 times the query, the best kept);
# * record the configuration next to the time (every peer record has a ``config``);
# * check the peer's answer before timing it (``peer_runs.check_pairs``);
# * time every contender with the same clock, in the same process, on the same frames;
# * keep a wrong comparison's records, relabelled, so the report can say what changed.
