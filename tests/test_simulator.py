"""The project's fixes to the CUDA simulator (``kernels._backend``): each is checked to be in force and to matter."""

import sys

import numpy as np
import pytest
from numba import cuda

from kernels import count, scan, spatial_hash
from kernels.spatial_hash import block_maximum, box_meets
from kernels._backend import (_SWAPPED_FOR_THE_LAUNCH, IS_SIMULATOR, SIMULATOR_BARRIER_SWITCH_S,
                              SIMULATOR_LAUNCH_SWITCH_S, _uses_barriers)

pytestmark = pytest.mark.skipif(not IS_SIMULATOR, reason="fixes to the CUDA simulator only")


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
def _reads_the_switch_interval(out):
    # simulator only: the kernel body is Python, so it can report the interpreter's setting
    if cuda.grid(1) == 0:
        out[0] = sys.getswitchinterval()


@cuda.jit
def _reads_the_switch_interval_at_a_barrier(out):
    cuda.syncthreads()
    if cuda.grid(1) == 0:
        out[0] = sys.getswitchinterval()


def test_barriers_are_found_directly_and_through_device_functions():
    assert _uses_barriers(scan.scan_blocks.fn)  # syncthreads in the kernel itself
    assert _uses_barriers(_calls_a_barrier.fn)  # only in a device function it calls
    assert not _uses_barriers(count.count_balanced.fn)
    assert not _uses_barriers(count.count_unbalanced.fn)


def test_each_kernel_runs_under_the_interval_that_suits_it():
    before = sys.getswitchinterval()
    assert before not in (SIMULATOR_LAUNCH_SWITCH_S, SIMULATOR_BARRIER_SWITCH_S)
    out = np.zeros(1)
    _reads_the_switch_interval[1, 33](out)
    assert out[0] == pytest.approx(SIMULATOR_LAUNCH_SWITCH_S)  # kept in whole microseconds
    _reads_the_switch_interval_at_a_barrier[1, 33](out)
    assert out[0] == pytest.approx(SIMULATOR_BARRIER_SWITCH_S)
    _calls_a_barrier[1, 1](np.zeros(1), np.zeros(1))  # the barrier only in a device function
    assert _calls_a_barrier._uses_barriers
    assert sys.getswitchinterval() == before  # restored after the launches
    a = np.arange(37, dtype=np.float64)
    res = np.zeros_like(a)
    _calls_a_barrier[2, 32](a, res)  # the device function's barrier still works
    np.testing.assert_array_equal(res, a)


def test_the_interval_is_restored_when_a_kernel_raises():
    before = sys.getswitchinterval()
    with pytest.raises(IndexError):
        _reads_the_switch_interval[1, 4](np.zeros(0))
    assert sys.getswitchinterval() == before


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
