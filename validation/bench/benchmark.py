"""Benchmark: every detection method and its peers on curtain frames from 4K to 1M particles (issue 5).

    python -m validation.bench [--sizes 4000,24000,96000,384000,1000000] [--repeats 20]
                               [--peers cupy,warp,ckdtree,ipctk,fcl] [--budget-s 45] [--out out/bench]

On a GPU, per size: one frame of ``scenes.curtain(nx, ny)`` (R = 0.4 L, springs
excluded) after ``--settle`` steps of closing the rail, so the folds move and
touch.  Then, in this order:

1. **validation before timing**: the spatial hash's result is checked against
   the float64 reference (``validation.checks``; a k-d tree reference above 6K
   particles), and every other method must return exactly the same slots;
2. **per method**: per-stage medians of ``--repeats`` calls after two warm-ups
   (CUDA events), ``device_ms`` (inputs already on the device, results left
   there, a ``Workspace`` reused: what a GPU simulation loop pays; CUDA events
   around the whole call, stage events off), ``total_ms`` (numpy in, sorted
   numpy out, wall clock), and AABB tests per second for the all-pairs count
   passes;
3. **captured frames**: the ``--graphs`` methods as one CUDA graph per frame
   (``kernels.frame_graph.DetectGraph``), checked against ``detect`` first:
   ``device_ms`` (events around ``run()``: replay, sync, read of m) and
   ``replay_ms`` (back-to-back replays: the GPU's own time per frame);
4. **peers**, same frame, checked first: CuPy brute force (wall clock after a
   synchronize), Warp's tuned HashGrid, its Bvh and a sort-based uniform grid on
   Warp's radix sort, each eager and as one CUDA graph, their pair sets checked
   against the float64 reference and timed with ours' clocks, the grids' cell
   width swept with the best kept (``validation.bench.peer_runs``); scipy's
   cKDTree, ipctk's LBVH and FCL's dynamic AABB tree on the CPU (counts checked);
5. **the roofline**: the GPU's peak AABB-test rate (``kernels.roofline``), the
   cost of one launch, the count pass's versions v1-v3 on their own, a
   block-size sweep of the tiled count pass and a
   leaf-size sweep of the hierarchy (its depth parameter).

A method or peer whose predicted time for all its runs exceeds ``--budget-s``
(from its last size, scaled by n^2 for all-pairs and by n otherwise) is skipped
and the record says so.  Results: ``DIR/bench.json`` (records of other devices
kept), ``DIR/bench_<device>.png`` and a table on stdout.  On a CPU-only
machine it says so, runs the simulator at tiny sizes to prove the code path,
and writes to ``DIR/bench_simulator.json`` instead, never beside GPU numbers.

This module is the run itself (``main``: its arguments, then one ``Run`` job by job, in ``plan``'s order);
the parts are beside it: ``frames`` (the frames), ``timing`` (the clocks and the timing of one method, captured
method or peer), ``sweeps`` (the ceilings and the one-parameter sweeps) and ``records`` (``bench.json``, its
picture, and the report's summary and table, re-exported here).
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path

from tqdm import tqdm

import kernels
from kernels.auto import AUTO
from kernels.count_tiled import COUNT_VERSIONS
from kernels.spatial_hash import WALK_MAX_REGISTERS
from validation import cli
from validation.bench.frames import RADIUS_OVER_L, Frame
from validation.bench.records import figure, merge, plot, summary, table, write  # noqa: F401  (the report's)
from validation.bench.sweeps import (SCAN_SIZES, block_sweep, count_versions, launch_cost, leaf_sweep, roofline,
                                     scan_versions)
from validation.bench.timing import is_all_pairs, run_peer, time_graph, time_method, validate

GPU_SIZES = (24000, 96000, 1000000)  # the main table; 4K and 384K by --sizes
VERSION_SIZES = (96000, 384000)  # the count pass's versions alone, on folded sheets (--sweeps versions)
# the Warp peers (validation.bench.peer_runs): warp is the tuned HashGrid, warp-grid128 the configuration used until
# issue 33, warp-sort the sort-based uniform grid; +graph: captured as one CUDA graph a frame
PEERS = ("cupy", "warp", "warp+graph", "warp-bvh", "warp-bvh+graph", "warp-sort", "warp-sort+graph", "warp-grid128",
         "warp-grid128+graph", "ckdtree", "ipctk", "fcl")
SIM_SIZES = (60, 150)
SWEEPS = ("versions", "blocks", "leaves", "scans", "none")  # --sweeps: the extra measurements
METHODS = kernels.METHODS + kernels.TOPOLOGY_METHODS  # the registry's, timed by default
# --methods and --graphs also take "auto" (kernels.auto: a chooser in front of the registry, not a method of its
# own): timed like a method, its record ("auto", "auto+graph") names the method it picked ("picked")
METHOD_CHOICES = METHODS + (AUTO,)
VERSIONS_JOB = "count versions"


def predicted_s(history: dict, key: str, n: int, runs: int) -> float:
    """Seconds that ``runs`` calls at size n would take, from the last measured size."""
    if key not in history:
        return 0.0
    n_prev, ms_prev, all_pairs = history[key]
    return ms_prev * 1e-3 * runs * (n / n_prev) ** (2 if all_pairs else 1)


def plan(sizes, scenes, gpu_versions: bool) -> list:
    """The run's order: the smallest size first, every scene at it, then (on a GPU) the count versions at
    ``VERSION_SIZES``, then the larger sizes.  A run cut off by its time limit (``bench.json`` is written after
    every job) has then measured the small frames' and the count pass's targets before the 1M frames, whose
    float64 check alone takes a CPU many seconds."""
    sizes = sorted(sizes)
    jobs = [(scene, n) for n in sizes for scene in scenes]
    if gpu_versions:
        jobs.insert(len(scenes), VERSIONS_JOB)
    return jobs


def parse_args(argv=None) -> argparse.Namespace:
    """The command line, checked (argparse's one line and exit status 2 for a bad value, before any work)."""
    from kernels.frame_graph import GRAPH_METHODS

    ap = argparse.ArgumentParser(prog="python -m validation.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=None, type=cli.as_text(cli.int_list(minimum=4)),
                    help="comma-separated particle counts, each at least 4 (default: 24K, 96K and 1M on a GPU)")
    ap.add_argument("--repeats", type=cli.positive_int, default=None,
                    help="timed runs per method (default 20; 1 in the simulator)")
    ap.add_argument("--peers", default=",".join(p for p in PEERS if p != "fcl" and "grid128" not in p),
                    type=cli.as_text(cli.choice_list(PEERS, allow_empty=True)),
                    help=f"comma-separated peers from {','.join(PEERS)} (+graph: captured as one CUDA graph; '' for "
                         "none)")
    ap.add_argument("--sweeps", default="versions", type=cli.as_text(cli.choice_list(SWEEPS, allow_empty=True)),
                    help="extra measurements: versions (the count pass's versions alone at 96K and 384K), blocks "
                         "(block sizes of the tiled count), leaves (the hierarchy's leaf size), scans (the single-pass "
                         "scans alone on the bucket tables of 24K and 1M frames); 'none' for none")
    ap.add_argument("--versions", default=",".join(COUNT_VERSIONS),
                    type=cli.as_text(cli.choice_list(COUNT_VERSIONS)),
                    help="which count-pass versions the versions sweep times (each checked against v1's counts, "
                         "which are always computed)")
    ap.add_argument("--scenes", default="curtain,folded", type=cli.as_text(cli.choice_list(("curtain", "folded"))),
                    help="curtain (sparse contact), folded (dense)")
    ap.add_argument("--methods", default=",".join(METHODS), type=cli.as_text(cli.choice_list(METHOD_CHOICES)),
                    help=f"which of kernels' methods to time, of {', '.join(METHOD_CHOICES)} (auto: the method "
                         "kernels.auto picks, recorded with its pick)")
    ap.add_argument("--graphs", default="spatial-hash,balanced-direct",
                    type=cli.as_text(cli.choice_list((*GRAPH_METHODS, AUTO), allow_empty=True)),
                    help="methods also timed as one captured CUDA graph per frame (kernels.frame_graph), of "
                         f"{', '.join((*GRAPH_METHODS, AUTO))} ('' for none)")
    ap.add_argument("--budget-s", type=cli.positive_float, default=45.0,
                    help="skip what would take longer than this per size")
    ap.add_argument("--settle", type=cli.nonnegative_int, default=None,
                    help="cloth steps before the frame (default 30; 2 in sim)")
    ap.add_argument("--check-up-to", type=cli.nonnegative_int, default=1_000_000,
                    help="largest n checked against float64")
    ap.add_argument("--out", type=Path, default=Path("out") / "bench",
                    help="output folder (default out/bench: ignored by git; the committed runs in figures/ "
                         "are written there on purpose)")
    ap.add_argument("--merge", type=cli.existing_file, default=None,
                    help="merge the runs of another bench.json (a device call's) into --out's, then stop")
    args = ap.parse_args(argv)
    cli.check_output_folder(ap, args.out)
    return args


class Run:
    """One run of the benchmark: its settings, and what it has measured so far (``bench.json`` is written after
    every job, so what is measured survives a run cut off by its time limit)."""

    def __init__(self, args):
        self.args = args
        self.sim = sim = kernels.IS_SIMULATOR
        self.sizes = sorted(int(s) for s in args.sizes.split(",")) if args.sizes else sorted(
            SIM_SIZES if sim else GPU_SIZES)
        self.repeats = args.repeats or (1 if sim else 20)
        self.settle = args.settle if args.settle is not None else (2 if sim else 30)
        self.scenes = args.scenes.split(",")
        self.peer_names = [p for p in args.peers.split(",") if p]
        self.sweeps = set(args.sweeps.split(",")) - {"none", ""}
        self.device = kernels.device_name()
        self.date = datetime.date.today().isoformat()
        self.started = datetime.datetime.now().isoformat(timespec="seconds")
        self.records, self.skipped, self.history = [], [], {}
        self.sweep, self.leaves, self.versions, self.scans = [], [], [], []
        self.peak = self.launch = None

    def record(self) -> dict:
        """The run's own record (beside the per-method records): its settings, ceilings and sweeps."""
        return {"device": self.device, "date": self.date, "started": self.started, "simulator": self.sim,
                "repeats": self.repeats, "settle_steps": self.settle, "scenes": self.scenes,
                "radius_over_L": RADIUS_OVER_L, "roofline": self.peak, "launch_cost": self.launch,
                "walk_max_registers": WALK_MAX_REGISTERS, "block_sweep": self.sweep, "leaf_sweep": self.leaves,
                "count_versions": self.versions, "scan_versions": self.scans, "skipped": self.skipped}

    def save(self, with_plot: bool = True) -> Path:
        return write(self.args.out, self.record(), self.records, self.sim, with_plot=with_plot)

    def ceilings(self) -> None:
        """The roofline and the cost of one launch, which every count pass is then read against."""
        try:
            self.peak = roofline(max(3, self.repeats))
        except Exception as exc:
            print(f"FAILED: roofline: {type(exc).__name__}: {exc}")
            self.peak = {"tests_per_s": float("nan"), "ms": float("nan"), "tests": 0, "error": str(exc)[:300]}
        peak = self.peak
        print(f"roofline: {peak['tests_per_s']:.3e} AABB tests/s ({peak['ms']:.3f} ms for {peak['tests']:.2e} tests)")
        self.launch = launch_cost(20 if self.sim else 200)
        print(f"launch cost: {self.launch}")

    def scan_sweep(self) -> None:
        """The single-pass scans alone (first: a few seconds, and the look-back's cost alone)."""
        try:
            self.scans.extend(scan_versions(self.repeats, (200, 700) if self.sim else SCAN_SIZES))
            for v in self.scans:
                print(f"scan {v['version']}: " + (v["error"] if "error" in v else
                      f"{v['n_values']} values ({v['tiles']} tiles) in {v['scan_us']:.1f} us"))
        except Exception as exc:
            print(f"FAILED: scan versions: {type(exc).__name__}: {exc}")

    def versions_job(self) -> None:
        """The count pass alone at the sizes its targets name, on folded sheets (a GPU's job of the plan)."""
        for n_target in VERSION_SIZES:
            try:
                self.versions.extend(count_versions(Frame("folded", n_target, self.settle), self.repeats,
                                                    self.peak["tests_per_s"], self.args.versions.split(",")))
            except Exception as exc:
                print(f"FAILED: count versions at n={n_target}: {type(exc).__name__}: {exc}")
        self.save(with_plot=False)

    def frame_job(self, scene: str, n_target: int) -> None:
        """One frame: validated, then every method, every captured method and every peer timed on it, then the
        sweeps that run at its size; the records written."""
        frame = Frame(scene, n_target, self.settle)
        try:
            expected, checked = validate(frame, frame.n <= self.args.check_up_to)
        except Exception as exc:
            print(f"FAILED: validation of {frame.label}: {type(exc).__name__}: {exc}")
            self.skipped.append({"method": "all", "scene": scene, "n": frame.n,
                                 "why": f"FAILED validation {type(exc).__name__}: {exc}"[:400]})
            return
        print(f"{frame.label} (n={frame.n}): {({k: v for k, v in checked.items() if k != 'reference_pairs'})}")
        self.time_methods(frame, expected)
        self.time_peers(frame, expected, checked)
        self.frame_sweeps(frame, n_target)
        self.save(with_plot=False)  # what is measured survives a cut-off run

    def measure(self, frame, label: str, predicted: float, why_skipped: str, fn, all_pairs: bool) -> None:
        """Time one method (or captured method) unless predicted too slow; record it or say why not."""
        scene = frame.scene
        if predicted > self.args.budget_s:
            self.skipped.append({"method": label, "scene": scene, "n": frame.n, "why": why_skipped})
            return
        try:
            rec = fn()
        except Exception as exc:  # recorded loudly, and the other methods still get measured
            print(f"FAILED: {label} on {frame.label}: {type(exc).__name__}: {exc}")
            self.skipped.append({"method": label, "scene": scene, "n": frame.n,
                                 "why": f"FAILED {type(exc).__name__}: {exc}"[:400]})
            return
        rec.update(device=self.device, date=self.date, started=self.started, scene=scene, frame=frame.label)
        if rec["tests_per_s"]:
            rec["roofline_fraction"] = rec["tests_per_s"] / self.peak["tests_per_s"]
        self.records.append(rec)
        self.history[(scene, label)] = (frame.n, max(rec["total_ms"], rec["wall_device_ms"]), all_pairs)

    def time_methods(self, frame, expected) -> None:
        """Every ``--methods`` method, then every ``--graphs`` method captured, each checked against ``expected``."""
        scene, budget, repeats, history = frame.scene, self.args.budget_s, self.repeats, self.history
        runs = 3 * repeats + 4
        for method in self.args.methods.split(","):
            self.measure(frame, method, predicted_s(history, (scene, method), frame.n, runs),
                         f"predicted over {budget:.0f} s for its runs at this size (all-pairs work grows as n^2)",
                         lambda: time_method(frame, method, expected, repeats), is_all_pairs(method, frame.n))
        for method in [m for m in self.args.graphs.split(",") if m]:
            label = method + "+graph"
            self.measure(frame, label, max(predicted_s(history, (scene, method), frame.n, runs),
                                           predicted_s(history, (scene, label), frame.n, runs)),
                         f"predicted over {budget:.0f} s for its runs at this size",
                         lambda: time_graph(frame, method, repeats), is_all_pairs(method, frame.n, graph=True))

    def time_peers(self, frame, expected, checked: dict) -> None:
        """Every ``--peers`` peer, its candidate count checked against ours (and the reference's, if checked)."""
        scene = frame.scene
        for name in self.peer_names:
            key = (scene, "peer:" + name)
            peer_repeats = self.repeats if name == "cupy" or name.startswith("warp") else max(3, min(self.repeats, 5))
            if name == "fcl" and frame.n > 100_000:
                self.skipped.append({"peer": name, "scene": scene, "n": frame.n,
                                     "why": "one Python object per particle"})
                continue
            if predicted_s(self.history, key, frame.n, peer_repeats + 1) > self.args.budget_s:
                self.skipped.append({"peer": name, "scene": scene, "n": frame.n,
                                     "why": f"predicted over {self.args.budget_s:.0f} s"})
                continue
            try:
                rec = run_peer(name, frame, len(expected.candidates), peer_repeats, checked.get("reference_candidates"),
                               ours=expected.candidates, reference_pairs=checked.get("reference_pairs"))
            except Exception as exc:  # a peer that cannot run here is reported, not fatal
                self.skipped.append({"peer": name, "scene": scene, "n": frame.n,
                                     "why": f"{type(exc).__name__}: {exc}"[:300]})
                continue
            rec.update(device=self.device, date=self.date, started=self.started, scene=scene, frame=frame.label)
            self.records.append(rec)
            self.history[key] = (frame.n, rec["total_ms"], name == "cupy")

    def frame_sweeps(self, frame, n_target: int) -> None:
        """The sweeps that run at this frame's size: block sizes, (in the simulator) the count versions, leaves."""
        sim, repeats = self.sim, self.repeats
        if "blocks" in self.sweeps and frame.scene == "curtain" and (frame.n in (24000, 96000) or
                                                                     (sim and n_target == self.sizes[-1])):
            try:
                self.sweep += block_sweep(frame, repeats, sizes=(16, 32) if sim else (64, 128, 256, 512, 1024))
            except Exception as exc:
                print(f"FAILED: block sweep at n={frame.n}: {type(exc).__name__}: {exc}")
        if "versions" in self.sweeps and sim:
            try:
                self.versions += count_versions(frame, repeats, self.peak["tests_per_s"], self.args.versions.split(","))
            except Exception as exc:
                print(f"FAILED: count versions at n={frame.n}: {type(exc).__name__}: {exc}")
        if "leaves" in self.sweeps and "hierarchy" in self.args.methods.split(",") and (
                frame.n in (24000, 96000, 1000000) or sim):
            try:
                self.leaves += leaf_sweep(frame, repeats, sizes=(1, 4) if sim else (1, 2, 4, 8, 16))
            except Exception as exc:
                print(f"FAILED: leaf sweep at n={frame.n}: {type(exc).__name__}: {exc}")


def main(argv=None):
    args = parse_args(argv)
    if args.merge:
        print("\n".join(merge(json.loads(args.merge.read_text()), args.out)))
        return
    print(kernels.backend_description())
    if kernels.IS_SIMULATOR:
        print("validation.bench: no GPU, so this only proves the code path at tiny sizes in the simulator; "
              "its times are Python's, not a GPU's")
    run = Run(args)
    run.ceilings()
    if "scans" in run.sweeps:
        run.scan_sweep()
    for job in tqdm(plan(run.sizes, run.scenes, "versions" in run.sweeps and not run.sim), desc="frames"):
        if job == VERSIONS_JOB:
            run.versions_job()
        else:
            run.frame_job(*job)
    print(f"wrote {run.save()}")
    print(table(run.records))
    for s in run.skipped:
        print("skipped:", s)


if __name__ == "__main__":
    main()
