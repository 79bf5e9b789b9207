"""Stage 3: exclusive prefix sum of the counts, on the device, for any n.

``offsets[i]`` is the first output slot of primitive i and ``offsets[n]`` is the
total m, so the host reads back one number to size the output (the paper read
the whole count buffer back instead).

Classic three-phase multi-block scan:

1. ``scan_blocks``: each block scans its TPB_SCAN elements in shared memory
   (Hillis-Steele, log2(TPB) steps) and writes its block total;
2. the block totals are scanned by the same routine, recursively, until they fit
   in one block;
3. ``add_block_offsets`` adds each block's scanned total to its elements.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

from ._backend import IS_SIMULATOR, barrier_friendly_simulator

# The simulator runs a Python thread per CUDA thread and pays for every barrier,
# so it gets smaller blocks; results do not depend on the block size.
TPB_SCAN = 64 if IS_SIMULATOR else 256


@cuda.jit
def scan_blocks(values, n_values, out, block_totals):
    """Exclusive scan of ``values[0:n_values]`` padded with one zero, per block.

    ``out`` has n_values + 1 entries, so the last one ends up as the total.
    """
    buf = cuda.shared.array(TPB_SCAN, dtype=np.int64)
    tmp = cuda.shared.array(TPB_SCAN, dtype=np.int64)
    tid = cuda.threadIdx.x
    g = cuda.blockIdx.x * TPB_SCAN + tid
    v = values[g] if g < n_values else 0
    buf[tid] = v
    cuda.syncthreads()
    step = 1
    while step < TPB_SCAN:
        if tid >= step:
            tmp[tid] = buf[tid] + buf[tid - step]
        else:
            tmp[tid] = buf[tid]
        cuda.syncthreads()
        buf[tid] = tmp[tid]
        cuda.syncthreads()
        step *= 2
    if g <= n_values:
        out[g] = buf[tid] - v  # inclusive -> exclusive
    if tid == TPB_SCAN - 1:
        block_totals[cuda.blockIdx.x] = buf[tid]


@cuda.jit
def add_block_offsets(out, block_offsets):
    g = cuda.grid(1)
    if g < out.shape[0]:
        out[g] += block_offsets[g // TPB_SCAN]


def exclusive_scan(d_values, n_values, workspace=None, name: str = "offsets", stream=0):
    """Device array of n_values + 1 int64 offsets; ``[-1]`` is the sum. No host round trip.

    With a ``Workspace`` (``kernels.workspace``) the buffers are reused between calls under ``name``;
    the launches go to ``stream`` (a graph under construction, for ``kernels.frame_graph``).
    """
    with barrier_friendly_simulator():
        return _exclusive_scan(d_values, n_values, workspace, name, stream)


def _buffer(workspace, name, size, dtype):
    if workspace is None:
        return cuda.device_array(size, dtype=dtype)
    return workspace.array(name, size, dtype)


def _exclusive_scan(d_values, n_values, workspace, name, stream):
    d_out = _buffer(workspace, name, n_values + 1, np.int64)
    n_blocks = (n_values + 1 + TPB_SCAN - 1) // TPB_SCAN
    d_totals = _buffer(workspace, name + "/totals", n_blocks, np.int64)
    scan_blocks[n_blocks, TPB_SCAN, stream](d_values, n_values, d_out, d_totals)
    if n_blocks > 1:
        # block b's offset is the exclusive scan of the totals before it
        d_block_offsets = _exclusive_scan(d_totals, n_blocks, workspace, name + "/level", stream)
        add_block_offsets[n_blocks, TPB_SCAN, stream](d_out, d_block_offsets)
    return d_out
