"""Every figure the report and the benchmark write, drawn from small made-up records through the same
functions, has the axes it meant to draw: labelled axes, every line in a legend, legends off the data,
one title, plain numbers on log axes."""

import numpy as np
import pytest

from validation.report import figures as rf


def legend_texts(fig) -> set:
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return {t.get_text() for leg in legends for t in leg.get_texts()}, legends


def assert_readable(fig, n_axes: int):
    fig.canvas.draw()
    axes = [ax for ax in fig.axes]
    assert len(axes) == n_axes, f"{len(axes)} axes, meant {n_axes}"
    texts, legends = legend_texts(fig)
    assert legends, "no legend"
    renderer = fig.canvas.get_renderer()
    titles = [fig._suptitle.get_text()] if fig._suptitle else []
    for ax in axes:
        assert ax.get_xlabel() and ax.get_ylabel(), f"unlabelled axes: {ax.get_title()!r}"
        if ax.get_title():
            titles.append(ax.get_title())
        labelled = list(ax.lines) + [c for c in ax.collections if not c.get_label().startswith("_")]
        for artist in labelled:
            label = artist.get_label()
            assert label and not label.startswith("_"), f"an unlabelled line in {ax.get_title()!r}"
            assert label in texts, f"{label!r} is not in a legend"
        for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
            if scale in ("log", "symlog"):
                shown = [t.get_text() for t in axis.get_ticklabels() if t.get_text()]
                assert shown and not any("^" in t or "$" in t for t in shown), f"log axis labels {shown}"
        box = ax.get_window_extent(renderer)
        for leg in legends:
            assert not box.overlaps(leg.get_window_extent(renderer)), "a legend sits on the data"
    assert titles and len(set(titles)) == len(titles), f"duplicated titles {titles}"
    page = fig.bbox
    for text in ([fig._suptitle] if fig._suptitle else []) + [ax.title for ax in axes]:
        box = text.get_window_extent(renderer)
        assert box.x0 >= page.x0 - 1 and box.x1 <= page.x1 + 1, f"title {text.get_text()!r} runs off the figure"


def a_sweep(layered=True, distorted=False):
    recs = []
    for scene, base in (("drape-staggered", 130), ("drape", 40), ("curtain", 900)):
        for r in (0.25, 0.3, 0.35, 0.4, 0.5):
            rec = {"scene": scene, "R_over_L": r, "penetrations": max(0, int(base * (0.42 - r) * 10))}
            if layered and scene != "curtain":
                rec["layer_gap_over_L"] = 2 * r - 0.1
            if distorted:
                rec.update(dev_median_over_L=abs(r - 0.35), dev_p95_over_L=3 * abs(r - 0.35), dev_reference_R=0.35)
            recs.append(rec)
    return recs


@pytest.mark.parametrize("layered,distorted", [(True, False), (False, False), (False, True)])
def test_radius_sweep_figure(layered, distorted):
    assert_readable(rf.radius_sweep_figure(a_sweep(layered, distorted)), 2 if layered or distorted else 1)


def a_timing(simulator, methods=("balanced", "unbalanced", "triangles")):
    recs = [{"method": m, "n": n, "stage_ms": {"total": k * n / 1e3 + 2, "upload": 0.5}}
            for k, m in enumerate(methods, 1) for n in (1000, 4000, 16000)]
    device = "CUDA simulator (CPU)" if simulator else "NVIDIA H100 80GB HBM3"
    return {"device": device, "date": "2026-12-14", "simulator": simulator, "records": recs}


@pytest.mark.parametrize("simulator", [True, False])
def test_timing_figure(simulator):
    assert_readable(rf.timing_figure(a_timing(simulator)), 2)  # the paper's passes; the triangles beside balanced


def test_timing_figure_has_a_panel_a_family_and_at_most_eight_lines_each():
    import kernels

    methods = kernels.METHODS + kernels.TOPOLOGY_METHODS + ("triangles",)
    fig = rf.timing_figure(a_timing(False, methods))
    assert_readable(fig, 3)
    assert all(len(ax.lines) <= 8 for ax in fig.axes)
    shown = {line.get_label().split(" ")[0] for ax in fig.axes for line in ax.lines}
    assert set(methods) <= shown


def test_final_shapes_figure():
    """Table 1's rows side by side: one panel a radius, common axes, each titled with its radius and band."""
    from validation.grids import flat_grid

    base = flat_grid(6, 5, 0.01)
    runs = [(r, {"x": base + [0, 0, 0.01 * r], "nx": 6, "ny": 5, "rest_length": 0.01}) for r in (0.2, 0.35, 0.5)]
    recs = [{"scene": "gathered-curtain", "R_over_L": r, "penetrations": 3, "penetrations_far": 1} for r, _ in runs]
    fig = rf.final_shapes_figure("gathered-curtain", runs, recs, 0.35)
    fig.canvas.draw()
    panels = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(panels) == 3 and len(fig.axes) == 4  # and the colour bar
    assert len({(ax.get_xlim(), ax.get_ylim(), ax.get_zlim()) for ax in panels}) == 1
    titles = [ax.get_title() for ax in panels]
    assert "R = 0.2 L" in titles[0] and "a little penetration" in titles[0] and "good" in titles[1]
    assert "1 penetrations" in titles[0] and "severe distortion" in titles[2]
    assert "displacement from R = 0.35 L" in fig.axes[-1].get_ylabel()


def test_toi_diff_figure():
    assert_readable(rf.toi_diff_figure(np.random.default_rng(1).uniform(0, 1e-4, 50)), 1)


def test_the_check_rejects_a_bad_figure():
    """The checker fails a figure with an unlabelled line, a legend on the data, a 10^k axis, or a title
    wider than the figure."""
    plt = rf.pyplot()
    fig, ax = plt.subplots()
    ax.plot([1, 2], [1, 2], label="a")
    ax.plot([1, 2], [2, 1])
    ax.legend()
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    with pytest.raises(AssertionError, match="unlabelled line"):
        assert_readable(fig, 1)
    fig, ax = plt.subplots()
    ax.plot([1, 2], [1, 2], label="a")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.legend(loc="center")
    with pytest.raises(AssertionError, match="sits on the data"):
        assert_readable(fig, 1)
    fig, ax = plt.subplots(layout="constrained")
    ax.loglog([1, 1e4], [1, 1e4], label="a")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    fig.legend(loc="outside right upper")
    with pytest.raises(AssertionError, match="log axis labels"):
        assert_readable(fig, 1)
    fig, ax = plt.subplots(figsize=(3, 2), layout="constrained")
    ax.plot([1, 2], [1, 2], label="a")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title("a title far too long for a figure three inches wide, which runs off both of its sides")
    fig.legend(loc="outside right upper")
    with pytest.raises(AssertionError, match="runs off"):
        assert_readable(fig, 1)


def test_bench_figure():
    from validation.bench import records as bench

    recs = []
    for scene in ("curtain", "folded"):
        for n in (4000, 24000, 96000):
            for m in ("balanced", "spatial-hash", "spatial-hash+graph"):
                stage = {"graph": 0.3} if m.endswith("graph") else {"bounds": 0.2, "count": n / 1e4, "emit": 0.3}
                recs.append({"device": "GPU X", "scene": scene, "n": n, "method": m, "device_ms": n / 1e4,
                             "total_ms": n / 5e3, "stage_ms": stage})
            recs.append({"device": "GPU X", "scene": scene, "n": n, "peer": "warp", "on": "GPU", "device_ms": n / 2e4,
                         "total_ms": n / 2e4})
            recs.append({"device": "GPU X", "scene": scene, "n": n, "peer": "ipctk", "on": "CPU", "device_ms": None,
                         "total_ms": n / 1e3})
    assert_readable(bench.figure({"records": recs, "runs": []}, "GPU X", sim=False), 4)
