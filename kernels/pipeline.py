"""The host side of the particle pipeline: ``detect`` runs the stages in order.

    x0, x1 --bounds--> lo, hi --count--> counts --scan--> offsets, m --emit--> slots
    slots --host--> sorted candidates, pairs (toi <= 1) and their times of impact

Methods (``METHODS``), all with the same output:

===================  ==================================  ============================
method               count pass                          emit pass
===================  ==================================  ============================
``unbalanced``       thread i: all j > i                 paper's (one thread per slot)
``balanced``         paper's Algorithm 1                 paper's (one thread per slot)
``balanced-direct``  paper's Algorithm 1                 one thread per primitive
``balanced-tiled``   Algorithm 1, shared-memory tiles    direct, same tiles
``spatial-hash``     27 cells of a uniform grid (O(n))   direct, same cells
===================  ==================================  ============================

``hierarchy`` (``TOPOLOGY_METHODS``) also needs the cloth grid.  All methods
share the bounds computation, so they return identical sets.

For a GPU simulation loop, ``detect`` takes device arrays (float32, already on
the GPU) and with ``output="device"`` leaves its results there; a ``Workspace``
keeps the device buffers from one call to the next.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import cuda

from ._backend import barrier_friendly_simulator, device_name
from .bounds import TPB_BOUNDS, swept_sphere_bounds
from .count import TPB_COUNT, count_balanced, count_balanced_mapped, count_unbalanced
from .count_tiled import TPB_TILED, count_balanced_tiled, emit_balanced_tiled, tile_bytes
from .emit import (STATUS_MISMATCH, STATUS_OVERFLOW, STATUS_SIZE, TPB_EMIT, emit_direct, emit_direct_mapped,
                   emit_paper)
from .hierarchy import GridTree, colliding_set, gather_particles
from .inputs import (as_device_points, as_device_radii, as_index_pairs, as_points, as_radii, blocks_for,
                     centred_float32, check_same_shape, exclusion_csr, is_device_array)
from .scan import exclusive_scan
from .spatial_hash import (TPB_HASH, bounds_and_cell_size, bucket_table_size, count_grid, emit_grid, hash_cells,
                           scatter_to_buckets)
from .timing import StageTimer

METHODS: tuple[str, ...] = ("unbalanced", "balanced", "balanced-direct", "balanced-tiled", "spatial-hash")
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


@dataclass
class DeviceDetectResult:
    """What ``detect(..., output="device")`` leaves on the GPU: every candidate slot, unsorted.

    ``slots[s]`` is a candidate (i, j), i < j, and ``toi[s]`` its time of impact
    (``inf`` when the swept spheres do not meet: a box overlap only).  The set is
    the same as the host result's; the order depends on the method (and, for
    ``spatial-hash``, on the order of atomics), so sort before comparing.  With a
    ``Workspace`` the arrays live in it and the next call overwrites them.
    """

    slots: object  # (m, 2) int64 device array
    toi: object  # (m,) float32 device array
    m: int
    timings: dict = field(default_factory=dict)
    method: str = "balanced"
    device: str = ""

    def to_host(self) -> DetectResult:
        """Copy down and sort into the host contract (candidates, pairs, toi)."""
        slots = self.slots.copy_to_host() if self.m else np.zeros((0, 2), np.int64)
        slot_toi = self.toi.copy_to_host().astype(np.float64) if self.m else np.zeros(0)
        order = np.lexsort((slots[:, 1], slots[:, 0]))
        hit = slot_toi[order] <= 1.0
        return DetectResult(slots[order], slots[order][hit], slot_toi[order][hit], dict(self.timings), self.method,
                            self.device)


class Workspace:
    """Device buffers kept from one ``detect`` call to the next, as a simulation loop would.

    Without one every call allocates its buffers afresh (safe, slower).  With
    one, buffers only grow, and device results (``output="device"``) stay
    valid until the next call that uses the same workspace.
    """

    def __init__(self):
        self._buffers: dict[str, object] = {}
        self._views: dict[str, tuple] = {}
        self._radius_key = None

    def array(self, name: str, shape, dtype):
        shape = (int(shape),) if np.isscalar(shape) else tuple(int(s) for s in shape)
        size = max(1, int(np.prod(shape)))
        buf = self._buffers.get(name)
        if buf is None or buf.dtype != np.dtype(dtype) or buf.size < size:
            buf = self._buffers[name] = cuda.device_array(size, dtype)
        # a device-array view costs tens of microseconds of Python to make; a frame makes dozens,
        # so the same (buffer, shape) hands back the same view
        cached = self._views.get(name)  # the latest view of each buffer only, so the cache stays small
        if cached is None or cached[0] is not buf or cached[1] != shape:
            cached = self._views[name] = (buf, shape, buf[:size].reshape(shape) if len(shape) > 1 else buf[:size])
        return cached[2]

    def status(self):
        """The emit passes' flags (``kernels.emit``: mismatch, overflow, total) in mapped host memory, zeroed.

        The kernels write it across the bus and the host reads it after a sync without a copy call.
        Zeroing from the host is safe because every call ends synchronised.
        """
        buf = self._buffers.get("status")
        if buf is None:
            buf = self._buffers["status"] = cuda.mapped_array(STATUS_SIZE, np.int64)
        buf[:] = 0
        return buf

    def zeroed(self, name: str, size: int, dtype):
        """A buffer that the kernels keep at zero between calls (allocated zeroed once)."""
        buf = self._buffers.get(name)
        if buf is None or buf.size < size:
            buf = self._buffers[name] = cuda.to_device(np.zeros(size, dtype))
        return buf

    def radii(self, radius, n: int):
        """Device radii; a scalar radius is uploaded once per (R, n), not every frame."""
        key = (float(radius), n) if np.ndim(radius) == 0 else None
        if key is not None and key == self._radius_key:
            return self.array("radius", n, np.float32)
        r32 = np.ascontiguousarray(np.broadcast_to(radius, (n,)), dtype=np.float32)
        d_r = self.array("radius", n, np.float32)
        d_r.copy_to_device(r32)
        self._radius_key = key
        return d_r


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


def block_sizes(threads_per_block: int | None) -> dict[str, int]:
    """Each stage's block size: the module defaults, or ``threads_per_block`` for all (checked)."""
    if threads_per_block is not None and (int(threads_per_block) != threads_per_block or threads_per_block < 1
                                          or threads_per_block > 1024):
        raise ValueError(f"threads_per_block must be an integer in [1, 1024], got {threads_per_block!r}")
    return {k: int(threads_per_block or v) for k, v in
            (("bounds", TPB_BOUNDS), ("count", TPB_COUNT), ("emit", TPB_EMIT), ("tiled", TPB_TILED))}


def _empty_result(method: str, buffers: dict | None = None) -> DetectResult:
    return DetectResult(np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64), np.zeros(0, np.float64),
                        {}, method, device_name(), buffers or {})


def detect(x0, x1, radius, method: str = "balanced", exclude=None, *,
           threads_per_block: int | None = None, keep_buffers: bool = False, grid=None,
           leaf_size: int = 4, output: str = "host", workspace: Workspace | None = None,
           stage_timing: bool = True):
    """Particle self-collision detection over one linear step (Ji & Liu 2011).

    x0, x1: (n, 3) start and end positions, numpy (any real dtype; checked, centred
    and rounded to float32 here) or device arrays (float32, C-contiguous, used as
    they are: the caller keeps coordinates near the origin and finite);
    radius: sphere radius R (> 0), or one per particle as an (n,) array (spheres i and
    j then touch at R_i + R_j); with device inputs it may also be an (n,) float32 device array.
    exclude: optional (e, 2) index pairs never reported (springs, for example), or an
    ``ExclusionTable`` built once for many calls.
    threads_per_block overrides every stage's block size (results do not depend on it).
    keep_buffers=True adds each stage's device output to ``result.buffers`` (for lessons).
    method="hierarchy" culls with a quadtree over the cloth grid first (``kernels.hierarchy``):
    it needs grid=(nx, ny) with the particles row-major (index = iy * nx + ix); leaf_size is
    the side of the tree's leaf blocks (a power of two).
    output="host" returns a sorted ``DetectResult``; output="device" a ``DeviceDetectResult``
    whose arrays stay on the GPU.  workspace: reuse device buffers across calls.
    stage_timing=False records no per-stage events (``timings`` is then empty), for timing
    the whole call from outside.
    """
    if method not in METHODS + TOPOLOGY_METHODS:
        raise ValueError(f"method must be one of {METHODS + TOPOLOGY_METHODS}, got {method!r}")
    if output not in ("host", "device"):
        raise ValueError(f"output must be 'host' or 'device', got {output!r}")
    on_device = is_device_array(x0) or is_device_array(x1)
    if on_device:
        d_x0 = as_device_points("x0", x0)
        d_x1 = as_device_points("x1", x1)
        if d_x0.shape != d_x1.shape:
            raise ValueError(f"x0 and x1 must have the same shape, got {d_x0.shape} and {d_x1.shape}")
        n = d_x0.shape[0]
    else:
        x0 = as_points("x0", x0)
        x1 = as_points("x1", x1)
        check_same_shape("x0", x0, "x1", x1)
        n = x0.shape[0]
    device_radius = is_device_array(radius)
    if device_radius:
        if not on_device:
            raise ValueError("a device array radius needs device arrays x0 and x1 too")
        d_r = as_device_radii(radius, n)
    else:
        radius = as_radii(radius, n)
    if isinstance(exclude, ExclusionTable):
        if exclude.n != n:
            raise ValueError(f"exclude was prepared for {exclude.n} particles, got {n}")
        table = exclude
    else:
        table = None
        exclude = as_index_pairs("exclude", [] if exclude is None else exclude, max(n, 0))
    tpb = block_sizes(threads_per_block)
    tree = None
    if method == "hierarchy":
        if grid is None:
            raise ValueError("method 'hierarchy' needs the cloth's grid topology: pass grid=(nx, ny)")
        nx, ny = (int(g) for g in grid)
        if nx * ny != n:
            raise ValueError(f"grid {nx} x {ny} = {nx * ny} particles, but x0 has {n}")
        tree = GridTree(nx, ny, leaf_size)
    ws = workspace or Workspace()
    if n < 2:
        if output == "device":
            return DeviceDetectResult(ws.array("slots", (1, 2), np.int64)[:0], ws.array("toi", 1, np.float32)[:0],
                                      0, {}, method, device_name())
        return _empty_result(method)

    timer = StageTimer(enabled=stage_timing)
    timer.start()
    origin = np.zeros(3)
    if not on_device:
        origin, x0f, x1f = centred_float32(x0, x1)
        d_x0, d_x1 = ws.array("x0", (n, 3), np.float32), ws.array("x1", (n, 3), np.float32)
        d_x0.copy_to_device(x0f)
        d_x1.copy_to_device(x1f)
    if not device_radius:
        d_r = ws.radii(radius, n)
    table = table or ExclusionTable(exclude, n)
    d_off, d_nbr = table.d_off, table.d_nbr
    timer.mark("upload")

    d_lo = ws.array("lo", (n, 3), np.float32)
    d_hi = ws.array("hi", (n, 3), np.float32)
    hashed = None
    if method == "spatial-hash":
        hashed = _hash_frame(ws, d_x0, d_x1, d_r, d_lo, d_hi, tpb["count"], timer)
    else:
        swept_sphere_bounds[blocks_for(n, tpb["bounds"]), tpb["bounds"]](d_x0, d_x1, d_r, d_lo, d_hi)
        timer.mark("bounds")

    d_ids = None
    if tree is not None:
        # the balanced passes then run on the potentially colliding set only, compacted on the device;
        # the exclusion table keeps the cloth's numbering (the kernels map through d_ids)
        d_ids, n = colliding_set(tree, d_lo, d_hi, d_off, d_nbr, timer, workspace=ws)
        sub = [ws.array("sub_" + name, (max(n, 1), 3), np.float32) for name in ("x0", "x1", "lo", "hi")]
        sub.append(ws.array("sub_r", max(n, 1), np.float32))
        if n:
            gather_particles[blocks_for(n, tpb["count"]), tpb["count"]](d_ids, d_x0, d_x1, d_lo, d_hi, d_r, *sub)
        d_x0, d_x1, d_lo, d_hi, d_r = (a[:n] for a in sub)
        timer.mark("compact")
    frame = _Frame(d_x0, d_x1, d_r, d_lo, d_hi, d_off, d_nbr, d_ids, hashed,
                   ws.array("unused_pairs", (1, 2), np.int64), ws.array("unused_toi", 1, np.float32))
    d_counts = ws.array("counts", max(n, 1), np.int32)
    if n > 0:
        _count_pass(method, frame, n, tpb, d_counts)
    timer.mark("count")

    d_offsets = exclusive_scan(d_counts[:n] if n else d_counts[:0], n, workspace=ws)
    timer.mark("scan")
    m = int(d_offsets[n:n + 1].copy_to_host()[0])  # the one scalar the host must know
    timer.mark("read_total")

    d_pairs = ws.array("slots", (max(m, 1), 2), np.int64)
    d_toi = ws.array("toi", max(m, 1), np.float32)
    status = ws.status()
    if m > 0:
        _emit_pass(method, frame, n, m, tpb, d_offsets, d_pairs, d_toi, status)
    timer.mark("emit")

    if output == "device":
        cuda.synchronize()
        timer.mark("check")
        raise_on_bad_status(status, method)
        return DeviceDetectResult(d_pairs[:m], d_toi[:m], m, timer.result(), method, device_name())

    slots = d_pairs.copy_to_host()[:m]
    slot_toi = d_toi.copy_to_host()[:m].astype(np.float64)
    timer.mark("download")
    raise_on_bad_status(status, method)

    order = np.lexsort((slots[:, 1], slots[:, 0]))
    candidates = slots[order]
    cand_toi = slot_toi[order]
    hit = cand_toi <= 1.0
    timer.mark("host_sort")

    buffers = {}
    if keep_buffers:
        buffers = {"lo": d_lo.copy_to_host() + origin, "hi": d_hi.copy_to_host() + origin,
                   "counts": d_counts.copy_to_host()[:n], "offsets": d_offsets.copy_to_host(),
                   "slot_pairs": slots, "slot_toi": slot_toi, "origin": origin,
                   "subset": d_ids.copy_to_host()[:n] if d_ids is not None and n else
                   (np.zeros(0, np.int64) if d_ids is not None else None)}
    return DetectResult(candidates, candidates[hit], cand_toi[hit], timer.result(), method, device_name(), buffers)


@dataclass
class _Frame:
    """The device arrays every count and emit pass reads (after compaction, for ``hierarchy``)."""

    x0: object
    x1: object
    radius: object
    lo: object
    hi: object
    excl_off: object
    excl_nbr: object
    ids: object  # hierarchy: row k is particle ids[k]; None otherwise
    hashed: tuple | None  # spatial-hash: cells, bucket starts, sorted ids, sorted cells
    unused_pairs: object  # the count passes of the one-walk kernels take the emit pass's outputs, unwritten
    unused_toi: object


def _count_pass(method: str, f: _Frame, n: int, tpb: dict, d_counts, stream=0) -> None:
    """Pass 1 of ``method``: d_counts[i] = candidates that primitive i owns."""
    if method == "spatial-hash":
        count_grid[blocks_for(n, tpb["count"]), tpb["count"], stream](
            f.lo, f.hi, *f.hashed, f.excl_off, f.excl_nbr, f.x0, f.x1, f.radius, f.unused_pairs, f.unused_toi,
            d_counts)
    elif method == "hierarchy":
        count_balanced_mapped[blocks_for(n, tpb["count"]), tpb["count"], stream](
            f.lo, f.hi, f.ids, f.excl_off, f.excl_nbr, d_counts)
    elif method == "balanced-tiled":
        with barrier_friendly_simulator():
            count_balanced_tiled[blocks_for(n, tpb["tiled"]), tpb["tiled"], stream, tile_bytes(tpb["tiled"])](
                f.lo, f.hi, f.excl_off, f.excl_nbr, f.x0, f.x1, f.radius, f.unused_pairs, f.unused_toi, d_counts)
    else:
        count = count_unbalanced if method == "unbalanced" else count_balanced
        count[blocks_for(n, tpb["count"]), tpb["count"], stream](f.lo, f.hi, f.excl_off, f.excl_nbr, d_counts)


def _emit_pass(method: str, f: _Frame, n: int, m: int, tpb: dict, d_offsets, d_pairs, d_toi, status,
               stream=0) -> None:
    """Pass 2 of ``method``: every slot's pair and time of impact, flags in ``status`` (``kernels.emit``).

    m is only needed by the paper's emit (one thread per slot); the direct emits run one thread per primitive.
    """
    if method == "hierarchy":
        emit_direct_mapped[blocks_for(n, tpb["emit"]), tpb["emit"], stream](
            f.lo, f.hi, f.x0, f.x1, f.radius, f.ids, f.excl_off, f.excl_nbr, d_offsets, d_pairs, d_toi, status)
    elif method == "balanced-direct":
        emit_direct[blocks_for(n, tpb["emit"]), tpb["emit"], stream](
            f.lo, f.hi, f.x0, f.x1, f.radius, f.excl_off, f.excl_nbr, d_offsets, d_pairs, d_toi, status)
    elif method == "balanced-tiled":
        with barrier_friendly_simulator():
            emit_balanced_tiled[blocks_for(n, tpb["tiled"]), tpb["tiled"], stream, tile_bytes(tpb["tiled"])](
                f.lo, f.hi, f.excl_off, f.excl_nbr, f.x0, f.x1, f.radius, d_offsets, d_pairs, d_toi, status)
    elif method == "spatial-hash":
        emit_grid[blocks_for(n, tpb["emit"]), tpb["emit"], stream](
            f.lo, f.hi, *f.hashed, f.excl_off, f.excl_nbr, f.x0, f.x1, f.radius, d_offsets, d_pairs, d_toi,
            status)
    else:  # the paper's emit: one thread per slot
        emit_paper[blocks_for(m, tpb["emit"]), tpb["emit"], stream](
            f.lo, f.hi, f.x0, f.x1, f.radius, f.excl_off, f.excl_nbr, d_offsets, method != "unbalanced", d_pairs,
            d_toi, status)


def raise_on_bad_status(status, method: str) -> None:
    """Never return a result the emit pass flagged (call after a sync)."""
    if status[STATUS_MISMATCH]:
        raise RuntimeError(f"detect({method}): the emit pass found a different number of hits than the count pass "
                           "(a kernel bug or a device fault); results discarded")
    if status[STATUS_OVERFLOW]:
        raise RuntimeError(f"detect({method}): more candidate slots than the output holds; results discarded")


def _hash_frame(ws: Workspace, d_x0, d_x1, d_r, d_lo, d_hi, tpb: int, timer: StageTimer, stream=0):
    """Stages 1-4 of ``spatial-hash``: boxes and cell size, cells, bucket starts, the counting sort.

    Returns the arrays the count and emit passes take after lo, hi.
    """
    n = d_x0.shape[0]
    n_buckets = bucket_table_size(n)
    blocks = blocks_for(n, TPB_HASH)
    d_block_max = ws.array("block_max", blocks, np.float64)
    d_done = ws.zeroed("hash_done", 1, np.int32)
    d_cell_size = ws.array("cell_size", 1, np.float64)
    d_bucket_count = ws.array("bucket_count", n_buckets, np.int32)
    with barrier_friendly_simulator():
        bounds_and_cell_size[blocks, TPB_HASH, stream](d_x0, d_x1, d_r, d_lo, d_hi, d_block_max, d_done,
                                                       d_cell_size, d_bucket_count)
    timer.mark("bounds")
    d_cells = ws.array("cells", (n, 3), np.int32)
    d_bucket = ws.array("bucket", n, np.int32)
    d_rank = ws.array("rank", n, np.int32)
    hash_cells[blocks_for(n, tpb), tpb, stream](d_lo, d_hi, d_cell_size, d_cells, d_bucket, d_rank, d_bucket_count)
    timer.mark("hash")
    d_bucket_start = exclusive_scan(d_bucket_count, n_buckets, workspace=ws, name="bucket_start", stream=stream)
    timer.mark("bucket_scan")
    d_sorted_id = ws.array("sorted_id", n, np.int32)
    d_sorted_cells = ws.array("sorted_cells", (n, 3), np.int32)
    scatter_to_buckets[blocks_for(n, tpb), tpb, stream](d_bucket, d_rank, d_bucket_start, d_cells, d_sorted_id,
                                                       d_sorted_cells)
    timer.mark("scatter")
    return d_cells, d_bucket_start, d_sorted_id, d_sorted_cells
