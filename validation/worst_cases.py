"""The orthogonal worst cases of Fig. 9, and the smallest radius at which the particle spheres catch them."""

from __future__ import annotations

import numpy as np

import kernels

CLAIMED = float(np.sqrt(2) / 4)


def smallest_catching_radius(x0, x1, lo=0.2, hi=0.6, iters=30) -> float:
    """Bisection on R/L (L = 1) for the smallest radius at which detect reports a pair."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if len(kernels.detect(x0, x1, mid).pairs):
            hi = mid
        else:
            lo = mid
    return hi


def section_sqrt2():
    L = 1.0
    # edge-edge: edge A = (0,0,0)-(L,0,0); edge B crosses it at right angles at both midpoints,
    # sweeping from z = +1 to z = -1.  When they cross, the nearest particles are L/sqrt(2) apart.
    ee0 = np.array([[0, 0, 0], [L, 0, 0], [L / 2, -L / 2, 1.0], [L / 2, L / 2, 1.0]])
    ee1 = ee0 - [[0, 0, 0], [0, 0, 0], [0, 0, 2.0], [0, 0, 2.0]]
    # vertex-face: a vertex falls through the hypotenuse midpoint of a grid triangle (legs L),
    # the point of the triangle farthest from its three particles (L/sqrt(2) from each).
    vf0 = np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [L / 2, L / 2, 1.0]])
    vf1 = vf0 - [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 2.0]]
    return {"edge_edge": smallest_catching_radius(ee0, ee1), "vertex_face": smallest_catching_radius(vf0, vf1),
            "claimed": round(CLAIMED, 4)}
