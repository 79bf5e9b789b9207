"""Exact triangle-level ground truth: which vertex-face and edge-edge pairs really collide in a step.

Broad phase: ipctk's LBVH over the swept vertices, edges and faces (candidates
that share a vertex are dropped: adjacent elements always "touch").  Narrow
phase: ipctk's Tight Inclusion CCD, a conservative root finder whose answer
is exact up to its tolerance.

Why two tolerances: at ipctk's usual 1e-6 every near-contact query of the
cloth-funnel dataset is a hit, including the 221 that the exact (Mathematica)
answer says miss: the gaps there are below 1e-6.  At 1e-8 all 355 agree.  The
tight tolerance is slow on exactly those near-contacts, so every candidate is
screened at 1e-6 first and only its hits are re-run at ``tolerance``.

``conservative_rescaling=1.0`` makes the reported time the root itself (ipctk's
default, 0.8, answers early on purpose, for a simulator's step back).

Why a distance filter before the CCD: the broad phase hands back every pair of
elements whose swept boxes overlap, which on a cloth is mostly the second ring of
mesh neighbours (a 24K curtain: about 200K candidates a step, each a Python call).
A candidate can only collide if its elements came within their combined motion of
each other at the start of the step, and again at its end (every point of a
linearly moving element moves at most as far as its farthest vertex), so the
exact static distances at t = 0 and t = 1, computed for all candidates at once,
discard the far ones without changing the answer (``prefilter=False`` runs every
candidate; a test checks the two agree).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import ipctk
import numpy as np

ipctk.set_logger_level(ipctk.LoggerLevel.error)

SCREEN_TOLERANCE = 1e-6
EXACT_TOLERANCE = 1e-8


@dataclass
class TriangleCollisions:
    edges: np.ndarray  # (e, 2) the mesh's edges, indexed by ``ee``
    vf: np.ndarray  # (a, 2) int64: (vertex, face) pairs that collide
    vf_toi: np.ndarray
    ee: np.ndarray  # (b, 2) int64: (edge, edge) index pairs that collide, e < e'
    ee_toi: np.ndarray
    vf_candidates: int = 0
    ee_candidates: int = 0


def _ccd(tolerance: float):
    return ipctk.TightInclusionCCD(tolerance=tolerance, max_iterations=10_000_000, conservative_rescaling=1.0)


def vertex_face_ccd(p0, a0, b0, c0, p1, a1, b1, c1, tolerance: float = EXACT_TOLERANCE):
    """(hit, toi) of one vertex-face query, screened at 1e-6 then decided at ``tolerance``."""
    hit, toi = _ccd(SCREEN_TOLERANCE).point_triangle_ccd(p0, a0, b0, c0, p1, a1, b1, c1, min_distance=0.0, tmax=1.0)
    if hit and tolerance < SCREEN_TOLERANCE:
        hit, toi = _ccd(tolerance).point_triangle_ccd(p0, a0, b0, c0, p1, a1, b1, c1, min_distance=0.0, tmax=1.0)
    return bool(hit), float(toi)


def edge_edge_ccd(a0, b0, c0, d0, a1, b1, c1, d1, tolerance: float = EXACT_TOLERANCE):
    """(hit, toi) of one edge-edge query (edges ab and cd), screened then decided."""
    hit, toi = _ccd(SCREEN_TOLERANCE).edge_edge_ccd(a0, b0, c0, d0, a1, b1, c1, d1, min_distance=0.0, tmax=1.0)
    if hit and tolerance < SCREEN_TOLERANCE:
        hit, toi = _ccd(tolerance).edge_edge_ccd(a0, b0, c0, d0, a1, b1, c1, d1, min_distance=0.0, tmax=1.0)
    return bool(hit), float(toi)


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def point_segment_distance(p, a, b) -> np.ndarray:
    """Distances from points p to segments ab, row by row ((k, 3) arrays)."""
    ab = b - a
    t = np.clip(_dot(p - a, ab) / np.maximum(_dot(ab, ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def point_triangle_distance(p, a, b, c) -> np.ndarray:
    """Distances from points p to triangles abc, row by row: to the plane where p projects inside the
    triangle, else to the nearest of its three edges."""
    n = np.cross(b - a, c - a)
    area2 = np.linalg.norm(n, axis=1)
    unit = n / np.maximum(area2, 1e-300)[:, None]
    height = _dot(p - a, unit)
    q = p - height[:, None] * unit  # p projected onto the plane
    inside = ((_dot(np.cross(b - a, q - a), n) >= 0) & (_dot(np.cross(c - b, q - b), n) >= 0)
              & (_dot(np.cross(a - c, q - c), n) >= 0) & (area2 > 0))
    to_edges = np.minimum(np.minimum(point_segment_distance(p, a, b), point_segment_distance(p, b, c)),
                          point_segment_distance(p, c, a))
    return np.where(inside, np.abs(height), to_edges)


def segment_segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Distances between segments p1q1 and p2q2, row by row (the clamped closest points of Ericson,
    Real-Time Collision Detection, 5.1.9; parallel segments take s = 0 and clamp t)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    denom = a * e - b * b
    s = np.where(denom > 1e-14 * a * e, np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, 1e-300)
    s = np.where(t < 0, np.clip(-c / np.maximum(a, 1e-300), 0.0, 1.0),
                 np.where(t > 1, np.clip((b - c) / np.maximum(a, 1e-300), 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm((p1 + s[:, None] * d1) - (p2 + t[:, None] * d2), axis=1)


def _motion(x0, x1, ids) -> np.ndarray:
    """The farthest any of the given vertices (rows of ``ids``) moves during the step."""
    return np.linalg.norm(x1[ids] - x0[ids], axis=2).max(axis=1)


def triangle_collisions(x0, x1, faces, tolerance: float = EXACT_TOLERANCE, prefilter: bool = True
                        ) -> TriangleCollisions:
    """True vertex-face and edge-edge collisions of the triangle mesh moving linearly x0 -> x1.

    prefilter: skip the CCD of candidates whose elements stay farther apart than their motion allows
    to close (see the module docstring); the answer is the same either way.
    """
    x0 = np.asfortranarray(x0, np.float64)
    x1 = np.asfortranarray(x1, np.float64)
    faces = np.asarray(faces, np.int64)
    edges = ipctk.edges(np.asfortranarray(faces, np.int32)).astype(np.int64)
    bp = ipctk.LBVH()
    bp.build(x0, x1, np.asfortranarray(edges, np.int32), np.asfortranarray(faces, np.int32), 0.0)
    # what the distance filter keeps on top of the exact reach: far above Tight Inclusion's error
    margin = 1e-4 * float(np.ptp(np.concatenate([x0, x1]), axis=0).max()) + 1e-12

    cands = bp.detect_face_vertex_candidates()
    n_vf = len(cands)
    vf_ids = np.array([(c.vertex_id, c.face_id) for c in cands], np.int64).reshape(-1, 2)
    tri = faces[vf_ids[:, 1]]
    keep = np.all(tri != vf_ids[:, :1], axis=1)  # a face touches its own vertices
    if prefilter and keep.any():
        v, tri_k = vf_ids[keep, 0], tri[keep]
        reach = _motion(x0, x1, v[:, None]) + _motion(x0, x1, tri_k) + margin
        near = np.ones(len(v), bool)
        for x in (x0, x1):
            near &= point_triangle_distance(x[v], x[tri_k[:, 0]], x[tri_k[:, 1]], x[tri_k[:, 2]]) <= reach
        keep[np.flatnonzero(keep)[~near]] = False
    vf, vf_t = [], []
    for v, f in vf_ids[keep]:
        a, b, cc = faces[f]
        hit, t = vertex_face_ccd(x0[v], x0[a], x0[b], x0[cc], x1[v], x1[a], x1[b], x1[cc], tolerance)
        if hit:
            vf.append((v, f))
            vf_t.append(t)

    cands = bp.detect_edge_edge_candidates()
    ee_ids = np.sort(np.array([(c.edge0_id, c.edge1_id) for c in cands], np.int64).reshape(-1, 2), axis=1)
    quad = np.concatenate([edges[ee_ids[:, 0]], edges[ee_ids[:, 1]]], axis=1)
    keep = np.all(quad[:, :2, None] != quad[:, None, 2:], axis=(1, 2))  # edges sharing a vertex always touch
    if prefilter and keep.any():
        q = quad[keep]
        reach = _motion(x0, x1, q[:, :2]) + _motion(x0, x1, q[:, 2:]) + margin
        near = np.ones(len(q), bool)
        for x in (x0, x1):
            near &= segment_segment_distance(x[q[:, 0]], x[q[:, 1]], x[q[:, 2]], x[q[:, 3]]) <= reach
        keep[np.flatnonzero(keep)[~near]] = False
    ee, ee_t = [], []
    for (e, g), (a, b, cc, d) in zip(ee_ids[keep], quad[keep]):
        hit, t = edge_edge_ccd(x0[a], x0[b], x0[cc], x0[d], x1[a], x1[b], x1[cc], x1[d], tolerance)
        if hit:
            ee.append((e, g))
            ee_t.append(t)
    pairs = lambda p: np.array(p, np.int64).reshape(-1, 2)  # noqa: E731
    return TriangleCollisions(edges, pairs(vf), np.array(vf_t), pairs(ee), np.array(ee_t), n_vf, len(cands))


# --- the shipped cloth-funnel queries --------------------------------------------------------------

# a copy of the public data travels with the project (Apache-2.0, see its README), so the report runs standalone
FUNNEL_DIR = Path(__file__).resolve().parent / "data" / "cloth-funnel"

def load_funnel_queries(root, kind: str):
    """(points (q, 8, 3) float64, exact answers (q,) bool) of ``227vf`` or ``227ee``."""
    import json
    from pathlib import Path

    root = Path(root)
    raw = np.loadtxt(root / "queries" / f"227{kind}.csv", delimiter=",")
    points = (raw[:, 0::2] / raw[:, 1::2]).reshape(-1, 8, 3)
    truth = np.array(json.loads((root / "mma_bool" / f"227{kind}_mma_bool.json").read_text()), bool)
    if len(points) != len(truth):
        raise ValueError(f"{kind}: {len(points)} queries but {len(truth)} answers")
    return points, truth


def check_funnel_queries(root, kind: str, tolerance: float = EXACT_TOLERANCE):
    """Run the ground-truth CCD on every shipped query: dict of counts against the exact answers."""
    points, truth = load_funnel_queries(root, kind)
    ccd = vertex_face_ccd if kind == "vf" else edge_edge_ccd
    got = np.array([ccd(*p, tolerance=tolerance)[0] for p in points])
    return {"kind": kind, "queries": len(truth), "true_collisions": int(truth.sum()), "reported": int(got.sum()),
            "agree": int((got == truth).sum()), "false_hits": int((got & ~truth).sum()),
            "misses": int((~got & truth).sum()), "tolerance": tolerance}


# --- FCL on rigidly translating triangles ------------------------------------------------------------

def _one_triangle_object(tri):
    """A fresh FCL object of one triangle (a one-triangle BVH model at the identity transform)."""
    import fcl

    m = fcl.BVHModel()
    m.beginModel(3, 1)
    m.addSubModel(np.asarray(tri, np.float64), np.array([[0, 1, 2]]))
    m.endModel()
    return fcl.CollisionObject(m, fcl.Transform())


def fcl_translating_triangles(tri_a0, tri_a1, tri_b0, tri_b1):
    """(hit, toi) from FCL for two triangles that only translate: the one triangle case FCL handles, right to
    1e-6 in time as a rule, but not always (in 60,000 random pairs: 6 hits that never touch, 3 times early by up
    to 2e-4; ``tests/test_triangles.py`` arbitrates by distance).

    Each query builds fresh one-triangle BVH models: FCL's polynomial solver
    moves the model's vertices in place (see shared/REFERENCES.md).
    """
    import fcl

    da = np.asarray(tri_a1, np.float64)[0] - np.asarray(tri_a0, np.float64)[0]
    db = np.asarray(tri_b1, np.float64)[0] - np.asarray(tri_b0, np.float64)[0]
    req = fcl.ContinuousCollisionRequest(ccd_motion_type=fcl.CCDMotionType.CCDM_TRANS,
                                         ccd_solver_type=fcl.CCDSolverType.CCDC_POLYNOMIAL_SOLVER,
                                         gjk_solver_type=fcl.GJKSolverType.GST_INDEP)
    res = fcl.ContinuousCollisionResult()
    fcl.continuousCollide(_one_triangle_object(tri_a0), fcl.Transform(da), _one_triangle_object(tri_b0),
                          fcl.Transform(db), req, res)
    return bool(res.is_collide), float(res.time_of_contact)


def fcl_triangle_distance(tri_a, tri_b) -> float:
    """The distance between two triangles, from FCL (GJK on one-triangle BVH models): an arbiter where FCL's
    time of contact and the ground truth's disagree."""
    import fcl

    res = fcl.DistanceResult()
    fcl.distance(_one_triangle_object(tri_a), _one_triangle_object(tri_b), fcl.DistanceRequest(), res)
    return float(res.min_distance)


def triangle_pair_truth(tri_a0, tri_a1, tri_b0, tri_b1, tolerance: float = EXACT_TOLERANCE):
    """(hit, earliest toi) over the 6 vertex-face and 9 edge-edge tests of two separate triangles."""
    A0, A1, B0, B1 = (np.asarray(t, np.float64) for t in (tri_a0, tri_a1, tri_b0, tri_b1))
    times = []
    for P0, P1, T0, T1 in ((A0, A1, B0, B1), (B0, B1, A0, A1)):
        for v in range(3):
            hit, t = vertex_face_ccd(P0[v], *T0, P1[v], *T1, tolerance=tolerance)
            if hit:
                times.append(t)
    for i in range(3):
        for j in range(3):
            ea, eb = (i, (i + 1) % 3), (j, (j + 1) % 3)
            hit, t = edge_edge_ccd(A0[ea[0]], A0[ea[1]], B0[eb[0]], B0[eb[1]], A1[ea[0]], A1[ea[1]], B1[eb[0]],
                                   B1[eb[1]], tolerance=tolerance)
            if hit:
                times.append(t)
    return (True, min(times)) if times else (False, 1.0)
