"""The report's figures, built from its records (no simulation here, so tests can draw them from made-up ones).

Conventions every figure keeps (``tests/test_report_figures.py`` checks them): one title per figure,
every line labelled and in a legend, legends outside the data, axis labels on every axes, and
log axes labelled in plain numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from validation.report.verdicts import CLAIMED, TABLE1
from validation.plots import plain_numbers, pyplot, save  # noqa: F401  (save: the report's writer saves with it)
from validation.runs import frame_ms, loglog_slope


def _scene_colours(scenes) -> dict:
    return {s: f"C{k}" for k, s in enumerate(sorted(scenes))}


def radius_sweep_figure(records):
    """Section 4: true triangle collisions (penetrations) and, for layered scenes, the resting gap between the
    layers, against R/L; one panel per quantity, the paper's band edges on both."""
    plt = pyplot()
    scenes = sorted({r["scene"] for r in records})
    layered = [s for s in scenes if any(r.get("layer_gap_over_L") is not None for r in records if r["scene"] == s)]
    colours = _scene_colours(scenes)
    fig, axes = plt.subplots(1, 2 if layered else 1, figsize=(10 if layered else 6, 4.2), layout="constrained",
                             squeeze=False, sharex=True)
    axes = axes[0]
    radii = sorted({r["R_over_L"] for r in records})
    ax = axes[0]
    for s in scenes:
        rs = sorted((r for r in records if r["scene"] == s), key=lambda r: r["R_over_L"])
        ax.plot([r["R_over_L"] for r in rs], [r["penetrations"] for r in rs], "o-", color=colours[s],
                label=f"{s}: penetrations")
    ax.set_yscale("symlog", linthresh=1)
    ax.set_ylim(bottom=0)
    plain_numbers(ax.yaxis)
    ax.set_ylabel("true triangle collisions over the run")
    ax.set_title("penetrations (response on)", fontsize=9)
    if layered:
        ax = axes[1]
        for s in layered:
            rs = sorted((r for r in records if r["scene"] == s and r.get("layer_gap_over_L") is not None),
                        key=lambda r: r["R_over_L"])
            ax.plot([r["R_over_L"] for r in rs], [r["layer_gap_over_L"] for r in rs], "s--", color=colours[s],
                    label=f"{s}: resting gap / L")
        ax.plot(radii, [2 * r for r in radii], ":", color="k", label="2R / L (spheres touching)")
        ax.set_ylabel("gap between the layers at rest / L")
        ax.set_title("distortion: the artificial layer gap", fontsize=9)
    for ax in axes:
        ax.set_xlabel("R / L")
        edges = [b.lo for b in TABLE1 if 0 < b.lo]
        ax.vlines(edges, 0, 1, transform=ax.get_xaxis_transform(), colors="gray", linestyles="dotted",
                  label="Table 1 band edges (0.3, 0.4, 0.5)")
        ax.axvline(CLAIMED, color="gray", lw=0.8, ls="--", label="sqrt(2)/4")
        ax.grid(True, alpha=0.3)
    fig.suptitle("Table 1 measured: penetration and distortion against R/L", fontsize=10)
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8)
    return fig


def timing_figure(data: dict):
    """Section 5: detection time per frame against n for one device's Fig. 12 sweep (log-log), a line
    proportional to n for reference."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.4), layout="constrained")
    methods = sorted({r["method"] for r in data["records"]})
    ns_all, ms_all = [], []
    for method in methods:
        rs = sorted((r for r in data["records"] if r["method"] == method), key=lambda r: r["n"])
        ns, ms = [r["n"] for r in rs], [frame_ms(r) for r in rs]
        ns_all += ns
        ms_all += ms
        ax.plot(ns, ms, "o-", label=f"{method} (slope {loglog_slope(ns, ms):.2f})")
    n_lo, n_hi = min(ns_all), max(ns_all)
    ref = float(np.median(ms_all))
    n_mid = float(np.sqrt(n_lo * n_hi))
    ax.plot([n_lo, n_hi], [ref * n_lo / n_mid, ref * n_hi / n_mid], ":", color="k", label="proportional to n")
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain_numbers(ax.xaxis)
    plain_numbers(ax.yaxis)
    title = f"Detection time per frame: {data['device']}, {data['date']}"
    if data["simulator"]:
        title += "\n(CPU times of the simulated kernels, not GPU times)"
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("particles n (the triangle workload: about 2n faces)")
    ax.set_ylabel("ms per frame (upload excluded)")
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(fontsize=8, loc="outside right upper")
    return fig


def toi_diff_figure(diffs, tolerance: float = 1e-4):
    """Section 1: time of impact, ours minus FCL's, over the pairs both report."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
    scaled = np.asarray(diffs, float) / tolerance
    ax.hist(scaled, bins=30, color="C0", label=f"pairs both report ({len(scaled)})")
    ax.axvline(1.0, color="C3", ls="--", label="FCL's stopping tolerance (its times are early by up to this)")
    ax.axvline(0.0, color="k", lw=0.8, label="equal times")
    ax.set_xlabel("toi(ours) - toi(FCL), in units of 1e-4 of the step")
    ax.set_ylabel("pairs")
    ax.set_title("Swept-sphere time of impact: the particle kernels against FCL", fontsize=9)
    fig.legend(fontsize=8, loc="outside lower center", ncol=2)
    return fig
