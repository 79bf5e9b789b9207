"""Compiling kernels for a real GPU (sm_90 PTX) on a machine without one: what every PTX tool here shares.

``compile_without_a_gpu()`` makes that possible.  Numba asks the current device for its compute capability
when it types a call to a device function; with no GPU there is none, so this answers (9, 0) for it.  It
needs the simulator off (``NUMBA_ENABLE_CUDASIM=0``, set before Numba is imported: the simulator has no PTX)
and says so otherwise.  ``compile_ptx(kernel, args)`` then compiles a kernel from example arguments (host
arrays standing for the device arrays it is launched with: ``kernels.example_args``).

Used by ``compile_check``, ``ptx_inner_loop``, ``kernel_resources`` and lesson 13; it imports nothing of theirs.
"""

from __future__ import annotations

import os
import sys

CC = (9, 0)  # an H100's compute capability


def compile_without_a_gpu(command: str = "NUMBA_ENABLE_CUDASIM=0 python -m validation.bench.compile_check") -> None:
    """Let ``cuda.compile_ptx`` compile for sm_90 here; RuntimeError (naming ``command``, the way to run the
    caller) if the simulator is on or this numba-cuda looks up the device elsewhere."""
    if os.environ.get("NUMBA_ENABLE_CUDASIM") != "0":  # the simulator compiles nothing; kernels picks it without a GPU
        raise RuntimeError(f"run it as {command} (set before numba is imported: the simulator has no PTX)")
    from numba import cuda  # noqa: F401  (imports numba.cuda.dispatcher, after the check above)
    dispatcher = sys.modules["numba.cuda.dispatcher"]
    if not hasattr(dispatcher, "get_current_device"):
        raise RuntimeError("this numba-cuda no longer looks up the device where expected; update the probe")

    class Hopper:
        compute_capability = CC

    dispatcher.get_current_device = lambda: Hopper()


def compile_ptx(kernel, args) -> str:
    """``kernel``'s PTX for sm_90, typed from its example arguments ``args`` (``numba.typeof`` of each)."""
    import numba
    from numba import cuda

    ptx, _ = cuda.compile_ptx(kernel.py_func, tuple(numba.typeof(a) for a in args), cc=CC)
    return ptx
