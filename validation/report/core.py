"""The validation report: does the particle method do what Ji & Liu (2011) claim?

    python -m validation.report [--quick] [--out DIR] [--seed N] [--jobs N] [--config NAME] [--plan]

It opens with a table of verdicts (each claim of the paper, what this run measured, holds / holds in
part / does not hold, and the section with the numbers); every section then ends with a sentence
computed from its numbers.  Writes ``report.md``, ``report.json`` (the same numbers; ``verdicts`` is
the table) and the figures into ``--out``, by default ``out/report/``, which git ignores; the
reference copy committed in ``figures/`` is rewritten only on purpose, with ``--out figures``.

On a CUDA GPU it runs the full-size configuration (the paper's 24K curtain in the radius sweep);
without one the same kernels run in the CUDA simulator at reduced sizes where every scene still
collides, and the report says so at the top.  Every size, step count and radius is in
``validation/report/config.py``; ``--plan`` prints what a run will do and how long it should take.
"""

from __future__ import annotations

import argparse
import datetime
import glob
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from validation import cli
from validation.report import config as rc
from validation.report import verdicts as V
from validation.runs import sweep_ratio_lines

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = ROOT / "out" / "report"  # untracked (.gitignore): a run never dirties the checkout
DEFAULT_SEED = 2011  # the paper's year; --seed varies it (the random cloud of Section 1 is the only random input)

S_VERDICTS = "Verdicts"
S_FCL = "1. Agreement with FCL (swept spheres)"
S_SQRT2 = "2. The sqrt(2)/4 threshold (Fig. 9)"
S_TRUTH = "3. Triangle truth: what the particles catch"
S_SWEEP = "4. Table 1 measured: the radius sweep"
S_TIMING = "5. Time per frame (Fig. 12), balanced work, particles against triangles"
S_REAL = "6. Real frames (cloth-funnel, 9450 vertices)"
S_APPENDIX = "Appendix: the stored benchmark in full"


def anchor(heading: str) -> str:
    """The link target GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    return "#" + re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def link(heading: str) -> str:
    return f"[Section {heading.split('.')[0]}]({anchor(heading)})" if heading[0].isdigit() else \
        f"[{heading}]({anchor(heading)})"


# ---------------------------------------------------------------- the tasks ---------------------------------
# Module-level functions of plain arguments, so that worker processes can run them; ``tick(k)`` reports k
# units of progress (None in a worker process, where only the finished task is counted).

def _tick(tick, k=1):
    if tick is not None:
        tick(k)


def fcl_toi(p0, p1, q0, q1, radius):
    import fcl

    req = fcl.ContinuousCollisionRequest(ccd_motion_type=fcl.CCDMotionType.CCDM_TRANS,
                                         ccd_solver_type=fcl.CCDSolverType.CCDC_CONSERVATIVE_ADVANCEMENT,
                                         gjk_solver_type=fcl.GJKSolverType.GST_INDEP)
    res = fcl.ContinuousCollisionResult()  # accumulates across calls: a fresh one each time
    a = fcl.CollisionObject(fcl.Sphere(radius), fcl.Transform(np.asarray(p0, float)))
    b = fcl.CollisionObject(fcl.Sphere(radius), fcl.Transform(np.asarray(q0, float)))
    fcl.continuousCollide(a, fcl.Transform(np.asarray(p1, float)), b, fcl.Transform(np.asarray(q1, float)), req, res)
    return bool(res.is_collide), float(res.time_of_contact)


def fcl_task(n: int, near: int, seed: int, tick=None):
    """Every AABB candidate of a random cloud, plus pairs built to pass at 2R (1 +- 1e-3), against FCL."""
    import kernels
    from kernels import precision
    from kernels import reference as ref

    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-1, 1, (n, 3)) * (n / 200) ** (1 / 3)
    x1 = x0 + rng.normal(0, 0.08, (n, 3))
    radius = 0.05
    res = kernels.detect(x0, x1, radius)
    # each query: the two particles' motions, our verdict and time, and our certified float32 bound for the pair
    mag = precision.magnitudes(x0 - res.origin, x1 - res.origin, radius)
    ours = {tuple(p): t for p, t in zip(res.pairs.tolist(), res.toi)}
    queries = [(x0[i], x1[i], x0[j], x1[j], (i, j) in ours, ours.get((i, j)),
                precision.contact_bound(mag[i], mag[j]), "candidate") for i, j in res.candidates.tolist()]
    # near misses and near hits: pairs built to pass at 2R (1 +- 1e-3), each in a frame of its own (so that its
    # float32 bound is its own size's, not that of a scene spread over all of them)
    for k in range(near):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        side = np.cross(d, rng.normal(size=3))
        side /= np.linalg.norm(side)
        closest = 2 * radius * (1 + (1e-3 if k % 2 else -1e-3))
        p0, q0 = -d, closest * side
        a0, a1 = np.stack([p0, q0]), np.stack([p0 + 2 * d, q0])
        pair = kernels.detect(a0, a1, radius)
        m = precision.magnitudes(a0 - pair.origin, a1 - pair.origin, radius)
        queries.append((p0, p0 + 2 * d, q0, q0, len(pair.pairs) == 1, pair.toi[0] if len(pair.pairs) else None,
                        precision.contact_bound(m[0], m[1]), "near"))
    rows = {"compared": 0, "agree": 0, "misses": 0, "extras": 0, "explained": [], "near_pairs": near}
    diffs = []
    for k, (p0, p1, q0, q1, hit_o, t_o, bound, kind) in enumerate(queries):
        hit_f, t_f = fcl_toi(p0, p1, q0, q1, radius)
        rows["compared"] += 1
        if hit_f == hit_o:
            rows["agree"] += 1
            if hit_o:
                diffs.append(t_o - t_f)
            continue
        dmin = float(ref.min_distance(p0, p1, q0, q1))
        why = ("contact only at t = 1 (FCL reports no collision there)" if hit_o and t_o > 1 - 1e-4
               else f"closest approach {dmin:.9f} within our float32 bound {bound:.2g} of 2R = {2 * radius} (a "
                    "certified extra)" if hit_o and dmin - 2 * radius <= bound
               else f"closest approach {dmin:.9f} within 1e-5 of 2R = {2 * radius}" if abs(dmin - 2 * radius) < 1e-5
               else "UNEXPLAINED")
        rows["misses" if hit_f else "extras"] += 1
        rows["explained"].append({"query": k, "kind": kind, "fcl": hit_f, "ours": hit_o, "why": why})
    rows["max_toi_diff"] = float(np.max(np.abs(diffs))) if diffs else 0.0
    rows["toi_diff_quantiles"] = [float(q) for q in np.quantile(diffs, [0, 0.5, 1])] if diffs else []
    rows["unexplained"] = sum(e["why"] == "UNEXPLAINED" for e in rows["explained"])
    _tick(tick)
    return rows, [float(d) for d in diffs]


def worst_case_task(case: str, iters: int, tick=None) -> float:
    from validation.worst_cases import smallest_radius_of

    value = smallest_radius_of(case, iters)
    _tick(tick)
    return value


def one_ring(faces, n: int) -> list[set]:
    """Each particle with its mesh neighbours: the patch of cloth its sphere stands for."""
    ring = [{i} for i in range(n)]
    for f in np.asarray(faces).tolist():
        for a in f:
            ring[a].update(f)
    return ring


def _pairs_between(side_a, side_b) -> set:
    return {(min(a, b), max(a, b)) for a in side_a for b in side_b if a != b}


def classify_collisions(pairs, truth, faces, springs: set, ring: list[set]) -> dict:
    """How the reported particle pairs see one step's true triangle collisions.

    far: collisions between elements none of whose particles a spring joins (the method never reports
    spring partners, so the others it cannot see by design); caught_own: a reported pair joins the
    colliding elements' own particles (Fig. 9's argument); caught_patch: a reported pair joins their 1-ring
    neighbourhoods; false alarms: reported pairs that join the neighbourhoods of no true collision.
    """
    joined = set(map(tuple, np.sort(np.asarray(pairs, np.int64).reshape(-1, 2), axis=1).tolist()))
    sides = [([int(v)], faces[f].tolist()) for v, f in truth.vf] + [(truth.edges[e].tolist(), truth.edges[g].tolist())
                                                                  for e, g in truth.ee]
    out = {"vf_true": len(truth.vf), "ee_true": len(truth.ee), "far_true": 0, "far_caught_own": 0,
           "far_caught_patch": 0}
    explained = set()
    for side_a, side_b in sides:
        own = _pairs_between(side_a, side_b)
        near = _pairs_between(set().union(*(ring[i] for i in side_a)), set().union(*(ring[i] for i in side_b)))
        explained |= near
        if own & springs:
            continue
        out["far_true"] += 1
        out["far_caught_own"] += bool(own & joined)
        out["far_caught_patch"] += bool(near & joined)
    out["reported"] = len(joined)
    out["false_alarms"] = len(joined - explained)
    return out


def truth_task(run: rc.SceneRun, radii, tick=None) -> list[dict]:
    """Section 3: the scene stepped WITHOUT response, so that the cloth really passes through itself; per radius,
    how the particle pairs see the exact triangle truth of every step."""
    import kernels
    from validation import ground_truth as gt
    from validation.sim import scenes

    cloth = scenes.SCENES[run.scene](collisions=False, **run.size)
    springs = set(map(tuple, np.sort(cloth.springs, axis=1).tolist()))
    ring = one_ring(cloth.faces, cloth.n)
    frames, truths = [], []
    for _ in range(run.steps):
        a, b = cloth.step()
        frames.append((a, b))
        truths.append(gt.triangle_collisions(a, b, cloth.faces))
        _tick(tick)
    records = []
    for r_over_l in radii:
        agg: dict = {}
        for (a, b), truth in zip(frames, truths):
            res = kernels.detect(a, b, r_over_l * cloth.rest_length, exclude=cloth.exclusion)
            for k, v in classify_collisions(res.pairs, truth, cloth.faces, springs, ring).items():
                agg[k] = agg.get(k, 0) + v
            _tick(tick)
        records.append({"scene": run.label, "n": cloth.n, "steps": run.steps, "R_over_L": float(r_over_l), **agg,
                        "spring_joined": agg["vf_true"] + agg["ee_true"] - agg["far_true"]})
    return records


def sweep_task(run: rc.SceneRun, r_over_l: float, tick=None) -> dict:
    """Section 4: one scene stepped WITH response at one R/L; the true triangle collisions that got through; and
    at ``report_config.twin_check_steps`` the device step against its float64 twin, each particle within its own
    rounding tolerance (``validation.sim.twin.step_tolerance``)."""
    from validation.sim import twin as cloth_reference
    from validation import ground_truth as gt
    from validation.sim import scenes

    cloth = scenes.SCENES[run.scene](radius_over_L=r_over_l, **run.size)
    penetrations = 0
    checks = rc.twin_check_steps(run)
    worst, outside = 0.0, 0
    for k in range(run.steps):
        if k in checks:
            x, v = cloth.x, cloth.v
            want, _ = cloth.reference_step(x, v)
            tolerance = cloth_reference.step_tolerance(cloth, cloth_reference.step_run(cloth, x, v), seed=k, want=want)
        a, b = cloth.step()
        if k in checks:
            err = np.abs(b - want).max(axis=1)
            share = np.divide(err, tolerance, out=np.where(err > 0, np.inf, 0.0), where=tolerance > 0)
            worst = max(worst, float(share.max()))
            outside += len(cloth_reference.mismatches(b, want, tolerance))
        truth = gt.triangle_collisions(a, b, cloth.faces)
        penetrations += len(truth.vf) + len(truth.ee)
        _tick(tick)
    rec = {"scene": run.label, "R_over_L": float(r_over_l), "n": cloth.n, "steps": run.steps,
           "twin_checked_steps": list(checks), "twin_worst": worst if checks else None, "twin_outside": outside,
           "penetrations": penetrations, "detected_pairs": int(sum(h.get("pairs", 0) for h in cloth.history)),
           # the step's own measurements, every step: the largest strain over the run (without the springs between
           # two pinned particles: a curtain's rail squeezes those by design; the limiter cannot touch them), the
           # fail-safe's freezes after step 10 and the end-of-step overlaps
           **cloth.guarantees()}
    if hasattr(cloth, "upper_layer"):
        table = cloth.x[cloth.pinned]
        over = cloth.upper_layer & np.all((cloth.x[:, :2] >= table[:, :2].min(0))
                                          & (cloth.x[:, :2] <= table[:, :2].max(0)), axis=1)
        rec["fell_through"] = int((over & (cloth.x[:, 2] < 0)).sum())
        rec["over_table"] = int(over.sum())
        rec["layer_gap_over_L"] = float(np.median(cloth.x[over, 2]) / cloth.rest_length) if over.any() else None
    return rec


def work_task(sizes, tick=None) -> list[dict]:
    """Section 5: the tests each thread of the count pass does, measured on the kernels: with every particle at
    one point every box overlaps every other, so a thread's count is the number of pairs it tested."""
    import kernels

    out = []
    for n in sizes:
        x = np.zeros((n, 3))
        rec = {"n": n, "pairs": n * (n - 1) // 2}
        for method in ("unbalanced", "balanced"):
            counts = kernels.detect(x, x, 0.1, method=method, keep_buffers=True).buffers["counts"]
            rec[method] = {"max": int(counts.max()), "min": int(counts.min()), "total": int(counts.sum())}
        out.append(rec)
        _tick(tick)
    return out


def timing_task(sizes, repeats: int, triangles_up_to: int, tick=None) -> list[dict]:
    from validation.bench import fig12

    records = fig12.run(list(sizes), repeats, triangles_up_to)
    _tick(tick)
    return records


def real_frames_task(crop, factors, tick=None) -> dict:
    """Section 6: the shipped cloth-funnel frames and their exact answers; one global R against a local one."""
    import ipctk

    import kernels
    from kernels import reference as ref
    from validation import ground_truth as gt
    from validation.frames import read_mesh

    funnel = gt.FUNNEL_DIR
    if not funnel.exists():
        return {"skipped": f"{funnel} not found"}
    x0, faces = read_mesh(funnel / "frames" / "227.ply")
    x1, _ = read_mesh(funnel / "frames" / "228.ply")
    edges = ipctk.edges(faces.astype(np.int32)).astype(np.int64)
    edge_len = np.linalg.norm(x0[edges[:, 0]] - x0[edges[:, 1]], axis=1)
    median_l = float(np.median(edge_len))
    degree = np.bincount(edges.ravel(), minlength=len(x0))
    mean_l = (np.bincount(edges[:, 0], edge_len, len(x0)) + np.bincount(edges[:, 1], edge_len, len(x0))) \
        / np.maximum(degree, 1)  # mean incident edge: the local L of a particle
    queries = {}
    for kind in ("vf", "ee"):
        pts, truth = gt.load_funnel_queries(funnel, kind)
        ids = np.array([[int(np.argmin(np.linalg.norm(x0 - p, axis=1))) for p in q[:4]] for q in pts])
        queries[kind] = (ids, truth)
    involved = np.unique(np.concatenate([q[0].ravel() for q in queries.values()]))
    if crop:
        # the simulator cannot run all-pairs over 9450 particles: keep a neighbourhood of the queries
        near = np.min(np.linalg.norm(x0[:, None, :] - x0[None, involved, :], axis=2), axis=1) <= crop
        keep = np.flatnonzero(near)
    else:
        keep = np.arange(len(x0))
    remap = -np.ones(len(x0), np.int64)
    remap[keep] = np.arange(len(keep))
    exclude = edges[np.all(remap[edges] >= 0, axis=1)]
    records = []
    for scheme in ("global", "local"):
        for factor in factors:
            # global: one R = factor x the median edge; local: R_i = factor x particle i's mean incident edge
            radius = factor * median_l if scheme == "global" else factor * mean_l[keep]
            res = kernels.detect(x0[keep], x1[keep], radius, exclude=remap[exclude])
            joined = set(map(tuple, keep[res.pairs].tolist()))
            vf_ids, vf_truth = queries["vf"]
            ee_ids, ee_truth = queries["ee"]
            vf_hit = np.array([bool(_pairs_between([q[0]], q[1:]) & joined) for q in vf_ids.tolist()])
            ee_hit = np.array([bool(_pairs_between(q[:2], q[2:]) & joined) for q in ee_ids.tolist()])
            caught = int((vf_hit & vf_truth).sum() + (ee_hit & ee_truth).sum())
            records.append({"scheme": scheme, "R_over_L": factor, "radius": float(np.median(radius)),
                            "vf_caught": int((vf_hit & vf_truth).sum()), "vf_true": int(vf_truth.sum()),
                            "ee_caught": int((ee_hit & ee_truth).sum()), "ee_true": int(ee_truth.sum()),
                            "recall": caught / int(vf_truth.sum() + ee_truth.sum()),
                            "flagged_non_colliding_queries": int((vf_hit & ~vf_truth).sum()
                                                                 + (ee_hit & ~ee_truth).sum())})
            _tick(tick)
    # what the table's local scheme would need: per true collision, the smallest factor at which one of its
    # particle pairs touches, R_i + R_j = factor (mean_i + mean_j) reaching the pair's closest approach (pairs
    # joined by a mesh edge are excluded from detection, so they catch nothing)
    edge_set = set(map(tuple, np.sort(edges, axis=1).tolist()))
    spans, only_neighbours = [], 0
    for kind in ("vf", "ee"):
        ids, truth = queries[kind]
        for q in ids[truth]:
            a, b = ([q[0]], q[1:]) if kind == "vf" else (q[:2], q[2:])
            need = [float(ref.min_distance(x0[i], x1[i], x0[j], x1[j])) / max(mean_l[i] + mean_l[j], 1e-12)
                    for i in a for j in b if i != j and (min(i, j), max(i, j)) not in edge_set]
            if not need:
                only_neighbours += 1
                continue
            spans.append(min(need))
    n_queries = {k: int(len(v[1])) for k, v in queries.items()}
    return {"median_edge_length": median_l, "edge_length_range": [float(edge_len.min()), float(edge_len.max())],
            "particles_used": int(len(keep)), "records": records, "queries": n_queries,
            "needed_R_over_local_L_quantiles": [float(v) for v in np.quantile(spans, [0.5, 0.9, 1.0])],
            "needed_R_over_local_L": sorted(float(v) for v in spans),  # one a collision: the table's local recall
            "collisions_joining_only_mesh_neighbours": only_neighbours}


# ---------------------------------------------------------------- running them ------------------------------

@dataclass
class Task:
    key: tuple
    fn: object
    kwargs: dict
    est_s: float  # from the configuration's costs: orders the work and drives the progress bar
    units: int = 1  # how many tick()s the task reports when it runs in this process
    result: object = field(default=None, repr=False)
    seconds: float | None = None  # measured: what report_config.COSTS should predict


def build_tasks(cfg: rc.ReportConfig, seed: int, timing_in_pool: bool) -> list[Task]:
    """Every task of a run, each with its estimate from ``report_config`` (the plan's numbers)."""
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
    import warnings

    warnings.filterwarnings("ignore")  # the simulator's per-launch warnings would drown the progress bar


def run_tasks(tasks: list[Task], jobs: int, on_done=None) -> None:
    """Run every task, in this process (jobs = 1) or in ``jobs`` worker processes, with one progress bar whose
    remaining time comes from the tasks' estimated costs; ``on_done(task)`` after each one finishes."""
    from tqdm import tqdm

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
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        # tqdm reads TQDM_DISABLE when a process imports it: the workers (spawned on demand, while this is set)
        # draw no bars of their own, this process (which imported tqdm above) keeps its bar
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


# ---------------------------------------------------------------- the report ---------------------------------

def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m validation.report", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="configurations (sizes, steps, radii, per-step costs): validation/report/config.py\n"
               f"  {', '.join(rc.CONFIGS)}; the default is 'gpu' on a CUDA GPU, 'simulator' without one\n"
               "  (with --quick: their '-quick' versions)")
    ap.add_argument("--quick", action="store_true",
                    help="the smallest meaningful run (about a minute on 2 CPU cores in the simulator)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT,
                    help="folder for report.md, report.json and the figures (default: out/report/, untracked; "
                         "--out figures rewrites the committed reference report)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED,
                    help=f"seed of the random cloud compared with FCL, the run's one random input (default {DEFAULT_SEED})")
    ap.add_argument("--config", choices=tuple(rc.CONFIGS), default=None,
                    help="run this configuration instead of the device's default")
    ap.add_argument("--jobs", type=cli.positive_int, default=None,
                    help="worker processes for the scenes, worst cases and frames (default: the CPU count, at most 8; "
                         "1 runs everything in this process)")
    ap.add_argument("--plan", action="store_true",
                    help="print what the configuration runs and its estimated duration, then stop (runs nothing)")
    args = ap.parse_args(argv)
    if not args.plan:
        cli.check_output_folder(ap, args.out)
    return args


def timing_shares_workers(simulator: bool, jobs: int) -> bool:
    """A GPU's timings must not share the device with other work; the simulator's mean nothing, so they may."""
    return simulator and jobs > 1


def default_jobs() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def print_plan(cfg: rc.ReportConfig, jobs: int, simulator: bool) -> None:
    print(f"configuration '{cfg.name}' (validation/report/config.py), {jobs} worker process(es):")
    for run in cfg.truth_scenes:
        print(f"  triangle truth: {run.label} {run.size} (n = {run.n}), {run.steps} steps, R/L "
              f"{[round(r, 4) for r in cfg.truth_radii]}")
    for run in cfg.sweep_scenes:
        print(f"  radius sweep:   {run.label} {run.size} (n = {run.n}), {run.steps} steps at each R/L of "
              f"{[round(r, 4) for r in cfg.sweep_radii]}")
    print(f"  Fig. 12 sizes {list(cfg.timing_sizes)}, {cfg.timing_repeats} repeats; FCL {cfg.fcl_n} particles")
    print("estimated from the per-step costs in report_config.COSTS:")
    for stage, s in rc.plan(cfg, jobs, timing_alone=not timing_shares_workers(simulator, jobs)):
        print(f"  {stage:<52} {s:6.0f} s")


def git_commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True)
    except OSError:
        return "unknown"
    commit = head.stdout.strip() or "unknown"
    return commit + (" with uncommitted changes" if dirty.stdout.strip() else "")


def stored_timings(simulator_run: dict | None) -> list[dict]:
    """Fig. 12 sweeps: the stored GPU runs (figures/fig12_<device>.json), then this run's."""
    out = []
    for path in sorted(glob.glob(str(ROOT / "figures" / "fig12_*.json"))):
        data = json.loads(Path(path).read_text())
        if not data.get("simulator"):
            data["source"] = f"stored run `{Path(path).relative_to(ROOT)}`"
            out.append(data)
    if simulator_run:
        out.append(simulator_run)
    return out


def latest_gpu_timing(timing: list[dict]) -> dict | None:
    gpu = [d for d in timing if not d["simulator"]]
    this_run = [d for d in gpu if d["source"] == "this run"]
    return (this_run or sorted(gpu, key=lambda d: d["date"]))[-1] if gpu else None


def workload(records) -> dict | None:
    """Candidates of the particles and of the triangles on the largest frame this run timed both on."""
    both = sorted({r["n"] for r in records if r["method"] == "balanced"}
                  & {r["n"] for r in records if r["method"] == "triangles"})
    if not both:
        return None
    n = both[-1]
    part = next(r for r in records if r["method"] == "balanced" and r["n"] == n)
    tri = next(r for r in records if r["method"] == "triangles" and r["n"] == n)
    return {"n": n, "candidates": part["candidates"], "triangle_candidates": tri["candidates"],
            "faces": tri["primitives"]}


def contact_rows(records, has_contact):
    """(rows to show, scenes left out because they never touched themselves)."""
    scenes = dict.fromkeys(r["scene"] for r in records)
    silent = [s for s in scenes if not any(has_contact(r) for r in records if r["scene"] == s)]
    return [r for r in records if r["scene"] not in silent], silent


def compute_verdicts(rep: dict) -> list[V.Verdict]:
    gpu = latest_gpu_timing(rep["timing"])
    sweep, _ = contact_rows(rep["radius_sweep"], V.had_contact)
    truth, _ = contact_rows(rep["triangle_truth"], lambda r: r["vf_true"] + r["ee_true"] > 0)
    this_run = next((d for d in rep["timing"] if d["source"] == "this run"), None)
    return ([V.fcl_agreement(rep["fcl"], S_FCL), V.fig9_threshold(rep["sqrt2_over_4"], S_SQRT2),
             V.no_collision_missed(truth, S_TRUTH)]
            + [V.table1_band(sweep, band, S_SWEEP) for band in V.TABLE1]
            + [V.linear_time(gpu, S_TIMING), V.balanced_work(rep["work_per_thread"], gpu, S_TIMING),
               V.particles_vs_triangles(workload(this_run["records"]) if this_run else None, gpu, S_TIMING)])


def main(argv=None):
    args = parse_args(argv)
    jobs = args.jobs or default_jobs()
    import kernels

    if args.plan:
        print_plan(rc.CONFIGS[args.config or rc.default_name(kernels.IS_SIMULATOR, args.quick)], jobs,
                   kernels.IS_SIMULATOR)
        return

    out = args.out
    cfg = rc.CONFIGS[args.config or rc.default_name(kernels.IS_SIMULATOR, args.quick)]
    print(kernels.backend_description())
    print_plan(cfg, jobs, kernels.IS_SIMULATOR)
    t0 = time.time()
    run = {"date": datetime.datetime.now().isoformat(timespec="seconds"), "device": kernels.device_name(),
           "simulator": kernels.IS_SIMULATOR, "config": cfg.name, "quick": args.quick, "seed": args.seed,
           "jobs": jobs, "commit": git_commit(), "python": platform.python_version(),
           "command": "python -m validation.report " + " ".join(sys.argv[1:] if argv is None else argv)}
    report: dict = {"run": run}
    timing_in_pool = timing_shares_workers(kernels.IS_SIMULATOR, jobs)
    tasks = build_tasks(cfg, args.seed, timing_in_pool)

    def save(_task=None):  # report.json after every task, so a run cut short keeps what it measured
        partial = {"run": run, "finished": [list(t.key) for t in tasks if t.result is not None]}
        (out / "report.json").write_text(json.dumps(partial | collect(tasks, partial_ok=True), indent=1,
                                                    default=float))
    run_tasks(tasks, jobs, on_done=save)
    if not timing_in_pool:
        timing = timing_task_of(cfg)
        run_tasks([timing], 1)
        tasks.append(timing)
    report |= collect(tasks)
    sim = {"device": kernels.device_name(), "date": datetime.date.today().isoformat(),
           "simulator": kernels.IS_SIMULATOR, "records": report.pop("timing_records"), "source": "this run"}
    report["timing"] = stored_timings(sim)
    for data in report["timing"]:
        data["slopes"] = {m: V.loglog_slope(*_ns_ms(data["records"], m)) for m in _methods(data["records"])}
    report["verdicts"] = [v.as_record() for v in compute_verdicts(report)]
    run["seconds"] = round(time.time() - t0, 1)
    # measured against estimated, per task: what to plug into report_config.COSTS for this machine
    run["task_seconds"] = [{"task": " ".join(map(str, t.key)), "estimated": round(t.est_s, 1),
                            "measured": round(t.seconds, 1)} for t in tasks if t.seconds is not None]
    figures = write_figures(report, out)
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    (out / "report.md").write_text(markdown(report, figures, out, cfg))
    copied = out.resolve() != (ROOT / "figures").resolve()  # the stored pictures it shows are copied beside it
    pictures = len([p for p in out.iterdir() if p.suffix in (".png", ".gif")]) if copied else len(figures)
    stored = (f" (and {pictures - len(figures)} stored pictures it shows, copied beside it)"
              if pictures > len(figures) else "")
    print(f"wrote {out / 'report.md'}, report.json and {len(figures)} figures of this run{stored} in "
          f"{run['seconds']} s")


def _methods(records):
    return sorted({r["method"] for r in records})


def _ns_ms(records, method):
    rs = sorted((r for r in records if r["method"] == method), key=lambda r: r["n"])
    return [r["n"] for r in rs], [V.frame_ms(r) for r in rs]


def collect(tasks: list[Task], partial_ok: bool = False) -> dict:
    """The sections' numbers from the finished tasks."""
    res = {t.key: t.result for t in tasks if t.result is not None}
    out = {}
    if ("fcl",) in res:
        out["fcl"], out["fcl_toi_diffs"] = res[("fcl",)]
    worst = {k[1]: v for k, v in res.items() if k[0] == "worst"}
    if len(worst) == 3 or not partial_ok:
        out["sqrt2_over_4"] = {**worst, "claimed": round(V.CLAIMED, 4)}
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


# ---------------------------------------------------------------- figures and text --------------------------

def write_figures(rep: dict, out: Path) -> dict:
    from validation.report import figures as rf

    figs = {}
    if rep.get("fcl_toi_diffs"):
        figs["fcl"] = rf.save(rf.toi_diff_figure(rep["fcl_toi_diffs"]), out / "fcl_toi_diff.png").name
    sweep, _ = contact_rows(rep["radius_sweep"], V.had_contact)
    if sweep:
        figs["sweep"] = rf.save(rf.radius_sweep_figure(sweep), out / "radius_sweep.png").name
    for k, data in enumerate(rep["timing"]):
        name = ("fig12_this_run.png" if data["source"] == "this run"
                else f"fig12_{cli.device_slug(data['device'])}_stored.png")
        figs[("timing", k)] = rf.save(rf.timing_figure(data), out / name).name
    return figs


def md_table(rows, cols, headers=None) -> str:
    headers = headers or cols
    head = "| " + " | ".join(headers) + " |\n| " + " | ".join("---" for _ in cols) + " |\n"
    def fmt(v) -> str:
        text = f"{v:.4g}" if isinstance(v, float) else "-" if v is None else str(v)
        return text.replace("|", "\\|")  # a bare | would end the cell
    return head + "".join("| " + " | ".join(fmt(r.get(c)) for c in cols) + " |\n" for r in rows)


def verdict_table(verdicts) -> str:
    rows = [{"claim": v["claim"], "measured": v["measured"], "verdict": f"**{v['verdict']}**",
             "section": link(v["section"])} for v in verdicts]
    return md_table(rows, ["claim", "measured", "verdict", "section"],
                    ["claim of the paper", "what this run measured", "verdict", "section"])


def _sentences(verdicts, section) -> list[str]:
    return [V.Verdict(**v).sentence() + "\n" for v in verdicts if v["section"] == section]


def markdown(rep: dict, figs: dict, out: Path, cfg: rc.ReportConfig) -> str:
    run = rep["run"]
    where = ("the CUDA SIMULATOR on the CPU at reduced sizes (no GPU was used; its timings are not GPU timings)"
             if run["simulator"] else f"the GPU {run['device']}")
    verdicts = rep["verdicts"]
    counts = {k: sum(v["verdict"] == k for v in verdicts) for k in V.VERDICTS}
    s = ["# Validation report: particle-based self-collision detection (Ji & Liu 2011)\n",
         f"**Run:** {run['date']}, commit `{run['commit']}`, configuration `{run['config']}` "
         f"(`validation/report/config.py`), seed {run['seed']}, on {where}; {run['seconds']} s with "
         f"{run['jobs']} worker process(es). Command: `{run['command'].strip()}`. Every number below comes from "
         "this run unless a table or figure names a stored run.\n",
         f"## {S_VERDICTS}\n",
         f"{len(verdicts)} claims: " + ", ".join(f"{counts[k]} {k}" for k in V.VERDICTS if counts[k]) + ". Each "
         "verdict is a small rule over the section's numbers, its thresholds named in `validation/report/verdicts.py`; "
         "'holds in part' says which part does not.\n",
         verdict_table(verdicts)]

    f = rep["fcl"]
    s.append(f"## {S_FCL}\n")
    s.append(f"Every AABB candidate of a random cloud (seed {run['seed']}), plus {f['near_pairs']} pairs built to "
             "pass each other at 2R(1 +- 1e-3), went to FCL (two `fcl.Sphere`, translation, conservative "
             "advancement). FCL stops conservative advancement at a fixed 1e-4 tolerance, so its times are early "
             "by up to about 1e-4 of the step, and it reports a contact exactly at t = 1 as no collision.\n")
    s.append(md_table([f], ["compared", "agree", "misses", "extras", "unexplained", "max_toi_diff"],
                      ["pairs compared", "agree", "FCL hit, we did not", "we hit, FCL did not", "unexplained",
                       "largest toi difference"]))
    if f["explained"]:
        s.append("\nThe differences, each with its reason:\n\n" + md_table(f["explained"], ["query", "kind", "fcl", "ours", "why"]))
    if "fcl" in figs:
        s.append(f"\n![toi differences]({figs['fcl']})\n\n*Figure: time of impact, ours minus FCL's, over the "
                 "pairs both report, in units of FCL's 1e-4 tolerance.*\n")
    s += _sentences(verdicts, S_FCL)

    q = rep["sqrt2_over_4"]
    s.append(f"## {S_SQRT2}\n")
    s.append("The orthogonal worst cases on a grid of spacing L, solved for the smallest R/L at which the particle "
             "spheres meet (bisection on `kernels.detect`, only the colliding elements' own four particles "
             "present):\n")
    s.append(md_table([{"case": "edge-edge (Fig. 9a): grid edges crossing at their midpoints", "R": q["edge_edge"]},
                       {"case": "vertex-face (Fig. 9b): a vertex through a triangle's hypotenuse midpoint",
                        "R": q["vertex_face"]},
                       {"case": "two hypotenuses (length sqrt(2) L) crossing at their midpoints",
                        "R": q["hypotenuse_edge_edge"]}], ["case", "R"], ["worst case", "smallest catching R/L"]))
    s.append(f"\nClaimed: sqrt(2)/4 = {q['claimed']}. In the first two the nearest particles are L/sqrt(2) apart at "
             "the crossing. The third is a case Fig. 9 does not draw: the shorter-diagonal split makes hypotenuses "
             "of length sqrt(2) L, whose own endpoints are L apart when two of them cross, so they need R = L/2; in "
             "a mesh that crossing point is a cell's centre, L/sqrt(2) from the cell's other two corners, so "
             "neighbouring particles can catch it from sqrt(2)/4 on. Section 3 counts both ways on real "
             "cloth.\n")
    s += _sentences(verdicts, S_SQRT2)

    s.append(f"## {S_TRUTH}\n")
    truth, silent = contact_rows(rep["triangle_truth"], lambda r: r["vf_true"] + r["ee_true"] > 0)
    s.append("Scenes run *without* response, so that the cloth really passes through itself; the true vertex-face "
             "(VF) and edge-edge (EE) collisions of every step come from the exact ground truth (ipctk Tight "
             "Inclusion at 1e-8, which `tests/test_triangles.py` checks against all 355 exact answers of the cloth-funnel "
             "queries; this run does not). *Spring-joined*: "
             "collisions between elements some of whose particles a spring joins; the method never reports spring "
             "partners, so it cannot see these by design (tight folds). Of the others, *own* counts those a reported "
             "pair catches between the colliding elements' own particles (Fig. 9's argument), *1-ring* those it "
             "catches between their mesh neighbourhoods (the patches the spheres stand for, where a response "
             "acts). *False alarms*: reported pairs that join the neighbourhoods of no true collision (Fig. 10's "
             "false positives, which the paper treats as collisions on purpose).\n")
    s.append(md_table(truth, ["scene", "n", "steps", "R_over_L", "vf_true", "ee_true", "spring_joined", "far_true",
                              "far_caught_own", "far_caught_patch", "reported", "false_alarms"],
                      ["scene", "n", "steps", "R/L", "true VF", "true EE", "spring-joined", "the others",
                       "caught: own", "caught: 1-ring", "reported pairs", "false alarms"]))
    if silent:
        s.append(f"\nLeft out: {', '.join(silent)} never crossed itself in its steps at this size.\n")
    s.append("\n" + truth_summary(truth) + "\n")
    s += _sentences(verdicts, S_TRUTH)

    s.append(f"## {S_SWEEP}\n")
    sweep, silent = contact_rows(rep["radius_sweep"], V.had_contact)
    rows = [dict(r, band=V.paper_band(r["R_over_L"]).effect) for r in sweep]
    s.append("Scenes simulated *with* response at each R/L. *Penetrations*: true triangle collisions during the "
             "run (the cloth crossing itself although the particles were kept apart); *detected pairs*: what "
             "detection reported over the run (the contact the response handled); *fell through*: particles of "
             "the drape's falling layer that end below the table layer (of *over table* above it). In "
             "`drape-staggered` the falling particles land on the centres of the table's quads, the worst case of "
             "Fig. 9; in `drape` each lands on a particle. *Distortion*: the median height of the falling layer "
             "above the table at the end, over L (the spheres hold layers about 2R apart where real cloth lies at "
             "about 0), and the largest structural strain over the run (springs between two pinned particles left out: "
             "the curtain's rail squeezes those). The paper's distortion is visual; the gap is the "
             "measurable part of it.\n")
    s.append(md_table(rows, ["scene", "n", "steps", "R_over_L", "band", "penetrations", "detected_pairs",
                             "fell_through", "over_table", "layer_gap_over_L", "max_strain",
                             "frozen_after_step_10", "end_overlaps_total"],
                      ["scene", "n", "steps", "R/L", "paper's band", "penetrations", "detected pairs",
                       "fell through", "over table", "layer gap / L", "max strain", "frozen after step 10",
                       "end overlaps"]))
    s.append("\n" + step_guarantees(rep["radius_sweep"]) + "\n")  # every run, with contact or not
    s.append("\n" + twin_agreement(rep["radius_sweep"], "the CUDA simulator" if run["simulator"] else run["device"])
             + "\n")
    notes = [cfg.sweep_left_out] if cfg.sweep_left_out else []
    if silent:
        notes.append(f"{', '.join(silent)} never touched itself in its steps at this size, so it is left out.")
    if notes:
        s.append("\n" + " ".join(notes) + "\n")
    clean = [(sc, V.first_clean_radius(sweep, sc)) for sc in dict.fromkeys(r["scene"] for r in sweep)]
    s.append("\nFree of penetration from: " + "; ".join(
        f"{sc} R/L = {r:.3g}" if r is not None else f"{sc} never, up to R/L = "
        f"{max(x['R_over_L'] for x in sweep if x['scene'] == sc):.3g}" for sc, r in clean)
        + f" (sqrt(2)/4 = {V.CLAIMED:.3f}; the paper's 'good' band starts at 0.3).\n")
    if "sweep" in figs:
        s.append(f"\n![radius sweep]({figs['sweep']})\n\n*Figure: left, penetrations against R/L (response on; "
                 "symmetric log scale, 0 at the bottom); right, the resting gap between the drape's layers against "
                 "R/L, beside 2R/L (black dotted: the spheres touching); grey dotted: Table 1's band edges, dashed: "
                 "sqrt(2)/4.*\n")
    s.append("\n")
    s += _sentences(verdicts, S_SWEEP)
    s += stored_cloth_runs(out)

    s.append(f"## {S_TIMING}\n")
    for k, data in enumerate(rep["timing"]):
        kind = "CPU times, not GPU times" if data["simulator"] else "GPU"
        s.append(f"![timing]({figs[('timing', k)]})\n\n*Figure: detection time per frame against n, {data['device']} "
                 f"({kind}), {data['date']}, source: {data['source']}; Fig. 12's folded sheet, R = 0.4 L. Log-log "
                 "slopes: " + ", ".join(f"{m} {v:.2f}" for m, v in data["slopes"].items()) + ".*\n")
    w = rep["work_per_thread"]
    s.append("Work per thread of the count pass, measured on the kernels (every box overlapping every other, so a "
             "thread's count is the number of pairs it tested):\n")
    s.append(md_table([{"n": r["n"], "pairs": r["pairs"], **{f"{m}_{k}": r[m][k] for m in ("unbalanced", "balanced")
                                                             for k in ("max", "min", "total")}} for r in w],
                      ["n", "pairs", "unbalanced_max", "unbalanced_min", "unbalanced_total", "balanced_max",
                       "balanced_min", "balanced_total"],
                      ["n", "pairs n(n-1)/2", "unbalanced: busiest thread", "idlest", "all tests",
                       "balanced: busiest", "idlest", "all tests"]))
    s.append("\nAll-pairs passes do n(n-1)/2 tests, so once every lane of a GPU is busy their time grows as n^2 "
             "(slope 2); a slope near 1 or below means the chip still has idle lanes, or fixed launch costs "
             "dominate, which is the regime of the paper's 'linear time'.\n\n")
    s += _sentences(verdicts, S_TIMING)
    s += bench_summary()

    r = rep["real_frames"]
    s.append(f"## {S_REAL}\n")
    if "skipped" in r:
        s.append(r["skipped"] + "\n")
    else:
        nq = r["queries"]
        n_true = r["records"][0]["vf_true"] + r["records"][0]["ee_true"]
        s.append(f"Edge lengths run from {r['edge_length_range'][0]:.2g} to {r['edge_length_range'][1]:.2g} (median "
                 f"{r['median_edge_length']:.4g}), so one global R is a compromise. Two ways of choosing R: "
                 "*global*, one R = (R/L) x the median edge length; *local*, each particle's R_i = (R/L) x the mean "
                 "length of its own edges (spheres i, j then touch at R_i + R_j). "
                 f"{r['particles_used']} particles were used ({'the neighbourhood of the queries, for the simulator' if r['particles_used'] < 9450 else 'all of them'}; "
                 f"column radius is the median R). Recall of the {n_true} exact collisions among the "
                 f"{nq['vf']} + {nq['ee']} queries, and how many of the {nq['vf'] + nq['ee'] - n_true} queries that do "
                 "*not* collide were flagged anyway:\n")
        s.append(md_table(r["records"], ["scheme", "R_over_L", "radius", "vf_caught", "vf_true", "ee_caught",
                                         "ee_true", "recall", "flagged_non_colliding_queries"],
                          ["scheme", "R/L", "radius", "VF caught", "VF true", "EE caught", "EE true", "recall",
                           "non-colliding flagged"]))
        s.append("\n" + real_frames_summary(r) + "\n")
    s.append(f"## {S_APPENDIX}\n")
    s += bench_appendix(out)
    return "\n".join(s)


def truth_summary(truth) -> str:
    """Section 3's closing numbers: how recall moves with R/L, per scene."""
    parts = []
    for scene in dict.fromkeys(r["scene"] for r in truth):
        rs = sorted((r for r in truth if r["scene"] == scene), key=lambda r: r["R_over_L"])
        lo, hi = rs[0], rs[-1]
        parts.append(f"*{scene}*: own particles catch {lo['far_caught_own']} of {lo['far_true']} at R/L "
                     f"{lo['R_over_L']:.3g} and {hi['far_caught_own']} at {hi['R_over_L']:.3g}, 1-ring "
                     f"{lo['far_caught_patch']} and {hi['far_caught_patch']}; {lo['spring_joined']} of "
                     f"{lo['vf_true'] + lo['ee_true']} collisions are spring-joined")
    return "Measured: " + "; ".join(parts) + "."


def real_frames_summary(r) -> str:
    recs = r["records"]
    best = {sch: max((x for x in recs if x["scheme"] == sch), key=lambda x: x["recall"]) for sch in ("global", "local")}
    q = r["needed_R_over_local_L_quantiles"]
    n_false = r["queries"]["vf"] + r["queries"]["ee"] - (recs[0]["vf_true"] + recs[0]["ee_true"])
    text = ("**Result:** " + "; ".join(
        f"a {sch} R catches at most {100 * b['recall']:.0f}% of the exact collisions (at R/L = {b['R_over_L']:g}), "
        f"flagging {b['flagged_non_colliding_queries']} of the {n_false} non-colliding queries" for sch, b in best.items())
        + f". Under the local scheme (R_i = R/L times particle i's mean incident edge), half the collisions "
        f"need R/L above {q[0]:.3f}, the hardest {q[2]:.3f}")
    text += (", beyond the paper's R <= L/2" if q[2] > 0.5 else ", within the paper's R <= L/2")
    if r["collisions_joining_only_mesh_neighbours"]:
        text += (f"; {r['collisions_joining_only_mesh_neighbours']} join only mesh neighbours, which the method "
                 "excludes")
    return text + "."


# ---------------------------------------------------------------- the stored cloth runs ----------------------

CLOTH_STEP_TARGET_MS = {24000: 1.0, 1000000: 20.0}  # issue 15's step-time targets, by particle count


def _stored_run_records(folder: Path) -> list[tuple[Path, dict]]:
    """(path, record) of every ``validation.sim.run`` record in ``folder``, either engine."""
    runs = []
    for path in sorted(folder.glob("*_*.json")):
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(rec, dict) and {"scene", "n", "max_strain"} <= rec.keys():
            runs.append((path, rec))
    return runs


def _stored_cloth_runs(folder: Path) -> list[tuple[Path, dict]]:
    """The device runs of ``_stored_run_records`` (``<scene>_<n>_<device>_<sweep>.json``); the simulator's CPU
    times are no step times, and neither are the float64 twin's."""
    return [(p, r) for p, r in _stored_run_records(folder)
            if r.get("engine", "device") == "device" and "step_ms_median" in r and not r.get("simulator")]


def _stored_twin_runs(folder: Path) -> list[tuple[Path, dict]]:
    """The float64 twin's runs of ``_stored_run_records`` (``--engine twin``: ``<scene>_<n>_float64-twin.json``)."""
    from validation.sim.twin import TWIN_ENGINE

    return [(p, r) for p, r in _stored_run_records(folder) if r.get("engine") == TWIN_ENGINE]


def sweep_label(r) -> str:
    """How a stored cloth run swept its strain limits; records from before the tiled sweep carry no "sweep"."""
    if "sweep" not in r:
        return "before the tiled sweep"
    return {"tiled": "tiled", "colours": "a launch a colour"}.get(r["sweep"], str(r["sweep"]))


def counts_guarantees(r) -> bool:
    """Whether a stored cloth run counted its freezes and overlaps (records of 2026-12-13 did not, and kept the
    strain of their last state only)."""
    return {"frozen_after_step_10", "end_overlaps_total"} <= r.keys()


def cloth_run_rows(runs) -> list[dict]:
    rows = []
    for _, r in runs:
        target = CLOTH_STEP_TARGET_MS.get(r["n"])
        rows.append({"scene": r["scene"], "n": r["n"], "method": r.get("method", "-"), "sweep": sweep_label(r),
                     "device": r.get("device", "?"),
                     "date": str(r.get("date", "?"))[:10],
                     "steps": r.get("steps"), "step_ms": r["step_ms_median"],
                     "target": "-" if target is None else f"<= {target:g}",
                     "graph": "yes" if r.get("uses_graph") else "no",
                     # before the counts (2026-12-13) a record kept its last state's strain and all its freezes
                     "max_strain": r["max_strain"] if counts_guarantees(r) else f"{r['max_strain']:.4g} (final state)",
                     "limit": r.get("stretch_limit", f"{DEFAULT_STRETCH_LIMIT:g} (assumed)"),
                     "frozen": r.get("frozen_after_step_10", f"{r['frozen_total']} (all steps)" if "frozen_total" in r
                                     else None),
                     "overlaps": r.get("end_overlaps_total"), "pairs_max": r.get("pairs_max")})
    return rows


def sweep_run_name(r) -> str:
    return f"{r['scene']} at R/L = {r['R_over_L']:.3g}"


def stored_run_name(r) -> str:
    return (f"{r['scene']} of {r['n']} particles on {r.get('device', '?')} ({str(r.get('date', '?'))[:10]}, "
            f"{sweep_label(r)})")


DEFAULT_STRETCH_LIMIT = 0.1  # validation.sim.cloth.Cloth's default: the limit of stored runs that did not record theirs


def twin_agreement(runs, where: str) -> str:
    """One sentence on the sweep's device steps against their float64 twin (``sweep_task``): matched within
    each particle's own rounding tolerance, with the worst particle's share of its tolerance, or the runs that
    did not, by name; the runs too large to check are said."""
    checked = [r for r in runs if r.get("twin_checked_steps")]
    if not checked:
        return ("The device step was not compared with its float64 twin in this run" +
                (f" (runs of more than {rc.TWIN_CHECK_MAX_N} particles are not)." if runs else "."))
    bad = [r for r in checked if r["twin_outside"]]
    steps = sorted({len(r["twin_checked_steps"]) for r in checked})
    what = (f"At {' or '.join(map(str, steps))} steps of each of {len(checked)} runs, the device step ({where}) was "
            "compared with its float64 twin, each particle against its own rounding tolerance "
            "(`validation.sim.twin.step_tolerance`)")
    if bad:
        line = (f"**{what}: it did not match in {len(bad)} of them:** "
                + "; ".join(f"{sweep_run_name(r)} ({r['twin_outside']} particles outside, the worst at "
                            f"{r['twin_worst']:.3g} times its tolerance)" for r in bad) + ".")
    else:
        line = (f"{what}: every particle within it, the worst at {max(r['twin_worst'] for r in checked):.2g} of "
                "its tolerance.")
    if len(checked) < len(runs):
        left = len(runs) - len(checked)
        line += (f" {'One run' if left == 1 else f'{left} runs'} of more than {rc.TWIN_CHECK_MAX_N} particles "
                 f"{'was' if left == 1 else 'were'} not compared.")
    return line


def step_guarantees(runs, name=sweep_run_name) -> str:
    """One sentence on the cloth step's guarantees over the runs (``Cloth.guarantees``: structural strain
    within the scene's limit, no fail-safe freeze after step 10, no end-of-step overlap), naming (``name``) every
    run that broke one.  The sweep's records, and the stored GPU runs of ``validation.sim.run``, whose
    records name the radius differently (hence ``name``) and, from before the step counted its freezes and
    overlaps, lack those counts: such a run is checked on its strain alone (against the default limit where it
    did not record its own), and is said to be unchecked if its strain held."""
    broken, unknown = [], []
    for r in runs:
        counted = counts_guarantees(r)
        limit = r.get("stretch_limit", DEFAULT_STRETCH_LIMIT)
        limit_said = f"{limit:.3g}" if "stretch_limit" in r else f"{limit:.3g} (assumed: the run did not record one)"
        # records from before the counts stored the strain of the run's last state only (run_curtain of 2026-12-13)
        strain_said = "strain" if counted else "final-state strain"
        why = [f"{strain_said} {r['max_strain']:.3g} over its limit {limit_said}"] if r["max_strain"] > limit else []
        if counted:
            why += [f"{r['frozen_after_step_10']} particle-steps frozen after step 10"] if r[
                "frozen_after_step_10"] else []
            why += [f"{r['end_overlaps_total']} end-of-step overlaps"] if r["end_overlaps_total"] else []
        uncounted = ("" if counted else
                     f"; {r['frozen_total']} particle-steps frozen over the whole run, overlaps not counted"
                     if "frozen_total" in r else "; freezes and overlaps not counted")
        if why:
            broken.append(f"{name(r)} ({', '.join(why)}{uncounted})")
        elif not counted:
            unknown.append(r)
    what = ("The cloth step's guarantees (structural strain within the scene's limit, no fail-safe freeze after "
            "step 10, no pair that was apart at a step's start overlapping at its end)")
    checked = len(runs) - len(unknown)
    runs_word = lambda k: "the one run" if k == 1 else f"{k} runs"  # noqa: E731
    if broken:
        line = (f"**{what} broke in {'the one run' if checked == 1 else f'{len(broken)} of the {checked} runs'} "
                f"checked:** " + "; ".join(broken) + ".")
    elif not unknown:
        return f"{what} held in {'the one run' if len(runs) == 1 else f'all {len(runs)} runs'}."
    elif checked:
        line = f"{what} held in {runs_word(checked)} checked."
    else:
        line = f"{what}: none of the runs can be checked."
    if len(unknown) == 1:
        line += " One stored run predates the count of freezes and overlaps: its strain held, the rest is not checked."
    elif unknown:
        line += (f" {len(unknown)} stored runs predate the count of freezes and overlaps: their strain held, the rest "
                 "is not checked.")
    return line


def stored_cloth_runs(out: Path, folder: Path | None = None) -> list[str]:
    """Section 4b: the cloth step's stored GPU runs (``python -m validation.sim.run``, kept in ``folder``,
    figures/ by default), a still and the animation of each run that has them (copied beside the report when
    it is written elsewhere)."""
    runs = _stored_cloth_runs(ROOT / "figures" if folder is None else folder)
    s = ["### The cloth step on a GPU (stored runs of `python -m validation.sim.run`)\n"]
    if not runs:
        return s + ["No cloth run is stored in `figures/`; `python -m validation.sim.run` on a GPU writes one.\n"] + \
            stored_twin_runs(out, folder)
    s.append("Each row is one stored run of the whole step (the sweep's workload): the median time of a step over "
             "the steps after the fifth, the largest structural strain over the run against its limit, particles "
             "the fail-safe froze after step 10, and pairs that were apart at a step's start and overlapped at its "
             "end. Each file keeps the code of its own day, so an older row can predate a fix.\n")
    runs.sort(key=lambda pr: str(pr[1].get("date", "")), reverse=True)  # the newest first
    s.append(md_table(cloth_run_rows(runs), ["scene", "n", "method", "sweep", "device", "date", "steps", "step_ms",
                                             "target", "graph", "max_strain", "limit", "frozen", "overlaps",
                                             "pairs_max"],
                      ["scene", "n", "method", "strain sweeps", "device", "date", "steps", "ms a step (median)",
                       "target ms", "one graph", "max strain", "limit", "frozen after step 10", "end overlaps",
                       "pairs, most in a step"]))
    s.append("\n" + step_guarantees([r for _, r in runs], name=stored_run_name) + "\n")
    s += ["\n" + line + "\n" for line in sweep_ratio_lines([r for _, r in runs])]
    s += _pictures(runs, out)
    return s + stored_twin_runs(out, folder) + ["\n"]


def _pictures(runs, out: Path) -> list[str]:
    """The still and a link to the animation of each run that has them, copied beside the report when it is
    written elsewhere."""
    s = []
    for path, r in runs:
        still, anim = path.with_name(path.stem + "_final.png"), path.with_suffix(".gif")
        for f in (still, anim):
            if f.exists() and out.resolve() != f.parent.resolve():
                shutil.copy(f, out / f.name)
        if still.exists():
            s.append(f"\n![{r['scene']}, {r['n']} particles]({still.name})\n")
        if anim.exists():
            s.append(f"\n*The {r['scene']} of {r['n']} particles on {r.get('device', '?')}, {str(r.get('date'))[:10]}: "
                     f"[the animation]({anim.name}).*\n")
    return s


def twin_run_name(r) -> str:
    return f"{r['scene']} of {r['n']} particles ({r['steps']} steps, R = {r['radius_over_L']:g} L, {str(r['date'])[:10]})"


def stored_twin_runs(out: Path, folder: Path | None = None) -> list[str]:
    """The cloth step of today's code in its float64 twin (``python -m validation.sim.run --engine twin``):
    its guarantees, with its still and animation.  The twin matches the device step particle by particle
    (Section 4), so these are the guarantees a GPU run of the same scene is held to; it has no step time."""
    runs = _stored_twin_runs(ROOT / "figures" if folder is None else folder)
    if not runs:
        return []
    runs.sort(key=lambda pr: str(pr[1].get("date", "")), reverse=True)
    s = ["\n### The same step in its float64 twin on a CPU (`python -m validation.sim.run --engine twin`)\n",
         "The twin reproduces the device step within each particle's own rounding tolerance (Section 4 compares "
         "them), so its strain, freezes and overlaps are what a GPU run of the same scene will be held to; "
         "it has no step time (numpy on a CPU). Each file keeps the code of its own day.\n",
         md_table([{"scene": r["scene"], "n": r["n"], "R": f"{r['radius_over_L']:g} L", "date": str(r["date"])[:10],
                    "steps": r["steps"], "max_strain": r["max_strain"], "limit": r["stretch_limit"],
                    "frozen": r["frozen_after_step_10"], "overlaps": r["end_overlaps_total"],
                    "contact": r.get("steps_with_contact", "-"), "pairs_max": r["pairs_max"]} for _, r in runs],
                  ["scene", "n", "R", "date", "steps", "max_strain", "limit", "frozen", "overlaps", "contact",
                   "pairs_max"],
                  ["scene", "n", "R", "date", "steps", "max strain", "limit", "frozen after step 10", "end overlaps",
                   "steps with contact", "pairs, most in a step"]),
         "\n" + step_guarantees([r for _, r in runs], name=twin_run_name) + "\n"]
    return s + _pictures(runs, out)


# ---------------------------------------------------------------- the stored benchmark ----------------------

def _bench_data():
    path = ROOT / "figures" / "bench.json"
    return json.loads(path.read_text()) if path.exists() else None




def bench_runs_line(runs, device: str, recs=()) -> str:
    """One sentence for a device's stored runs (several runs of one day in one line); the repeats behind the
    medians are the records' own (runs of one device differ), the last run's where no record says."""
    parts = []
    for date in dict.fromkeys(r["date"] for r in runs):
        day = [r for r in runs if r["date"] == date]
        scenes = " and ".join(dict.fromkeys(s for r in day for s in r["scenes"]))
        parts.append(f"{date} ({len(day)} run{'s' if len(day) > 1 else ''}: {scenes} frames)")
    r = runs[-1]
    repeats = sorted({x["repeats"] for x in recs if x.get("repeats")}) or [r["repeats"]]
    medians = (f"medians of {repeats[0]} runs" if len(repeats) == 1 else
               f"medians of {repeats[0]} to {repeats[-1]} runs (each record its own count)")
    return (f"Stored runs on {device}: {'; '.join(parts)}, R = {r['radius_over_L']} L after {r['settle_steps']} "
            f"settling steps, {medians} (source `figures/bench.json`).")


def _skipped_who(item: dict) -> str:
    """The method, or 'peer <name>', of a benchmark record or skipped item."""
    return item.get("method") or "peer " + item.get("peer", "?")


def open_skips(runs, recs) -> list[dict]:
    """The runs' skipped items less those another run measured (a record of the same method or peer, scene
    and n): what is still unmeasured."""
    measured = {(_skipped_who(r), r.get("scene"), r["n"]) for r in recs}
    return [k for run in runs for k in run["skipped"] if (_skipped_who(k), k.get("scene"), k["n"]) not in measured]


def bench_summary_rows(recs) -> list[dict]:
    """One row per frame: the best method and the peers a reader compares it with."""
    rows = []
    for scene in sorted({r["scene"] for r in recs}):
        methods = [r for r in recs if r.get("method") and r["scene"] == scene]
        for n in sorted({r["n"] for r in methods}):
            at = [r for r in methods if r["n"] == n]
            best = min(at, key=lambda r: r["device_ms"])
            peer = lambda name: next((p["device_ms"] for p in recs if p.get("peer") == name and p["n"] == n  # noqa
                                      and p["scene"] == scene and p.get("device_ms")), None)
            eager = next((r["device_ms"] for r in at if r["method"] == "spatial-hash"), None)
            rows.append({"frame": f"{scene} {n}", "candidates": at[0]["candidates"], "best": f"`{best['method']}`",
                         "best_ms": best["device_ms"], "eager": eager, "warp": peer("warp"), "cupy": peer("cupy")})
    return rows


def one_line_reason(why: str, width: int = 200) -> str:
    """A stored reason as one line of Markdown: terminal colour codes out, the first line of a traceback's
    message, at most ``width`` characters (a compiler error runs to pages)."""
    import re

    plain = re.sub(r"\x1b\[[0-9;]*m", "", str(why)).strip()
    first = plain.splitlines()[0] if plain else "?"
    return first if len(first) <= width else first[: width - 3] + "..."


def skip_lines(skipped) -> list[str]:
    """Each distinct reason once, with how many items it hit and which."""
    groups: dict[str, dict[str, list]] = {}
    for k in skipped:
        who = _skipped_who(k)
        groups.setdefault(one_line_reason(k["why"]), {}).setdefault(who, []).append(k["n"])
    lines = []
    for why, items in sorted(groups.items(), key=lambda kv: -sum(len(v) for v in kv[1].values())):
        hit = sum(len(v) for v in items.values())
        lines.append(f"- {why}: {hit} item{'s' if hit > 1 else ''} ("
                     + "; ".join(f"{who} at n = {', '.join(map(str, sorted(ns)))}" for who, ns in items.items()) + ")")
    return lines


def bench_summary() -> list[str]:
    """Section 5b: a short table per device of the stored GPU benchmark; its full tables are in the appendix."""
    data = _bench_data()
    s = ["### Beyond the paper: the benchmark (`python -m validation.bench`)\n"]
    if data is None:
        return s + ["No GPU benchmark is stored (`figures/bench.json`); run `python -m validation.bench` on a GPU.\n"]
    for device in dict.fromkeys(r["device"] for r in data["runs"]):
        runs = [r for r in data["runs"] if r["device"] == device]
        recs = [r for r in data["records"] if r["device"] == device]
        s.append(bench_runs_line(runs, device, recs) + " Times are device_ms: inputs on the GPU, results left "
                 "there.\n")
        s.append(md_table(bench_summary_rows(recs), ["frame", "candidates", "best", "best_ms", "eager", "warp", "cupy"],
                          ["frame, n", "candidates", "fastest", "its ms", "eager `spatial-hash` ms",
                           "Warp `HashGrid` ms", "CuPy brute force ms"]))
        fractions = [r for r in recs if r.get("roofline_fraction")]
        lines = []
        if fractions:
            top = max(fractions, key=lambda r: r["roofline_fraction"])
            lines.append(f"the all-pairs count passes reach at most {100 * top['roofline_fraction']:.0f}% of the "
                         f"measured AABB-test roofline (`{top['method']}`, {top['scene']} n = {top['n']})")
        if "launch_cost" in runs[-1]:
            lc = runs[-1]["launch_cost"]
            lines.append(f"one launch from Python costs {lc['1_arg_us']:.0f} us with one array argument, "
                         f"{lc['12_args_us']:.0f} us with twelve")
        skipped = open_skips(runs, recs)
        if skipped:
            lines.append(f"{len(skipped)} measurements were skipped and not taken in another run, for "
                         f"{len(skip_lines(skipped))} reasons ([appendix]({anchor(S_APPENDIX)}))")
        if lines:
            s.append("\nOn " + device + ": " + "; ".join(lines) + ".\n")
    return s


def bench_appendix(out: Path) -> list[str]:
    from validation.bench import benchmark as bench

    data = _bench_data()
    if data is None:
        return ["No stored benchmark.\n"]
    s = []
    for device in dict.fromkeys(r["device"] for r in data["runs"]):
        runs = [r for r in data["runs"] if r["device"] == device]
        png = ROOT / "figures" / f"bench_{cli.device_slug(device)}.png"
        s.append(f"### {device}\n")
        s.append(bench.summary(data, device) + "\n")
        if png.exists():
            if out.resolve() != png.parent.resolve():
                shutil.copy(png, out / png.name)
            s.append(f"\n![benchmark on {device}]({png.name})\n\n*Figure: left, time per frame against n on {device} "
                     "(device_ms; dashed: peers); right, the stages at the size nearest 24K (CUDA-event medians).*\n")
        s.append(bench.table([r for r in data["records"] if r["device"] == device]) + "\n")
        skipped = open_skips(runs, [r for r in data["records"] if r["device"] == device])
        if skipped:
            s.append("\nSkipped and not measured in another run, each reason once:\n\n"
                     + "\n".join(skip_lines(skipped)) + "\n")
    return s


if __name__ == "__main__":
    main()
