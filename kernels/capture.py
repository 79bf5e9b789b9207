"""Launches recorded once as a CUDA graph and replayed: what ``DetectGraph`` and the cloth step share.

``Captured(launch)`` owns a stream and a function ``launch(stream)`` that issues a fixed sequence of
kernel launches (no allocation, no host read).  ``run()`` does:

1. the first time (or after ``invalidate``), ``launch`` eagerly on the stream, which compiles the
   kernels and touches every buffer; then it records the same launches into a CUDA graph, through
   ``cuda.core``'s ``GraphBuilder`` (which Numba launches into) or, where that fails, the driver's
   ``cuStreamBeginCapture`` on the same stream (``capture_api`` says which);
2. every later time, one graph launch for the whole sequence, through the driver's handles directly
   (``_Replay``).

Each ``run()`` ends with a synchronize of the stream, so the caller may read mapped host memory the
kernels wrote.  In the CUDA simulator there are no graphs: every ``run`` launches eagerly, and
``why_eager`` says so; so does a capture that failed (the sequence keeps running eagerly).
"""

from __future__ import annotations

from numba import cuda

from .backend import IS_SIMULATOR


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


class _Replay:
    """A captured graph's executable and its stream as raw driver handles, made once: each replay is then one
    driver call to launch and one to wait, the same two calls for both capture routes.  cuda.core's
    ``Graph.launch`` and Numba's ``stream.synchronize`` wrap those calls in Python work of their own every frame;
    ``validation.bench.graph_overhead`` measures both paths side by side (the wrappers' share turned out small:
    ``figures/PERF_NOTES.md``)."""

    def __init__(self, exec_handle, core_stream):
        from cuda.bindings import driver
        self._launch, self._wait = driver.cuGraphLaunch, driver.cuStreamSynchronize
        self._ok = driver.CUresult.CUDA_SUCCESS
        self._exec = exec_handle
        self._stream = driver.CUstream(int(core_stream.handle))

    def _check(self, result, what):
        if result[0] != self._ok:
            raise RuntimeError(f"CUDA driver error {result[0].name} in {what}")

    def launch(self) -> None:
        self._check(self._launch(self._exec, self._stream), "cuGraphLaunch")

    def wait(self) -> None:
        self._check(self._wait(self._stream), "cuStreamSynchronize")


def _exec_handle(graph):
    """The CUgraphExec inside a captured graph: cuda.core's ``Graph.handle``, or ``_DriverGraph``'s own."""
    return graph._exec if isinstance(graph, _DriverGraph) else graph.handle


class Captured:
    """A fixed sequence of launches (``launch(stream)``), replayed from a CUDA graph after its first run."""

    def __init__(self, launch, use_graph: bool = True):
        self._launch = launch
        self._device_api, self.why_eager = _graph_api() if use_graph else (None, "use_graph=False")
        self._graph = self._replay = None
        self.captures = 0  # how many times the sequence was recorded (1, plus one per invalidate)
        self.capture_api = None  # which of the two capture routes worked
        self._core_stream = None
        if self._device_api is None:
            self.stream = cuda.stream()
            return
        device_type, stream_options = self._device_api
        dev = device_type(cuda.get_current_device().id)
        dev.set_current()
        self._dev = dev
        # a blocking stream: it waits for work queued before it on the default stream (a simulation
        # step that wrote the positions there), as every Numba launch without a stream does
        self._core_stream = dev.create_stream(options=stream_options(nonblocking=False))
        self.stream = cuda.external_stream(int(self._core_stream.handle))

    @property
    def uses_graph(self) -> bool:
        return self._graph is not None

    # what a tool that takes a replay apart needs (validation.bench.graph_overhead); None before a graph is recorded
    @property
    def replay(self):
        """The recorded graph's driver handles: ``launch()`` and ``wait()``, the two calls each ``run`` makes."""
        return self._replay

    @property
    def graph(self):
        """The recorded graph itself (cuda.core's, or the driver capture's): its ``launch(core_stream)`` is the same
        replay through cuda.core's wrapper."""
        return self._graph

    @property
    def core_stream(self):
        """The cuda.core stream the graph replays on (``stream`` is the same stream for Numba); None without a graph
        API."""
        return self._core_stream

    def invalidate(self) -> None:
        """The launches changed (a buffer grew): run eagerly once more, then record them again."""
        self._graph = self._replay = None

    def run(self, record: bool = True) -> None:
        """Replay the graph; before there is one, launch eagerly and then (unless ``record`` is False: the caller
        first checks what the launches produced) record them."""
        if self._graph is not None:
            self._replay.launch()
            self._replay.wait()
            return
        self._launch(self.stream)
        self.stream.synchronize()
        if record:
            self.record()

    def record(self) -> None:
        """Record the launches into a graph now, without running them (an eager run has just left every buffer
        as a replay will).  Nothing to do without a graph API or with a graph already recorded."""
        if self._device_api is None or self._graph is not None:
            return
        try:
            self._capture()
        except Exception as exc:  # keep working eagerly, and say why
            self._device_api, self._graph, self._replay = None, None, None
            self.why_eager = f"capture failed: {type(exc).__name__}: {exc}"[:300]

    def _capture(self) -> None:
        errors = []
        for api, capture in (("cuda.core GraphBuilder", self._capture_with_builder),
                             ("driver stream capture", self._capture_with_driver)):
            try:
                graph = capture()
                self._replay = _Replay(_exec_handle(graph), self._core_stream)
            except Exception as exc:
                errors.append(f"{api}: {type(exc).__name__}: {exc}"[:200])
                continue
            self._graph = graph  # owns the executable the replay launches
            self.capture_api = api
            self.captures += 1
            return
        raise RuntimeError("; ".join(errors))

    def _capture_with_builder(self):
        builder = self._dev.create_graph_builder()
        builder.begin_building("relaxed")
        try:
            self._launch(builder)
        finally:
            built = builder.end_building()
        graph = built.complete()
        graph.upload(self._core_stream)
        return graph

    def _capture_with_driver(self):
        return _DriverGraph.capture(self._core_stream, lambda: self._launch(self.stream))

    def replay_only(self, times: int) -> None:
        """``times`` graph launches back to back, no synchronize (the benchmark's GPU time per replay)."""
        for _ in range(times):
            self._replay.launch()
