"""Every runnable script exits 0 under the simulator, run as a user would run it (a subprocess)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_module(*args, timeout=240):
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1", PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f"{args} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def test_demo():
    out = run_module("validation.demo")
    assert "simulator" in out and "colliding pairs" in out and "(all within the certified bounds: True)" in out


def test_bench_code_path(tmp_path):
    """The benchmark in the simulator: every method checked and timed, CPU peers checked, a labelled file."""
    import json

    out = run_module("validation.bench", "--sizes", "60", "--peers", "ckdtree,ipctk,fcl,cupy", "--scenes", "folded",
                     "--graphs", "spatial-hash", "--out", str(tmp_path))
    assert "only proves the code path" in out
    data = json.loads((tmp_path / "bench_simulator.json").read_text())
    methods = {r["method"] for r in data["records"] if "method" in r}
    from kernels.frame_graph import GRAPH_METHODS

    assert methods == set(__import__("kernels").METHODS) | {"hierarchy", "spatial-hash+graph"}
    assert {"spatial-hash", "balanced-tiled"} <= set(GRAPH_METHODS)
    peer_recs = [r for r in data["records"] if "peer" in r]
    assert {r["peer"] for r in peer_recs} == {"ckdtree", "ipctk", "fcl"} and all(r["agrees"] for r in peer_recs)
    assert any(s.get("peer") == "cupy" for s in data["runs"][0]["skipped"])  # no CuPy here: said, not hidden
    assert data["runs"][0]["simulator"] and data["runs"][0]["roofline"]["tests_per_s"] > 0
    assert data["runs"][0]["launch_cost"]["12_args_us"] > 0
    assert {r["leaf_size"] for r in data["runs"][0]["leaf_sweep"]} == {1, 4}
    from kernels.count_tiled import COUNT_VERSIONS

    assert COUNT_VERSIONS == ("v1", "v2", "v3", "v4", "v5", "v6")
    assert [v["version"] for v in data["runs"][0]["count_versions"] if "error" not in v] == list(COUNT_VERSIONS)
    assert all(r["candidates"] > 0 for r in data["records"])  # the folded sheet: every method found contacts
    assert (tmp_path / "bench_simulator.png").exists() and not (tmp_path / "bench.json").exists()
