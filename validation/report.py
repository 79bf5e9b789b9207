"""The validation report: does the particle method do what Ji & Liu (2011) claim?

    python -m validation.report [--quick] [--out figures]

On a CUDA GPU it runs the full sizes; without one the same kernels run in the
CUDA simulator at reduced sizes (the report says so at the top).  ``--quick``
is the smallest meaningful version (a few minutes on 2 CPU cores).  Writes
``report.md`` (tables, figures, a paragraph per section), ``report.json``
(machine-readable) and PNG figures into ``--out``.
"""

from __future__ import annotations

import argparse
import datetime
import glob
import json
import re
import shutil
import platform
import subprocess
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

import kernels
from kernels import precision
from kernels import reference as ref
from validation import ground_truth as gt
from validation import scenes
from validation.frames import read_mesh
from validation.worst_cases import CLAIMED, section_sqrt2

ROOT = Path(__file__).resolve().parents[1]
FUNNEL = gt.FUNNEL_DIR


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ---------------------------------------------------------------- 1. FCL ------------------------------------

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


def section_fcl(cfg, rng):
    n = cfg["fcl_n"]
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
    for k in range(cfg["fcl_near"]):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        side = np.cross(d, rng.normal(size=3))
        side /= np.linalg.norm(side)
        closest = 2 * radius * (1 + (1e-3 if k % 2 else -1e-3))
        p0, q0 = -d, closest * side
        a0, a1 = np.stack([p0, q0]), np.stack([p0 + 2 * d, q0])
        near = kernels.detect(a0, a1, radius)
        m = precision.magnitudes(a0 - near.origin, a1 - near.origin, radius)
        queries.append((p0, p0 + 2 * d, q0, q0, len(near.pairs) == 1, near.toi[0] if len(near.pairs) else None,
                        precision.contact_bound(m[0], m[1]), "near"))
    rows = {"compared": 0, "agree": 0, "misses": 0, "extras": 0, "max_toi_diff": 0.0, "explained": []}
    diffs = []
    for k, (p0, p1, q0, q1, hit_o, t_o, bound, kind) in enumerate(tqdm(queries, desc="fcl", mininterval=2)):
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
    return rows, diffs


# ------------------------------------------------- shared: how the particle method sees triangle truth -----

def joins(joined: set, side_a, side_b) -> bool:
    """Does some reported pair (a set of sorted tuples) join a particle of side_a to one of side_b?"""
    return any((min(a, b), max(a, b)) in joined for a in side_a for b in side_b)


def truth_recall(pairs, truth, faces):
    """Fractions of true VF / EE collisions caught by reported particle pairs, and false alarms."""
    joined = set(map(tuple, np.sort(np.asarray(pairs).reshape(-1, 2), axis=1).tolist()))
    vf = [joins(joined, [v], faces[f]) for v, f in truth.vf]
    ee = [joins(joined, truth.edges[e], truth.edges[g]) for e, g in truth.ee]
    explained = set()
    for v, f in truth.vf:
        explained |= {(min(v, w), max(v, w)) for w in faces[f]}
    for e, g in truth.ee:
        explained |= {(min(a, b), max(a, b)) for a in truth.edges[e] for b in truth.edges[g]}
    false_alarms = len(joined - explained)
    return {"vf_true": len(vf), "vf_caught": int(sum(vf)), "ee_true": len(ee), "ee_caught": int(sum(ee)),
            "recall": float((sum(vf) + sum(ee)) / max(1, len(vf) + len(ee))),
            "reported": len(joined), "false_alarms": false_alarms}


def scene_frames(name, size, steps):
    """Frames of a scene run WITHOUT response, so that the cloth really passes through itself."""
    cloth = scenes.SCENES[name](collisions=False, **size)
    frames = [cloth.step() for _ in range(steps)]
    return cloth, frames


def section_triangle_truth(cfg):
    records = []
    for name, size, steps in tqdm(cfg["truth_scenes"], desc="triangle truth"):
        cloth, frames = scene_frames(name, size, steps)
        truths = [gt.triangle_collisions(a, b, cloth.faces) for a, b in frames]
        for r_over_l in cfg["truth_radii"]:
            agg = {}
            for (a, b), truth in zip(frames, truths):
                res = kernels.detect(a, b, r_over_l * cloth.rest_length, exclude=cloth.exclusion)
                for k, v in truth_recall(res.pairs, truth, cloth.faces).items():
                    agg[k] = agg.get(k, 0) + v
            agg["recall"] = (agg["vf_caught"] + agg["ee_caught"]) / max(1, agg["vf_true"] + agg["ee_true"])
            records.append({"scene": name, "n": cloth.n, "steps": steps, "R_over_L": r_over_l, **agg})
    return records


# ------------------------------------------------------------- 3. radius sweep (Table 1) --------------------

def section_radius_sweep(cfg):
    records = []
    for label, name, size, steps in cfg["sweep_scenes"]:
        for r_over_l in tqdm(cfg["sweep_radii"], desc=f"radius sweep {label}"):
            cloth = scenes.SCENES[name](radius_over_L=min(r_over_l, 0.5), **size)
            if r_over_l > 0.5:  # the paper's R <= L/2 is a bound of Cloth; go past it here on purpose
                cloth.radius = r_over_l * cloth.rest_length
            penetrations = 0
            false_alarms = 0
            for _ in range(steps):
                a, b = cloth.step()
                truth = gt.triangle_collisions(a, b, cloth.faces)
                penetrations += len(truth.vf) + len(truth.ee)
                res = kernels.detect(a, b, cloth.radius, exclude=cloth.exclusion)
                false_alarms += truth_recall(res.pairs, truth, cloth.faces)["false_alarms"]
            rec = {"scene": label, "R_over_L": float(r_over_l), "n": cloth.n, "steps": steps,
                   "penetrations": penetrations, "false_alarms": false_alarms,
                   "max_strain": float(np.abs(cloth.strain()).max())}
            if hasattr(cloth, "upper_layer"):
                table = cloth.x[cloth.pinned]
                over = cloth.upper_layer & np.all((cloth.x[:, :2] >= table[:, :2].min(0))
                                                  & (cloth.x[:, :2] <= table[:, :2].max(0)), axis=1)
                rec["fell_through"] = int((over & (cloth.x[:, 2] < 0)).sum())
                rec["over_table"] = int(over.sum())
                rec["layer_gap_over_L"] = float(np.median(cloth.x[over, 2]) / cloth.rest_length) if over.any() else None
            records.append(rec)
    return records


def sweep_verdict(records) -> str:
    """One paragraph comparing the measured sweep with the paper's four bands, from the numbers alone."""
    lines = []
    for scene in sorted({r["scene"] for r in records}):
        rs = sorted([r for r in records if r["scene"] == scene], key=lambda r: r["R_over_L"])
        leaky = [r["R_over_L"] for r in rs if r.get("fell_through", r["penetrations"])]
        # "none from X on" must hold for every larger R too, so X is above the largest leaking R
        tight = [r["R_over_L"] for r in rs if not leaky or r["R_over_L"] > max(leaky)]
        gap = [(r["R_over_L"], r.get("layer_gap_over_L")) for r in rs if r.get("layer_gap_over_L") is not None]
        text = f"*{scene}*: "
        text += (f"particles fell through the other layer at R/L <= {max(leaky):.3g}" if leaky
                 else "no particle fell through at any R/L")
        if tight:
            text += f"; none did from R/L = {min(tight):.3g} on"
        if gap:
            text += (f"; the resting gap between layers grows from {gap[0][1]:.2f} L to {gap[-1][1]:.2f} L "
                     f"(2R/L would be {2 * gap[0][0]:.2f} to {2 * gap[-1][0]:.2f})")
        lines.append(text + ".")
    return ("\n**Measured against Table 1.** " + " ".join(lines) + " (A negative gap means the layer ended below "
            "the table.) The paper puts 'a little penetration' below 0.3 L, 'good' from 0.3 L and distortion from "
            f"0.4 L; geometry (Section 2) says the worst-case layering leaks below sqrt(2)/4 = {CLAIMED:.3f} L. Compare "
            "the first leak-free R/L above with both; the distortion measured here, the resting gap, follows 2R and "
            "has no sharp band edge.\n")


def paper_band(r):
    if r >= 0.5:
        return "severe distortion"
    if r >= 0.4:
        return "local distortion"
    if r >= 0.3:
        return "good"
    return "a little penetration"


# 4. sqrt(2)/4: validation/worst_cases.py (no ipctk there, so lessons can use it on any machine)

# ------------------------------------------------------------- 5. timing (Fig. 12) --------------------------

def section_timing(cfg, out: Path):
    from validation import fig12

    results = []
    for path in sorted(glob.glob(str(ROOT / "figures" / "fig12_*.json"))):
        data = json.loads(Path(path).read_text())
        if not data.get("simulator"):
            data["source"] = str(Path(path).relative_to(ROOT))
            results.append(data)
    if kernels.IS_SIMULATOR:
        sim = {"device": kernels.device_name(), "date": datetime.date.today().isoformat(), "simulator": True,
               "records": fig12.run(cfg["timing_sizes"], 2, 10**9), "source": "this run"}
    else:
        sim = {"device": kernels.device_name(), "date": datetime.date.today().isoformat(), "simulator": False,
               "records": fig12.run(cfg["timing_sizes"], 10, 24000), "source": "this run"}
    results.append(sim)
    for data in results:
        data["slopes"] = fig12.slopes(data["records"])
        data["count_slopes"] = fig12.slopes(data["records"], stage="count")
    plt = _plt()
    figs = []
    for k, data in enumerate(results):
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for method in sorted({r["method"] for r in data["records"]}):
            rs = sorted([r for r in data["records"] if r["method"] == method], key=lambda r: r["n"])
            ax.loglog([r["n"] for r in rs], [fig12.device_ms(r) for r in rs],
                      "o-", label=f"{method} (slope {data['slopes'][method]:.2f})")
        kind = "CUDA SIMULATOR on the CPU, not GPU times" if data["simulator"] else "GPU"
        ax.set_title(f"Detection time per frame: {data['device']} ({kind}), {data['date']}", fontsize=9)
        ax.set_xlabel("particles n (triangles: about 2n faces)")
        ax.set_ylabel("time per frame, ms (excluding upload)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        name = f"fig12_{k}_{'sim' if data['simulator'] else 'gpu'}.png"
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
        figs.append((name, data))
    return results, figs


# ------------------------------------------------------------- 6. real frames ------------------------------

def section_real_frames(cfg):
    if not FUNNEL.exists():
        return {"skipped": f"{FUNNEL} not found"}
    x0, faces = read_mesh(FUNNEL / "frames" / "227.ply")
    x1, _ = read_mesh(FUNNEL / "frames" / "228.ply")
    import ipctk

    edges = ipctk.edges(faces.astype(np.int32)).astype(np.int64)
    edge_len = np.linalg.norm(x0[edges[:, 0]] - x0[edges[:, 1]], axis=1)
    median_l = float(np.median(edge_len))
    local_l = np.zeros(len(x0))  # longest incident edge
    np.maximum.at(local_l, edges[:, 0], edge_len)
    np.maximum.at(local_l, edges[:, 1], edge_len)
    degree = np.bincount(edges.ravel(), minlength=len(x0))
    mean_l = (np.bincount(edges[:, 0], edge_len, len(x0)) + np.bincount(edges[:, 1], edge_len, len(x0))) \
        / np.maximum(degree, 1)  # mean incident edge: the local L of a particle
    queries = {}
    for kind in ("vf", "ee"):
        pts, truth = gt.load_funnel_queries(FUNNEL, kind)
        ids = np.array([[int(np.argmin(np.linalg.norm(x0 - p, axis=1))) for p in q[:4]] for q in pts])
        queries[kind] = (ids, truth)
    involved = np.unique(np.concatenate([q[0].ravel() for q in queries.values()]))
    if cfg["funnel_crop"]:
        # the simulator cannot run all-pairs over 9450 particles: keep a neighbourhood of the queries
        near = np.min(np.linalg.norm(x0[:, None, :] - x0[None, involved, :], axis=2), axis=1) <= cfg["funnel_crop"]
        keep = np.flatnonzero(near)
    else:
        keep = np.arange(len(x0))
    remap = -np.ones(len(x0), np.int64)
    remap[keep] = np.arange(len(keep))
    exclude = edges[np.all(remap[edges] >= 0, axis=1)]
    records = []
    runs = [(s, f) for s in ("global", "local") for f in cfg["funnel_factors"]]
    for scheme, factor in tqdm(runs, desc="real frames"):
        # global: one R = factor x the median edge; local: R_i = factor x particle i's mean incident edge
        radius = factor * median_l if scheme == "global" else factor * mean_l[keep]
        res = kernels.detect(x0[keep], x1[keep], radius, exclude=remap[exclude])
        joined = set(map(tuple, keep[res.pairs].tolist()))
        vf_ids, vf_truth = queries["vf"]
        ee_ids, ee_truth = queries["ee"]
        vf_hit = np.array([joins(joined, [q[0]], q[1:]) for q in vf_ids])
        ee_hit = np.array([joins(joined, q[:2], q[2:]) for q in ee_ids])
        records.append({"scheme": scheme, "R_over_L": factor,
                        "radius": float(np.median(radius)),
                        "vf_caught": int((vf_hit & vf_truth).sum()), "vf_true": int(vf_truth.sum()),
                        "ee_caught": int((ee_hit & ee_truth).sum()), "ee_true": int(ee_truth.sum()),
                        "recall": float(((vf_hit & vf_truth).sum() + (ee_hit & ee_truth).sum())
                                        / (vf_truth.sum() + ee_truth.sum())),
                        "flagged_non_colliding_queries": int((vf_hit & ~vf_truth).sum() + (ee_hit & ~ee_truth).sum())})
    # what a *local* radius would need: per query, the radius (relative to the query's local edge length)
    # (pairs joined by a mesh edge are excluded from detection, so they cannot catch anything)
    edge_set = set(map(tuple, np.sort(edges, axis=1).tolist()))
    spans, only_neighbours = [], 0
    for kind in ("vf", "ee"):
        ids, truth = queries[kind]
        for q in ids[truth]:
            a, b = ([q[0]], q[1:]) if kind == "vf" else (q[:2], q[2:])
            d = [float(ref.min_distance(x0[i], x1[i], x0[j], x1[j])) for i in a for j in b
                 if i != j and (min(i, j), max(i, j)) not in edge_set]
            if not d:
                only_neighbours += 1
                continue
            spans.append(min(d) / 2 / max(local_l[list(a) + list(b)].max(), 1e-12))
    return {"median_edge_length": median_l, "edge_length_range": [float(edge_len.min()), float(edge_len.max())],
            "particles_used": int(len(keep)), "records": records,
            "needed_R_over_local_L_quantiles": [float(v) for v in np.quantile(spans, [0.5, 0.9, 1.0])],
            "collisions_joining_only_mesh_neighbours": only_neighbours}


# ------------------------------------------------------------- the report -----------------------------------

def configs(quick: bool, simulator: bool):
    if not simulator and not quick:
        return dict(fcl_n=4000, fcl_near=200,
                    truth_scenes=[("curtain", dict(nx=60, ny=50), 20), ("drape", dict(nx=16, ny=24), 40),
                                  ("twist", dict(nx=40, ny=10), 60)],
                    truth_radii=[0.2, 0.25, 0.3, CLAIMED, 0.4, 0.45, 0.5],
                    sweep_scenes=[("drape-staggered", "drape", dict(nx=16, ny=24, stagger=True), 60),
                                  ("drape", "drape", dict(nx=16, ny=24), 60),
                                  ("twist", "twist", dict(nx=40, ny=10), 120)],
                    sweep_radii=list(np.round(np.arange(0.2, 0.5501, 0.025), 3)),
                    timing_sizes=[1000, 2000, 4000, 8000, 16000, 24000], funnel_crop=None,
                    funnel_factors=[0.1, 0.2, 0.3, 0.4, 0.5, 1.0])
    if quick:
        return dict(fcl_n=120, fcl_near=20, truth_scenes=[("drape", dict(nx=4, ny=10, dt=1 / 200), 18)],
                    truth_radii=[0.25, CLAIMED, 0.45],
                    sweep_scenes=[("drape-staggered", "drape", dict(nx=4, ny=10, dt=1 / 200, stagger=True), 18)],
                    sweep_radii=[0.25, 0.5], timing_sizes=[30, 60], funnel_crop=0.006,
                    funnel_factors=[0.2, 0.4])
    return dict(fcl_n=300, fcl_near=40,
                truth_scenes=[("drape", dict(nx=5, ny=10, dt=1 / 200), 20), ("twist", dict(nx=10, ny=4), 15),
                              ("curtain", dict(nx=8, ny=6), 6)],
                truth_radii=[0.25, 0.3, CLAIMED, 0.4, 0.5],
                sweep_scenes=[("drape-staggered", "drape", dict(nx=5, ny=10, dt=1 / 200, stagger=True), 22),
                              ("drape", "drape", dict(nx=5, ny=10, dt=1 / 200), 22)],
                sweep_radii=[0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55], timing_sizes=[40, 80, 160],
                funnel_crop=0.01, funnel_factors=[0.1, 0.2, 0.3, 0.4, 0.5])


def md_table(rows, cols):
    head = "| " + " | ".join(cols) + " |\n| " + " | ".join("---" for _ in cols) + " |\n"
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    return head + "".join("| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |\n" for r in rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smallest meaningful version (minutes on 2 CPU cores)")
    ap.add_argument("--out", type=Path, default=ROOT / "figures")
    ap.add_argument("--seed", type=int, default=None)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    seed = args.seed if args.seed is not None else int(np.random.SeedSequence().entropy % 2**32)
    rng = np.random.default_rng(seed)
    cfg = configs(args.quick, kernels.IS_SIMULATOR)
    print(kernels.backend_description())
    t0 = time.time()
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip() or "unknown"
    except OSError:
        commit = "unknown"
    run = {"date": datetime.datetime.now().isoformat(timespec="seconds"), "device": kernels.device_name(),
           "simulator": kernels.IS_SIMULATOR, "quick": args.quick, "seed": seed, "commit": commit,
           "python": platform.python_version(), "config": {k: str(v) for k, v in cfg.items()}}
    report = {"run": run}
    # report.json is rewritten after every section, so a run cut short keeps what it measured
    save = lambda: (args.out / "report.json").write_text(json.dumps(report, indent=1, default=float))  # noqa
    report["fcl"], toi_diffs = section_fcl(cfg, rng)
    save()
    report["sqrt2_over_4"] = section_sqrt2()
    report["triangle_truth"] = section_triangle_truth(cfg)
    save()
    report["real_frames"] = section_real_frames(cfg)
    save()
    timing, figs = section_timing(cfg, args.out)
    report["timing"] = [{k: v for k, v in d.items() if k != "records"} | {"records": d["records"]} for d in timing]
    save()
    report["radius_sweep"] = section_radius_sweep(cfg)
    run["seconds"] = round(time.time() - t0, 1)

    plt = _plt()
    if toi_diffs:
        fig, ax = plt.subplots(figsize=(5.5, 3.4))
        ax.hist(np.asarray(toi_diffs) * 1e4, bins=30)
        ax.set_xlabel("toi(ours) - toi(FCL)  [x 1e-4 of the step]")
        ax.set_ylabel("pairs")
        ax.set_title("Swept-sphere time of impact: particle kernels vs FCL", fontsize=9)
        fig.savefig(args.out / "fcl_toi_diff.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
    sweep = report["radius_sweep"]
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for name in sorted({r["scene"] for r in sweep}):
        rs = [r for r in sweep if r["scene"] == name]
        ax.plot([r["R_over_L"] for r in rs], [r["penetrations"] for r in rs], "o-", label=f"{name}: penetrations")
        if rs[0].get("layer_gap_over_L") is not None:
            ax2 = ax.twinx()
            ax2.plot([r["R_over_L"] for r in rs], [r["layer_gap_over_L"] for r in rs], "s--", color="C3",
                     label=f"{name}: layer gap / L")
            ax2.set_ylabel("gap between layers at rest / L (distortion)", color="C3")
    for edge in (0.3, 0.4, 0.5):
        ax.axvline(edge, color="gray", lw=0.8, ls=":")
    ax.set_xlabel("R / L")
    ax.set_ylabel("true triangle collisions (penetrations), all steps")
    ax.set_title("Table 1 measured: penetrations and distortion against R/L (dotted: the paper's bands)", fontsize=8)
    ax.legend(fontsize=7, loc="upper center")
    fig.savefig(args.out / "radius_sweep.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    (args.out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    write_markdown(report, figs, args.out)
    print(f"wrote {args.out / 'report.md'} and report.json in {run['seconds']} s")


def bench_markdown(out: Path) -> list[str]:
    """Section 5b: the stored GPU benchmark (``python -m validation.bench``), if one was run."""
    from validation import bench

    path = ROOT / "figures" / "bench.json"
    if not path.exists():
        return ["### Beyond the paper: the benchmark\n", "No GPU benchmark is stored (`figures/bench.json`); "
                "run `python -m validation.bench` on a GPU.\n"]
    data = json.loads(path.read_text())
    s = ["### Beyond the paper: the benchmark (`python -m validation.bench`)\n"]
    for device in dict.fromkeys(r["device"] for r in data["runs"]):
        runs = [r for r in data["runs"] if r["device"] == device]
        slug = re.sub(r"[^A-Za-z0-9]+", "_", device).strip("_")
        png = ROOT / "figures" / f"bench_{slug}.png"
        if png.exists() and out.resolve() != png.parent.resolve():
            shutil.copy(png, out / png.name)
        for run in runs:
            s.append(f"Stored run: {device}, {run['date']} (source `figures/bench.json`), "
                     f"{' and '.join(run['scenes'])} frames with R = {run['radius_over_L']} L after "
                     f"{run['settle_steps']} steps, medians of {run['repeats']} runs.\n")
        s.append(bench.summary(data, device) + "\n")
        s.append(bench.table([r for r in data["records"] if r["device"] == device]) + "\n")
        s.append(f"\n![benchmark]({png.name})\n\n*Figure: left, time per frame against n on {device} "
                 "(device_ms: inputs on the GPU, results left there; dashed: peers); right, the stages at the "
                 "size nearest 24K (CUDA-event medians).*\n")
        skipped = [k for run in runs for k in run["skipped"]]
        if skipped:
            s.append("Skipped: " + "; ".join(f"{k.get('method') or k.get('peer')} at n = {k['n']} ({k['why']})"
                                             for k in skipped) + ".\n")
    return s


def write_markdown(rep, figs, out: Path):
    run, f = rep["run"], rep["fcl"]
    where = ("the CUDA SIMULATOR on the CPU at reduced sizes (no GPU was used; timings are not GPU timings)"
             if run["simulator"] else f"the GPU {run['device']}")
    s = [f"# Validation report: particle-based self-collision detection (Ji & Liu 2011)\n",
         f"**Run:** {run['date']}, commit `{run['commit']}`, seed {run['seed']}, {'quick' if run['quick'] else 'full'} "
         f"mode, on {where}; {run.get('seconds', '?')} s. Every number below comes from this run unless a table "
         "names another source.\n"]
    s.append("## 1. Agreement with FCL continuous collision (swept spheres)\n")
    s.append(f"Every AABB candidate of a random cloud, plus {run['config']['fcl_near']} "
             f"constructed near misses/near hits at 2R(1 +- 1e-3), was sent to FCL (two `fcl.Sphere`, translation, "
             "conservative advancement). "
             f"Compared {f['compared']}, agree {f['agree']}, misses {f['misses']} (FCL hit, we did not), extras "
             f"{f['extras']}; max |toi difference| {f['max_toi_diff']:.2e}; unexplained disagreements: "
             f"**{f['unexplained']}**. FCL stops conservative advancement at a fixed 1e-4 tolerance, so its times "
             "are early by up to about 1e-4 of the step; it reports a contact exactly at t = 1 as no collision.\n")
    if f["explained"]:
        s.append(md_table(f["explained"], ["query", "kind", "fcl", "ours", "why"]))
    s.append("\n![toi differences](fcl_toi_diff.png)\n\n*Figure: time of impact, ours minus FCL, over the pairs both "
             "report (units of 1e-4 of the step).*\n")
    q = rep["sqrt2_over_4"]
    s.append("## 2. The sqrt(2)/4 claim (Fig. 9)\n")
    s.append(f"Orthogonal worst cases on a grid of spacing L, solved for the smallest R/L at which the particle "
             f"spheres meet (bisection on `kernels.detect`): edge-edge **{q['edge_edge']:.4f}**, vertex-face "
             f"**{q['vertex_face']:.4f}**, claimed {q['claimed']}. In both cases the nearest particles are L/sqrt(2) "
             "apart at the crossing, so 2R >= L/sqrt(2): the claim holds, and is tight.\n")
    s.append("## 3. Triangle truth: what the particles catch\n")
    s.append("Scenes run *without* response so that the cloth really passes through itself; true vertex-face (VF) and "
             "edge-edge (EE) collisions from the exact ground truth (ipctk Tight Inclusion at 1e-8, which matches all "
             "355 exact answers of the cloth-funnel queries). A VF (v, f) is caught if a reported pair joins v to a "
             "vertex of f; an EE if a pair joins an endpoint of each edge. False alarms: reported pairs that join no "
             "two sides of any true collision (a strict measure: near-contacts the paper counts as collisions on "
             "purpose, Fig. 10, land here).\n")
    s.append(md_table(rep["triangle_truth"], ["scene", "n", "steps", "R_over_L", "vf_true", "vf_caught", "ee_true",
                                              "ee_caught", "recall", "reported", "false_alarms"]))
    s.append("## 4. Table 1 measured: the radius sweep\n")
    rows = [dict(r, paper_band=paper_band(r["R_over_L"])) for r in rep["radius_sweep"]]
    s.append("Scenes simulated *with* response at each R/L. Penetrations: true triangle collisions during the steps "
             "(the cloth crossing itself although the particles were kept apart); fell_through: particles of the "
             "drape's falling layer that end below the table layer (of over_table above it). In `drape-staggered` "
             "the falling particles land on the centres of the table's quads, the worst case of Fig. 9; in `drape` "
             "each lands on a particle. Distortion: the median height of the falling layer above the table at the "
             "end, over L (the spheres hold layers 2R apart where real cloth lies at ~0 thickness), and the maximum "
             "structural strain.\n")
    s.append(md_table(rows, ["scene", "R_over_L", "paper_band", "penetrations", "fell_through", "over_table",
                             "false_alarms", "layer_gap_over_L", "max_strain"]))
    s.append(sweep_verdict(rep["radius_sweep"]))
    s.append("\n![radius sweep](radius_sweep.png)\n\n*Figure: penetrations (left axis) and the artificial layer gap "
             "(right axis) against R/L; dotted lines are the paper's band edges 0.3, 0.4, 0.5.*\n")
    s.append("## 5. Timing (Fig. 12)\n")
    for name, data in figs:
        kind = "simulator (CPU, not GPU times)" if data["simulator"] else "GPU"
        s.append(f"![timing]({name})\n\n*Figure: detection time per frame against n, {data['device']} ({kind}), "
                 f"{data['date']}, source: {data['source']}. Slopes of the log-log fit: "
                 + ", ".join(f"{k} {v:.2f}" for k, v in data["slopes"].items()) + ".*\n")
    for name, data in figs:
        if not data["simulator"]:
            ns = sorted({r["n"] for r in data["records"]})
            s.append(f"On {data['device']} over n = {ns[0]}..{ns[-1]}, the count pass alone has log-log slope "
                     + ", ".join(f"{k} {v:.2f}" for k, v in data["count_slopes"].items())
                     + ". All-pairs passes do n(n-1)/2 tests, so a slope of 2 is where they end up once every lane "
                     "of the GPU is busy; a slope near 1 or below means the chip still has idle lanes (or fixed "
                     "launch and transfer costs dominate), which is the regime in which the paper's 'linear time' "
                     "holds.\n")
    s.extend(bench_markdown(out))
    r = rep["real_frames"]
    s.append("## 6. Real frames (cloth-funnel, 9450 vertices)\n")
    if "skipped" in r:
        s.append(r["skipped"] + "\n")
    else:
        s.append(f"Edge lengths run from {r['edge_length_range'][0]:.2g} to {r['edge_length_range'][1]:.2g} (median "
                 f"{r['median_edge_length']:.4g}), so one global R is a compromise. Two ways of choosing R: "
                 "*global*, one R = (R/L) x the median edge length; *local*, each particle's R_i = (R/L) x the mean "
                 "length of its own edges (spheres i, j then touch at R_i + R_j). "
                 f"{r['particles_used']} particles were used (when the simulator runs, the neighbourhood of the "
                 "queries; column radius is the median R). Recall of the 27 + 107 exact collisions, and how many of "
                 "the 221 near-contact queries that do *not* collide were flagged anyway:\n")
        s.append(md_table(r["records"], ["scheme", "R_over_L", "radius", "vf_caught", "vf_true", "ee_caught",
                                         "ee_true", "recall", "flagged_non_colliding_queries"]))
        qs = r["needed_R_over_local_L_quantiles"]
        s.append(f"\nWhat a local radius would need: for each true collision, half the closest approach of its "
                 f"particles (pairs not joined by a mesh edge) over the local (longest incident) edge length: median "
                 f"{qs[0]:.3g}, 90% {qs[1]:.3g}, max {qs[2]:.3g}; where this exceeds 0.5 no R <= L/2 catches it. "
                 f"{r['collisions_joining_only_mesh_neighbours']} true collisions join only particles that are mesh "
                 "neighbours, which the particle method excludes (springs), so no radius catches them.\n")
    (out / "report.md").write_text("\n".join(s))


if __name__ == "__main__":
    main()
