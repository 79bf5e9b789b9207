"""The curtain's animation (``python -m validation.sim.run``) keeps one box for every frame, and its labels clear of
each other (issue 31: x went from +-0.4 to +-0.3 during a run, the y ticks collided, the z label sat on a tick)."""

import numpy as np


def curtain_frames():
    """A 24K curtain's shape as its rail closes: folds in y, 1.2 m wide at first, 0.75 of that at the end."""
    ix, iz = np.meshgrid(np.arange(40), np.arange(30))
    x = (ix.ravel() - 19.5) * 0.03
    y = 0.03 * np.sin(ix.ravel() / 2.5)
    z = -iz.ravel() * 0.05
    first = np.stack([x, y, z], axis=1)
    last = first * [0.75, 1.0, 1.0]
    from validation.grids import triangulate_grid

    return [(0, first), (299, last)], triangulate_grid(first, 40, 30)


def boxes(ax, renderer, axis, pad=3.0):
    """The tick labels' boxes on the screen, each grown by ``pad`` pixels: labels that touch count as colliding."""
    return [t.get_window_extent(renderer).expanded(1.0, 1.0).padded(pad) for t in axis.get_ticklabels()
            if t.get_text()]


def test_every_frame_is_drawn_in_one_box_with_its_labels_apart():
    from validation.sim.run import draw, frame_limits
    from validation.report.figures import pyplot

    plt = pyplot()
    frames, faces = curtain_frames()
    limits = frame_limits(frames)
    fig = plt.figure(figsize=(5.5, 4.6))
    ax = fig.add_subplot(projection="3d")
    seen = []
    for step, x in frames:
        draw(ax, x, faces, f"step {step}", limits)
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        seen.append((ax.get_xlim(), ax.get_ylim(), ax.get_zlim()))
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            ticks = boxes(ax, renderer, axis)
            assert ticks, "an axis without tick labels"
            for i, a in enumerate(ticks):
                assert not any(a.overlaps(b) for b in ticks[i + 1:]), \
                    f"tick labels collide: {[t.get_text() for t in axis.get_ticklabels()]}"
        label = ax.zaxis.label.get_window_extent(renderer)
        assert not any(label.overlaps(t) for t in boxes(ax, renderer, ax.zaxis)), "the z label sits on a z tick"
    assert seen[0] == seen[1], seen  # the box does not follow the cloth
    lo, hi, _ = limits
    assert lo[0] <= frames[0][1][:, 0].min() and hi[0] >= frames[0][1][:, 0].max()
    plt.close(fig)
