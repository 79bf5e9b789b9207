"""Thin kernels for the puzzles whose stage has no kernel of its own in ``kernels/`` any more.

Each only calls the project's device function with the puzzle's arguments: the walk, the tests and the
ownership rules are ``kernels/``'s, never a copy.
"""

import numpy as np
from numba import cuda

from kernels.spatial_hash import CACHED_HITS, EXCL_LOCAL, WALK_COUNT, neighbour_hits

# neighbour_hits keeps up to EXCL_LOCAL excluded partners in registers when the caller loads them; a
# count above that makes it search the CSR table itself, so this kernel needs no copy of the loading loop
SEARCH_THE_TABLE = EXCL_LOCAL + 1


@cuda.jit
def count_grid(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids, counters,
               excl_off, excl_nbr, counts):
    """The spatial hash's walk in its counting mode (``walk_scan_emit`` runs it before its scan): count the
    candidates i owns.  In WALK_COUNT mode the walk writes no pair, so its output is never read: lo stands
    in for it."""
    i = cuda.grid(1)
    if i < lo.shape[0]:
        cache = cuda.local.array(CACHED_HITS, dtype=np.int32)
        excl_local = cuda.local.array(1, dtype=np.int32)  # not read: n_local says the table is searched
        counts[i] = neighbour_hits(i, lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket,
                                   big_ids, counters, excl_off, excl_nbr, excl_local, SEARCH_THE_TABLE, 0, 0, lo,
                                   cache, WALK_COUNT, 0, 8, True)  # rows 0..8: all 27 cells, then the big list
