"""Every runnable script exits 0 under the simulator, run as a user would run it (a subprocess), and refuses
bad arguments before doing any work (argparse's one line and exit status 2)."""

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kernels
from conftest import DEVICE_SLUG, subprocess_env

ROOT = Path(__file__).resolve().parents[1]


def run_module(*args, timeout=500):  # the slowest, the bench's code path, takes about 10 s (35 s before greenlets)
    env = subprocess_env()
    proc = subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f"{args} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def test_demo():
    out = run_module("validation.demo")
    assert kernels.backend_description() in out and "colliding pairs" in out and "(all within the certified bounds: True)" in out


@pytest.mark.skipif(not kernels.IS_SIMULATOR, reason="the benchmark's code path in the CUDA simulator at n = 60; on a GPU "
                    "the benchmark itself checks every method against float64 before it times it")
def test_bench_code_path(tmp_path):
    """The benchmark in the simulator: every method checked and timed, CPU peers checked, a labelled file."""
    import json

    from validation.bench.benchmark import METHODS

    out = run_module("validation.bench", "--sizes", "60", "--peers", "ckdtree,ipctk,fcl,cupy", "--scenes", "folded",
                     "--methods", ",".join(METHODS) + ",auto", "--graphs", "spatial-hash,auto", "--sweeps", "versions,leaves,blocks", "--versions", "v6,v3",
                     "--out", str(tmp_path))  # two versions: every one is checked in test_tuned and lesson 12
    assert "only proves the code path" in out
    data = json.loads((tmp_path / "bench_simulator.json").read_text())
    methods = {r["method"] for r in data["records"] if "method" in r}
    from kernels.frame_graph import GRAPH_METHODS

    assert methods == set(__import__("kernels").METHODS) | {"hierarchy", "spatial-hash+graph", "auto", "auto+graph"}
    from kernels.auto import choose_method

    picked = {r["method"]: r.get("picked") for r in data["records"] if r.get("method", "").startswith("auto")}
    assert picked == {"auto": choose_method(60), "auto+graph": choose_method(60, 1.0, graph=True)}, picked
    assert all("picked" not in r for r in data["records"] if not r.get("method", "").startswith("auto"))
    assert {"spatial-hash", "balanced-tiled"} <= set(GRAPH_METHODS)
    peer_recs = [r for r in data["records"] if "peer" in r]
    assert {r["peer"] for r in peer_recs} == {"ckdtree", "ipctk", "fcl"} and all(r["agrees"] for r in peer_recs)
    assert any(s.get("peer") == "cupy" for s in data["runs"][0]["skipped"])  # no CuPy here: said, not hidden
    assert data["runs"][0]["simulator"] and data["runs"][0]["roofline"]["tests_per_s"] > 0
    assert data["runs"][0]["launch_cost"]["12_args_us"] > 0
    assert {r["leaf_size"] for r in data["runs"][0]["leaf_sweep"]} == {1, 4}
    from kernels.count_tiled import COUNT_VERSIONS

    assert COUNT_VERSIONS == ("v1", "v2", "v3", "v4", "v5", "v6")
    assert [v["version"] for v in data["runs"][0]["count_versions"] if "error" not in v] == ["v6", "v3"]
    assert all(r["candidates"] > 0 for r in data["records"])  # the folded sheet: every method found contacts
    assert (tmp_path / "bench_simulator.png").exists() and not (tmp_path / "bench.json").exists()


def test_bench_measures_the_small_frames_and_the_count_versions_before_the_large_frames():
    """A device call cuts the benchmark off at its time limit, so its order decides what survives: every scene
    at the smallest size, then the count versions (a GPU's), then the larger sizes, whatever order was asked."""
    from validation.bench.benchmark import VERSIONS_JOB, plan

    assert plan([1000000, 24000], ["curtain", "folded"], True) == [
        ("curtain", 24000), ("folded", 24000), VERSIONS_JOB, ("curtain", 1000000), ("folded", 1000000)]
    assert plan([24000, 1000000], ["folded"], False) == [("folded", 24000), ("folded", 1000000)]
    assert plan([60], ["folded", "curtain"], True) == [("folded", 60), ("curtain", 60), VERSIONS_JOB]


# what only the simulator refuses: a 24K curtain (hours there, seconds on a GPU), the PTX probe (needs the simulator off)
ONLY_IN_THE_SIMULATOR = pytest.mark.skipif(not kernels.IS_SIMULATOR, reason="refused only in the CUDA simulator")

REFUSED = [
    ("bench.benchmark", ["--sizes", "0"], "--sizes"), ("bench.benchmark", ["--sizes", "-5"], "--sizes"),
    ("bench.benchmark", ["--sizes", "4000,x"], "--sizes"), ("bench.benchmark", ["--methods", "bogus"], "--methods"),
    ("bench.benchmark", ["--peers", "cupy,nobody"], "--peers"), ("bench.benchmark", ["--versions", "v9"], "--versions"),
    ("bench.benchmark", ["--scenes", "moon"], "--scenes"),
    ("bench.benchmark", ["--graphs", "balanced"], "--graphs"), ("bench.benchmark", ["--sweeps", "everything"], "--sweeps"), ("bench.benchmark", ["--repeats", "0"], "--repeats"),
    ("bench.benchmark", ["--budget-s", "-1"], "--budget-s"), ("bench.benchmark", ["--settle", "-2"], "--settle"),
    ("bench.benchmark", ["--merge", "no/such/file.json"], "--merge"), ("bench.benchmark", ["--out", "{file}"], "--out"),
    ("demo", ["--nx", "1"], "--nx"), ("demo", ["--ny", "-5"], "--ny"), ("demo", ["--radius-over-L", "0.7"], "--radius"),
    ("demo", ["--radius-over-L", "nan"], "--radius"),
    ("bench.fig12", ["--sizes", "0"], "--sizes"), ("bench.fig12", ["--repeats", "0"], "--repeats"), ("bench.fig12", ["--out", "{file}"], "--out"),
    ("bench.gpu_check", ["--nx", "0"], "--nx"), ("bench.gpu_check", ["--repeats", "-1"], "--repeats"),
    ("bench.gpu_check", ["--radius-over-L", "0"], "--radius"), ("bench.gpu_check", ["--out", "{file}"], "--out"),
    ("sim.run", ["--steps", "0"], "--steps"), ("sim.run", ["--nx", "1"], "--nx"),
    ("sim.run", ["--radius-over-L", "2"], "--radius"), ("sim.run", ["--nx", "4", "--ny", "4", "--out", "{file}"], "--out"),
    ("sim.run", ["--engine", "twin", "--sweep", "tiled"], "the twin (--engine twin) has neither"),
    ("sim.run", ["--engine", "twin", "--method", "spatial-hash"], "the twin (--engine twin) has neither"),
    pytest.param("sim.run", [], "24000 particles in the CUDA simulator", marks=ONLY_IN_THE_SIMULATOR),  # the paper's curtain
    ("bench.fast_particle", ["--sizes", "0"], "--sizes"), ("bench.fast_particle", ["--repeats", "0"], "--repeats"),
    ("bench.fast_particle", ["--out", "{file}"], "--out"),
    ("bench.profile_frame", ["--frames", "0"], "--frames"), ("bench.profile_frame", ["--method", "bogus"], "--method"),
    ("bench.profile_frame", ["--out", "{file}"], "--out"),
    ("bench.profile_frame", ["--detail", "--sizes", "24000,1000000"], "--detail profiles one size"),
    ("bench.profile_frame", ["--count-version", "v6"], "--count-version goes with --detail"),
    ("bench.profile_frame", ["--detail", "--sizes", "1000", "--count-version", "v9"], "--count-version goes with --detail"),
    ("bench.graph_overhead", ["--methods", "balanced"], "--methods"), ("bench.graph_overhead", ["--methods", ","], "--methods"),
    ("bench.graph_overhead", ["--repeats", "1"], "--repeats"), ("bench.graph_overhead", ["--out", "{file}"], "--out"),
    ("bench.ingest_gpu_session", ["no/such/folder"], "not a folder"), ("bench.ingest_gpu_session", ["{file}"], "not a folder"),
    ("bench.ingest_gpu_session", ["."], "none of a GPU session's files"),
    ("bench.ptx_inner_loop", ["--bogus"], "unrecognized"),
    pytest.param("bench.ptx_inner_loop", [], "NUMBA_ENABLE_CUDASIM=0", marks=ONLY_IN_THE_SIMULATOR),  # in one line
]


def _refused_id(case) -> str:
    module, args = (case.values if hasattr(case, "values") else case)[:2]
    return f"{module} {' '.join(args)}"


@pytest.mark.parametrize("module,args,says", REFUSED, ids=[_refused_id(c) for c in REFUSED])
def test_refuses_bad_arguments(module, args, says, tmp_path, capsys, monkeypatch):
    """In this process (the modules are imported once): main() must stop in argument parsing, before any work."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    monkeypatch.chdir(tmp_path)  # a run that got past parsing would write here, not into the checkout
    main = importlib.import_module(f"validation.{module}").main
    with pytest.raises(SystemExit) as stop:
        main([a.replace("{file}", str(a_file)) for a in args])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and "error:" in err[-1] and says in err[-1] and len(err[-1]) < 300, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def _local_links(md: str) -> list[str]:
    """The relative targets of Markdown links and images (no URLs, no in-page anchors)."""
    import re

    targets = re.findall(r"\]\(([^)\s]+)\)", md)
    return [t.split("#")[0] for t in targets if not re.match(r"[a-z]+://|#|mailto:", t) and t.split("#")[0]]


@pytest.mark.parametrize("doc", ["README.md", "figures/PERF_NOTES.md", "figures/report.md"])
def test_every_local_link_of_a_committed_page_resolves(doc):
    page = ROOT / doc
    links = _local_links(page.read_text())
    missing = [t for t in links if not (page.parent / t).exists()]
    assert not missing, f"{doc} links to files that are not in the checkout: {missing}"
    assert _local_links("![a](figures/x.png) [b](https://x.org/y) [c](#here) [d](lessons/01.py#L3)") == [
        "figures/x.png", "lessons/01.py"]


def test_run_curtain_with_contact(tmp_path):
    """The cloth-step script as a user runs it, on a drape that lands within its steps (up to 24 pairs a step):
    the record holds the step's guarantees, and the animation, its still, the per-step plot and the meshes are
    written and readable."""
    import json

    import meshio
    from PIL import Image

    out = run_module("validation.sim.run", "--scene", "drape", "--nx", "4", "--ny", "10", "--dt", "0.005",
                     "--steps", "18", "--frames", "3", "--mesh-every", "9", "--out", str(tmp_path))
    stem = f"drape_40_{DEVICE_SLUG}_colours"
    rec = json.loads((tmp_path / f"{stem}.json").read_text())
    assert f"wrote {tmp_path / stem}.json" in out
    assert (rec["scene"], rec["n"], rec["steps"], rec["dt"], rec["simulator"]) == ("drape", 40, 18, 0.005, kernels.IS_SIMULATOR)
    assert rec["steps_asked"] == 18 and rec["cut_off"] is None
    assert rec["pairs_max"] > 0, "the drape must touch itself, or the guarantees below are not tested"
    assert rec["max_strain"] <= rec["stretch_limit"] and rec["end_overlaps_total"] == 0
    assert rec["frozen_after_step_10"] == 0 and rec["step_ms_median"] > 0
    assert rec["sweep"] == "colours" and len(rec["step_ms"]) == 18
    assert rec["step_ms_median"] == pytest.approx(float(np.median(rec["step_ms"][5:])), rel=1e-3)
    assert Image.open(tmp_path / f"{stem}.gif").n_frames == 3
    assert (tmp_path / f"{stem}_final.png").stat().st_size > 0 and (tmp_path / f"{stem}_steps.png").stat().st_size > 0
    meshes = sorted(tmp_path.glob(f"{stem}_step*.ply"))
    assert [m.name[-12:] for m in meshes] == ["step0009.ply", "step0018.ply"]
    assert meshio.read(meshes[-1]).points.shape == (40, 3)


def test_run_curtain_on_the_float64_twin(tmp_path):
    """``--engine twin``, how a machine without a GPU draws today's step: the same drape, stepped by the float64
    twin, lands (pairs counted), keeps the guarantees, and writes its record (CPU times apart from step times,
    so that the report's table of device runs leaves it out), animation and meshes under its own name."""
    import json

    from PIL import Image

    from validation.report.stored import device_runs, twin_runs

    out = run_module("validation.sim.run", "--scene", "drape", "--nx", "4", "--ny", "10", "--dt", "0.005",
                     "--steps", "18", "--frames", "3", "--mesh-every", "9", "--engine", "twin", "--out", str(tmp_path))
    stem = "drape_40_float64-twin"
    assert "the float64 twin on the CPU" in out and f"wrote {tmp_path / stem}.json" in out
    assert "guarantees held: largest strain" in out and "contact in " in out
    rec = json.loads((tmp_path / f"{stem}.json").read_text())
    assert (rec["engine"], rec["simulator"], rec["steps"]) == ("float64-twin", False, 18)
    assert rec["pairs_max"] > 0 and 0 < rec["steps_with_contact"] < 18
    assert rec["max_strain"] <= rec["stretch_limit"] and rec["end_overlaps_total"] == 0
    assert rec["twin_cpu_ms_median"] > 0 and not {"step_ms_median", "step_ms", "uses_graph", "sweep"} & rec.keys()
    assert Image.open(tmp_path / f"{stem}.gif").n_frames == 3
    assert sorted(m.name for m in tmp_path.glob(f"{stem}_step*.ply")) == [f"{stem}_step0009.ply",
                                                                          f"{stem}_step0018.ply"]
    assert [p.name for p, _ in twin_runs(tmp_path)] == [f"{stem}.json"] and not device_runs(tmp_path)


def test_run_curtain_cut_off_by_a_time_limit_records_the_steps_it_took(tmp_path):
    """A device call ends a part that outruns its limit with SIGTERM (``timeout``): the run still writes its record,
    of the steps it took, says it was cut off, and exits with timeout's 124.  Here on the twin's drape, asked for
    far more steps than it gets; the signal comes once the loop's progress bar has appeared."""
    import json
    import signal
    import time

    env = subprocess_env()
    err_path = tmp_path / "stderr.txt"
    with open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "validation.sim.run", "--engine", "twin", "--scene", "drape",
                                 "--nx", "4", "--ny", "10", "--steps", "1000000", "--frames", "2",
                                 "--out", str(tmp_path / "out")], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                stderr=err, stdin=subprocess.DEVNULL, text=True)
        try:
            deadline = time.monotonic() + 300
            while "drape n=40" not in err_path.read_text() and time.monotonic() < deadline:
                assert proc.poll() is None, err_path.read_text()[-2000:]
                time.sleep(0.2)
            time.sleep(1.0)  # some steps
            proc.send_signal(signal.SIGTERM)
            out, _ = proc.communicate(timeout=300)
        finally:
            proc.kill()
    assert proc.returncode == 124, (out[-2000:], err_path.read_text()[-2000:])
    rec = json.loads((tmp_path / "out" / "drape_40_float64-twin.json").read_text())
    assert rec["cut_off"] == "SIGTERM" and rec["steps_asked"] == 1000000 and 0 < rec["steps"] < 1000000
    assert "cut off (SIGTERM) after" in out and (tmp_path / "out" / "drape_40_float64-twin_steps.png").exists()


def test_run_curtain_tiled_sweeps(tmp_path):
    """``--sweep tiled`` (what the GPU session times beside the default, a launch a colour) writes its own record."""
    import json

    run_module("validation.sim.run", "--scene", "drape", "--nx", "4", "--ny", "10", "--steps", "2", "--frames",
               "0", "--sweep", "tiled", "--out", str(tmp_path))
    rec = json.loads((tmp_path / f"drape_40_{DEVICE_SLUG}_tiled.json").read_text())
    assert rec["sweep"] == "tiled" and len(rec["step_ms"]) == 2


def test_graph_overhead_needs_a_gpu_and_reads_its_columns(capsys, tmp_path):
    """In the simulator it says why it cannot run (exit 2); its medians and differences come from the columns,
    and a column without samples is refused rather than read as zero."""
    from validation.bench import graph_overhead as go

    if kernels.IS_SIMULATOR:
        assert go.main(["--n", "100", "--out", str(tmp_path / "o")]) == 2
        assert "needs a CUDA GPU" in capsys.readouterr().err
    samples = {"run": [100.0, 90.0, 95.0], "launch_wait": [60.0, 70.0, 65.0], "wrapped_launch_wait": [80.0],
               "launch_call": [5.0], "replay_gpu": [40.0, 50.0, 45.0]}
    med = go.summarise(samples)
    assert med["run"] == 95.0 and med["python_after_sync"] == 30.0 and med["launch_latency_and_wake"] == 20.0
    assert "| spatial-hash | 24000 | 95.0 | 65.0 | 80.0 | 5.0 | 45.0 | 30.0 | 20.0 |" in go.table(
        [{"method": "spatial-hash", "n": 24000, "us": med}])
    with pytest.raises(ValueError, match="launch_call"):
        go.summarise(dict(samples, launch_call=[]))


def test_profile_frame_profiled_count_pass():
    """What ``profile_frame --detail --count-version`` runs under ncu, here in the simulator: one count pass."""
    out = run_module("validation.bench.profile_frame", "--detail", "--inner", "--sizes", "300", "--count-version", "v6")
    assert "profiled the count pass v6 at n = 288: 276 candidates" in out


def test_profile_frame_profiled_process():
    """What profile_frame runs under ncu, here in the simulator: the frames are checked against detect and
    replayed, and each size says its real particle count (which the table's rows take)."""
    out = run_module("validation.bench.profile_frame", "--inner", "--sizes", "40,150", "--frames", "2")
    assert "profiled n = 40: " in out and "profiled n = 144: " in out


def test_profile_frame_launches_the_markers_the_parser_reads(monkeypatch):
    """The profiled process and per_node share one protocol: a marker before each frame and after each size's
    last, so (frames + 1) markers a size, and every marker after that size's check and capture."""
    import kernels.roofline
    from validation.bench.profile_frame import run_frames

    launched = []

    class Counting:
        def __getitem__(self, launch):
            return lambda *args: launched.append(launch)

    monkeypatch.setattr(kernels.roofline, "touch_one", Counting())
    run_frames([40, 150], "spatial-hash", 2)
    assert len(launched) == (2 + 1) * 2


def _ncu_csv(frames_of_sizes, unit="nsecond"):
    """ncu --csv's text for per-size lists of frames, each frame [(kernel, ns)], as the profiled process
    launches them: set-up kernels, then a marker before each frame and after the last."""
    head = '"ID","Kernel Name","Block Size","Grid Size","Metric Name","Metric Unit","Metric Value"'
    rows, printed = [head], []
    mangled = "cudapy::kernels::spatial_hash::{}[abi:v1,cw51cXTLSUwv](Array<float, 2, C, mutable, aligned>)"
    for n, frames in frames_of_sizes:
        sequence = [("check_against_detect", 900.0)]
        for frame in frames:
            sequence += [("touch_one", 2.0)] + frame
        sequence += [("touch_one", 2.0)]
        for name, ns in sequence:
            rows.append(f'"{len(rows)}","{mangled.format(name)}","(128, 1, 1)","(9, 1, 1)",'
                        f'"gpu__time_duration.sum","{unit}","{ns:,.0f}"')
        printed.append(f"profiled n = {n}: 7 candidates, graph: True")
    return "==PROF== Connected\n" + "\n".join(printed) + "\n" + "\n".join(rows) + "\n"


def test_profile_frame_reads_ncu_per_node_and_refuses_what_does_not_fit():
    from validation.bench.profile_frame import per_node

    frame = lambda a, b: [("hash_cells", a), ("scan_counts", b)]  # noqa: E731
    text = _ncu_csv([(23980, [frame(1000, 3000), frame(1200, 2000), frame(5000, 2500)]),
                     (999424, [frame(8000, 1000), frame(9000, 1000), frame(7000, 1000)])])
    recs = per_node(text, 3, "GPU", "spatial-hash", "2026-12-17")
    assert [r["n"] for r in recs] == [23980, 999424] and [r["kernels"] for r in recs] == [2, 2]
    assert [x["kernel"] for x in recs[0]["nodes"]] == ["hash_cells", "scan_counts"]  # no set-up, no marker
    assert [x["us"] for x in recs[0]["nodes"]] == [1.2, 2.5] and recs[1]["total_us"] == 9.0  # medians, in us
    assert recs[0]["nodes"][0]["launch"] == "(9, 1, 1) x (128, 1, 1)"
    assert per_node(_ncu_csv([(50, [frame(2, 3)])], unit="usecond"), 1, "G", "m", "d")[0]["total_us"] == 5.0
    # what must not become a table: a frame that ran other kernels, a lost marker, an unknown unit
    with pytest.raises(ValueError, match="same kernels"):
        per_node(_ncu_csv([(40, [frame(1, 2), frame(1, 2) + [("scatter", 5)]])]), 2, "G", "m", "d")
    lost = text.replace('touch_one', 'hash_cells', 1)
    with pytest.raises(ValueError, match="markers"):
        per_node(lost, 3, "G", "m", "d")
    with pytest.raises(ValueError, match="markers"):
        per_node(text, 2, "G", "m", "d")  # told the wrong number of frames
    with pytest.raises(ValueError, match="no kernel between"):
        per_node(_ncu_csv([(40, [[], []])]), 2, "G", "m", "d")
    with pytest.raises(ValueError, match="'msec'"):
        per_node(_ncu_csv([(40, [frame(1, 2)])], unit="msec"), 1, "G", "m", "d")


def test_the_method_tables_are_generated_from_the_registry():
    """The README's method table and ``kernels.detect``'s docstring's are what the registry generates (each method's
    ``count_pass``, ``emit_pass`` and ``work``), and the README's ``kernels.METHODS`` line names its methods."""
    import re

    import kernels
    from kernels.methods import REGENERATE, method_table, stale_tables

    stale = stale_tables()
    assert not stale, f"the method table of {stale} differs from the registry's: run `{REGENERATE}` to regenerate it"
    every = set(kernels.METHODS) | set(kernels.TOPOLOGY_METHODS)
    assert set(re.findall(r"^\| `([a-z-]+)` \| ", method_table("markdown"), re.M)) == every
    assert set(re.findall(r"^``([a-z-]+)``  ", method_table("rst"), re.M)) == every
    readme = (ROOT / "README.md").read_text()
    line = readme.split("kernels.METHODS #")[1].split("# plus")[0]
    assert set(re.findall(r'"([a-z-]+)"', line)) == set(kernels.METHODS)


def test_a_peer_agrees_between_the_float64_count_and_ours():
    """A peer's candidate count agrees from the float64 reference's count up to ours (ours adds the extras within
    their certified bounds); below the reference it missed pairs, above ours it found more than any exact test."""
    from validation.bench.frames import Frame
    from validation.bench.timing import run_peer

    frame = Frame("folded", 60, settle=2)
    found = run_peer("ckdtree", frame, 0, 1)["candidates"]
    assert found > 0 and run_peer("ckdtree", frame, found, 1)["agrees"]
    assert run_peer("ckdtree", frame, found + 2, 1, reference_candidates=found - 1)["agrees"]
    assert not run_peer("ckdtree", frame, found + 2, 1, reference_candidates=found + 1)["agrees"]
    assert not run_peer("ckdtree", frame, found - 1, 1)["agrees"]


def test_the_benchmark_summary_names_the_fastest_peer_and_each_graph_once():
    """``validation.bench.records.summary`` (the report's benchmark lines): ours against CuPy and against the fastest other
    GPU peer, named (slower said as slower), from each record's latest run; one line per captured method."""
    from validation.bench.records import summary

    dev = "GPU X"
    run = {"device": dev, "roofline": {"tests_per_s": 1e12}, "launch_cost": {"1_arg_us": 20.0, "12_args_us": 70.0}}
    ours = {"device": dev, "scene": "curtain", "n": 100, "candidates": 5, "method": "spatial-hash+graph",
            "device_ms": 0.1, "total_ms": 1.0, "replay_ms": 0.08}
    peer = {"device": dev, "scene": "curtain", "n": 100, "on": "GPU"}
    # ours ran twice (the later run, 0.2 ms, is the one read: no best-of-all-runs), the BVH peer twice too
    records = [ours, dict(ours, device_ms=0.2, replay_ms=0.15), dict(peer, peer="cupy", device_ms=40.0),
               dict(peer, peer="warp", device_ms=0.9), dict(peer, peer="warp-bvh+graph", device_ms=0.3),
               dict(peer, peer="warp-bvh+graph", device_ms=0.5)]
    text = summary({"runs": [run], "records": records}, dev)
    assert "best `spatial-hash+graph`, 0.200 ms device time" in text and "200.0x faster than cupy (40.00 ms)" in text
    assert "2.5x faster than the fastest GPU peer measured at this frame, warp-bvh+graph (0.50 ms)" in text
    assert text.count("`spatial-hash+graph` (curtain, n = 100)") == 1 and "0.200 ms a frame" in text
    slow = summary({"runs": [run], "records": [ours, dict(peer, peer="warp-bvh+graph", device_ms=0.05)]}, dev)
    assert "2.0x slower than warp-bvh+graph (0.05 ms)" in slow
    # a peer stored with a configuration issue 33 found wrong is shown, never the peer ours is said to beat
    old = dict(peer, peer="warp-grid128+graph", device_ms=0.02, config={"fair": False, "text": "Warp, 128^3 grid"})
    text = summary({"runs": [run], "records": [ours, old, dict(peer, peer="warp+graph", device_ms=0.4)]}, dev)
    assert "4.0x faster than the fastest GPU peer measured at this frame, warp+graph (0.40 ms)" in text  # ours: 0.1 ms
    assert "warp-grid128+graph 0.02 ms, mis-configured (Warp, 128^3 grid), no comparison" in text


def test_the_gpu_suite_record_reads_junit_and_is_green_only_when_it_should_be(tmp_path, capsys):
    """``validation.bench.gpu_tests``: refused in the simulator; a junit file read into counts, skips and
    failures; green only with no failure and every skip explained by the simulator or a missing extra."""
    from validation.bench import gpu_tests

    if __import__("kernels").IS_SIMULATOR:
        with pytest.raises(SystemExit) as stop:
            gpu_tests.main(["--out", str(tmp_path / "o")])
        assert stop.value.code == 2 and "needs a CUDA GPU" in capsys.readouterr().err
    junit = tmp_path / "j.xml"
    junit.write_text('<testsuites><testsuite name="pytest">'
                     '<testcase classname="tests.a" name="ok"/>'
                     '<testcase classname="tests.a" name="sim"><skipped message="holds only in the CUDA simulator"/></testcase>'
                     '<testcase classname="tests.b" name="page"><skipped message="jupytext is not installed"/></testcase>'
                     '<testcase classname="" name="tests.test_peers"><skipped message="collection skipped">'
                     "could not import 'warp': No module named 'warp'</skipped></testcase>"
                     '<testcase time="0.000" /></testsuite></testsuites>')  # what an interrupted run leaves
    counts = gpu_tests.parse_junit(junit)
    assert (counts["passed"], counts["failed"], counts["skipped"]) == (1, 0, 3)  # the module skip's reason read
    assert gpu_tests.verdict(counts)["green"]
    broken = dict(counts, failed=1, failures=[{"test": "tests.c::x", "message": ["boom"]}])
    assert not gpu_tests.verdict(broken)["green"]  # a failure turns it
    odd = dict(counts, skips=counts["skips"] + [{"test": "tests.d::y", "reason": "flaky on Tuesdays"}])
    assert not gpu_tests.verdict(odd)["green"]  # so does a skip that names neither
    record = {"device": "dev", "date": "2026-12-23", "commit": "abc", **counts, **gpu_tests.verdict(counts)}
    (tmp_path / "rec.json").write_text(json.dumps(record))
    gpu_tests.merge(tmp_path / "rec.json", tmp_path / "figs")
    gpu_tests.merge(tmp_path / "rec.json", tmp_path / "figs")  # the same run twice: kept once
    assert len(json.loads((tmp_path / "figs" / "gpu_tests.json").read_text())) == 1


def test_the_gpu_suite_is_interrupted_at_its_deadline_and_still_writes_what_finished(tmp_path):
    """At ``--deadline`` pytest gets SIGINT (as from Ctrl-C), so that it writes its junit file before a hard limit
    kills it; a run that finishes in time is not reported as stopped."""
    import sys

    from validation.bench import gpu_tests

    marker = tmp_path / "wrote"
    slow = [sys.executable, "-c", "import time, pathlib\ntry:\n    time.sleep(60)\nexcept KeyboardInterrupt:\n"
            f"    pathlib.Path({str(marker)!r}).write_text('junit')\n    raise SystemExit(2)"]
    returncode, cut_off = gpu_tests.run_pytest(slow, dict(__import__("os").environ), 2)
    assert cut_off and returncode == 2 and marker.read_text() == "junit"
    assert gpu_tests.run_pytest([sys.executable, "-c", "pass"], {}, 30) == (0, False)


def test_the_benchmark_figure_draws_at_most_eight_lines_a_panel_each_a_group_fastest():
    """``records.figure``: seventeen methods and peers become at most eight lines, each group's fastest at each n
    (ours captured, ours eager, each peer kind); the mis-configured 128^3 grid its own grey line; a wrong answer no
    point."""
    from validation.bench import records

    dev = "GPU X"
    recs = []
    for n in (1000, 24000):
        for k, m in enumerate(["balanced", "balanced-tiled", "spatial-hash", "spatial-hash-layers", "hierarchy",
                               "spatial-hash+graph", "spatial-hash-rows+graph", "spatial-hash-layers+graph"]):
            recs.append({"device": dev, "scene": "folded", "n": n, "method": m, "device_ms": 1.0 + k,
                         "stage_ms": {"count": 0.5, "emit": 0.2}})
        for k, p in enumerate(["warp", "warp+graph", "warp-sort+graph", "warp-bvh", "warp-bvh+graph",
                               "warp-grid128+graph", "cupy"]):
            recs.append({"device": dev, "scene": "folded", "n": n, "peer": p, "on": "GPU", "device_ms": 2.0 + k})
        recs += [{"device": dev, "scene": "folded", "n": n, "peer": "ckdtree", "on": "CPU", "total_ms": 50.0},
                 {"device": dev, "scene": "folded", "n": n, "peer": "ipctk", "on": "CPU", "total_ms": 9.0}]
    recs.append(dict(recs[5], device_ms=0.01, agrees=False))  # spatial-hash+graph's latest at 1000 is wrong: no time
    lines = records.figure_lines(recs)
    assert len(lines) == 8
    by_label = {label: points for (label, _, _), points in lines.items()}
    assert by_label["ours: fastest captured method at each n"] == {1000: 7.0, 24000: 6.0}  # rows, then spatial-hash
    assert by_label["ours: fastest eager method at each n"] == {1000: 1.0, 24000: 1.0}
    assert by_label["Warp HashGrid, tuned (best cell factor)"] == {1000: 2.0, 24000: 2.0}
    assert by_label["fastest CPU peer (cKDTree, ipctk, FCL)"] == {1000: 9.0, 24000: 9.0}
    fig = records.figure({"records": recs}, dev, sim=False)
    assert len(fig.axes[0].get_lines()) == 8 and len({tuple(ln.get_color()) if not isinstance(ln.get_color(), str)
                                                      else ln.get_color() for ln in fig.axes[0].get_lines()}) == 8
