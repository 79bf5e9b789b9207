"""``spatial-hash``: beyond the paper: a uniform grid sized by the bulk's boxes, big boxes on a list of their own.

The kernels and why the method is exact are in ``kernels.spatial_hash``; this file only runs them.
"""

from __future__ import annotations

import numpy as np

from .._backend import barrier_friendly_simulator
from ..scan import exclusive_scan
from ..spatial_hash import (SIDE_BINS, TPB_HASH, bounds_and_cell_size, bucket_table_size, count_grid, emit_grid,
                            hash_cells, reset_frame_counters, scatter_to_buckets)
from .base import Method


class SpatialHash(Method):
    name = "spatial-hash"
    order = 4
    summary = "27 cells of a uniform grid (cell = largest box side of the bulk), big boxes against all | direct, same"

    def prepare(self, frame):
        n, ws = frame.n, frame.ws
        lo, hi = frame.boxes()
        n_buckets = bucket_table_size(n)
        counters = ws.array("hash_counters", 2, np.int32)
        bin_count = ws.array("hash_bin_count", SIDE_BINS, np.int32)
        bin_max = ws.array("hash_bin_max", SIDE_BINS, np.float64)
        grid = ws.array("hash_grid", 2, np.float64)
        bucket_count = ws.array("bucket_count", n_buckets, np.int32)
        frame.launch(reset_frame_counters, 1, 64, counters, bin_count, bin_max)
        with barrier_friendly_simulator():
            frame.launch(bounds_and_cell_size, n, TPB_HASH, frame.x0, frame.x1, frame.radius, lo, hi, frame.status,
                         counters, bin_count, bin_max, grid, bucket_count)
        frame.timer.mark("bounds")
        cells = ws.array("cells", (n, 3), np.int32)
        bucket = ws.array("bucket", n, np.int32)
        rank = ws.array("rank", n, np.int32)
        big_ids = ws.array("big_ids", n, np.int32)
        frame.launch(hash_cells, n, frame.tpb["count"], lo, hi, grid, cells, bucket, rank, bucket_count, big_ids,
                     counters)
        frame.timer.mark("hash")
        bucket_start = exclusive_scan(bucket_count, n_buckets, workspace=ws, name="bucket_start", stream=frame.stream)
        frame.timer.mark("bucket_scan")
        sorted_id = ws.array("sorted_id", n, np.int32)
        sorted_cells = ws.array("sorted_cells", (n, 3), np.int32)
        frame.launch(scatter_to_buckets, n, frame.tpb["count"], bucket, rank, bucket_start, cells, sorted_id,
                     sorted_cells)
        frame.timer.mark("scatter")
        frame.extra = dict(walk=(cells, bucket_start, sorted_id, sorted_cells, bucket, big_ids, counters), grid=grid)

    def count(self, frame, counts):
        unused_pairs, unused_toi = frame.ws.array("unused_pairs", (1, 2), np.int64), frame.ws.array("unused_toi", 1,
                                                                                                     np.float32)
        frame.launch(count_grid, frame.n, frame.tpb["count"], frame.lo, frame.hi, *frame.extra["walk"],
                     frame.excl_off, frame.excl_nbr, frame.x0, frame.x1, frame.radius, unused_pairs, unused_toi,
                     counts)

    def emit(self, frame, offsets, m, pairs, toi):
        if m == 0:
            return
        frame.launch(emit_grid, frame.n, frame.tpb["emit"], frame.lo, frame.hi, *frame.extra["walk"],
                     frame.excl_off, frame.excl_nbr, frame.x0, frame.x1, frame.radius, offsets, pairs, toi,
                     frame.status)


METHOD = SpatialHash()
