"""Hierarchy culling: same candidates, pairs and times as the all-pairs methods, for any leaf size."""

import numpy as np
import pytest

import kernels
from validation.sim import scenes
from validation.checks import assert_matches_reference
from validation.grids import flat_grid, grid_springs


def crumpled_grid(rng, nx, ny, spacing=0.1):
    """A grid folded back over itself along y, with noise: real contacts far apart in index."""
    x = flat_grid(nx, ny, spacing)
    fold = x[:, 1] > spacing * (ny - 1) / 2
    x[fold, 1] = spacing * (ny - 1) - x[fold, 1]
    x[fold, 2] += 0.6 * spacing
    x0 = x + rng.normal(0, 0.05 * spacing, x.shape)
    x1 = x0 + rng.normal(0, 0.05 * spacing, x.shape) - np.where(fold, 0.3 * spacing, 0.0)[:, None] * [0, 0, 1]
    return x0, x1, grid_springs(nx, ny)


@pytest.mark.parametrize("nx, ny, leaf", [(7, 5, 1), (7, 5, 4), (13, 6, 2), (1, 9, 2), (11, 11, 8), (16, 8, 4)])
def test_hierarchy_matches_all_pairs(rng, nx, ny, leaf):
    x0, x1, springs = crumpled_grid(rng, nx, ny)
    r = 0.04
    res = kernels.detect(x0, x1, r, method="hierarchy", exclude=springs, grid=(nx, ny), leaf_size=leaf)
    base = kernels.detect(x0, x1, r, method="balanced", exclude=springs)
    np.testing.assert_array_equal(res.candidates, base.candidates)
    np.testing.assert_array_equal(res.pairs, base.pairs)
    np.testing.assert_array_equal(res.toi, base.toi)
    assert_matches_reference(res, x0, x1, r, springs)
    if ny > 2:
        assert len(base.candidates) > 0


def test_hierarchy_culls_a_flat_sheet(rng):
    nx, ny = 12, 9
    x0 = flat_grid(nx, ny, 0.1) + rng.normal(0, 0.001, (nx * ny, 3))
    res = kernels.detect(x0, x0 + 0.001, 0.04, method="hierarchy", exclude=grid_springs(nx, ny), grid=(nx, ny),
                         keep_buffers=True)
    assert len(res.candidates) == 0 and len(res.buffers["subset"]) == 0
    assert {"refit", "traverse", "compact"} <= set(res.timings)


def test_hierarchy_on_a_drape_frame():
    cloth = scenes.drape(nx=5, ny=10, collisions=False, dt=1 / 200)
    for _ in range(16):
        x0, x1 = cloth.step()
    res = kernels.detect(x0, x1, cloth.radius, method="hierarchy", exclude=cloth.exclusion,
                         grid=(cloth.nx, cloth.ny))
    base = kernels.detect(x0, x1, cloth.radius, exclude=cloth.exclusion)
    np.testing.assert_array_equal(res.pairs, base.pairs)
    assert len(base.candidates) > 0


@pytest.mark.parametrize("kwargs, message", [
    (dict(), "needs the cloth's grid"),
    (dict(grid=(3, 3)), "grid 3 x 3"),
    (dict(grid=(4, 3), leaf_size=3), "power of two"),
])
def test_hierarchy_bad_input(kwargs, message):
    x = flat_grid(4, 3)
    with pytest.raises(ValueError, match=message):
        kernels.detect(x, x, 0.3, method="hierarchy", **kwargs)
