"""``spatial-hash-layers``: ``spatial-hash`` with its walk split over three threads a particle, one per layer of
the 27 cells (``kernels.spatial_hash.walk_scan_emit_layers``).  The same grid, the same six launches, the same
output slot for slot; only the walk's parallelism differs: at 24K particles one thread a particle leaves most
of a large GPU idle while each walk waits on its chain of loads.
"""

from __future__ import annotations

from ..spatial_hash import LAYERS, TPB_LAYERS, walk_scan_emit_layers
from .spatial_hash import SpatialHash


class SpatialHashLayers(SpatialHash):
    name = "spatial-hash-layers"
    order = 4  # beside spatial-hash (ties go by name)
    summary = ("spatial-hash with three threads a particle, one per layer of its 27 cells | "
               "the same grid and output, three times the loads in flight")

    def walk_blocks(self, n: int) -> int:
        per_block = TPB_LAYERS // LAYERS
        return (n + per_block - 1) // per_block

    def count_scan_emit(self, frame, counts, offsets, pairs, toi):
        frame.launch(walk_scan_emit_layers, LAYERS * frame.n, TPB_LAYERS, frame.lo, frame.hi, *frame.extra["walk"],
                     frame.excl_off, frame.excl_nbr, frame.x0, frame.x1, frame.radius, counts, offsets, pairs, toi,
                     frame.status, *frame.extra["scan"])


METHOD = SpatialHashLayers()
