"""Lesson 9: putting it together: a curtain with detection and response, per-stage times, a picture.

What you will learn:
* a mass-spring cloth step: forces, symplectic Euler, strain limiting;
* detection (``kernels.detect``) and response at the time of impact, each step;
* where the time of a step goes.
"""

# %% [markdown]
# Each step predicts x1, then detect finds the particle pairs whose swept spheres meet
# during x0 -> x1 and the response moves them apart at their time of impact.  The
# paper's curtain (Fig. 7) is 160 x 150 = 24,000 particles: use `--n 160` on a GPU
# (n is the curtain's width; its height is 15/16 of it).

# %%
import numpy as np
from _common import Lesson, check

import kernels
from validation import scenes

lesson = Lesson(__doc__, default_n=10, gpu_n=160, min_n=2, why_min="the curtain needs two columns of particles")

# %%
lesson.cell("The curtain, stepped", "Predict x1, detect, respond at the time of impact, strain-limit: a few steps.")
nx = lesson.n
ny = max(4, nx * 15 // 16)
steps = 8 if kernels.IS_SIMULATOR else 200
cloth = scenes.curtain(nx=nx, ny=ny, close_steps=max(steps // 2, 1))
print(f"curtain {nx} x {ny} = {cloth.n} particles, R = 0.4 L, {steps} steps")
for _ in range(steps):
    x0, x1 = cloth.step()
check(np.all(np.isfinite(cloth.x)), "the cloth stays finite")

# %%
lesson.cell("Where the time goes", "Median milliseconds per stage of detection, and of the whole step.")
hist = cloth.history[1:]
stage_ms = {}
for h in hist:
    for k, v in h["detect_stage_ms"].items():
        stage_ms.setdefault(k, []).append(v)
print("median per step, ms:", {k: round(float(np.median(v)), 3) for k, v in stage_ms.items()})
print(f"median step {np.median([h['step_ms'] for h in hist]):.1f} ms, detection rounds "
      f"{np.median([h['rounds'] for h in hist]):.0f}, pairs per step max {max(h['pairs'] for h in cloth.history)}")
cloth.render(lesson.args.out / "09_curtain.png", title=f"curtain, {cloth.n} particles, step {cloth.step_index} "
             f"({kernels.device_name()})")
lesson.show_file(lesson.args.out / "09_curtain.png")

# %% [markdown]
# On an H200 (figures/curtain_run_NVIDIA_H200.json) a 24,000-particle step took 32 ms
# median, 14 ms of it detection (count 5.0, emit 5.9 ms over two rounds).  The
# all-pairs passes dominate; the performance issue replaces them with a hierarchy.
