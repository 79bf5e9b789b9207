"""The report's measurements: each a module-level function of plain arguments, so that a worker process can
run it (``validation.report.pool`` builds and runs them; ``collect`` there turns their results into the
report's numbers).

``tick(k)`` reports k units of progress (None in a worker process, where only the finished task is counted).
Each task imports what it measures with (the kernels, the scenes, the ground truth's ipctk, FCL, the Fig. 12
sweep) in its body: a worker process imports this module to find its task, and needs only that task's.
"""

from __future__ import annotations

import numpy as np

from validation.report import config as rc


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


def collision_sides(truth, faces) -> list:
    """Each true collision as the two sides' particles: (vertex, face) and (edge, edge)."""
    return [([int(v)], faces[f].tolist()) for v, f in truth.vf] + [(truth.edges[e].tolist(), truth.edges[g].tolist())
                                                                  for e, g in truth.ee]


def far_collisions(truth, faces, springs: set) -> int:
    """How many of a step's true collisions join elements none of whose particles a spring joins
    (``classify_collisions``'s ``far_true``, without its neighbourhoods: cheap on a 24K stack's thousands)."""
    return sum(1 for side_a, side_b in collision_sides(truth, faces) if not (_pairs_between(side_a, side_b) & springs))


def classify_collisions(pairs, truth, faces, springs: set, ring: list[set]) -> dict:
    """How the reported particle pairs see one step's true triangle collisions.

    far: collisions between elements none of whose particles a spring joins (the method never reports
    spring partners, so the others it cannot see by design); caught_own: a reported pair joins the
    colliding elements' own particles (Fig. 9's argument); caught_patch: a reported pair joins their 1-ring
    neighbourhoods; false alarms: reported pairs that join the neighbourhoods of no true collision.
    """
    joined = set(map(tuple, np.sort(np.asarray(pairs, np.int64).reshape(-1, 2), axis=1).tolist()))
    sides = collision_sides(truth, faces)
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
    strain = cloth.guarantees()
    records = []
    for r_over_l in radii:
        agg: dict = {}
        for (a, b), truth in zip(frames, truths):
            res = kernels.detect(a, b, r_over_l * cloth.rest_length, exclude=cloth.exclusion)
            for k, v in classify_collisions(res.pairs, truth, cloth.faces, springs, ring).items():
                agg[k] = agg.get(k, 0) + v
            _tick(tick)
        records.append({"scene": run.label, "n": cloth.n, "steps": run.steps, "R_over_L": float(r_over_l), **agg,
                        "spring_joined": agg["vf_true"] + agg["ee_true"] - agg["far_true"],
                        # the largest structural strain of the run (springs with a free end): what Fig. 9's bound
                        # needs of the springs' stiffness (verdicts_cloth.stiff_springs)
                        "max_strain": strain["max_strain"], "stretch_limit": strain["stretch_limit"]})
    return records


class Penetrations:
    """The exact triangle truth of a run's steps, every ``every``-th one (and the last), split into collisions
    between elements no spring joins (``far``: what detection could have stopped) and the spring-joined rest."""

    def __init__(self, cloth, every: int = 1):
        self.every, self.faces = max(1, int(every)), cloth.faces
        self.springs = set(map(tuple, np.sort(cloth.springs, axis=1).tolist()))
        self.total = self.far = self.checked = 0

    def wanted(self, k: int, steps: int) -> bool:
        return k % self.every == 0 or k == steps - 1

    def add(self, a, b) -> None:
        from validation import ground_truth as gt

        truth = gt.triangle_collisions(a, b, self.faces)
        self.total += len(truth.vf) + len(truth.ee)
        self.far += far_collisions(truth, self.faces, self.springs)
        self.checked += 1

    def record(self) -> dict:
        return {"truth_every": self.every, "truth_steps": self.checked, "penetrations": self.total,
                "penetrations_far": self.far, "penetrations_spring_joined": self.total - self.far}


def _final_shape(cloth) -> dict:
    """What ``assemble`` needs of a run's end (popped from the record before report.json is written): the final
    positions, for the distortion against the good band's run and the pictures; its angles go in the record."""
    from validation.report.measures import angle_record

    x = cloth.x
    return {**angle_record(x, cloth.faces, cloth.nx, cloth.ny),
            "final_shape": {"x": x.astype(np.float32), "nx": cloth.nx, "ny": cloth.ny,
                            "rest_length": float(cloth.rest_length)}}


def sweep_task(run: rc.SceneRun, r_over_l: float, truth_every: int = 1, tick=None) -> dict:
    """Section 4: one scene stepped WITH response at one R/L; the true triangle collisions that got through (every
    ``truth_every``-th step's, and the last's); and at ``config.twin_check_steps`` the device step against its
    float64 twin, each particle within its own rounding tolerance (``validation.sim.twin.step_tolerance``)."""
    from validation.sim import twin as cloth_reference
    from validation.sim import scenes

    cloth = scenes.SCENES[run.scene](radius_over_L=r_over_l, **run.size)
    truth = Penetrations(cloth, truth_every)
    checks = rc.twin_check_steps(run)
    worst, outside = 0.0, 0
    for k in range(run.steps):
        if k in checks:
            x, v = cloth.x, cloth.v
            want, _ = cloth.reference_step(x, v)
            tolerance = cloth_reference.step_tolerance(cloth, cloth_reference.step_run(cloth, x, v), seed=k, want=want)
        read = k in checks or truth.wanted(k, run.steps)
        ends = cloth.step(read_back=read)
        if k in checks:
            b = ends[1]
            err = np.abs(b - want).max(axis=1)
            share = np.divide(err, tolerance, out=np.where(err > 0, np.inf, 0.0), where=tolerance > 0)
            worst = max(worst, float(share.max()))
            outside += len(cloth_reference.mismatches(b, want, tolerance))
        if truth.wanted(k, run.steps):
            truth.add(*ends)
        _tick(tick)
    hist = cloth.history
    rec = {"scene": run.label, "R_over_L": float(r_over_l), "n": cloth.n, "steps": run.steps,
           "twin_checked_steps": list(checks), "twin_worst": worst if checks else None, "twin_outside": outside,
           **truth.record(), "detected_pairs": int(sum(h.get("pairs", 0) for h in hist)),
           "pairs_max": int(max(h.get("pairs", 0) for h in hist)),
           "steps_with_contact": int(sum(h.get("pairs", 0) > 0 for h in hist)),
           # the step's own measurements, every step: the largest strain over the run (without the springs between
           # two pinned particles: a curtain's rail squeezes those by design; the limiter cannot touch them), the
           # fail-safe's freezes after step 10 and the end-of-step overlaps
           **cloth.guarantees(), **_final_shape(cloth)}
    if hasattr(cloth, "upper_layer"):
        table = cloth.x[cloth.pinned]
        over = cloth.upper_layer & np.all((cloth.x[:, :2] >= table[:, :2].min(0))
                                          & (cloth.x[:, :2] <= table[:, :2].max(0)), axis=1)
        rec["fell_through"] = int((over & (cloth.x[:, 2] < 0)).sum())
        rec["over_table"] = int(over.sum())
        rec["layer_gap_over_L"] = float(np.median(cloth.x[over, 2]) / cloth.rest_length) if over.any() else None
    return rec


def time_step_task(run: rc.SceneRun, dt: float, r_over_l: float, sim_time: float, truth_every: int = 1,
                   tick=None) -> dict:
    """Section 9: one scene at one R/L stepped with response for ``sim_time`` seconds at time step ``dt`` (its
    springs' stiffness chosen for that dt, as every cloth's is): penetrations (the exact truth every
    ``truth_every``-th step), strain, freezes, overlaps, and the final shape for the comparison across dt."""
    from validation.sim import scenes

    cloth = scenes.SCENES[run.scene](radius_over_L=r_over_l, **dict(run.size, dt=dt))
    steps = max(2, int(round(sim_time / dt)))
    truth = Penetrations(cloth, truth_every)
    for k in range(steps):
        ends = cloth.step(read_back=truth.wanted(k, steps))
        if truth.wanted(k, steps):
            truth.add(*ends)
        _tick(tick)
    hist = cloth.history
    return {"scene": run.label, "n": cloth.n, "dt": float(dt), "steps": steps, "sim_time": float(sim_time),
            "R_over_L": float(r_over_l), **truth.record(), "detected_pairs": int(sum(h["pairs"] for h in hist)),
            **cloth.guarantees(), **_final_shape(cloth)}


def quadtree_task(sizes, folded_share: float, leaf_sizes, repeats: int, balanced_up_to: int, tick=None) -> dict:
    """Section 8: the hierarchy (Fig. 5) on large partly folded frames (``measures.partly_folded_sheet``): per n and
    leaf size (the depth at which traversal stops), the particles it flags (exactly the particles of some
    candidate pair) and its stage times (refit, traverse, compact, then the balanced passes on the flagged set),
    against the balanced pass over every particle (up to ``balanced_up_to``: its n^2 beyond)."""
    import kernels
    from validation.report.measures import partly_folded_sheet

    def timed(**kw):
        kernels.detect(x0, x1, radius, exclude=table, **kw)  # warm-up (and compilation)
        runs = [kernels.detect(x0, x1, radius, exclude=table, **kw) for _ in range(repeats)]
        stage = {k: float(np.median([r.timings[k] for r in runs])) for k in runs[0].timings}
        return runs[0], stage, stage["total"] - stage.get("upload", 0.0)

    records, balanced = [], []
    for n_target in sizes:
        x0, x1, springs, grid = partly_folded_sheet(n_target, folded_share)
        n, radius = len(x0), 0.4 * 0.01
        table = kernels.ExclusionTable(springs, n)
        if n <= balanced_up_to:
            res, stage, ms = timed(method="balanced")
            balanced.append({"n": n, "frame_ms": ms, "stage_ms": stage, "candidates": len(res.candidates)})
        for leaf in leaf_sizes:
            res, stage, ms = timed(method="hierarchy", grid=grid, leaf_size=leaf)
            records.append({"n": n, "leaf_size": int(leaf), "flagged": int(len(np.unique(res.candidates))),
                            "candidates": len(res.candidates), "frame_ms": ms, "stage_ms": stage})
            _tick(tick)
    return {"device": kernels.device_name(), "simulator": kernels.IS_SIMULATOR, "source": "this run",
            "contact_share": float(folded_share), "records": records, "balanced": balanced}


def step_timing_task(run: rc.SceneRun, r_over_l: float, steps: int, repeats: int, tick=None) -> dict:
    """Section 7: the cloth step timed (``step()`` without reading positions back, after its first ten steps), then
    its detection alone on the last step's frame, as the step runs it: twice, the candidates at R (1 + margin)
    and the check at R (``DetectGraph``, the frame the step captures), and the triangle workload on the same
    frame, what a step detecting with triangles would pay instead."""
    import time

    import kernels
    from kernels.frame_graph import DetectGraph
    from validation.sim import scenes

    cloth = scenes.SCENES[run.scene](radius_over_L=r_over_l, **run.size)
    for _ in range(steps - 1):
        cloth.step(read_back=False)
        _tick(tick)
    a, b = cloth.step(read_back=True)
    step_ms = [h["step_ms"] for h in cloth.history[min(10, steps - 1):]]
    radius = r_over_l * cloth.rest_length
    detect = []
    for r in (radius * (1 + cloth.candidate_margin), radius):
        graph = DetectGraph(cloth.n, r, method=cloth.method, exclude=cloth.exclusion)
        graph.run(a, b)  # loads the frame, records the graph
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            graph.run()
            times.append((time.perf_counter() - t) * 1e3)
        detect.append(float(np.median(times)))
    kernels.detect_triangles(a, b, cloth.faces)
    tri = [kernels.detect_triangles(a, b, cloth.faces).timings for _ in range(repeats)]
    tri_ms = float(np.median([t["total"] - t.get("upload", 0.0) for t in tri]))
    return {"device": kernels.device_name(), "simulator": kernels.IS_SIMULATOR, "source": "this run",
            "scene": run.label, "n": cloth.n, "R_over_L": float(r_over_l), "steps": steps,
            "step_ms_median": float(np.median(step_ms)), "detect_ms": detect, "detect_ms_per_step": float(sum(detect)),
            "triangles_ms_per_step": 2 * tri_ms, "pairs_last_step": int(cloth.history[-1]["pairs"]),
            "method": cloth.method, "uses_graph": bool(cloth.captured.uses_graph)}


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


def timing_task(sizes, repeats: int, triangles_up_to: int, all_pairs_up_to: int | None = None, tick=None) -> list[dict]:
    from validation.bench import fig12

    records = fig12.run(list(sizes), repeats, triangles_up_to, all_pairs_up_to=all_pairs_up_to)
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

