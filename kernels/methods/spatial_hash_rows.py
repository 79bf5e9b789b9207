"""``spatial-hash-rows``: ``spatial-hash`` with its walk split over nine threads a particle, one per row of three
of the 27 cells (``kernels.spatial_hash.walk_scan_emit_rows``).  The same grid, the same six launches, the same
slot range per particle (the order inside one follows the counting sort, whose atomics a GPU runs in no fixed order).  Napkin math: 24K particles at nine threads each are 216K threads, where one thread a
particle fills a tenth of an H100's 270K thread slots (132 SMs x 2048).  But registers bind first: at 55 a
thread, 4 blocks of 288 fit an SM, about 152K threads, so the walk takes 1.4 waves (three threads a particle,
72K, fit in one).  At a million particles one thread each already fills the GPU, and nine only add the
ninefold loads of each particle's box and exclusions, so this split is for small frames.
"""

from __future__ import annotations

from ..spatial_hash import ROWS, TPB_ROWS, walk_scan_emit_rows
from .spatial_hash import SpatialHash


class SpatialHashRows(SpatialHash):
    name = "spatial-hash-rows"
    order = 4  # beside spatial-hash (ties go by name)
    count_pass = ("the same walk split over nine threads a particle, one per row of three cells "
                  "(for small frames)")
    emit_pass = "direct, same slot ranges (nine times the loads in flight)"

    threads_per_particle = ROWS

    def walk(self):
        return walk_scan_emit_rows, TPB_ROWS


METHOD = SpatialHashRows()
