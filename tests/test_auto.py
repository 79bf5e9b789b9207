"""``method="auto"`` (``kernels.auto``): the chooser, ``detect`` and ``DetectGraph`` through it, and the check of its
picks against the recorded GPU timings (``validation.bench.auto_check``).

The thresholds are tens of thousands of particles; the simulator runs hundreds, so the tests that need a pick to
change set the module's thresholds low (``choose_method`` reads them when called)."""

import json
from pathlib import Path

import numpy as np
import pytest

import kernels
from kernels import auto
from kernels.auto import FrameStats, choose_method
from kernels.frame_graph import DetectGraph
from validation.bench import auto_check
from validation.checks import assert_matches_reference

from conftest import fake_graph_capture, random_motion, sparse_box

ROOT = Path(__file__).resolve().parents[1]


def assert_same(got, want):
    np.testing.assert_array_equal(got.candidates, want.candidates)
    np.testing.assert_array_equal(got.pairs, want.pairs)
    np.testing.assert_array_equal(got.toi, want.toi)


# --- the chooser ------------------------------------------------------------------------------------------

def test_the_pick_changes_exactly_at_each_threshold():
    eager = auto.EAGER_SPATIAL_FROM_N
    assert choose_method(eager - 1) == auto.EAGER_SMALL != auto.EAGER_LARGE == choose_method(eager)
    assert choose_method(eager - 1, 0.99) == auto.EAGER_SMALL  # eager: the density does not move it (both scenes)
    flat, dense = auto.GRAPH_ONE_THREAD_FROM_N_FLAT, auto.GRAPH_ONE_THREAD_FROM_N_DENSE
    assert dense < flat
    for n, stats, want in [(flat - 1, 0.0, auto.GRAPH_SMALL), (flat, 0.0, auto.GRAPH_LARGE),
                           (dense - 1, 1.0, auto.GRAPH_SMALL), (dense, 1.0, auto.GRAPH_LARGE),
                           (dense, None, auto.GRAPH_SMALL),  # no frame yet: taken as flat
                           (dense, FrameStats(dense, dense), auto.GRAPH_LARGE),  # a folded frame before
                           (dense, FrameStats(dense, dense // 10), auto.GRAPH_SMALL)]:  # a flat one
        assert choose_method(n, stats, graph=True) == want, (n, stats)
    assert auto.GRAPH_SMALL != auto.GRAPH_LARGE
    # every pick is a registered method, and a captured one can be captured
    assert {auto.EAGER_SMALL, auto.EAGER_LARGE} <= set(kernels.METHODS)
    assert {auto.GRAPH_SMALL, auto.GRAPH_LARGE} <= set(kernels.GRAPH_METHODS)
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="n must be"):
            choose_method(bad)
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="density"):
            choose_method(10, bad, graph=True)


def test_an_unknown_method_lists_auto_among_the_choices():
    for make in (lambda: kernels.detect(np.eye(4, 3), np.eye(4, 3) + 0.1, 0.3, method="fastest"),
                 lambda: DetectGraph(10, 0.1, "fastest")):
        with pytest.raises(ValueError, match=r"method must be one of \(.*'spatial-hash'.*'auto'\), got 'fastest'"):
            make()
    with pytest.raises(ValueError, match="captures only .* or 'auto'"):
        DetectGraph(10, 0.1, "balanced")


# --- detect(..., method="auto") ---------------------------------------------------------------------------

@pytest.mark.parametrize("n, want", [(37, auto.EAGER_SMALL), (203, auto.EAGER_LARGE)])
def test_detect_auto_is_the_method_it_picks(rng, monkeypatch, n, want):
    """Eager auto on a random frame: the pick (both sides of a lowered threshold), and exactly the picked method's
    result (pairs, candidates, times of impact), which the float64 reference and another method agree with."""
    monkeypatch.setattr(auto, "EAGER_SPATIAL_FROM_N", 100)
    x0, x1 = random_motion(rng, n, box=sparse_box(n, per_50=0.35), step=0.05)
    radius = rng.uniform(0.04, 0.06, n)
    springs = np.stack([np.arange(0, n - 1, 4), np.arange(1, n, 4)], 1)
    ws = kernels.Workspace()
    got = kernels.detect(x0, x1, radius, method="auto", exclude=springs, workspace=ws)
    assert got.method == want == choose_method(n)
    assert len(got.candidates) > 0
    assert_same(got, kernels.detect(x0, x1, radius, method=want, exclude=springs))
    other = "balanced" if want != "balanced" else "spatial-hash"
    np.testing.assert_array_equal(got.pairs, kernels.detect(x0, x1, radius, method=other, exclude=springs).pairs)
    assert_matches_reference(got, x0, x1, radius, springs)
    assert ws.frame_stats == FrameStats(n, len(got.candidates))  # what the next frame's choice reads
    dev = kernels.detect(x0, x1, radius, method="auto", exclude=springs, workspace=ws, output="device")
    assert dev.method == want
    assert_same(dev.to_host(), got)


# --- DetectGraph(method="auto") ---------------------------------------------------------------------------

def sheet(rng, folded: bool, nx=7, ny=29, spacing=0.1, gap=0.03):
    """A jittered nx x ny sheet (n = 203), flat, or folded like a letter into three layers ``gap`` apart (each
    particle then over or under one or two others: about one candidate a particle at R = 0.04)."""
    iy, ix = np.divmod(np.arange(nx * ny), nx)
    x, y, z = ix * spacing, iy * spacing, np.zeros(nx * ny)
    if folded:
        third = (ny + 2) // 3
        layer = iy // third
        k = iy % third
        y = np.where(layer == 1, (third - 1 - k), k) * spacing
        z = layer * gap
    x0 = np.stack([x, y, z], 1) + rng.normal(0, 0.002, (nx * ny, 3)) + rng.uniform(-5, 5, 3)
    return x0, x0 + rng.normal(0, 0.002, x0.shape)


def test_graph_auto_recaptures_when_a_flat_sheet_folds(rng, monkeypatch):
    """DetectGraph(method="auto") at n = 203 with the captured thresholds lowered so that a flat frame picks the
    three-thread walk and a folded one the one-thread walk: the pick follows the last frame's density, the graph is
    recorded again each time it changes (and only then: recordings counted through a faked capture), and every
    frame is exactly the result of the method that ran it."""
    fake_graph_capture(monkeypatch)
    monkeypatch.setattr(auto, "GRAPH_ONE_THREAD_FROM_N_FLAT", 10_000)
    monkeypatch.setattr(auto, "GRAPH_ONE_THREAD_FROM_N_DENSE", 150)
    radius = 0.04
    graph = DetectGraph(203, radius, "auto")
    graph.captured._device_api = "a graph API"  # as on a GPU: recording is possible
    assert graph.method == "auto" and graph.chosen == auto.GRAPH_SMALL  # no frame yet: taken as flat
    flat, folded = auto.GRAPH_SMALL, auto.GRAPH_LARGE
    # (frame, the method that runs it, recordings after it)
    plan = [("flat", flat, 1), ("flat", flat, 1), ("folded", flat, 1), ("folded", folded, 2), ("folded", folded, 2),
            ("flat", folded, 2), ("flat", flat, 3)]
    for kind, ran, captures in plan:
        x0, x1 = sheet(rng, folded=kind == "folded")
        got = graph.run(x0, x1)
        assert (got.method, graph.captures) == (ran, captures), (kind, ran, captures)
        host = got.to_host()
        assert_same(host, kernels.detect(x0, x1, radius, method=ran, origin=got.origin))
        per_particle = got.m / 203
        assert (per_particle >= 0.8) if kind == "folded" else (per_particle < 0.05), (kind, got.m)
        assert graph.ws.frame_stats == FrameStats(203, got.m)
    assert_matches_reference(host, x0, x1, radius, origin=got.origin)


def test_a_fixed_graph_method_never_changes(rng, monkeypatch):
    monkeypatch.setattr(auto, "GRAPH_ONE_THREAD_FROM_N_DENSE", 150)
    graph = DetectGraph(203, 0.04, auto.GRAPH_SMALL)
    for kind in (False, True, True):
        got = graph.run(*sheet(rng, folded=kind))
        assert got.method == graph.chosen == auto.GRAPH_SMALL


# --- the check against the recorded timings ---------------------------------------------------------------

def planted(n, scene, times: dict, candidates=0, device="GPU X"):
    return [dict(method=m, n=n, scene=scene, device=device, device_ms=t, candidates=candidates)
            for m, t in times.items()]


def test_the_bench_check_flags_a_slow_pick_and_passes_a_close_one():
    n = 5000
    pick = choose_method(n, 0.0)  # eager, flat
    rival = next(m for m in kernels.METHODS if m != pick)
    pick_g = choose_method(n, 1.0, graph=True)
    rival_g = next(m for m in kernels.GRAPH_METHODS if m != pick_g)
    records = (planted(n, "slow", {pick: 1.2, rival: 1.0})  # 20% slower: flagged
               + planted(n, "close", {pick: 1.05, rival: 1.0})  # 5%: passes
               + planted(n, "fastest", {pick: 0.9, rival: 1.0})
               + planted(n, "missing", {rival: 1.0, "hierarchy": 3.0})  # no record of the pick: not measured
               + planted(n, "slow", {pick_g + "+graph": 1.0, rival_g + "+graph": 0.8}, candidates=n)  # graph, dense
               + planted(n, "alone", {"auto": 0.1})  # auto with no fixed method beside it: no row
               + [dict(peer="warp", n=n, scene="slow", device="GPU X", device_ms=0.01)])  # nor is a peer
    rows = {(r["scene"], r["mode"]): r for r in auto_check.check(records)}
    assert set(rows) == {("slow", "eager"), ("close", "eager"), ("fastest", "eager"), ("missing", "eager"),
                         ("slow", "graph")}
    slow = rows["slow", "eager"]
    assert (slow["verdict"], slow["best"], slow["auto"]) == ("FLAGGED", rival, pick)
    assert slow["ratio"] == pytest.approx(1.2)
    assert rows["close", "eager"]["verdict"] == "within" and rows["close", "eager"]["ratio"] == pytest.approx(1.05)
    assert rows["fastest", "eager"]["verdict"] == "best"
    missing = rows["missing", "eager"]
    assert (missing["verdict"], missing["auto_ms"], missing["ratio"]) == ("not measured", None, None)
    graph = rows["slow", "graph"]  # 25% slower, picked for a dense frame: flagged
    assert (graph["verdict"], graph["auto"], graph["best"]) == ("FLAGGED", pick_g, rival_g)
    assert [(r["scene"], r["mode"]) for r in auto_check.flagged(rows.values())] == [("slow", "eager"),
                                                                                      ("slow", "graph")]
    text = "\n".join(auto_check.lines(list(rows.values())))
    assert "not measured" in text and "FLAGGED 2" in text and "its pick's record" in text
    assert {r["source"] for r in rows.values()} == {"pick"}
    # the tolerance is the boundary: 20% slower passes a 25% tolerance
    assert auto_check.check(planted(n, "slow", {pick: 1.2, rival: 1.0}), tolerance=0.25)[0]["verdict"] == "within"


@pytest.mark.parametrize("mode", ["eager", "graph"])
def test_the_bench_check_prefers_auto_s_own_record(mode):
    """Where a frame has a record of auto itself (auto / auto+graph), its measured time is auto's time: 20% slower
    than the best fixed method is flagged, 5% is not, whatever the pick's own record says."""
    n, suffix = 5000, "+graph" if mode == "graph" else ""
    fixed = kernels.GRAPH_METHODS if mode == "graph" else kernels.METHODS
    pick = choose_method(n, 0.0, mode == "graph")
    rival = next(m for m in fixed if m != pick)
    rec = lambda scene, auto_ms: planted(n, scene, {pick + suffix: 1.0, rival + suffix: 1.0,  # noqa: E731
                                                    "auto" + suffix: auto_ms})
    records = rec("slow", 1.2) + rec("close", 1.05) + planted(n, "none", {pick + suffix: 1.5, rival + suffix: 1.0})
    for r in records:
        if r["method"] == "auto" + suffix:
            r["picked"] = pick
    rows = {r["scene"]: r for r in auto_check.check(records)}
    slow, close, none = rows["slow"], rows["close"], rows["none"]
    assert (slow["source"], slow["verdict"], slow["auto"]) == ("measured", "FLAGGED", pick)
    assert slow["ratio"] == pytest.approx(1.2) and slow["auto_ms"] == pytest.approx(1.2)
    assert (close["source"], close["verdict"]) == ("measured", "within") and close["ratio"] == pytest.approx(1.05)
    assert (none["source"], none["verdict"]) == ("pick", "FLAGGED") and none["ratio"] == pytest.approx(1.5)
    assert [r["scene"] for r in auto_check.flagged(rows.values())] == ["none", "slow"]
    text = "\n".join(auto_check.lines(list(rows.values())))
    assert "auto's own record" in text and "its pick's record" in text and "auto's own time at 2" in text


def test_the_bench_check_command_fails_on_a_flagged_frame(tmp_path, capsys):
    n = 5000
    pick = choose_method(n, 0.0)
    rival = next(m for m in kernels.METHODS if m != pick)
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({"runs": [], "records": planted(n, "slow", {pick: 1.2, rival: 1.0})}))
    assert auto_check.main([str(path)]) == 1
    path.write_text(json.dumps({"runs": [], "records": planted(n, "close", {pick: 1.08, rival: 1.0})}))
    assert auto_check.main([str(path)]) == 0
    assert "within" in capsys.readouterr().out


def test_auto_is_within_ten_percent_on_every_recorded_frame():
    """The stored GPU records (figures/bench.json): no frame where auto's pick is measured and more than 10% slower
    than the best fixed method, on the frames the thresholds were tuned on and on the held-out ones."""
    rows = auto_check.check(json.loads((ROOT / "figures" / "bench.json").read_text())["records"])
    assert not auto_check.flagged(rows), "\n".join(auto_check.lines(auto_check.flagged(rows)))
    measured = [r for r in rows if r["verdict"] != "not measured"]
    held_out = [r for r in measured if r["held_out"]]
    assert len(measured) >= 20 and len(held_out) >= 10, auto_check.lines(rows)
    assert {r["mode"] for r in held_out} == {"eager", "graph"}
