"""``method="auto"`` against the recorded GPU timings: on every frame, the fastest fixed method and auto's pick.

    python -m validation.bench.auto_check [figures/bench.json] [--tolerance 0.10]

A frame is one (device, scene, n, mode) of ``bench.json``'s method records (peers aside), with mode "eager"
(``detect``: records named by the method) or "graph" (``DetectGraph``: records named ``METHOD+graph``), and
``device_ms`` its time.  For each frame ``check`` gives the fastest fixed method, the method
``kernels.auto.choose_method`` picks for the frame's n and candidates per particle (``candidates / n`` of its
records, which every method agrees on), the pick's time and its ratio to the best; a pick more than
``tolerance`` (10%) slower is flagged, and a pick with no record at that frame is "not measured" (neither passed
nor flagged).  Where the frame has a record of auto itself (``auto``, ``auto+graph``: the benchmark's
``--methods ...,auto`` / ``--graphs ...,auto``), its measured time is auto's time instead, against the best fixed
method's, and the pick is the one it recorded (``picked``); ``source`` says which was used: "measured" (auto's own
record) or "pick" (the estimate from the pick's record).  Exit status 1 when any frame is flagged.

Held out: the thresholds in ``kernels.auto`` were tuned on the H100 frames at about 4K, 24K and 1M particles
(``TUNED_ON``: curtain 4032, 24000, 1000000; folded 3960, 23980, 999698) and on nothing else.  The H100 frames at
96K and 384K (eager only: no captured records there) and every H200 frame validate them (``held_out`` in each row).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from kernels.auto import AUTO, choose_method
from validation import cli

TOLERANCE = 0.10  # auto may be this much slower than the best fixed method on a frame before it is flagged
GRAPH_SUFFIX = "+graph"
TUNING_DEVICE = "NVIDIA H100 80GB HBM3"
TUNED_ON = frozenset({("curtain", 4032), ("curtain", 24000), ("curtain", 1000000),
                      ("folded", 3960), ("folded", 23980), ("folded", 999698)})  # on TUNING_DEVICE


def mode_and_method(label: str) -> tuple[str, str]:
    """A record's method label split into (mode, method): "spatial-hash+graph" -> ("graph", "spatial-hash")."""
    if label.endswith(GRAPH_SUFFIX):
        return "graph", label[:-len(GRAPH_SUFFIX)]
    return "eager", label


def frames(records) -> dict[tuple, dict]:
    """{(device, scene, n, mode): {"times": {method: device_ms}, "candidates": c, "auto": None or {"ms", "picked"}}}
    of the fixed methods' records (the last record of each method at a frame wins), with auto's own record kept apart
    under "auto" (its ``device_ms`` and ``picked``; the last one wins); peers are left out."""
    out: dict[tuple, dict] = {}
    for r in records:
        if not r.get("method"):
            continue  # a peer
        mode, method = mode_and_method(r["method"])
        frame = out.setdefault((r["device"], r.get("scene", "curtain"), int(r["n"]), mode),
                               {"times": {}, "candidates": int(r.get("candidates", 0)), "auto": None})
        if method == AUTO:
            frame["auto"] = {"ms": float(r["device_ms"]), "picked": r.get("picked")}
            continue
        frame["times"][method] = float(r["device_ms"])
        frame["candidates"] = int(r.get("candidates", frame["candidates"]))
    return out


def is_held_out(device: str, scene: str, n: int) -> bool:
    return not (device == TUNING_DEVICE and (scene, n) in TUNED_ON)


def check(records, tolerance: float = TOLERANCE, choose=choose_method) -> list[dict]:
    """One row per frame with a fixed method's record (sorted by device, scene, mode, n): the best fixed method and
    its time, auto's pick, its time (None: not measured) and ratio to the best, ``source`` ("measured": auto's own
    record at the frame; "pick": the pick's record, the estimate used where auto has none) and ``verdict``: "best",
    "within" (at most ``tolerance`` slower), "FLAGGED" or "not measured".  ``choose``: the chooser
    (``choose_method(n, density, graph)``), asked where auto has no record naming its pick."""
    rows = []
    for (device, scene, n, mode), frame in sorted(frames(records).items(), key=lambda kv: (kv[0][0], kv[0][1],
                                                                                           kv[0][3], kv[0][2])):
        times = frame["times"]
        if not times:
            continue  # auto alone at this frame: nothing to compare it with
        best = min(times, key=times.get)
        density = frame["candidates"] / max(n, 1)
        own = frame["auto"]
        pick = (own or {}).get("picked") or choose(n, density, mode == "graph")
        source = "measured" if own is not None else "pick"
        pick_ms = own["ms"] if own is not None else times.get(pick)
        ratio = None if pick_ms is None else pick_ms / times[best]
        if ratio is None:
            verdict = "not measured"
        elif ratio <= 1.0:  # auto is the best (its pick's record, or its own time no slower)
            verdict = "best"
        elif ratio <= 1.0 + tolerance:
            verdict = "within"
        else:
            verdict = "FLAGGED"
        rows.append(dict(device=device, scene=scene, n=n, mode=mode, density=density, best=best,
                         best_ms=times[best], auto=pick, auto_ms=pick_ms, ratio=ratio, source=source, verdict=verdict,
                         held_out=is_held_out(device, scene, n)))
    return rows


def flagged(rows) -> list[dict]:
    """The rows where auto's pick is more than the tolerance slower than the best fixed method."""
    return [r for r in rows if r["verdict"] == "FLAGGED"]


def lines(rows, tolerance: float = TOLERANCE) -> list[str]:
    """The rows as text, a line a frame, and a last line counting the verdicts."""
    out = []
    for r in rows:
        auto = "not measured" if r["auto_ms"] is None else f"{r['auto_ms']:.4f} ms ({r['ratio']:.3f}x, " + (
            "auto's own record)" if r.get("source") == "measured" else "its pick's record)")
        out.append(f"{r['device']}, {r['scene']} {r['n']}, {r['mode']} ({r['density']:.3g} candidates/particle"
                   f"{', held out' if r['held_out'] else ', tuned on'}): best {r['best']} {r['best_ms']:.4f} ms; "
                   f"auto {'picked' if r.get('source') == 'measured' else 'picks'} {r['auto']}: {auto}: "
                   f"{r['verdict']}")
    counts = {v: sum(r["verdict"] == v for r in rows) for v in ("best", "within", "FLAGGED", "not measured")}
    measured = sum(r.get("source") == "measured" for r in rows)
    out.append(f"{len(rows)} frames: " + ", ".join(f"{k} {v}" for k, v in counts.items())
               + f" (flagged: more than {tolerance:.0%} slower than the best fixed method; auto's own time at "
               f"{measured}, its pick's record at {len(rows) - measured})")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m validation.bench.auto_check", description=__doc__.splitlines()[0])
    ap.add_argument("bench", nargs="?", type=cli.existing_file, default=Path("figures") / "bench.json")
    ap.add_argument("--tolerance", type=cli.positive_float, default=TOLERANCE)
    args = ap.parse_args(argv)
    rows = check(json.loads(args.bench.read_text())["records"], args.tolerance)
    print("\n".join(lines(rows, args.tolerance)))
    return 1 if flagged(rows) else 0


if __name__ == "__main__":
    sys.exit(main())
