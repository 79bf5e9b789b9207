"""The project's fixes to the CUDA simulator (``kernels._backend``): each is checked to be in force and to matter."""

import sys

import numpy as np
import pytest
from numba import cuda

from kernels import count, scan
from kernels._backend import IS_SIMULATOR, SIMULATOR_BARRIER_SWITCH_S, SIMULATOR_LAUNCH_SWITCH_S, _uses_barriers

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
