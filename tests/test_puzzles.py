"""The collision puzzles: every solution (the project's own kernel) passes its checker, every blank puzzle
fails it, and kernels that are wrong in the ways students get them wrong are rejected."""

import importlib
import inspect
import math

import numpy as np
import pytest
from numba import cuda

import kernels
from kernels.count import is_candidate, num_partners_balanced, partner
from kernels.emit import write_pair
from kernels.spatial_hash import bucket_of

pytestmark = pytest.mark.skipif(not kernels.IS_SIMULATOR, reason="the puzzles count loads in the CUDA simulator")
if kernels.IS_SIMULATOR:
    from lessons.puzzles import _check


def puzzles():
    from lessons.puzzles.__main__ import load_all

    return {p.name: p for p in load_all()}


def quiet_check(puzzle, kernel, seed):
    from lessons.puzzles._check import check

    lines = []
    ok = check(puzzle, kernel, seed, out=lines.append)
    return ok, "\n".join(lines)


def test_every_solution_passes_and_every_blank_fails(rng):
    from lessons.puzzles.__main__ import MODULES

    found = puzzles()
    assert len(found) == len(MODULES) == 8
    seed = int(rng.integers(2**32))
    for name, puzzle in found.items():
        ok, text = quiet_check(puzzle, puzzle.solution, seed)
        assert ok, f"the solution of {name} fails its own checker (seed {seed}):\n{text}"
        assert "yours vs spec" in text
        assert "loads" in text and "stores" in text  # the per-thread cost is printed
        ok, text = quiet_check(puzzle, puzzle.kernel, seed)
        assert not ok, f"the blank puzzle {name} passes: its checker cannot fail\n{text}"
        assert "FILL ME IN" in importlib.import_module(puzzle.kernel.__module__).__doc__ + open(
            importlib.import_module(puzzle.kernel.__module__).__file__).read()


def test_the_solutions_are_the_projects_kernels():
    """Never a copy: each solution is the kernel object kernels/ defines."""
    import kernels.bounds
    import kernels.count
    import kernels.emit
    import kernels.scan
    import kernels.toi

    found = puzzles()
    assert found["count_balanced"].solution is kernels.count.count_balanced
    assert found["count_unbalanced"].solution is kernels.count.count_unbalanced
    assert found["scan"].solution is kernels.scan.scan_blocks
    assert found["emit_paper"].solution is kernels.emit.emit_paper
    assert found["emit_direct"].solution is kernels.emit.emit_direct
    assert found["toi"].solution is kernels.toi.toi_kernel
    assert found["bounds"].solution is kernels.bounds.swept_sphere_bounds
    # the spatial hash's walk has no kernel of its own (walk_scan_emit fuses it with the scan and the emit): a
    # thin kernel calls the project's device function
    from lessons.puzzles import _solutions

    assert found["grid_walk"].solution is _solutions.count_grid
    assert "neighbour_hits(" in inspect.getsource(_solutions.count_grid.py_func)


# --- wrong kernels, each as a student might write it (module level: the simulator needs that) ------------

@cuda.jit
def balanced_count_forgetting_even_n(lo, hi, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i < n:
        hits = 0
        for k in range(1, (n - 1) // 2 + 1):  # never takes the shared offset n / 2 of even n
            if is_candidate(lo, hi, excl_off, excl_nbr, i, partner(i, k, n)):
                hits += 1
        counts[i] = hits


@cuda.jit
def unbalanced_count_without_the_bounds_guard(lo, hi, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    n = lo.shape[0]
    hits = 0
    for j in range(i + 1, n):
        if is_candidate(lo, hi, excl_off, excl_nbr, i, j):
            hits += 1
    counts[i] = hits  # threads past n write past the end


@cuda.jit
def direct_emit_writing_pairs_unordered(lo, hi, x0, x1, radius, excl_off, excl_nbr, offsets, pairs, toi, status):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i < n:
        s = offsets[i]
        for k in range(1, num_partners_balanced(i, n) + 1):
            j = partner(i, k, n)
            if is_candidate(lo, hi, excl_off, excl_nbr, i, j):
                write_pair(x0, x1, radius, i, j, s, pairs, toi)
                pairs[s, 0] = i  # (i, j), not (min, max)
                pairs[s, 1] = j
                s += 1


@cuda.jit
def textbook_toi(d0, dv, r, out):
    k = cuda.grid(1)
    if k < d0.shape[0]:
        a = dv[k, 0] * dv[k, 0] + dv[k, 1] * dv[k, 1] + dv[k, 2] * dv[k, 2]
        b = d0[k, 0] * dv[k, 0] + d0[k, 1] * dv[k, 1] + d0[k, 2] * dv[k, 2]
        c = d0[k, 0] * d0[k, 0] + d0[k, 1] * d0[k, 1] + d0[k, 2] * d0[k, 2] - r * r
        t = math.inf
        if c <= 0:
            t = 0.0
        elif b < 0 and a > 0 and b * b - a * c >= 0:
            root = np.float32((-b - math.sqrt(b * b - a * c)) / a)  # float32, as on the device
            if root <= 1:
                t = root
        out[k] = t


@pytest.mark.parametrize("name, wrong, says", [
    ("count_balanced", balanced_count_forgetting_even_n, "differ"),
    ("count_unbalanced", unbalanced_count_without_the_bounds_guard, "outside the array"),
    ("emit_direct", direct_emit_writing_pairs_unordered, "pairs:"),
    ("toi", textbook_toi, "out:"),
])
def test_a_wrong_kernel_is_rejected(name, wrong, says, rng):
    ok, text = quiet_check(puzzles()[name], wrong, int(rng.integers(2**32)))
    assert not ok and says in text, text


def test_the_command_line(capsys):
    from lessons.puzzles.__main__ import main

    assert main(["--solutions", "count_balanced", "--seed", "5"]) == 0
    assert "PASS count_balanced" in capsys.readouterr().out
    assert main(["3"]) == 1  # a blank puzzle, by number
    assert "still to solve" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_:
        main(["no_such_puzzle"])
    assert exit_.value.code == 2


@cuda.jit
def grid_walk_without_the_own_cell_check(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket,
                                         big_ids, counters, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    if i < lo.shape[0]:
        mask = bucket_start.shape[0] - 2
        hits = 0
        if bucket[i] >= 0:
            for dz in range(-1, 2):
                for dy in range(-1, 2):
                    for dx in range(-1, 2):
                        b = bucket_of(cells[i, 0] + dx, cells[i, 1] + dy, cells[i, 2] + dz, mask)
                        for q in range(bucket_start[b], bucket_start[b + 1]):
                            j = sorted_id[q]  # counted once per visited cell that hashes to its bucket
                            if j > i and is_candidate(lo, hi, excl_off, excl_nbr, i, j):
                                hits += 1
        for q in range(counters[1]):
            j = big_ids[q]
            if j != i and (bucket[i] >= 0 or j > i) and is_candidate(lo, hi, excl_off, excl_nbr, i, j):
                hits += 1
        counts[i] = hits


@cuda.jit
def grid_walk_forgetting_the_big_boxes(lo, hi, cells, bucket_start, sorted_id, sorted_cells, sorted_boxes, bucket,
                                       big_ids, counters, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    if i < lo.shape[0]:
        mask = bucket_start.shape[0] - 2
        hits = 0
        if bucket[i] >= 0:
            for dz in range(-1, 2):
                for dy in range(-1, 2):
                    for dx in range(-1, 2):
                        qx, qy, qz = cells[i, 0] + dx, cells[i, 1] + dy, cells[i, 2] + dz
                        b = bucket_of(qx, qy, qz, mask)
                        for q in range(bucket_start[b], bucket_start[b + 1]):
                            j = sorted_id[q]
                            if (j > i and sorted_cells[q, 0] == qx and sorted_cells[q, 1] == qy
                                    and sorted_cells[q, 2] == qz and is_candidate(lo, hi, excl_off, excl_nbr, i, j)):
                                hits += 1
        counts[i] = hits


@cuda.jit
def bounds_rounded_to_nearest(x0, x1, radius, lo, hi, status):
    i = cuda.grid(1)
    if i < x0.shape[0]:
        for axis in range(3):
            lo[i, axis] = min(x0[i, axis], x1[i, axis]) - radius[i]  # no pad: float32 may round inward
            hi[i, axis] = max(x0[i, axis], x1[i, axis]) + radius[i]


@pytest.mark.parametrize("name, wrong", [
    ("grid_walk", grid_walk_without_the_own_cell_check),
    ("grid_walk", grid_walk_forgetting_the_big_boxes),
    ("bounds", bounds_rounded_to_nearest),
])
def test_more_wrong_kernels_are_rejected(name, wrong, rng):
    ok, text = quiet_check(puzzles()[name], wrong, int(rng.integers(2**32)))
    assert not ok and "FAIL" in text, text


@cuda.jit
def _who_counts(out):
    out[cuda.grid(1)] = _check.Tally.thread()  # simulator only: a kernel body is Python


@pytest.mark.parametrize("debug", [False, True], ids=["greenlets", "debug threads"])
def test_the_checker_knows_each_thread(debug):
    """The checker counts per global thread index, whether the block runs as greenlets or, in the
    simulator's debug mode, on the simulator's own threads."""
    kernel = cuda.jit(debug=True, opt=False)(_who_counts.fn) if debug else _who_counts
    out = np.full(45, -1, np.int64)
    kernel[3, 15](out)
    np.testing.assert_array_equal(out, np.arange(45))
    assert _check.Tally.thread() is None  # the host is not a simulated thread
