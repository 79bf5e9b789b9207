"""The report's verdict rules, fed made-up numbers: each must be able to say 'holds' and to say 'does not hold'."""

import pytest

from validation.report import verdicts as V
from validation.runs import frame_ms, loglog_slope

S = "section"


def test_verdict_rejects_unknown_words():
    with pytest.raises(ValueError):
        V.Verdict("claim", "measured", "probably", S)


def fcl(**kw):
    return {"compared": 100, "agree": 100, "misses": 0, "extras": 0, "unexplained": 0, "max_toi_diff": 9e-5} | kw


def test_fcl_agreement():
    assert V.fcl_agreement(fcl(), S).verdict == V.HOLDS
    assert V.fcl_agreement(fcl(agree=98, misses=2, unexplained=2), S).verdict == V.FAILS
    assert V.fcl_agreement(fcl(agree=99, extras=1, unexplained=0), S).verdict == V.HOLDS  # explained by FCL's limits
    assert V.fcl_agreement(fcl(max_toi_diff=3e-3), S).verdict == V.PARTLY
    assert V.fcl_agreement(fcl(compared=0), S).verdict == V.UNMEASURED


def test_fig9_threshold():
    assert V.fig9_threshold({"edge_edge": 0.3536, "vertex_face": 0.3535}, S).verdict == V.HOLDS
    assert "tight" in V.fig9_threshold({"edge_edge": 0.3536, "vertex_face": 0.3535}, S).measured
    v = V.fig9_threshold({"edge_edge": 0.41, "vertex_face": 0.3536}, S)
    assert v.verdict == V.FAILS and "misses" in v.measured
    assert "not tight" in V.fig9_threshold({"edge_edge": 0.30, "vertex_face": 0.31}, S).measured


def truth(scene, r, far, own, patch):
    return {"scene": scene, "R_over_L": r, "far_true": far, "far_caught_own": own, "far_caught_patch": patch}


def test_no_collision_missed():
    ok = [truth("a", 0.3, 10, 5, 8), truth("a", V.CLAIMED, 10, 10, 10), truth("b", V.CLAIMED, 4, 4, 4)]
    assert V.no_collision_missed(ok, S).verdict == V.HOLDS
    only_patch = [truth("a", V.CLAIMED, 10, 9, 10), truth("b", V.CLAIMED, 4, 4, 4)]
    assert V.no_collision_missed(only_patch, S).verdict == V.PARTLY  # b's own particles catch all
    # every scene's own particles miss, the neighbourhoods catch all (as they do at R/L = 0.25): no credit
    patches_only = [truth("a", V.CLAIMED, 10, 9, 10), truth("b", V.CLAIMED, 4, 0, 4)]
    said = V.no_collision_missed(patches_only, S)
    assert said.verdict == V.FAILS and "no credit" in said.measured
    one_misses = [truth("a", V.CLAIMED, 10, 9, 9), truth("b", V.CLAIMED, 4, 4, 4)]
    assert V.no_collision_missed(one_misses, S).verdict == V.PARTLY
    all_miss = [truth("a", V.CLAIMED, 10, 9, 9), truth("b", V.CLAIMED, 4, 2, 3)]
    assert V.no_collision_missed(all_miss, S).verdict == V.FAILS
    assert V.no_collision_missed([truth("a", 0.3, 10, 10, 10)], S).verdict == V.UNMEASURED  # nothing at sqrt(2)/4
    assert V.no_collision_missed([truth("a", 0.4, 0, 0, 0)], S).verdict == V.UNMEASURED  # no collision to catch


def run(scene, r, pen, gap=None, fell=0, over=10, pairs=50):
    rec = {"scene": scene, "R_over_L": r, "penetrations": pen, "detected_pairs": pairs}
    if gap is not None:
        rec |= {"layer_gap_over_L": gap, "fell_through": fell, "over_table": over}
    return rec


def paper_like():
    """What Table 1 describes: a little penetration below 0.3, none above, distortion growing with R."""
    return [run("d", 0.2, 12, 0.1, fell=1), run("d", 0.25, 5, 0.2, fell=1), run("d", 0.3, 0, 0.5),
            run("d", 0.35, 0, 0.55), run("d", 0.4, 0, 0.8), run("d", 0.45, 0, 0.9), run("d", 0.5, 0, 1.2)]


@pytest.mark.parametrize("band", V.TABLE1, ids=lambda b: b.effect)
def test_table1_holds_on_what_the_paper_describes(band):
    assert V.table1_band(paper_like(), band, S).verdict == V.HOLDS


def test_table1_fails_where_the_numbers_disagree():
    little, good, local, severe = V.TABLE1
    no_penetration = [run("d", r, 0, 2 * r) for r in (0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5)]
    assert V.table1_band(no_penetration, little, S).verdict == V.FAILS
    leaking = [run("d", r, 30, -1.0, fell=5) for r in (0.3, 0.35)]
    assert V.table1_band(leaking, good, S).verdict == V.FAILS
    assert V.table1_band(leaking + [run("e", 0.35, 0, 0.6)], good, S).verdict == V.PARTLY
    a_lot = [run("d", 0.25, 90, -3.0, fell=8, over=8)]
    v = V.table1_band(a_lot, little, S)
    assert v.verdict == V.PARTLY and "not a little" in v.measured
    flat = [run("d", 0.35, 0, 0.7), run("d", 0.45, 0, 0.7), run("d", 0.5, 0, 0.7)]
    assert V.table1_band(flat, local, S).verdict == V.FAILS  # no more distortion than the band below
    assert V.table1_band(flat, severe, S).verdict == V.FAILS
    leaky_local = [run("d", 0.35, 0, 0.5), run("d", 0.4, 3, 0.8), run("e", 0.45, 0, 0.9)]
    assert V.table1_band(leaky_local, local, S).verdict == V.PARTLY


def test_table1_ignores_runs_without_contact():
    silent = [run("d", 0.35, 0, None, pairs=0)]
    assert V.table1_band(silent, V.TABLE1[1], S).verdict == V.UNMEASURED


def test_first_clean_radius():
    rs = [run("d", 0.3, 5), run("d", 0.35, 0), run("d", 0.4, 2), run("d", 0.45, 0), run("d", 0.5, 0)]
    assert V.first_clean_radius(rs, "d") == 0.45
    assert V.first_clean_radius([run("d", 0.5, 1)], "d") is None


def timing(count_b, count_u, slope=1.0, tri=2.0, ns=(1000, 4000, 16000)):
    recs = []
    for n in ns:
        base = (n / ns[0]) ** slope
        recs += [{"method": "balanced", "n": n, "stage_ms": {"total": base + 0.5, "upload": 0.5, "count": count_b}},
                 {"method": "unbalanced", "n": n, "stage_ms": {"total": base + 0.5, "upload": 0.5, "count": count_u}},
                 {"method": "triangles", "n": n, "stage_ms": {"total": tri * base + 0.5, "upload": 0.5}}]
    return {"device": "GPU X", "source": "made up", "records": recs}


def test_linear_time():
    assert V.linear_time(timing(1, 2, slope=1.0), S).verdict == V.HOLDS
    assert V.linear_time(timing(1, 2, slope=2.0), S).verdict == V.FAILS
    assert V.linear_time(timing(1, 2, slope=1.4), S).verdict == V.PARTLY
    assert V.linear_time(None, S).verdict == V.UNMEASURED
    bent = timing(1, 2)
    for r in bent["records"]:  # flat, then steep at the top: linear overall, not at the top
        if r["method"] == "balanced":
            r["stage_ms"]["total"] = {1000: 2.5, 4000: 2.6, 16000: 12.0}[r["n"]]
    assert V.linear_time(bent, S).verdict == V.PARTLY
    steep = timing(1, 2)
    for r in steep["records"]:  # flat, then n^2 at the top: under 1.6 overall, quadratic where it counts
        if r["method"] == "balanced":
            r["stage_ms"]["total"] = {1000: 2.5, 4000: 2.6, 16000: 0.5 + 2.1 * 16}[r["n"]]
    said = V.linear_time(steep, S)
    assert said.verdict == V.FAILS and loglog_slope(*V._series(steep["records"], "balanced", frame_ms)) < 1.6


def work(bal_max=20, bal_min=20, unb_max=40, total=820):
    return [{"n": 41, "pairs": 820, "balanced": {"max": bal_max, "min": bal_min, "total": total},
             "unbalanced": {"max": unb_max, "min": 0, "total": 820}}]


def test_balanced_work():
    assert V.balanced_work(work(), timing(1.0, 1.8), S).verdict == V.HOLDS
    assert V.balanced_work(work(), timing(1.0, 1.0), S).verdict == V.PARTLY  # balanced, but not faster
    assert V.balanced_work(work(), timing(3.0, 1.0), S).verdict == V.FAILS  # the unbalanced pass is faster
    assert V.balanced_work(work(), timing(1.05, 1.0), S).verdict == V.PARTLY  # within noise either way
    assert V.balanced_work(work(), None, S).verdict == V.PARTLY
    assert V.balanced_work(work(bal_max=30, bal_min=10), timing(1.0, 1.8), S).verdict == V.FAILS  # not balanced
    assert V.balanced_work(work(total=800), timing(1.0, 1.8), S).verdict == V.FAILS  # pairs missed
    assert V.balanced_work([], None, S).verdict == V.UNMEASURED


def test_particles_vs_triangles():
    load = {"n": 100, "candidates": 90, "triangle_candidates": 300}
    assert V.particles_vs_triangles(load, timing(1, 2, tri=2.0), S).verdict == V.HOLDS
    assert V.particles_vs_triangles(load, timing(1, 2, tri=0.5), S).verdict == V.FAILS
    assert V.particles_vs_triangles(load, timing(1, 2, tri=1.0), S).verdict == V.PARTLY
    assert V.particles_vs_triangles(load, None, S).verdict == V.PARTLY
    assert V.particles_vs_triangles({"n": 100, "candidates": 900, "triangle_candidates": 10}, None, S).verdict == V.FAILS
    assert V.particles_vs_triangles(None, None, S).verdict == V.UNMEASURED


def test_every_verdict_sentence_names_claim_and_numbers():
    v = V.fcl_agreement(fcl(), S)
    assert v.sentence().startswith("**Result: holds.**") and "100 of 100" in v.sentence()
    assert set(v.as_record()) == {"claim", "measured", "verdict", "section"}
