"""Regular particle grids: the raw material of cloth scenes and tests."""

from __future__ import annotations

import numpy as np


def flat_grid(nx: int, ny: int, spacing: float = 1.0, z: float = 0.0) -> np.ndarray:
    """(nx*ny, 3) particles on a regular grid in the plane z, row-major (index = iy*nx + ix)."""
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    return np.stack([ix.ravel() * spacing, iy.ravel() * spacing, np.full(nx * ny, float(z))], axis=1)


def grid_springs(nx: int, ny: int) -> np.ndarray:
    """Structural, shear and bend springs of a row-major nx x ny grid as (s, 2) index pairs."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    springs = [
        np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),  # structural, along x
        np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1),  # structural, along y
        np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()], 1),  # shear
        np.stack([idx[:-1, 1:].ravel(), idx[1:, :-1].ravel()], 1),  # shear
        np.stack([idx[:, :-2].ravel(), idx[:, 2:].ravel()], 1),  # bend, along x
        np.stack([idx[:-2, :].ravel(), idx[2:, :].ravel()], 1),  # bend, along y
    ]
    return np.concatenate([s for s in springs if len(s)]).astype(np.int64)


def triangulate_grid(x: np.ndarray, nx: int, ny: int) -> np.ndarray:
    """(2 (nx-1)(ny-1), 3) faces: every quad split along its *shorter* diagonal in shape x (Fig. 11).

    Splitting along the longer one would make two obtuse, nearly flat triangles
    in a sheared quad, and their thin slivers are where collisions slip through.
    """
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()  # quad corners: a b / c d (c above a)
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    diag_ad = np.linalg.norm(x[a] - x[d], axis=1)
    diag_bc = np.linalg.norm(x[b] - x[c], axis=1)
    use_ad = diag_ad <= diag_bc
    f1 = np.where(use_ad[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    f2 = np.where(use_ad[:, None], np.stack([a, d, c], 1), np.stack([b, d, c], 1))
    return np.concatenate([f1, f2]).astype(np.int64)
