"""What the report reads from ``figures/``: the stored Fig. 12 sweeps, the cloth runs of ``validation.sim.run``
(on a GPU, and in the float64 twin), and the benchmark (``bench.json``); and what a stored record says of
itself (its strain sweep, whether it counted its freezes and overlaps, the items it skipped).  No Markdown
here: ``validation.report.render_stored`` writes the report's text on them."""

from __future__ import annotations

import glob
import json
from pathlib import Path

from validation.runs import frame_ms, loglog_slope

ROOT = Path(__file__).resolve().parents[2]
FIGURES = ROOT / "figures"  # the stored runs, and the committed reference report
DEFAULT_STRETCH_LIMIT = 0.1  # validation.sim.cloth.Cloth's default: the limit of stored runs that did not record theirs


# ---------------------------------------------------------------- Fig. 12 ----------------------------------

def timing_sweeps(this_run: dict | None) -> list[dict]:
    """Fig. 12 sweeps: the stored GPU runs (figures/fig12_<device>.json), then this run's, each with the
    log-log slope of its time per frame against n, per method."""
    out = []
    for path in sorted(glob.glob(str(FIGURES / "fig12_*.json"))):
        data = json.loads(Path(path).read_text())
        if not data.get("simulator"):
            data["source"] = f"stored run `{Path(path).relative_to(ROOT)}`"
            out.append(data)
    if this_run:
        out.append(this_run)
    for data in out:
        data["slopes"] = {m: loglog_slope(*_ns_ms(data["records"], m)) for m in _methods(data["records"])}
    return out


def _methods(records):
    return sorted({r["method"] for r in records})


def _ns_ms(records, method):
    rs = sorted((r for r in records if r["method"] == method), key=lambda r: r["n"])
    return [r["n"] for r in rs], [frame_ms(r) for r in rs]


# ---------------------------------------------------------------- the cloth runs ----------------------------

def run_records(folder: Path) -> list[tuple[Path, dict]]:
    """(path, record) of every ``validation.sim.run`` record in ``folder``, either engine."""
    runs = []
    for path in sorted(folder.glob("*_*.json")):
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(rec, dict) and {"scene", "n", "max_strain"} <= rec.keys():
            runs.append((path, rec))
    return runs


def device_runs(folder: Path) -> list[tuple[Path, dict]]:
    """The device runs of ``run_records`` (``<scene>_<n>_<device>_<sweep>.json``); the simulator's CPU
    times are no step times, and neither are the float64 twin's."""
    return [(p, r) for p, r in run_records(folder)
            if r.get("engine", "device") == "device" and "step_ms_median" in r and not r.get("simulator")]


def twin_runs(folder: Path) -> list[tuple[Path, dict]]:
    """The float64 twin's runs of ``run_records`` (``--engine twin``: ``<scene>_<n>_float64-twin.json``)."""
    from validation.sim.twin import TWIN_ENGINE  # heavy (the cloth and its kernels): only for its one name

    return [(p, r) for p, r in run_records(folder) if r.get("engine") == TWIN_ENGINE]


def sweep_label(r) -> str:
    """How a stored cloth run swept its strain limits; records from before the tiled sweep carry no "sweep"."""
    if "sweep" not in r:
        return "before the tiled sweep"
    return {"tiled": "tiled", "colours": "a launch a colour"}.get(r["sweep"], str(r["sweep"]))


def counts_guarantees(r) -> bool:
    """Whether a stored cloth run counted its freezes and overlaps (records of 2026-12-13 did not, and kept the
    strain of their last state only)."""
    return {"frozen_after_step_10", "end_overlaps_total"} <= r.keys()


# ---------------------------------------------------------------- the benchmark -----------------------------

def bench_data():
    """``figures/bench.json`` (``python -m validation.bench`` on a GPU), or None where none is stored."""
    path = FIGURES / "bench.json"
    return json.loads(path.read_text()) if path.exists() else None


def skipped_who(item: dict) -> str:
    """The method, or 'peer <name>', of a benchmark record or skipped item."""
    return item.get("method") or "peer " + item.get("peer", "?")


def open_skips(runs, recs) -> list[dict]:
    """The runs' skipped items less those another run measured (a record of the same method or peer, scene
    and n): what is still unmeasured."""
    measured = {(skipped_who(r), r.get("scene"), r["n"]) for r in recs}
    return [k for run in runs for k in run["skipped"] if (skipped_who(k), k.get("scene"), k["n"]) not in measured]
