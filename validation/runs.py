"""Helpers on stored run records that both the report and the benchmarking tools read.

The report sits above the benchmarking tools (``validation.report`` may import ``validation.bench``, never the
other way), so what both need lives here: a Fig. 12 record's time per frame and a sweep's log-log slope
(``validation.bench.fig12`` writes those records, the report's verdicts judge them), and the comparison of a
tiled cloth run with one launched a colour at a time (the report prints it, ``ingest_gpu_session`` checks
it against the issues' targets).  Only numpy here: nothing of ``validation.report``, ``validation.bench`` or
``validation.sim``.
"""

from __future__ import annotations

import numpy as np


def frame_ms(record) -> float:
    """What a simulation loop with its data on the device pays: the total minus the upload."""
    return record["stage_ms"]["total"] - record["stage_ms"].get("upload", 0.0)


def loglog_slope(ns, ms) -> float:
    ns, ms = np.asarray(ns, float), np.asarray(ms, float)
    keep = ms > 0
    if keep.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(ns[keep]), np.log(ms[keep]), 1)[0])


def sweep_ratio_lines(runs, skip: int = 5) -> list[str]:
    """A sentence for each stored pair of runs of one scene, size, device and day, one tiled and one launched a
    colour at a time: their median step over the steps both ran (after the first ``skip``, as ``step_ms_median``
    skips compilation and capture), so that a 60-step run and a 300-step one compare like for like."""
    def same_day(r):
        return r["scene"], r["n"], r.get("device"), str(r.get("date"))[:10]

    lines = []
    for tiled in (r for r in runs if r.get("sweep") == "tiled" and r.get("step_ms")):
        key = same_day(tiled)
        for colours in (r for r in runs if r.get("sweep") == "colours" and r.get("step_ms") and same_day(r) == key):
            both = min(len(tiled["step_ms"]), len(colours["step_ms"]))
            if both <= skip:
                continue
            a, b = (float(np.median(r["step_ms"][skip:both])) for r in (tiled, colours))
            lines.append(f"The {key[0]} of {key[1]} particles on {key[2]} ({key[3]}), steps {skip + 1} to {both} "
                         f"of both runs: {a:.3g} ms a step tiled, {b:.3g} ms with a launch a colour "
                         f"({b / a:.2f}x).")
    return lines

