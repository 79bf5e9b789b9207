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


def _codes(fn):
    """A Python function's code object and those nested in it (comprehensions, inner functions)."""
    codes, out = [fn.__code__], []
    while codes:
        code = codes.pop()
        out.append(code)
        codes.extend(c for c in code.co_consts if hasattr(c, "co_names"))
    return out


def _reachable_functions(fn) -> list:
    """A kernel's Python function and those of the device functions it calls, directly or through others
    (found by the global names their code uses; one reached through a module attribute is not found)."""
    from numba.cuda.simulator.kernel import FakeCUDAKernel

    found, todo = {id(fn): fn}, [fn]
    while todo:
        f = todo.pop()
        for code in _codes(f):
            for name in code.co_names:
                callee = f.__globals__.get(name)
                if isinstance(callee, FakeCUDAKernel) and id(callee.fn) not in found:
                    found[id(callee.fn)] = callee.fn
                    todo.append(callee.fn)
    return list(found.values())


def _uses_barriers(fn) -> bool:
    """Whether a kernel's Python function, or a device function it calls (found by name), waits at a barrier."""
    return _any_barrier(_reachable_functions(fn))


def _any_barrier(functions) -> bool:
    return any(_BARRIER_NAMES & set(code.co_names) for f in functions for code in _codes(f))


@contextlib.contextmanager
def _switch_interval(seconds: float):
    """CPython's GIL switch interval set to ``seconds`` inside the block, restored after it (even on error)."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


# ids of the module globals that the running launch has swapped to its fake ``cuda`` module for its whole length
_SWAPPED_FOR_THE_LAUNCH: set = set()


def _patch_simulator_launches() -> None:
    """Launch each simulated kernel under the GIL switch interval that suits it, with the modules of its
    device functions swapped to the launch's fake ``cuda`` module once, for the whole launch.

    numba-cuda 0.30.4's simulator makes a device function defined in another module see the fake ``cuda``
    module by swapping that module's ``cuda`` global on entry and restoring it on exit, under a per-module
    lock and a global one, with a reference count (``swapped_cuda_module``): four lock acquisitions per
    device call of every simulated thread.  Its scheduler polls the block's threads in a loop that holds
    the GIL.  A thread pre-empted inside a lock (CPython pre-empts every 5 ms by default) blocks every
    other thread on it, and each hand-over then waits about one switch interval for the polling loop to
    give up the GIL: a convoy, which makes each device call cost milliseconds (``figures/PERF_NOTES.md``
    has the measurements).  So:

    * the launch swaps, once, the module of every device function its kernel reaches by name
      (``_reachable_functions``) and holds them swapped until it ends; a device call into one of them
      calls the function directly.  One found another way (through a module attribute) still takes the
      simulator's own path, which stays correct;
    * kernels without barriers run under a long interval (``SIMULATOR_LAUNCH_SWITCH_S``), so that a call
      that still takes the locks is not pre-empted inside them; kernels with barriers run under a short one
      (``SIMULATOR_BARRIER_SWITCH_S``): a thread released from a barrier waits for the polling loop to give
      up the GIL, and a long interval would make every barrier that slow.  The intervals were measured
      before the swap-once change and are kept as measured.
    """
    from numba.cuda.simulator import kernel as sim
    from numba.cuda.simulator import kernelapi

    original_call = sim.FakeCUDAKernel.__call__
    original_push = sim._push_kernel_context
    launching: list = []  # the running launch's modules, one function each (the simulator runs one launch at a time)

    def __call__(self, *args):
        if self._device or sim._kernel_context:
            if id(self.fn.__globals__) in _SWAPPED_FOR_THE_LAUNCH:
                return self.fn(*args)
            return original_call(self, *args)
        reach = getattr(self, "_reachable_modules", None)
        if reach is None:
            functions = _reachable_functions(self.fn)
            self._uses_barriers = _any_barrier(functions)
            reach = self._reachable_modules = list({id(f.__globals__): f for f in functions}.values())
        launching.append(reach)
        try:
            with _switch_interval(SIMULATOR_BARRIER_SWITCH_S if self._uses_barriers else SIMULATOR_LAUNCH_SWITCH_S):
                return original_call(self, *args)
        finally:
            launching.pop()

    @contextlib.contextmanager
    def push_kernel_context(fake_cuda_module):
        with original_push(fake_cuda_module), contextlib.ExitStack() as swaps:
            reach = launching[-1] if launching else []
            for f in reach:
                swaps.enter_context(kernelapi.swapped_cuda_module(f, fake_cuda_module))
            # only modules that now hold this launch's fake module (one still swapped by a thread left over from
            # a launch that raised keeps that launch's: its calls take the simulator's own path)
            ids = {id(f.__globals__) for f in reach if any(v is fake_cuda_module for v in f.__globals__.values())}
            _SWAPPED_FOR_THE_LAUNCH.update(ids)
            try:
                yield
            finally:
                _SWAPPED_FOR_THE_LAUNCH.difference_update(ids)

    sim.FakeCUDAKernel.__call__ = __call__
    sim._push_kernel_context = push_kernel_context


if IS_SIMULATOR:
    _patch_simulator_shared_arrays()
    _patch_simulator_launches()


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
