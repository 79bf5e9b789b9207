"""The naive triangle workload and the exact triangle ground truth."""


import numpy as np
import pytest

import kernels
from kernels import reference as ref
from validation import ground_truth as gt
from validation.grids import flat_grid, triangulate_grid

FUNNEL = gt.FUNNEL_DIR


def soup(rng, n_faces, box):
    """Random triangles that share vertices here and there (index reuse)."""
    n_vertices = max(3, int(n_faces * 1.5))
    x0 = rng.uniform(-box, box, (n_vertices, 3))
    x1 = x0 + rng.normal(0, 0.05, x0.shape)
    faces = np.array([rng.choice(n_vertices, 3, replace=False) for _ in range(n_faces)])
    return x0, x1, faces


@pytest.mark.parametrize("n_faces", [1, 2, 3, 31, 64, 97])
def test_detect_triangles_against_brute_force(rng, n_faces):
    x0, x1, faces = soup(rng, n_faces, box=0.3 * max(1, n_faces / 30) ** (1 / 3))
    thickness = 0.01
    got = kernels.detect_triangles(x0, x1, faces, thickness=thickness)
    want = ref.triangle_candidates(x0, x1, faces, thickness)
    np.testing.assert_array_equal(got.candidates, want)
    if n_faces > 30:
        assert len(want) > 0
        assert {"count", "scan", "emit"} <= set(got.timings)


def test_detect_triangles_on_a_folded_grid(rng):
    nx, ny = 6, 5
    lower = flat_grid(nx, ny, 0.1)
    x0 = np.concatenate([lower, lower + [0.03, 0.02, 0.05]])
    x1 = np.concatenate([lower, lower + [0.03, 0.02, -0.05]])
    faces = np.concatenate([triangulate_grid(lower, nx, ny), triangulate_grid(lower, nx, ny) + nx * ny])
    got = kernels.detect_triangles(x0, x1, faces)
    np.testing.assert_array_equal(got.candidates, ref.triangle_candidates(x0, x1, faces))
    # neighbours within one sheet share vertices and are never reported
    shared = [set(faces[f]) & set(faces[g]) for f, g in got.candidates]
    assert not any(shared)


@pytest.mark.parametrize("faces, message", [
    (np.array([[0, 1]]), "shape"),
    (np.array([[0, 1, 9]]), "range"),
    (np.array([[0, 1, 1]]), "repeats a vertex"),
    (np.array([[0.0, 1.0, 2.0]]), "integer"),
])
def test_detect_triangles_bad_input(faces, message):
    x = np.random.default_rng().random((4, 3))
    with pytest.raises(ValueError, match=message):
        kernels.detect_triangles(x, x, faces)
    with pytest.raises(ValueError, match="NaN"):
        kernels.detect_triangles(np.full((4, 3), np.nan), x, [[0, 1, 2]])


def test_ground_truth_finds_a_vertex_through_a_face():
    x0 = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, 0.5]], float)
    x1 = x0.copy()
    x1[3, 2] = -0.5  # the vertex falls through the triangle at t = 0.5
    faces = np.array([[0, 1, 2]])
    # ground truth on a mesh needs the vertex to be in a face of its own
    x0 = np.concatenate([x0, [[5, 5, 5], [6, 5, 5]]])
    x1 = np.concatenate([x1, [[5, 5, 5], [6, 5, 5]]])
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    truth = gt.triangle_collisions(x0, x1, faces)
    assert [3, 0] in truth.vf.tolist()
    assert truth.vf_toi[truth.vf.tolist().index([3, 0])] == pytest.approx(0.5, abs=1e-6)


TOUCH = 1e-6  # two triangles closer than this touch; the ground truth's times agree with FCL's to this


def _distance_at(t, a0, da, b0, db) -> float:
    """How far apart two translating triangles are at time t (FCL's distance: the arbiter)."""
    return gt.fcl_triangle_distance(a0 + t * da, b0 + t * db)


def test_ground_truth_against_fcl_translating_triangles(rng):
    """Ground truth and FCL's polynomial solver agree on translating triangles, to 1e-6 in time.  FCL is
    sometimes wrong: in 60,000 pairs drawn like these it reported 6 hits for triangles that never touch
    (3.5e-6 to 0.14 apart at their closest) and 3 of its 17,084 hits early by up to 2.1e-4 (seed 3328967790
    drew one: 0.18999 against 0.19012, the triangles still 1.6e-4 apart at FCL's time).  Where the two
    disagree, the triangles' distance decides, and it must side with the ground truth: touching at the
    ground truth's time, apart at FCL's."""
    hits, fcl_wrong = 0, 0
    for _ in range(40):
        a0, b0 = rng.random((3, 3)), rng.random((3, 3)) + [1.2, 0, 0]
        da = rng.normal(0, 0.3, 3)
        db = np.array([-rng.uniform(0.3, 2.5), *rng.normal(0, 0.3, 2)])  # b heads towards a: hits and misses
        h_fcl, t_fcl = gt.fcl_translating_triangles(a0, a0 + da, b0, b0 + db)
        h_gt, t_gt = gt.triangle_pair_truth(a0, a0 + da, b0, b0 + db)
        hits += h_gt
        if h_fcl == h_gt and (not h_gt or t_fcl == pytest.approx(t_gt, abs=TOUCH)):
            continue
        if h_gt:
            assert _distance_at(t_gt, a0, da, b0, db) < TOUCH, ("the ground truth's time does not touch", t_gt, t_fcl)
        if h_fcl:
            assert _distance_at(t_fcl, a0, da, b0, db) > TOUCH, ("FCL's time touches: the ground truth missed it or "
                                                                 "is late", t_gt, t_fcl)
        fcl_wrong += 1
    assert 0 < hits < 40
    assert fcl_wrong <= 2  # rare, or the comparison says little


def test_the_fcl_arbiter_rejects_a_wrong_time():
    """The seed above: the arbiter sides with the ground truth here, and would reject a ground truth that
    reported FCL's time, or one 1e-3 early.  (A late one fails the second condition wherever FCL is right: the
    triangles touch at FCL's time.)"""
    a0 = np.array([[0.9260941487482904, 0.7489729064591847, 0.31183061654428723],
                   [0.3224049943145011, 0.3379894280154714, 0.5591715788865896],
                   [0.4428240121815129, 0.683962113285042, 0.6993101651231721]])
    b0 = np.array([[1.3668533790927895, 0.6880548269573282, 0.3406605245279499],
                   [1.5897698235011926, 0.7202892447327367, 0.4622899725752917],
                   [1.48451389735095, 0.8333001091823512, 0.15598944140430326]])
    da = np.array([0.4204358033874404, 0.04814695741118293, -0.2793250991425729])
    db = np.array([-1.9448295835335578, 0.31186568955280025, -0.35817045773917494])
    h_fcl, t_fcl = gt.fcl_translating_triangles(a0, a0 + da, b0, b0 + db)
    h_gt, t_gt = gt.triangle_pair_truth(a0, a0 + da, b0, b0 + db)
    assert h_fcl and h_gt and t_fcl < t_gt - 1e-5
    assert _distance_at(t_gt, a0, da, b0, db) < TOUCH  # the truth touches
    assert _distance_at(t_fcl, a0, da, b0, db) > TOUCH  # FCL's time does not
    # a ground truth early by 1e-3 would fail the first condition (apart at its time)
    assert _distance_at(t_gt - 1e-3, a0, da, b0, db) > TOUCH


@pytest.mark.skipif(not FUNNEL.exists(), reason="validation/data/cloth-funnel not present")
@pytest.mark.parametrize("kind, collide, total", [("vf", 27, 92), ("ee", 107, 263)])
def test_ground_truth_matches_exact_funnel_answers(kind, collide, total):
    got = gt.check_funnel_queries(FUNNEL, kind)
    assert got["queries"] == total and got["true_collisions"] == collide
    assert got["agree"] == total, got


@pytest.mark.skipif(not FUNNEL.exists(), reason="validation/data/cloth-funnel not present")
def test_screening_tolerance_alone_reports_every_funnel_query():
    """Why the ground truth re-checks at 1e-8: at ipctk's usual 1e-6 every near-contact is a hit."""
    got = gt.check_funnel_queries(FUNNEL, "vf", tolerance=gt.SCREEN_TOLERANCE)
    assert got["reported"] == 92 and got["false_hits"] == 65
