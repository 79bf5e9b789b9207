"""The report's figures, built from its records (no simulation here, so tests can draw them from made-up ones).

Conventions every figure keeps (``tests/test_report_figures.py`` checks them): one title per figure,
every line labelled and in a legend, legends outside the data, axis labels on every axes, and
log axes labelled in plain numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from validation.plots import plain_numbers, pyplot, save  # noqa: F401  (save: the report's writer saves with it)
from validation.report.verdict_core import CLAIMED
from validation.report.verdicts_cloth import TABLE1, paper_band, penetrations
from validation.report.verdicts_timing import regimes
from validation.runs import frame_ms

# Fig. 12's panels: one a family of methods, at most eight lines a panel (the reference lines included)
FAMILIES = (("the paper's passes: all pairs, with or without the quadtree",
             ("unbalanced", "balanced", "balanced-direct", "balanced-tiled", "hierarchy")),
            ("beyond the paper: the uniform grid", ("spatial-hash", "spatial-hash-layers", "spatial-hash-rows",
                                                    "spatial-hash-runs", "spatial-hash-runs-layers")),
            ("the triangle workload it replaces (all pairs of 2n faces)", ("triangles", "balanced")))


def _scene_colours(scenes) -> dict:
    return {s: f"C{k}" for k, s in enumerate(sorted(scenes))}


def radius_sweep_figure(records):
    """Section 4: true triangle collisions between elements no spring joins (penetrations) against R/L, and, where
    the runs' final shapes were compared with the good band's, their distortion; the paper's band edges on
    both."""
    plt = pyplot()
    scenes = sorted({r["scene"] for r in records})
    distorted = [s for s in scenes if any(r.get("dev_median_over_L") is not None for r in records if r["scene"] == s)]
    layered = [s for s in scenes if any(r.get("layer_gap_over_L") is not None for r in records if r["scene"] == s)]
    right = bool(distorted or layered)
    colours = _scene_colours(scenes)
    fig, axes = plt.subplots(1, 2 if right else 1, figsize=(10 if right else 6, 4.4), layout="constrained",
                             squeeze=False, sharex=True)
    axes = axes[0]
    ax = axes[0]
    for s in scenes:
        rs = sorted((r for r in records if r["scene"] == s), key=lambda r: r["R_over_L"])
        ax.plot([r["R_over_L"] for r in rs], [penetrations(r) for r in rs], "o-", color=colours[s],
                label=f"{s}: penetrations")
    ax.set_yscale("symlog", linthresh=1)
    ax.set_ylim(bottom=0)
    plain_numbers(ax.yaxis)
    ax.set_ylabel("true collisions, elements no spring joins")
    ax.set_title("penetrations (response on)", fontsize=9)
    if right:
        ax = axes[1]
        if distorted:
            for s in distorted:
                rs = sorted((r for r in records if r["scene"] == s and r.get("dev_median_over_L") is not None),
                            key=lambda r: r["R_over_L"])
                ax.plot([r["R_over_L"] for r in rs], [r["dev_p95_over_L"] for r in rs], "s--", color=colours[s],
                        label=f"{s}: 95th percentile displacement / L")
                ax.plot([r["R_over_L"] for r in rs], [r["dev_median_over_L"] for r in rs], "o:", color=colours[s],
                        label=f"{s}: median displacement / L")
            ax.set_ylabel("final shape's displacement from the good band's run / L")
            ax.set_title("distortion: the final shape against R = 0.35 L's", fontsize=9)
        else:
            radii = sorted({r["R_over_L"] for r in records})
            for s in layered:
                rs = sorted((r for r in records if r["scene"] == s and r.get("layer_gap_over_L") is not None),
                            key=lambda r: r["R_over_L"])
                ax.plot([r["R_over_L"] for r in rs], [r["layer_gap_over_L"] for r in rs], "s--", color=colours[s],
                        label=f"{s}: resting gap / L")
            ax.plot(radii, [2 * r for r in radii], ":", color="k", label="2R / L (spheres touching)")
            ax.set_ylabel("gap between the layers at rest / L")
            ax.set_title("the drape's layer gap", fontsize=9)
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
    """Section 5: detection time per frame against n for one device's Fig. 12 sweep (log-log), one panel a family
    of methods (``FAMILIES``), each line labelled with its local slopes at the ends of its range, beside lines
    proportional to n and, for the all-pairs passes, to n^2."""
    plt = pyplot()
    present = {r["method"] for r in data["records"]}
    families = [(title, [m for m in methods if m in present]) for title, methods in FAMILIES]
    families = [(t, ms) for t, ms in families if ms and not (len(ms) == 1 and ms[0] == "balanced")]
    placed = {m for _, ms in families for m in ms}
    rest = sorted(present - placed)
    if rest:
        families.append(("other methods", rest))
    fig, axes = plt.subplots(1, len(families), figsize=(5.2 * len(families), 4.8), layout="constrained",
                             squeeze=False)
    axes = axes[0]
    all_ms = [frame_ms(r) for r in data["records"] if frame_ms(r) > 0]
    for ax, (title, methods) in zip(axes, families):
        ns_all = []
        for method in methods:
            rs = sorted((r for r in data["records"] if r["method"] == method), key=lambda r: r["n"])
            ns, ms = [r["n"] for r in rs], [frame_ms(r) for r in rs]
            ns_all += ns
            slopes = regimes(ns, ms)["slopes"]
            ends = (f"local slope {slopes[0][2]:.2f} to {slopes[-1][2]:.2f}" if slopes else "one size")
            ax.plot(ns, ms, "o-", label=f"{method} ({ends})")
        n_lo, n_hi = min(ns_all), max(ns_all)
        # the reference lines pass through the panel's first method's largest size: its slope reads against them
        first = sorted((r for r in data["records"] if r["method"] == methods[0]), key=lambda r: r["n"])[-1]
        n_top, ms_top = first["n"], frame_ms(first)
        ax.plot([n_lo, n_hi], [ms_top * n_lo / n_top, ms_top * n_hi / n_top], ":", color="k",
                label="proportional to n")
        if "balanced" in methods and title.startswith("the paper"):
            ax.plot([n_lo, n_hi], [ms_top * (n_lo / n_top) ** 2, ms_top * (n_hi / n_top) ** 2], "--", color="gray",
                    label="proportional to n^2")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(min(all_ms) / 2, max(all_ms) * 2)
        plain_numbers(ax.xaxis)
        plain_numbers(ax.yaxis)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("particles n")
        ax.set_ylabel("ms per frame (upload excluded)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=1)
    title = f"Detection time per frame (Fig. 12): {data['device']}, {data['date']}"
    if data["simulator"]:
        title += " (CPU times of the simulated kernels, not GPU times)"
    fig.suptitle(title, fontsize=10)
    return fig


def final_shapes_figure(scene: str, runs, records=(), reference: float | None = None):
    """Section 4: a scene's final shape at each swept R, side by side (what Table 1's rows describe), on common
    axes; each coloured by its particles' displacement from the reference run's final shape (the good band's), in
    units of L.  ``runs``: [(R/L, shape)] with shape {"x", "nx", "ny", "rest_length"} (subsampled);
    ``records``: the sweep's records, for each panel's numbers."""
    plt = pyplot()
    from validation.grids import triangulate_grid

    runs = sorted(runs, key=lambda rs: rs[0])
    ref = dict(runs).get(reference)
    lo = np.min([s["x"].min(axis=0) for _, s in runs], axis=0)
    hi = np.max([s["x"].max(axis=0) for _, s in runs], axis=0)
    extent = np.maximum(hi - lo, 0.25 * (hi - lo).max())
    cols = len(runs)
    fig = plt.figure(figsize=(2.3 * cols + 1.2, 4.2), layout="constrained")
    vmax = 2.0
    surf = None
    for k, (r, shape) in enumerate(runs):
        ax = fig.add_subplot(1, cols, k + 1, projection="3d")
        x = np.asarray(shape["x"], float)
        faces = triangulate_grid(x, shape["nx"], shape["ny"])
        surf = ax.plot_trisurf(x[:, 0], x[:, 1], x[:, 2], triangles=faces, cmap="magma_r", linewidth=0.0,
                               antialiased=False, vmin=0.0, vmax=vmax)
        if ref is not None and len(ref["x"]) == len(x):
            dev = np.linalg.norm(x - np.asarray(ref["x"], float), axis=1) / shape["rest_length"]
            surf.set_array(dev[faces].mean(axis=1))
        else:
            surf.set_array(np.zeros(len(faces)))
        surf.set_clim(0.0, vmax)
        ax.set_xlim(lo[0], lo[0] + extent[0])
        ax.set_ylim(lo[1], lo[1] + extent[1])
        ax.set_zlim(lo[2], lo[2] + extent[2])
        ax.set_box_aspect(tuple(extent))  # (it scales an array it is given in place)
        ax.view_init(elev=12, azim=-70)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_ticklabels([])
        ax.set_xlabel("x", labelpad=-12)
        ax.set_ylabel("y", labelpad=-12)
        ax.set_zlabel("z", labelpad=-12)
        rec = next((q for q in records if q["scene"] == scene and abs(q["R_over_L"] - r) < 1e-9), None)
        title = f"R = {r:.3g} L\n{paper_band(r).effect}"
        if rec is not None:
            title += f"\n{penetrations(rec)} penetrations"
        ax.set_title(title, fontsize=8)
    if surf is not None:
        fig.colorbar(surf, ax=fig.axes, shrink=0.6, location="right",
                     label=f"displacement from R = {reference:.3g} L's final shape / L" if reference is not None
                     else "no reference run")
    fig.suptitle(f"{scene}: the final shape at each R (Table 1's rows, side by side; common axes)", fontsize=10)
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
