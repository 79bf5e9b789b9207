"""The end of a cloth step, kernel by kernel, against numpy: the fail-safe (``freeze_colliding``, ``apply_freeze``)
and the count of end-of-step overlaps (``count_end_overlaps``).

Whole-step tests see these only through their counts, which in a step that works are 0 on the device and 0 in
the twin alike, so a fail-safe that never freezes or a count that never counts would pass them.  Here each gets
hand-made pairs of every kind, an awkward number of them, and slots past the count that must be left alone.
"""

import numpy as np
from numba import cuda

from kernels.inputs import blocks_for
from kernels.cloth.response import apply_freeze, count_end_overlaps, freeze_colliding

TPB = 32


def _pairs(rng, n, m):
    """m distinct pairs (i < j) of n particles, in random order."""
    i, j = np.triu_indices(n, 1)
    pick = rng.choice(len(i), m, replace=False)
    return np.stack([i[pick], j[pick]], 1).astype(np.int32)


def test_the_fail_safe_freezes_both_free_particles_of_every_pair_still_colliding(rng):
    """40 pairs (2k, 2k + 1) of fixed kinds (every third begins overlapping, every other still collides, every
    fifth particle pinned), 6 more pairs between random particles (a particle in two pairs), and slots past the
    count holding garbage that would freeze."""
    n_pairs, n_extra, capacity = 40, 6, 64
    m = n_pairs + n_extra  # neither a multiple of the block nor the capacity
    n = 2 * n_pairs + 3
    radius = rng.uniform(0.02, 0.05, n).astype(np.float32)
    x0 = (rng.uniform(-0.3, 0.3, (n, 3)) + 2.0 * np.arange(n)[:, None] * [1, 0, 0]).astype(np.float32)
    pairs = np.zeros((capacity, 2), np.int32)
    pairs[:n_pairs] = np.stack([np.arange(0, 2 * n_pairs, 2), np.arange(1, 2 * n_pairs, 2)], 1)
    pairs[n_pairs:] = _pairs(rng, n, capacity - n_pairs)
    for k in range(0, n_pairs, 3):  # begins the step overlapping: the rounds separate it a step at a time
        i, j = pairs[k]
        x0[j] = x0[i] + np.float32(0.5) * (radius[i] + radius[j]) * np.array([1, 0, 0], np.float32)
    x1 = (x0 + rng.normal(0, 0.05, (n, 3))).astype(np.float32)
    toi = np.where(np.arange(capacity) % 2 == 0, rng.uniform(0, 1, capacity), np.inf).astype(np.float32)
    toi[m:] = 0.5  # past the count
    inv_mass = np.where(np.arange(n) % 5 == 0, 0.0, 1.0).astype(np.float32)  # pinned particles never freeze
    d0 = np.linalg.norm(x0[pairs[:, 0]].astype(np.float64) - x0[pairs[:, 1]], axis=1)
    apart = d0 >= radius[pairs[:, 0]] + radius[pairs[:, 1]]
    want = np.zeros(n, bool)
    for k in np.flatnonzero((toi[:m] <= 1) & apart[:m]):
        want[pairs[k]] = True
    want &= inv_mass > 0
    assert want.sum() >= 10 and (~apart[:n_pairs]).sum() == 14  # every kind is in play
    assert not want[pairs[m:]].all()  # the garbage past the count would freeze particles the rest does not

    frozen = cuda.to_device(np.zeros(n, np.int32))
    m_of = cuda.to_device(np.array([0, m], np.int64))
    freeze_colliding[blocks_for(capacity, TPB), TPB](cuda.to_device(x0), cuda.to_device(pairs), cuda.to_device(toi),
                                                     m_of, cuda.to_device(inv_mass), cuda.to_device(radius), frozen)
    np.testing.assert_array_equal(frozen.copy_to_host().astype(bool), want)

    d_x1, stats = cuda.to_device(x1), cuda.to_device(np.zeros(4, np.int64))
    apply_freeze[blocks_for(n, TPB), TPB](cuda.to_device(x0), d_x1, frozen, stats, 1)
    got = d_x1.copy_to_host()
    np.testing.assert_array_equal(got[want], x0[want])  # frozen: back to the start, which was collision-free
    np.testing.assert_array_equal(got[~want], x1[~want])  # the others keep their end position
    assert stats.copy_to_host().tolist() == [0, int(want.sum()), 0, 0]
    assert not frozen.copy_to_host().any()  # cleared for the next step


def test_end_of_step_overlaps_count_the_pairs_that_were_apart_and_end_inside(rng):
    """Pairs (2k, 2k + 1), no particle in two, of four kinds; contact distance r = 0.5, whose square is exact in
    float32, so that 'exactly touching' is a testable case: touching counts as apart, not as inside."""
    n_pairs, m = 37, 34  # three slots past the count, which must not be counted
    radius = np.full(2 * n_pairs, 0.25, np.float32)
    offsets = {  # kind: (j - i at the start, j - i at the end)
        "apart, then inside": ([3.0, 0, 0], [0.3, 0, 0]),  # counts
        "inside from the start": ([0.2, 0, 0], [0.3, 0, 0]),  # being separated: not a new overlap
        "touching, then touching": ([0.5, 0, 0], [0, 0.5, 0]),  # never inside
        "touching, then inside": ([0, 0, 0.5], [0, 0.25, 0]),  # counts
        "apart throughout": ([3.0, 0, 0], [0, 0, 2.0]),
    }
    names = list(offsets)
    kind = np.concatenate([np.arange(len(names)), rng.integers(0, len(names), m - len(names))])
    rng.shuffle(kind)  # every kind among the counted slots, in a random order
    kind = np.concatenate([kind, np.zeros(n_pairs - m, int)])  # past the count: pairs that would count
    # positions on a grid of 1/8: every difference below is exact in float32, "exactly touching" included
    base0 = np.column_stack([10.0 * np.arange(n_pairs), rng.integers(-40, 40, (n_pairs, 2)) / 8])
    base1 = base0 + rng.integers(-3, 4, base0.shape) / 8
    x0, x1 = np.zeros((2 * n_pairs, 3), np.float32), np.zeros((2 * n_pairs, 3), np.float32)
    x0[0::2], x1[0::2] = base0, base1
    x0[1::2] = x0[0::2] + np.array([offsets[names[k]][0] for k in kind], np.float32)
    x1[1::2] = x1[0::2] + np.array([offsets[names[k]][1] for k in kind], np.float32)
    pairs = np.stack([np.arange(0, 2 * n_pairs, 2), np.arange(1, 2 * n_pairs, 2)], 1).astype(np.int32)
    counted = {"apart, then inside", "touching, then inside"}
    want = sum(names[k] in counted for k in kind[:m])
    # the same from the float32 positions, the way the kernel measures (squared distances against r * r)
    y0, y1 = x0.astype(np.float64), x1.astype(np.float64)
    d0 = np.sum((y0[0::2] - y0[1::2]) ** 2, axis=1)[:m]
    d1 = np.sum((y1[0::2] - y1[1::2]) ** 2, axis=1)[:m]
    assert want == int(np.sum((d0 >= 0.25) & (d1 < 0.25))) >= 3
    stats = cuda.to_device(np.zeros(4, np.int64))
    count_end_overlaps[blocks_for(n_pairs, TPB), TPB](cuda.to_device(x0), cuda.to_device(x1), cuda.to_device(pairs),
                                                      cuda.to_device(np.array([0, m], np.int64)),
                                                      cuda.to_device(radius), stats, 2)
    assert stats.copy_to_host().tolist() == [0, 0, want, 0]
