"""The host side of the particle pipeline: ``detect`` runs the stages in order.

    x0, x1 --bounds--> lo, hi --count--> counts --scan--> offsets, m --emit--> slots
    slots --host--> sorted candidates, pairs (toi <= 1) and their times of impact

Methods (``METHODS``):

==================  ===================  ============================
method              count pass           emit pass
==================  ===================  ============================
``unbalanced``      thread i: all j > i  paper's (one thread per slot)
``balanced``        paper's Algorithm 1  paper's (one thread per slot)
``balanced-direct`` paper's Algorithm 1  one thread per primitive
==================  ===================  ============================

All methods share the bounds buffer, so they return identical sets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import cuda

from ._backend import device_name
from .bounds import TPB_BOUNDS, swept_sphere_bounds
from .count import TPB_COUNT, count_balanced, count_unbalanced
from .emit import TPB_EMIT, emit_direct, emit_paper
from .hierarchy import GridTree, colliding_set
from .inputs import as_index_pairs, as_points, as_radii, blocks_for, centred_float32, check_same_shape, exclusion_csr
from .scan import exclusive_scan
from .timing import StageTimer

METHODS: tuple[str, ...] = ("unbalanced", "balanced", "balanced-direct")
# Methods that also need the cloth's grid topology (``grid=(nx, ny)``); kept out of
# METHODS so that every name there works on any point cloud.
TOPOLOGY_METHODS: tuple[str, ...] = ("hierarchy",)


@dataclass
class DetectResult:
    """What ``detect`` found.  Index pairs are (i, j) with i < j, sorted, unique."""

    candidates: np.ndarray  # (c, 2) int64: swept AABBs overlap (closed), after exclusion
    pairs: np.ndarray  # (m, 2) int64: swept spheres come within 2R for some t in [0, 1]
    toi: np.ndarray  # (m,) float64: first contact time of each row of pairs
    timings: dict = field(default_factory=dict)  # per-stage milliseconds
    method: str = "balanced"
    device: str = ""
    buffers: dict = field(default_factory=dict)  # stage buffers, if keep_buffers=True


class ExclusionTable:
    """Pairs never reported, prepared once (CSR on the device) for many ``detect`` calls on the same n.

    A cloth's springs do not change between steps; building the table costs a
    sort of all springs, which would otherwise be paid on every call.
    """

    def __init__(self, pairs, n: int):
        self.n = int(n)
        self.pairs = as_index_pairs("exclude", pairs, max(self.n, 0))
        self.off, self.nbr = exclusion_csr(self.pairs, max(self.n, 1))
        self.d_off, self.d_nbr = cuda.to_device(self.off), cuda.to_device(self.nbr)

    @classmethod
    def _from_csr(cls, off, nbr, n):
        table = cls.__new__(cls)
        table.n, table.off, table.nbr, table.pairs = n, off, nbr, None
        table.d_off, table.d_nbr = cuda.to_device(off), cuda.to_device(nbr)
        return table

    def restricted(self, subset: np.ndarray) -> "ExclusionTable":
        """The table of the particles ``subset`` (sorted), renumbered 0..len(subset)-1.

        Straight from the CSR in O(entries), no sort: rows and partners keep their
        order because renumbering a sorted subset is monotone.
        """
        keep = np.zeros(max(self.n, 1), bool)
        keep[subset] = True
        inside = np.cumsum(keep) - 1
        lengths = np.diff(self.off)
        rows = np.repeat(np.arange(len(lengths)), lengths)
        nbr = self.nbr[: len(rows)]
        sel = keep[rows] & keep[np.maximum(nbr, 0)]
        counts = np.bincount(inside[rows[sel]], minlength=len(subset)) if len(subset) else np.zeros(0, np.int64)
        off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        new_nbr = inside[nbr[sel]].astype(np.int32)
        return ExclusionTable._from_csr(off if len(subset) else np.zeros(2, np.int64),
                                        new_nbr if len(new_nbr) else np.full(1, -1, np.int32), len(subset))


def _empty_result(method: str, buffers: dict | None = None) -> DetectResult:
    return DetectResult(np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64), np.zeros(0, np.float64),
                        {}, method, device_name(), buffers or {})


def detect(x0, x1, radius, method: str = "balanced", exclude=None, *,
           threads_per_block: int | None = None, keep_buffers: bool = False, grid=None,
           leaf_size: int = 4) -> DetectResult:
    """Particle self-collision detection over one linear step (Ji & Liu 2011).

    x0, x1: (n, 3) start and end positions; radius: sphere radius R (> 0), or one per
    particle as an (n,) array (spheres i and j then touch at R_i + R_j);
    exclude: optional (e, 2) index pairs never reported (springs, for example), or an
    ``ExclusionTable`` built once for many calls.
    threads_per_block overrides every stage's block size (results do not depend on it).
    keep_buffers=True adds each stage's device output to ``result.buffers`` (for lessons).
    method="hierarchy" culls with a quadtree over the cloth grid first (``kernels.hierarchy``):
    it needs grid=(nx, ny) with the particles row-major (index = iy * nx + ix); leaf_size is
    the side of the tree's leaf blocks (a power of two).
    """
    if method not in METHODS + TOPOLOGY_METHODS:
        raise ValueError(f"method must be one of {METHODS + TOPOLOGY_METHODS}, got {method!r}")
    x0 = as_points("x0", x0)
    x1 = as_points("x1", x1)
    check_same_shape("x0", x0, "x1", x1)
    n = x0.shape[0]
    radius = as_radii(radius, n)
    if isinstance(exclude, ExclusionTable):
        if exclude.n != n:
            raise ValueError(f"exclude was prepared for {exclude.n} particles, got {n}")
        table = exclude
    else:
        table = None
        exclude = as_index_pairs("exclude", [] if exclude is None else exclude, max(n, 0))
    if threads_per_block is not None and (int(threads_per_block) != threads_per_block or threads_per_block < 1
                                          or threads_per_block > 1024):
        raise ValueError(f"threads_per_block must be an integer in [1, 1024], got {threads_per_block!r}")
    tree = None
    if method == "hierarchy":
        if grid is None:
            raise ValueError("method 'hierarchy' needs the cloth's grid topology: pass grid=(nx, ny)")
        nx, ny = (int(g) for g in grid)
        if nx * ny != n:
            raise ValueError(f"grid {nx} x {ny} = {nx * ny} particles, but x0 has {n}")
        tree = GridTree(nx, ny, leaf_size)
    if n < 2:
        return _empty_result(method)

    origin, x0f, x1f = centred_float32(x0, x1)
    r32 = np.ascontiguousarray(np.broadcast_to(radius, (n,)), dtype=np.float32)
    tpb = {k: int(threads_per_block or v) for k, v in
           (("bounds", TPB_BOUNDS), ("count", TPB_COUNT), ("emit", TPB_EMIT))}

    timer = StageTimer()
    timer.start()
    d_x0, d_x1, d_r = cuda.to_device(x0f), cuda.to_device(x1f), cuda.to_device(r32)
    table = table or ExclusionTable(exclude, n)
    d_off, d_nbr = table.d_off, table.d_nbr
    timer.mark("upload")

    d_lo = cuda.device_array((n, 3), np.float32)
    d_hi = cuda.device_array((n, 3), np.float32)
    swept_sphere_bounds[blocks_for(n, tpb["bounds"]), tpb["bounds"]](d_x0, d_x1, d_r, d_lo, d_hi)
    timer.mark("bounds")

    subset = None
    if tree is not None:
        # the balanced passes then run on the potentially colliding set only
        subset = colliding_set(tree, d_lo, d_hi, d_off, d_nbr, timer)
        n = len(subset)
        table = table.restricted(subset)
        d_off, d_nbr = table.d_off, table.d_nbr
        d_x0, d_x1, d_r = (cuda.to_device(a[subset]) for a in (x0f, x1f, r32))
        d_lo, d_hi = (cuda.to_device(a.copy_to_host()[subset]) for a in (d_lo, d_hi))
        timer.mark("compact")
        method_inner = "balanced-direct"
    else:
        method_inner = method

    d_counts = cuda.device_array(n, np.int32)
    count = count_unbalanced if method_inner == "unbalanced" else count_balanced
    count[blocks_for(n, tpb["count"]), tpb["count"]](d_lo, d_hi, d_off, d_nbr, d_counts)
    timer.mark("count")

    d_offsets = exclusive_scan(d_counts, n)
    timer.mark("scan")
    m = int(d_offsets[n:n + 1].copy_to_host()[0])  # the one scalar the host must know
    timer.mark("read_total")

    d_pairs = cuda.device_array((max(m, 1), 2), np.int64)
    d_toi = cuda.device_array(max(m, 1), np.float32)
    d_mismatch = cuda.to_device(np.zeros(1, np.int32))
    if m > 0:
        if method_inner == "balanced-direct":
            emit_direct[blocks_for(n, tpb["emit"]), tpb["emit"]](
                d_lo, d_hi, d_x0, d_x1, d_r, d_off, d_nbr, d_offsets, d_pairs, d_toi, d_mismatch)
        else:
            emit_paper[blocks_for(m, tpb["emit"]), tpb["emit"]](
                d_lo, d_hi, d_x0, d_x1, d_r, d_off, d_nbr, d_offsets, method_inner != "unbalanced", d_pairs, d_toi,
                d_mismatch)
    timer.mark("emit")

    slots = d_pairs.copy_to_host()[:m]
    slot_toi = d_toi.copy_to_host()[:m].astype(np.float64)
    mismatch = int(d_mismatch.copy_to_host()[0])
    timer.mark("download")
    if mismatch:
        raise RuntimeError(f"detect({method}): the emit pass found a different number of hits than the count pass "
                           "(a kernel bug or a device fault); results discarded")

    if subset is not None:
        slots = subset[slots]  # subset is sorted, so i < j survives the mapping
    order = np.lexsort((slots[:, 1], slots[:, 0]))
    candidates = slots[order]
    cand_toi = slot_toi[order]
    hit = cand_toi <= 1.0
    timer.mark("host_sort")

    buffers = {}
    if keep_buffers:
        buffers = {"lo": d_lo.copy_to_host() + origin, "hi": d_hi.copy_to_host() + origin,
                   "counts": d_counts.copy_to_host(), "offsets": d_offsets.copy_to_host(),
                   "slot_pairs": slots, "slot_toi": slot_toi, "origin": origin, "subset": subset}
    return DetectResult(candidates, candidates[hit], cand_toi[hit], timer.result(), method, device_name(), buffers)
