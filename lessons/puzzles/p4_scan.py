"""Puzzle 4: the exclusive scan, one block at a time (lesson 5): counts to output slots.

Each block of ``TPB_SCAN`` threads scans its ``TPB_SCAN`` values of ``values[0:n_values]``, padded
with zeros past the end, in shared memory, and writes the *exclusive* prefix sums (each entry gets
the sum of the entries before it in its block) to ``out`` (which has n_values + 1 entries, so the
padded entry at n_values, the last one written, gets its block's running total) and the block's sum
to ``block_totals[blockIdx.x]``.  (``kernels.scan.exclusive_scan`` then scans the block totals the
same way and adds them back: that second level is not part of this puzzle.)

A shared array is declared on its own line:
``buf = cuda.shared.array(TPB_SCAN, dtype=np.int64)``.  Hillis-Steele takes log2(TPB_SCAN) steps: at
step d every thread adds the entry d places to its left, and no thread may overwrite an entry
before every other thread has read it (two buffers, or a barrier between the read and the write:
``cuda.syncthreads()``, reached by every thread of the block).

Spec: ``out[g]`` = sum of values[b * TPB_SCAN : g] for g in block b, for every g <= n_values;
``block_totals[b]`` = sum of block b's values.  The cost table counts shared loads and stores apart.
"""

import numpy as np
from numba import cuda

from kernels import scan as solution
from kernels.scan import TPB_SCAN
from lessons.puzzles._check import Case, Puzzle



@cuda.jit
def scan_blocks(values, n_values, out, block_totals):
    tid = cuda.threadIdx.x
    g = cuda.blockIdx.x * TPB_SCAN + tid
    # FILL ME IN, roughly 18 lines: load values[g] (0 past n_values) into shared memory, scan it in
    # log2(TPB_SCAN) steps, write the exclusive sum to out[g] (g <= n_values) and the block's total
    pass


def make_case(rng, n_values):
    values = rng.integers(0, 5, n_values).astype(np.int32)
    values[rng.integers(n_values)] = rng.integers(1, 5)  # never all zero
    blocks = -(-(n_values + 1) // TPB_SCAN)
    args = dict(values=values, n_values=n_values, out=np.full(n_values + 1, -1, np.int64),
                block_totals=np.full(blocks, -1, np.int64))
    return Case(n_values, args, ("out", "block_totals"), threads=blocks * TPB_SCAN, block=TPB_SCAN,
                what=f"n_values = {n_values} ({blocks} block{'s' if blocks > 1 else ''})")


def spec(case):
    n = case.args["n_values"]
    padded = np.zeros(len(case.args["block_totals"]) * TPB_SCAN, np.int64)
    padded[:n] = case.args["values"]
    blocks = padded.reshape(-1, TPB_SCAN)
    exclusive = (np.cumsum(blocks, axis=1) - blocks).reshape(-1)
    return {"out": exclusive[:n + 1], "block_totals": blocks.sum(axis=1)}


def sizes(rng):
    """One block, two blocks, three blocks of TPB_SCAN (kernels/scan.py's simulator block); odd and even; never
    a multiple of the block (n_values + 1 neither)."""
    t = TPB_SCAN
    spans = ((t // 2, t - 1, 1), (t + 1, 2 * t - 1, 0), (2 * t + 1, 3 * t - 1, int(rng.integers(2))))
    return [int(rng.choice([n for n in range(lo, hi) if n % 2 == parity and n % t and (n + 1) % t]))
            for lo, hi, parity in spans]


PUZZLE = Puzzle(
    name="scan", title="the exclusive scan of one block, in shared memory (Hillis-Steele)",
    kernel=scan_blocks, solution=solution.scan_blocks,
    make_case=make_case, spec=spec,
    visible=lambda: [make_case(np.random.default_rng(7), 11)],
    sizes=sizes,
    explain="out[g] = sum of the values before g in its block (zero past n_values); block_totals[b] = the block's sum",
)
