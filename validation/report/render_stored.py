"""The report's text on the stored runs (``validation.report.stored`` reads them): Section 4's cloth step on a GPU
and in its float64 twin, Section 5's summary of the benchmark, and the appendix with the benchmark in full;
and the sentence on the cloth step's guarantees, which Section 4 says of this run's sweep too."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from validation.cli import device_slug
from validation.report.markdown import S_APPENDIX, anchor, md_table
from validation.report.stored import (DEFAULT_STRETCH_LIMIT, FIGURES, bench_data, counts_guarantees, device_runs,
                                      open_skips, skipped_who, sweep_label, twin_runs)
from validation.runs import sweep_ratio_lines

CLOTH_STEP_TARGET_MS = {24000: 1.0, 1000000: 20.0}  # issue 15's step-time targets, by particle count


# ---------------------------------------------------------------- the cloth runs ----------------------------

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


def twin_run_name(r) -> str:
    return f"{r['scene']} of {r['n']} particles ({r['steps']} steps, R = {r['radius_over_L']:g} L, {str(r['date'])[:10]})"


def step_guarantees(runs, name=sweep_run_name, stored: bool = False) -> str:
    """One sentence on the cloth step's guarantees over the runs (``Cloth.guarantees``: structural strain
    within the scene's limit, no fail-safe freeze after step 10, no end-of-step overlap), naming (``name``) every
    run that broke one.  The sweep's records, and the stored GPU runs of ``validation.sim.run``, whose
    records name the radius differently (hence ``name``) and, from before the step counted its freezes and
    overlaps, lack those counts: such a run is checked on its strain alone (against the default limit where it
    did not record its own), and is said to be unchecked if its strain held.  ``stored``: the runs are stored
    files of older code (each with its date and the code of its day), so a broken one is said plainly, not in
    bold as a failure of today's code."""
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
    if broken and stored:
        line = (f"In these stored runs, each of the code of its own date, {what[0].lower() + what[1:]} broke in "
                f"{'the one run' if checked == 1 else f'{len(broken)} of the {checked} runs'} checked (older code, "
                "not this run's): " + "; ".join(broken) + ".")
    elif broken:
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


def cloth_runs_section(out: Path, folder: Path | None = None) -> list[str]:
    """Section 4b: the cloth step's stored GPU runs (``python -m validation.sim.run``, kept in ``folder``,
    figures/ by default), a still and the animation of each run that has them (copied beside the report when
    it is written elsewhere)."""
    runs = device_runs(FIGURES if folder is None else folder)
    s = ["### The cloth step on a GPU (stored runs of `python -m validation.sim.run`)\n"]
    if not runs:
        return s + ["No cloth run is stored in `figures/`; `python -m validation.sim.run` on a GPU writes one.\n"] + \
            twin_runs_section(out, folder)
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
    s.append("\n" + step_guarantees([r for _, r in runs], name=stored_run_name, stored=True) + "\n")
    s += ["\n" + line + "\n" for line in sweep_ratio_lines([r for _, r in runs])]
    s += _pictures(runs, out)
    return s + twin_runs_section(out, folder) + ["\n"]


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


def twin_runs_section(out: Path, folder: Path | None = None) -> list[str]:
    """The cloth step of today's code in its float64 twin (``python -m validation.sim.run --engine twin``):
    its guarantees, with its still and animation.  The twin matches the device step particle by particle
    (Section 4), so these are the guarantees a GPU run of the same scene is held to; it has no step time."""
    runs = twin_runs(FIGURES if folder is None else folder)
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
         "\n" + step_guarantees([r for _, r in runs], name=twin_run_name, stored=True) + "\n"]
    return s + _pictures(runs, out)


# ---------------------------------------------------------------- the benchmark -----------------------------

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


def bench_summary_rows(recs) -> list[dict]:
    """One row per frame: the best method and the peers a reader compares it with."""
    rows = []
    for scene in sorted({r["scene"] for r in recs}):
        methods = [r for r in recs if r.get("method") and r["scene"] == scene]
        for n in sorted({r["n"] for r in methods}):
            at = [r for r in methods if r["n"] == n]
            best = min(at, key=lambda r: r["device_ms"])
            def peer(*names):  # the latest record of the first of names measured here (graphs before eager)
                for name in names:
                    found = [p["device_ms"] for p in recs if p.get("peer") == name and p["n"] == n
                             and p["scene"] == scene and p.get("device_ms") and p.get("agrees", True)]
                    if found:
                        return found[-1]
                return None
            eager = next((r["device_ms"] for r in at if r["method"] == "spatial-hash"), None)
            rows.append({"frame": f"{scene} {n}", "candidates": at[0]["candidates"], "best": f"`{best['method']}`",
                         "best_ms": best["device_ms"], "eager": eager, "warp": peer("warp+graph", "warp"),
                         "sort": peer("warp-sort+graph", "warp-sort"), "bvh": peer("warp-bvh+graph", "warp-bvh"),
                         "grid128": peer("warp-grid128+graph", "warp-grid128"), "cupy": peer("cupy")})
    return rows


def one_line_reason(why: str, width: int = 200) -> str:
    """A stored reason as one line of Markdown: terminal colour codes out, the first line of a traceback's
    message, at most ``width`` characters (a compiler error runs to pages)."""
    plain = re.sub(r"\x1b\[[0-9;]*m", "", str(why)).strip()
    first = plain.splitlines()[0] if plain else "?"
    return first if len(first) <= width else first[: width - 3] + "..."


def skip_lines(skipped) -> list[str]:
    """Each distinct reason once, with how many items it hit and which."""
    groups: dict[str, dict[str, list]] = {}
    for k in skipped:
        who = skipped_who(k)
        groups.setdefault(one_line_reason(k["why"]), {}).setdefault(who, []).append(k["n"])
    lines = []
    for why, items in sorted(groups.items(), key=lambda kv: -sum(len(v) for v in kv[1].values())):
        hit = sum(len(v) for v in items.values())
        lines.append(f"- {why}: {hit} item{'s' if hit > 1 else ''} ("
                     + "; ".join(f"{who} at n = {', '.join(map(str, sorted(ns)))}" for who, ns in items.items()) + ")")
    return lines


def bench_summary() -> list[str]:
    """Section 5b: a short table per device of the stored GPU benchmark; its full tables are in the appendix."""
    data = bench_data()
    s = ["### Beyond the paper: the benchmark (`python -m validation.bench`)\n"]
    from validation.bench.records import certification_line  # the device's certified time of impact, one line

    if data is None:
        return s + ["No GPU benchmark is stored (`figures/bench.json`); run `python -m validation.bench` on a GPU.\n",
                    certification_line(None) + "\n"]
    s.append(certification_line(data) + "\n")
    for device in dict.fromkeys(r["device"] for r in data["runs"]):
        runs = [r for r in data["runs"] if r["device"] == device]
        recs = [r for r in data["records"] if r["device"] == device]
        s.append(bench_runs_line(runs, device, recs) + " Times are device_ms: inputs on the GPU, results left "
                 "there.\n")
        s.append(md_table(bench_summary_rows(recs), ["frame", "candidates", "best", "best_ms", "eager", "warp", "sort",
                                                      "bvh", "grid128", "cupy"],
                          ["frame, n", "candidates", "fastest", "its ms", "eager `spatial-hash` ms",
                           "Warp `HashGrid`, tuned, ms", "sort-based grid (Warp) ms", "Warp `Bvh` ms",
                           "Warp `HashGrid` with a 128^3 grid (mis-configured) ms", "CuPy brute force ms"]))
        s.append("\nPeers' times are one CUDA graph a frame where measured so (eager otherwise); they compute the "
                 "candidate pairs only, ours its time of impact too. The 128^3 `HashGrid` is the configuration used "
                 "before issue 33: Warp wraps cell coordinates modulo the dims, so a large frame folds many cells onto "
                 "one; it is kept to show what that setting cost, not as a comparison.\n")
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
    from validation.bench import benchmark as bench  # heavy (the scenes, the peers): only the appendix needs it

    data = bench_data()
    if data is None:
        return ["No stored benchmark.\n"]
    s = []
    for device in dict.fromkeys(r["device"] for r in data["runs"]):
        runs = [r for r in data["runs"] if r["device"] == device]
        png = FIGURES / f"bench_{device_slug(device)}.png"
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
