"""Lesson 9: putting it together: a curtain with detection and response, one captured step, its guarantees.

What you will learn:
* a mass-spring cloth step: forces, symplectic Euler, strain limiting (Gauss-Seidel by spring colour, and
  tethers to the rail);
* detection (the same frame ``DetectGraph`` captures) and an inelastic response at the time of impact,
  interleaved with strain limiting for a fixed number of rounds, then an exact check;
* why a tall curtain can fall faster than Gauss-Seidel can hold it, and how tethers catch it;
* why a wide curtain's rail is bounded by its speed, not by its duration;
* how a contact round tells "no contact" from a contact straight along an axis;
* how a whole strain sweep fits in one launch (each block sweeps its tile and a halo in shared memory), and
  why on a GPU the eight launches a sweep it replaces were still faster;
* what the step guarantees, measured on the device every step: no freeze, no overlap, strain within 10%,
  and where to see them tested with contact;
* what a step costs;
* how to see the paper's full-size curtain without a GPU: the same step in its float64 twin.
"""

# %% [markdown]
# Each step predicts x1, limits the strain, detects the candidate pairs (with a radius grown by half, so
# that what the response moves stays among them), then alternates a strain sweep and a contact round 36
# times, the contacts last.  A last, exact detection checks the result: a pair that still collides
# keeps its start position (the fail-safe).  The whole step is one CUDA graph on a GPU.  The paper's
# curtain (Fig. 7) is 160 x 150 = 24,000 particles: use `--n 160` on a GPU (n is the curtain's width; its
# height is 15/16 of it).  `python -m validation.sim.run` runs it for 300 steps and draws an animation (`--engine twin`: on
# a CPU, through the step's float64 twin; the last cell).

# %%
import numpy as np
from _common import ROOT, Lesson, check

import kernels
from validation.sim import scenes

lesson = Lesson(__doc__, default_n=10, gpu_n=160, min_n=2, why_min="the curtain needs two columns of particles")

# %%
lesson.cell("The curtain, stepped",
            "Predict x1, limit the strain, detect, respond at the time of impact, check exactly: a few steps.")
nx = lesson.n
ny = max(4, nx * 15 // 16)
steps = 8 if kernels.IS_SIMULATOR else 200
# in the simulator the rail closes over 2 x the steps run (a rail closed in a handful of steps yanks the cloth
# faster than any limiter can follow); on a GPU over the scene's own rail (220 steps at 160 columns)
cloth = scenes.curtain(nx=nx, ny=ny, **({"close_steps": 2 * steps} if kernels.IS_SIMULATOR else {}))
print(f"curtain {nx} x {ny} = {cloth.n} particles, R = 0.4 L, {steps} steps")
for _ in range(steps):
    cloth.step(read_back=False)
check(np.all(np.isfinite(cloth.x)), "the cloth stays finite")
last = cloth.history[-1]
print(f"step {last['step']}: {last['candidates']} candidate pairs for the response (radius grown by half), "
      f"{last['pairs']} left for the exact check, {last['frozen']} frozen by the fail-safe, largest structural "
      f"strain {100 * last['max_strain']:.2f}%")
check(all(h["max_strain"] <= cloth.stretch_limit and h["end_overlaps"] == 0 for h in cloth.history),
      "every step kept the strain within the limit and ended with no new overlap (the exact check's count)")

# %% [markdown]
# ## Why a tall curtain outruns its strain limiter
# The springs are soft for the cloth's weight.  Explicit integration is stable while omega dt stays below
# about 0.5, where omega = sqrt(6.4 k / m): the stiffest particle sees 6.4 k (four structural springs, four
# half-stiff shear and four tenth-stiff bend springs).  That caps k at (0.5 / dt)^2 / 6.4 = 6,250 N/m for unit
# masses at dt = 1/400 s, while the top spring of a 150-row curtain carries 150 x 9.81 N, which would stretch
# it by 0.24 m, 23 rest lengths.  So the limiters hold the cloth, not the springs.  A Gauss-Seidel sweep moves
# a correction about two rows (one colour of vertical springs, then the other), so the 42 sweeps of a step
# (six before detection and one in each of the 36 contact rounds) reach 80-odd rows; below them, nothing
# says the cloth is hanging, and it falls freely until its springs have used their allowance.  The limiters
# aim at 7% (70% of the 10% limit, so that the contact rounds, which come last, leave the strain inside it);
# in the twin's 60-row curtain below, 7% of 60 rows is 4.2 L, 42 mm, about 0.09 s of free fall, and the catch
# then lands on a few springs at once.  A tether, the distance from each particle to its nearest pinned one,
# bounds the whole column in one launch, but only if it allows no stretch along its path (Kim et al. 2012
# publish it at the rest distance): a tether with the limiters' 7% lets the fall
# happen.  The float64 twin (`validation.sim.twin`), 4 x 60 curtain, no drive, 30 steps, collisions off,
# so no contact rounds: its six sweeps a step reach about 12 of its 60 rows:

# %%
lesson.cell("Tethers catch the fall",
            "A curtain hung at rest: the bottom row's speed after 30 steps, tethers at 0% and at 7% slack.")
held = scenes.hanging_curtain_bottom_speed(0.0)
fell = scenes.hanging_curtain_bottom_speed(0.07)
print(f"bottom row after 30 steps: {held:.3f} m/s with tethers at the rest distance, {fell:.2f} m/s with 7% "
      f"slack (free fall: g t = {9.81 * 30 / 400:.2f} m/s)")
check(held < 0.05 < 0.5 < fell, "tethers at the rest distance hold the curtain; with slack it falls freely")

# %% [markdown]
# ## A wide curtain's rail
# The rail closes by scaling x towards the middle, so a point of the rail moves in proportion to its
# distance from it: the ends of a curtain 1000 particles wide (7.8 m) would move six times faster than the
# 24K curtain's (1.2 m) over the same 220 steps, and a smoothstep peaks at 1.5 times its mean speed:
# 1.5 x 0.4 x 3.9 m / 0.55 s = 4.2 m/s, dragging 1000-row columns sideways. No limiter follows that (a
# float64 twin of such a curtain's edge reaches 23% strain while the rail closes, 64% after it stops), and
# no real curtain is closed that fast. So the scene bounds the rail's speed instead of its duration: it
# closes over at least 220 steps (`scenes.RAIL_LEAST_STEPS`), and over more where its ends would pass
# 0.7 m/s (`scenes.RAIL_PEAK_SPEED`), which is why the narrow curtains below take the same 220 steps:

# %%
lesson.cell("The rail's speed, not its duration, is the scene's",
            "Steps the rail takes to close to 60% of its width, for a narrow and a wide curtain.")
for width in (nx, 160, 1000):
    close = scenes.rail_close_steps(width, 0.6)
    print(f"{width:5d} columns: the rail closes over {close:5d} steps, its ends at "
          f"{scenes.rail_peak_speed(width, 0.6, close):.2f} m/s at most (over 220 steps: "
          f"{scenes.rail_peak_speed(width, 0.6, 220):.2f} m/s)")
check(scenes.rail_close_steps(1000, 0.6) > 5 * scenes.rail_close_steps(160, 0.6), "a wide rail closes slower")

# %% [markdown]
# ## A contact straight down: how the round tells "no contact"
# Each contact round accumulates, per particle, the sum of n n^T over its contacts (n the unit contact
# normal) and solves (A + eps I) d = b.  A particle with no contact has A = 0, so the solve must be skipped
# for it, and the test must not depend on the normal's direction: a contact along z has n = (0, 0, 1), and
# its A has a zero in the x-x corner.  The trace of n n^T is |n|^2 = 1 whatever the direction, so the trace
# counts the contacts.  (An earlier version tested the x-x entry alone: every particle of a grid cloth
# falling straight onto the particles below it was skipped, froze a few rounds later, and stretched its
# springs to 49%; the float64 twin, which tests the trace, did not.)  Two particles, one above the other:

# %%
lesson.cell("A contact along z is still a contact",
            "One contact round on a particle falling straight onto a pinned one: it must end 2R (1 + 1%) above it.")
from numba import cuda  # noqa: E402

from kernels.inputs import stride_launch  # noqa: E402
from kernels.cloth.response import CONTACT_SAFETY, TPB_RESPONSE, apply_projection, project_contacts  # noqa: E402

R = 0.4 * scenes.SPACING
x0 = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.2 * R]])  # the lower one pinned, the upper falling
x1 = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.2 * R]])
d_x1 = cuda.to_device(x1.astype(np.float32))
normal, rhs = cuda.to_device(np.zeros((2, 6), np.float32)), cuda.to_device(np.zeros((2, 3), np.float32))
stride_launch(project_contacts, 1, TPB_RESPONSE, 0, cuda.to_device(x0.astype(np.float32)), d_x1,
              cuda.to_device(np.array([[0, 1]], np.int32)), cuda.to_device(np.array([0, 1], np.int64)),
              cuda.to_device(np.array([0.0, 1.0], np.float32)), cuda.to_device(np.full(2, R, np.float32)), normal, rhs)
print("normal sums after projecting (xx, yy, zz, xy, xz, yz):", normal.copy_to_host()[1])
stride_launch(apply_projection, 2, TPB_RESPONSE, 0, d_x1, normal, rhs)
gap = float(d_x1.copy_to_host()[1, 2]) / (2 * R)
print(f"the upper particle ends {gap:.4f} x 2R above the lower one (the goal: {1 + CONTACT_SAFETY:.2f}, less the "
      "solve's 1% damping of its correction)")
check(gap > 1.0, "the falling particle ends clear of the pinned one")
lesson.show_kernel(apply_projection, checked_against="validation.sim.twin.project (tests/test_cloth.py)")

# %% [markdown]
# ## One launch a sweep: a tile and its halo
# A step sweeps the springs 6 times before detection and once in each of 36 contact rounds.  Launched a
# colour at a time, a sweep is 9 launches (8 colours, then the tethers) and a round 7 (4 colours, the tethers,
# the contacts' projection and their move): with the detection and the rest, 325 launches a step.  Napkin
# math: inside a CUDA graph a small kernel still costs 3-5 us, so that is 1.0-1.6 ms a step of launch latency
# alone, while the arithmetic (24K particles, a few dozen flops each per sweep) is microseconds.
#
# A colour moves a particle only by its partner, one grid step away.  So after the four structural colours a
# particle depends only on particles within 2 steps of it, and after all eight within 5; a tile starts at an
# even row and column, and the particles that reach 5 sit one step inside its edge, so a halo of 2 and 4 rings
# does (`kernels.cloth.sweep_tiled.dependency_halo` derives both from the colour table).  A block that loads its own
# 16 x 16 tile plus that halo into shared memory can sweep every colour by itself, with a barrier between
# colours, and write back only its tile: no block waits for another, one launch a sweep.  A round's
# contact move is per particle, so it folds into the next round's sweep, and a round is two launches: 98 a
# step.  The price is recomputing the halo (1.56 or 2.25 times the tile's work), in about one block an SM at
# 24K particles.  The check: one sweep both ways, from a state that breaks every limit.

# %%
lesson.cell("The tiled sweep writes what the colour launches write",
            "One full sweep and one structural sweep, tiled and colour by colour, from the same perturbed state.")
from kernels.cloth.sweep_tiled import HALOS, N_COLOURS, N_STRUCTURAL_COLOURS, TILE, sweep_tiled  # noqa: E402

# a sheet of two tiles each way (whatever --n is), so that the blocks' halos overlap their neighbours' tiles
tiles = {sweep: scenes.curtain(nx=2 * TILE + 2, ny=2 * TILE + 1, sweep=sweep) for sweep in ("tiled", "colours")}
sheet = tiles["tiled"]
rng = np.random.default_rng(9)
messy = sheet.x + rng.normal(0, 0.3 * sheet.rest_length, sheet.x.shape) * (~sheet.pinned)[:, None]
# float32 on both sides; a GPU may fuse a multiply-add differently in the two kernels
tolerance = 1e-6 if kernels.IS_SIMULATOR else 1e-5
for structural_only in (False, True):
    ends = [c.strain_sweep(messy, structural_only) for c in tiles.values()]
    colours = N_STRUCTURAL_COLOURS if structural_only else N_COLOURS
    print(f"{sheet.nx} x {sheet.ny} sheet, {colours} colours, halo {HALOS[colours]}: the sweep moved particles up "
          f"to {np.abs(ends[1] - messy).max() / sheet.rest_length:.2f} L; tiled and colour-launched differ by at "
          f"most {np.abs(ends[0] - ends[1]).max():.1e} m")
    check(np.abs(ends[0] - ends[1]).max() < tolerance, f"one sweep of {colours} colours: the same positions both ways")
where = "simulator: CPU time, not GPU time" if kernels.IS_SIMULATOR else kernels.device_name()
timed = {}
steps, warm = (4, 1) if kernels.IS_SIMULATOR else (60, 5)  # the first steps compile and capture
for sweep in ("colours", "tiled"):
    c = scenes.curtain(nx=nx, ny=ny, sweep=sweep)
    for _ in range(steps):
        c.step(read_back=False)
    timed[sweep] = float(np.median([h["step_ms"] for h in c.history[warm:]]))
print(f"median step: {timed['colours']:.2f} ms a colour at a time, {timed['tiled']:.2f} ms tiled "
      f"({timed['colours'] / timed['tiled']:.2f}x; {where})")
lesson.show_kernel(sweep_tiled, checked_against="strain_limit_color launch by launch (tests/test_cloth_tiled.py)")

# %% [markdown]
# On a GPU the ratio shows what the 227 launches saved were costing, against the halo's extra work.  On the
# H100 the napkin math was wrong: the colour launches won, at 24K and by more at 1M (`figures/PERF_NOTES.md`
# has both runs).  A kernel node replayed inside a graph costs well under the 3-5 us that ncu's per-kernel
# times suggested (those include each small kernel's own ramp and drain: the detection frame's six nodes
# replay in 132 us against 166 us summed under ncu), so the 227 launches cost less than recomputing the
# halos, which at 1M is most of the sweep's memory traffic.  The step
# therefore launches a colour at a time by default (`validation.sim.model.SWEEPS`), and the tiled sweep stays as
# the version beside it, checked to write the same positions.  In the simulator the ratio measures Python
# instead (each of a step's 325 or 98 launches starts its simulated threads anew), which is no guide to the
# GPU's.  `bash validation/bench/run_gpu_session.sh OUT` times both forms of the 24K curtain in one call.

# %% [markdown]
# ## The guarantees, where the cloth touches
# Each step measures, on the device, what it promises: the largest structural strain, the particles the
# fail-safe froze, and the pairs that were apart at the start of the step and overlap at its end.  A
# curtain only touches itself once the rail has gathered it into folds, which takes more steps than the
# simulator's few; there the lesson also drops a small drape (a layer falling onto a table layer, in
# contact from its sixth step or so), so that the contact rounds are what the check tests.

# %%
lesson.cell("The step's guarantees and its cost",
            "Strain within the limit, no pair ending a step overlapping, freezes counted; the median step's time.")


def guarantees(name, c):
    hist, g = c.history, c.guarantees()
    freezes = str(g["frozen_after_step_10"]) if len(hist) > 10 else f"none to count ({len(hist)} steps)"
    print(f"{name}: largest structural strain {100 * g['max_strain']:.1f}% (limit {100 * g['stretch_limit']:.0f}%), "
          f"fail-safe freezes after step 10: {freezes}, end-of-step overlaps: {g['end_overlaps_total']}, pairs "
          f"per step up to {max(h['pairs'] for h in hist)}")
    check(g["max_strain"] <= g["stretch_limit"], f"{name}: strain stays within the limit")
    check(g["end_overlaps_total"] == 0, f"{name}: no pair that was apart ends a step overlapping")
    return max(h["pairs"] for h in hist)


if guarantees("curtain", cloth) == 0:
    print(f"(no contact in the curtain's {len(cloth.history)} steps: it has not folded onto itself yet)")
    drape = scenes.drape(nx=4, ny=10, dt=1 / 200)
    for _ in range(18):
        drape.step(read_back=False)
    check(guarantees(f"drape, {drape.n} particles, {drape.step_index} steps", drape) > 0,
          "the drape touched: its contact rounds were tested")
where = "simulator: CPU time, not GPU time" if kernels.IS_SIMULATOR else kernels.device_name()
print(f"median curtain step {np.median([h['step_ms'] for h in cloth.history[1:]]):.1f} ms ({where}; "
      f"{'one CUDA graph' if cloth.captured.uses_graph else 'launched eagerly: ' + cloth.captured.why_eager})")
cloth.render(lesson.args.out / "09_curtain.png", title=f"curtain, {cloth.n} particles, step {cloth.step_index} "
             f"({kernels.device_name()})")
lesson.show_file(lesson.args.out / "09_curtain.png")

# %% [markdown]
# ## The paper's 24,000-particle curtain, at full size
# The simulator cannot step 24,000 particles 300 times (hours), but the step's float64 twin can, in a few
# minutes: `python -m validation.sim.run --engine twin` steps the same scene with
# `validation.sim.twin.TwinCloth` (the driver above, with the twin inside) and writes the same record,
# per-step plot and animation.  The twin matches the device step particle by particle within each particle's
# own rounding (lesson 13), so its strain, freezes and overlaps are the ones a GPU run will be held to; its
# times are numpy's on a CPU and say nothing about the GPU.  The stored run is
# `figures/curtain_24000_float64-twin.json` with its animation `figures/curtain_24000_float64-twin.gif`.
#
# What a GPU measured for the same curtain is in `figures/PERF_NOTES.md` and `figures/curtain_*.json`; those
# runs predate the strain fixes described above (their largest strain is over the limit), and
# `bash validation/bench/run_gpu_session.sh OUT` measures the 24K and the million-particle curtains with this code
# in one device call.

# %%
lesson.cell("The paper's curtain at full size, through the float64 twin",
            "The stored 300-step run of 160 x 150 particles: the guarantees a GPU run will be held to.")
stored = ROOT / "figures" / "curtain_24000_float64-twin.json"
if stored.exists():
    import json

    twin_run = json.loads(stored.read_text())
    print(f"stored twin run ({twin_run['date'][:10]}): {twin_run['nx']} x {twin_run['ny']} = {twin_run['n']} "
          f"particles, {twin_run['steps']} steps, largest structural strain {100 * twin_run['max_strain']:.2f}% "
          f"(limit {100 * twin_run['stretch_limit']:.0f}%), fail-safe freezes after step 10: "
          f"{twin_run['frozen_after_step_10']}, end-of-step overlaps: {twin_run['end_overlaps_total']}, contact in "
          f"{twin_run.get('steps_with_contact', '?')} steps, up to {twin_run['pairs_max']} pairs a step")
    check(twin_run["max_strain"] <= twin_run["stretch_limit"] and twin_run["end_overlaps_total"] == 0
          and twin_run["frozen_after_step_10"] == 0, "the stored full-size run kept the three guarantees")
    lesson.show_file(stored.with_name(stored.stem + "_final.png"), written=False)
else:
    print(f"no stored twin run at {stored}: python -m validation.sim.run --engine twin writes one")
