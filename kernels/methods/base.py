"""What every method shares: the device state of one frame (``Frame``) and the hooks a method fills in (``Method``).

A method is one file in this package that exports ``METHOD``, an instance of a ``Method`` subclass
with three hooks, called in this order by the one driver of a frame (``kernels.detect.launch_frame``):

1. ``prepare(frame)``: stage 1 (the swept boxes, always through ``kernels.bounds``'s device
   function, so every method sees the same boxes) and whatever structure the method needs
   (a hash grid, a tree, a compacted subset);
2. ``count(frame, counts)``: pass 1, ``counts[i]`` = the candidates primitive i owns;
3. ``emit(frame, offsets, m, pairs, toi)``: pass 2, every slot's pair and time of impact, flags in
   ``frame.status``.  ``m`` is the total when the driver read it (eager frames) and ``None`` inside
   a captured graph, where only launch sizes that depend on n alone are possible.

A method whose walk can count, scan and emit in one launch sets ``fused`` and implements
``count_scan_emit(frame, counts, offsets, pairs, toi)`` instead of the last two hooks (it writes the
counts and offsets too, so lessons and checks see the same buffers).

``graphable`` says whether the frame can be captured as a CUDA graph (``kernels.frame_graph``):
every launch size must be fixed by n, and nothing may be read back mid-frame.  ``emit_needs_m``: the
emit's launch size is m (the paper's one thread per slot), so the driver must read m first; every
other method writes into an output of fixed capacity and reports m (and any overflow) through the
status flags.  ``needs_grid``: the method needs the cloth's grid topology (``grid=(nx, ny)``).

Every other fact about a method lives here too, so that a new method is two files (its kernels and its
method) and nothing else is edited:

* ``all_pairs``: its count pass tests every pair (the benchmark scales its budget by n^2 and reports
  AABB tests per second for it);
* ``block_sizes``: the ``frame.tpb`` keys its hooks read, with their defaults (``threads_per_block``
  overrides each; ``kernels.detect.block_sizes``);
* ``debug_buffers(frame)``: its own host buffers for ``detect(..., keep_buffers=True)``;
* ``compile_examples()``: example arguments of the kernels its hooks launch, from which
  ``validation.bench.compile_check`` compiles each for sm_90 (kernels of no method keep theirs in a
  ``compile_examples()`` of their own module);
* ``count_pass``, ``emit_pass``, ``work``: its row of the method tables in the README and in
  ``kernels.detect``'s docstring, which are generated from the registry (``python -m kernels.methods``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..bounds import TPB_BOUNDS, swept_sphere_bounds
from ..example_args import BOXES, POINTS, RADII, STATUS
from ..inputs import blocks_for
from ..timing import StageTimer


@dataclass
class Frame:
    """One frame on the device, after the input boundary (``kernels.frame``)."""

    n: int
    x0: object  # (n, 3) float32 device arrays (centred host inputs, or device inputs as given)
    x1: object
    radius: object  # (n,) float32
    excl_off: object  # exclusion table, CSR on the device
    excl_nbr: object
    status: object  # the frame's flags (``kernels.status``), mapped host memory
    ws: object  # ``Workspace``: every buffer the hooks allocate comes from here (a graph replays fixed pointers)
    tpb: dict  # block size per stage (``kernels.detect.block_sizes``)
    stream: object = 0
    timer: StageTimer = field(default_factory=lambda: StageTimer(enabled=False))
    grid: tuple | None = None  # (nx, ny) for methods that need the cloth's topology
    leaf_size: int = 4
    lo: object = None  # (n, 3) float32 swept boxes, written by prepare
    hi: object = None
    ids: object = None  # hierarchy: row k of every per-particle array is particle ids[k]; None otherwise
    extra: dict = field(default_factory=dict)  # the method's own device structures, for its count and emit

    def launch(self, kernel, threads: int, tpb: int, *args, shared: int = 0):
        """kernel over ``threads`` threads in blocks of ``tpb``, on the frame's stream."""
        kernel[blocks_for(threads, tpb), tpb, self.stream, shared](*args)

    def boxes(self):
        """The frame's box buffers (lo, hi), allocated in the workspace."""
        self.lo = self.ws.array("lo", (self.n, 3), np.float32)
        self.hi = self.ws.array("hi", (self.n, 3), np.float32)
        return self.lo, self.hi


class Method:
    """A detection method: three hooks over a ``Frame`` (see the module docstring)."""

    name: str = ""
    order: int = 100  # position in ``kernels.METHODS`` (the lessons' order: simplest first)
    graphable: bool = True
    emit_needs_m: bool = False
    fused: bool = False
    needs_grid: bool = False
    all_pairs: bool = False  # its count pass tests all n(n-1)/2 pairs
    block_sizes: dict = {"bounds": TPB_BOUNDS}  # the frame.tpb keys its hooks read, and their defaults
    # its row of the method tables (Markdown inline code in backticks)
    count_pass: str = ""
    emit_pass: str = ""
    work: str = ""

    def prepare(self, frame: Frame) -> None:
        lo, hi = frame.boxes()
        frame.launch(swept_sphere_bounds, frame.n, frame.tpb["bounds"], frame.x0, frame.x1, frame.radius, lo, hi,
                     frame.status)
        frame.timer.mark("bounds")

    def count(self, frame: Frame, counts) -> None:
        raise NotImplementedError

    def emit(self, frame: Frame, offsets, m, pairs, toi) -> None:
        raise NotImplementedError

    def count_scan_emit(self, frame: Frame, counts, offsets, pairs, toi) -> None:
        raise NotImplementedError

    def debug_buffers(self, frame: Frame) -> dict:
        """The method's own host buffers for ``keep_buffers=True``, after the frame (beside the stages' own)."""
        return {}

    def compile_examples(self) -> dict:
        """{kernel: example arguments} for every kernel the hooks launch: host arrays of the dtypes and ranks
        the hooks pass (``numba.typeof`` of them is the signature the compile check compiles)."""
        return {swept_sphere_bounds: (POINTS, POINTS, RADII, BOXES, BOXES, STATUS)}

    def __repr__(self):
        return f"<method {self.name!r}>"
