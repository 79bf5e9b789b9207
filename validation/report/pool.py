"""Running the report's tasks: every task of a configuration with its estimated cost (``build_tasks``), run in
this process or in a pool of worker processes under one progress bar (``run_tasks``), and the finished
tasks' results gathered into the report's numbers (``collect``)."""

from __future__ import annotations

import multiprocessing
import os
import time
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field

from tqdm import tqdm

from validation.report import config as rc
from validation.report.tasks import (fcl_task, quadtree_task, real_frames_task, step_timing_task, sweep_task,
                                     time_step_task, timing_task, truth_task, work_task, worst_case_task)
from validation.report.verdict_core import CLAIMED

TIMED = ("timing", "step_timing", "quadtree")  # the tasks that time a GPU: run last and alone on one


@dataclass
class Task:
    key: tuple
    fn: object
    kwargs: dict
    est_s: float  # from the configuration's costs: orders the work and drives the progress bar
    units: int = 1  # how many tick()s the task reports when it runs in this process
    result: object = field(default=None, repr=False)
    seconds: float | None = None  # measured: what config.COSTS should predict
    started: float | None = None  # time.time() when it started (the sections' wall-clock spans)


def build_tasks(cfg: rc.ReportConfig, seed: int, timing_in_pool: bool) -> list[Task]:
    """Every task of a run that its configuration asks for (``cfg.tasks``), each with its estimate from
    ``validation.report.config`` (the plan's numbers); the timed ones only if ``timing_in_pool`` (else
    ``timed_tasks_of`` gives them, to run alone afterwards)."""
    want = cfg.tasks
    tasks = []
    if "fcl" in want:
        tasks.append(Task(("fcl",), fcl_task, dict(n=cfg.fcl_n, near=cfg.fcl_near, seed=seed), rc.fcl_ms(cfg) / 1e3))
    if "worst" in want:
        tasks += [Task(("worst", case), worst_case_task, dict(case=case, iters=cfg.bisection_iters),
                       rc.worst_case_ms(cfg) / 1e3) for case in ("edge_edge", "vertex_face", "hypotenuse_edge_edge")]
    if "truth" in want:
        tasks += [Task(("truth", run.label), truth_task, dict(run=run, radii=cfg.truth_radii),
                       rc.truth_run_ms(cfg, run) / 1e3, run.steps * (1 + len(cfg.truth_radii)))
                  for run in cfg.truth_scenes]
    if "sweep" in want:
        tasks += [Task(("sweep", run.label, r), sweep_task, dict(run=run, r_over_l=r, truth_every=run.truth_every),
                       rc.sweep_run_ms(cfg, run) / 1e3, run.steps) for run in cfg.sweep_scenes for r in cfg.radii_of(run)]
    if "work" in want:
        tasks.append(Task(("work",), work_task, dict(sizes=cfg.work_sizes), rc.work_ms(cfg) / 1e3,
                          len(cfg.work_sizes)))
    if "real" in want and cfg.funnel_factors:
        tasks.append(Task(("real",), real_frames_task, dict(crop=cfg.funnel_crop, factors=cfg.funnel_factors),
                          rc.real_frames_ms(cfg) / 1e3, 2 * len(cfg.funnel_factors)))
    st = cfg.time_step
    if "time_step" in want and st:
        tasks += [Task(("time_step", st.run.label, dt), time_step_task,
                       dict(run=st.run, dt=dt, r_over_l=st.r_over_l, sim_time=st.sim_time, truth_every=st.truth_every),
                       rc.time_step_ms(cfg, dt) / 1e3, max(2, round(st.sim_time / dt))) for dt in st.dts]
    if timing_in_pool:
        tasks += timed_tasks_of(cfg)
    return sorted(tasks, key=lambda t: -t.est_s)  # longest first: the workers finish together


def timed_tasks_of(cfg: rc.ReportConfig) -> list[Task]:
    """The tasks that time the GPU (Fig. 12, the cloth step, the quadtree) that the configuration asks for."""
    want, out = cfg.tasks, []
    if "timing" in want:
        out.append(Task(("timing",), timing_task, dict(sizes=cfg.timing_sizes, repeats=cfg.timing_repeats,
                                                       triangles_up_to=cfg.triangles_up_to,
                                                       all_pairs_up_to=cfg.all_pairs_up_to), rc.timing_ms(cfg) / 1e3))
    st = cfg.step_timing
    if "step_timing" in want and st:
        out.append(Task(("step_timing",), step_timing_task, dict(run=st.run, r_over_l=st.r_over_l, steps=st.steps,
                                                                 repeats=st.repeats), rc.step_timing_ms(cfg) / 1e3,
                        st.steps))
    q = cfg.quadtree
    if "quadtree" in want and q:
        out.append(Task(("quadtree",), quadtree_task, dict(sizes=q.sizes, folded_share=q.folded_share,
                                                           leaf_sizes=q.leaf_sizes, repeats=q.repeats,
                                                           balanced_up_to=q.balanced_up_to),
                        rc.quadtree_ms(cfg) / 1e3, len(q.sizes) * len(q.leaf_sizes)))
    return out


def _timed(fn, kwargs):
    """Run one task in a worker process; (result, its seconds, when it started), for report.json's task_seconds
    and section_seconds."""
    started, t = time.time(), time.perf_counter()
    result = fn(**kwargs)
    return result, time.perf_counter() - t, started


def _quiet_worker():
    warnings.filterwarnings("ignore")  # the simulator's per-launch warnings would drown the progress bar


def run_tasks(tasks: list[Task], jobs: int, on_done=None) -> None:
    """Run every task, in this process (jobs = 1) or in ``jobs`` worker processes, with one progress bar whose
    remaining time comes from the tasks' estimated costs; ``on_done(task)`` after each one finishes."""
    total = sum(t.est_s for t in tasks)
    bar = tqdm(total=total, desc="report", unit="s of work", mininterval=1.0, smoothing=0.1,
               bar_format="{desc}{percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} estimated s of work, all workers "
                          "together [{elapsed}<{remaining}]")
    try:
        if jobs <= 1:
            for t in tasks:
                bar.set_description(f"report: {' '.join(map(str, t.key[:2]))}")
                step = t.est_s / max(t.units, 1)
                done = [0.0]

                def tick(k=1, step=step, done=done):
                    done[0] += k * step
                    bar.update(k * step)
                start, t.started = time.perf_counter(), time.time()
                t.result = t.fn(**t.kwargs, tick=tick)
                t.seconds = time.perf_counter() - start
                bar.update(max(0.0, t.est_s - done[0]))
                if on_done:
                    on_done(t)
            return
        # tqdm reads TQDM_DISABLE when a process imports it: the workers (spawned on demand, while this is set)
        # draw no bars of their own, this process (which imported tqdm with this module) keeps its bar
        os.environ["TQDM_DISABLE"] = "1"
        try:
            with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                                     initializer=_quiet_worker) as pool:
                pending = {pool.submit(_timed, t.fn, t.kwargs): t for t in tasks}
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        t = pending.pop(fut)
                        t.result, t.seconds, t.started = fut.result()  # a failed task fails the run, with its traceback
                        bar.update(t.est_s)
                        bar.set_description(f"report ({len(pending)} tasks left)")
                        if on_done:
                            on_done(t)
        finally:
            del os.environ["TQDM_DISABLE"]
    finally:
        bar.close()


def collect(tasks: list[Task], partial_ok: bool = False) -> dict:
    """The sections' numbers from the finished tasks.  The final shapes the cloth tasks hand back are left out of
    the numbers: ``final_shapes`` gathers them (for the distortion and the pictures)."""
    res = {t.key: t.result for t in tasks if t.result is not None}
    out = {}
    if ("fcl",) in res:
        out["fcl"], out["fcl_toi_diffs"] = res[("fcl",)]
    worst = {k[1]: v for k, v in res.items() if k[0] == "worst"}
    if len(worst) == 3 or (not partial_ok and worst):
        out["sqrt2_over_4"] = {**worst, "claimed": round(CLAIMED, 4)}
    out["triangle_truth"] = [r for t in tasks if t.key[0] == "truth" and t.result for r in t.result]
    out["radius_sweep"] = sorted((_numbers(t.result) for t in tasks if t.key[0] == "sweep" and t.result),
                                 key=lambda r: (r["scene"], r["R_over_L"]))
    steps = [_numbers(t.result) for t in tasks if t.key[0] == "time_step" and t.result]
    if steps:
        out["time_step"] = sorted(steps, key=lambda r: r["dt"])
    for key, name in ((("work",), "work_per_thread"), (("real",), "real_frames"), (("timing",), "timing_records"),
                      (("step_timing",), "step_timing"), (("quadtree",), "quadtree")):
        if key in res:
            out[name] = res[key]
    return out


def _numbers(record: dict) -> dict:
    return {k: v for k, v in record.items() if k != "final_shape"}


def final_shapes(tasks: list[Task]) -> dict:
    """{(kind, scene, R/L or dt): the final shape} of the sweep's and the time-step study's runs."""
    return {(t.key[0], t.result["scene"], t.result["R_over_L"] if t.key[0] == "sweep" else t.result["dt"]):
            t.result["final_shape"] for t in tasks if t.key[0] in ("sweep", "time_step") and t.result
            and "final_shape" in t.result}
