"""A whole detection frame as one CUDA graph: the cure for launch overhead at small n.

``detect`` issues each stage from Python: ten to fifteen kernel launches, a few
small copies, and one read of the total m in the middle (to size the output)
before the emit pass can start.  Each launch through Numba costs host time
(argument marshalling, then the driver call): on the H100 run of 2026-12-13 a
stage that does a few microseconds of GPU work took 0.15-0.3 ms, and a 24K
frame cost 2.6-2.9 ms that way however little there was to find.

Napkin math for a 24K frame of the spatial hash: it reads and writes about
24K x (24 + 24 + 12 + 12 + 8) bytes in its O(n) stages, about 2 MB, which an
H100 moves in about 1 us; its walks do about 24K x 27 cell lookups.  The GPU
work is tens of microseconds; the rest is host.

Measured (NVIDIA H200, 2026-12-13, ``figures/bench.json``; the graph was
captured through cuda.core's GraphBuilder): a 24K curtain frame of the spatial
hash takes 0.341 ms with ``run()`` (its sync and the read of m included)
against 2.00 ms launched eagerly, 5.9x; replayed back to back it costs 0.191 ms
of GPU time.  At 1M, 3.44 ms against 5.08 ms.  So at 24K the host's share fell
from 1.8 ms to 0.15 ms, and what is left is mostly the GPU's: 0.19 ms, several
times the napkin math, spread over the frame's thirteen small kernels (each a
few microseconds of launch latency and tail even inside a graph; the two
multi-block scans take eight of them).  Fusing stages is the next step.  ``balanced-tiled``
gains nothing from a graph on sparse frames: its direct emit re-walks all pairs
whatever m is, where ``detect`` skips the emit when m = 0 (24K curtain: 3.21 ms
captured against 2.25 ms eager).

``DetectGraph`` removes the host from the loop:

1. the output is sized *before* the frame (``capacity`` slots, grown when a
   frame needs more), so no stage waits for the host to read m;
2. the emit pass writes m and two flags (overflow, mismatch) into a tiny
   buffer in mapped host memory (``kernels.emit``), read after one sync
   without a copy call;
3. the first ``run`` launches every stage eagerly (compiling them and touching
   every buffer), then records the same launches into a CUDA graph (stream
   capture through ``cuda.core``'s ``GraphBuilder``, which Numba launches
   into, or, where that fails, the driver's ``cuStreamBeginCapture`` on the
   frame's own stream; ``capture_api`` says which); every later ``run``
   replays the graph: one launch call for the whole frame.

A frame that overflows the capacity is not returned: the capacity grows to
fit m, the graph is captured again and the frame rerun (the inputs are still
in the graph's own buffers).  The results are the same set as ``detect``'s
(``tests/test_frame_graph.py``), on the same device buffers contract as
``detect(..., output="device")``.

Inputs live in the graph's own buffers, because a graph replays fixed
pointers: a simulation loop writes its positions into ``graph.x0`` and
``graph.x1`` (or passes arrays to ``run``, which copies them in).

Only methods whose emit pass runs one thread per primitive can be captured
(``GRAPH_METHODS``): the paper's emit needs m threads, a launch size only the
host can choose, and ``hierarchy`` sizes its launches by the culled set.

In the CUDA simulator there are no graphs: ``run`` launches the same stages
eagerly (``why_eager`` says so), so the tests check everything but the
capture itself, which ``tests/test_frame_graph.py`` checks on a GPU.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

from ._backend import IS_SIMULATOR, device_name
from .bounds import swept_sphere_bounds
from .emit import STATUS_OVERFLOW, STATUS_TOTAL
from .inputs import as_device_points, as_device_radii, as_points, as_radii, blocks_for, is_device_array
from .pipeline import (DeviceDetectResult, ExclusionTable, Workspace, _count_pass, _emit_pass, _Frame, _hash_frame,
                       block_sizes, raise_on_bad_status)
from .scan import exclusive_scan
from .timing import StageTimer

GRAPH_METHODS: tuple[str, ...] = ("balanced-direct", "balanced-tiled", "spatial-hash")
MIN_CAPACITY = 1024


def _graph_api():
    """cuda.core's (Device, StreamOptions), or None and the reason they cannot be used."""
    if IS_SIMULATOR:
        return None, "the CUDA simulator has no graphs"
    try:
        from cuda.core import Device, StreamOptions
    except ImportError as exc:  # older cuda-python: the experimental namespace
        try:
            from cuda.core.experimental import Device, StreamOptions
        except ImportError:
            return None, f"cuda.core is not importable ({exc})"
    if not hasattr(Device, "create_graph_builder"):
        return None, "this cuda.core has no GraphBuilder"
    return (Device, StreamOptions), ""


class _DriverGraph:
    """A graph captured from a stream with the driver API (cuda.bindings), replayed with ``launch(stream)``."""

    def __init__(self, exec_handle, graph_handle):
        self._exec, self._graph = exec_handle, graph_handle

    @staticmethod
    def _check(result):
        from cuda.bindings import driver
        err, *rest = result
        if err != driver.CUresult.CUDA_SUCCESS:
            raise RuntimeError(f"CUDA driver error {err.name}")
        return rest[0] if rest else None

    @classmethod
    def capture(cls, core_stream, launch_frame) -> "_DriverGraph":
        from cuda.bindings import driver
        handle = driver.CUstream(int(core_stream.handle))
        # relaxed: Numba may query the context while the stream records, which global mode would forbid
        cls._check(driver.cuStreamBeginCapture(handle, driver.CUstreamCaptureMode.CU_STREAM_CAPTURE_MODE_RELAXED))
        try:
            launch_frame()
        finally:
            graph = cls._check(driver.cuStreamEndCapture(handle))
        return cls(cls._check(driver.cuGraphInstantiate(graph, 0)), graph)

    def launch(self, core_stream) -> None:
        from cuda.bindings import driver
        self._check(driver.cuGraphLaunch(self._exec, driver.CUstream(int(core_stream.handle))))

    def __del__(self):
        try:
            from cuda.bindings import driver
            driver.cuGraphExecDestroy(self._exec)
            driver.cuGraphDestroy(self._graph)
        except Exception:  # interpreter shutdown: the context is going anyway
            pass


class DetectGraph:
    """``detect`` for a fixed particle count, captured once and replayed each frame.

    n: particles; radius: scalar R or (n,) radii (numpy or float32 device array);
    method: one of ``GRAPH_METHODS``; exclude: index pairs or an ``ExclusionTable``;
    capacity: output slots to reserve at first (grown as needed; default max(1024, 2n));
    use_graph=False launches eagerly every frame (for comparison).
    """

    def __init__(self, n: int, radius, method: str = "spatial-hash", exclude=None, *, capacity: int | None = None,
                 threads_per_block: int | None = None, use_graph: bool = True):
        if method not in GRAPH_METHODS:
            raise ValueError(f"DetectGraph captures only {GRAPH_METHODS} (their emit runs one thread per primitive); "
                             f"got {method!r}: use kernels.detect for it")
        if int(n) != n or n < 2:
            raise ValueError(f"n must be an integer >= 2, got {n!r}")
        if capacity is not None and (int(capacity) != capacity or capacity < 1):
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        self.tpb = block_sizes(threads_per_block)
        self.n = n = int(n)
        self.method = method
        self.table = exclude if isinstance(exclude, ExclusionTable) else ExclusionTable(
            [] if exclude is None else exclude, n)
        if self.table.n != n:
            raise ValueError(f"exclude was prepared for {self.table.n} particles, got {n}")
        self.ws = Workspace()
        if is_device_array(radius):
            self.d_r = as_device_radii(radius, n)
        else:
            self.d_r = self.ws.radii(as_radii(radius, n), n)
        self.x0 = self.ws.array("x0", (n, 3), np.float32)
        self.x1 = self.ws.array("x1", (n, 3), np.float32)
        self.capacity = int(capacity or max(MIN_CAPACITY, 2 * n))
        self._device_api, self.why_eager = _graph_api() if use_graph else (None, "use_graph=False")
        self._graph = None
        self.captures = 0  # how many times the frame was captured (1, plus one per capacity growth)
        self.capture_api = None  # which of the two capture routes worked (see _capture)
        self._stream = cuda.stream() if IS_SIMULATOR or self._device_api is None else None
        self._core_stream = None
        if self._device_api is not None:
            device_type, stream_options = self._device_api
            dev = device_type(cuda.get_current_device().id)
            dev.set_current()
            self._dev = dev
            # a blocking stream: it waits for work queued before it on the default stream (a simulation
            # step that wrote the positions there), as every Numba launch without a stream does
            self._core_stream = dev.create_stream(options=stream_options(nonblocking=False))
            self._stream = cuda.external_stream(int(self._core_stream.handle))

    @property
    def stream(self):
        """The (Numba) stream every frame runs on: record timing events on it."""
        return self._stream

    @property
    def uses_graph(self) -> bool:
        """Whether frames are replayed from a captured graph (after the first ``run``)."""
        return self._graph is not None

    # --- the frame, as launches only: no allocation after the first call, no host read -----------

    def _launch_frame(self, stream) -> None:
        n, ws, tpb, method = self.n, self.ws, self.tpb, self.method
        off = StageTimer(enabled=False)
        d_lo = ws.array("lo", (n, 3), np.float32)
        d_hi = ws.array("hi", (n, 3), np.float32)
        hashed = None
        if method == "spatial-hash":
            hashed = _hash_frame(ws, self.x0, self.x1, self.d_r, d_lo, d_hi, tpb["count"], off, stream=stream)
        else:
            swept_sphere_bounds[blocks_for(n, tpb["bounds"]), tpb["bounds"], stream](self.x0, self.x1, self.d_r,
                                                                                     d_lo, d_hi)
        frame = _Frame(self.x0, self.x1, self.d_r, d_lo, d_hi, self.table.d_off, self.table.d_nbr, None, hashed,
                       ws.array("unused_pairs", (1, 2), np.int64), ws.array("unused_toi", 1, np.float32))
        d_counts = ws.array("counts", n, np.int32)
        _count_pass(method, frame, n, tpb, d_counts, stream=stream)
        d_offsets = exclusive_scan(d_counts, n, workspace=ws, stream=stream)
        self._slots = ws.array("slots", (self.capacity, 2), np.int64)
        self._toi = ws.array("toi", self.capacity, np.float32)
        _emit_pass(method, frame, n, 0, tpb, d_offsets, self._slots, self._toi, self._status, stream=stream)

    def _capture(self) -> None:
        """Record the frame's launches into a graph: through cuda.core's GraphBuilder, or, if this cuda.core or
        Numba cannot launch into a builder, by driver stream capture on the frame's own stream."""
        errors = []
        for api, capture in (("cuda.core GraphBuilder", self._capture_with_builder),
                             ("driver stream capture", self._capture_with_driver)):
            try:
                self._graph = capture()
            except Exception as exc:
                errors.append(f"{api}: {type(exc).__name__}: {exc}"[:200])
                continue
            self.capture_api = api
            self.captures += 1
            return
        raise RuntimeError("; ".join(errors))

    def _capture_with_builder(self):
        builder = self._dev.create_graph_builder()
        builder.begin_building("relaxed")
        try:
            self._launch_frame(builder)
        finally:
            built = builder.end_building()
        graph = built.complete()
        graph.upload(self._core_stream)
        return graph

    def _capture_with_driver(self):
        return _DriverGraph.capture(self._core_stream, lambda: self._launch_frame(self._stream))

    def _replay(self) -> None:
        self._status = self.ws.status()
        if self._graph is not None:
            self._graph.launch(self._core_stream)
        else:
            self._launch_frame(self._stream)
        self._stream.synchronize()

    # --- the public step -------------------------------------------------------------------------

    def run(self, x0=None, x1=None) -> DeviceDetectResult:
        """Detect on the current contents of ``x0``/``x1`` (or copy the given arrays in first).

        Returns a ``DeviceDetectResult`` whose arrays live in this object (the next run overwrites them).
        """
        for name, src, dst in (("x0", x0, self.x0), ("x1", x1, self.x1)):
            if src is None:
                continue
            if is_device_array(src):
                src = as_device_points(name, src)
            else:
                src = np.ascontiguousarray(as_points(name, src), dtype=np.float32)
            if src.shape != (self.n, 3):
                raise ValueError(f"{name} must have shape ({self.n}, 3), got {src.shape}")
            dst.copy_to_device(src, stream=self._stream)
        self._replay()
        if self._status[STATUS_OVERFLOW]:
            # not returned: grow to fit this frame with room to spare and rerun it eagerly (which allocates
            # the bigger output outside any capture); the graph is captured again below
            m = int(self._status[STATUS_TOTAL])
            self.capacity = max(m + m // 4, 2 * self.capacity)
            self._graph = None
            self._replay()
        if self._graph is None and self._device_api is not None:
            try:
                self._capture()
            except Exception as exc:  # keep working eagerly, and say why
                self._device_api, self._graph = None, None
                self.why_eager = f"capture failed: {type(exc).__name__}: {exc}"[:300]
        m = int(self._status[STATUS_TOTAL])
        raise_on_bad_status(self._status, self.method)
        return DeviceDetectResult(self._slots[:m], self._toi[:m], m, {}, self.method, device_name())
