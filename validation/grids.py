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
