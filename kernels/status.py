"""The frame's status flags: what the kernels report back through one small buffer in mapped host memory.

A frame ends with one synchronisation; the host then reads this buffer (mapped memory: no copy
call) and never returns a result a kernel flagged.  Entries, all int64, set by any thread that
sees the condition (every writer writes the same value, so no atomics are needed):

==================  ========================================================================
STATUS_MISMATCH     the emit pass found a different number of hits than the count pass
STATUS_OVERFLOW     a slot lies past the output's capacity (not written)
STATUS_TOTAL        m, the number of slots (written by the emit pass, so a captured frame
                    that never read m before its emit learns it here)
STATUS_BAD_X0       a row of x0 holds NaN or inf (device inputs are checked here, on the device)
STATUS_BAD_X1       the same for x1
STATUS_BAD_RADIUS   a radius lies outside the certified domain [2^-100, 1e37] (or is NaN)
STATUS_BAD_RANGE    a particle's |coordinate| + R passes 2e37 (outside the certified domain)
==================  ========================================================================
"""

from __future__ import annotations

import numpy as np
from numba import cuda

STATUS_MISMATCH = 0
STATUS_OVERFLOW = 1
STATUS_TOTAL = 2
STATUS_BAD_X0 = 3
STATUS_BAD_X1 = 4
STATUS_BAD_RADIUS = 5
STATUS_BAD_RANGE = 6
STATUS_SIZE = 7
INPUT_FLAGS = (STATUS_BAD_X0, STATUS_BAD_X1, STATUS_BAD_RADIUS, STATUS_BAD_RANGE)

_INPUT_ERRORS = (
    (STATUS_BAD_X0, "x0 (a device array) holds NaN or inf"),
    (STATUS_BAD_X1, "x1 (a device array) holds NaN or inf"),
    (STATUS_BAD_RADIUS, "radius (a device array) must lie in the certified domain [2^-100, 1e37] for every "
                        "particle (kernels.precision): a radius is below 2^-100 = 7.9e-31, above 1e37, zero, negative "
                        "or NaN"),
    (STATUS_BAD_RANGE, "x0/x1 (device arrays) are too large: a particle's largest |coordinate| plus its radius "
                       "passes 2e37, outside the certified domain (kernels.precision)"),
)


def overflowed(status) -> bool:
    """The output was too small and nothing else went wrong: the frame is to be run again, larger."""
    return bool(status[STATUS_OVERFLOW]) and not any(status[f] for f in INPUT_FLAGS)


def grown_capacity(m: int, capacity: int) -> int:
    """Output slots for a frame that needed m: room to spare, and at least double, so regrowth stays rare."""
    return max(m + m // 4, 2 * capacity)


def new_status():
    """A zeroed status buffer in mapped host memory."""
    buf = cuda.mapped_array(STATUS_SIZE, np.int64)
    buf[:] = 0
    return buf


def host_view(status):
    """A plain numpy view of mapped host memory: the host's reads then cost what numpy's do, not a device array's
    indexing (the kernels still get the mapped array itself, for its device pointer)."""
    # numpy's view, named explicitly: a mapped array is also a device array, whose own .view reinterprets the dtype
    return np.ndarray.view(status, np.ndarray) if isinstance(status, np.ndarray) else status


def raise_on_bad_status(status, method: str) -> None:
    """Never return a result the kernels flagged (call after the frame's sync).

    Bad input comes first (``ValueError`` naming the argument): garbage in may also upset the counts.
    """
    for flag, message in _INPUT_ERRORS:
        if status[flag]:
            raise ValueError(f"detect({method}): {message}; no result returned")
    if status[STATUS_MISMATCH]:
        raise RuntimeError(f"detect({method}): the emit pass found a different number of hits than the count pass "
                           "(a kernel bug or a device fault); results discarded")
    if status[STATUS_OVERFLOW]:
        raise RuntimeError(f"detect({method}): more candidate slots than the output holds; results discarded")


@cuda.jit(device=True, inline=True)
def flag(status, which):
    status[which] = 1
