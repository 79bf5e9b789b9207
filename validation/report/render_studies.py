"""report.md's later sections: the cloth step's detection share and rate (7), the quadtree (8), the time step (9),
the design statements and the claims not tested (10); and the sentences every section closes with."""

from __future__ import annotations

from validation.report.markdown import S_DESIGN, S_DT, S_QUADTREE, S_STEP, md_table
from validation.report.verdict_core import BY_CONSTRUCTION, UNTESTED, Verdict
from validation.report.verdicts_timing import LARGE_N, LINEAR_SLOPE, QUADRATIC_SLOPE, regimes, series

NOT_RUN = "Not run in this configuration (its verdicts say 'not measured').\n"


def sentences(verdicts, section) -> list[str]:
    """The closing sentences of a section: its verdicts'."""
    return [Verdict(**v).sentence() + "\n" for v in verdicts if v["section"] == section]


def regimes_lines(data: dict) -> list[str]:
    """Under a Fig. 12 figure: per method, where its time is linear and where n^2 takes over."""
    rows = []
    for method in sorted({r["method"] for r in data["records"]}):
        ns, ms = series(data["records"], method)
        if len(ns) < 2:
            continue
        reg = regimes(ns, ms)
        rows.append({"method": f"`{method}`", "sizes": f"{int(ns[0])}..{int(ns[-1])}",
                     "slopes": ", ".join(f"{s:.2f}" for _, _, s in reg["slopes"]),
                     "linear": f"up to {reg['linear_to']}" if reg["linear_to"] else "no",
                     "quadratic": f"from {reg['quadratic_from']}" if reg["quadratic_from"] else "-"})
    if not rows:
        return []
    return [f"\nRegimes of {data['device']}'s sweep ({data['source']}): local log-log slopes between consecutive sizes; "
            f"*linear* while every one is at most {LINEAR_SLOPE}, *n^2* from where every later one is at least "
            f"{QUADRATIC_SLOPE}" + ("" if data["simulator"] else f" (an all-pairs pass shows its n^2 on a GPU only "
                                                               f"from about {LARGE_N // 1000}K)") + ":\n\n",
            md_table(rows, ["method", "sizes", "slopes", "linear", "quadratic"],
                     ["method", "n", "local slopes", "linear", "n^2"]) + "\n"]


def step_section(rep: dict) -> list[str]:
    """Section 7: the cloth step timed, and its detection alone on the same frame."""
    s = [f"## {S_STEP}\n"]
    st = rep.get("step_timing")
    if not st:
        return s + [NOT_RUN] + sentences(rep["verdicts"], S_STEP)
    kind = "CPU times of the simulated kernels, not GPU times" if st["simulator"] else "GPU"
    s.append(f"The {st['scene']} of {st['n']} particles at R = {st['R_over_L']:g} L, {st['steps']} steps on "
             f"{st['device']} ({kind}): the median step after the first ten (compilation and capture), "
             f"`step()` without reading positions back ({'one CUDA graph a step' if st.get('uses_graph') else 'eager launches'}, "
             f"detection `{st['method']}` inside it). Then the last step's frame detected alone as the step detects it, "
             "twice (the candidates at R (1 + margin), the check at R; `DetectGraph`), and the triangle workload "
             "on the same frame, twice, what a step detecting with triangles would pay instead.\n")
    s.append(md_table([{"step": st["step_ms_median"], "detect": st["detect_ms_per_step"],
                        "share": st["detect_ms_per_step"] / st["step_ms_median"], "tri": st["triangles_ms_per_step"],
                        "pairs": st["pairs_last_step"]}], ["step", "detect", "share", "tri", "pairs"],
                      ["ms a step", "detection ms a step", "detection's share", "triangle workload ms a step",
                       "pairs in the last step"]))
    return s + ["\n"] + sentences(rep["verdicts"], S_STEP)


def quadtree_section(rep: dict) -> list[str]:
    """Section 8: the quadtree's culling, refit and depth on partly folded sheets."""
    s = [f"## {S_QUADTREE}\n"]
    q = rep.get("quadtree")
    if not q:
        return s + [NOT_RUN] + sentences(rep["verdicts"], S_QUADTREE)
    kind = "CPU times of the simulated kernels, not GPU times" if q["simulator"] else "GPU"
    s.append(f"Sheets in two layers of one grid, {100 * q['contact_share']:.0f}% of the cloth lying over the other "
             f"layer (the rest touches only its own neighbours), R = 0.4 L, on {q['device']} ({kind}). *Leaf*: the "
             "block size at which the traversal stops and a particle tests the block's particles directly (1 is the "
             "deepest traversal). *Flagged*: the particles the traversal passes on to the balanced passes, exactly "
             "those of some candidate pair, whatever the depth. *Refit*: the bottom-up update of the fixed tree's "
             "boxes.\n")
    rows = []
    for r in q["records"]:
        st = r["stage_ms"]
        rows.append({"n": r["n"], "leaf": r["leaf_size"], "flagged": r["flagged"], "culled": 1 - r["flagged"] / r["n"],
                     "refit": st.get("refit"), "traverse": st.get("traverse"), "compact": st.get("compact"),
                     "passes": sum(st.get(k, 0.0) for k in ("count", "scan", "read_total", "emit")),
                     "frame": r["frame_ms"]})
    s.append(md_table(rows, ["n", "leaf", "flagged", "culled", "refit", "traverse", "compact", "passes", "frame"],
                      ["n", "leaf", "flagged", "culled", "refit ms", "traverse ms", "compact ms",
                       "balanced passes ms", "frame ms"]))
    if q.get("balanced"):
        s.append("\nThe balanced passes over every particle, the same frames: " + ", ".join(
            f"{b['frame_ms']:.3g} ms at n = {b['n']}" for b in q["balanced"]) + ".\n")
    return s + ["\n"] + sentences(rep["verdicts"], S_QUADTREE)


def time_step_section(rep: dict) -> list[str]:
    """Section 9: one scene at one R over the same simulated time at several dt."""
    s = [f"## {S_DT}\n"]
    rs = rep.get("time_step")
    if not rs:
        return s + [NOT_RUN] + sentences(rep["verdicts"], S_DT)
    r0 = rs[0]
    s.append(f"The {r0['scene']} of {r0['n']} particles at R = {r0['R_over_L']:g} L, {r0['sim_time']:g} s of simulated "
             "time at each dt (the springs' stiffness chosen for each dt, as every cloth's is: a stable explicit step "
             "needs softer springs at a larger dt, and the strain limiter holds the rest). *Penetrations*: true "
             "triangle collisions between elements no spring joins; *displacement*: the final shape against the "
             "smallest dt's, over L.\n")
    rows = [dict(r, dt_text=f"1/{1 / r['dt']:.0f}") for r in rs]
    s.append(md_table(rows, ["dt_text", "steps", "penetrations_far", "penetrations_spring_joined", "detected_pairs",
                             "max_strain", "frozen_after_step_10", "end_overlaps_total", "dev_median_over_L",
                             "dev_p95_over_L"],
                      ["dt (s)", "steps", "penetrations", "spring-joined", "detected pairs", "max strain",
                       "frozen after step 10", "end overlaps", "displacement / L, median", "95th percentile"]))
    return s + ["\n"] + sentences(rep["verdicts"], S_DT)


def design_section(rep: dict) -> list[str]:
    """Section 10: the statements that hold by construction (with the code that enforces each) and the claims
    nothing here can test (with the reason); every other claim has a rule in its own section."""
    s = [f"## {S_DESIGN}\n",
         "A design statement that the code enforces needs no measurement: it holds by construction, and the table "
         "names the code. A claim nothing here can measure is recorded as not tested, with its reason.\n"]
    rows = [v for v in rep["verdicts"] if v["verdict"] in (BY_CONSTRUCTION, UNTESTED)]
    s.append(md_table([{"claim": v["claim"], "verdict": f"**{v['verdict']}**",
                        "why": v["measured"] + (f" (`{v['code']}`)" if v.get("code") else "")} for v in rows],
                      ["claim", "verdict", "why"], ["claim of the paper", "verdict", "how, or why not"]))
    return s + ["\n"] + sentences(rep["verdicts"], S_DESIGN)
