"""validation.bench.walk_reads: the host-side count of what each spatial-hash walk reads."""

import numpy as np
import pytest

import kernels
from validation.bench import walk_reads


@pytest.mark.parametrize("scene", ["flat", "folded"])
def test_the_counts_follow_the_walks(scene):
    """Four walks a frame, with their chains (27; 5, 9, 4); a walk reads at least the particle itself and both sides
    of each candidate pair (the count pass's, float64 boxes aside, on the same frame); a warp loads at most two
    bounds a chain a particle and writes between 1 and 32 lines."""
    rows = walk_reads.count(scene, 300)
    assert [r["lookups"] for r in rows] == [27, 5, 9, 4]
    x0, x1 = walk_reads.frame(scene, 300)
    pairs = kernels.detect(x0, x1, walk_reads.RADIUS, method="balanced").candidates
    floor = 1 + 2 * len(pairs) / len(x0)
    assert len(pairs) > 0
    for r in rows:  # half the shell reads each pair from one side: the particle and one side of each pair
        least = (1 + len(pairs) / len(x0)) if "half" in r["method"] else floor
        assert r["entries"] >= least * (1 - 1e-3), (r, least)
        assert 1 <= r["scatter_lines"] <= 32 and r["bounds_a_warp"] <= 2 * r["lookups"] * 32


def test_the_runs_scatter_coalesces_on_a_sheet_whose_rows_run_along_x():
    """The row hash puts a row's neighbouring cells in neighbouring buckets, so the counting sort's scatter of a
    sheet whose grid rows run along x writes a few lines a warp where the cell hash writes about one a particle:
    the prediction the GPU profile is to check."""
    rows = {r["method"]: r for r in walk_reads.count("flat", 4000)}
    assert rows["spatial-hash-runs, half shell"]["scatter_lines"] * 3 < rows["spatial-hash"]["scatter_lines"]


def test_a_wrapped_run_counts_both_of_its_ranges():
    start = np.array([0, 2, 3, 7, 9])  # four buckets holding 2, 1, 4, 2 entries
    got = walk_reads.run_entries(start, np.array([0, 2, 3]), 3, 4)
    np.testing.assert_array_equal(got, [7, 4 + 2 + 2, 2 + 2 + 1])


def test_refuses_an_unknown_scene():
    with pytest.raises(SystemExit):
        walk_reads.main(["--scenes", "wavy", "--sizes", "100"])


@pytest.mark.parametrize("scene, n", [("flat", 24000), ("folded", 24000), ("flat", 96000)])
def test_the_row_hash_spreads_rows_as_well_as_the_cell_hash(scene, n):
    """The runs read about the entries the 27 buckets do: rows hashed without mixing fall on a lattice of the
    table (cy * 19349663 mod T) and the flat 24K sheet read 31.7 entries a particle against the cell hash's 19.5."""
    rows = {r["method"]: r for r in walk_reads.count(scene, n)}
    assert rows["spatial-hash-runs, all 27 cells"]["entries"] <= 1.15 * rows["spatial-hash"]["entries"], rows
    assert rows["spatial-hash-runs, half shell"]["entries"] <= 0.65 * rows["spatial-hash"]["entries"], rows
