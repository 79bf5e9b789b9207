"""The project's fixes to the CUDA simulator (``kernels.backend``): each is checked to be in force and to matter."""

import numpy as np
import pytest
from numba import cuda

from kernels import spatial_hash
from kernels.spatial_hash import block_maximum, box_meets
from kernels.backend import _SWAPPED_FOR_THE_LAUNCH, IS_SIMULATOR

pytestmark = pytest.mark.skipif(not IS_SIMULATOR, reason="fixes to the CUDA simulator only")

TPB_TEST = 32


@cuda.jit(device=True)
def _wait_at_barrier(a, i):
    cuda.syncthreads()
    return a[i]


@cuda.jit
def _calls_a_barrier(a, out):
    i = cuda.grid(1)
    if i < a.shape[0]:
        out[i] = _wait_at_barrier(a, i)


@cuda.jit
def _reverse_in_shared(a, out):
    # each thread reads what the block's mirror thread wrote: right only if every thread waits at each barrier
    shared = cuda.shared.array(TPB_TEST, np.float64)
    t = cuda.threadIdx.x
    i = cuda.grid(1)
    shared[t] = a[i]
    cuda.syncthreads()
    mirrored = shared[TPB_TEST - 1 - t]
    cuda.syncthreads()
    shared[t] = 2.0 * a[i]
    cuda.syncthreads()
    out[i] = mirrored + shared[TPB_TEST - 1 - t]


@cuda.jit
def _votes(a, counts, alls, anys):
    # three votes back to back on different questions: a thread that votes again before the others have read
    # the last vote changes their answer, so every thread's answers are kept
    i = cuda.grid(1)
    counts[i] = cuda.syncthreads_count(a[i] > 0.5)
    alls[i] = cuda.syncthreads_and(a[i] > 0.1)
    anys[i] = cuda.syncthreads_or(a[i] > 0.9)


@cuda.jit
def _where_am_i(out):
    # a 3-D block in a 3-D grid: each thread writes its indices, its lane and its global position
    x, y, z = cuda.grid(3)
    sx, sy, _ = cuda.gridsize(3)
    k = x + sx * (y + sy * z)
    out[k, 0], out[k, 1], out[k, 2] = cuda.threadIdx.x, cuda.threadIdx.y, cuda.threadIdx.z
    out[k, 3], out[k, 4], out[k, 5] = cuda.blockIdx.x, cuda.blockIdx.y, cuda.blockIdx.z
    out[k, 6] = cuda.laneid


@cuda.jit
def _one_thread_fails(log, ended, out):
    # thread 5 raises between two barriers; every other thread is waiting at one of them
    try:
        cuda.syncthreads()
        if cuda.threadIdx.x == 5:
            out[out.shape[0]] = 1.0
        cuda.syncthreads()
        ended[cuda.threadIdx.x] = 1  # no thread gets past a barrier once the block has failed
    finally:
        log[cuda.threadIdx.x] = cuda.threadIdx.x + 1  # the clean-up must run as its own thread


@cuda.jit
def _some_threads_return_first(a, out):
    # threads past the end return before the barrier; the others must still be released from it
    shared = cuda.shared.array(TPB_TEST, np.float64)
    t = cuda.threadIdx.x
    i = cuda.grid(1)
    if i >= a.shape[0]:
        return
    shared[t] = a[i]
    cuda.syncthreads()
    out[i] = shared[0]


def test_every_thread_waits_at_each_barrier(rng):
    a = rng.random(3 * TPB_TEST)
    out = np.zeros_like(a)
    _reverse_in_shared[3, TPB_TEST](a, out)
    mirror = a.reshape(3, TPB_TEST)[:, ::-1].ravel()
    np.testing.assert_array_equal(out, 3.0 * mirror)


def test_barrier_votes_count_and_agree(rng):
    a = rng.random(4 * TPB_TEST)
    a[TPB_TEST:2 * TPB_TEST] = 0.95  # a block where every thread is above every threshold
    a[2 * TPB_TEST:3 * TPB_TEST] = 0.05  # and one where none is
    counts, alls, anys = (np.zeros(4 * TPB_TEST, np.int64) for _ in range(3))
    _votes[4, TPB_TEST](a, counts, alls, anys)
    per_block = a.reshape(4, TPB_TEST)
    for got, want in ((counts, (per_block > 0.5).sum(axis=1)), (alls, (per_block > 0.1).all(axis=1)),
                      (anys, (per_block > 0.9).any(axis=1))):
        np.testing.assert_array_equal(got, np.repeat(want, TPB_TEST))  # every thread got its block's answer


def test_threads_of_a_3d_block_know_where_they_are():
    block, grid = (8, 3, 2), (2, 1, 3)
    size = np.multiply(block, grid)
    out = np.full((size.prod(), 7), -1, np.int64)
    _where_am_i[grid, block](out)
    g = np.stack(np.meshgrid(*(np.arange(s) for s in size), indexing="ij"), axis=-1).reshape(-1, 3)
    k = g[:, 0] + size[0] * (g[:, 1] + size[1] * g[:, 2])
    t, b = g % block, g // block
    lane = (t[:, 0] + block[0] * (t[:, 1] + block[1] * t[:, 2])) % 32  # 48 threads a block: lanes wrap
    np.testing.assert_array_equal(out[k], np.column_stack([t, b, lane]))


def test_a_failing_thread_ends_its_block_and_every_thread_cleans_up():
    # device arrays: kept when the launch raises (the simulator copies host arrays back only after success)
    log, ended = cuda.to_device(np.zeros(TPB_TEST, np.int64)), cuda.to_device(np.zeros(TPB_TEST, np.int64))
    with pytest.raises(IndexError, match=r"tid=\[5, 0, 0\]"):
        _one_thread_fails[1, TPB_TEST](log, ended, np.zeros(3))
    # those waiting at the first barrier and at the second were released into the abort, each as itself,
    # before the error left the launch
    np.testing.assert_array_equal(log.copy_to_host(), np.arange(1, TPB_TEST + 1))
    assert not ended.copy_to_host().any()


def _counting_thread_starts(monkeypatch):
    import threading

    started = []
    original = threading.Thread.start
    monkeypatch.setattr(threading.Thread, "start", lambda self: (started.append(self), original(self))[1])
    return started


def test_debug_mode_keeps_the_simulators_threads(monkeypatch, rng):
    started = _counting_thread_starts(monkeypatch)
    reverse_in_shared_debug = cuda.jit(debug=True, opt=False)(_reverse_in_shared.fn)
    a = rng.random(2 * TPB_TEST)
    out = np.zeros_like(a)
    reverse_in_shared_debug[2, TPB_TEST](a, out)
    np.testing.assert_array_equal(out, 3.0 * a.reshape(2, TPB_TEST)[:, ::-1].ravel())
    assert len(started) == 2 * TPB_TEST  # the simulator's own path: a thread each, traced


@cuda.jit
def _count_after_returns(n, counts):
    # threads past n return first: a vote counts only those still running (the simulator's rule)
    i = cuda.grid(1)
    if i >= n:
        return
    c = cuda.syncthreads_count(1)
    if cuda.threadIdx.x == 0:
        counts[cuda.blockIdx.x] = c


def test_a_vote_counts_only_the_threads_still_running():
    counts = np.zeros(2, np.int64)
    _count_after_returns[2, TPB_TEST](TPB_TEST + 7, counts)
    np.testing.assert_array_equal(counts, [TPB_TEST, 7])


def test_a_launch_puts_back_what_the_thread_held(monkeypatch):
    import threading

    mine = object()
    monkeypatch.setattr(threading.current_thread(), "threadIdx", mine, raising=False)
    out = np.zeros(5, np.int64)
    _some_threads_return_first[1, 8](np.arange(5.0), out)
    assert threading.current_thread().threadIdx is mine


def test_threads_that_have_returned_do_not_hold_a_barrier(rng):
    a = rng.random(TPB_TEST + 7)
    out = np.zeros_like(a)
    _some_threads_return_first[2, TPB_TEST](a, out)
    np.testing.assert_array_equal(out, np.repeat([a[0], a[TPB_TEST]], [TPB_TEST, 7]))


def test_a_launch_starts_no_os_thread(monkeypatch, rng):
    started = _counting_thread_starts(monkeypatch)
    a = rng.random(37)
    out = np.zeros_like(a)
    _calls_a_barrier[2, TPB_TEST](a, out)  # the barrier only in a device function
    np.testing.assert_array_equal(out, a)
    assert started == []


def test_an_error_names_its_thread_and_the_next_launch_runs(rng):
    import threading

    with pytest.raises(IndexError, match=r"tid=\[3, 0, 0\] ctaid=\[1, 0, 0\]"):
        _calls_a_barrier[2, TPB_TEST](np.zeros(36), np.zeros(35))  # thread 35 (3 of block 1) writes past out
    assert not hasattr(threading.current_thread(), "threadIdx")  # the block put the thread back as it was
    a = rng.random(TPB_TEST + 5)
    out = np.zeros_like(a)
    _some_threads_return_first[2, TPB_TEST](a, out)
    np.testing.assert_array_equal(out, np.repeat([a[0], a[TPB_TEST]], [TPB_TEST, 5]))


@cuda.jit
def _calls_another_module(out, calls):
    i = cuda.grid(1)
    if i < out.shape[0]:
        hits = 0
        for k in range(calls):
            if box_meets(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5 + k, 2.0, 2.0, 2.0 + k):
                hits += 1
        out[i] = hits + 1000 * i


@cuda.jit
def _block_maxima(a, out):
    # block_maximum (kernels.spatial_hash) reads cuda.blockDim and waits at barriers: it needs its module to
    # see the launch's fake cuda module, not the real one
    shared = cuda.shared.array(32, np.float64)
    i = cuda.grid(1)
    top = block_maximum(shared, cuda.threadIdx.x, a[i] if i < a.shape[0] else -1.0)
    if cuda.threadIdx.x == 0:
        out[cuda.blockIdx.x] = top


@cuda.jit
def _calls_another_module_through_its_attribute(out):
    i = cuda.grid(1)
    if i < out.shape[0]:
        out[i] = spatial_hash.bucket_of(i, 2, 3, 7)  # bucket_of is not a global of this module


def _counting_swaps(monkeypatch):
    from numba.cuda.simulator import kernel as sim

    calls = []
    original = sim.swapped_cuda_module

    def counting(fn, fake):
        calls.append(fn.__name__)
        return original(fn, fake)

    monkeypatch.setattr(sim, "swapped_cuda_module", counting)
    return calls


def test_device_calls_inside_a_launch_take_no_lock(monkeypatch):
    """The launch swaps the modules its device functions live in once; their calls (here 37 threads x 6) then
    skip the simulator's locked swap, which the simulator's own path takes on every call."""
    calls = _counting_swaps(monkeypatch)
    out = np.zeros(37, np.int64)
    _calls_another_module[2, 32](out, 6)
    np.testing.assert_array_equal(out, 1 + 1000 * np.arange(37))  # only k = 0 meets
    assert calls == ["_calls_another_module"]  # the launch's own swap of the kernel's module, none per device call
    assert spatial_hash.cuda is cuda and not _SWAPPED_FOR_THE_LAUNCH  # the real module is back after the launch


def test_a_device_function_in_another_module_sees_the_launch(monkeypatch, rng):
    calls = _counting_swaps(monkeypatch)
    a = rng.random(75)
    out = np.zeros(3)
    _block_maxima[3, 32](a, out)
    np.testing.assert_array_equal(out, [a[:32].max(), a[32:64].max(), a[64:].max()])
    assert calls == ["_block_maxima"]
    assert spatial_hash.cuda is cuda and not _SWAPPED_FOR_THE_LAUNCH


def test_a_device_function_found_another_way_still_runs(monkeypatch):
    calls = _counting_swaps(monkeypatch)
    out = np.zeros(5, np.int64)
    _calls_another_module_through_its_attribute[1, 8](out)
    np.testing.assert_array_equal(out, [spatial_hash.bucket_of.py_func(i, 2, 3, 7) for i in range(5)])
    assert calls.count("bucket_of") == 5  # the simulator's own (locked) path, one per call
    assert spatial_hash.cuda is cuda and not _SWAPPED_FOR_THE_LAUNCH


@cuda.jit
def _writes_past_the_end(out):
    out[cuda.grid(1) + out.shape[0]] = box_meets(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 2.0, 2.0, 2.0)


def test_the_modules_are_restored_when_a_kernel_raises():
    with pytest.raises(IndexError):
        _writes_past_the_end[1, 4](np.zeros(3, np.int64))
    assert spatial_hash.cuda is cuda and not _SWAPPED_FOR_THE_LAUNCH
    out = np.zeros(37, np.int64)
    _calls_another_module[2, 32](out, 2)  # and the next launch runs as before
    np.testing.assert_array_equal(out, 1 + 1000 * np.arange(37))


@cuda.jit
def _thread_zero_broadcasts(a, out, wait):
    # thread 0 writes one value for its block; the others read it, after a barrier only if ``wait``
    value = cuda.shared.array(1, np.float64)
    if cuda.threadIdx.x == 0:
        value[0] = a[cuda.blockIdx.x]
    if wait:
        cuda.syncthreads()
    out[cuda.grid(1)] = value[0]


@cuda.jit
def _reads_before_writing(out):
    # every block reads its shared array before any thread writes it, then writes it: a GPU gives garbage
    scratch = cuda.shared.array(4, np.float32)
    t = cuda.threadIdx.x
    out[cuda.grid(1)] = scratch[t]
    cuda.syncthreads()
    scratch[t] = 1.0


@cuda.jit
def _arrival(order, ticket):
    order[cuda.grid(1)] = cuda.atomic.add(ticket, 0, 1)


def test_a_missing_barrier_after_one_threads_write_shows():
    """Threads between barriers run in a seeded random order, not thread 0 first: so a block's readers of what
    thread 0 writes see it only after a barrier.  In index order (the simulator's own) the unsynchronised
    version passed."""
    a = np.arange(1.0, 4.0)
    waited, raced = (np.zeros(3 * TPB_TEST) for _ in range(2))
    _thread_zero_broadcasts[3, TPB_TEST](a, waited, True)
    _thread_zero_broadcasts[3, TPB_TEST](a, raced, False)
    np.testing.assert_array_equal(waited, np.repeat(a, TPB_TEST))
    assert np.isnan(raced).sum() > 0  # readers that ran before thread 0 found the block's poison


def test_a_block_finds_poison_in_shared_memory_it_has_not_written():
    """Each block starts with its shared arrays poisoned (NaN for floats), as a GPU gives it garbage, instead of
    the values the block before left (the simulator keeps one array a launch)."""
    out = np.zeros(3 * 4, np.float32)
    _reads_before_writing[3, 4](out)
    assert np.isnan(out).all()  # block 1 and 2 too, although block 0 wrote 1.0 there


def test_the_thread_order_is_reproducible_and_not_the_index():
    """The order is seeded by the block: the same launch twice runs its threads in the same order, which is not
    thread index order, and differs between blocks."""
    orders = []
    for _ in range(2):
        order, ticket = np.zeros(2 * TPB_TEST, np.int64), np.zeros(1, np.int64)
        _arrival[2, TPB_TEST](order, ticket)
        orders.append(order)
    np.testing.assert_array_equal(orders[0], orders[1])
    first, second = orders[0][:TPB_TEST], orders[0][TPB_TEST:] - TPB_TEST
    assert sorted(first) == list(range(TPB_TEST)) and list(first) != list(range(TPB_TEST))
    assert list(first) != list(second)


@cuda.jit
def _unguarded_count(counter):
    # each block's thread 0 reads the launch's counter, and writes it back one higher after a barrier: blocks
    # that run at once lose updates (an atomic would not)
    seen = cuda.shared.array(1, np.int64)
    if cuda.threadIdx.x == 0:
        seen[0] = counter[0]
    cuda.syncthreads()
    if cuda.threadIdx.x == 0:
        counter[0] = seen[0] + 1


@cuda.jit
def _wait_for_the_block_before(ticket, flags, spins):
    # the look-back pattern: a block takes its place from a ticket (so it waits only on blocks that started
    # before it), waits for the block before to publish, and publishes (all through atomics)
    place = cuda.shared.array(1, np.int64)
    if cuda.threadIdx.x == 0:
        place[0] = cuda.atomic.add(ticket, 0, 1)
    cuda.syncthreads()
    k = place[0]
    if cuda.threadIdx.x == 0:
        if k > 0:
            while cuda.atomic.max(flags, k - 1, 0) == 0:
                spins[k] += 1
        cuda.atomic.max(flags, k, 1)


def test_concurrent_blocks_show_a_race_between_blocks():
    """One block after another, the unguarded count is exact; with blocks resident at once (``concurrent_blocks``)
    it loses updates, as on a GPU."""
    from kernels.backend import concurrent_blocks

    counter = np.zeros(1, np.int64)
    _unguarded_count[8, 4](counter)
    assert counter[0] == 8
    counter[0] = 0
    with concurrent_blocks(resident=3):
        _unguarded_count[8, 4](counter)
    assert counter[0] < 8


def test_concurrent_blocks_let_a_block_wait_for_another():
    """A block that waits on another through an atomic really waits when blocks run at once (never one after
    another: there the block before has always finished); the ticket keeps it from waiting on one not yet
    started, so it cannot deadlock however few are resident."""
    from kernels.backend import concurrent_blocks

    spins = []
    for resident, concurrent in [(1, False), (2, True), (5, True)]:
        ticket, flags, spun = np.zeros(1, np.int64), np.zeros(6, np.int64), np.zeros(6, np.int64)
        if concurrent:
            with concurrent_blocks(resident=resident, seed=3):
                _wait_for_the_block_before[6, 4](ticket, flags, spun)
        else:
            _wait_for_the_block_before[6, 4](ticket, flags, spun)
        assert flags.all() and ticket[0] == 6
        spins.append(int(spun.sum()))
    assert spins[0] == 0 and spins[1] > 0 and spins[2] > 0
    with pytest.raises(ValueError, match="resident"):
        with concurrent_blocks(resident=0):
            pass
