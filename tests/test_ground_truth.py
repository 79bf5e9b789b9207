"""The ground truth's distance filter: exact distances, and the same collisions with and without it."""

import numpy as np
import pytest

from validation import ground_truth as gt
from validation.grids import flat_grid, triangulate_grid


def sampled_distance(points_a, points_b):
    """Brute force: the smallest distance between two sampled point sets."""
    return np.linalg.norm(points_a[:, None, :] - points_b[None, :, :], axis=2).min()


def test_distances_match_brute_force(rng):
    u = np.linspace(0, 1, 201)
    w = np.array([(a, b) for a in np.linspace(0, 1, 81) for b in np.linspace(0, 1, 81) if a + b <= 1])
    for _ in range(40):
        p, a, b, c, d = rng.normal(size=(5, 1, 3))
        seg_ab = a + u[:, None] * (b - a)
        seg_cd = c + u[:, None] * (d - c)
        tri = a + w[:, :1] * (b - a) + w[:, 1:] * (c - a)
        # the exact distance is never above a sampled one, and the sampling is fine enough to come close
        for exact, sampled, slack in ((gt.point_segment_distance(p, a, b)[0], sampled_distance(p, seg_ab), 0.02),
                                      (gt.segment_segment_distance(a, b, c, d)[0], sampled_distance(seg_ab, seg_cd),
                                       0.03),
                                      (gt.point_triangle_distance(p, a, b, c)[0], sampled_distance(p, tri), 0.05)):
            assert exact <= sampled + 1e-12
            assert sampled - exact <= slack * max(1.0, sampled)
    # parallel and touching segments, a point in the triangle's plane and inside it
    x = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]])
    assert gt.segment_segment_distance(*x, x[0] + [0, 1, 0], x[1] + [0, 1, 0])[0] == pytest.approx(1.0)
    assert gt.segment_segment_distance(*x, np.array([[0.5, -1, 0]]), np.array([[0.5, 1, 0]]))[0] == 0.0
    assert gt.point_triangle_distance(np.array([[0.2, 0.2, 0]]), np.zeros((1, 3)), np.array([[1.0, 0, 0]]),
                                      np.array([[0, 1.0, 0]]))[0] == 0.0


def a_sheet_falling_through_another(rng, nx=6, ny=5, spacing=0.1):
    """Two layers; the upper one falls through the lower one, shaken, so that many elements cross."""
    layer = flat_grid(nx, ny, spacing)
    faces = triangulate_grid(layer, nx, ny)
    x0 = np.concatenate([layer, layer + [spacing / 3, spacing / 4, 0.6 * spacing]])
    x1 = np.concatenate([layer, layer + [spacing / 3, spacing / 4, -0.6 * spacing]])
    x0 = x0 + rng.normal(0, 0.05 * spacing, x0.shape)
    x1 = x1 + rng.normal(0, 0.05 * spacing, x1.shape)
    return x0, x1, np.concatenate([faces, faces + nx * ny])


def test_filter_changes_no_answer(rng):
    for _ in range(3):
        x0, x1, faces = a_sheet_falling_through_another(rng)
        fast = gt.triangle_collisions(x0, x1, faces)
        full = gt.triangle_collisions(x0, x1, faces, prefilter=False)
        assert len(full.vf) > 10 and len(full.ee) > 10  # the scene really crosses itself
        # ipctk's parallel broad phase hands candidates back in no fixed order: compare {pair: toi}
        as_dict = lambda pairs, toi: dict(zip(map(tuple, pairs.tolist()), toi.tolist()))  # noqa: E731
        assert as_dict(fast.vf, fast.vf_toi) == as_dict(full.vf, full.vf_toi)
        assert as_dict(fast.ee, fast.ee_toi) == as_dict(full.ee, full.ee_toi)


def test_a_filter_that_drops_too_much_is_caught(rng, monkeypatch):
    """The check above can fail: a distance that reads too far drops true collisions."""
    x0, x1, faces = a_sheet_falling_through_another(rng)
    full = gt.triangle_collisions(x0, x1, faces, prefilter=False)
    real = gt.point_triangle_distance
    monkeypatch.setattr(gt, "point_triangle_distance", lambda *a: real(*a) + 0.5)
    assert len(gt.triangle_collisions(x0, x1, faces).vf) < len(full.vf)
