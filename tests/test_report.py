"""The validation report runs end to end in quick mode (simulator) and writes what it promises."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_report_quick(tmp_path):
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1", PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "validation.report", "--quick", "--out", str(tmp_path)], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    rep = json.loads((tmp_path / "report.json").read_text())
    for key in ("fcl", "triangle_truth", "radius_sweep", "sqrt2_over_4", "timing", "real_frames"):
        assert key in rep
    assert rep["run"]["simulator"] is True
    f = rep["fcl"]
    assert f["compared"] > 0 and f["agree"] + f["misses"] + f["extras"] == f["compared"] and f["unexplained"] == 0
    q = rep["sqrt2_over_4"]
    assert abs(q["edge_edge"] - 0.3536) < 2e-3 and abs(q["vertex_face"] - 0.3536) < 2e-3
    assert all({"scene", "R_over_L"} <= set(r) for r in rep["radius_sweep"])
    assert "skipped" not in rep["real_frames"] and rep["real_frames"]["records"]  # the data travels with the repo
    md = (tmp_path / "report.md").read_text()
    assert "SIMULATOR" in md
    assert "Beyond the paper: the benchmark" in md  # the stored GPU benchmark, named by device
    if (ROOT / "figures" / "bench.json").exists():
        assert "NVIDIA" in md.split("Beyond the paper")[1].split("## 6.")[0]
    for png in ("radius_sweep.png", "fcl_toi_diff.png"):
        assert (tmp_path / png).stat().st_size > 1000
