"""validation.bench.ingest_gpu_session: a GPU session's files land where the report reads them, once, and its
numbers are printed beside the issues' targets (met, missed, or not measured)."""

import io
import json
import tarfile
from pathlib import Path

import pytest

from validation.bench import ingest_gpu_session as ingest

FIGURES = Path(__file__).resolve().parents[1] / "figures"
DEVICE = "NVIDIA H100 80GB HBM3"


def fake_session(folder: Path) -> None:
    """What run_gpu_session.sh returns, built from the stored H100 records with chosen step times."""
    base = json.loads((FIGURES / "curtain_24000_NVIDIA_H100_80GB_HBM3.json").read_text())
    # the 24K step times: the tiled run slows after step 100, the colour-launched one stops at 60; their ratio
    # must compare the steps both took (1.4 / 1.0), not the two medians (1.4 / 1.6)
    per_step = {"tiled": [9.0] * 5 + [1.0] * 95 + [1.6] * 200, "colours": [9.0] * 5 + [1.4] * 55}
    for n, sweep, steps, ms in ((24000, "tiled", 300, 0.8), (24000, "colours", 60, 2.0), (1000000, "tiled", 300, 25.0)):
        rec = dict(base, n=n, sweep=sweep, steps=steps, step_ms_median=ms, max_strain=0.09,
                   step_ms=per_step[sweep] if n == 24000 else [ms] * steps)
        (folder / f"curtain_{n}_NVIDIA_H100_80GB_HBM3_{sweep}.json").write_text(json.dumps(rec))
    bench = json.loads((FIGURES / "bench.json").read_text())
    runs = [r for r in bench["runs"] if r["device"] == DEVICE]
    # the stored records less every captured frame of ours but one (so later measurements cannot change what this
    # test reads), then chosen ones: the best wall time and the best GPU time from two different walks
    recs = [r for r in bench["records"] if r["device"] == DEVICE]
    graph = next(r for r in recs if r.get("method") == "spatial-hash+graph")
    recs = [r for r in recs if r.get("method") not in ingest.OUR_GRAPHS]
    recs.append(dict(graph, scene="curtain", n=24000, device_ms=0.12, replay_ms=0.045))  # one missed, one met
    recs.append(dict(graph, method="spatial-hash-rows+graph", scene="curtain", n=24000, device_ms=0.09,
                     replay_ms=0.07))
    # the tuned HashGrid as one graph (the stored H100 runs timed only the 128^3 one, relabelled warp-grid128+graph)
    grid128 = next(r for r in recs if r.get("peer") == "warp-grid128+graph" and r["scene"] == "curtain")
    recs.append(dict(grid128, peer="warp+graph", config={"fair": True, "text": "tuned"}, n=24000, device_ms=0.25))
    runs[-1] = dict(runs[-1], scan_versions=[
        {"version": "v2", "frame_n": 24000, "n_values": 65536, "error": "differs from numpy: not timed"},
        {"version": "v3", "frame_n": 24000, "n_values": 65536, "tiles": 32, "scan_us": 4.25, "zero_us": 1.5,
         "timing": "graph replays"}])
    certification = {"kind": "certification", "device": DEVICE, "date": "2026-12-14", "started": "2026-12-14T11:00:00",
                     "cases": 10_000_000, "missed": 0, "late": 0, "seeds": list(range(10)), "seconds": 40.0}
    (folder / "bench.json").write_text(json.dumps({"runs": runs, "records": recs, "certifications": [certification]}))
    (folder / "profile_NVIDIA_H100_80GB_HBM3.json").write_text(
        (FIGURES / "profile_NVIDIA_H100_80GB_HBM3.json").read_text())
    (folder / "session_log.txt").write_text("NVIDIA H100 80GB HBM3, 1980 MHz\n")
    (folder / "overhead_NVIDIA_H100_80GB_HBM3.json").write_text(json.dumps([
        {"device": DEVICE, "date": "2026-12-14T10:00:00", "method": "spatial-hash", "n": 24000, "us": {"run": 90.0}}]))
    (folder / "walk_detail_NVIDIA_H100_80GB_HBM3.txt").write_text("===== spatial-hash, 1M =====\nncu says\n")
    with tarfile.open(folder / "pictures.tar", "w") as tar:
        for name in ("./curtain_24000_steps.png", "../outside.png", "sub/../../deep.png"):
            data = b"\x89PNG fake"
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
        link = tarfile.TarInfo("link.png")
        link.type, link.linkname = tarfile.SYMTYPE, "/etc/passwd"
        tar.addfile(link)


def test_a_session_is_ingested_once_and_read_against_the_targets(tmp_path):
    session, out = tmp_path / "session", tmp_path / "figures"
    session.mkdir()
    out.mkdir()
    fake_session(session)
    lines = ingest.ingest(session, out)
    text = "\n".join(lines)
    assert (out / "curtain_24000_NVIDIA_H100_80GB_HBM3_tiled.json").exists()
    assert (out / "bench.json").exists() and (out / "gpu_session_NVIDIA_H100_80GB_HBM3_2026-12-14.txt").exists()
    # the archive writes plain files by their base names only: nothing above out, no link
    assert sorted(p.name for p in out.glob("*.png") if not p.name.startswith("bench")) == [
        "curtain_24000_steps.png", "deep.png", "outside.png"]
    assert not (tmp_path / "outside.png").exists() and not (out / "link.png").exists()
    # the default sweep (a launch a colour) ran 60 steps only: its target is unmeasured, the tiled run's is read
    assert "issue 15: 24K curtain step, ms (median over the timed steps): not measured" in text
    assert "24K curtain step with the tiled sweep, ms (median over the timed steps): 0.8 (met; target <= 1)" in text
    assert "1M curtain step with the tiled sweep, ms (median): 25 (missed; target <= 20)" in text
    assert ("issue 15: The curtain of 24000 particles on NVIDIA H100 80GB HBM3 (2026-12-14), steps 6 to 60 of both "
            "runs: 1 ms a step tiled, 1.4 ms with a launch a colour (1.40x).") in text
    assert "24K curtain frame, DetectGraph.run() wall ms: 0.09 (met; target <= 0.1), spatial-hash-rows+graph" in text
    assert ("24K curtain frame, GPU ms (replayed back to back): 0.045 (met; target <= 0.05), spatial-hash+graph"
            in text)
    assert "the 24K wall and GPU bests are two walks: no one configuration was measured at both" in text
    assert "1M folded frame ms: not measured" in text  # the stored H100 runs timed no 1M graph
    # the stored H100 runs' HashGrid is the 128^3 grid issue 33 found mis-configured: never compared against; the
    # planted tuned HashGrid and the stored Bvh (set up as its user would) are
    peer_lines = [line for line in text.splitlines() if line.startswith("issue 33:")]
    assert ("issue 33: curtain n = 24000: ours (spatial-hash-rows+graph) 0.090 ms against the fastest peer, "
            "warp-bvh+graph (Warp Bvh over the swept boxes, refitted each frame, queried with each swept box) 0.222 ms: "
            "2.46x faster (met; target >= 1.25x); ours 0.09 (missed; target <= 0.05) ms") in peer_lines  # 0.222 < 0.250
    assert not any("grid128" in line for line in peer_lines)
    assert "issue 33: folded n = 999698: ours not measured beside the peers" in peer_lines  # the test kept no 1M walk
    assert ("issue 33: device certification of the time of impact on NVIDIA H100 80GB HBM3: 10,000,000 cases, "
            "missed 0, late 0: met") in text
    assert ("scan v2 alone, the bucket table of a 24000-particle frame: differs from numpy: not timed" in text
            and "scan v3 alone, the bucket table of a 24000-particle frame: 4.2 us for 65536 values (32 tiles); "
                "graph replays, the zeroing's 1.5 us included" in text)
    profile = json.loads((out / "profile_NVIDIA_H100_80GB_HBM3.json").read_text())
    bench = json.loads((out / "bench.json").read_text())
    again = "\n".join(ingest.ingest(session, out))  # a second time: nothing doubles
    assert json.loads((out / "profile_NVIDIA_H100_80GB_HBM3.json").read_text()) == profile
    assert len(json.loads((out / "bench.json").read_text())["records"]) == len(bench["records"])
    assert len(json.loads((out / "bench.json").read_text())["certifications"]) == 1
    assert "added 0 of" in again
    assert "already held walk_detail_NVIDIA_H100_80GB_HBM3.txt" in again
    assert (out / "walk_detail_NVIDIA_H100_80GB_HBM3.txt").read_text().count("ncu says") == 1
    assert len(json.loads((out / "overhead_NVIDIA_H100_80GB_HBM3.json").read_text())) == 1
    logs = sorted(p.name for p in out.glob("gpu_session_*.txt"))
    assert logs == ["gpu_session_NVIDIA_H100_80GB_HBM3_2026-12-14.txt"]  # the same log: kept once
    (session / "session_log.txt").write_text("a later call of the same day\n")
    ingest.ingest(session, out)
    logs = sorted(p.name for p in out.glob("gpu_session_*.txt"))
    assert logs == ["gpu_session_NVIDIA_H100_80GB_HBM3_2026-12-14.txt",
                    "gpu_session_NVIDIA_H100_80GB_HBM3_2026-12-14_2.txt"]  # the first call's log not overwritten
    assert (out / logs[0]).read_text().startswith("NVIDIA H100")


def test_both_sweeps_are_read_against_the_step_target():
    base = json.loads((FIGURES / "curtain_24000_NVIDIA_H100_80GB_HBM3.json").read_text())
    runs = [dict(base, sweep="tiled", steps=300, step_ms_median=1.03, max_strain=0.08),
            dict(base, sweep="colours", steps=300, step_ms_median=0.96, max_strain=0.12)]
    lines = ingest.targets(runs, None)
    assert "issue 15: 24K curtain step, ms (median over the timed steps): 0.96 (met; target <= 1)" in lines
    assert ("issue 15: 24K curtain step with the tiled sweep, ms (median over the timed steps): 1.03 (missed; "
            "target <= 1)") in lines
    assert any(line.startswith("issue 15: 24K curtain step guarantees over 300 steps")
               and "missed" in line for line in lines)  # the default's strain, 12%, broke the limit


def test_a_missed_guarantee_and_an_empty_folder(tmp_path):
    session = tmp_path / "s"
    session.mkdir()
    with pytest.raises(ValueError, match="none of a GPU session's files"):
        ingest.ingest(session, tmp_path)
    with pytest.raises(SystemExit) as stop:
        ingest.main([str(session), "--out", str(tmp_path / "o")])
    assert stop.value.code == 2
    base = json.loads((FIGURES / "curtain_24000_NVIDIA_H100_80GB_HBM3.json").read_text())
    over = dict(base, sweep="colours", step_ms_median=0.5, max_strain=0.16, steps=300)
    lines = ingest.targets([over], None)
    assert any("24K curtain step guarantees" in line and line.endswith("missed; one graph a step: True") for line in lines)
    assert "issue 14: no bench.json in this session: nothing of the frame measured" in lines
    assert ingest._verdict(1.0, 1.0) == "1 (met; target <= 1)" and "missed" in ingest._verdict(1.001, 1.0)
    assert "missed" in ingest._verdict(0.49, 0.5, "min") and ingest._verdict(None, 1.0) == "not measured"


def test_ours_is_compared_with_the_fastest_fair_peer_and_its_targets():
    """Issue 33's lines: the fastest of the tuned peers at each frame, the ratio against 1.25x and the absolute
    target; the mis-configured 128^3 grid never the peer compared against, however fast it is recorded."""
    ours = {"method": "spatial-hash+graph", "scene": "folded", "n": 1000000, "device_ms": 0.8}
    peers = [{"peer": "warp+graph", "scene": "folded", "n": 1000000, "device_ms": 0.9, "config": {"text": "tuned"}},
             {"peer": "warp-sort+graph", "scene": "folded", "n": 1000000, "device_ms": 0.5},
             {"peer": "warp-grid128+graph", "scene": "folded", "n": 1000000, "device_ms": 0.1}]
    recs = [ours, *peers]
    latest = lambda who, scene, lo, hi: next((r for r in reversed(recs) if (r.get("method") or r.get("peer")) == who  # noqa
                                              and r["scene"] == scene and lo <= r["n"] <= hi), None)
    best = lambda scene, lo, hi: latest("spatial-hash+graph", scene, lo, hi)  # noqa: E731
    line, = ingest.peer_lines(recs, best, latest)
    assert "against the fastest peer, warp-sort+graph (configuration not recorded) 0.500 ms: 0.62x slower (missed" in line
    assert "ours 0.8 (missed; target <= 0.6) ms" in line
    ours["device_ms"] = 0.35
    line, = ingest.peer_lines(recs, best, latest)
    assert "1.43x faster (met; target >= 1.25x); ours 0.35 (met; target <= 0.6) ms" in line


def test_the_walk_variants_are_set_side_by_side(tmp_path):
    """A call's per-node profiles of spatial-hash and the row-run walk's settings print as one table, a row each,
    each setting named (the entry's & or chain of ands, the cell factor, the register cap), the walk's and the
    scatter's node times summed from the nodes; a session without profiles prints no table."""
    base = json.loads((FIGURES / "profile_NVIDIA_H100_80GB_HBM3.json").read_text())[-1]
    nodes = [{"kernel": "bounds_and_cell_size", "us": 50.0}, {"kernel": "scatter_to_buckets", "us": 200.0}]
    records = [dict(base, method="spatial-hash", total_us=1700.0, walk_max_registers=64,
                    nodes=nodes + [{"kernel": "walk_scan_emit", "us": 1380.0}])]
    for eager, factor, walk in ((True, 1, 600.0), (False, 1, 900.0), (True, 2, 500.0)):
        records.append(dict(base, method="spatial-hash-runs", total_us=walk + 250.0, walk_max_registers=64,
                            runs_eager_entry=eager, runs_cell_factor=factor, runs_half_shell=False,
                            nodes=nodes + [{"kernel": "walk_scan_emit_runs", "us": walk}]))
    rows = ingest.walk_variants(records)
    assert len(rows) == 2 + 4
    assert "| spatial-hash | cap 64 | 1700.0 | 1380.0 | 200.0 |" in rows[2]
    assert any("| spatial-hash-runs | entry and-chain, cells 1h, all 27 cells, cap 64 | 1150.0 | 900.0 | 200.0 |" in r for r in rows)
    assert any("entry &, cells 2h, all 27 cells, cap 64 | 750.0 | 500.0 |" in r for r in rows)
    assert ingest.walk_variants([]) == []
    (tmp_path / "call").mkdir()
    (tmp_path / "call" / "profile_NVIDIA_H100_80GB_HBM3.json").write_text(json.dumps(records))
    (tmp_path / "out").mkdir()
    printed = ingest.ingest(tmp_path / "call", tmp_path / "out")
    assert "this call's per-node profiles (GPU time):" in printed and rows[3] in printed
