"""The validation report: does the particle method do what Ji & Liu (2011) claim?

    python -m validation.report [--quick] [--out DIR] [--seed N] [--jobs N] [--config NAME] [--plan] [--force]
    python -m validation.report --merge DIR [DIR ...] --out DIR

It opens with a table of verdicts (each claim of the paper, what this run measured, holds / holds in
part / does not hold, and the section with the numbers); every section then ends with a sentence
computed from its numbers.  Writes ``report.md``, ``report.json`` (the same numbers; ``verdicts`` is
the table) and the figures into ``--out``, by default ``out/report/``, which git ignores; the
reference copy committed in ``figures/`` is rewritten only on purpose, with ``--out figures``.

On a CUDA GPU it runs the full-size configuration (the paper's 24K curtain drawn aside on its rail in
the radius sweep); without one the same kernels run in the CUDA simulator at reduced sizes where every
scene still collides, and the report says so at the top.  A ``gpu`` configuration asked for on a machine
without a GPU is refused (exit status 2) unless ``--force`` is added: in the simulator it would take hours.
``--merge`` makes one report of several runs' folders (the reference report is ``gpu`` and
``gpu-extended`` merged), measuring nothing.  Every size, step count and radius is in
``validation/report/config.py``; ``--plan`` prints what a run will do and how long it should take.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import kernels
from validation.cli import check_output_folder, positive_int
from validation.report import config as rc
from validation.report.markdown import SECTION_OF_TASK
from validation.report.measures import add_deviations, load_shapes, save_shapes
from validation.report.pool import Task, build_tasks, collect, final_shapes, run_tasks, timed_tasks_of
from validation.report.render import report_markdown, write_figures
from validation.report.stored import FIGURES, ROOT, timing_sweeps
from validation.report.verdicts import compute_verdicts

SHAPES = "final_shapes.npz"  # the runs' final shapes, subsampled: the pictures' and --merge's source

DEFAULT_OUT = ROOT / "out" / "report"  # untracked (.gitignore): a run never dirties the checkout
DEFAULT_SEED = 2011  # the paper's year; --seed varies it (the random cloud of Section 1 is the only random input)


def main(argv=None):
    """The plan, then every task, then report.json, report.md and the figures in ``--out``."""
    args = parse_args(argv)
    if args.merge:
        merge_main(args, argv)
        return
    jobs = args.jobs or default_jobs()
    cfg = rc.CONFIGS[args.config or rc.default_name(kernels.IS_SIMULATOR, args.quick)]
    if args.plan:
        print_plan(cfg, jobs, kernels.IS_SIMULATOR)
        return
    print(where_line(cfg, args.force))
    print_plan(cfg, jobs, kernels.IS_SIMULATOR)
    t0 = time.time()
    run = run_record(cfg, args, jobs, argv)
    tasks = measure(cfg, args.seed, jobs, run, args.out)
    report = assemble(run, tasks, t0, args.out)
    write_report(report, cfg, args.out)


def where_line(cfg: rc.ReportConfig, forced: bool) -> str:
    """The one line a run starts with: where the kernels run, and at which sizes."""
    if not kernels.IS_SIMULATOR:
        return f"running on GPU: {kernels.device_name()}; configuration '{cfg.name}'"
    if cfg.name in rc.GPU_CONFIGS:
        return (f"running in the CUDA simulator on the CPU with configuration '{cfg.name}' at its full GPU sizes "
                f"(--force): expect hours; its timings are CPU times, not GPU timings")
    return (f"running in the CUDA simulator on the CPU with configuration '{cfg.name}' (the sizes of "
            "validation/report/config.py for the simulator); its timings are CPU times, not GPU timings")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m validation.report", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="configurations (sizes, steps, radii, per-step costs): validation/report/config.py\n"
               f"  {', '.join(rc.CONFIGS)}; the default is 'gpu' on a CUDA GPU, 'simulator' without one\n"
               "  (with --quick: their '-quick' versions)")
    ap.add_argument("--quick", action="store_true",
                    help="the smallest meaningful run (about a minute on 2 CPU cores in the simulator); the claims its "
                         "sizes cannot decide say 'not measured at quick sizes'")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT,
                    help="folder for report.md, report.json and the figures (default: out/report/, untracked; "
                         "--out figures rewrites the committed reference report)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED,
                    help=f"seed of the random cloud compared with FCL, the run's one random input (default {DEFAULT_SEED})")
    ap.add_argument("--config", choices=tuple(rc.CONFIGS), default=None,
                    help="run this configuration instead of the device's default")
    ap.add_argument("--jobs", type=positive_int, default=None,
                    help="worker processes for the scenes, worst cases and frames (default: the CPU count, at most 8; "
                         "1 runs everything in this process)")
    ap.add_argument("--plan", action="store_true",
                    help="print what the configuration runs and its estimated duration, then stop (runs nothing)")
    ap.add_argument("--force", action="store_true",
                    help="run a gpu configuration in the CUDA simulator anyway (hours; refused without this)")
    ap.add_argument("--merge", type=Path, nargs="+", default=None, metavar="DIR",
                    help="make one report of the runs written into these folders (each with its report.json), "
                         "measuring nothing: how the reference report joins 'gpu' and 'gpu-extended'")
    args = ap.parse_args(argv)
    if args.merge:
        for folder in args.merge:
            if not (folder / "report.json").is_file():
                refuse(f"--merge: {folder / 'report.json'} not found")
    if args.quick and args.config:
        refuse("--quick picks a configuration itself (its '-quick' version): give --quick or --config, not both")
    name = args.config or rc.default_name(kernels.IS_SIMULATOR, args.quick)
    if not args.plan and not args.merge and kernels.IS_SIMULATOR and name in rc.GPU_CONFIGS and not args.force:
        refuse(f"configuration '{name}' is sized for a GPU and this machine has none (the CUDA simulator would take "
               "hours): use --config simulator, or add --force")
    if not args.plan:
        check_output_folder(ap, args.out)
    return args


def refuse(message: str) -> None:
    """One line on stderr and exit status 2, before any work (``validation.cli``'s convention)."""
    print(f"python -m validation.report: error: {message}", file=sys.stderr)
    raise SystemExit(2)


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
        truth = "every step" if run.truth_every == 1 else f"every {run.truth_every}th step and the last"
        print(f"  radius sweep:   {run.label} {run.size} (n = {run.n}), {run.steps} steps at each R/L of "
              f"{[round(r, 4) for r in cfg.radii_of(run)]}, the triangle truth {truth}")
    if "timing" in cfg.tasks:
        cap = "" if cfg.all_pairs_up_to is None else f", the all-pairs passes up to {cfg.all_pairs_up_to}"
        print(f"  Fig. 12 sizes {list(cfg.timing_sizes)}{cap}, {cfg.timing_repeats} repeats")
    if "fcl" in cfg.tasks:
        print(f"  FCL {cfg.fcl_n} particles")
    if cfg.step_timing and "step_timing" in cfg.tasks:
        st = cfg.step_timing
        print(f"  cloth step:     {st.run.label} {st.run.size} (n = {st.run.n}), {st.steps} steps at R/L {st.r_over_l}")
    if cfg.quadtree and "quadtree" in cfg.tasks:
        q = cfg.quadtree
        print(f"  quadtree:       sizes {list(q.sizes)}, leaf sizes {list(q.leaf_sizes)}, {100 * q.folded_share:g}% "
              "folded over")
    if cfg.time_step and "time_step" in cfg.tasks:
        t = cfg.time_step
        print(f"  time step:      {t.run.label} {t.run.size}, dt {[f'1/{1 / d:.0f}' for d in t.dts]} over "
              f"{t.sim_time} s at R/L {t.r_over_l}")
    print("estimated from the per-step costs in config.COSTS:")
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


def run_record(cfg: rc.ReportConfig, args: argparse.Namespace, jobs: int, argv) -> dict:
    """The run, as report.json's ``run`` and report.md's first line say it (its seconds come at the end)."""
    return {"date": datetime.datetime.now().isoformat(timespec="seconds"), "device": kernels.device_name(),
            "simulator": kernels.IS_SIMULATOR, "config": cfg.name, "quick": cfg.name.endswith("-quick"),
            "seed": args.seed,
            "jobs": jobs, "commit": git_commit(), "python": platform.python_version(),
            "command": "python -m validation.report " + " ".join(sys.argv[1:] if argv is None else argv)}


def measure(cfg: rc.ReportConfig, seed: int, jobs: int, run: dict, out: Path) -> list[Task]:
    """Every task of the configuration, run; report.json is written after each one, so that a run cut short
    keeps what it measured.  On a GPU the timed tasks run last and alone, not beside other work."""
    timing_in_pool = timing_shares_workers(kernels.IS_SIMULATOR, jobs)
    tasks = build_tasks(cfg, seed, timing_in_pool)

    def save(_task=None):
        partial = {"run": run, "finished": [list(t.key) for t in tasks if t.result is not None]}
        (out / "report.json").write_text(json.dumps(partial | collect(tasks, partial_ok=True), indent=1,
                                                    default=float))
    run_tasks(tasks, jobs, on_done=save)
    if not timing_in_pool:
        for timed in timed_tasks_of(cfg):
            run_tasks([timed], 1)
            tasks.append(timed)
            save()
    return tasks


def section_seconds(tasks: list[Task]) -> list[dict]:
    """Per section: its tasks, their seconds added up (what one worker would take) and the wall-clock span from
    the first one's start to the last one's end (what the run took for it, the workers sharing it)."""
    out = {}
    for t in tasks:
        if t.seconds is None:
            continue
        section = SECTION_OF_TASK[t.key[0]]
        rec = out.setdefault(section, {"section": section, "tasks": 0, "task_seconds": 0.0, "start": t.started,
                                       "end": t.started + t.seconds})
        rec["tasks"] += 1
        rec["task_seconds"] += t.seconds
        rec["start"], rec["end"] = min(rec["start"], t.started), max(rec["end"], t.started + t.seconds)
    return [{"section": r["section"], "tasks": r["tasks"], "task_seconds": round(r["task_seconds"], 1),
             "wall_seconds": round(r["end"] - r["start"], 1)}
            for r in sorted(out.values(), key=lambda r: int(r["section"].split(".")[0]))]


def assemble(run: dict, tasks: list[Task], t0: float, out: Path | None = None) -> dict:
    """report.json's content: the run, each section's numbers (the final shapes' distortion against the good band's
    run and across time steps included), the Fig. 12 sweeps (the stored GPU runs and this run's) and the
    verdicts; the final shapes themselves go to ``out/final_shapes.npz`` for the pictures and --merge."""
    report = {"run": run} | collect(tasks)
    shapes = final_shapes(tasks)
    add_final_shape_numbers(report, shapes)
    if out is not None and shapes:
        save_shapes(out / SHAPES, shapes)
    records = report.pop("timing_records", None)
    this_run = None if records is None else {
        "device": kernels.device_name(), "date": datetime.date.today().isoformat(), "simulator": kernels.IS_SIMULATOR,
        "records": records, "source": "this run"}
    report["timing"] = timing_sweeps(this_run)
    run["seconds"] = round(time.time() - t0, 1)
    # measured against estimated, per task: what to plug into config.COSTS for this machine
    run["task_seconds"] = [{"task": " ".join(map(str, t.key)), "estimated": round(t.est_s, 1),
                            "measured": round(t.seconds, 1)} for t in tasks if t.seconds is not None]
    run["section_seconds"] = section_seconds(tasks)
    report["verdicts"] = [v.as_record() for v in compute_verdicts(report)]
    return report


def add_final_shape_numbers(report: dict, shapes: dict) -> None:
    """Each sweep run's final shape against its scene's run in the good band; each time step's against the
    smallest dt's."""
    sweep = {(scene, value): (s["x"], s["rest_length"]) for (kind, scene, value), s in shapes.items() if kind == "sweep"}
    add_deviations(report.get("radius_sweep", []), sweep)
    steps = {(scene, value): (s["x"], s["rest_length"]) for (kind, scene, value), s in shapes.items()
             if kind == "time_step"}
    add_deviations(report.get("time_step", []), steps, key="dt", reference=lambda dts: min(dts) if dts else None)


def write_report(report: dict, cfg: rc.ReportConfig, out: Path, shapes_from: list[Path] | None = None) -> None:
    sources, shapes = shapes_from or [out], {}
    for folder in sources:
        if (folder / SHAPES).exists():
            shapes.update(load_shapes(folder / SHAPES))
    if shapes and all(folder.resolve() != out.resolve() for folder in sources):
        save_shapes(out / SHAPES, shapes)
    figures = write_figures(report, out, shapes)
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    (out / "report.md").write_text(report_markdown(report, figures, out, cfg))
    copied = out.resolve() != FIGURES.resolve()  # the stored pictures it shows are copied beside it
    pictures = len([p for p in out.iterdir() if p.suffix in (".png", ".gif")]) if copied else len(figures)
    stored = (f" (and {pictures - len(figures)} stored pictures it shows, copied beside it)"
              if pictures > len(figures) else "")
    print(f"wrote {out / 'report.md'}, report.json and {len(figures)} figures of this run{stored} in "
          f"{report['run']['seconds']} s")
    for rec in report["run"].get("section_seconds", []):
        print(f"  {rec['section']:<58} {rec['wall_seconds']:7.1f} s wall ({rec['tasks']} tasks, "
              f"{rec['task_seconds']:.1f} s of work)")


# ---------------------------------------------------------------- --merge ----------------------------------

def merge_reports(reports: list[dict]) -> dict:
    """One report of several runs' (each a report.json's content): each section's numbers from the run that has
    them (the later where two do), the Fig. 12 sweeps of the runs joined into one 'this run' sweep (a later run's
    record of a method and n replacing an earlier one's), the runs listed in ``run``, the verdicts computed anew."""
    out: dict = {}
    for rep in reports:
        for key, value in rep.items():
            if key in ("run", "timing", "verdicts", "finished") or value in (None, [], {}):
                continue
            out[key] = value
    records: dict = {}
    stored: dict = {}
    these = []
    for rep in reports:
        for sweep in rep.get("timing", []):
            if sweep["source"] == "this run":
                for r in sweep["records"]:
                    records[(r["method"], r["n"])] = dict(r)
                these.append(sweep)
            else:
                stored[sweep["source"]] = sweep
    runs = [rep["run"] for rep in reports]
    last = runs[-1]
    out["run"] = {"date": max(r["date"] for r in runs), "device": last["device"],
                  "simulator": any(r["simulator"] for r in runs), "config": " + ".join(r["config"] for r in runs),
                  "quick": any(r.get("quick") for r in runs), "seed": runs[0]["seed"],
                  "jobs": max(r["jobs"] for r in runs), "commit": " / ".join(dict.fromkeys(r["commit"] for r in runs)),
                  "python": last.get("python"), "seconds": round(sum(r.get("seconds", 0) for r in runs), 1),
                  "command": "python -m validation.report --merge (" + "; ".join(r["command"] for r in runs) + ")",
                  "merged": runs,
                  "section_seconds": [dict(s, config=r["config"]) for r in runs for s in r.get("section_seconds", [])]}
    timing = list(stored.values())
    if records:
        timing.append({"device": these[-1]["device"], "date": max(d["date"] for d in these),
                       "simulator": any(d["simulator"] for d in these),
                       "records": sorted(records.values(), key=lambda r: (r["method"], r["n"])), "source": "this run"})
    for sweep in timing:
        sweep.pop("slopes", None)
    out["timing"] = timing_sweeps(None) if not timing else _with_slopes(timing)
    out["verdicts"] = [v.as_record() for v in compute_verdicts(out)]
    return out


def _with_slopes(timing: list[dict]) -> list[dict]:
    from validation.runs import loglog_slope

    for data in timing:
        methods = sorted({r["method"] for r in data["records"]})
        data["slopes"] = {}
        for m in methods:
            rs = sorted((r for r in data["records"] if r["method"] == m), key=lambda r: r["n"])
            data["slopes"][m] = loglog_slope([r["n"] for r in rs], [r["stage_ms"]["total"] - r["stage_ms"].get(
                "upload", 0.0) for r in rs])
    return timing


def merge_main(args: argparse.Namespace, argv) -> None:
    reports = [json.loads((folder / "report.json").read_text()) for folder in args.merge]
    merged = merge_reports(reports)
    merged["run"]["command"] = ("python -m validation.report " + " ".join(sys.argv[1:] if argv is None else argv)
                                + " (" + "; ".join(r["run"]["command"] for r in reports) + ")")
    cfg = rc.CONFIGS.get(reports[0]["run"]["config"], rc.GPU)
    write_report(merged, cfg, args.out, shapes_from=list(args.merge))
