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
from validation.report.pool import Task, build_tasks, collect, run_tasks, timing_task_of
from validation.report.render import report_markdown, write_figures
from validation.report.stored import FIGURES, ROOT, timing_sweeps
from validation.report.verdicts import compute_verdicts

DEFAULT_OUT = ROOT / "out" / "report"  # untracked (.gitignore): a run never dirties the checkout
DEFAULT_SEED = 2011  # the paper's year; --seed varies it (the random cloud of Section 1 is the only random input)


def main(argv=None):
    """The plan, then every task, then report.json, report.md and the figures in ``--out``."""
    args = parse_args(argv)
    jobs = args.jobs or default_jobs()
    cfg = rc.CONFIGS[args.config or rc.default_name(kernels.IS_SIMULATOR, args.quick)]
    if args.plan:
        print_plan(cfg, jobs, kernels.IS_SIMULATOR)
        return
    print(kernels.backend_description())
    print_plan(cfg, jobs, kernels.IS_SIMULATOR)
    t0 = time.time()
    run = run_record(cfg, args, jobs, argv)
    tasks = measure(cfg, args.seed, jobs, run, args.out)
    report = assemble(run, tasks, t0)
    write_report(report, cfg, args.out)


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
    ap.add_argument("--jobs", type=positive_int, default=None,
                    help="worker processes for the scenes, worst cases and frames (default: the CPU count, at most 8; "
                         "1 runs everything in this process)")
    ap.add_argument("--plan", action="store_true",
                    help="print what the configuration runs and its estimated duration, then stop (runs nothing)")
    args = ap.parse_args(argv)
    if not args.plan:
        check_output_folder(ap, args.out)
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
            "simulator": kernels.IS_SIMULATOR, "config": cfg.name, "quick": args.quick, "seed": args.seed,
            "jobs": jobs, "commit": git_commit(), "python": platform.python_version(),
            "command": "python -m validation.report " + " ".join(sys.argv[1:] if argv is None else argv)}


def measure(cfg: rc.ReportConfig, seed: int, jobs: int, run: dict, out: Path) -> list[Task]:
    """Every task of the configuration, run; report.json is written after each one, so that a run cut short
    keeps what it measured.  On a GPU the timings run last and alone, not beside other work."""
    timing_in_pool = timing_shares_workers(kernels.IS_SIMULATOR, jobs)
    tasks = build_tasks(cfg, seed, timing_in_pool)

    def save(_task=None):
        partial = {"run": run, "finished": [list(t.key) for t in tasks if t.result is not None]}
        (out / "report.json").write_text(json.dumps(partial | collect(tasks, partial_ok=True), indent=1,
                                                    default=float))
    run_tasks(tasks, jobs, on_done=save)
    if not timing_in_pool:
        timing = timing_task_of(cfg)
        run_tasks([timing], 1)
        tasks.append(timing)
    return tasks


def assemble(run: dict, tasks: list[Task], t0: float) -> dict:
    """report.json's content: the run, each section's numbers, the Fig. 12 sweeps (the stored GPU runs and this
    run's) and the verdicts."""
    report = {"run": run} | collect(tasks)
    this_run = {"device": kernels.device_name(), "date": datetime.date.today().isoformat(),
                "simulator": kernels.IS_SIMULATOR, "records": report.pop("timing_records"), "source": "this run"}
    report["timing"] = timing_sweeps(this_run)
    report["verdicts"] = [v.as_record() for v in compute_verdicts(report)]
    run["seconds"] = round(time.time() - t0, 1)
    # measured against estimated, per task: what to plug into config.COSTS for this machine
    run["task_seconds"] = [{"task": " ".join(map(str, t.key)), "estimated": round(t.est_s, 1),
                            "measured": round(t.seconds, 1)} for t in tasks if t.seconds is not None]
    return report


def write_report(report: dict, cfg: rc.ReportConfig, out: Path) -> None:
    figures = write_figures(report, out)
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    (out / "report.md").write_text(report_markdown(report, figures, out, cfg))
    copied = out.resolve() != FIGURES.resolve()  # the stored pictures it shows are copied beside it
    pictures = len([p for p in out.iterdir() if p.suffix in (".png", ".gif")]) if copied else len(figures)
    stored = (f" (and {pictures - len(figures)} stored pictures it shows, copied beside it)"
              if pictures > len(figures) else "")
    print(f"wrote {out / 'report.md'}, report.json and {len(figures)} figures of this run{stored} in "
          f"{report['run']['seconds']} s")
