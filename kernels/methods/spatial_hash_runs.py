"""``spatial-hash-runs``: ``spatial-hash`` with each row of three cells one run of consecutive buckets
(``kernels.spatial_hash_runs``).  The same boxes, cell size, big list, counting sort and fused walk, scan and emit;
the cells are hashed by row (``hash_cells_runs``) and the walk reads five ranges instead of 27 buckets
(``walk_scan_emit_runs``): rows as runs, over half the neighbourhood (a pair is owned by the particle whose cell
comes first).  The same candidate set; a particle's slots hold the pairs its walk found, in the row walk's order.
"""

from __future__ import annotations

from ..spatial_hash_runs import CELL_COLUMNS, TPB_RUNS, hash_cells_runs, walk_scan_emit_runs
from .spatial_hash import SpatialHash


class SpatialHashRuns(SpatialHash):
    name = "spatial-hash-runs"
    order = 4  # beside spatial-hash (ties go by name)
    count_pass = ("the uniform grid with each row of three cells one run of buckets, over half the "
                  "neighbourhood: 5 ranges instead of 27 buckets")
    emit_pass = "direct, same runs, in the same launch as the count and its scan"

    cell_columns = CELL_COLUMNS

    def hash_kernel(self):
        return hash_cells_runs

    def walk(self):
        return walk_scan_emit_runs, TPB_RUNS


METHOD = SpatialHashRuns()
