"""The project's fixes to the CUDA simulator (``kernels._backend``): each is checked to be in force and to matter."""

import numpy as np
import pytest
from numba import cuda

from kernels import spatial_hash
from kernels.spatial_hash import block_maximum, box_meets
from kernels._backend import _SWAPPED_FOR_THE_LAUNCH, IS_SIMULATOR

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
def _votes(a, threshold, counts, alls, anys):
    i = cuda.grid(1)
    above = a[i] > threshold
    c = cuda.syncthreads_count(above)
    every = cuda.syncthreads_and(above)
    some = cuda.syncthreads_or(above)
    if cuda.threadIdx.x == 0:
        counts[cuda.blockIdx.x] = c
        alls[cuda.blockIdx.x] = every
        anys[cuda.blockIdx.x] = some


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
    a[TPB_TEST:2 * TPB_TEST] = 2.0  # a block where every thread is above
    a[2 * TPB_TEST:3 * TPB_TEST] = -1.0  # and one where none is
    counts, alls, anys = np.zeros(4, np.int64), np.zeros(4, np.int64), np.zeros(4, np.int64)
    _votes[4, TPB_TEST](a, 0.5, counts, alls, anys)
    above = (a > 0.5).reshape(4, TPB_TEST)
    np.testing.assert_array_equal(counts, above.sum(axis=1))
    np.testing.assert_array_equal(alls, above.all(axis=1))
    np.testing.assert_array_equal(anys, above.any(axis=1))


def test_threads_that_have_returned_do_not_hold_a_barrier(rng):
    a = rng.random(TPB_TEST + 7)
    out = np.zeros_like(a)
    _some_threads_return_first[2, TPB_TEST](a, out)
    np.testing.assert_array_equal(out, np.repeat([a[0], a[TPB_TEST]], [TPB_TEST, 7]))


def test_a_launch_starts_no_os_thread(monkeypatch, rng):
    import threading

    started = []
    original = threading.Thread.start
    monkeypatch.setattr(threading.Thread, "start", lambda self: (started.append(self), original(self))[1])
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
