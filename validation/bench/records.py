"""The benchmark's records: ``bench.json`` written and merged, its picture, and what the report reads of it.

``write`` keeps, per device, scene, method (or peer) and n, the latest record, and every run; ``merge`` brings a
device call's file in; ``figure`` / ``plot`` draw it; ``summary`` and ``table`` are the report's benchmark lines
(``validation.report``).

The device certifications of the time of impact (``validation.bench.certify``: ``kind: "certification"``, with
``device``, ``date``, ``started``, ``cases``, ``missed``, ``late``, ``seeds``, ``seconds``) are kept beside the timing
records, under the file's ``certifications`` key (they have no scene, method or n, which every reader of
``records`` expects): ``write_certification`` adds or replaces one (by device and start), ``merge`` brings them in
too, and ``certification_line`` is the report's one line for a device's latest.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from validation import cli


def latest_by(records, key) -> dict:
    """The last record of each ``key(record)`` (records and runs are kept in order, so the latest measurement)."""
    latest = {}
    for r in records:
        latest[key(r)] = r
    return latest


def record_key(r: dict) -> tuple:
    return r["device"], r.get("scene", "curtain"), who(r), r["n"]


def write(out: Path, run: dict, records: list, sim: bool, with_plot: bool = True) -> Path:
    """bench.json keeps, per device, scene, method (or peer) and n, the latest record; every record keeps its
    date, and every run (with its roofline, launch cost and sweeps) is kept, so a short device call that
    re-times a few methods replaces only those.  The simulator writes its own file."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / ("bench_simulator.json" if sim else "bench.json")
    data = json.loads(path.read_text()) if path.exists() and not sim else {"runs": [], "records": []}
    same_run = lambda r: r["device"] == run["device"] and r["date"] == run["date"] and r.get("scenes") == run.get(  # noqa
        "scenes") and r.get("started") == run.get("started")
    data["runs"] = [r for r in data["runs"] if not same_run(r)] + [run]
    new = {record_key(r) for r in records}
    data["records"] = [r for r in data["records"] if record_key(r) not in new] + records
    path.write_text(json.dumps(data, indent=1))
    if with_plot:
        plot(data, out, run["device"], sim)
    return path


def merge(other: dict, out: Path) -> list[str]:
    """Write every run of ``other`` (a device call's bench.json) with its records into ``out``'s (``write``), and its
    certifications (``write_certification``); returns a line per run and per certification."""
    lines = []
    for run in other.get("runs", []):
        recs = [r for r in other["records"] if r["device"] == run["device"] and r.get("scene") in run["scenes"]]
        path = write(out, run, recs, sim=False)
        lines.append(f"merged {len(recs)} records of {run['device']} ({', '.join(run['scenes'])}, {run['date']}) "
                     f"into {path}")
    for rec in other.get("certifications", []):
        path = write_certification(out, rec, sim=False)
        lines.append(f"merged the certification of {rec['device']} ({rec['date']}: {certification_counts(rec)}) "
                     f"into {path}")
    return lines


CERTIFICATION = "certification"  # the ``kind`` of a certification record


def certification_key(r: dict) -> tuple:
    return r["device"], r.get("started", r["date"])


def write_certification(out: Path, rec: dict, sim: bool) -> Path:
    """Add ``rec`` (a ``kind: "certification"`` record) to ``out``'s bench.json (``bench_simulator.json`` in the
    simulator), replacing the record of the same device and start (a run that rewrites its record batch by batch,
    or the same file merged twice); the runs and timing records there are kept."""
    if rec.get("kind") != CERTIFICATION:
        raise ValueError(f"not a certification record (kind {rec.get('kind')!r})")
    out.mkdir(parents=True, exist_ok=True)
    path = out / ("bench_simulator.json" if sim else "bench.json")
    data = json.loads(path.read_text()) if path.exists() else {"runs": [], "records": []}
    key = certification_key(rec)
    data["certifications"] = [r for r in data.get("certifications", []) if certification_key(r) != key] + [rec]
    path.write_text(json.dumps(data, indent=1))
    return path


def latest_certifications(data: dict | None) -> dict:
    """{device: its latest certification record} of a bench.json's data (by start, the order kept as a tie-break)."""
    recs = sorted((data or {}).get("certifications", []), key=lambda r: r.get("started", r["date"]))
    return latest_by(recs, lambda r: r["device"])


def certification_counts(r: dict) -> str:
    more = "".join(f", {k.replace('_', ' ')} {r[k]}" for k in ("early", "beyond_bound") if r.get(k))
    cut = "" if r.get("complete", True) else f" (cut off: {r['cases']} of {r['planned']} cases judged)"
    return f"{r['cases']:,} cases, missed {r['missed']}, late {r['late']}{more}{cut}"


def certification_line(data: dict | None) -> str:
    """The report's line: each device's latest certification (cases, missed, late, device, date), or "not
    measured"."""
    latest = latest_certifications(data)
    if not latest:
        return ("Device certification of the time of impact (`python -m validation.bench.certify`): not measured.")
    return ("Device certification of the time of impact (`python -m validation.bench.certify`, far-closing grazing "
            "pairs against float64): " + "; ".join(f"{certification_counts(r)}, on {r['device']}, {r['date']}"
                                                    for r in latest.values()) + ".")


def is_fair(r: dict) -> bool:
    """Whether a peer's record may stand as a comparison: not one of the configurations issue 33 found set up wrong
    (its ``config`` says ``fair: false``: Warp's HashGrid with a 128^3 grid folding a large frame's cells)."""
    return (r.get("config") or {}).get("fair", True)


def fairness_rows(records: list) -> list[dict]:
    """Frames where one device measured ours and Warp's HashGrid in both settings (lesson 14): per (device, scene, n)
    the latest records of ours' fastest method, of ``warp-grid128`` (the 128^3 grid) and of the tuned ``warp``,
    each peer captured as a graph where it was measured so (else eager), with the names used."""
    latest = latest_by(records, record_key)
    frames = sorted({(r["device"], r.get("scene", "curtain"), r["n"]) for r in latest.values()})
    rows = []
    for device, scene, n in frames:
        here = [r for r in latest.values() if (r["device"], r.get("scene", "curtain"), r["n"]) == (device, scene, n)
                and r.get("device_ms") and r.get("agrees", True) and r.get("on", "GPU") == "GPU"]
        peer = lambda *names: next((r for name in names for r in here if r.get("peer") == name), None)  # noqa
        old, tuned = peer("warp-grid128+graph", "warp-grid128"), peer("warp+graph", "warp")
        ours = [r for r in here if r.get("method")]
        if old and tuned and ours:
            best = min(ours, key=lambda r: r["device_ms"])
            rows.append({"device": device, "scene": scene, "n": n, "ours": best["method"], "ours_ms": best["device_ms"],
                         "old": old["peer"], "old_ms": old["device_ms"], "tuned": tuned["peer"],
                         "tuned_ms": tuned["device_ms"]})
    return rows


def who(r: dict) -> str:
    return r.get("method") or "peer " + r["peer"] + (" (CPU)" if r.get("on") == "CPU" else "")


def plot(data: dict, out: Path, device: str, sim: bool) -> Path:
    """Writes ``figure()`` to ``DIR/bench_<device>.png`` (``bench_simulator.png`` in the simulator)."""
    from validation.plots import save

    slug = "simulator" if sim else cli.device_slug(device)
    return save(figure(data, device, sim), out / f"bench_{slug}.png")


LINE_GROUPS = (  # (label, style, colour, which records): at most eight lines a panel, in colours told apart
    ("ours: fastest captured method at each n", "-o", "#1f77b4", lambda r: (r.get("method") or "").endswith("+graph")),
    ("ours: fastest eager method at each n", "-o", "#17becf",
     lambda r: bool(r.get("method")) and not r["method"].endswith("+graph")),
    ("Warp HashGrid, tuned (best cell factor)", "--s", "#d62728", lambda r: r.get("peer") in ("warp", "warp+graph")),
    ("sort-based grid (Warp)", "--s", "#ff7f0e", lambda r: r.get("peer") in ("warp-sort", "warp-sort+graph")),
    ("Warp Bvh", "--s", "#2ca02c", lambda r: r.get("peer") in ("warp-bvh", "warp-bvh+graph")),
    ("Warp HashGrid 128^3 (mis-configured)", ":x", "#7f7f7f",
     lambda r: r.get("peer") in ("warp-grid128", "warp-grid128+graph")),
    ("CuPy brute force", "--^", "#9467bd", lambda r: r.get("peer") == "cupy"),
    ("fastest CPU peer (cKDTree, ipctk, FCL)", "--v", "#8c564b", lambda r: r.get("on") == "CPU"),
)


def figure_lines(recs: list) -> dict:
    """The benchmark figure's lines: per group of ``LINE_GROUPS``, the fastest time at each n among the latest
    records of its members (a peer's wrong answer is no time).  Keys (label, style, colour); groups with no record
    are left out."""
    latest = latest_by(recs, record_key).values()
    lines = {}
    for label, style, colour, member in LINE_GROUPS:
        points = {}
        for r in latest:
            ms = r.get("device_ms") if r.get("device_ms") is not None else r.get("total_ms")
            if member(r) and ms is not None and r.get("agrees", True):
                points[r["n"]] = min(ms, points.get(r["n"], ms))
        if points:
            lines[(label, style, colour)] = points
    return lines


def figure(data: dict, device: str, sim: bool):
    """One row per scene: time per frame against n (ours solid, peers dashed; at most eight lines, ``LINE_GROUPS``:
    every method's own numbers are in ``bench.json`` and the report's table), and the stages at 24K.
    Legends sit under their panels, off the data."""
    from validation.plots import plain_numbers, pyplot

    plt = pyplot()
    recs = [r for r in data["records"] if r["device"] == device]
    scenes = sorted({r["scene"] for r in recs}) or ["curtain"]
    fig, axes = plt.subplots(len(scenes), 2, figsize=(13, 6.2 * len(scenes)), squeeze=False, layout="constrained")
    where = "CUDA simulator: Python times, not GPU times" if sim else device
    colours = plt.get_cmap("tab20").colors
    for row, scene in enumerate(scenes):
        at_scene = [r for r in recs if r["scene"] == scene]
        ax = axes[row, 0]
        for (label, style, colour), points in figure_lines(at_scene).items():
            ns = sorted(points)
            ax.plot(ns, [points[n] for n in ns], style, color=colour, label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        plain_numbers(ax.xaxis)
        plain_numbers(ax.yaxis)
        ax.set_xlabel("particles n")
        ax.set_ylabel("ms per frame (device_ms; CPU peers: wall clock)")
        ax.set_title(f"{scene} frames: detection time per frame ({where})", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.12))
        ax = axes[row, 1]
        methods = [r for r in at_scene if r.get("method")]
        ns = sorted({r["n"] for r in methods})
        n_bar = min(ns, key=lambda v: abs(np.log(v / 24000))) if ns else 0  # the curtain's size, or nearest
        at = sorted([r for r in methods if r["n"] == n_bar], key=lambda r: r["method"])
        stages = [k for k in ("graph", "upload", "bounds", "hash", "bucket_scan", "scatter", "refit", "traverse",
                              "compact", "count", "scan", "read_total", "emit", "check")
                  if any(k in r["stage_ms"] for r in at)]
        bottom = np.zeros(len(at))
        for c, k in enumerate(stages):
            v = np.array([r["stage_ms"].get(k, 0.0) for r in at])
            ax.bar([r["method"] for r in at], v, bottom=bottom, label="whole frame (one graph)" if k == "graph" else k,
                   color=colours[c % 20])
            bottom += v
        ax.set_xlabel("method")
        ax.set_ylabel("ms (stacked stage medians, CUDA events)")
        ax.set_title(f"{scene}: where the time goes at n = {n_bar} (inputs on the device)", fontsize=9)
        plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
        ax.legend(fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.3))
    return fig


def summary(data: dict, device: str) -> str:
    """What the run found, computed from its records (for the report), one line per scene and size."""
    recs = [r for r in data["records"] if r["device"] == device]
    runs = [r for r in data["runs"] if r["device"] == device]
    run = runs[-1]  # the latest: its roofline and launch cost
    lines = []
    for scene in sorted({r["scene"] for r in recs}):
        methods = [r for r in recs if r.get("method") and r["scene"] == scene]
        for n in sorted({r["n"] for r in methods}):
            # each method's latest record at this size, then the fastest of those
            at = list(latest_by((r for r in methods if r["n"] == n), lambda r: r["method"]).values())
            best = min(at, key=lambda r: r["device_ms"])
            text = (f"{scene}, n = {n} ({at[0]['candidates']} candidates): best `{best['method']}`, "
                    f"{best['device_ms']:.3f} ms device time, {best['total_ms']:.2f} ms numpy to numpy")
            latest = latest_by((r for r in recs if r.get("peer") and r.get("on") == "GPU" and r["n"] == n
                                 and r["scene"] == scene and r["device_ms"]), lambda r: r["peer"])
            latest = {k: r for k, r in latest.items() if r.get("agrees", True)}  # a peer's wrong count is no time
            unfair = {k: latest.pop(k) for k in [k for k, r in latest.items() if not is_fair(r)]}
            cupy = latest.pop("cupy", None)
            if cupy:
                text += f"; {cupy['device_ms'] / best['device_ms']:.1f}x faster than cupy ({cupy['device_ms']:.2f} ms)"
            if latest:  # against the fastest of the others (Warp's, eager or captured), named
                p = min(latest.values(), key=lambda r: r["device_ms"])
                ratio = p["device_ms"] / best["device_ms"]
                text += (f"; {ratio:.1f}x faster than the fastest GPU peer measured at this frame, {p['peer']} ({p['device_ms']:.2f} ms)"
                         if ratio >= 1 else f"; {1 / ratio:.1f}x slower than {p['peer']} ({p['device_ms']:.2f} ms)")
            for r in unfair.values():  # measured, kept, and never the peer ours is said to beat
                text += (f"; {r['peer']} {r['device_ms']:.2f} ms, mis-configured ({r['config']['text']}), "
                         "no comparison")
            lines.append(text)
    roof = run["roofline"]["tests_per_s"]
    for method in ("balanced", "balanced-tiled"):
        fr = [r for r in recs if r.get("method") == method and r.get("roofline_fraction")]
        if fr:
            top = max(fr, key=lambda r: r["roofline_fraction"])
            lines.append(f"`{method}` count pass: up to {100 * top['roofline_fraction']:.0f}% of the measured "
                         f"AABB-test roofline ({roof:.3g} tests/s), {top['tests_per_s']:.3g} tests/s at n = {top['n']}")
    latest_versions = latest_by((v for r in runs for v in r.get("count_versions", [])),
                                 lambda v: (v["version"], v.get("scene"), v["n"]))
    for v in latest_versions.values():
        if "error" not in v:
            lines.append(f"count pass {v['version']} alone ({v['scene']}, n = {v['n']}): {v['count_ms']:.3f} ms, "
                         f"{100 * v['roofline_fraction']:.0f}% of the roofline")
    latest_graphs = latest_by((r for r in recs if r.get("method", "").endswith("+graph") and r.get("replay_ms")),
                               lambda r: (r["method"], r["scene"], r["n"]))
    for r in latest_graphs.values():
        lines.append(f"`{r['method']}` ({r['scene']}, n = {r['n']}): {r['device_ms']:.3f} ms a frame with its "
                     f"sync and read of m; {r['replay_ms']:.3f} ms of GPU time when replayed back to back")
    if "launch_cost" in run:
        lc = run["launch_cost"]
        lines.append(f"one launch from Python costs {lc['1_arg_us']:.0f} us with one array argument and "
                     f"{lc['12_args_us']:.0f} us with twelve (empty kernels back to back)")
    return "\n".join(f"- {line}" for line in lines) if lines else "No benchmark records."


def expected(peer: dict) -> str:
    """What a peer's count should have been: ours, or the range from the float64 reference's count to ours."""
    least = peer.get("expected_at_least", peer["expected"])
    return str(peer["expected"]) if least == peer["expected"] else f"{least} to {peer['expected']}"


def table(records: list) -> str:
    """Markdown table of the records; a date column when they come from more than one day's runs."""
    when = lambda r: r.get("started", r.get("date", ""))[:16].replace("T", " ")  # noqa: E731
    dated = len({when(r) for r in records}) > 1
    lines = ["| scene | who | n | device_ms | total_ms | count ms | tests/s | roofline | candidates |"
             + (" date |" if dated else ""), "|---" * (10 if dated else 9) + "|"]
    for r in sorted(records, key=lambda r: (r["scene"], r["n"], r.get("method") or "~" + r["peer"])):
        dev = f"{r['device_ms']:.3f}" if r.get("device_ms") is not None else "-"
        count = f"{r['stage_ms']['count']:.3f}" if "count" in r.get("stage_ms", {}) else "-"
        tps = f"{r['tests_per_s']:.2e}" if r.get("tests_per_s") else "-"
        roof = f"{100 * r['roofline_fraction']:.0f}%" if r.get("roofline_fraction") else "-"
        cand = str(r["candidates"]) + ("" if r.get("agrees", True) else f" (expected {expected(r)})")
        lines.append(f"| {r['scene']} | {who(r)} | {r['n']} | {dev} | {r['total_ms']:.3f} | {count} | {tps} | "
                     f"{roof} | {cand} |" + (f" {when(r)} |" if dated else ""))
    return "\n".join(lines)

