"""The tiled strain sweep (``kernels.cloth.sweep_tiled``) against the colour-by-colour launches it replaces.

The tiled sweep claims to write exactly what ``strain_limit_color`` (one launch a colour), then
``tether_limit``, write, with the contact round before applied first by ``apply_projection``: so the
checks here are equality on random states that break every limit, over grids of awkward sizes that span
several tiles and end inside one, with the simulator's small blocks and with the GPU's block shape, and the
mutation: one ring of halo fewer than ``dependency_halo`` derives is caught.  Both sweeps are also held to
the float64 twin within each particle's own rounding (``validation.sim.twin.step_tolerance``), which
is all a GPU, fusing multiply-adds differently in the two kernels, can be held to (a stretch limit 0.1% off
fails it).
"""

import numpy as np
import pytest
from numba import cuda

from kernels.cloth.step import TETHER_SLACK, strain_limit_color, tether_limit
from kernels.backend import IS_SIMULATOR
from kernels.cloth.sweep_tiled import COLOURS, HALOS, N_COLOURS, N_STRUCTURAL_COLOURS, TILE, TPB_TILE, launch_sweep_tiled
from kernels.inputs import stride_launch
from kernels.cloth.response import apply_projection
from validation.sim.model import STRUCTURAL, colour_limits, spring_colours

L = 0.1
STRETCH = 0.1


def random_sheet(rng, nx, ny):
    """A grid sheet far from rest (every colour's limits broken both ways), a tenth of it pinned at random, each
    free particle tethered to a random pinned one at about its distance (some tethers over, some slack), and
    contact accumulators for a third of the free particles, as a round of ``project_contacts`` leaves them."""
    n = nx * ny
    grid = np.stack(np.meshgrid(np.arange(nx) * L, np.arange(ny) * L), -1).reshape(-1, 2)
    x = np.column_stack([grid, np.zeros(n)]) + rng.normal(0, 0.3 * L, (n, 3))
    pinned = rng.random(n) < 0.1
    pinned[0] = True
    inv_mass = np.where(pinned, 0.0, rng.uniform(0.5, 2.0, n))
    anchor = np.where(pinned, -1, rng.choice(np.flatnonzero(pinned), n))
    dist = np.linalg.norm(x - x[np.maximum(anchor, 0)], axis=1)
    tether = np.where(pinned, 0.0, dist * rng.uniform(0.8, 1.2, n))
    normal, rhs = np.zeros((n, 6)), np.zeros((n, 3))
    for i in np.flatnonzero(~pinned & (rng.random(n) < 0.33)):
        for _ in range(rng.integers(1, 4)):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            normal[i] += [u[0] ** 2, u[1] ** 2, u[2] ** 2, u[0] * u[1], u[0] * u[2], u[1] * u[2]]
            rhs[i] += rng.uniform(0, 0.1 * L) * u
    return dict(x=x.astype(np.float32), inv_mass=inv_mass.astype(np.float32), anchor=anchor.astype(np.int32),
                tether=tether.astype(np.float32), normal=normal.astype(np.float32), rhs=rhs.astype(np.float32))


def colour_tables(nx, ny):
    colours = spring_colours(nx, ny, L)
    rest = np.array([r[0] if len(r) else 0.0 for _, r, _ in colours], np.float32)
    limits = np.array([colour_limits(kind, STRETCH) for _, _, kind in colours], np.float32)
    return colours, rest, limits


def colour_by_colour(sheet, nx, ny, n_colours, move):
    """The launches the tiled sweep replaces: the round before's moves, each colour, the tethers."""
    colours, _, limits = colour_tables(nx, ny)
    x = cuda.to_device(sheet["x"])
    w = cuda.to_device(sheet["inv_mass"])
    if move:
        stride_launch(apply_projection, len(sheet["x"]), 32, 0, x, cuda.to_device(sheet["normal"]),
                      cuda.to_device(sheet["rhs"]))
    for (springs, rest, _), (stretch, compress) in list(zip(colours, limits))[:n_colours]:
        if len(springs):
            stride_launch(strain_limit_color, len(springs), 32, 0, x, cuda.to_device(springs.astype(np.int32)),
                          cuda.to_device(rest.astype(np.float32)), stretch, compress, w)
    stride_launch(tether_limit, len(sheet["x"]), 32, 0, x, cuda.to_device(sheet["anchor"]),
                  cuda.to_device(sheet["tether"]), np.float32(0.0))
    return x.copy_to_host()


def float64_sweep(sheet, nx, ny, n_colours, move):
    """(run, sheet as the twin's cloth): the float64 twin of ``colour_by_colour`` (the contact moves solved in
    float64, then ``cloth_reference.strain_sweep``), as a run for ``cloth_reference.step_tolerance``."""
    from types import SimpleNamespace

    from kernels.cloth.response import LEAST_SQUARES_EPS
    from validation.sim import twin as cloth_reference

    # the twin reads only the model's public fields: the ones a strain sweep and the rounding model need
    model = SimpleNamespace(colours=spring_colours(nx, ny, L), stretch_limit=STRETCH, origin=np.zeros(3),
                            inv_mass=sheet["inv_mass"].astype(np.float64), anchor=sheet["anchor"],
                            tether_length=sheet["tether"].astype(np.float64), tether_slack=TETHER_SLACK)
    like = SimpleNamespace(model=model)
    n6 = sheet["normal"].astype(np.float64)
    a = n6[:, [0, 3, 4, 3, 1, 5, 4, 5, 2]].reshape(-1, 3, 3) + LEAST_SQUARES_EPS * np.eye(3)
    touched = np.flatnonzero(n6[:, :3].sum(axis=1) > 0)

    def run(perturb):
        x = perturb(sheet["x"].astype(np.float64))
        if move:
            x[touched] += np.linalg.solve(a[touched], sheet["rhs"][touched].astype(np.float64)[..., None])[..., 0]
            x = perturb(x, touched)
        return cloth_reference.strain_sweep(like, x, structural_only=n_colours == N_STRUCTURAL_COLOURS,
                                            perturb=perturb)
    return run, like


def assert_same_sweep(got, want, sheet, nx, ny, n_colours, move):
    """Both sweeps within each particle's own rounding of the float64 twin (``cloth_reference.step_tolerance``),
    and, in the simulator, equal to the last bit (the same float32 operations in the same order; on a GPU the
    compiler fuses multiply-adds, fma.rn.f32, differently in the two kernels)."""
    from validation.sim import twin as cloth_reference

    run, like = float64_sweep(sheet, nx, ny, n_colours, move)
    twin = run(cloth_reference.unperturbed)
    tolerance = cloth_reference.step_tolerance(like, run, want=twin)
    cloth_reference.assert_matches_twin(want, twin, tolerance)
    cloth_reference.assert_matches_twin(got, twin, tolerance)
    if IS_SIMULATOR:
        np.testing.assert_array_equal(got, want)


def tiled(sheet, nx, ny, n_colours, move, halo=None, threads=None):
    """(result, x_in after, move accumulators after, clear accumulators after) of one tiled sweep."""
    _, rest, limits = colour_tables(nx, ny)
    x_in, x_out = cuda.to_device(sheet["x"]), cuda.to_device(np.full_like(sheet["x"], np.nan))
    acc = (cuda.to_device(sheet["normal"]), cuda.to_device(sheet["rhs"]))
    clear = (cuda.to_device(np.ones_like(sheet["normal"])), cuda.to_device(np.ones_like(sheet["rhs"])))
    launch_sweep_tiled(0, x_in, x_out, nx, ny, cuda.to_device(sheet["inv_mass"]), cuda.to_device(rest),
                       cuda.to_device(limits), n_colours, cuda.to_device(sheet["anchor"]),
                       cuda.to_device(sheet["tether"]), np.float32(0.0), move=acc if move else None, clear=clear,
                       halo=halo, threads=threads)
    return (x_out.copy_to_host(), x_in.copy_to_host(), [a.copy_to_host() for a in acc],
            [c.copy_to_host() for c in clear])


def test_the_colour_table_is_spring_colours():
    """The kernel's colour table (direction, parity) gives exactly ``spring_colours``' springs, colour by colour,
    and in its order, on a grid with odd sides."""
    nx, ny = 7, 6
    idx = np.arange(nx * ny).reshape(ny, nx)
    for (springs, _, kind), (dr, dc, by_column, parity), k in zip(spring_colours(nx, ny, L), COLOURS, range(8)):
        r, c = np.divmod(np.arange(nx * ny), nx)
        first = ((c if by_column else r) % 2 == parity) & (r + dr < ny) & (c + dc >= 0) & (c + dc < nx)
        mine = {(int(idx[a, b]), int(idx[a + dr, b + dc])) for a, b in zip(r[first], c[first])}
        assert mine == {tuple(map(int, s)) for s in springs}, k
        assert (kind == STRUCTURAL) == (k < N_STRUCTURAL_COLOURS)
    assert HALOS[N_STRUCTURAL_COLOURS] == 2 and HALOS[N_COLOURS] == 4


@pytest.mark.parametrize("concurrent", [False, True], ids=["blocks-in-turn", "blocks-at-once"])
@pytest.mark.parametrize("n_colours, move", [(N_COLOURS, False), (N_STRUCTURAL_COLOURS, True)],
                         ids=["full-sweep", "contact-round"])
def test_the_tiled_sweep_writes_what_the_colour_launches_write(rng, n_colours, move, concurrent):
    """2 x 3 tiles, the last row and column of them partial; with ``concurrent`` the six blocks run at once
    (``concurrent_blocks``), so a block reads its halo while its neighbours write their tiles, as on a GPU."""
    import contextlib

    from kernels.backend import concurrent_blocks

    nx, ny = TILE + 13, 2 * TILE + 5
    sheet = random_sheet(rng, nx, ny)
    want = colour_by_colour(sheet, nx, ny, n_colours, move)
    with concurrent_blocks(resident=4, seed=int(rng.integers(1 << 30))) if concurrent else contextlib.nullcontext():
        got, x_in, acc, clear = tiled(sheet, nx, ny, n_colours, move)
    assert_same_sweep(got, want, sheet, nx, ny, n_colours, move)
    assert np.abs(want - sheet["x"]).max() > 0.05 * L  # the sweep did move particles
    np.testing.assert_array_equal(x_in, sheet["x"])  # read, never written
    if move:  # the moves are read, never cleared (blocks share halo particles) ...
        np.testing.assert_array_equal(acc[0], sheet["normal"])
        np.testing.assert_array_equal(acc[1], sheet["rhs"])
    assert not any(c.any() for c in clear)  # ... and the next round's accumulators cleared, every particle's


@pytest.mark.parametrize("threads", [TPB_TILE, (3, 5)], ids=["gpu-block", "odd-block"])
def test_any_block_shape_sweeps_the_same(rng, threads):
    """The simulator's blocks are 2 x 2 threads; the GPU's are ``TPB_TILE``.  The kernel strides its loops by the
    block's shape, so any shape must write the same: the GPU's own shape, and an odd one that divides nothing,
    on 2 x 2 tiles with partial last ones."""
    nx, ny = TILE + 5, TILE + 3
    sheet = random_sheet(rng, nx, ny)
    for n_colours, move in [(N_COLOURS, False), (N_STRUCTURAL_COLOURS, True)]:
        want = colour_by_colour(sheet, nx, ny, n_colours, move)
        got, _, _, clear = tiled(sheet, nx, ny, n_colours, move, threads=threads)
        assert_same_sweep(got, want, sheet, nx, ny, n_colours, move)
        assert not any(c.any() for c in clear)


@pytest.mark.parametrize("n_colours", [N_COLOURS, N_STRUCTURAL_COLOURS])
def test_one_ring_of_halo_too_few_is_caught(rng, n_colours):
    """The mutation: the derived halo less one leaves some tile edge particle wrong, which the comparison sees."""
    nx, ny = 2 * TILE + 3, TILE + 9
    sheet = random_sheet(rng, nx, ny)
    want = colour_by_colour(sheet, nx, ny, n_colours, False)
    got = tiled(sheet, nx, ny, n_colours, False, halo=HALOS[n_colours] - 1)[0]
    assert np.abs(got - want).max() > 1e-4 * L


def test_a_grid_smaller_than_a_tile():
    nx, ny = 3, 2
    sheet = random_sheet(np.random.default_rng(5), nx, ny)
    want = colour_by_colour(sheet, nx, ny, N_COLOURS, True)
    assert_same_sweep(tiled(sheet, nx, ny, N_COLOURS, True)[0], want, sheet, nx, ny, N_COLOURS, True)


def test_bad_launches_are_refused():
    x = cuda.to_device(np.zeros((4, 3), np.float32))
    with pytest.raises(ValueError, match="two buffers"):
        launch_sweep_tiled(0, x, x, 2, 2, None, None, None, 4, None, None, 0.0)
    with pytest.raises(ValueError, match="halo"):
        launch_sweep_tiled(0, x, cuda.to_device(np.zeros((4, 3), np.float32)), 2, 2, None, None, None, 4, None,
                           None, 0.0, halo=99)
