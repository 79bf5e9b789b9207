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
from validation.report.tasks import (fcl_task, real_frames_task, sweep_task, timing_task, truth_task, work_task,
                                     worst_case_task)
from validation.report.verdicts import CLAIMED


@dataclass
class Task:
    key: tuple
    fn: object
    kwargs: dict
    est_s: float  # from the configuration's costs: orders the work and drives the progress bar
    units: int = 1  # how many tick()s the task reports when it runs in this process
    result: object = field(default=None, repr=False)
    seconds: float | None = None  # measured: what config.COSTS should predict


def build_tasks(cfg: rc.ReportConfig, seed: int, timing_in_pool: bool) -> list[Task]:
    """Every task of a run, each with its estimate from ``validation.report.config`` (the plan's numbers)."""
    tasks = [Task(("fcl",), fcl_task, dict(n=cfg.fcl_n, near=cfg.fcl_near, seed=seed), rc.fcl_ms(cfg) / 1e3)]
    tasks += [Task(("worst", case), worst_case_task, dict(case=case, iters=cfg.bisection_iters),
                   rc.worst_case_ms(cfg) / 1e3) for case in ("edge_edge", "vertex_face", "hypotenuse_edge_edge")]
    tasks += [Task(("truth", run.label), truth_task, dict(run=run, radii=cfg.truth_radii),
                   rc.truth_run_ms(cfg, run) / 1e3, run.steps * (1 + len(cfg.truth_radii)))
              for run in cfg.truth_scenes]
    tasks += [Task(("sweep", run.label, r), sweep_task, dict(run=run, r_over_l=r), rc.sweep_run_ms(cfg, run) / 1e3,
                   run.steps) for run in cfg.sweep_scenes for r in cfg.sweep_radii]
    tasks.append(Task(("work",), work_task, dict(sizes=cfg.work_sizes), rc.work_ms(cfg) / 1e3, len(cfg.work_sizes)))
    tasks.append(Task(("real",), real_frames_task, dict(crop=cfg.funnel_crop, factors=cfg.funnel_factors),
                      rc.real_frames_ms(cfg) / 1e3, 2 * len(cfg.funnel_factors)))
    if timing_in_pool:
        tasks.append(timing_task_of(cfg))
    return sorted(tasks, key=lambda t: -t.est_s)  # longest first: the workers finish together


def timing_task_of(cfg: rc.ReportConfig) -> Task:
    est = rc.timing_ms(cfg) / 1e3
    return Task(("timing",), timing_task, dict(sizes=cfg.timing_sizes, repeats=cfg.timing_repeats,
                                               triangles_up_to=cfg.triangles_up_to), est)


def _timed(fn, kwargs):
    """Run one task in a worker process; (result, its seconds), for report.json's task_seconds."""
    t = time.perf_counter()
    result = fn(**kwargs)
    return result, time.perf_counter() - t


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
                start = time.perf_counter()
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
                        t.result, t.seconds = fut.result()  # a failed task fails the run, with its traceback
                        bar.update(t.est_s)
                        bar.set_description(f"report ({len(pending)} tasks left)")
                        if on_done:
                            on_done(t)
        finally:
            del os.environ["TQDM_DISABLE"]
    finally:
        bar.close()


def collect(tasks: list[Task], partial_ok: bool = False) -> dict:
    """The sections' numbers from the finished tasks."""
    res = {t.key: t.result for t in tasks if t.result is not None}
    out = {}
    if ("fcl",) in res:
        out["fcl"], out["fcl_toi_diffs"] = res[("fcl",)]
    worst = {k[1]: v for k, v in res.items() if k[0] == "worst"}
    if len(worst) == 3 or not partial_ok:
        out["sqrt2_over_4"] = {**worst, "claimed": round(CLAIMED, 4)}
    out["triangle_truth"] = [r for t in tasks if t.key[0] == "truth" and t.result for r in t.result]
    out["radius_sweep"] = sorted((t.result for t in tasks if t.key[0] == "sweep" and t.result),
                                 key=lambda r: (r["scene"], r["R_over_L"]))
    if ("work",) in res:
        out["work_per_thread"] = res[("work",)]
    if ("real",) in res:
        out["real_frames"] = res[("real",)]
    if ("timing",) in res:
        out["timing_records"] = res[("timing",)]
    return out

