"""Hierarchy culling (the paper's preprocessing, Sec. 2.1/2.4, Fig. 5): a quadtree over the cloth grid.

The cloth's topology never changes, so the tree is fixed: level 0 holds the
particles of the nx x ny grid (row-major), and a node of level k covers a
2^k x 2^k block of them.  Each step only the boxes change:

* ``refit_level`` (bottom-up, one launch per level): a node's box is the union
  of its up to four children's boxes;
* ``flag_colliding`` (top-down, one thread per particle): the particle's swept
  box descends the tree, entering only nodes whose box it overlaps; at nodes of
  the leaf level (blocks of ``leaf_size`` x ``leaf_size`` particles) it tests
  the block's particles directly.  The particle is flagged as soon as it meets
  one non-excluded partner.

The flagged particles are the "potentially colliding set" that the balanced
passes then run on.  It is exact, not a heuristic: a pair of overlapping boxes
flags both of its particles, so every candidate pair survives.  It pays when
most of the cloth touches nothing but its neighbours; when everything is
folded, the set is the whole cloth and the tree is overhead.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

from .count import is_candidate
from .scan import exclusive_scan

TPB_TREE = 128
STACK = 64  # 3 entries per level at most; 64 covers grids far beyond 2^20 x 2^20


def _is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def grid_shape(grid, n: int) -> tuple[int, int]:
    """(nx, ny) of a cloth grid of n particles, or ValueError saying what is wrong with ``grid``."""
    if grid is None:
        raise ValueError("method 'hierarchy' needs the cloth's grid topology: pass grid=(nx, ny)")
    try:
        items = tuple(grid)
    except TypeError:
        raise ValueError(f"grid must be two positive integers (nx, ny), got {grid!r}") from None
    smallest = 0 if n == 0 else 1  # an empty cloth has a side of zero; any other, two positive sides
    if len(items) != 2 or not all(_is_integer(g) and g >= smallest for g in items):
        raise ValueError(f"grid must be two positive integers (nx, ny) (a side may be 0 only for n = 0), "
                         f"got {grid!r}")
    nx, ny = (int(g) for g in items)
    if nx * ny != n:
        raise ValueError(f"grid {nx} x {ny} = {nx * ny} particles, but x0 has {n}")
    return nx, ny


def check_leaf_size(leaf_size) -> int:
    if not _is_integer(leaf_size) or leaf_size < 1 or leaf_size & (leaf_size - 1):
        raise ValueError(f"leaf_size must be a power of two >= 1, got {leaf_size!r}")
    return int(leaf_size)


class GridTree:
    """Level layout of the quadtree over an nx x ny grid: each level's size and offset in one node buffer."""

    def __init__(self, nx: int, ny: int, leaf_size: int = 4):
        if not (_is_integer(nx) and _is_integer(ny) and nx >= 1 and ny >= 1):
            raise ValueError(f"the grid must be at least 1 x 1 with integer sides, got {nx!r} x {ny!r}")
        self.nx, self.ny, self.leaf_size = int(nx), int(ny), check_leaf_size(leaf_size)
        self.leaf_level = int(np.log2(leaf_size))
        dims = [(self.nx, self.ny)]
        while dims[-1] != (1, 1):
            w, h = dims[-1]
            dims.append(((w + 1) // 2, (h + 1) // 2))
        self.leaf_level = min(self.leaf_level, len(dims) - 1)
        self.dims = np.array(dims, np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.dims[:, 0] * self.dims[:, 1])]).astype(np.int64)
        self.n_nodes = int(self.offsets[-1])
        self.d_dims = cuda.to_device(self.dims)
        self.d_offsets = cuda.to_device(self.offsets)


@cuda.jit
def copy_leaves(lo, hi, node_lo, node_hi):
    i = cuda.grid(1)
    if i < lo.shape[0]:
        for a in range(3):
            node_lo[i, a] = lo[i, a]
            node_hi[i, a] = hi[i, a]


@cuda.jit
def refit_level(node_lo, node_hi, dims, offsets, level):
    k = cuda.grid(1)
    w = dims[level, 0]
    h = dims[level, 1]
    if k >= w * h:
        return
    bx = k % w
    by = k // w
    cw = dims[level - 1, 0]
    ch = dims[level - 1, 1]
    base = offsets[level - 1]
    me = offsets[level] + k
    first = True
    for dy in range(2):
        for dx in range(2):
            cx = 2 * bx + dx
            cy = 2 * by + dy
            if cx < cw and cy < ch:
                c = base + cy * cw + cx
                for a in range(3):
                    if first or node_lo[c, a] < node_lo[me, a]:
                        node_lo[me, a] = node_lo[c, a]
                    if first or node_hi[c, a] > node_hi[me, a]:
                        node_hi[me, a] = node_hi[c, a]
                first = False


@cuda.jit(device=True, inline=True)
def box_meets_node(lo, hi, i, node_lo, node_hi, node):
    return (lo[i, 0] <= node_hi[node, 0] and node_lo[node, 0] <= hi[i, 0]
            and lo[i, 1] <= node_hi[node, 1] and node_lo[node, 1] <= hi[i, 1]
            and lo[i, 2] <= node_hi[node, 2] and node_lo[node, 2] <= hi[i, 2])


@cuda.jit
def flag_colliding(lo, hi, excl_off, excl_nbr, node_lo, node_hi, dims, offsets, top, leaf_level, leaf, flags):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i >= n:
        return
    nx = dims[0, 0]
    ny = dims[0, 1]
    s_level = cuda.local.array(STACK, np.int32)
    s_node = cuda.local.array(STACK, np.int64)
    s_level[0] = top
    s_node[0] = 0
    depth = 1
    flags[i] = 0
    while depth > 0:
        depth -= 1
        level = s_level[depth]
        k = s_node[depth]
        if not box_meets_node(lo, hi, i, node_lo, node_hi, offsets[level] + k):
            continue
        w = dims[level, 0]
        bx = k % w
        by = k // w
        if level == leaf_level:
            for py in range(by * leaf, min(by * leaf + leaf, ny)):
                for px in range(bx * leaf, min(bx * leaf + leaf, nx)):
                    j = py * nx + px
                    if j != i and is_candidate(lo, hi, excl_off, excl_nbr, i, j):
                        flags[i] = 1
                        return
            continue
        cw = dims[level - 1, 0]
        ch = dims[level - 1, 1]
        for dy in range(2):
            for dx in range(2):
                cx = 2 * bx + dx
                cy = 2 * by + dy
                if cx < cw and cy < ch:
                    s_level[depth] = level - 1
                    s_node[depth] = cy * cw + cx
                    depth += 1


@cuda.jit
def gather_particles(ids, x0, x1, lo, hi, radius, sub_x0, sub_x1, sub_lo, sub_hi, sub_radius):
    """Row k of every per-particle array <- row ids[k]: the compaction of the flagged set, one launch."""
    k = cuda.grid(1)
    if k < ids.shape[0]:
        i = ids[k]
        for a in range(3):
            sub_x0[k, a] = x0[i, a]
            sub_x1[k, a] = x1[i, a]
            sub_lo[k, a] = lo[i, a]
            sub_hi[k, a] = hi[i, a]
        sub_radius[k] = radius[i]


@cuda.jit
def scatter_flagged(flags, offsets, ids):
    i = cuda.grid(1)
    if i < flags.shape[0] and flags[i]:
        ids[offsets[i]] = i


def colliding_set(tree: GridTree, d_lo, d_hi, d_off, d_nbr, timer=None, workspace=None):
    """(device ids, count): the sorted indices of the particles with at least one candidate partner.

    The compaction stays on the device (a scan over the flags, then a scatter); the host reads one number.
    """
    n = d_lo.shape[0]
    node_lo = cuda.device_array((tree.n_nodes, 3), np.float32)
    node_hi = cuda.device_array((tree.n_nodes, 3), np.float32)
    copy_leaves[(n + TPB_TREE - 1) // TPB_TREE, TPB_TREE](d_lo, d_hi, node_lo, node_hi)
    for level in range(1, len(tree.dims)):
        count = int(tree.dims[level, 0] * tree.dims[level, 1])
        refit_level[(count + TPB_TREE - 1) // TPB_TREE, TPB_TREE](node_lo, node_hi, tree.d_dims, tree.d_offsets,
                                                                 level)
    if timer:
        timer.mark("refit")
    flags = cuda.device_array(n, np.int8)
    top = len(tree.dims) - 1
    flag_colliding[(n + TPB_TREE - 1) // TPB_TREE, TPB_TREE](d_lo, d_hi, d_off, d_nbr, node_lo, node_hi, tree.d_dims,
                                                            tree.d_offsets, top, tree.leaf_level, tree.leaf_size,
                                                            flags)
    if timer:
        timer.mark("traverse")
    d_offsets = exclusive_scan(flags, n, workspace=workspace, name="flag_offsets")
    count = int(d_offsets[n:n + 1].copy_to_host()[0])
    d_ids = cuda.device_array(max(count, 1), np.int64)
    scatter_flagged[(n + TPB_TREE - 1) // TPB_TREE, TPB_TREE](flags, d_offsets, d_ids)
    return d_ids[:count], count
