"""Device memory of one detection frame: the estimate, the largest n that fits, and a clear error before a frame
that cannot (issue 33, item 4).

``bytes_needed(n, capacity, method)`` adds up the device buffers an eager ``detect`` call allocates, from the shapes
and dtypes the frame's code asks for (``kernels.frame``'s inputs, ``ExclusionTable``, ``Frame.boxes``, the scan, the
output slots of ``kernels.detect.output``, and each method's own: the spatial hash's grid, bucket table and sorted
copies, the hierarchy's tree, flags and compacted set, the tiled count's unused slot).  The frame's status flags
live in mapped host memory and are not counted.  Two terms: about ``per_particle(method)`` bytes a particle, and
``BYTES_PER_SLOT`` (an int64 pair and a float32 time) a slot of output capacity, plus a few kilobytes.  It is an
estimate: the hierarchy's compacted set is counted at its worst (every particle flagged), its tree for a near-square
grid unless ``grid=`` is given, and the driver's own overheads (context, allocator rounding, kernels' code) are not
counted.

``require_memory`` is what ``detect`` calls before its frame's buffers: where the estimate of what the frame has
still to allocate exceeds the device's free memory (``free_memory``; the simulator has no device memory to
measure and is never refused), it raises ``FrameMemoryError`` naming n, the estimate, the free memory and the
largest n that fits (``largest_n``).  ``require_frame_memory`` is the same check for any owner of a frame's
buffers: ``detect`` again before an overflowed frame's regrown output, ``DetectGraph`` at construction, when its
capacity grows and when ``"auto"`` changes its method, and the cloth (``validation.sim.cloth.Cloth``) at
construction and when a step's capacity grows.  Not checked: the paper's emit, whose output is sized to m after the
scan has read it, and the cloth's own step buffers beside its detection frame.

The layout constants (scan tile, buckets a particle, walk block sizes) differ between a GPU and the simulator;
``Layout.current()`` reads this backend's, ``GPU`` holds a GPU's (for the README's numbers from a CPU).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

from .backend import IS_SIMULATOR

BYTES_PER_SLOT = 2 * 8 + 4  # one output slot: the pair (2 x int64) and its time of impact (float32)
MIN_CAPACITY_SLOTS = 1024  # kernels.detect.MIN_CAPACITY (a test checks they agree)
DEFAULT_PAIRS_PER_PARTICLE = 2  # an eager frame's first capacity: max(MIN_CAPACITY, 2 n) (kernels.detect.run_eager)
SIDE_BINS = 256  # kernels.spatial_hash.SIDE_BINS


@dataclass(frozen=True)
class Layout:
    """The constants the buffer sizes depend on."""

    scan_tile: int  # kernels.scan.TILE: values a look-back tile of the single-pass scan covers
    buckets_per_particle: int  # kernels.spatial_hash.BUCKETS_PER_PARTICLE
    # particles a block of the spatial hash's walk covers, by threads a particle (TPB_WALK, TPB_LAYERS / LAYERS,
    # TPB_ROWS / ROWS)
    walk_particles: dict = field(default_factory=dict, hash=False)

    @staticmethod
    @functools.cache
    def current() -> "Layout":
        from . import spatial_hash as sh
        from .scan import TILE

        return Layout(TILE, sh.BUCKETS_PER_PARTICLE, {1: sh.TPB_WALK, sh.LAYERS: sh.TPB_LAYERS // sh.LAYERS,
                                                      sh.ROWS: sh.TPB_ROWS // sh.ROWS})


# a GPU's (the else-branches of kernels.scan and kernels.spatial_hash; a test reads them from the source)
GPU = Layout(scan_tile=256 * 8, buckets_per_particle=2, walk_particles={1: 128, 3: 192 // 3, 9: 288 // 9})


def _flat(*shape) -> int:
    """Elements of a workspace buffer of this shape (``Workspace.array``: at least one)."""
    return max(1, math.prod(int(s) for s in shape))


def _scan(n_values: int, layout: Layout) -> int:
    """``kernels.scan.exclusive_scan`` of n values: n + 1 int64 offsets, an int64 a tile, an int32 ticket."""
    return 8 * _flat(n_values + 1) + 8 * _flat((n_values + 1 + layout.scan_tile - 1) // layout.scan_tile) + 4


def bucket_table_size(n: int, layout: Layout) -> int:
    """``kernels.spatial_hash.bucket_table_size`` under ``layout``."""
    return 1 << max(2, int(layout.buckets_per_particle * max(n, 1) - 1).bit_length())


def grid_tree_nodes(nx: int, ny: int) -> tuple[int, int]:
    """(nodes, levels) of ``kernels.hierarchy.GridTree(nx, ny)``."""
    dims = [(nx, ny)]
    while dims[-1] != (1, 1):
        w, h = dims[-1]
        dims.append(((w + 1) // 2, (h + 1) // 2))
    return sum(w * h for w, h in dims), len(dims)


def _method(method):
    from .methods import Method, get

    return method if isinstance(method, Method) else get(method)


def bytes_needed(n: int, capacity: int, method="spatial-hash", *, exclusions: int = 0, grid=None,
                 layout: Layout | None = None) -> int:
    """Device bytes an eager ``detect`` frame of n particles with ``capacity`` output slots allocates with
    ``method`` (a name or a ``Method``), in a fresh ``Workspace``, from host inputs; ``exclusions``: the number of
    distinct excluded pairs; ``grid``: the hierarchy's (nx, ny) (default: a near-square grid of n).  See the module
    docstring for what is and is not counted."""
    return _bytes_needed(int(n), int(capacity), _method(method), int(exclusions), None if grid is None else tuple(grid),
                         layout or Layout.current())


@functools.lru_cache(maxsize=256)  # detect asks before every frame: the same few sizes, over and over
def _bytes_needed(n: int, capacity: int, m, exclusions: int, grid, layout: Layout) -> int:
    rows = max(n, 1)
    total = 2 * 4 * _flat(rows, 3) + 4 * _flat(n)  # x0, x1 (kernels.frame) and the radii (Workspace.radii)
    total += 8 * (rows + 1) + 4 * max(2 * int(exclusions), 1)  # ExclusionTable: CSR offsets (int64), partners (int32)
    total += 2 * 4 * _flat(n, 3)  # the swept boxes lo, hi (Frame.boxes)
    total += 8 * _flat(capacity, 2) + 4 * _flat(capacity)  # the output slots (kernels.detect.output)
    if m.fused:  # the spatial hash (kernels.methods.spatial_hash.prepare), counts and offsets of its fused walk
        buckets = bucket_table_size(n, layout)
        per_block = layout.walk_particles.get(getattr(m, "threads_per_particle", 1), layout.walk_particles[1])
        total += 4 * _flat(n) + 8 * _flat(n + 1)  # counts, offsets
        total += 4 * 2 + 2 * 4 * SIDE_BINS + 8 * 2  # counters, the side bins' counts and codes, the grid
        total += 4 * buckets + _scan(buckets, layout)  # bucket counts and their scan (bucket_start)
        total += 8 * _flat((n + per_block - 1) // per_block) + 4  # the walk's look-back tiles and ticket
        total += 4 * _flat(n, m.cell_columns) + 4 * _flat(n, 3)  # cells, sorted cells
        total += 4 * _flat(n) * 4 + 4 * _flat(n, 6)  # bucket, rank, big_ids, sorted_id; sorted boxes
        return total
    k = n  # the particles the passes run on: the hierarchy's flagged set, at its worst every particle
    if m.needs_grid:  # kernels.hierarchy.colliding_set and kernels.methods.hierarchy.prepare
        if grid is None:  # a near-square grid: ceil(sqrt n) x ceil(n / that)
            nx = math.isqrt(max(n - 1, 0)) + 1
            grid = (nx, -(-n // nx))
        nx, ny = grid
        nodes, levels = grid_tree_nodes(max(nx, 1), max(ny, 1))
        total += 2 * 4 * 3 * nodes + 8 * 2 * levels + 8 * (levels + 1)  # node boxes, the tree's dims and offsets
        total += n + _scan(n, layout) + 8 * max(k, 1)  # int8 flags, their scan, the flagged ids (int64)
        total += 4 * 4 * _flat(k, 3) + 4 * _flat(k)  # the compacted x0, x1, lo, hi and radii
    if m.name == "balanced-tiled":
        total += 8 * 2 + 4  # the count pass's unused pair and time (kernels.methods.balanced_tiled)
    return total + 4 * _flat(k) + _scan(k, layout)  # counts, and their scan (offsets)


def per_particle(method="spatial-hash", layout: Layout | None = None) -> float:
    """Bytes a particle of ``bytes_needed`` without the output, at a million particles (no exclusions)."""
    n = 1_000_000
    return (bytes_needed(n, 1, method, layout=layout) - bytes_needed(0, 1, method, layout=layout)) / n


def frame_capacity(n: int, pairs_per_particle: float = DEFAULT_PAIRS_PER_PARTICLE) -> int:
    """Output slots of an eager frame's first try: max(MIN_CAPACITY, pairs_per_particle n)."""
    return max(MIN_CAPACITY_SLOTS, int(math.ceil(pairs_per_particle * n)))


def largest_n(free_bytes: int, method="spatial-hash", pairs_per_particle: float = DEFAULT_PAIRS_PER_PARTICLE, *,
              layout: Layout | None = None) -> int:
    """The largest n whose frame (``bytes_needed`` with ``frame_capacity(n, pairs_per_particle)`` slots) fits in
    ``free_bytes``; 0 if not even an empty frame does."""
    need = lambda n: bytes_needed(n, frame_capacity(n, pairs_per_particle), method, layout=layout)  # noqa: E731
    if need(0) > free_bytes:
        return 0
    lo, hi = 0, 1
    while need(hi) <= free_bytes:
        lo, hi = hi, 2 * hi
    while hi - lo > 1:  # need(lo) fits, need(hi) does not (each term grows with n)
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if need(mid) <= free_bytes else (lo, mid)
    return lo


class FrameMemoryError(MemoryError):
    """A frame whose estimated device memory exceeds the device's free memory."""


def free_memory() -> int | None:
    """The device's free memory in bytes (the current context's), or None in the simulator (nothing to measure)."""
    if IS_SIMULATOR:
        return None
    from numba import cuda

    return int(cuda.current_context().get_memory_info()[0])


def held_bytes(ws) -> int:
    """Device bytes a ``Workspace`` already holds (reused by the next frame; its mapped status buffer not counted)."""
    return sum(int(b.nbytes) for name, b in ws._buffers.items() if name != "status")


def require_memory(inp, method, ws) -> None:
    """Raise ``FrameMemoryError`` before a frame that cannot fit: ``inp`` is the frame's ``FrameInput`` (its points,
    radii and exclusion table already on the device), ``ws`` its workspace."""
    n = inp.n
    require_frame_memory(n, ws.capacity or frame_capacity(n), method, ws, inp.table,
                         pairs_per_particle=ws.capacity / max(n, 1) if ws.capacity else DEFAULT_PAIRS_PER_PARTICLE)


def require_frame_memory(n: int, capacity: int, method, ws, table, *, what: str = "detect",
                         pairs_per_particle: float | None = None) -> None:
    """Raise ``FrameMemoryError`` where a frame of n particles with ``capacity`` output slots by ``method`` does not
    fit: ``bytes_needed``'s estimate, less what ``ws`` (its workspace) and ``table`` (its ``ExclusionTable``) already
    hold on the device, against ``free_memory()`` (never refused in the simulator).  ``what`` names the caller in the
    message ("detect", "DetectGraph", ...); ``pairs_per_particle``: the output slots a particle that ``largest_n``
    assumes (default: this capacity's, at least ``DEFAULT_PAIRS_PER_PARTICLE``)."""
    free = free_memory()
    if free is None:
        return
    n, capacity, m = int(n), int(capacity), _method(method)
    exclusions = int(table.nbr.size) // 2 if table.pairs.size else 0
    estimate = bytes_needed(n, capacity, m, exclusions=exclusions)
    if estimate <= free:  # the common case, and the cheap one: what the frame holds already is not even summed
        return
    on_device = held_bytes(ws) + int(table.d_off.nbytes) + int(table.d_nbr.nbytes)
    if estimate - on_device <= free:
        return
    if pairs_per_particle is None:
        pairs_per_particle = max(DEFAULT_PAIRS_PER_PARTICLE, capacity / max(n, 1))
    fits = largest_n(free + on_device, m, pairs_per_particle)
    raise FrameMemoryError(
        f"{what}(method={m.name!r}): a frame of n = {n:,} particles needs an estimated {estimate / 1e6:,.1f} MB of "
        f"device memory ({per_particle(m):.0f} B a particle, {capacity:,} output slots of {BYTES_PER_SLOT} B; "
        f"kernels.memory.bytes_needed), {(estimate - on_device) / 1e6:,.1f} MB more than it holds already, but only "
        f"{free / 1e6:,.1f} MB is free on the device; the largest n that would fit is about {fits:,} "
        "(kernels.memory.largest_n): split the frame, or free device memory")


def readme_line(free_bytes: int = 80 * 10**9, layout: Layout = GPU) -> str:
    """The README's sentence on memory and scale, computed here (a test checks the README holds it)."""
    ppp = DEFAULT_PAIRS_PER_PARTICLE
    b = {m: per_particle(m, layout) for m in ("balanced", "spatial-hash", "hierarchy")}
    big = {m: largest_n(free_bytes, m, ppp, layout=layout) / 1e6 for m in b}
    return (f"**Memory, an estimate** (`kernels.memory.bytes_needed`, from the buffers' shapes and dtypes on a GPU): "
            f"a frame takes about {b['balanced']:.0f} B a particle with the all-pairs methods, "
            f"{b['spatial-hash']:.0f} B with `spatial-hash` and {b['hierarchy']:.0f} B with `hierarchy` (at 1M "
            f"particles), plus {BYTES_PER_SLOT} B a slot of output capacity ({ppp} slots a particle at first). So one "
            f"GPU with {free_bytes / 1e9:.0f} GB free holds a frame of about {big['spatial-hash']:.0f} million "
            f"particles with `spatial-hash` ({big['hierarchy']:.0f} million with `hierarchy`, "
            f"{big['balanced']:.0f} million all-pairs: memory alone, never timed there; "
            f"`kernels.memory.largest_n`). `detect` refuses a frame that does not fit the device's free memory with "
            "a `MemoryError` naming n, the estimate, the free memory and the largest n that would fit.")
