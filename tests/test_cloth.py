"""Cloth workloads: triangulation, the cloth step against float64, scenes, response, frames."""

import numpy as np
import pytest

from validation import scenes
from validation.cloth import Cloth
from validation.frames import export_mesh, load_frame, read_mesh, save_frame
from validation.grids import flat_grid, triangulate_grid


def test_triangulation_uses_shorter_diagonal(rng):
    nx, ny = 5, 4
    x = flat_grid(nx, ny, 1.0) + rng.normal(0, 0.15, (nx * ny, 3))
    faces = triangulate_grid(x, nx, ny)
    assert faces.shape == (2 * (nx - 1) * (ny - 1), 3)
    # every quad appears as two triangles sharing its shorter diagonal
    for iy in range(ny - 1):
        for ix in range(nx - 1):
            a, b, c, d = iy * nx + ix, iy * nx + ix + 1, (iy + 1) * nx + ix, (iy + 1) * nx + ix + 1
            short = (a, d) if np.linalg.norm(x[a] - x[d]) <= np.linalg.norm(x[b] - x[c]) else (b, c)
            quad = [f for f in faces.tolist() if set(f) <= {a, b, c, d}]
            assert len(quad) == 2 and all(set(short) <= set(f) for f in quad)


def test_sheared_quad_picks_short_diagonal():
    x = np.array([[0, 0, 0], [1, 0, 0], [1.8, 1, 0], [2.8, 1, 0]], float)  # a, b, c, d: b-c is short
    faces = triangulate_grid(x, 2, 2)
    assert all({1, 2} <= set(f) for f in faces.tolist())


def test_cloth_step_matches_float64(rng):
    nx, ny = 7, 5
    x = flat_grid(nx, ny, 0.01) + rng.normal(0, 0.001, (nx * ny, 3))
    pinned = np.zeros(nx * ny, bool)
    pinned[:nx] = True
    cloth = Cloth(x, nx, ny, 0.01, pinned=pinned, collisions=False)
    for _ in range(3):
        x_prev, v_prev = cloth.x.copy(), cloth.v.copy()
        _, x1 = cloth.step()
        want = cloth.reference_step(x_prev, v_prev)
        np.testing.assert_allclose(x1, want, atol=2e-6)  # float32 device vs float64
        assert np.abs(x1 - x_prev).max() > 1e-5  # it moved
        cloth.v = (x1 - x_prev) / cloth.dt


def test_strain_limit_holds(rng):
    cloth = scenes.drape(nx=6, ny=10, collisions=False)
    for _ in range(15):
        cloth.step()
    assert np.abs(cloth.strain()).max() < 0.15


@pytest.mark.parametrize("name", ["curtain", "drape", "twist"])
def test_scenes_have_the_contract(name):
    small = {"curtain": dict(nx=9, ny=7), "drape": dict(nx=5, ny=10), "twist": dict(nx=9, ny=4)}[name]
    cloth = scenes.SCENES[name](collisions=False, **small)
    n = cloth.x.shape[0]
    assert cloth.v.shape == (n, 3) and cloth.faces.shape[1] == 3 and cloth.springs.shape[1] == 2
    assert cloth.rest_length == pytest.approx(scenes.SPACING)
    x0, x1 = cloth.step()
    assert x0.shape == x1.shape == (n, 3) and np.all(np.isfinite(x1))
    assert np.abs(x1 - x0).max() > 0
    x0b, _ = cloth.step(dt=cloth.dt / 2)
    np.testing.assert_array_equal(x0b, x1)


def test_response_prevents_pass_through():
    """A folded sheet's upper layer falls through the lower one without response, not with it."""
    below = {}
    for collisions in (False, True):
        cloth = scenes.drape(nx=4, ny=10, collisions=collisions, dt=1 / 200)
        for _ in range(24):
            cloth.step()
        table = cloth.x[cloth.pinned]
        over_table = (cloth.x[:, 1] >= table[:, 1].min()) & (cloth.x[:, 1] <= table[:, 1].max())
        below[collisions] = int((cloth.upper_layer & over_table & (cloth.x[:, 2] < 0)).sum())
        if collisions:
            assert sum(h["pairs"] for h in cloth.history) > 0
    assert below[False] >= cloth.upper_layer.sum() // 2  # most of it fell through the table layer
    assert below[True] == 0


def test_frames_roundtrip(tmp_path, rng):
    x0 = rng.random((12, 3))
    x1 = x0 + 0.01
    faces = triangulate_grid(x0, 4, 3)
    path = save_frame(tmp_path / "f.npz", x0, x1, faces)
    a, b, f = load_frame(path)
    np.testing.assert_array_equal(a, x0)
    np.testing.assert_array_equal(b, x1)
    np.testing.assert_array_equal(f, faces)
    for suffix in (".obj", ".ply"):
        pts, tris = read_mesh(export_mesh(tmp_path / f"m{suffix}", x1, faces))
        np.testing.assert_allclose(pts, x1)
        np.testing.assert_array_equal(tris, faces)


def test_render(tmp_path):
    cloth = scenes.twist(nx=6, ny=3, collisions=False)
    cloth.step()
    cloth.render(tmp_path / "twist.png")
    assert (tmp_path / "twist.png").stat().st_size > 1000
