"""The orthogonal worst cases of Fig. 9, and the smallest radius at which the particle spheres catch them."""

from __future__ import annotations

import numpy as np

import kernels

CLAIMED = float(np.sqrt(2) / 4)
L = 1.0


def smallest_catching_radius(x0, x1, lo=0.2, hi=0.6, iters=30) -> float:
    """Bisection on R/L (L = 1) for the smallest radius at which detect reports a pair."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if len(kernels.detect(x0, x1, mid).pairs):
            hi = mid
        else:
            lo = mid
    return hi


def edge_edge_case():
    """Edge A = (0,0,0)-(L,0,0); edge B crosses it at right angles at both midpoints, sweeping from z = +1 to
    z = -1.  When they cross, the nearest particles are L/sqrt(2) apart."""
    x0 = np.array([[0, 0, 0], [L, 0, 0], [L / 2, -L / 2, 1.0], [L / 2, L / 2, 1.0]])
    return x0, x0 - [[0, 0, 0], [0, 0, 0], [0, 0, 2.0], [0, 0, 2.0]]


def vertex_face_case():
    """A vertex falls through the hypotenuse midpoint of a grid triangle (legs L), the point of the triangle
    farthest from its three particles (L/sqrt(2) from each)."""
    x0 = np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [L / 2, L / 2, 1.0]])
    return x0, x0 - [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 2.0]]


def hypotenuse_case():
    """Two hypotenuses of the shorter-diagonal split (length sqrt(2) L) crossing at right angles at their
    midpoints: their own four particles are L apart when they cross.  Fig. 9 draws only grid edges; in a mesh
    the crossing point is a cell centre, L/sqrt(2) from the cell's other two corners, which is why the report
    counts collisions caught by the colliding elements' own particles and by their neighbours apart."""
    x0 = np.array([[0, 0, 0], [L, L, 0], [L, 0, 1.0], [0, L, 1.0]])
    return x0, x0 - [[0, 0, 0], [0, 0, 0], [0, 0, 2.0], [0, 0, 2.0]]


CASES = {"edge_edge": edge_edge_case, "vertex_face": vertex_face_case, "hypotenuse_edge_edge": hypotenuse_case}


def smallest_radius_of(case: str, iters: int = 30) -> float:
    return smallest_catching_radius(*CASES[case](), iters=iters)


def section_sqrt2(iters: int = 30):
    """The two cases of Fig. 9 (lesson 2 and the report)."""
    return {"edge_edge": smallest_radius_of("edge_edge", iters), "vertex_face": smallest_radius_of("vertex_face", iters),
            "claimed": round(CLAIMED, 4)}
