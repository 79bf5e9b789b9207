"""A strain sweep in one launch: each block owns a tile of the cloth grid and sweeps every colour of it in
shared memory, recomputing a halo around it instead of waiting for the other blocks.

Why.  A sweep of ``kernels.cloth.step`` is one launch per spring colour (eight, or the four structural ones a
contact round sweeps) plus one for the tethers, because colour k + 1 must see colour k's result everywhere.
The curtain's step runs 6 full sweeps and 36 contact rounds, and each round was also two launches of
contacts: 325 launches a step.  Inside a CUDA graph a small kernel still costs a few microseconds of launch latency
and of ramp-up and drain, so at the 24K curtain those launches alone are about a millisecond, against a
whole-step target of one, while the arithmetic (24K particles, a few dozen flops each) is microseconds.

How.  Colour k moves a particle only by its spring partner, one grid step away (along x, y or a diagonal).
So a particle's position after a sweep depends only on the start positions of a few particles around it:
2 grid steps away at most for the four structural colours, 5 for all eight.  A tile's edges have fixed
parities (it starts at an even row and column and its side is even), and the particles whose dependence
reaches 5 steps always sit one step inside the tile's edge, so ``dependency_halo`` derives a halo of 2 and 4
rings.  A block loads its TILE x TILE tile plus that many rings of halo into shared memory, sweeps all the colours
over the whole region (springs that leave the region are skipped), and writes back only its own tile:
exactly what the colour-by-colour launches write, since the wrong values that the skipped springs start at
the region's edge never reach the tile.  No block waits for another, so the sweep is one launch; the
price is recomputing the halo, (TILE + 2 halo)^2 / TILE^2 = 1.56 times the work for a contact round's
four colours with TILE = 16, 2.25 times for a full sweep.  A block reads its halo while its neighbours
write their tiles, so a sweep reads one buffer and writes another (the step alternates two).

The tethers come last in a sweep and pull a particle towards its anchor, a pinned particle that no sweep
moves, so they fuse in at no halo cost.  So does the previous contact round's least-squares move
(``kernels.cloth.response.least_squares_move``: each particle by its own accumulators), which comes before the
sweep: a contact round becomes this launch and ``project_contacts``, two launches instead of seven.  The
move reads one set of accumulators while ``project_contacts`` of this round fills the other (the rounds
alternate), because a halo particle's accumulators are read by several blocks and cleared by none of them.

The result is the same positions as ``strain_limit_color`` launch by launch (``tests/test_cloth_tiled.py``
checks it, and that one ring of halo too few is not), so the float64 twin (``validation.sim.twin``)
needs no change.
"""

from __future__ import annotations

from numba import cuda, float32

from .step import project_spring, tether_to
from .response import clear_contacts, has_contacts, least_squares_move
from ..example_args import POINTS, RADII, f32, i32

# The colours, in the order of ``validation.sim.model.spring_colours`` (tests/test_cloth_tiled.py checks that they
# are its springs): (dr, dc) from a spring's first particle to its second, whether the first particle's column
# (1) or row (0) picks it, and the parity that does.  Structural along x and y, even then odd; then the shear
# diagonals (r, c)-(r + 1, c + 1) and (r, c)-(r + 1, c - 1), one parity then the other.
COLOURS = ((0, 1, 1, 0), (1, 0, 0, 0), (0, 1, 1, 1), (1, 0, 0, 1),
           (1, 1, 1, 0), (1, -1, 1, 1), (1, 1, 1, 1), (1, -1, 1, 0))
N_COLOURS, N_STRUCTURAL_COLOURS = 8, 4


def dependency_halo(n_colours: int) -> int:
    """The fewest rings of halo that make a sweep of the first ``n_colours`` colours exact for a tile that starts
    at an even row and column and has an even side (``TILE``).

    Going backwards through the colours, a particle's dependence set (the particles whose start positions its
    end position depends on) gains each member's partner in that colour; a sweep over a region that holds
    the whole set projects every spring the set's values went through, and so computes the particle exactly.
    Each colour can add a step, but only in its own direction and parity.  The reach also depends on the
    particle's parities, and a tile's edges have fixed parities: its first row is even, so a particle of an odd
    row lies one row inside it (and one of an even row, one row inside its last).  The four structural colours
    need 2 rings, all eight need 4 (not the 4 and 8 of one step a colour)."""
    need = 0
    for start in ((0, 0), (0, 1), (1, 0), (1, 1)):  # the parities of the end particle's row and column
        depends = {start}
        for dr, dc, by_column, parity in reversed(COLOURS[:n_colours]):
            for r, c in list(depends):
                if (c if by_column else r) % 2 == parity:
                    depends.add((r + dr, c + dc))  # the first particle of a spring: its partner
                elif ((c - dc) if by_column else (r - dr)) % 2 == parity:
                    depends.add((r - dr, c - dc))  # the second: the first one
        rows = [r - start[0] for r, _ in depends]
        cols = [c - start[1] for _, c in depends]
        need = max(need, -min(rows) - start[0], max(rows) - (1 - start[0]), -min(cols) - start[1],
                   max(cols) - (1 - start[1]))
    return need


TILE = 16  # a block owns TILE x TILE particles of the grid; even, which dependency_halo relies on
assert TILE % 2 == 0
HALO_MAX = dependency_halo(N_COLOURS)
REGION_MAX = TILE + 2 * HALO_MAX
REGION_CELLS = REGION_MAX * REGION_MAX  # the shared arrays' size (a constant for the compiler)
TPB_TILE = (16, 16)  # threads of a block (x along columns, y along rows): one a particle of the tile
SIMULATOR_TILE_THREADS = (2, 2)  # in the simulator: a few threads per block, so that a missing barrier shows
HALOS = {k: dependency_halo(k) for k in range(1, N_COLOURS + 1)}


@cuda.jit(device=True, inline=True)
def colour_step(k, gr, gc, nx, ny):
    """(dr, dc) from particle (gr, gc) to its spring partner in colour k, or (0, 0) if (gr, gc) is not the
    first particle of a spring of that colour."""
    dr, dc, by_column, parity = COLOURS[k]
    if (gc if by_column else gr) % 2 == parity and gr + dr < ny and 0 <= gc + dc < nx:
        return dr, dc
    return 0, 0


@cuda.jit
def sweep_tiled(x_in, x_out, nx, ny, inv_mass, colour_rest, colour_limits, n_colours, halo, anchor, tether, slack,
                move_sum, move_rhs, move_first, clear_sum, clear_rhs, clear_first):
    """One strain sweep of ``n_colours`` colours then the tethers, from x_in to x_out (two buffers: a block reads
    its halo from x_in while its neighbours write their tiles to x_out), a block per TILE x TILE tile (grid:
    columns of tiles, rows of tiles).  ``halo`` must be at least ``dependency_halo(n_colours)`` (the module
    docstring says why).
    If ``move_first``, each particle first moves by its contacts in (move_sum, move_rhs); if ``clear_first``,
    the tile's own particles' (clear_sum, clear_rhs) go to zero for the round that follows."""
    sx = cuda.shared.array((REGION_CELLS, 3), float32)
    sw = cuda.shared.array(REGION_CELLS, float32)
    side = TILE + 2 * halo
    r0 = cuda.blockIdx.y * TILE - halo  # the region's first row and column, in the grid
    c0 = cuda.blockIdx.x * TILE - halo
    # only the part of the region inside the grid is loaded and swept (edge tiles, and grids smaller than a tile)
    rlo, rhi = max(r0, 0), min(r0 + side, ny)
    clo, chi = max(c0, 0), min(c0 + side, nx)
    # a 2-D block walks the region in strides of its own shape (no integer division to find a cell)
    ty, tx, by, bx = cuda.threadIdx.y, cuda.threadIdx.x, cuda.blockDim.y, cuda.blockDim.x
    for gr in range(rlo + ty, rhi, by):
        for gc in range(clo + tx, chi, bx):
            g = gr * nx + gc
            s = (gr - r0) * side + (gc - c0)
            sx[s, 0] = x_in[g, 0]
            sx[s, 1] = x_in[g, 1]
            sx[s, 2] = x_in[g, 2]
            sw[s] = inv_mass[g]
            if move_first:
                touched, dx, dy, dz = least_squares_move(move_sum, move_rhs, g)
                if touched:
                    sx[s, 0] += dx
                    sx[s, 1] += dy
                    sx[s, 2] += dz
            # (only where a contact was summed, as apply_projection clears: a million particles' nine floats
            # written every round would be 1.3 GB a step)
            if (clear_first and r0 + halo <= gr < r0 + halo + TILE and c0 + halo <= gc < c0 + halo + TILE
                    and has_contacts(clear_sum, g)):
                clear_contacts(clear_sum, clear_rhs, g)
    cuda.syncthreads()
    for k in range(n_colours):
        rest = colour_rest[k]
        stretch = colour_limits[k, 0]
        compress = colour_limits[k, 1]
        for gr in range(rlo + ty, rhi, by):
            for gc in range(clo + tx, chi, bx):
                dr, dc = colour_step(k, gr, gc, nx, ny)
                lr = gr - r0 + dr
                lc = gc - c0 + dc
                if (dr != 0 or dc != 0) and lr < side and 0 <= lc < side:
                    a = (gr - r0) * side + (gc - c0)
                    b = lr * side + lc
                    project_spring(sx, a, b, sw[a], sw[b], rest, stretch, compress)
        cuda.syncthreads()
    # the tile's own particles: tethered to their (pinned, unmoved) anchors, then written back
    trlo, trhi = max(r0 + halo, 0), min(r0 + halo + TILE, ny)
    tclo, tchi = max(c0 + halo, 0), min(c0 + halo + TILE, nx)
    for gr in range(trlo + ty, trhi, by):
        for gc in range(tclo + tx, tchi, bx):
            g = gr * nx + gc
            s = (gr - r0) * side + (gc - c0)
            p = anchor[g]
            if p >= 0:
                tether_to(sx, s, x_in[p, 0], x_in[p, 1], x_in[p, 2], tether[g], slack)
            x_out[g, 0] = sx[s, 0]
            x_out[g, 1] = sx[s, 1]
            x_out[g, 2] = sx[s, 2]


def launch_sweep_tiled(stream, x_in, x_out, nx: int, ny: int, inv_mass, colour_rest, colour_limits, n_colours: int,
                       anchor, tether, slack, move=None, clear=None, halo: int | None = None,
                       threads: tuple[int, int] | None = None) -> None:
    """One sweep (``sweep_tiled``) over an nx x ny grid on ``stream``, from x_in into x_out (not the same buffer).
    ``move``: the accumulators (normal_sum, rhs) of the contact round before, applied first; ``clear``: the ones
    the next round fills, cleared.  ``halo`` defaults to ``dependency_halo(n_colours)``, the least that is exact
    (tests pass fewer).  ``threads``: the block's shape, by default ``TPB_TILE`` on a GPU and
    ``SIMULATOR_TILE_THREADS`` in the simulator (tests run the GPU's shape in the simulator too)."""
    from ..backend import IS_SIMULATOR

    halo = HALOS[n_colours] if halo is None else int(halo)
    if x_in is x_out:
        raise ValueError("the tiled sweep reads x_in while other blocks write x_out: they must be two buffers")
    if not 0 <= halo <= HALO_MAX:
        raise ValueError(f"halo must lie in [0, {HALO_MAX}], got {halo}")
    move_sum, move_rhs = move if move is not None else (clear if clear is not None else (x_in, x_in))
    clear_sum, clear_rhs = clear if clear is not None else (move_sum, move_rhs)
    blocks = ((nx + TILE - 1) // TILE, (ny + TILE - 1) // TILE)
    if threads is None:
        threads = SIMULATOR_TILE_THREADS if IS_SIMULATOR else TPB_TILE
    sweep_tiled[blocks, threads, stream](x_in, x_out, nx, ny, inv_mass, colour_rest, colour_limits, n_colours, halo,
                                         anchor, tether, slack, move_sum, move_rhs, move is not None, clear_sum,
                                         clear_rhs, clear is not None)


def compile_examples() -> dict:
    """Example arguments of the tiled sweep (the cloth's), for ``validation.bench.compile_check``."""
    pts, rad = POINTS, RADII
    return {sweep_tiled: (pts, pts, 2, 2, rad, f32(8), f32(8, 2), 4, 2, i32(4), f32(4), float32(0.0), f32(4, 6), pts,
                          True, f32(4, 6), pts, True)}
