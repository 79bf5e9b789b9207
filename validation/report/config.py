"""What ``python -m validation.report`` runs: every size, step count and radius, in one place.

Four configurations: ``gpu`` (the default on a CUDA GPU: full size, the paper's 24K curtain in
the radius sweep), ``simulator`` (the default without one: the same kernels in the CUDA
simulator, at sizes where every scene still collides), and a ``-quick`` version of each.
``python -m validation.report --plan`` prints what a configuration will run and how long it
should take, from the per-step costs in ``COSTS`` (plug in new measurements there when the
cloth step or the ground truth gets faster).

Why the scene settings differ from the scenes' defaults: at small sizes the curtain's rail
must close further and faster, and the twist turn faster, or the cloth never touches itself
within the steps a run can afford (their rows would be all zeros).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

CLAIMED = math.sqrt(2) / 4


@dataclass(frozen=True)
class SceneRun:
    """One simulated scene: ``scenes.SCENES[scene](**size)`` stepped ``steps`` times."""
    label: str  # as the tables name it
    scene: str  # a key of validation.sim.scenes.SCENES
    size: dict = field(default_factory=dict)  # keyword arguments of the scene: grid, dt, drive
    steps: int = 20

    @property
    def n(self) -> int:
        return self.size.get("nx", 16) * self.size.get("ny", 24)


@dataclass(frozen=True)
class Costs:
    """Milliseconds per unit of work, measured on the machine named; the plan and the progress bars use them.

    A cloth step costs ``step_ms + step_ms_per_1k * n / 1000`` with collision response on (several detection
    rounds), ``free_step_ms`` and the same per-1000 term without; one ``kernels.detect`` call ``detect_ms +
    detect_ms_per_1k * n / 1000``; the exact triangle truth of a step (ipctk, on the CPU either way)
    ``truth_ms_per_1k * n / 1000``.  ``fixed_s``: starting the run (imports, compilation, worker processes).
    """
    step_ms: float
    free_step_ms: float
    step_ms_per_1k: float
    detect_ms: float
    detect_ms_per_1k: float
    truth_ms_per_1k: float
    fixed_s: float

    def step(self, n: int, response: bool = True) -> float:
        return (self.step_ms if response else self.free_step_ms) + self.step_ms_per_1k * n / 1000

    def detect(self, n: int) -> float:
        return self.detect_ms + self.detect_ms_per_1k * n / 1000

    def truth(self, n: int) -> float:
        return self.truth_ms_per_1k * n / 1000


# Section 4 compares a sweep run's device step with its float64 twin at two steps, up to this many particles:
# each comparison takes 65 numpy steps of the twin (its tolerance), about 20 ms + 0.23 ms a particle each on
# any machine's CPU (measured at 50 to 1,600 particles with 36 contact rounds): 1.5 s a run at 50 particles,
# 30 s at 1,000
TWIN_CHECK_MAX_N = 1000
TWIN_STEP_MS, TWIN_STEP_MS_PER_1K = 20, 230
COSTS = {
    # CUDA simulator, one core of a 2-core CPU: every launch runs its threads in Python, one block's threads
    # as greenlets (refitted to one full run's task_seconds after the simulator stopped starting OS threads)
    "simulator": Costs(step_ms=400, free_step_ms=120, step_ms_per_1k=1500, detect_ms=40, detect_ms_per_1k=600,
                       truth_ms_per_1k=100, fixed_s=15),
    # one H100: the cloth step is launch-bound Python (about 30 ms a step at 24K with response); the
    # truth is ipctk on the CPU (about 0.75 s a step at 24K after its distance filter); start-up includes
    # every worker process compiling its kernels
    "gpu": Costs(step_ms=12, free_step_ms=6, step_ms_per_1k=0.75, detect_ms=3, detect_ms_per_1k=0.2,
                 truth_ms_per_1k=35, fixed_s=60),
}


@dataclass(frozen=True)
class ReportConfig:
    name: str
    costs: Costs
    fcl_n: int  # random particles whose candidates go to FCL
    fcl_near: int  # constructed near misses / near hits at 2R (1 +- 1e-3)
    bisection_iters: int  # Section 2's bisection on R/L
    truth_scenes: tuple[SceneRun, ...]  # Section 3: stepped without response, against the triangle truth
    truth_radii: tuple[float, ...]
    sweep_scenes: tuple[SceneRun, ...]  # Section 4: stepped with response at every radius
    sweep_radii: tuple[float, ...]
    sweep_left_out: str  # one sentence: which scenes the sweep leaves out at this size, and why ("" if none)
    timing_sizes: tuple[int, ...]  # Section 5: the Fig. 12 sweep of this run
    timing_repeats: int
    triangles_up_to: int  # the triangle workload is timed up to this n
    work_sizes: tuple[int, int]  # Section 5: an even and an odd n for the work per thread of the count passes
    funnel_crop: float | None  # Section 6: keep particles within this distance of the queries (None: all 9450)
    funnel_factors: tuple[float, ...]


# The scene settings below were checked to collide within their steps (Sections 3 and 4 need contact).
_SIM_DRAPE = dict(nx=5, ny=10, dt=1 / 200)  # the falling half lands on the table by step 13
_SIM_TWIST = dict(nx=16, ny=4, turns_per_second=10, slack=0.5, dt=1 / 200)  # crosses itself from step 8 on
_SIM_CURTAIN = dict(nx=32, ny=3, close_to=0.15, close_steps=10, dt=1 / 200)  # from step 2

SIMULATOR = ReportConfig(
    name="simulator", costs=COSTS["simulator"], fcl_n=200, fcl_near=30, bisection_iters=24,
    truth_scenes=(SceneRun("drape", "drape", _SIM_DRAPE, 20), SceneRun("twist", "twist", _SIM_TWIST, 40),
                  SceneRun("curtain", "curtain", _SIM_CURTAIN, 24)),
    truth_radii=(0.25, 0.3, CLAIMED, 0.4, 0.5),
    sweep_scenes=(SceneRun("drape-staggered", "drape", dict(_SIM_DRAPE, stagger=True), 20),
                  SceneRun("drape", "drape", _SIM_DRAPE, 20)),
    sweep_radii=(0.25, 0.3, 0.35, 0.375, 0.4, 0.45, 0.5),
    sweep_left_out=("The curtain and the twist are left out of the sweep in the simulator: Section 3's versions "
                    "of them, the sizes the simulator can step, are driven harder than any response can follow "
                    "(the twist at 10 turns a second, the curtain closing to 15% of its width in 10 steps; with "
                    "response on they stretch 50-70% and end steps overlapping at any number of contact rounds, "
                    "`figures/PERF_NOTES.md`), so a sweep of the radius there would measure the drive, not the "
                    "radius; the GPU run sweeps the 24K curtain."),
    timing_sizes=(30, 60, 120), timing_repeats=1, triangles_up_to=10**9, work_sizes=(40, 41),
    funnel_crop=0.008, funnel_factors=(0.1, 0.2, 0.3, 0.4, 0.5))

SIMULATOR_QUICK = ReportConfig(
    name="simulator-quick", costs=COSTS["simulator"], fcl_n=100, fcl_near=10, bisection_iters=14,
    truth_scenes=(SceneRun("drape", "drape", dict(nx=4, ny=10, dt=1 / 200), 18),),
    truth_radii=(0.25, CLAIMED),
    sweep_scenes=(SceneRun("drape-staggered", "drape", dict(nx=4, ny=10, dt=1 / 200, stagger=True), 18),),
    sweep_radii=(0.25, 0.35, 0.45),
    sweep_left_out="The quick run sweeps only the staggered drape, the worst case of Fig. 9, at three radii.",
    timing_sizes=(30, 60), timing_repeats=1, triangles_up_to=10**9, work_sizes=(20, 21),
    funnel_crop=0.006, funnel_factors=(0.2, 0.4))

# The 24K curtain: the paper's Fig. 7-8 size; its rail closes to 30% of its width over 60 steps, so the folds
# press into each other from about step 25 on (seen on a 48 x 4 strip of it in the simulator's float64 twin; the
# drape and the twist below were checked at their full sizes: they cross themselves from steps 25 and 2).
_CURTAIN_24K = dict(nx=160, ny=150, close_to=0.3, close_steps=60)
# With response on, the sweep keeps the scene's own rail (closing to 60% over 220 steps, its ends never above
# scenes.RAIL_PEAK_SPEED), which the strain limiter follows (7.96% over the 300 steps in the float64 twin, at
# R = 0.2, 0.4 and 0.5 L); its folds touch late (at 0.4 L in 142 of the 300 steps, at 0.2 L never), so it runs 300
# steps.  The rail above would drag the curtain at 4 m/s, past any limiter.
_CURTAIN_24K_SWEEP = dict(nx=160, ny=150)

GPU = ReportConfig(
    name="gpu", costs=COSTS["gpu"], fcl_n=4000, fcl_near=200, bisection_iters=30,
    truth_scenes=(SceneRun("curtain", "curtain", _CURTAIN_24K, 100), SceneRun("drape", "drape", dict(nx=16, ny=24), 40),
                  SceneRun("twist", "twist", dict(nx=40, ny=10, turns_per_second=10, slack=0.5, dt=1 / 200), 40)),
    truth_radii=(0.2, 0.25, 0.3, CLAIMED, 0.4, 0.45, 0.5),
    sweep_scenes=(SceneRun("curtain", "curtain", _CURTAIN_24K_SWEEP, 300),
                  SceneRun("drape-staggered", "drape", dict(nx=16, ny=24, stagger=True), 60),
                  SceneRun("drape", "drape", dict(nx=16, ny=24), 60)),
    sweep_radii=(0.2, 0.25, 0.3, 0.35, 0.375, 0.4, 0.45, 0.5),
    sweep_left_out="The twist is left out of the sweep: its contact is the curtain's kind, at a fortieth of the size.",
    timing_sizes=(1000, 2000, 4000, 8000, 16000, 24000), timing_repeats=10, triangles_up_to=24000,
    work_sizes=(1000, 1001), funnel_crop=None, funnel_factors=(0.1, 0.2, 0.3, 0.4, 0.5))

GPU_QUICK = ReportConfig(
    name="gpu-quick", costs=COSTS["gpu"], fcl_n=1000, fcl_near=40, bisection_iters=24,
    truth_scenes=(SceneRun("drape", "drape", dict(nx=16, ny=24), 40),),
    truth_radii=(0.25, CLAIMED, 0.45),
    sweep_scenes=(SceneRun("drape-staggered", "drape", dict(nx=16, ny=24, stagger=True), 60),),
    sweep_radii=(0.25, 0.3, 0.35, 0.4, 0.5),
    sweep_left_out="The quick run sweeps only the staggered drape, the worst case of Fig. 9.",
    timing_sizes=(1000, 4000, 16000), timing_repeats=5, triangles_up_to=16000, work_sizes=(1000, 1001),
    funnel_crop=None, funnel_factors=(0.2, 0.4))

CONFIGS = {c.name: c for c in (GPU, GPU_QUICK, SIMULATOR, SIMULATOR_QUICK)}


def default_name(simulator: bool, quick: bool) -> str:
    return ("simulator" if simulator else "gpu") + ("-quick" if quick else "")


# ------------------------------------------------------------------ the plan ------------------------------

# Every estimate the plan prints and the progress bars use comes from these, one per kind of task.

def truth_run_ms(cfg: ReportConfig, run: SceneRun) -> float:
    c = cfg.costs
    return run.steps * (c.step(run.n, response=False) + c.truth(run.n) + len(cfg.truth_radii) * c.detect(run.n))


def twin_check_steps(run: SceneRun) -> tuple[int, ...]:
    """The steps of a sweep run whose device step is compared with its float64 twin: the middle one and the last
    (the drapes land in their second half); none above ``TWIN_CHECK_MAX_N`` particles."""
    return tuple(sorted({run.steps // 2, run.steps - 1})) if run.n <= TWIN_CHECK_MAX_N else ()


def sweep_run_ms(cfg: ReportConfig, run: SceneRun) -> float:
    """One radius of one scene, with its ``twin_check_steps`` compared against the float64 twin (the twin's step
    and the draws of its tolerance, ``cloth_reference.SPREAD_TRIALS``, at each)."""
    from validation.sim.twin import SPREAD_TRIALS  # heavy (the cloth and its kernels): only once a sweep is estimated

    c = cfg.costs
    twin = len(twin_check_steps(run)) * (1 + SPREAD_TRIALS) * (TWIN_STEP_MS + TWIN_STEP_MS_PER_1K * run.n / 1e3)
    return run.steps * (c.step(run.n) + c.truth(run.n)) + twin


def worst_case_ms(cfg: ReportConfig) -> float:
    """One of Section 2's bisections (four particles)."""
    return cfg.bisection_iters * cfg.costs.detect(4)


def fcl_ms(cfg: ReportConfig) -> float:
    """The cloud's frame, one frame per constructed near pair, and FCL itself (about 2 ms a query on the CPU)."""
    return cfg.costs.detect(cfg.fcl_n) + cfg.fcl_near * cfg.costs.detect(2) + 2.0 * (cfg.fcl_n + cfg.fcl_near)


def work_ms(cfg: ReportConfig) -> float:
    return 4 * cfg.costs.detect(max(cfg.work_sizes))


def real_frames_ms(cfg: ReportConfig) -> float:
    n = 9450 if cfg.funnel_crop is None else 250
    return 2 * len(cfg.funnel_factors) * cfg.costs.detect(n) + 8000  # loading and matching the queries: ~8 s


def timing_ms(cfg: ReportConfig) -> float:
    """The Fig. 12 sweep: eight methods (and the triangles), a warm-up and the repeats, at every size."""
    return sum(8 * (cfg.timing_repeats + 1) * cfg.costs.detect(n) for n in cfg.timing_sizes)


def plan(cfg: ReportConfig, jobs: int, timing_alone: bool) -> list[tuple[str, float]]:
    """(stage, estimated seconds) of a run: the stages share ``jobs`` worker processes, the Fig. 12 timing runs
    on its own afterwards when ``timing_alone`` (on a GPU, so that nothing else shares the device)."""
    tasks = {"triangle truth (Section 3)": [truth_run_ms(cfg, r) for r in cfg.truth_scenes],
             "radius sweep (Section 4)": [sweep_run_ms(cfg, r) for r in cfg.sweep_scenes for _ in cfg.sweep_radii],
             "worst cases (Section 2)": [worst_case_ms(cfg)] * 3,
             "FCL (Section 1)": [fcl_ms(cfg)],
             "work per thread (Section 5)": [work_ms(cfg)],
             "real frames (Section 6)": [real_frames_ms(cfg)]}
    alone = timing_ms(cfg) / 1e3 if timing_alone else 0.0
    if not timing_alone:
        tasks["Fig. 12 timing (Section 5)"] = [timing_ms(cfg)]
    rows = [(stage, sum(ms) / 1e3) for stage, ms in tasks.items()]
    # the stages share the workers, and no run ends before its longest task
    longest = max(max(ms) for ms in tasks.values()) / 1e3
    shared = max(longest, sum(s for _, s in rows) / max(jobs, 1))
    if timing_alone:
        rows.append(("Fig. 12 timing (Section 5, alone on the device)", alone))
    return rows + [("start-up", cfg.costs.fixed_s),
                   (f"total, wall clock, with {jobs} worker process{'es' if jobs > 1 else ''}",
                    shared + alone + cfg.costs.fixed_s)]
