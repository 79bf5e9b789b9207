"""What others would use for the same job, run on the same frames by ``validation.bench``.

Each peer takes the frame (float32 positions centred on the origin, the radius,
the excluded spring pairs) and returns the number of candidate pairs it found
after the same exclusion, so that the benchmark can check it against the
methods before it trusts the timing.  Peers that cannot apply the exclusion
table (ipctk, FCL) return the raw count, and the check adds the springs whose
boxes overlap.

GPU peers (inputs already on the device; wall-clock after a synchronize):

* ``cupy_brute_force``: what a user writes first: all n^2 box tests by
  broadcasting, in row chunks, then ``nonzero``, the exclusion by key lookup,
  and the textbook time of impact on the candidates;
* ``warp_hash_grid`` (``validation.bench.peers_warp``): NVIDIA Warp's ``HashGrid``
  neighbour query with a conservative radius, then the same box test.

CPU peers (float64 copies of the same coordinates):

* ``ckdtree``: scipy's k-d tree on the box centres, a Chebyshev ball query of
  twice the largest half-side, then the exact box test;
* ``ipctk_lbvh``: the IPC Toolkit's LBVH broad phase, vertex-vertex candidates
  with inflation R (its boxes are the same swept boxes);
* ``fcl_manager``: FCL's ``DynamicAABBTreeCollisionManager`` over one box per
  swept box (creating a Python object per particle is most of its cost).
"""

from __future__ import annotations

import numpy as np


def swept_boxes(x0: np.ndarray, x1: np.ndarray, radius: float):
    """float32 swept boxes exactly as ``kernels.bounds`` computes them."""
    r = np.float32(radius)
    return np.minimum(x0, x1) - r, np.maximum(x0, x1) + r


def overlapping_springs(x0, x1, radius, springs) -> int:
    """How many excluded pairs have overlapping boxes (what peers without exclusion also count)."""
    lo, hi = swept_boxes(x0, x1, radius)
    i, j = springs[:, 0], springs[:, 1]
    return int(np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1).sum())


def spring_keys(springs: np.ndarray, n: int) -> np.ndarray:
    s = np.sort(springs, axis=1).astype(np.int64)
    return np.unique(s[:, 0] * n + s[:, 1])


# --- GPU ------------------------------------------------------------------------------------------

def cupy_brute_force(d_x0, d_x1, radius: float, d_keys, chunk_elements: int = 1 << 27):
    """All-pairs by broadcasting in CuPy; returns (pairs, toi) as CuPy arrays."""
    import cupy as cp

    x0, x1 = cp.asarray(d_x0), cp.asarray(d_x1)
    r = cp.float32(radius)
    lo, hi = cp.minimum(x0, x1) - r, cp.maximum(x0, x1) + r
    n = lo.shape[0]
    rows = max(1, chunk_elements // max(n, 1))
    found = []
    cols = cp.arange(n)
    for start in range(0, n, rows):
        stop = min(n, start + rows)
        ok = cp.all((lo[start:stop, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[start:stop, None, :]), axis=2)
        ok &= cols[None, :] > cp.arange(start, stop)[:, None]
        i, j = cp.nonzero(ok)
        found.append(cp.stack([i + start, j], axis=1))
    pairs = cp.concatenate(found)
    keys = pairs[:, 0] * n + pairs[:, 1]
    pairs = pairs[~cp.isin(keys, d_keys)]
    i, j = pairs[:, 0], pairs[:, 1]
    d0 = x0[i] - x0[j]
    dv = (x1[i] - x0[i]) - (x1[j] - x0[j])
    a = cp.sum(dv * dv, axis=1)
    b = cp.sum(d0 * dv, axis=1)
    c = cp.sum(d0 * d0, axis=1) - (2 * r) ** 2
    disc = b * b - a * c
    with np.errstate(all="ignore"):
        t = (-b - cp.sqrt(cp.maximum(disc, 0))) / a
    toi = cp.where(c <= 0, 0.0, cp.where((disc >= 0) & (b < 0) & (t <= 1), t, cp.inf))
    return pairs, toi


# --- CPU ------------------------------------------------------------------------------------------

def ckdtree(x0, x1, radius: float, keys) -> int:
    from scipy.spatial import cKDTree

    lo, hi = (a.astype(np.float64) for a in swept_boxes(x0, x1, radius))
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    tree = cKDTree(centre)
    cand = tree.query_pairs(2.0 * half.max() * (1 + 1e-12), p=np.inf, output_type="ndarray")
    i, j = cand[:, 0], cand[:, 1]
    ok = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
    i, j = np.minimum(i[ok], j[ok]), np.maximum(i[ok], j[ok])
    return int((~np.isin(i.astype(np.int64) * len(lo) + j, keys)).sum())


def ipctk_lbvh(x0, x1, radius: float, faces) -> int:
    import ipctk

    ipctk.set_logger_level(ipctk.LoggerLevel.error)
    v0 = np.asfortranarray(x0, np.float64)
    v1 = np.asfortranarray(x1, np.float64)
    f = np.asfortranarray(faces, np.int32)
    e = np.asfortranarray(ipctk.edges(f), np.int32)
    bp = ipctk.LBVH()
    bp.build(v0, v1, e, f, float(radius))
    return len(bp.detect_vertex_vertex_candidates())


def fcl_manager(x0, x1, radius: float) -> int:
    import fcl

    lo, hi = (a.astype(np.float64) for a in swept_boxes(x0, x1, radius))
    centre, side = 0.5 * (lo + hi), hi - lo
    objects = [fcl.CollisionObject(fcl.Box(*side[k]), fcl.Transform(centre[k])) for k in range(len(lo))]
    manager = fcl.DynamicAABBTreeCollisionManager()
    manager.registerObjects(objects)
    manager.setup()
    data = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=10 ** 9, enable_contact=False))
    manager.collide(data, fcl.defaultCollisionCallback)
    return len(data.result.contacts)
