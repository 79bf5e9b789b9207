"""report.md, section by section: one function a section, each taking the report's numbers (``report.json``'s
content) and returning its lines; ``report_markdown`` strings them together.  The stored runs' paragraphs come
from ``validation.report.render_stored``; the figures are drawn by ``validation.report.figures``."""

from __future__ import annotations

from pathlib import Path

from validation.cli import device_slug
from validation.report import config as rc
from validation.report import figures as rf
from validation.report import verdicts as V
from validation.report.markdown import (S_APPENDIX, S_FCL, S_REAL, S_SQRT2, S_SWEEP, S_TIMING, S_TRUTH, S_VERDICTS,
                                        link, md_table)
from validation.report.measures import reference_radius
from validation.report.render_stored import (bench_appendix, bench_summary, cloth_runs_section, step_guarantees,
                                             sweep_run_name)
from validation.report.render_studies import (NOT_RUN, design_section, quadtree_section, regimes_lines, sentences,
                                              step_section, time_step_section)
from validation.report.verdicts import contact_rows


def report_markdown(rep: dict, figs: dict, out: Path, cfg: rc.ReportConfig) -> str:
    """The whole of report.md; ``figs``: the figures ``write_figures`` drew, ``out``: where the report goes (the
    stored pictures it shows are copied there)."""
    s = (header(rep) + verdicts_section(rep) + fcl_section(rep, figs) + sqrt2_section(rep) + truth_section(rep)
         + sweep_section(rep, figs, cfg) + cloth_runs_section(out) + timing_section(rep, figs) + bench_summary()
         + real_frames_section(rep) + step_section(rep) + quadtree_section(rep) + time_step_section(rep)
         + design_section(rep) + appendix(out))
    return "\n".join(s)


def write_figures(rep: dict, out: Path, shapes: dict | None = None) -> dict:
    """This run's figures, drawn into ``out``: their file names, by what shows them.  ``shapes``: the runs' final
    shapes ({(kind, scene, value): shape}, ``measures.load_shapes``), for the side-by-side pictures."""
    figs = {}
    if rep.get("fcl_toi_diffs"):
        figs["fcl"] = rf.save(rf.toi_diff_figure(rep["fcl_toi_diffs"]), out / "fcl_toi_diff.png").name
    sweep, _ = contact_rows(rep.get("radius_sweep", []), V.had_contact)
    if sweep:
        figs["sweep"] = rf.save(rf.radius_sweep_figure(sweep), out / "radius_sweep.png").name
    for scene in dict.fromkeys(r["scene"] for r in rep.get("radius_sweep", [])):
        runs = [(value, shape) for (kind, sc, value), shape in (shapes or {}).items() if kind == "sweep" and sc == scene]
        if runs:
            ref = reference_radius([v for v, _ in runs])
            name = f"final_shapes_{scene}.png"
            figs[("shapes", scene)] = rf.save(rf.final_shapes_figure(scene, runs, rep["radius_sweep"], ref),
                                              out / name).name
    for k, data in enumerate(rep["timing"]):
        name = ("fig12_this_run.png" if data["source"] == "this run"
                else f"fig12_{device_slug(data['device'])}_stored.png")
        figs[("timing", k)] = rf.save(rf.timing_figure(data), out / name).name
    return figs


def verdict_table(verdicts) -> str:
    """The verdicts as a table, each row linking to its section."""
    rows = [{"claim": v["claim"], "measured": v["measured"] + (f" (enforced by `{v['code']}`)" if v.get("code") else ""),
             "verdict": f"**{v['verdict']}**", "section": link(v["section"])} for v in verdicts]
    return md_table(rows, ["claim", "measured", "verdict", "section"],
                    ["claim of the paper", "what this run measured", "verdict", "section"])


_sentences = sentences


def header(rep: dict) -> list[str]:
    """The title and the run: when, which commit and configuration, where, how long, the command."""
    run = rep["run"]
    where = ("the CUDA SIMULATOR on the CPU at reduced sizes (no GPU was used; its timings are not GPU timings)"
             if run["simulator"] else f"the GPU {run['device']}")
    s = ["# Validation report: particle-based self-collision detection (Ji & Liu 2011)\n",
         f"**Run:** {run['date']} on {where}, commit `{run['commit']}`, configuration `{run['config']}` "
         f"(`validation/report/config.py`), seed {run['seed']}; {run['seconds']} s with "
         f"{run['jobs']} worker process(es). Command: `{run['command'].strip()}`. Every number below comes from "
         "this run unless a table or figure names a stored run.\n"]
    if run.get("quick"):
        s.append("**Quick run:** its sizes cannot decide some claims; those say *not measured at quick sizes* "
                 "instead of a verdict the full run may contradict.\n")
    for merged in run.get("merged", []):
        s.append(f"- part: {merged['date']}, configuration `{merged['config']}`, commit `{merged['commit']}`, "
                 f"{merged.get('seconds', '?')} s on {merged['device']}\n")
    if run.get("section_seconds"):
        s.append("\nHow long each section took (wall clock from its first task's start to its last one's end, the "
                 "workers sharing it; and its tasks' seconds added up):\n\n"
                 + md_table([dict(r, config=r.get("config", run["config"])) for r in run["section_seconds"]],
                            ["config", "section", "tasks", "wall_seconds", "task_seconds"],
                            ["configuration", "section", "tasks", "wall s", "tasks' s added up"]))
    return s


def verdicts_section(rep: dict) -> list[str]:
    """The table of verdicts, each claim of the paper with what this run measured."""
    verdicts = rep["verdicts"]
    counts = {k: sum(v["verdict"] == k for v in verdicts) for k in V.VERDICTS}
    return [f"## {S_VERDICTS}\n",
            f"{len(verdicts)} claims: " + ", ".join(f"{counts[k]} {k}" for k in V.VERDICTS if counts[k]) + ". Each "
            "verdict is a small rule over the section's numbers, its thresholds named in "
            "`validation/report/verdicts.py`; 'holds in part' says which part does not.\n",
            verdict_table(verdicts)]


def fcl_section(rep: dict, figs: dict) -> list[str]:
    """Section 1: every candidate of a random cloud and the built near pairs against FCL."""
    run, verdicts, f = rep["run"], rep["verdicts"], rep.get("fcl")
    s = [f"## {S_FCL}\n"]
    if not f:
        return s + [NOT_RUN] + _sentences(verdicts, S_FCL)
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
    return s


def sqrt2_section(rep: dict) -> list[str]:
    """Section 2: the smallest catching R/L of Fig. 9's worst cases, and one it does not draw."""
    verdicts, q = rep["verdicts"], rep.get("sqrt2_over_4")
    s = [f"## {S_SQRT2}\n"]
    if not q:
        return s + [NOT_RUN] + _sentences(verdicts, S_SQRT2)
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
    return s


def truth_section(rep: dict) -> list[str]:
    """Section 3: the scenes run without response, against the exact triangle truth."""
    verdicts = rep["verdicts"]
    s = [f"## {S_TRUTH}\n"]
    if not rep.get("triangle_truth"):
        return s + [NOT_RUN] + _sentences(verdicts, S_TRUTH)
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
    rows = [dict(r, false_share=r["false_alarms"] / r["reported"] if r.get("reported") else None) for r in truth]
    s.append(md_table(rows, ["scene", "n", "steps", "R_over_L", "vf_true", "ee_true", "spring_joined", "far_true",
                             "far_caught_own", "far_caught_patch", "reported", "false_alarms", "false_share",
                             "max_strain"],
                      ["scene", "n", "steps", "R/L", "true VF", "true EE", "spring-joined", "the others",
                       "caught: own", "caught: 1-ring", "reported pairs", "false alarms", "false alarm share",
                       "max strain"]))
    if silent:
        s.append(f"\nLeft out: {', '.join(silent)} never crossed itself in its steps at this size.\n")
    s.append("\n" + truth_summary(truth) + "\n")
    s += _sentences(verdicts, S_TRUTH)
    return s


def sweep_section(rep: dict, figs: dict, cfg: rc.ReportConfig) -> list[str]:
    """Section 4: the scenes simulated with response at each R/L, against Table 1's bands."""
    run, verdicts = rep["run"], rep["verdicts"]
    s = [f"## {S_SWEEP}\n"]
    if not rep.get("radius_sweep"):
        return s + [NOT_RUN] + _sentences(verdicts, S_SWEEP)
    sweep, silent = contact_rows(rep["radius_sweep"], V.had_contact)
    rows = [dict(r, band=V.paper_band(r["R_over_L"]).effect,
                 truth=f"every {r['truth_every']}" if r.get("truth_every", 1) > 1 else "every")
            for r in sweep]
    s.append("Scenes simulated *with* response at each R/L. *Penetrations*: true triangle collisions between elements "
             "no spring joins (the cloth crossing itself although the particles were kept apart; the exact truth of "
             "every step, or of every k-th step and the last where *truth steps* says so, k stated); *spring-joined*: "
             "collisions of a fold's own neighbours, which the method excludes by design and no radius can stop; "
             "*detected pairs*: what detection reported over the run (the contact the response handled); *fell "
             "through*: particles of the drape's falling layer that end below the table layer (of *over table* above "
             "it). `gathered-curtain` is Fig. 7's curtain hung from hooks and drawn aside on its rail, with a draught "
             "along it, until its pleats stack and press together (`validation.sim.scenes.gathered_curtain`); in "
             "`drape-staggered` the falling particles land on the centres of the table's quads, the worst case of "
             "Fig. 9; in `drape` each lands on a particle. *Distortion*: each run's final shape against its scene's "
             "run in the good band (R = 0.35 L): the median particle's displacement and the 95th percentile's, over "
             "L. It cannot follow 2R by construction: a larger sphere moves the final shape only as far as the "
             "dynamics carry it, and two runs in the good band give the spread that chaos alone makes. The drape's "
             "layer gap (its falling layer's median height over the table, over L), which does follow 2R, is "
             "kept for reference. *Max strain*: the largest structural strain over the run (springs between two "
             "pinned particles left out).\n")
    s.append(md_table(rows, ["scene", "n", "steps", "truth", "R_over_L", "band", "penetrations_far",
                             "penetrations_spring_joined", "detected_pairs", "fell_through", "over_table",
                             "dev_median_over_L", "dev_p95_over_L", "layer_gap_over_L", "max_strain",
                             "frozen_after_step_10", "end_overlaps_total"],
                      ["scene", "n", "steps", "truth steps", "R/L", "paper's band", "penetrations", "spring-joined",
                       "detected pairs", "fell through", "over table", "displacement / L, median", "95th percentile",
                       "layer gap / L", "max strain", "frozen after step 10", "end overlaps"]))
    s.append("\n" + step_guarantees(rep["radius_sweep"]) + "\n")  # every run, with contact or not
    s.append("\n" + twin_agreement(rep["radius_sweep"], "the CUDA simulator" if run["simulator"] else run["device"])
             + "\n")
    notes = [cfg.sweep_left_out] if cfg.sweep_left_out else []
    if silent:
        notes.append(f"{', '.join(silent)} never touched itself in its steps at this size, so it is left out.")
    if notes:
        s.append("\n" + " ".join(notes) + "\n")
    s.append("\nPenetration against R: " + "; ".join(V.penetration_falls(sweep, sc)
                                                    for sc in dict.fromkeys(r["scene"] for r in sweep))
             + f" (sqrt(2)/4 = {V.CLAIMED:.3f}; the paper's 'good' band starts at 0.3).\n")
    if "sweep" in figs:
        s.append(f"\n![radius sweep]({figs['sweep']})\n\n*Figure: left, penetrations against R/L (response on; "
                 "symmetric log scale, 0 at the bottom); right, each run's final shape against its scene's run at "
                 "R = 0.35 L (median and 95th percentile displacement over L; the drape's layer gap where no shapes "
                 "were compared); grey dotted: Table 1's band edges, dashed: sqrt(2)/4.*\n")
    for (kind, scene), name in ((k, v) for k, v in figs.items() if isinstance(k, tuple) and k[0] == "shapes"):
        s.append(f"\n![{scene} at each R]({name})\n\n*Figure: {scene}, the final shape at each swept R side by side, "
                 "on common axes, coloured by each particle's displacement from the run at R = 0.35 L (the good "
                 "band's): Table 1's rows as a reader sees them.*\n")
    s.append("\n")
    s += _sentences(verdicts, S_SWEEP)
    return s





def timing_section(rep: dict, figs: dict) -> list[str]:
    """Section 5: time per frame against n (Fig. 12), and the work per thread of the count pass."""
    verdicts = rep["verdicts"]
    s = [f"## {S_TIMING}\n"]
    for k, data in enumerate(rep["timing"]):
        kind = "CPU times, not GPU times" if data["simulator"] else "GPU"
        s.append(f"![timing]({figs[('timing', k)]})\n\n*Figure: detection time per frame against n, {data['device']} "
                 f"({kind}), {data['date']}, source: {data['source']}; Fig. 12's folded sheet, R = 0.4 L, one panel a "
                 "family of methods. The all-pairs passes (the hierarchy among them: on a folded sheet it flags every "
                 "particle) stop where a run caps them, their n^2 having taken over; the quadtree on large frames "
                 "where it can cull is Section 8. Log-log slopes over the whole range: "
                 + ", ".join(f"{m} {v:.2f}" for m, v in data["slopes"].items()) + ".*\n")
        s += regimes_lines(data)
    w = rep.get("work_per_thread")
    if not w:
        return s + ["\n"] + _sentences(verdicts, S_TIMING)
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
    return s


def real_frames_section(rep: dict) -> list[str]:
    """Section 6: the cloth-funnel frames against their exact answers, one global R against a local one."""
    r = rep.get("real_frames")
    s = [f"## {S_REAL}\n"]
    if not r:
        s.append(NOT_RUN)
    elif "skipped" in r:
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
    return s


def appendix(out: Path) -> list[str]:
    """The stored benchmark in full."""
    return [f"## {S_APPENDIX}\n"] + bench_appendix(out)


# ---------------------------------------------------------------- closing sentences -------------------------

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


def real_frames_summary(r) -> str:
    """Section 6's closing sentence: the best recall of each scheme, and the local R/L the collisions need."""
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
