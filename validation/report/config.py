"""What ``python -m validation.report`` runs: every size, step count and radius, in one place.

Five configurations: ``gpu`` (the default on a CUDA GPU: full size, the paper's 24K curtain drawn aside on its
rail in the radius sweep, the cloth step timed; under 8 minutes on one H100 with 12 worker processes),
``gpu-extended`` (the studies that do not fit beside it, in one run of under 10 minutes: Fig. 12 to 1M, the
quadtree's depth at 96K to 1M, the time-step sweep), ``simulator`` (the default without a GPU: the same
kernels in the CUDA simulator, at sizes where every scene still collides), and a ``-quick`` version of the
first and the third.  The committed reference report is ``gpu`` and ``gpu-extended`` merged (``--merge``).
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
    radii: tuple | None = None  # the sweep's R/L for this scene (None: the configuration's sweep_radii)
    truth_every: int = 1  # the sweep checks the exact triangle truth every k-th step (and the last)

    @property
    def n(self) -> int:
        return self.size.get("nx", 16) * self.size.get("ny", 24)


@dataclass(frozen=True)
class TimeStepStudy:
    """Section 9: ``run``'s scene at ``r_over_l`` for ``sim_time`` simulated seconds at each dt."""
    run: SceneRun
    dts: tuple[float, ...]
    r_over_l: float
    sim_time: float
    truth_every: int = 1


@dataclass(frozen=True)
class QuadtreeStudy:
    """Section 8: the hierarchy on partly folded sheets of these sizes at these leaf sizes."""
    sizes: tuple[int, ...]
    folded_share: float
    leaf_sizes: tuple[int, ...]
    repeats: int
    balanced_up_to: int


@dataclass(frozen=True)
class StepTiming:
    """Section 7: ``run``'s scene stepped ``steps`` times at ``r_over_l``, then its detection timed alone."""
    run: SceneRun
    r_over_l: float
    steps: int
    repeats: int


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
# the truth of a step in heavy contact costs more than the per-particle cost below (measured on sparse contact):
# a 24K gathered curtain's stack, in the float64 twin, took about this many times the sparse step's
TRUTH_IN_CONTACT = 2.0
ALL_PAIRS_TESTS_PER_MS = 2e8  # the untiled balanced count on an H100, box tests a millisecond (figures/bench.json)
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
    all_pairs_up_to: int | None = None  # Section 5: the all-pairs methods are timed up to this n (None: every size)
    step_timing: StepTiming | None = None  # Section 7
    quadtree: QuadtreeStudy | None = None  # Section 8
    time_step: TimeStepStudy | None = None  # Section 9
    # which kinds of task the configuration runs (gpu-extended runs only its studies and Fig. 12)
    tasks: frozenset = frozenset({"fcl", "worst", "truth", "sweep", "work", "real", "timing", "step_timing",
                                  "quadtree", "time_step"})

    def radii_of(self, run: SceneRun) -> tuple[float, ...]:
        return self.sweep_radii if run.radii is None else run.radii


# The scene settings below were checked to collide within their steps (Sections 3 and 4 need contact).
_SIM_DRAPE = dict(nx=5, ny=10, dt=1 / 200)  # the falling half lands on the table by step 13
_SIM_TWIST = dict(nx=16, ny=4, turns_per_second=10, slack=0.5, dt=1 / 200)  # crosses itself from step 8 on
_SIM_CURTAIN = dict(nx=32, ny=3, close_to=0.15, close_steps=10, dt=1 / 200)  # from step 2
# The gathered curtain at a size the simulator steps (checked in the float64 twin, with the scene's draught, sweeps
# and rounds: far penetrations 75, 28, 23, 0, 0 at R/L 0.2, 0.3, 0.35, 0.4, 0.5 over 45 steps, strain 7.0% at most,
# no freeze, no end overlap)
_SIM_GATHERED = dict(nx=24, ny=8, hooks_every=4, close_to=0.35, close_steps=30, dt=1 / 200)
_SIM_RADII = (0.25, 0.3, 0.35, 0.375, 0.4, 0.45, 0.5)

SIMULATOR = ReportConfig(
    name="simulator", costs=COSTS["simulator"], fcl_n=200, fcl_near=30, bisection_iters=24,
    truth_scenes=(SceneRun("drape", "drape", _SIM_DRAPE, 20), SceneRun("twist", "twist", _SIM_TWIST, 40),
                  SceneRun("curtain", "curtain", _SIM_CURTAIN, 24)),
    truth_radii=(0.25, 0.3, CLAIMED, 0.4, 0.5),
    sweep_scenes=(SceneRun("gathered-curtain", "gathered-curtain", _SIM_GATHERED, 45, radii=(0.2, 0.3, 0.35, 0.4, 0.5)),
                  SceneRun("drape-staggered", "drape", dict(_SIM_DRAPE, stagger=True), 20),
                  SceneRun("drape", "drape", _SIM_DRAPE, 20)),
    sweep_radii=_SIM_RADII,
    sweep_left_out=("The closing curtain and the twist are left out of the sweep in the simulator: Section 3's versions "
                    "of them, the sizes the simulator can step, are driven harder than any response can follow "
                    "(the twist at 10 turns a second, the curtain closing to 15% of its width in 10 steps; with "
                    "response on they stretch 50-70% and end steps overlapping at any number of contact rounds, "
                    "`figures/PERF_NOTES.md`), so a sweep of the radius there would measure the drive, not the "
                    "radius. The gathered curtain stands for them at 24 x 8 particles; the GPU run sweeps it at 24K."),
    timing_sizes=(30, 60, 120), timing_repeats=1, triangles_up_to=10**9, work_sizes=(40, 41),
    funnel_crop=0.008, funnel_factors=(0.1, 0.2, 0.3, 0.4, 0.5),
    step_timing=StepTiming(SceneRun("gathered-curtain", "gathered-curtain",
                                    dict(nx=8, ny=6, hooks_every=4, close_to=0.5, close_steps=8), 12), 0.35, 12, 2),
    quadtree=QuadtreeStudy(sizes=(300,), folded_share=0.1, leaf_sizes=(1, 4), repeats=1, balanced_up_to=10**9),
    # at R = 0.4 L, above the staggered drape's sqrt(2)/4, so that a small dt runs clean (at 0.35 L it penetrates at
    # every dt: the worst case of Fig. 9, not the step)
    time_step=TimeStepStudy(SceneRun("drape-staggered", "drape", dict(nx=5, ny=10, stagger=True)),
                            dts=(1 / 400, 1 / 200, 1 / 100, 1 / 50), r_over_l=0.4, sim_time=0.1))

SIMULATOR_QUICK = ReportConfig(
    name="simulator-quick", costs=COSTS["simulator"], fcl_n=100, fcl_near=10, bisection_iters=14,
    truth_scenes=(SceneRun("drape", "drape", dict(nx=4, ny=10, dt=1 / 200), 18),),
    truth_radii=(0.25, CLAIMED),
    sweep_scenes=(SceneRun("drape-staggered", "drape", dict(nx=4, ny=10, dt=1 / 200, stagger=True), 18),),
    sweep_radii=(0.25, 0.35, 0.45),
    sweep_left_out="The quick run sweeps only the staggered drape, the worst case of Fig. 9, at three radii.",
    timing_sizes=(30, 60), timing_repeats=1, triangles_up_to=10**9, work_sizes=(20, 21),
    funnel_crop=0.006, funnel_factors=(0.2, 0.4),
    # the studies at sizes that only prove their code runs (their verdicts say "not measured at quick sizes")
    step_timing=StepTiming(SceneRun("gathered-curtain", "gathered-curtain",
                                    dict(nx=6, ny=4, hooks_every=4, close_to=0.5, close_steps=4), 4), 0.35, 4, 1),
    quadtree=QuadtreeStudy(sizes=(120,), folded_share=0.2, leaf_sizes=(4,), repeats=1, balanced_up_to=10**9),
    time_step=TimeStepStudy(SceneRun("drape-staggered", "drape", dict(nx=4, ny=6, stagger=True)),
                            dts=(1 / 200, 1 / 100), r_over_l=0.4, sim_time=0.04))

# The 24K curtain: the paper's Fig. 7-8 size; its rail closes to 30% of its width over 60 steps, so the folds
# press into each other from about step 25 on (seen on a 48 x 4 strip of it in the simulator's float64 twin; the
# drape and the twist below were checked at their full sizes: they cross themselves from steps 25 and 2).  Run
# without response (Section 3), so the rail's speed does not matter there.
_CURTAIN_24K = dict(nx=160, ny=150, close_to=0.3, close_steps=60)
# Table 1 at the paper's scale: the 24K curtain hung from a hook every 8 columns and drawn aside to 35% of its
# rail's width over 344 steps (its far hook at 1.4 m/s at most, scenes.GATHER_PEAK_SPEED), with a draught along the
# rail, then 76 steps of rest: its pleats stack and press together (`validation.sim.scenes.gathered_curtain`; in its
# float64 twin at R = L/2: 1.76 million contact pairs over the 420 steps, strain 9.45%, no freeze, no end overlap).
# Not longer: the draught then piles the hem into the stack (at 2 m/s^2 and 6 sweeps, 36 rounds, the twin jammed
# from step 450).  The exact triangle truth checks every 10th step (and the last): 43 of the 420, at about 0.5-3 s
# each on a CPU core.
_GATHERED_24K = dict(nx=160, ny=150, hooks_every=8, close_to=0.35)
GATHERED_24K = SceneRun("gathered-curtain", "gathered-curtain", _GATHERED_24K, 420, truth_every=10)
_GPU_RADII = (0.2, 0.25, 0.3, 0.35, 0.375, 0.4, 0.45, 0.5)

GPU = ReportConfig(
    name="gpu", costs=COSTS["gpu"], fcl_n=4000, fcl_near=200, bisection_iters=30,
    truth_scenes=(SceneRun("curtain", "curtain", _CURTAIN_24K, 100), SceneRun("drape", "drape", dict(nx=16, ny=24), 40),
                  SceneRun("twist", "twist", dict(nx=40, ny=10, turns_per_second=10, slack=0.5, dt=1 / 200), 40)),
    truth_radii=(0.2, 0.25, 0.3, CLAIMED, 0.4, 0.45, 0.5),
    sweep_scenes=(GATHERED_24K,
                  SceneRun("drape-staggered", "drape", dict(nx=16, ny=24, stagger=True), 60),
                  SceneRun("drape", "drape", dict(nx=16, ny=24), 60)),
    sweep_radii=_GPU_RADII,
    sweep_left_out=("The twist and the closing curtain are left out of the sweep: their contact is the gathered "
                    "curtain's kind, and Section 3 runs them without response."),
    timing_sizes=(1000, 2000, 4000, 8000, 16000, 24000), timing_repeats=10, triangles_up_to=24000,
    work_sizes=(1000, 1001), funnel_crop=None, funnel_factors=(0.1, 0.2, 0.3, 0.4, 0.5),
    step_timing=StepTiming(SceneRun("gathered-curtain", "gathered-curtain", _GATHERED_24K, 420), 0.35, 420, 20),
    tasks=frozenset({"fcl", "worst", "truth", "sweep", "work", "real", "timing", "step_timing"}))

# The studies that do not fit beside the gpu run's 8 minutes; merged with it into the reference report.  Fig. 12 to
# 1M: the all-pairs passes to 192K (their n^2 shows from about 96K; at 1M one frame would take seconds), the grid
# and the triangles' workload beyond; the quadtree on sheets with a tenth of the cloth folded over, 96K to 1M, at
# six depths; the time step on the staggered drape.
GPU_EXTENDED = ReportConfig(
    name="gpu-extended", costs=COSTS["gpu"], fcl_n=0, fcl_near=0, bisection_iters=0, truth_scenes=(),
    truth_radii=(), sweep_scenes=(), sweep_radii=(), sweep_left_out="",
    timing_sizes=(1000, 4000, 16000, 24000, 48000, 96000, 192000, 384000, 1000000), timing_repeats=5,
    triangles_up_to=96000, work_sizes=(1000, 1001), funnel_crop=None, funnel_factors=(),
    all_pairs_up_to=200000,  # the 192K sheet has 192,200 particles: a bound of 192000 left it out (2026-12-24 run)
    quadtree=QuadtreeStudy(sizes=(96000, 384000, 1000000), folded_share=0.1, leaf_sizes=(1, 2, 4, 8, 16, 32),
                           repeats=5, balanced_up_to=384000),
    time_step=TimeStepStudy(SceneRun("drape-staggered", "drape", dict(nx=16, ny=24, stagger=True)),
                            dts=(1 / 1600, 1 / 800, 1 / 400, 1 / 200, 1 / 100, 1 / 50), r_over_l=0.4,
                            sim_time=0.15),
    tasks=frozenset({"timing", "quadtree", "time_step"}))

GPU_QUICK = ReportConfig(
    name="gpu-quick", costs=COSTS["gpu"], fcl_n=1000, fcl_near=40, bisection_iters=24,
    truth_scenes=(SceneRun("drape", "drape", dict(nx=16, ny=24), 40),),
    truth_radii=(0.25, CLAIMED, 0.45),
    sweep_scenes=(SceneRun("drape-staggered", "drape", dict(nx=16, ny=24, stagger=True), 60),),
    sweep_radii=(0.25, 0.3, 0.35, 0.4, 0.5),
    sweep_left_out="The quick run sweeps only the staggered drape, the worst case of Fig. 9.",
    timing_sizes=(1000, 4000, 16000), timing_repeats=5, triangles_up_to=16000, work_sizes=(1000, 1001),
    funnel_crop=None, funnel_factors=(0.2, 0.4),
    step_timing=StepTiming(SceneRun("gathered-curtain", "gathered-curtain",
                                    dict(nx=32, ny=12, hooks_every=4, close_to=0.35, close_steps=40)), 0.35, 60, 10),
    tasks=frozenset({"fcl", "worst", "truth", "sweep", "work", "real", "timing", "step_timing"}))

CONFIGS = {c.name: c for c in (GPU, GPU_EXTENDED, GPU_QUICK, SIMULATOR, SIMULATOR_QUICK)}
GPU_CONFIGS = tuple(name for name in CONFIGS if name.startswith("gpu"))  # refused on a CPU without --force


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
    truths = -(-run.steps // run.truth_every) + 1
    return run.steps * c.step(run.n) + truths * c.truth(run.n) * TRUTH_IN_CONTACT + twin


def time_step_ms(cfg: ReportConfig, dt: float) -> float:
    """One dt of the time-step study: its steps, each with the triangle truth (every truth_every-th)."""
    st, c = cfg.time_step, cfg.costs
    steps = max(2, round(st.sim_time / dt))
    return steps * c.step(st.run.n) + (steps / st.truth_every) * c.truth(st.run.n) * TRUTH_IN_CONTACT


def quadtree_ms(cfg: ReportConfig) -> float:
    """The quadtree study: per size, each leaf size's warm-up and repeats, and the balanced pass's (whose n^2
    dominates at the top; a GPU tests about 2e11 box pairs a second with the untiled count)."""
    q, c = cfg.quadtree, cfg.costs
    ms = 0.0
    for n in q.sizes:
        ms += len(q.leaf_sizes) * (q.repeats + 1) * c.detect(n)
        if n <= q.balanced_up_to:
            ms += (q.repeats + 1) * (c.detect(n) + (n * n / 2 / ALL_PAIRS_TESTS_PER_MS if cfg.costs is COSTS["gpu"]
                                                    else 0.0))
    return ms


def step_timing_ms(cfg: ReportConfig) -> float:
    st, c = cfg.step_timing, cfg.costs
    return st.steps * c.step(st.run.n) + 2 * (st.repeats + 1) * c.detect(st.run.n) + 8000 * (c is COSTS["gpu"])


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
    """The Fig. 12 sweep: every registered method (and the triangles), a warm-up and the repeats, at every size; on
    a GPU the all-pairs methods' n^2 box tests (up to ``all_pairs_up_to``) and the triangles' (2n faces)."""
    from kernels.methods import REGISTRY  # the registry imports numba: only an estimate that needs it pays for it
    from validation.bench.fig12 import ALL_PAIRS

    gpu = cfg.costs is COSTS["gpu"]
    n_all_pairs = len(ALL_PAIRS)  # on Fig. 12's folded sheet the hierarchy flags every particle: all pairs too
    n_linear = len(REGISTRY) - n_all_pairs
    ms = 0.0
    for n in cfg.timing_sizes:
        all_pairs = cfg.all_pairs_up_to is None or n <= cfg.all_pairs_up_to
        methods = n_linear + (n_all_pairs if all_pairs else 0) + (n <= cfg.triangles_up_to)
        ms += methods * (cfg.timing_repeats + 1) * cfg.costs.detect(n)
        if gpu:
            ms += (cfg.timing_repeats + 1) * ((n_all_pairs * n * n / 2 if all_pairs else 0.0)
                                             + (2 * n * 2 * n / 2 if n <= cfg.triangles_up_to else 0.0)
                                             ) / ALL_PAIRS_TESTS_PER_MS
    return ms


def plan(cfg: ReportConfig, jobs: int, timing_alone: bool) -> list[tuple[str, float]]:
    """(stage, estimated seconds) of a run: the stages share ``jobs`` worker processes; the timed stages (Fig. 12,
    the cloth step, the quadtree) run on their own afterwards when ``timing_alone`` (on a GPU, so that nothing
    else shares the device)."""
    want = cfg.tasks
    tasks = {}
    if "truth" in want and cfg.truth_scenes:
        tasks["triangle truth (Section 3)"] = [truth_run_ms(cfg, r) for r in cfg.truth_scenes]
    if "sweep" in want and cfg.sweep_scenes:
        tasks["radius sweep (Section 4)"] = [sweep_run_ms(cfg, r) for r in cfg.sweep_scenes for _ in cfg.radii_of(r)]
    if "worst" in want:
        tasks["worst cases (Section 2)"] = [worst_case_ms(cfg)] * 3
    if "fcl" in want:
        tasks["FCL (Section 1)"] = [fcl_ms(cfg)]
    if "work" in want:
        tasks["work per thread (Section 5)"] = [work_ms(cfg)]
    if "real" in want and cfg.funnel_factors:
        tasks["real frames (Section 6)"] = [real_frames_ms(cfg)]
    if "time_step" in want and cfg.time_step:
        tasks["time step (Section 9)"] = [time_step_ms(cfg, dt) for dt in cfg.time_step.dts]
    timed = {}
    if "timing" in want:
        timed["Fig. 12 timing (Section 5)"] = timing_ms(cfg)
    if "step_timing" in want and cfg.step_timing:
        timed["cloth step timing (Section 7)"] = step_timing_ms(cfg)
    if "quadtree" in want and cfg.quadtree:
        timed["quadtree (Section 8)"] = quadtree_ms(cfg)
    if not timing_alone:
        tasks.update({k: [v] for k, v in timed.items()})
    rows = [(stage, sum(ms) / 1e3) for stage, ms in tasks.items()]
    # the stages share the workers, and no run ends before its longest task
    longest = max((max(ms) for ms in tasks.values()), default=0.0) / 1e3
    shared = max(longest, sum(s for _, s in rows) / max(jobs, 1))
    alone = 0.0
    if timing_alone:
        for stage, ms in timed.items():
            rows.append((stage.replace(")", ", alone on the device)"), ms / 1e3))
            alone += ms / 1e3
    return rows + [("start-up", cfg.costs.fixed_s),
                   (f"total, wall clock, with {jobs} worker process{'es' if jobs > 1 else ''}",
                    shared + alone + cfg.costs.fixed_s)]
