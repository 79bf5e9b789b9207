"""A whole detection frame as one CUDA graph: the cure for launch overhead at small n.

``detect`` issues each stage from Python: ten to fifteen kernel launches, a few
small copies, and one read of the total m in the middle (to size the output)
before the emit pass can start.  Each launch through Numba costs host time
(argument marshalling, then the driver call: tens to a hundred microseconds,
``figures/PERF_NOTES.md`` has the measurements), whatever the GPU work.

Napkin math for a 24K frame of the spatial hash: it reads and writes about
24K x (24 + 24 + 12 + 12 + 8) bytes in its O(n) stages, about 2 MB, which an
H100 moves in about 1 us; its walks do about 24K x 27 cell lookups.  The GPU
work is tens of microseconds; inside a graph each kernel still costs a few
microseconds of latency, so the frame's floor is its number of kernels times
that, and the rest of an eager frame is host.

``DetectGraph`` removes the host from the loop:

1. the output is sized *before* the frame (``capacity`` slots, grown when a
   frame needs more), so no stage waits for the host to read m;
2. the emit pass writes m and the flags (overflow, mismatch, bad input: see
   ``kernels.status``) into a tiny buffer in mapped host memory, read after
   one sync without a copy call;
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
``graph.x1`` (or passes arrays to ``run``, which loads them through the same
input boundary as ``detect``: checked, centred on an origin kept from frame to
frame, rounded once).  The frame itself is ``kernels.detect.launch_frame``, the
same function ``detect`` runs, with a capacity instead of m.

``method="auto"`` (``kernels.auto``) picks one of ``GRAPH_METHODS`` before each frame from n and the last
frame's candidates per particle (``ws.frame_stats``); when the pick changes (a flat sheet that folds), the graph
is dropped and recorded again after the next frame, which runs the new method, as after an overflow.

Only methods whose launch sizes depend on n alone can be captured
(``GRAPH_METHODS``, from each method's ``graphable``): the paper's emit needs m
threads, a launch size only the host can choose, and ``hierarchy`` sizes its
launches by the culled set.

In the CUDA simulator there are no graphs: ``run`` launches the same stages
eagerly (``why_eager`` says so), so the tests check everything but the
capture itself, which ``tests/test_frame_graph.py`` checks on a GPU.
"""

from __future__ import annotations

import numpy as np

from .auto import AUTO, FrameStats, check_name, choose_method
from .backend import device_name
from .detect import MIN_CAPACITY, DeviceDetectResult, block_sizes, launch_detection
from .frame import OriginTracker, frame_points, frame_radius
from .memory import require_frame_memory
from .methods import GRAPH_METHODS, get
from .capture import Captured
from .status import STATUS_TOTAL, grown_capacity, host_view, overflowed, raise_on_bad_status
from .workspace import ExclusionTable, Workspace


class DetectGraph:
    """``detect`` for a fixed particle count, captured once and replayed each frame.

    n: particles; radius: scalar R or (n,) radii (numpy or float32 device array);
    method: one of ``GRAPH_METHODS``, or "auto" (``kernels.auto``: chosen before each frame from n and the last
    frame's density, kept in ``ws.frame_stats``; ``chosen`` names it, and a frame whose choice differs from the
    last one's records the graph again, as a grown capacity does); exclude: index pairs or an ``ExclusionTable``;
    capacity: output slots to reserve at first (grown as needed; default max(1024, 2n));
    use_graph=False launches eagerly every frame (for comparison).

    Host arrays given to ``run`` go through the same input boundary as ``detect``'s (checked,
    centred, rounded once): the origin is kept from frame to frame while the bulk stays near it
    (``kernels.frame.OriginTracker``), and each result carries the origin it used.  Device arrays
    written into ``x0``/``x1`` are used as given and checked on the device.
    """

    def __init__(self, n: int, radius, method: str = "spatial-hash", exclude=None, *, capacity: int | None = None,
                 threads_per_block: int | None = None, use_graph: bool = True):
        if check_name(method) != AUTO and not get(method).graphable:
            raise ValueError(f"DetectGraph captures only {GRAPH_METHODS} (their launch sizes depend on n alone) or "
                             f"{AUTO!r}; got {method!r}: use kernels.detect for it")
        if isinstance(n, bool) or int(n) != n or n < 2:
            raise ValueError(f"n must be an integer >= 2, got {n!r}")
        if capacity is not None and (isinstance(capacity, bool) or int(capacity) != capacity or capacity < 1):
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        block_sizes(threads_per_block)  # checked here, whichever method runs
        self.n = n = int(n)
        self.method = method  # as asked for: a method's name or "auto"
        self._threads_per_block = threads_per_block
        self.chosen = None  # the method the frames run (set by _choose, again before each frame under "auto")
        self.table = ExclusionTable.of(exclude, n)
        self.ws = Workspace()
        self.capacity = int(capacity or max(MIN_CAPACITY, 2 * n))
        first = method if method != AUTO else choose_method(n, None, graph=True)
        self._require_memory(first, "DetectGraph")  # before its buffers: kernels.memory's clear error
        self.d_r = frame_radius(radius, n, self.ws, on_device=True)
        self.x0 = self.ws.array("x0", (n, 3), np.float32)
        self.x1 = self.ws.array("x1", (n, 3), np.float32)
        self.origin = np.zeros(3)  # of the coordinates now in x0 / x1
        self._origins = OriginTracker()
        self._status = self.ws.status()  # mapped host memory: its pointer is what the graph records
        self._flags = host_view(self._status)  # the same memory, read as numpy
        self.captured = Captured(self._launch_frame, use_graph=use_graph)
        self._device_name = device_name()  # asked once: a frame's result carries it
        self._choose()

    def _choose(self) -> None:
        """Set the method the next frame runs: the one asked for, or under "auto" ``choose_method``'s pick for n and
        the last frame's stats; a pick that differs from the recorded graph's drops the graph (recorded again after
        the next frame, as for a grown capacity)."""
        name = self.method if self.method != AUTO else choose_method(self.n, self.ws.frame_stats, graph=True)
        if name == self.chosen:
            return
        if self.chosen is not None:  # another method's buffers: checked as at construction
            self._require_memory(name, "DetectGraph.run")
        self._method = get(name)
        self.tpb = block_sizes(self._threads_per_block, self._method)
        if self.chosen is not None:
            self.captured.invalidate()
        self.chosen = name

    def _require_memory(self, method: str, what: str, capacity: int | None = None) -> None:
        """``kernels.memory.require_frame_memory`` for a frame of this graph's n and ``capacity`` (default: its
        own) by ``method``."""
        require_frame_memory(self.n, capacity or self.capacity, method, self.ws, self.table, what=what)

    @property
    def stream(self):
        """The (Numba) stream every frame runs on: record timing events on it."""
        return self.captured.stream

    @property
    def uses_graph(self) -> bool:
        """Whether frames are replayed from a captured graph (after the first ``run``)."""
        return self.captured.uses_graph

    @property
    def why_eager(self) -> str:
        return self.captured.why_eager

    @property
    def capture_api(self):
        return self.captured.capture_api

    @property
    def captures(self) -> int:
        return self.captured.captures

    def _launch_frame(self, stream) -> None:
        """The frame, as launches only: no allocation after the first call, no host read."""
        out = launch_detection(self._method, self.x0, self.x1, self.d_r, self.table, self._status, self.ws, self.tpb,
                               stream, self.capacity)
        self._slots, self._toi = out.pairs, out.toi

    def load(self, x0, x1) -> None:
        """Copy a frame's positions into the graph's inputs through the input boundary (host arrays are checked
        and centred on the graph's origin; device arrays are copied as given)."""
        _, _, _, origin, _ = frame_points(x0, x1, self.ws, into=(self.x0, self.x1), n=self.n, origin=self._origins)
        self.origin = origin

    def run(self, x0=None, x1=None) -> DeviceDetectResult:
        """Detect on the current contents of ``x0``/``x1`` (or load the given arrays first).

        Returns a ``DeviceDetectResult`` whose arrays live in this object (the next run overwrites them).
        """
        if (x0 is None) != (x1 is None):
            raise ValueError("run takes both x0 and x1, or neither (to detect on the graph's own buffers)")
        if x0 is not None:
            self.load(x0, x1)
        if self.method == AUTO:
            self._choose()
        flags = self._flags
        flags[:] = 0
        recording = not self.captured.uses_graph  # the first frame: eager, recorded once it is known to fit
        self.captured.run(record=False)
        if overflowed(flags):
            # not returned: grow to fit this frame with room to spare and run it again eagerly (which allocates
            # the bigger output outside any capture); the graph is recorded after that run, not before, so a
            # frame that overflows costs no recording of launches about to be discarded
            grown = grown_capacity(int(flags[STATUS_TOTAL]), self.capacity)
            self._require_memory(self.chosen, "DetectGraph.run", grown)  # before the bigger output
            self.capacity = grown
            self.captured.invalidate()
            flags[:] = 0
            self.captured.run(record=False)
            recording = True
        if recording:
            self.captured.record()
        m = int(flags[STATUS_TOTAL])
        raise_on_bad_status(flags, self.chosen)
        self.ws.frame_stats = FrameStats(self.n, m)
        return DeviceDetectResult(self._slots, self._toi, m, {}, self.chosen, self._device_name, self.origin)
