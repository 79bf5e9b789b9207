"""``spatial-hash-runs-layers``: ``spatial-hash-runs`` with its walk split over three threads a particle: of the five
runs of the half shell, two, two and one (``kernels.spatial_hash_runs.walk_scan_emit_runs_layers``; with the
whole neighbourhood, a layer of three rows each): the row runs with
``spatial-hash-layers``' parallelism, for frames that one thread a particle leaves mostly idle.  On the same grid
every pair lands in the slot ``spatial-hash-runs`` gives it.
"""

from __future__ import annotations

from ..spatial_hash import LAYERS
from ..spatial_hash_runs import TPB_RUNS_LAYERS, walk_scan_emit_runs_layers
from .spatial_hash_runs import SpatialHashRuns


class SpatialHashRunsLayers(SpatialHashRuns):
    name = "spatial-hash-runs-layers"
    order = 4  # beside spatial-hash (ties go by name)
    count_pass = "the row-run walk split over three threads a particle (rows 0-1, 2-3 and 4 of the five)"
    emit_pass = "direct, same slot ranges (three times the loads in flight)"

    threads_per_particle = LAYERS

    def walk(self):
        return walk_scan_emit_runs_layers, TPB_RUNS_LAYERS


METHOD = SpatialHashRunsLayers()
