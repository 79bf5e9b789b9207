"""The report's verdict rules, each fed a recorded run's JSON (``tests/fixtures/``, copied there so that regenerating
``figures/`` cannot break them), its numbers then altered so that the claim breaks: the verdict must turn.

Fixtures (each a recorded run unless it says otherwise):
* ``report_simulator_2026-12-22.json``: the reference report committed in figures/ before issue 31 (the CUDA
  simulator, code of 2026-12-22), whose records predate the penetration split, the distortion and the studies;
* ``report_simulator_2026-12-23.json`` and ``report_simulator-quick_2026-12-23.json``: today's code in the simulator,
  full and quick, with every section (``python -m validation.report [--quick]``);
* ``fig12_NVIDIA_H200_2026-12-13.json``: a stored Fig. 12 sweep on an H200 to 96K;
* ``curtain_run_NVIDIA_H200_2026-12-13.json``: a stored 24K curtain run on an H200 with its detection time per step;
* ``curtain_24000_NVIDIA_H100_80GB_HBM3_colours_2026-12-22.json``: a stored 24K curtain run on an H100;
* ``quadtree_NVIDIA_H200_2026-12-24.json``: the quadtree study of the gpu-extended report on an H200 at 96K, 384K
  and 1M (it replaced a hand-written fixture made before any run had recorded the study).
The design statements (by construction) and CDCD (not tested) need no mutation: a test checks that each names code
that exists, or its reason.
"""

import copy
import json
import re
from pathlib import Path

import pytest

from validation.report import verdicts as V

ROOT = Path(__file__).resolve().parents[1]
FIX = Path(__file__).resolve().parent / "fixtures"
S = "section"


def load(name):
    return json.loads((FIX / name).read_text())


OLD = load("report_simulator_2026-12-22.json")
NEW = load("report_simulator_2026-12-23.json")
QUICK = load("report_simulator-quick_2026-12-23.json")
FIG12 = load("fig12_NVIDIA_H200_2026-12-13.json")


def verdict(rep, rid):
    return next(v for v in V.compute_verdicts(rep) if v.id == rid)


def with_fig12(rep, fig12=FIG12):
    """The report with the stored H200 sweep as its GPU timing (the simulator's own stays beside it)."""
    rep = copy.deepcopy(rep)
    rep["timing"] = [d for d in rep["timing"] if d["simulator"]] + [dict(copy.deepcopy(fig12), source="stored run")]
    return rep


def turn(rep, rid, mutate, want_before, want_after):
    """The verdict ``rid`` on ``rep`` is ``want_before``; after ``mutate(copy)`` it is ``want_after``."""
    before = verdict(rep, rid)
    assert before.verdict == want_before, before
    changed = copy.deepcopy(rep)
    mutate(changed)
    after = verdict(changed, rid)
    assert after.verdict == want_after, after
    return before, after


def test_verdict_rejects_unknown_words_and_a_construction_without_code():
    with pytest.raises(ValueError):
        V.Verdict("claim", "measured", "probably", S)
    with pytest.raises(ValueError):
        V.Verdict("claim", "measured", V.BY_CONSTRUCTION, S)


def test_every_claim_has_one_record_and_the_design_statements_name_real_code():
    for rep in (OLD, NEW, QUICK):
        vs = V.compute_verdicts(rep)
        assert len(vs) >= 20 and len({v.id for v in vs}) == len(vs)
        assert all(v.verdict in V.VERDICTS and v.claim and v.measured and v.section for v in vs)
    built = [v for v in V.compute_verdicts(NEW) if v.verdict == V.BY_CONSTRUCTION]
    assert {v.id for v in built} == {"radius_bound", "shorter_diagonal", "pass2_repeats"}
    for v in built:
        for part in v.code.split(";"):
            path, func = (p.strip() for p in part.split(":"))
            assert re.search(rf"^def {func}\(", (ROOT / path).read_text(), flags=re.M), part
    untested = [v for v in V.compute_verdicts(NEW) if v.verdict == V.UNTESTED]
    assert [v.id for v in untested] == ["cdcd"] and "not available" in untested[0].measured
    assert set(NEW["verdicts"][0]) == {"claim", "measured", "verdict", "section", "id", "code"}


def test_quick_says_not_measured_where_the_full_run_decides_otherwise():
    """A quick run gives the full run's verdict or 'not measured at quick sizes', never another verdict."""
    full = {v.id: v.verdict for v in V.compute_verdicts(NEW)}
    quick = {v.id: v.verdict for v in V.compute_verdicts(QUICK)}
    assert quick.keys() == full.keys()
    for rid, said in quick.items():
        assert said in (full[rid], V.UNMEASURED_QUICK), (rid, said, full[rid])
    assert sum(s == V.UNMEASURED_QUICK for s in quick.values()) >= 5
    assert QUICK["run"]["quick"] and not NEW["run"]["quick"]
    # and the recorded quick run wrote them so
    assert {v["id"]: v["verdict"] for v in QUICK["verdicts"]} == quick


# ------------------------------------------------------------------ Sections 1-3 --------------------------

def test_fcl_agreement():
    turn(OLD, "fcl_agreement", lambda r: r["fcl"].update(unexplained=1, misses=1, agree=r["fcl"]["agree"] - 1),
         V.HOLDS, V.FAILS)
    turn(OLD, "fcl_agreement", lambda r: r["fcl"].update(max_toi_diff=3e-3), V.HOLDS, V.PARTLY)


def test_fig9_threshold():
    turn(OLD, "fig9_threshold", lambda r: r["sqrt2_over_4"].update(edge_edge=0.41), V.HOLDS, V.FAILS)


def _at_claimed(rep):
    return [r for r in rep["triangle_truth"] if abs(r["R_over_L"] - V.CLAIMED) < 1e-3]


def test_no_collision_missed():
    def catch_all(r):
        for row in _at_claimed(r):
            row["far_caught_own"] = row["far_true"]
    turn(OLD, "no_collision_missed", catch_all, V.FAILS, V.HOLDS)


def test_false_alarms_rare():
    def no_alarms(r):
        for row in _at_claimed(r):
            row["false_alarms"] = 0
    turn(OLD, "false_alarms_rare", no_alarms, V.FAILS, V.HOLDS)
    rare = copy.deepcopy(OLD)
    no_alarms(rare)
    _at_claimed(rare)[0]["false_alarms"] = _at_claimed(rare)[0]["reported"]  # one scene's all false
    assert verdict(rare, "false_alarms_rare").verdict == V.PARTLY


def test_stiff_springs():
    """The simulator's truth scenes are driven harder than their limiter follows (the twist stretches 30%), and the
    radius covering that stretch catches what sqrt(2)/4 missed: the springs' fault.  Held within the limit, it
    holds; over-stretched with nothing more caught at the covering radius, it holds in part."""
    def within_limit(r):
        for row in r["triangle_truth"]:
            row["max_strain"] = min(row["max_strain"], 0.08)
    _, after = turn(NEW, "stiff_springs", within_limit, V.FAILS, V.HOLDS)
    assert "missed there for another reason" in after.measured  # the drape's misses at 0.4 L are not the springs'
    ok = copy.deepcopy(NEW)
    within_limit(ok)

    def stretched_without_cost(r):  # the curtain catches 303 of 304 at sqrt(2)/4 and at 0.4 L, which covers 12%
        for row in r["triangle_truth"]:
            if row["scene"] == "curtain":
                row["max_strain"] = 0.12
    turn(ok, "stiff_springs", stretched_without_cost, V.HOLDS, V.PARTLY)
    assert verdict(OLD, "stiff_springs").verdict == V.UNMEASURED  # the old records kept no strain


# ------------------------------------------------------------------ Section 4: Table 1 ---------------------

def _rows(rep, lo, hi):
    return [r for r in rep["radius_sweep"] if lo - 1e-12 <= r["R_over_L"] < hi]


def test_table1_little_penetration():
    before = verdict(NEW, "table1_little").verdict
    assert before in (V.HOLDS, V.PARTLY)
    turn(NEW, "table1_little", lambda r: [row.update(penetrations=0, penetrations_far=0, fell_through=0)
                                          for row in _rows(r, 0, 0.3)], before, V.FAILS)
    # the old report: not a little (every falling particle of the staggered drape went through at 0.25)
    turn(OLD, "table1_little", lambda r: [row.update(fell_through=0) for row in _rows(r, 0, 0.3)], V.PARTLY, V.HOLDS)


def test_table1_good():
    turn(OLD, "table1_good", lambda r: [row.update(penetrations=0, fell_through=0) for row in _rows(r, 0.3, 0.4)],
         V.PARTLY, V.HOLDS)
    turn(OLD, "table1_good", lambda r: [row.update(penetrations=5) for row in _rows(r, 0.3, 0.4)], V.PARTLY, V.FAILS)


def _displace(rep, lo, hi, median, p95):
    for row in _rows(rep, lo, hi):
        if row.get("dev_median_over_L") is not None:
            row.update(dev_median_over_L=median, dev_p95_over_L=p95)


def test_table1_local_distortion():
    """Judged on the final shapes against the good band's run: not on a gap that follows 2R."""
    base = copy.deepcopy(NEW)
    # displaced somewhere (the 95th percentile particle by five springs: beyond every scene's good-band spread), not
    # over most of the cloth
    _displace(base, 0.4, 0.5, 0.05, 5.0)
    assert verdict(base, "table1_local").verdict == V.HOLDS
    turn(base, "table1_local", lambda r: _displace(r, 0.4, 0.5, 0.0, 0.0), V.HOLDS, V.FAILS)
    turn(base, "table1_local", lambda r: _displace(r, 0.4, 0.5, 2.0, 5.0), V.HOLDS, V.PARTLY)  # severe, not local
    # no distortion measure at all (the old records): not measured, never 'holds'
    assert verdict(OLD, "table1_local").verdict == V.UNMEASURED


def test_table1_severe_distortion():
    base = copy.deepcopy(NEW)
    _displace(base, 0.5, 9, 2.0, 3.0)
    assert verdict(base, "table1_severe").verdict == V.HOLDS
    turn(base, "table1_severe", lambda r: _displace(r, 0.5, 9, 0.0, 0.0), V.HOLDS, V.FAILS)
    turn(base, "table1_severe", lambda r: _displace(r, 0.5, 9, 0.05, 5.0), V.HOLDS, V.PARTLY)  # local only


def test_the_distortion_verdicts_do_not_follow_2r():
    """Grow every run's 2R-bound layer gap as 2R does: the distortion verdicts do not move (they do not read it)."""
    bumped = copy.deepcopy(NEW)
    for row in bumped["radius_sweep"]:
        if row.get("layer_gap_over_L") is not None:
            row["layer_gap_over_L"] = 2 * row["R_over_L"] * 1.5
    for rid in ("table1_local", "table1_severe"):
        assert verdict(bumped, rid).verdict == verdict(NEW, rid).verdict


def test_table1_best_band():
    base = copy.deepcopy(NEW)
    for row in _rows(base, 0.3, 0.4):
        row.update(penetrations=0, penetrations_far=0, fell_through=0)
    for row in _rows(base, 0, 0.3):
        row.update(penetrations_far=max(row["penetrations_far"], 3))
    _displace(base, 0.4, 9, 1.0, 5.0)
    assert verdict(base, "table1_best").verdict == V.HOLDS
    turn(base, "table1_best", lambda r: [row.update(penetrations_far=7) for row in _rows(r, 0.3, 0.4)], V.HOLDS,
         V.FAILS)
    turn(base, "table1_best", lambda r: _displace(r, 0.4, 9, 0.0, 0.0), V.HOLDS, V.PARTLY)


def test_triangle_angles():
    worst = max(r["max_angle_split_deg"] for r in NEW["radius_sweep"])
    before = verdict(NEW, "triangle_angles").verdict
    assert before == (V.HOLDS if worst <= 90.5 else V.PARTLY)
    turn(NEW, "triangle_angles", lambda r: r["radius_sweep"][0].update(max_angle_split_deg=170.0), before, V.FAILS)
    turn(NEW, "triangle_angles", lambda r: [row.update(max_angle_split_deg=90.0) for row in r["radius_sweep"]],
         before, V.HOLDS)


# ------------------------------------------------------------------ Section 5: timing ----------------------

def _balanced(rep):
    return [r for d in rep["timing"] if not d["simulator"] for r in d["records"] if r["method"] == "balanced"]


def test_linear_time_names_its_regimes():
    rep = with_fig12(OLD)
    v = verdict(rep, "linear_time")
    assert v.verdict == V.PARTLY and "linear from n = 1012 to 48050" in v.measured and "no n^2 regime" in v.measured

    def linear(r):
        for rec in _balanced(r):
            rec["stage_ms"] = {"total": rec["n"] / 1000, "upload": 0.0, "count": 0.1}
    turn(rep, "linear_time", linear, V.PARTLY, V.HOLDS)

    def quadratic(r):
        for rec in _balanced(r):
            rec["stage_ms"] = {"total": (rec["n"] / 1000) ** 2, "upload": 0.0, "count": 0.1}
    _, after = turn(rep, "linear_time", quadratic, V.PARTLY, V.FAILS)
    assert "n^2 from n = 1012 on" in after.measured
    # a sweep that stops at 24K cannot decide
    short = copy.deepcopy(FIG12)
    short["records"] = [r for r in short["records"] if r["n"] <= 24000]
    assert verdict(with_fig12(OLD, short), "linear_time").verdict == V.UNMEASURED


def test_balanced_work():
    rep = with_fig12(OLD)

    def unbalanced_faster(r):
        for d in r["timing"]:
            for rec in d["records"]:
                if rec["method"] == "unbalanced":
                    rec["stage_ms"]["count"] = 0.1
    turn(rep, "balanced_work", unbalanced_faster, V.HOLDS, V.FAILS)
    turn(rep, "balanced_work", lambda r: r["work_per_thread"][0]["balanced"].update(max=30, min=10), V.HOLDS, V.FAILS)


def test_particles_vs_triangles_is_judged_on_time():
    rep = with_fig12(OLD)

    def triangles_faster(r):
        for d in r["timing"]:
            for rec in d["records"]:
                if rec["method"] == "triangles" and not d["simulator"]:
                    rec["stage_ms"] = {k: v * 0.2 for k, v in rec["stage_ms"].items()}
    turn(rep, "particles_vs_triangles", triangles_faster, V.HOLDS, V.FAILS)
    # the narrow-phase test counts alone cannot decide: with no GPU timing it is not measured
    only_sim = copy.deepcopy(OLD)
    only_sim["timing"] = [d for d in only_sim["timing"] if d["simulator"]]
    assert verdict(only_sim, "particles_vs_triangles").verdict == V.UNMEASURED


# ------------------------------------------------------------------ Section 7: the cloth step -------------

def stored_step(name):
    """A stored cloth run of validation.sim.run as the step timing the rules read."""
    rec = load(name)
    out = {"device": rec["device"], "simulator": rec["simulator"], "source": f"stored run {name}",
           "scene": rec["scene"], "n": rec["n"], "step_ms_median": rec["step_ms_median"]}
    if "detect_ms_median_per_step" in rec:
        out["detect_ms_per_step"] = rec["detect_ms_median_per_step"]
    return out


def test_detection_share():
    rep = dict(copy.deepcopy(NEW), step_timing=stored_step("curtain_run_NVIDIA_H200_2026-12-13.json"))
    v = verdict(rep, "detection_share")
    assert v.verdict == V.FAILS and "45%" in v.measured  # 14.3 of 31.9 ms
    turn(rep, "detection_share", lambda r: r["step_timing"].update(step_ms_median=20.0), V.FAILS, V.HOLDS)
    turn(rep, "detection_share", lambda r: r["step_timing"].update(triangles_ms_per_step=60.0), V.FAILS, V.PARTLY)
    assert verdict(NEW, "detection_share").verdict == V.UNMEASURED  # the simulator's are CPU times


def test_interactive_rate():
    rep = dict(copy.deepcopy(NEW), step_timing=stored_step("curtain_24000_NVIDIA_H100_80GB_HBM3_colours_2026-12-22.json"))
    turn(rep, "interactive_rate", lambda r: r["step_timing"].update(step_ms_median=500.0), V.HOLDS, V.FAILS)
    turn(rep, "interactive_rate", lambda r: r["step_timing"].update(step_ms_median=60.0), V.HOLDS, V.PARTLY)
    turn(rep, "interactive_rate", lambda r: r["step_timing"].update(n=1000), V.HOLDS, V.UNMEASURED)


# ------------------------------------------------------------------ Section 8: the quadtree ---------------

QUAD = load("quadtree_NVIDIA_H200_2026-12-24.json")


def with_quad(quad=QUAD):
    return dict(copy.deepcopy(NEW), quadtree=copy.deepcopy(quad))


def timed_at_1m():
    """The recorded study with a balanced frame at 1M too (the run skipped it: 1M all pairs), slower than the tree."""
    rep = with_quad()
    rep["quadtree"]["balanced"].append({"n": 999698, "frame_ms": 1500.0, "candidates": 0})
    return rep


def test_quadtree_culls():
    # the recorded run: 89-90% culled at every size, faster than balanced at 96K and 384K, 1M's balanced not timed
    turn(with_quad(), "quadtree_culls", lambda r: [rec.update(flagged=int(0.8 * rec["n"])) for rec in
                                                   r["quadtree"]["records"]], V.PARTLY, V.FAILS)
    turn(timed_at_1m(), "quadtree_culls", lambda r: [b.update(frame_ms=1.0) for b in r["quadtree"]["balanced"]],
         V.HOLDS, V.PARTLY)
    assert verdict(NEW, "quadtree_culls").verdict == V.UNMEASURED  # the simulator's sizes are far below 96K


def test_quadtree_update():
    # recorded: the refit is 10%, 5% and 2% of the best frame
    turn(with_quad(), "quadtree_update", lambda r: [rec["stage_ms"].update(refit=0.5 * rec["frame_ms"]) for rec in
                                                    r["quadtree"]["records"]], V.HOLDS, V.FAILS)


def test_quadtree_depth():
    # recorded: leaf 1 is 18% and 28% slower than the best leaf at 96K and 1M, level with it at 384K
    turn(with_quad(), "quadtree_depth", lambda r: [rec.update(frame_ms=1.0 if rec["leaf_size"] == 1 else 5.0) for rec
                                                   in r["quadtree"]["records"]], V.PARTLY, V.FAILS)
    turn(with_quad(), "quadtree_depth", lambda r: [rec.update(frame_ms=rec["frame_ms"] * 2) for rec
                                                   in r["quadtree"]["records"] if rec["leaf_size"] == 1], V.PARTLY, V.HOLDS)


# ------------------------------------------------------------------ Section 9: the time step --------------

def test_time_step():
    before = verdict(NEW, "time_step").verdict
    rs = NEW["time_step"]
    assert len(rs) >= 3

    def clean(r):
        for row in r["time_step"]:
            row.update(penetrations=0, penetrations_far=0, frozen_after_step_10=0, end_overlaps_total=0,
                       max_strain=0.05, dev_p95_over_L=0.0)

    def breaks_at_large_dt(r):
        clean(r)
        r["time_step"][-1].update(penetrations_far=12, max_strain=0.3)
    turn(NEW, "time_step", clean, before, V.FAILS)
    turn(NEW, "time_step", breaks_at_large_dt, before, V.HOLDS)
    turn(NEW, "time_step", lambda r: (breaks_at_large_dt(r), r["time_step"][-1].update(max_strain=0.05)), before,
         V.PARTLY)  # misses, but does not distort
