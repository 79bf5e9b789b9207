"""``spatial-hash``: beyond the paper: a uniform grid sized by the bulk's boxes, big boxes on a list of their own.

The kernels and why the method is exact are in ``kernels.spatial_hash``; this file only runs them: five
launches to build the grid, then one that walks, scans and emits (``fused``).
"""

from __future__ import annotations

import numpy as np

from ..count import TPB_COUNT
from ..example_args import BOXES, COUNTS, EXCLUSIONS, OFFSETS, POINTS, RADII, SLOTS, STATUS, f32, f64, i32, i64
from ..inputs import stride_launch
from ..scan import exclusive_scan, scan_state
from ..spatial_hash import (SIDE_BINS, TPB_HASH, TPB_WALK, bounds_and_cell_size, bucket_table_size, hash_cells,
                            reset_frame_counters, scatter_to_buckets, walk_scan_emit)
from .base import Method


class SpatialHash(Method):
    name = "spatial-hash"
    order = 4
    fused = True
    block_sizes = {"count": TPB_COUNT}  # its own bounds kernel and walk have fixed block sizes (TPB_HASH, TPB_WALK)
    count_pass = ("beyond the paper: 27 cells of a uniform grid (cell = largest box side of the bulk), "
                  "big boxes against all")
    emit_pass = "direct, same cells, in the same launch as the count and its scan"
    work = "O(n) on cloth"

    def prepare(self, frame):
        n, ws = frame.n, frame.ws
        lo, hi = frame.boxes()
        n_buckets = bucket_table_size(n)
        counters = ws.array("hash_counters", 2, np.int32)
        bin_count = ws.array("hash_bin_count", SIDE_BINS, np.int32)
        bin_code = ws.array("hash_bin_code", SIDE_BINS, np.int32)
        grid = ws.array("hash_grid", 2, np.float64)
        bucket_count = ws.array("bucket_count", n_buckets, np.int32)
        bucket_tiles, bucket_ticket = scan_state(ws, "bucket_start", n_buckets)
        walk_tiles = ws.array(self.name + "/walk/tiles", self.walk_blocks(n), np.int64)
        walk_ticket = ws.array(self.name + "/walk/ticket", 1, np.int32)
        stride_launch(reset_frame_counters, 4 * 256, 256, frame.stream, counters, bin_count, bin_code, bucket_tiles,
                      bucket_ticket, walk_tiles, walk_ticket)
        frame.launch(bounds_and_cell_size, n, TPB_HASH, frame.x0, frame.x1, frame.radius, lo, hi, frame.status,
                     counters, bin_count, bin_code, grid, bucket_count)
        frame.timer.mark("bounds")
        cells = ws.array("cells", (n, self.cell_columns), np.int32)
        bucket = ws.array("bucket", n, np.int32)
        rank = ws.array("rank", n, np.int32)
        big_ids = ws.array("big_ids", n, np.int32)
        stride_launch(self.hash_kernel(), n, frame.tpb["count"], frame.stream, lo, hi, grid, cells, bucket, rank, bucket_count,
                      big_ids, counters)
        frame.timer.mark("hash")
        bucket_start = exclusive_scan(bucket_count, n_buckets, workspace=ws, name="bucket_start", stream=frame.stream,
                                      state_zeroed=True)
        frame.timer.mark("bucket_scan")
        sorted_id = ws.array("sorted_id", n, np.int32)
        sorted_cells = ws.array("sorted_cells", (n, 3), np.int32)
        sorted_boxes = ws.array("sorted_boxes", (n, 6), np.float32)
        stride_launch(scatter_to_buckets, n, frame.tpb["count"], frame.stream, bucket, rank, bucket_start, cells, lo,
                      hi, sorted_id, sorted_cells, sorted_boxes)
        frame.timer.mark("scatter")
        frame.extra = dict(walk=(cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket, big_ids, counters),
                           grid=grid, counters=counters, scan=(walk_tiles, walk_ticket))

    def debug_buffers(self, frame):
        """The grid's cell size and how many boxes went to the list of big ones."""
        return {"cell_size": float(frame.extra["grid"].copy_to_host()[0]),
                "big": int(frame.extra["counters"].copy_to_host()[1])}

    def hash_kernel(self):
        """The kernel that gives each particle its cell, bucket and rank (``spatial-hash-runs`` has its own)."""
        return hash_cells

    cell_columns = 3  # a particle's row of ``cells``: cx, cy, cz (spatial-hash-runs keeps a fourth)

    threads_per_particle = 1  # the split walks (spatial-hash-layers, -rows) set more, and their own walk()

    def walk(self):
        """The walk kernel and its block size (read when called, so a test may set the module's constant)."""
        return walk_scan_emit, TPB_WALK

    def walk_blocks(self, n: int) -> int:
        """Blocks (so look-back tiles) of the walk launch."""
        per_block = self.walk()[1] // self.threads_per_particle
        return (n + per_block - 1) // per_block

    def count_scan_emit(self, frame, counts, offsets, pairs, toi):
        kernel, tpb = self.walk()
        frame.launch(kernel, self.threads_per_particle * frame.n, tpb, frame.lo, frame.hi, *frame.extra["walk"],
                     frame.excl_off, frame.excl_nbr, frame.x0, frame.x1, frame.radius, counts, offsets, pairs, toi,
                     frame.status, *frame.extra["scan"])

    def compile_examples(self):
        cells = i32(4, self.cell_columns)
        walk = (cells, i64(9), i32(4), i32(4, 3), f32(4, 6), i32(4), i32(4), i32(2))
        return {reset_frame_counters: (i32(2), i32(256), i32(256), i64(1), i32(1), i64(1), i32(1)),
                bounds_and_cell_size: (POINTS, POINTS, RADII, BOXES, BOXES, STATUS, i32(2), i32(256), i32(256), f64(2),
                                       i32(8)),
                self.hash_kernel(): (BOXES, BOXES, f64(2), cells, i32(4), i32(4), i32(8), i32(4), i32(2)),
                scatter_to_buckets: (i32(4), i32(4), i64(9), cells, BOXES, BOXES, i32(4), i32(4, 3), f32(4, 6)),
                self.walk()[0]: (BOXES, BOXES, *walk, *EXCLUSIONS, POINTS, POINTS, RADII, COUNTS, OFFSETS, *SLOTS,
                                 STATUS, i64(1), i32(1))}


METHOD = SpatialHash()
