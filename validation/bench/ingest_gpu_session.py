"""Bring one GPU session's files into the figures folder, and print its numbers beside the issues' targets.

    python -m validation.bench.ingest_gpu_session DIR [--out figures]

``DIR`` holds what one call of ``validation/bench/run_gpu_session.sh`` returned (the device tool returns at most 8
files): the curtain runs' records (``<scene>_<n>_<device>_<sweep>.json``), ``bench.json``,
``profile_<device>.json``, ``session_log.txt`` and ``pictures.tar``.  Each goes where the report and the notes
read it:

* the pictures are unpacked (only plain files, by their base names);
* the curtain records are copied;
* the benchmark's runs are merged into the ``bench.json`` under ``--out`` (``validation.bench.records.merge``, which
  ``python -m validation.bench --merge`` runs, the picture redrawn);
* the profile's records are added to ``profile_<device>.json`` under ``--out``, once each (running this twice
  on the same folder changes nothing);
* ``DetectGraph.run()`` taken apart (``overhead_<device>.json``, ``validation.bench.graph_overhead``) is added to the
  same file under ``--out``, once each record;
* ncu's sections on the walk (``walk_detail_<device>.txt``, ``validation.bench.profile_frame --detail``) are appended
  to the same file under ``--out``, unless it already holds them;
* the log is kept as ``gpu_session_<device>_<date>.txt`` (``_2``, ``_3``... for a later call of the same day).

Then it prints each target of issues 14 and 15 with what the session measured, or ``not measured``, so a
closing note can quote them.  ``--out`` defaults to ``out/ingest`` (ignored by git): the committed figures
are rewritten only on purpose, with ``--out figures``.  A folder that holds none of these files is refused.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import tarfile
from pathlib import Path

from validation import cli

CURTAIN_NAME = re.compile(r"^[a-z-]+_\d+_[A-Za-z0-9_]+_(tiled|colours)\.json$")

# the captured frames that count as ours: the spatial hash with each of its walks
OUR_GRAPHS = ("spatial-hash+graph", "spatial-hash-layers+graph", "spatial-hash-rows+graph", "spatial-hash-runs+graph",
              "spatial-hash-runs-layers+graph")

# issue 15's step targets: (what, n, the record's key, the most it may be)
STEP_TARGETS = (("24K curtain step, ms (median over the timed steps)", 24000, "step_ms_median", 1.0),
                ("1M curtain step, ms (median)", 1000000, "step_ms_median", 20.0))


def curtain_records(folder: Path) -> list[tuple[Path, dict]]:
    return [(p, json.loads(p.read_text())) for p in sorted(folder.glob("*.json")) if CURTAIN_NAME.match(p.name)]


def unpack_pictures(tar_path: Path, out: Path) -> list[str]:
    """Plain files of the archive, written under ``out`` by their base names (an archive cannot write elsewhere)."""
    names = []
    with tarfile.open(tar_path) as tar:
        for member in tar.getmembers():
            if not member.isfile():
                continue
            name = Path(member.name).name
            if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
                continue
            with tar.extractfile(member) as src, open(out / name, "wb") as dst:
                shutil.copyfileobj(src, dst)
            names.append(name)
    return names


def add_profile(records: list, out: Path, kind: str = "profile") -> tuple[Path, int]:
    """Append the records not already in ``out/<kind>_<device>.json``; returns (path, records added)."""
    path = out / f"{kind}_{cli.device_slug(records[0]['device'])}.json"
    old = json.loads(path.read_text()) if path.exists() else []
    key = lambda r: (r["device"], r["date"], r["method"], r["n"])  # noqa: E731
    seen = {key(r) for r in old}
    new = [r for r in records if key(r) not in seen]
    path.write_text(json.dumps(old + new, indent=1))
    return path, len(new)


def append_text_once(source: Path, target: Path) -> bool:
    """Append ``source`` to ``target`` unless ``target`` already holds it; returns whether it was appended."""
    text = source.read_text()
    held = target.read_text() if target.exists() else ""
    if text in held:
        return False
    target.write_text(held + text)
    return True


def unused_name(folder: Path, stem: str, suffix: str, content: bytes) -> Path:
    """``stem + suffix`` in ``folder``, or ``stem_2``, ``stem_3``... if that name holds something else already (a
    second call of the same day must not overwrite the first's log); a file with this very content is reused."""
    k = 1
    while True:
        path = folder / (f"{stem}{suffix}" if k == 1 else f"{stem}_{k}{suffix}")
        if not path.exists() or path.read_bytes() == content:
            return path
        k += 1


def _verdict(value, bound, sense="max") -> str:
    if value is None:
        return "not measured"
    met = value <= bound if sense == "max" else value >= bound
    return f"{value:.4g} ({'met' if met else 'missed'}; target {'<=' if sense == 'max' else '>='} {bound:g})"


FAIR_PEER_GRAPHS = ("warp+graph", "warp-sort+graph", "warp-bvh+graph")  # issue 33's peers, each set up as its best
# user would (the 128^3 HashGrid, warp-grid128, is kept in the records but never compared against)
PEER_RATIO = 1.25  # issue 33: ours this much faster than the best peer
FRAME_MS = {("curtain", 24000): 0.05, ("folded", 24000): 0.05, ("folded", 1000000): 0.6, ("curtain", 1000000): 0.4}


def peer_lines(recs, best, latest) -> list[str]:
    """Issue 33: at each frame where a fair peer was captured, ours (its fastest captured walk) against the fastest of
    them, with the ratio and, at 24K and 1M, the absolute target; "not measured" where no fair peer ran."""
    lines = []
    frames = sorted({(r["scene"], r["n"]) for r in recs if r.get("peer") in FAIR_PEER_GRAPHS and r.get("device_ms")
                     and r.get("agrees", True)})
    for scene, n in frames:
        peers = [latest(p, scene, n, n) for p in FAIR_PEER_GRAPHS]
        peers = [p for p in peers if p and p.get("device_ms") and p.get("agrees", True)]
        ours, top = best(scene, n, n), min(peers, key=lambda p: p["device_ms"])
        if not ours:
            lines.append(f"issue 33: {scene} n = {n}: ours not measured beside the peers")
            continue
        ratio = top["device_ms"] / ours["device_ms"]
        config = (top.get("config") or {}).get("text", "configuration not recorded")
        line = (f"issue 33: {scene} n = {n}: ours ({ours['method']}) {ours['device_ms']:.3f} ms against the fastest "
                f"peer, {top['peer']} ({config}) {top['device_ms']:.3f} ms: {ratio:.2f}x "
                f"{'faster' if ratio >= 1 else 'slower'} ({'met' if ratio >= PEER_RATIO else 'missed'}; target "
                f">= {PEER_RATIO}x)")
        bound = next((ms for (sc, size), ms in FRAME_MS.items() if sc == scene and 0.9 * size <= n <= 1.1 * size), None)
        lines.append(line + (f"; ours {_verdict(ours['device_ms'], bound)} ms" if bound else ""))
    if not frames:
        lines.append("issue 33: ours against the fastest fairly set-up peer: not measured (no tuned peer's captured "
                     "frame in this session)")
    return lines


def targets(curtains: list[dict], bench: dict | None) -> list[str]:
    """One line per target of issues 15 (the cloth step) and 14 (the detection frame)."""
    lines = []
    gpu = [c for c in curtains if not c.get("simulator")]
    from validation.sim.model import SWEEPS  # the default first

    for (what, n, key, bound), sweep in ((t, s) for t in STEP_TARGETS for s in SWEEPS):
        runs = [c for c in gpu if c["n"] == n and c.get("sweep") == sweep and c["steps"] >= 300]
        if sweep != SWEEPS[0] and not runs:
            continue  # the other sweep is reported where it ran the whole 300 steps
        if sweep != SWEEPS[0]:
            what = what.replace(" step,", f" step with the {sweep} sweep,")
        lines.append(f"issue 15: {what}: " + _verdict(runs[-1][key] if runs else None, bound))
        for c in runs[-1:]:
            ok = (c["max_strain"] <= c["stretch_limit"] and c["frozen_after_step_10"] == 0
                  and c["end_overlaps_total"] == 0)
            lines.append(f"issue 15: {what.split(',')[0]} guarantees over {c['steps']} steps: max strain "
                         f"{c['max_strain']:.4g} (limit {c['stretch_limit']:g}), frozen after step 10 "
                         f"{c['frozen_after_step_10']}, end overlaps {c['end_overlaps_total']}: "
                         + ("met" if ok else "missed") + f"; one graph a step: {c.get('uses_graph')}")
    from validation.runs import sweep_ratio_lines  # the report's comparison: over the steps both runs took

    lines += [f"issue 15: {line}" for line in sweep_ratio_lines([c for c in gpu if c["n"] == 24000])]
    if bench is None:
        lines.append("issue 14: no bench.json in this session: nothing of the frame measured")
        return lines
    from validation.bench.records import certification_counts, latest_certifications

    for device, c in latest_certifications(bench).items():
        lines.append(f"issue 33: device certification of the time of impact on {device}: {certification_counts(c)}: "
                     + ("met" if not any(c.get(k) for k in ("missed", "late", "early", "beyond_bound"))
                        and c.get("complete", True) else "missed"))
    recs = bench["records"]
    name = lambda r: r.get("method") or r.get("peer")  # noqa: E731

    def latest(who, scene, lo, hi):
        found = [r for r in recs if name(r) == who and r["scene"] == scene and lo <= r["n"] <= hi]
        return found[-1] if found else None

    def best(scene, lo, hi, key="device_ms"):
        """Our fastest captured frame there (any walk of the spatial hash, the last run of each), or None."""
        found = [latest(who, scene, lo, hi) for who in OUR_GRAPHS]
        found = [r for r in found if r and r.get(key)]
        return min(found, key=lambda r: r[key]) if found else None

    def verdict(rec, key, bound):
        return _verdict(rec[key] if rec else None, bound) + (f", {name(rec)}" if rec else "")

    wall, gpu = best("curtain", 20000, 30000), best("curtain", 20000, 30000, "replay_ms")
    lines.append("issue 14: 24K curtain frame, DetectGraph.run() wall ms: " + verdict(wall, "device_ms", 0.10))
    lines.append("issue 14: 24K curtain frame, GPU ms (replayed back to back): " + verdict(gpu, "replay_ms", 0.05))
    if wall and gpu and name(wall) != name(gpu):
        lines.append("issue 14: (the 24K wall and GPU bests are two walks: no one configuration was measured "
                     "at both)")
    for scene in ("folded", "curtain"):
        lines.append(f"issue 14: 1M {scene} frame ms: " + verdict(best(scene, 900_000, 1_100_000), "device_ms", 1.5))
    lines += peer_lines(recs, best, latest)
    for run in bench["runs"][-1:]:
        for v in run.get("scan_versions", []):
            lines.append(f"issue 14: scan {v['version']} alone, the bucket table of a {v.get('frame_n', '?')}-particle "
                         "frame: " + (v["error"] if "error" in v else
                                      f"{v['scan_us']:.1f} us for {v['n_values']} values ({v['tiles']} tiles)"
                                      + (f"; {v['timing']}, the zeroing's {v['zero_us']:.1f} us included"
                                         if "zero_us" in v else "; one eager launch between events, its launch "
                                         "cost included")))
    versions = [v for run in bench["runs"] for v in run.get("count_versions", []) if "error" not in v]
    for n, bound in ((96000, 0.5), (384000, 0.7)):
        near = [v for v in versions if 0.9 * n <= v["n"] <= 1.1 * n]
        best = max(near, key=lambda v: v["roofline_fraction"]) if near else None
        lines.append(f"issue 14: count pass at {n // 1000}K, fraction of the roofline"
                     + (f" (best version {best['version']})" if best else "") + ": "
                     + _verdict(best["roofline_fraction"] if best else None, bound, "min"))
    return lines


def walk_variants(records: list) -> list[str]:
    """The per-node profiles of one call side by side, a row a (size, method, setting): the frame's GPU time, its
    walk and its scatter, in microseconds; the settings are the runs' (``runs_eager_entry``: the entry's tests
    with & or as a chain of ands; ``runs_cell_factor``: cells 1 or 2 reaches wide; ``runs_half_shell``: half the
    neighbourhood or all of it) and the walk's register cap.
    What tells the row-run walk's changes apart (``figures/PERF_NOTES.md``, "The walk as five runs")."""
    def node_us(rec, prefix):
        return sum(node["us"] for node in rec.get("nodes", []) if node["kernel"].startswith(prefix))

    def setting(rec):
        parts = []
        if "runs_eager_entry" in rec:
            parts.append("entry &" if rec["runs_eager_entry"] else "entry and-chain")
        if "runs_cell_factor" in rec:
            parts.append(f"cells {rec['runs_cell_factor']}h")
        if "runs_half_shell" in rec:
            parts.append("half shell" if rec["runs_half_shell"] else "all 27 cells")
        cap = rec.get("walk_max_registers")
        parts.append(f"cap {cap}" if cap else "no cap")
        return ", ".join(parts)

    rows = ["| n | method | setting | frame us | walk us | scatter us |", "| --- | --- | --- | --- | --- | --- |"]
    for rec in sorted(records, key=lambda r: (r["n"], r["method"], setting(r))):
        rows.append(f"| {rec['n']} | {rec['method']} | {setting(rec)} | {rec['total_us']:.1f} | "
                    f"{node_us(rec, 'walk_scan_emit'):.1f} | {node_us(rec, 'scatter_to_buckets'):.1f} |")
    return rows if len(rows) > 2 else []


def session_files(folder: Path) -> list[Path]:
    """The files of ``folder`` that this module takes."""
    named = [folder / n for n in ("bench.json", "pictures.tar", "session_log.txt")]
    return ([p for p, _ in curtain_records(folder)] + [p for p in named if p.is_file()]
            + sorted(folder.glob("profile_*.json")) + sorted(folder.glob("overhead_*.json"))
            + sorted(folder.glob("walk_detail_*.txt")))


def ingest(folder: Path, out: Path) -> list[str]:
    """Copy, merge and unpack ``folder`` into ``out`` (see the module docstring); returns what it did, line by line."""
    if not session_files(folder):
        raise ValueError(f"{folder} holds none of a GPU session's files (curtain records, bench.json, "
                         "profile_*.json, overhead_*.json, walk_detail_*.txt, pictures.tar, session_log.txt)")
    done = []
    curtains = curtain_records(folder)
    for path, _ in curtains:
        shutil.copyfile(path, out / path.name)
        done.append(f"copied {path.name}")
    bench = None
    if (folder / "bench.json").exists():
        from validation.bench.records import merge

        bench = json.loads((folder / "bench.json").read_text())
        done += merge(bench, out)
    profiles = []
    for path in sorted(folder.glob("profile_*.json")):
        records = json.loads(path.read_text())
        if records:
            target, added = add_profile(records, out)
            done.append(f"added {added} of {len(records)} profile records to {target}")
            profiles += records
    for path in sorted(folder.glob("overhead_*.json")):
        records = json.loads(path.read_text())
        if records:
            target, added = add_profile(records, out, kind="overhead")
            done.append(f"added {added} of {len(records)} overhead records to {target}")
    for path in sorted(folder.glob("walk_detail_*.txt")):
        appended = append_text_once(path, out / path.name)
        done.append(f"{'appended' if appended else 'already held'} {path.name}")
    if (folder / "pictures.tar").exists():
        names = unpack_pictures(folder / "pictures.tar", out)
        done.append(f"unpacked {len(names)} pictures: {', '.join(names)}")
    log = folder / "session_log.txt"
    if log.exists():
        device = curtains[0][1]["device"] if curtains else (bench["runs"][0]["device"] if bench else "device")
        date = curtains[0][1]["date"][:10] if curtains else (bench["runs"][0]["date"] if bench else "undated")
        kept = unused_name(out, f"gpu_session_{cli.device_slug(device)}_{date}", ".txt", log.read_bytes())
        shutil.copyfile(log, kept)
        done.append(f"kept the log as {kept.name}")
    variants = walk_variants(profiles)
    if variants:
        done += ["", "this call's per-node profiles (GPU time):"] + variants
    return done + ["", "targets:"] + targets([c for _, c in curtains], bench)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m validation.bench.ingest_gpu_session", description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="the files one call of validation/bench/run_gpu_session.sh returned")
    ap.add_argument("--out", type=Path, default=Path("out") / "ingest",
                    help="where they go (default out/ingest, ignored by git; --out figures on purpose)")
    args = ap.parse_args(argv)
    if not args.folder.is_dir():
        ap.error(f"argument folder: {args.folder} is not a folder")
    if not session_files(args.folder):
        ap.error(f"argument folder: {args.folder} holds none of a GPU session's files")
    cli.check_output_folder(ap, args.out)
    print("\n".join(ingest(args.folder, args.out)))


if __name__ == "__main__":
    main()
