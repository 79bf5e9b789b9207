"""Pick the CUDA backend before numba is imported.

Numba decides once, at its first import, whether ``numba.cuda`` is the real CUDA
target or the CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``).  So the choice has to
be made *before* anything imports numba, which is why ``kernels/__init__.py``
imports this module first.

Rules, in order:

1. ``NUMBA_ENABLE_CUDASIM`` set by the user (to anything) is respected.
2. numba already imported: whatever it chose stands (we cannot change it).
3. Otherwise we ask the CUDA driver directly (``libcuda`` through ctypes, no
   numba involved) whether a GPU is present; if not, we turn the simulator on,
   so every script in this project runs on a CPU-only machine unchanged.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys


def _driver_sees_a_gpu() -> bool:
    for name in ("libcuda.so.1", "libcuda.so", "nvcuda.dll"):
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            continue
        try:
            if lib.cuInit(0) != 0:
                return False
            count = ctypes.c_int(0)
            if lib.cuDeviceGetCount(ctypes.byref(count)) != 0:
                return False
            return count.value > 0
        except AttributeError:
            return False
    return False


FELL_BACK_TO_SIMULATOR = False
if "NUMBA_ENABLE_CUDASIM" not in os.environ and "numba" not in sys.modules:
    if not _driver_sees_a_gpu():
        os.environ["NUMBA_ENABLE_CUDASIM"] = "1"
        FELL_BACK_TO_SIMULATOR = True

import numpy as _np  # noqa: E402

if not hasattr(_np, "row_stack"):
    # numpy 2.5 removed row_stack; numba-cuda 0.30.4 still registers an overload
    # for it while compiling its first kernel (seen on the GPU image, numpy 2.5.2).
    _np.row_stack = _np.vstack

import numba  # noqa: E402  (must come after the choice above)
from numba import cuda  # noqa: E402

IS_SIMULATOR: bool = bool(numba.config.ENABLE_CUDASIM)


def _patch_simulator_shared_arrays() -> None:
    """Make the simulator's ``cuda.shared.array`` thread-safe.

    numba-cuda 0.30.4's simulator finds a block's shared array with an unlocked
    check-then-insert on a dict keyed by the calling line.  Two threads of one
    block can both miss and each allocate their own "shared" array; the scan
    then reads another thread's never-written buffer and returns garbage (seen
    here: about one launch in a few thousand, more with a short GIL switch
    interval).  Same key, same semantics, under a lock.
    """
    import threading

    import numpy as np
    from numba.cuda.simulator import kernelapi

    lock = threading.Lock()
    original = kernelapi.FakeCUDAShared.array

    def array(self, shape, dtype, alignment=None):
        if isinstance(dtype, kernelapi.types.Type):
            dtype = kernelapi.numpy_support.as_dtype(dtype)
        if shape == 0 or alignment is not None:
            # dynamic shared memory; the simulator reads dtype.itemsize, so it needs a dtype instance
            return original(self, shape, np.dtype(dtype), alignment)
        caller = sys._getframe(1)
        key = (caller.f_code.co_filename, caller.f_lineno)
        with lock:
            res = self._allocations.get(key)
            if res is None:
                res = self._allocations[key] = np.empty(shape, dtype)
        return res

    kernelapi.FakeCUDAShared.array = array


# the switch interval for a simulated launch of a kernel without barriers: longer than one simulated thread's
# work, so that no thread is pre-empted inside the simulator's per-module lock (see below)
SIMULATOR_LAUNCH_SWITCH_S = 0.05
# and for one with barriers: short, so that a thread released from a barrier soon gets the GIL back from the
# scheduler's polling loop (about 5x faster than the default for the scans)
SIMULATOR_BARRIER_SWITCH_S = 1e-4
_BARRIER_NAMES = frozenset({"syncthreads", "syncthreads_count", "syncthreads_and", "syncthreads_or"})


def _uses_barriers(fn, seen=None) -> bool:
    """Whether a kernel's Python function, or a device function it calls (found by name), waits at a barrier."""
    from numba.cuda.simulator.kernel import FakeCUDAKernel

    seen = set() if seen is None else seen
    if id(fn) in seen:
        return False
    seen.add(id(fn))
    codes = [fn.__code__]
    while codes:
        code = codes.pop()
        if _BARRIER_NAMES & set(code.co_names):
            return True
        codes.extend(c for c in code.co_consts if hasattr(c, "co_names"))
        for name in code.co_names:
            callee = fn.__globals__.get(name)
            if isinstance(callee, FakeCUDAKernel) and _uses_barriers(callee.fn, seen):
                return True
    return False


@contextlib.contextmanager
def _switch_interval(seconds: float):
    """CPython's GIL switch interval set to ``seconds`` inside the block, restored after it (even on error)."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


def _patch_simulator_launch_switch_interval() -> None:
    """Launch each kernel in the simulator under the GIL switch interval that suits it.

    numba-cuda 0.30.4's simulator wraps every device-function call in a per-module lock
    (``swapped_cuda_module``), and its scheduler polls the block's threads in a loop that holds the GIL.
    A thread pre-empted inside that lock (CPython pre-empts every 5 ms by default) blocks every other
    thread of the block on it, and each hand-over of the lock then waits about one switch interval for
    the polling loop to give up the GIL: a convoy, which makes each device call cost milliseconds
    (``figures/PERF_NOTES.md`` has the measurements).  A launch whose threads each finish within one
    interval is never pre-empted inside the lock, so kernels without barriers run under a long one
    (``SIMULATOR_LAUNCH_SWITCH_S``).  Kernels with barriers run under a short one
    (``SIMULATOR_BARRIER_SWITCH_S``): a thread released from a barrier waits for the polling loop to give
    up the GIL, and a long interval would make every barrier that slow.
    """
    from numba.cuda.simulator import kernel as sim

    original = sim.FakeCUDAKernel.__call__

    def __call__(self, *args):
        if self._device or sim._kernel_context:
            return original(self, *args)
        barriers = getattr(self, "_uses_barriers", None)
        if barriers is None:
            barriers = self._uses_barriers = _uses_barriers(self.fn)
        with _switch_interval(SIMULATOR_BARRIER_SWITCH_S if barriers else SIMULATOR_LAUNCH_SWITCH_S):
            return original(self, *args)

    sim.FakeCUDAKernel.__call__ = __call__


if IS_SIMULATOR:
    _patch_simulator_shared_arrays()
    _patch_simulator_launch_switch_interval()


def device_name() -> str:
    """Human-readable name of the device the kernels run on."""
    if IS_SIMULATOR:
        return "CUDA simulator (CPU)"
    name = cuda.get_current_device().name
    return name.decode() if isinstance(name, bytes) else str(name)


def backend_description() -> str:
    """One line saying where kernels run, and why (for scripts to print)."""
    if not IS_SIMULATOR:
        return f"running on GPU: {device_name()}"
    why = ("no CUDA GPU was found, so the CUDA simulator was switched on"
           if FELL_BACK_TO_SIMULATOR else "NUMBA_ENABLE_CUDASIM=1 is set")
    return f"running in the CUDA simulator on the CPU ({why}); sizes are kept small and timings are not GPU timings"
