"""``detect``: one frame of particle self-collision detection, through the one frame path.

    arrays --kernels.frame--> FrameInput --method.prepare--> boxes (+ structures)
           --method.count--> counts --scan--> offsets, m --method.emit--> slots (pair, toi)
           --status flags checked--> DetectResult (host, sorted) or DeviceDetectResult (left on the GPU)

Every method (``kernels.methods``: one file each) fills in the same three hooks, and
``launch_frame`` is the only code that calls them: ``detect`` calls it eagerly (reading m
before the emit, so the output is sized exactly), ``kernels.frame_graph.DetectGraph`` captures
the same call as a CUDA graph (with a capacity fixed ahead instead of m).

Methods (``kernels.methods``: ``METHODS``, and ``TOPOLOGY_METHODS``, which also need the cloth grid), all
with the same output:

.. BEGIN method table: generated from kernels/methods by ``python -m kernels.methods``; do not edit by hand

============================  ======================================  ==============================  ================
method                        count pass                              emit pass                       work
============================  ======================================  ==============================  ================
``unbalanced``                thread i tests every j > i (Fig. 3)     the paper's, one thread per     n(n-1)/2,
                                                                      slot                            unbalanced
``balanced``                  the paper's Algorithm 1 (Fig. 4)        the paper's (Algorithm 2), one  n(n-1)/2
                                                                      thread per slot
``balanced-direct``           Algorithm 1                             one thread per primitive        n(n-1)/2
                                                                      writes all its hits from its
                                                                      scan offset
``balanced-tiled``            Algorithm 1 with partner boxes staged   direct, same tiles              n(n-1)/2
                              in shared-memory tiles
``spatial-hash``              beyond the paper: 27 cells of a         direct, same cells, in the      O(n) on cloth
                              uniform grid (cell = largest box side   same launch as the count and
                              of the bulk), big boxes against all     its scan
``spatial-hash-layers``       the same walk split over three threads  direct, same slot ranges        O(n) on cloth
                              a particle, one per layer of cells      (three times the loads in
                                                                      flight)
``spatial-hash-rows``         the same walk split over nine threads   direct, same slot ranges (nine  O(n) on cloth
                              a particle, one per row of three cells  times the loads in flight)
                              (for small frames)
``spatial-hash-runs``         the uniform grid with each row of       direct, same runs, in the same  O(n) on cloth
                              three cells one run of buckets, over    launch as the count and its
                              half the neighbourhood: 5 ranges        scan
                              instead of 27 buckets
``spatial-hash-runs-layers``  the row-run walk split over three       direct, same slot ranges        O(n) on cloth
                              threads a particle (rows 0-1, 2-3 and   (three times the loads in
                              4 of the five)                          flight)
``hierarchy``                 quadtree culling over the cloth grid    direct                          needs ``grid=``
                              (Fig. 5), then Algorithm 1 on the
                              flagged set
============================  ======================================  ==============================  ================

.. END method table

``method="auto"`` is no method of the table but a chooser in front of it (``kernels.auto.choose_method``): it
picks one of them from n and the last frame's density, with thresholds read off the recorded GPU timings.

All methods share the bounds computation, so they return identical sets.

Precision: the kernels compute in float32 and round every comparison outward by its own error
bound (``kernels.precision``), so no method misses a pair that float64 finds; ``result.origin``
records what was subtracted from host coordinates before rounding.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .auto import FrameStats, check_name, resolve
from .backend import device_name
from .frame import frame_input
from .hierarchy import check_leaf_size, grid_shape
from .memory import require_frame_memory, require_memory
from .methods import GRAPH_METHODS, METHODS, TOPOLOGY_METHODS, Frame, Method, block_defaults, get  # noqa: F401
from .scan import exclusive_scan
from .status import STATUS_TOTAL, grown_capacity, overflowed, raise_on_bad_status
from .timing import StageTimer
from .workspace import ExclusionTable, Workspace  # noqa: F401  (re-exported)


@dataclass
class DetectResult:
    """What ``detect`` found.  Index pairs are (i, j) with i < j, sorted, unique."""

    candidates: np.ndarray  # (c, 2) int64: swept AABBs overlap (closed, rounded outward), after exclusion
    pairs: np.ndarray  # (m, 2) int64: swept spheres come within R_i + R_j (+ the float32 pad) for some t in [0, 1]
    toi: np.ndarray  # (m,) float64: first contact time of each row of pairs (never later than float64's)
    timings: dict = field(default_factory=dict)  # per-stage milliseconds
    method: str = "balanced"
    device: str = ""
    buffers: dict = field(default_factory=dict)  # stage buffers, if keep_buffers=True
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  # subtracted from host inputs before rounding


class DeviceDetectResult:
    """What ``detect(..., output="device")`` leaves on the GPU: every candidate slot, unsorted.

    ``slots[s]`` is a candidate (i, j), i < j, and ``toi[s]`` its time of impact
    (``inf`` when the swept spheres do not meet: a box overlap only).  The set is
    the same as the host result's; the order depends on the method (and, for
    ``spatial-hash``, on the order of atomics), so sort before comparing.  With a
    ``Workspace`` the arrays live in it and the next call overwrites them.

    ``all_slots`` / ``all_toi`` are the whole output buffers (their first m rows hold the result);
    ``slots`` and ``toi`` are those rows as views, made on first use: a simulation loop that hands the
    buffers and m to its next kernel never pays for the views (tens of microseconds of Python each).
    """

    def __init__(self, all_slots, all_toi, m: int, timings=None, method: str = "balanced", device: str = "",
                 origin=None):
        self.all_slots, self.all_toi, self.m = all_slots, all_toi, int(m)
        self.timings = timings or {}
        self.method, self.device = method, device
        self.origin = np.zeros(3) if origin is None else origin
        self._views = None

    def _view(self):
        if self._views is None:
            self._views = (self.all_slots[:self.m], self.all_toi[:self.m])
        return self._views

    @property
    def slots(self):
        """(m, 2) int64 device array of the candidate slots."""
        return self._view()[0]

    @property
    def toi(self):
        """(m,) float32 device array of their times of impact."""
        return self._view()[1]

    def to_host(self) -> DetectResult:
        """Copy down and sort into the host contract (candidates, pairs, toi)."""
        slots = self.slots.copy_to_host() if self.m else np.zeros((0, 2), np.int64)
        slot_toi = self.toi.copy_to_host().astype(np.float64) if self.m else np.zeros(0)
        return sorted_result(slots, slot_toi, dict(self.timings), self.method, self.device, self.origin)


def sorted_result(slots, slot_toi, timings, method, device, origin, buffers=None) -> DetectResult:
    """The host contract from raw slots: candidates sorted, pairs those with a time of impact in [0, 1]."""
    order = np.lexsort((slots[:, 1], slots[:, 0]))
    candidates, cand_toi = slots[order], slot_toi[order]
    hit = cand_toi <= 1.0
    return DetectResult(candidates, candidates[hit], cand_toi[hit], timings, method, device, buffers or {}, origin)


def block_sizes(threads_per_block: int | None, method: Method | None = None) -> dict[str, int]:
    """Each stage's block size: ``method``'s keys (``Method.block_sizes``; without a method, every registered
    method's) with their defaults, or ``threads_per_block`` for all (checked)."""
    if threads_per_block is not None and (isinstance(threads_per_block, bool) or int(threads_per_block) !=
                                          threads_per_block or not 1 <= threads_per_block <= 1024):
        raise ValueError(f"threads_per_block must be an integer in [1, 1024], got {threads_per_block!r}")
    defaults = block_defaults() if method is None else method.block_sizes
    return {k: int(threads_per_block or v) for k, v in defaults.items()}


@dataclass
class Launched:
    """What ``launch_frame`` leaves on the device (and m, if it was read)."""

    counts: object
    offsets: object
    pairs: object
    toi: object
    m: int | None


MIN_CAPACITY = 1024  # output slots a frame of fixed capacity starts with, at least (grown on overflow)


def output(ws, capacity: int):
    """The frame's output slots (pairs, toi) for ``capacity`` slots, from the workspace."""
    return ws.array("slots", (max(capacity, 1), 2), np.int64), ws.array("toi", max(capacity, 1), np.float32)


def launch_frame(method, frame: Frame, capacity: int | None = None) -> Launched:
    """The frame's stages, in order, on ``frame.stream``: the one place the method hooks are called.

    capacity=None: read m after the scan and size the output to it (only for methods whose emit needs m).
    An integer: output slots fixed ahead and nothing read back (eager frames of every other method, and
    captured graphs): the emit flags an overflow and writes m into the status buffer.
    """
    ws, timer = frame.ws, frame.timer
    if capacity is None and not method.emit_needs_m:
        raise ValueError(f"method {method.name!r} writes into an output of fixed capacity: pass one")
    method.prepare(frame)
    n = frame.n
    counts = ws.array("counts", max(n, 1), np.int32)
    if method.fused:
        offsets = ws.array("offsets", n + 1, np.int64)
        pairs, toi = output(ws, capacity)
        method.count_scan_emit(frame, counts, offsets, pairs, toi)
        timer.mark("walk")
        return Launched(counts, offsets, pairs, toi, None)
    if n:
        method.count(frame, counts)
    timer.mark("count")
    offsets = exclusive_scan(counts[:n] if n else counts[:0], n, workspace=ws, stream=frame.stream)
    timer.mark("scan")
    m = None
    if capacity is None:
        m = int(offsets[n:n + 1].copy_to_host()[0])  # the one scalar the host must know
        capacity = m
        timer.mark("read_total")
    pairs, toi = output(ws, capacity)
    if n:
        method.emit(frame, offsets, m, pairs, toi)
    timer.mark("emit")
    return Launched(counts, offsets, pairs, toi, m)


def launch_detection(method, x0, x1, radius, table: ExclusionTable, status, ws: Workspace, tpb: dict, stream,
                     capacity: int) -> Launched:
    """One frame over device arrays that already came through the input boundary (``kernels.frame``), launched on
    ``stream`` into an output of fixed ``capacity``, nothing read back: what a captured graph records.
    ``DetectGraph`` and the cloth step (``validation.sim.cloth``) both detect this way.  ``method``: a name of
    ``GRAPH_METHODS`` or its ``Method``; ``tpb``: ``block_sizes(...)``; ``status``: the frame's flags."""
    chosen = get(method) if isinstance(method, str) else method
    frame = Frame(x0.shape[0], x0, x1, radius, table.d_off, table.d_nbr, status, ws, tpb, stream=stream)
    return launch_frame(chosen, frame, capacity=capacity)


def run_eager(method, build_frame, ws, table=None) -> tuple[Launched, int, Frame]:
    """One eager frame to completion: (what it launched, m, the frame).  Methods that write into a fixed
    capacity get the workspace's (``ws.capacity``), grown and rerun when a frame overflows it (with ``table``, the
    frame's ``ExclusionTable``, the grown output is checked first: ``kernels.memory.require_frame_memory``).  The
    frame's ``FrameStats`` (n, m) is left in ``ws.frame_stats`` for the next frame's ``method="auto"``."""
    from numba import cuda

    if method.emit_needs_m:
        frame = build_frame()
        out = launch_frame(method, frame, None)
        cuda.synchronize()
        ws.frame_stats = FrameStats(frame.n, out.m)
        return out, out.m, frame
    while True:
        frame = build_frame()
        capacity = ws.capacity or max(MIN_CAPACITY, 2 * frame.n)
        out = launch_frame(method, frame, capacity)
        cuda.synchronize()
        status = frame.status
        if not overflowed(status):
            ws.capacity = capacity
            ws.frame_stats = FrameStats(frame.n, int(status[STATUS_TOTAL]))
            return out, int(status[STATUS_TOTAL]), frame
        ws.capacity = grown_capacity(int(status[STATUS_TOTAL]), capacity)  # this frame again
        if table is not None:  # a clear error before the regrown output, not the driver's
            require_frame_memory(frame.n, ws.capacity, method, ws, table, what="detect")


def detect(x0, x1, radius, method: str = "balanced", exclude=None, *,
           threads_per_block: int | None = None, keep_buffers: bool = False, grid=None,
           leaf_size: int = 4, output: str = "host", workspace: Workspace | None = None,
           stage_timing: bool = True, origin=None):
    """Particle self-collision detection over one linear step (Ji & Liu 2011).

    x0, x1: (n, 3) start and end positions, numpy (any real dtype; checked, centred on a robust
    centre and rounded to float32 here) or device arrays (float32, C-contiguous, used as given and
    checked on the device: a NaN, a bad radius or an overflow raises ValueError after the frame);
    radius: sphere radius R (> 0), or one per particle as an (n,) array (spheres i and
    j then touch at R_i + R_j); with device inputs it may also be an (n,) float32 device array.
    exclude: optional (e, 2) index pairs never reported (springs, for example), or an
    ``ExclusionTable`` built once for many calls.
    threads_per_block overrides every stage's block size (results do not depend on it).
    keep_buffers=True adds each stage's device output to ``result.buffers`` (for lessons), and the method's
    own (``Method.debug_buffers``).
    method="auto" runs the method ``kernels.auto.choose_method`` picks from n (thresholds from the recorded GPU
    timings; ``workspace``'s last frame gives its density) and returns exactly that method's result, under its
    name (``result.method``).
    method="hierarchy" culls with a quadtree over the cloth grid first (``kernels.hierarchy``):
    it needs grid=(nx, ny) with the particles row-major (index = iy * nx + ix); leaf_size is
    the side of the tree's leaf blocks (a power of two).
    output="host" returns a sorted ``DetectResult``; output="device" a ``DeviceDetectResult``
    whose arrays stay on the GPU.  workspace: reuse device buffers across calls.
    stage_timing=False records no per-stage events (``timings`` is then empty), for timing
    the whole call from outside.  origin: the point subtracted from host inputs before rounding
    (default: this frame's robust centre, ``kernels.frame``).
    """
    check_name(method)  # a registered method or "auto"
    if output not in ("host", "device"):
        raise ValueError(f"output must be 'host' or 'device', got {output!r}")
    block_sizes(threads_per_block)  # checked before any work, whichever method runs
    leaf_size = check_leaf_size(leaf_size)
    ws = workspace or Workspace()
    timer = StageTimer(enabled=stage_timing)
    timer.start()
    inp = frame_input(x0, x1, radius, exclude, ws, origin=origin)
    method = resolve(method, inp.n, ws.frame_stats)  # "auto": chosen from n and the workspace's last frame
    chosen = get(method)
    tpb = block_sizes(threads_per_block, chosen)
    require_memory(inp, chosen, ws)  # kernels.memory: a clear error before a frame the device cannot hold
    shape = grid_shape(grid, inp.n) if chosen.needs_grid else None
    timer.mark("upload")
    if inp.n < 2:
        if output == "device":
            return DeviceDetectResult(ws.array("slots", (1, 2), np.int64), ws.array("toi", 1, np.float32), 0, {},
                                      method, device_name(), inp.origin)
        return DetectResult(np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64), np.zeros(0), {}, method,
                            device_name(), origin=inp.origin)

    def build_frame():
        return Frame(inp.n, inp.x0, inp.x1, inp.radius, inp.table.d_off, inp.table.d_nbr, ws.status(), ws, tpb,
                     timer=timer, grid=shape, leaf_size=leaf_size)

    out, m, frame = run_eager(chosen, build_frame, ws, inp.table)
    status = frame.status
    if output == "device":
        timer.mark("check")
        raise_on_bad_status(status, method)
        return DeviceDetectResult(out.pairs, out.toi, m, timer.result(), method, device_name(), inp.origin)

    raise_on_bad_status(status, method)
    slots = out.pairs[:m].copy_to_host() if m else np.zeros((0, 2), np.int64)
    slot_toi = out.toi[:m].copy_to_host().astype(np.float64) if m else np.zeros(0)
    timer.mark("download")
    buffers = None
    if keep_buffers:
        n = frame.n
        buffers = {"lo": frame.lo.copy_to_host() + inp.origin, "hi": frame.hi.copy_to_host() + inp.origin,
                   "lo_f32": frame.lo.copy_to_host(), "hi_f32": frame.hi.copy_to_host(),
                   "counts": out.counts.copy_to_host()[:n], "offsets": out.offsets.copy_to_host(),
                   "slot_pairs": slots, "slot_toi": slot_toi, "origin": inp.origin,
                   "subset": (frame.ids.copy_to_host()[:n] if n else np.zeros(0, np.int64))
                   if frame.ids is not None else None}
        buffers.update(chosen.debug_buffers(frame))  # the method's own (the spatial hashes': cell size, big boxes)
    result = sorted_result(slots, slot_toi, {}, method, device_name(), inp.origin, buffers)
    timer.mark("host_sort")
    result.timings = timer.result()
    return result
