"""``spatial-hash-runs``: ``spatial-hash`` with each row of three cells one run of consecutive buckets
(``kernels.spatial_hash_runs``).  The same boxes, cell size, big list, counting sort and fused walk, scan and emit;
the cells are hashed by row (``hash_cells_runs``) and the walk reads nine ranges instead of 27 buckets
(``walk_scan_emit_runs``).  The same candidate set; within a particle's slot range the pairs come in the row
walk's order.
"""

from __future__ import annotations

from ..spatial_hash_runs import CELL_COLUMNS, TPB_RUNS, hash_cells_runs, walk_scan_emit_runs
from .spatial_hash import SpatialHash


class SpatialHashRuns(SpatialHash):
    name = "spatial-hash-runs"
    order = 4  # beside spatial-hash (ties go by name)
    count_pass = ("the uniform grid with each row of three cells one run of buckets: 9 ranges instead of 27 "
                  "buckets")
    emit_pass = "direct, same cells, in the same launch as the count and its scan"

    cell_columns = CELL_COLUMNS

    def hash_kernel(self):
        return hash_cells_runs

    def walk(self):
        return walk_scan_emit_runs, TPB_RUNS


METHOD = SpatialHashRuns()
