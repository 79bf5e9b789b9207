"""Example arguments for compiling kernels without running them: small host arrays of the dtypes and ranks the
callers pass (C-contiguous, as device arrays are), so that ``numba.typeof`` of each is the kernel's signature.

Each method's ``compile_examples()`` (``kernels.methods.base``) and each kernel module's module-level
``compile_examples()`` build theirs from these; ``validation.bench.compile_check`` compiles every kernel of
the package from them for sm_90 without a GPU.
"""

from __future__ import annotations

import numpy as np


def f32(*shape):
    return np.zeros(shape, np.float32)


def f64(*shape):
    return np.zeros(shape, np.float64)


def i8(*shape):
    return np.zeros(shape, np.int8)


def i32(*shape):
    return np.zeros(shape, np.int32)


def i64(*shape):
    return np.zeros(shape, np.int64)


BOXES = f32(4, 3)  # lo or hi: (n, 3) float32 swept boxes
POINTS = f32(4, 3)  # x0 or x1: (n, 3) float32 positions
RADII = f32(4)  # (n,) float32
STATUS = i64(7)  # the frame's flags (kernels.status)
EXCLUSIONS = (i64(5), i32(1))  # the exclusion table, CSR: offsets (n + 1,) int64, partners int32
COUNTS = i32(4)  # pass 1's counts
OFFSETS = i64(5)  # the scan's n + 1 offsets
SLOTS = (i64(3, 2), f32(3))  # the output: pairs (capacity, 2) int64, toi (capacity,) float32
