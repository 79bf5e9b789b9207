"""``spatial-hash-layers``: ``spatial-hash`` with its walk split over three threads a particle, one per layer of
the 27 cells (``kernels.spatial_hash.walk_scan_emit_layers``).  The same grid, the same six launches, the same
slot range per particle (the order inside one follows the counting sort's atomics); only the walk's parallelism differs: at 24K particles one thread a particle leaves most
of a large GPU idle while each walk waits on its chain of loads.
"""

from __future__ import annotations

from ..spatial_hash import LAYERS, TPB_LAYERS, walk_scan_emit_layers
from .spatial_hash import SpatialHash


class SpatialHashLayers(SpatialHash):
    name = "spatial-hash-layers"
    order = 4  # beside spatial-hash (ties go by name)
    count_pass = "the same walk split over three threads a particle, one per layer of cells"
    emit_pass = "direct, same slot ranges (three times the loads in flight)"

    threads_per_particle = LAYERS

    def walk(self):
        return walk_scan_emit_layers, TPB_LAYERS


METHOD = SpatialHashLayers()
