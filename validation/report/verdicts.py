"""Each claim of Ji & Liu (2011) against what a report run measured: one record a claim, in report.json's
``verdicts`` and the table report.md opens with.

The rules live by theme (``verdicts_cloth``: what the particles catch, Table 1, the mesh's triangles, the time
step; ``verdicts_timing``: Fig. 12, the balanced pass, triangles, the cloth step's share and rate, the
quadtree); here are the first two sections' rules, the design statements that hold by construction (each names
the code that enforces it), and ``compute_verdicts``, which applies every rule to one report's numbers.  Every
rule can come out either way; a test feeds each a recorded run's JSON (``tests/fixtures/``), breaks the claim in
its numbers and sees the verdict turn (``tests/test_verdicts.py``).

``--quick`` runs sizes where some claims cannot be decided: those rules (``QUICK_UNDECIDABLE``) then say "not
measured at quick sizes" instead of a verdict the full run may contradict.
No numba here: the rules are tested without the simulator.
"""

from __future__ import annotations

from validation.report.markdown import (S_DESIGN, S_DT, S_FCL, S_QUADTREE, S_SQRT2, S_STEP, S_SWEEP, S_TIMING,
                                        S_TRUTH)
from validation.report.verdict_core import (BY_CONSTRUCTION, CLAIMED, FAILS, HOLDS, JUDGED, PARTLY,  # noqa: F401
                                            UNMEASURED, UNMEASURED_QUICK, UNTESTED, VERDICTS, Verdict, fmt)
from validation.report.verdicts_cloth import (A_LITTLE, GOOD_REFERENCE, TABLE1, Band, best_band,  # noqa: F401
                                              false_alarms_rare, first_clean_radius, had_contact, leak_fraction,
                                              no_collision_missed, paper_band, penetrated, penetration_falls,
                                              penetrations, stiff_springs, table1_band, time_step, triangle_angles)
from validation.report.verdicts_timing import (FASTER, LARGE_N, LINEAR_SLOPE, QUADRATIC_SLOPE,  # noqa: F401
                                               balanced_work, cdcd, detection_share, interactive_rate, linear_time,
                                               particles_vs_triangles, quadtree_culls, quadtree_depth,
                                               quadtree_update, regimes, series)

THRESHOLD_TOL = 1e-3  # a bisection on R/L is "the same threshold" within this
FCL_TOI_TOL = 2e-4  # FCL stops conservative advancement at 1e-4 (fixed inside FCL): twice that, for float32


# ------------------------------------------------------------------ 1. FCL ---------------------------------

def fcl_agreement(fcl: dict, section: str) -> Verdict:
    claim = "The swept-sphere test and its time of impact agree with FCL's continuous collision"
    if not fcl.get("compared"):
        return Verdict(claim, "no pair was compared", UNMEASURED, section)
    explained = fcl["misses"] + fcl["extras"] - fcl["unexplained"]
    measured = (f"{fcl['agree']} of {fcl['compared']} pairs agree, {explained} differences explained by FCL's "
                f"documented limits, {fcl['unexplained']} unexplained; largest toi difference "
                f"{fcl['max_toi_diff']:.2g} (FCL's own tolerance 1e-4)")
    if fcl["unexplained"]:
        return Verdict(claim, measured, FAILS, section)
    if fcl["max_toi_diff"] > FCL_TOI_TOL:
        return Verdict(claim, measured + f", above {FCL_TOI_TOL:g}", PARTLY, section)
    return Verdict(claim, measured, HOLDS, section)


# ------------------------------------------------------------------ 2. sqrt(2)/4 ----------------------------

FIG9_CLAIM = (f"R >= sqrt(2)/4 L = {CLAIMED:.4f} L makes the spheres meet even in orthogonal edge-edge and "
              "vertex-face collisions (Fig. 9)")


def fig9_threshold(sqrt2: dict, section: str) -> Verdict:
    claim = FIG9_CLAIM
    ee, vf = sqrt2["edge_edge"], sqrt2["vertex_face"]
    measured = f"the smallest catching R/L is {ee:.4f} edge-edge and {vf:.4f} vertex-face"
    worst = max(ee, vf)
    if worst > CLAIMED + THRESHOLD_TOL:
        measured, verdict = measured + f": R = {CLAIMED:.4f} L misses", FAILS
    elif worst < CLAIMED - THRESHOLD_TOL:
        measured, verdict = measured + ": a smaller R suffices (the bound holds but is not tight)", HOLDS
    else:
        measured, verdict = measured + ": the bound holds and is tight", HOLDS
    if sqrt2.get("hypotenuse_edge_edge") is not None:
        measured += (f" (two crossing hypotenuses, which Fig. 9 does not draw, need {sqrt2['hypotenuse_edge_edge']:.4f}"
                     " when only their own particles count)")
    return Verdict(claim, measured, verdict, section)




# ------------------------------------------------------------------ design statements ---------------------

def radius_bound(section: str) -> Verdict:
    return Verdict("Each particle's sphere has R <= L/2 (Sec. 1)",
                   "every cloth refuses R/L outside (0, 0.5] with ValueError, and every command line that takes a "
                   "radius refuses it with exit status 2", BY_CONSTRUCTION, section,
                   code="validation/sim/model.py: check_radius_over_l; validation/cli.py: radius_over_L")


def shorter_diagonal(section: str) -> Verdict:
    return Verdict("Each grid quad is split into triangles along its shorter diagonal (Fig. 11)",
                   "the mesh is triangulated once, on the rest shape, each quad along its shorter diagonal there (the "
                   "simulated cloth's own angles are measured in Section 4)", BY_CONSTRUCTION, section,
                   code="validation/grids.py: triangulate_grid")


def pass2_repeats(section: str) -> Verdict:
    return Verdict("Pass 2 repeats pass 1's pair tests, and the CPU reads results back twice (Sec. 4, the paper's "
                   "own weaknesses)",
                   "the paper's emit runs one thread a slot, which re-tests its owner's partners up to its B-th hit "
                   "(Algorithm 2), and `kernels.detect` reads m back between the passes and the pairs after the "
                   "second; beyond the paper, the direct emit (one thread a particle) tests once more instead of "
                   "searching, and `DetectGraph` sizes its output ahead and reads nothing mid-frame (lesson 11)",
                   BY_CONSTRUCTION, section, code="kernels/emit.py: emit_paper; kernels/detect.py: launch_frame")


# ------------------------------------------------------------------ the table ------------------------------

def gpu_timings(timing: list[dict]) -> list[dict]:
    return [d for d in timing if not d["simulator"]]


def latest_gpu_timing(timing: list[dict]) -> dict | None:
    """The GPU Fig. 12 sweep the timing verdicts judge: the one reaching the largest n (then this run's, then the
    newest): a sweep that stops early cannot show where n^2 takes over."""
    gpu = gpu_timings(timing)
    if not gpu:
        return None
    return max(gpu, key=lambda d: (max((r["n"] for r in d["records"]), default=0), d["source"] == "this run",
                                   d["date"]))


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


# The rules whose data --quick measures at sizes, radii or scene sets too small to decide them: their quick verdict
# is "not measured at quick sizes".  The others read what the quick run measures as the full one does (FCL, the
# bisections, the work per thread) or the same stored GPU runs.
QUICK_UNDECIDABLE = frozenset({
    "no_collision_missed", "false_alarms_rare", "stiff_springs", "table1_little", "table1_good", "table1_local",
    "table1_severe", "table1_best", "triangle_angles", "time_step", "quadtree_culls", "quadtree_update",
    "quadtree_depth"})
_BAND_IDS = ("table1_little", "table1_good", "table1_local", "table1_severe")


def compute_verdicts(rep: dict) -> list[Verdict]:
    """The verdicts table: every rule on one report's numbers, in the order of its sections (a section a report
    does not have gives 'not measured')."""
    timing = rep.get("timing", [])
    gpu = latest_gpu_timing(timing)
    sweep, _ = contact_rows(rep.get("radius_sweep", []), had_contact)
    truth, _ = contact_rows(rep.get("triangle_truth", []), lambda r: r["vf_true"] + r["ee_true"] > 0)
    this_run = next((d for d in timing if d["source"] == "this run"), None)
    rules = [
        ("fcl_agreement", lambda: fcl_agreement(rep.get("fcl", {}), S_FCL)),
        ("fig9_threshold", lambda: fig9_threshold(rep["sqrt2_over_4"], S_SQRT2) if "sqrt2_over_4" in rep else
         Verdict(FIG9_CLAIM, "the bisections did not run", UNMEASURED, S_SQRT2)),
        ("no_collision_missed", lambda: no_collision_missed(truth, S_TRUTH)),
        ("false_alarms_rare", lambda: false_alarms_rare(truth, S_TRUTH)),
        ("stiff_springs", lambda: stiff_springs(truth, S_TRUTH)),
        *[(bid, lambda band=band: table1_band(sweep, band, S_SWEEP)) for bid, band in zip(_BAND_IDS, TABLE1)],
        ("table1_best", lambda: best_band(sweep, S_SWEEP)),
        ("triangle_angles", lambda: triangle_angles(rep.get("radius_sweep", []), S_SWEEP)),
        ("linear_time", lambda: linear_time(gpu, S_TIMING)),
        ("balanced_work", lambda: balanced_work(rep.get("work_per_thread", []), gpu, S_TIMING)),
        ("particles_vs_triangles", lambda: particles_vs_triangles(workload(this_run["records"]) if this_run else None,
                                                                  gpu, S_TIMING)),
        ("cdcd", lambda: cdcd(gpu, S_TIMING)),
        ("detection_share", lambda: detection_share(rep.get("step_timing"), S_STEP)),
        ("interactive_rate", lambda: interactive_rate(rep.get("step_timing"), S_STEP)),
        ("quadtree_culls", lambda: quadtree_culls(rep.get("quadtree"), S_QUADTREE)),
        ("quadtree_update", lambda: quadtree_update(rep.get("quadtree"), S_QUADTREE)),
        ("quadtree_depth", lambda: quadtree_depth(rep.get("quadtree"), S_QUADTREE)),
        ("time_step", lambda: time_step(rep.get("time_step"), S_DT)),
        ("radius_bound", lambda: radius_bound(S_DESIGN)),
        ("shorter_diagonal", lambda: shorter_diagonal(S_DESIGN)),
        ("pass2_repeats", lambda: pass2_repeats(S_DESIGN)),
    ]
    quick = bool(rep.get("run", {}).get("quick"))
    out = []
    for rid, rule in rules:
        v = rule()
        v = Verdict(v.claim, v.measured, v.verdict, v.section, rid, v.code)
        if quick and rid in QUICK_UNDECIDABLE and v.verdict in JUDGED + (UNMEASURED,):
            v = Verdict(v.claim, f"{v.measured} (measured at --quick's sizes, which cannot decide this claim: run "
                        "without --quick)", UNMEASURED_QUICK, v.section, rid)
        out.append(v)
    return out
