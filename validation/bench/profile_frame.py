"""Per-node GPU time of a captured detection frame, measured by Nsight Compute (``ncu``) on a GPU.

    python -m validation.bench.profile_frame [--sizes 24000,1000000] [--method spatial-hash] [--frames 5] [--out DIR]

Runs itself under ``ncu --metrics gpu__time_duration.sum`` (one metric: one pass, so each kernel is
timed as it runs, replayed from the frame's CUDA graph node by node), then reads ncu's CSV and writes,
per size, each kernel's median duration over ``--frames`` frames in launch order:
``DIR/profile_<device>.json`` and a Markdown table on stdout (``figures/PERF_NOTES.md`` keeps one).
The frames are the Fig. 12 folded sheet (every particle in contact), checked against ``detect`` first.
Needs a GPU and ``ncu`` on the PATH; it says so and exits 2 otherwise.

    python -m validation.bench.profile_frame --detail --sizes 1000000 [--method spatial-hash] [--out DIR]

profiles instead the walk (the frame's costliest node) of one replayed frame with ncu's sections on what
limits a kernel (speed of light, occupancy, launch statistics, warp states, scheduler, memory workload) and
appends ncu's report, as text, to ``DIR/walk_detail_<device>.txt``; with ``--count-version v6`` (any of
``kernels.count_tiled.COUNT_VERSIONS``) the same sections on the all-pairs count pass of that version, once,
on the folded sheet of that size.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from validation import cli

UNITS = {"nsecond": 1e-3, "ns": 1e-3, "usecond": 1.0, "us": 1.0, "msecond": 1e3, "ms": 1e3, "second": 1e6}


def run_frames(sizes, method: str, frames: int) -> None:
    """The profiled process: a few captured frames per size, each preceded by a marker kernel."""
    import kernels
    from kernels.frame_graph import DetectGraph
    from kernels.roofline import touch_one
    from numba import cuda
    from validation.bench.fig12 import sheet_of

    marker = cuda.to_device(np.zeros(4, np.float32))
    for n_target in sizes:
        x0, x1, springs, _ = sheet_of(n_target)
        table = kernels.ExclusionTable(springs, len(x0))
        graph = DetectGraph(len(x0), 0.004, method, exclude=table)
        got = graph.run(x0, x1).to_host()
        want = kernels.detect(x0, x1, 0.004, method=method, exclude=table, origin=got.origin)
        if not np.array_equal(got.candidates, want.candidates):
            raise SystemExit(f"the captured frame differs from detect at n = {len(x0)}: not profiled")
        graph.run()
        for _ in range(frames):
            touch_one[1, 32](marker)  # a kernel whose name separates the frames in ncu's list
            graph.run()
        touch_one[1, 32](marker)  # ends the last frame: the next size's set-up kernels come after it
        cuda.synchronize()
        print(f"profiled n = {len(x0)}: {len(got.candidates)} candidates, graph: {graph.uses_graph}", flush=True)


def short_name(kernel: str) -> str:
    """numba's mangled names hold the Python name: cudapy::kernels::spatial_hash::hash_cells[abi:...]"""
    m = re.search(r"(\w+)\$?\d*\[abi|(\w+)(?:\$\d+)?\(|::(\w+)\[", kernel)
    names = re.findall(r"[A-Za-z_][A-Za-z0-9_]{3,}", kernel)
    if m:
        return next(g for g in m.groups() if g)
    return names[-1] if names else kernel


def per_node(ncu_stdout: str, frames: int, device: str, method: str, date: str) -> list[dict]:
    """One record per profiled size from ``ncu --csv`` output: each kernel's median over the size's frames.

    The profiled process prints ``profiled n = N`` once per size (N: the sheet's real particle count, which the
    requested size only approximates) and launches ``touch_one`` before each frame and after its last one, so a
    frame is the kernels between two markers (what follows a size's last marker is the next size's set-up:
    checking against ``detect``, capturing).  Frames of one size must list the same kernels in the same order
    (a graph replays the same nodes): anything else is ValueError, not a median of unlike kernels."""
    sizes = [int(n) for n in re.findall(r"profiled n = (\d+)", ncu_stdout)]
    text = ncu_stdout[ncu_stdout.find('"ID"'):]
    rows = [r for r in csv.DictReader(io.StringIO(text)) if r.get("Metric Name") == "gpu__time_duration.sum"]
    found, frame = [], None
    for r in rows:
        name = short_name(r["Kernel Name"])
        if r["Metric Unit"] not in UNITS:
            raise ValueError(f"ncu gave a duration in {r['Metric Unit']!r}, not one of {sorted(UNITS)}")
        us = float(r["Metric Value"].replace(",", "")) * UNITS[r["Metric Unit"]]
        launch = f"{r.get('Grid Size', '?')} x {r.get('Block Size', '?')}"
        if name == "touch_one":
            frame = []
            found.append(frame)
        elif frame is not None:
            frame.append((name, launch, us))
    if len(found) != (frames + 1) * len(sizes):
        raise ValueError(f"ncu listed {len(found)} markers, expected {frames + 1} for each of the sizes {sizes}")
    records = []
    for k, n in enumerate(sizes):
        mine = found[k * (frames + 1):(k + 1) * (frames + 1) - 1]
        if not mine[0]:
            raise ValueError(f"ncu listed no kernel between the markers of n = {n} (graph nodes not profiled?)")
        if any([f[:2] for f in frame] != [f[:2] for f in mine[0]] for frame in mine):
            raise ValueError(f"the frames of n = {n} did not run the same kernels: {[len(f) for f in mine]} nodes")
        nodes = [{"kernel": name, "launch": launch, "us": float(np.median([f[i][2] for f in mine]))}
                 for i, (name, launch, _) in enumerate(mine[0])]
        records.append({"device": device, "date": date, "method": method, "n": n, "frames": len(mine),
                        "kernels": len(nodes), "total_us": sum(x["us"] for x in nodes), "nodes": nodes})
    return records


def table(records) -> str:
    lines = []
    for rec in records:
        cap = rec.get("walk_max_registers")
        lines.append(f"\n{rec['method']}, folded sheet, n = {rec['n']} ({rec['device']}, {rec['date'][:10]}): "
                     f"{rec['kernels']} kernels, {rec['total_us']:.1f} us of kernel time (medians of "
                     f"{rec['frames']} frames; the walk "
                     + (f"capped at {cap} registers" if cap else "without a register cap") + ")\n")
        lines.append("| # | kernel | grid x block | us |\n| --- | --- | --- | --- |")
        for k, node in enumerate(rec["nodes"]):
            lines.append(f"| {k} | `{node['kernel']}` | {node['launch']} | {node['us']:.1f} |")
    return "\n".join(lines)


DETAIL_SECTIONS = ("SpeedOfLight", "Occupancy", "LaunchStats", "WarpStateStats", "SchedulerStats",
                   "MemoryWorkloadAnalysis")


def run_count(n_target: int, version: str) -> None:
    """The profiled process of ``--count-version``: that version's count pass, once, on the folded sheet."""
    from numba import cuda

    from kernels.count_tiled import launch_count_version
    from validation.bench.frames import Frame, device_boxes

    frame = Frame("folded", n_target, 0)
    d_lo, d_hi = device_boxes(frame)
    d_counts = cuda.device_array(frame.n, np.int32)
    launch_count_version(version, d_lo, d_hi, frame.table.d_off, frame.table.d_nbr, d_counts)
    cuda.synchronize()
    print(f"profiled the count pass {version} at n = {frame.n}: {int(d_counts.copy_to_host().sum())} candidates",
          flush=True)


def detail(n: int, method: str, out: Path, count_version: str | None = None) -> int:
    """ncu's sections on the walk kernel of one frame (or on one count pass, ``count_version``); its report (text)
    appended to walk_detail_<device>.txt.

    The profiled process launches the walk eagerly (the first run and ``detect``'s check) before it replays the
    graph: the third walk launched is a graph node's.  A count pass is the only ``count_balanced*`` kernel its
    process launches."""
    import kernels

    sections = [a for name in DETAIL_SECTIONS for a in ("--section", name)]
    target = (["--kernel-name", "regex:count_balanced", "--launch-count", "1"] if count_version else
              ["--kernel-name", "regex:walk_scan_emit", "--launch-skip", "2", "--launch-count", "1"])
    inner = ["--count-version", count_version] if count_version else ["--method", method, "--frames", "1"]
    cmd = ["ncu", *target, "--graph-profiling", "node", *sections, sys.executable, "-m", "validation.bench.profile_frame",
           "--detail", "--inner", "--sizes", str(n), *inner]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, NUMBA_ENABLE_CUDASIM="0"))
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"walk_detail_{cli.device_slug(kernels.device_name())}.txt"
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    with path.open("a") as f:
        what = f"count pass {count_version}" if count_version else method
        f.write(f"\n===== {what}, folded sheet of about {n} particles, {kernels.device_name()}, {stamp}, "
                f"ncu exit {proc.returncode} =====\n{proc.stdout}\n{proc.stderr[-3000:]}\n")
    print(proc.stdout[-6000:])
    print(f"appended to {path}")
    return proc.returncode


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m validation.bench.profile_frame", description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=cli.int_list(minimum=8), default=[24000, 1000000], help="comma-separated particle counts")
    ap.add_argument("--method", default="spatial-hash", help="a graphable method (kernels.GRAPH_METHODS)")
    ap.add_argument("--frames", type=cli.int_between(1, 100), default=5, metavar="N", help="frames per size")
    ap.add_argument("--out", type=Path, default=Path("out"), help="folder for profile_<device>.json")
    ap.add_argument("--detail", action="store_true",
                    help="ncu's sections on the walk of one replayed frame, kept as text (one size)")
    ap.add_argument("--count-version", default=None, help="with --detail: the all-pairs count pass of this version")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.detail and len(args.sizes) != 1:
        ap.error(f"--detail profiles one size, got {args.sizes}")
    from kernels.count_tiled import COUNT_VERSIONS

    if args.count_version is not None and (not args.detail or args.count_version not in COUNT_VERSIONS):
        ap.error(f"--count-version goes with --detail and is one of {COUNT_VERSIONS}, got {args.count_version!r}")
    if args.inner:
        if args.count_version:
            return run_count(args.sizes[0], args.count_version)
        return run_frames(args.sizes, args.method, args.frames)
    import kernels

    if args.method not in kernels.GRAPH_METHODS:
        ap.error(f"--method must be one of {kernels.GRAPH_METHODS}, got {args.method!r}")
    cli.check_output_folder(ap, args.out)
    if kernels.IS_SIMULATOR or shutil.which("ncu") is None:
        print("profile_frame needs a CUDA GPU and Nsight Compute's ncu on the PATH "
              f"({kernels.backend_description()}; ncu: {shutil.which('ncu')})", file=sys.stderr)
        return 2
    if args.detail:
        return detail(args.sizes[0], args.method, args.out, args.count_version)
    cmd = ["ncu", "--csv", "--metrics", "gpu__time_duration.sum", "--print-units", "base",
           "--graph-profiling", "node", sys.executable, "-m", "validation.bench.profile_frame", "--inner",
           "--sizes", ",".join(map(str, args.sizes)), "--method", args.method, "--frames", str(args.frames)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, NUMBA_ENABLE_CUDASIM="0"))
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:], file=sys.stderr)
        return proc.returncode
    args.out.mkdir(parents=True, exist_ok=True)
    slug = cli.device_slug(kernels.device_name())
    try:
        records = per_node(proc.stdout, args.frames, kernels.device_name(), args.method,
                           datetime.datetime.now().isoformat(timespec="seconds"))
        from kernels.spatial_hash import WALK_MAX_REGISTERS
        from kernels.spatial_hash_runs import CELL_FACTOR, EAGER_ENTRY, HALF_SHELL

        for rec in records:  # the profiled process inherits this one's environment, so the same settings
            rec["walk_max_registers"] = WALK_MAX_REGISTERS
            if args.method.startswith("spatial-hash-runs"):
                rec["runs_eager_entry"] = EAGER_ENTRY
                rec["runs_cell_factor"] = CELL_FACTOR
                rec["runs_half_shell"] = HALF_SHELL and CELL_FACTOR == 1
        if len(records) != len(args.sizes):
            raise ValueError(f"ncu's table held {len(records)} of the {len(args.sizes)} sizes")
    except ValueError as err:  # keep what ncu said, so that the device time is not lost with the table
        raw = args.out / f"profile_{slug}_ncu.txt"
        raw.write_text(proc.stdout)
        print(f"profile_frame: {err}; ncu's output is in {raw}", file=sys.stderr)
        return 1
    path = args.out / f"profile_{slug}.json"
    old = json.loads(path.read_text()) if path.exists() else []
    path.write_text(json.dumps(old + records, indent=1))
    print(table(records))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
