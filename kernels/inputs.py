"""Input checking shared by every host entry point: say what is wrong, never guess."""

from __future__ import annotations

import numpy as np


def as_points(name: str, value) -> np.ndarray:
    """(n, 3) finite real array as float64, or ValueError saying what is wrong."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name} must be an (n, 3) array of real numbers: {exc}") from exc
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)) \
            or arr.dtype == np.bool_:
        raise ValueError(f"{name} must hold real numbers (float32/float64), got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if np.issubdtype(arr.dtype, np.integer):
        check_exact_in_float64(name, arr)
    arr = arr.astype(np.float64, copy=False)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} holds NaN or inf (first at row {bad[0]}, column {bad[1]})")
    return arr


FLOAT64_EXACT_INTEGERS = 2 ** 53  # every integer up to this magnitude is a float64; above, only some are


def check_exact_in_float64(name: str, arr: np.ndarray) -> None:
    """Integer coordinates must be float64 numbers (the reference, and what the caller means, is float64):
    ValueError naming the first one that float64 would round."""
    if not arr.size:
        return
    big = (arr > FLOAT64_EXACT_INTEGERS) | (arr < -FLOAT64_EXACT_INTEGERS)
    for row, col in np.argwhere(big):
        value = int(arr[row, col])
        if int(float(value)) != value:
            raise ValueError(f"{name}[{row}, {col}] = {value} is an integer that float64 cannot hold exactly (it would "
                             f"be rounded to {int(float(value))}): pass float64 coordinates, or integers within "
                             f"+-2^53")


def is_device_array(value) -> bool:
    """True for a Numba device array or anything exposing ``__cuda_array_interface__`` (CuPy, PyTorch, Warp)."""
    from numba import cuda

    if hasattr(cuda, "is_cuda_array"):
        return cuda.is_cuda_array(value)
    from numba.cuda.simulator.cudadrv.devicearray import FakeCUDAArray  # the simulator has no is_cuda_array

    return isinstance(value, FakeCUDAArray)


def _as_numba_view(value):
    from numba import cuda

    return cuda.as_cuda_array(value) if hasattr(cuda, "as_cuda_array") else value


def as_device_points(name: str, value):
    """An (n, 3) float32 C-contiguous device array as a Numba view (no copy), or ValueError.

    Device inputs are not copied to the host, so they are not checked for NaN:
    that stays the caller's part of the contract.
    """
    arr = _as_numba_view(value)
    if arr.dtype != np.float32:
        raise ValueError(f"device array {name} must be float32 (the kernels compute in float32), got {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"device array {name} must have shape (n, 3), got {arr.shape}")
    if not arr.is_c_contiguous():
        raise ValueError(f"device array {name} must be C-contiguous")
    return arr


def as_device_radii(value, n: int):
    arr = _as_numba_view(value)
    if arr.dtype != np.float32 or arr.shape != (n,):
        raise ValueError(f"a device radius array must be float32 of shape ({n},), got {arr.dtype} {arr.shape}")
    return arr


def as_number(name: str, value, *, positive: bool) -> float:
    """One real finite number (> 0 if positive, else >= 0) as float, or ValueError naming ``name``."""
    arr = np.asarray(value) if not isinstance(value, (list, tuple, str, bytes)) else np.asarray([])
    if arr.ndim != 0 or arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be one {'positive' if positive else 'non-negative'} finite number, "
                         f"got {value!r}")
    r = float(arr)
    if not np.isfinite(r) or (r <= 0.0 if positive else r < 0.0):
        raise ValueError(f"{name} must be a {'positive' if positive else 'non-negative'} finite number, got {r!r}")
    return r


def as_radius(value, name: str = "radius") -> float:
    return as_number(name, value, positive=True)


def as_radii(value, n: int):
    """One radius (float) or one per particle ((n,) float64 array), each finite and > 0; else ValueError."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists
        raise ValueError(f"radius must be a number or an ({n},) array of numbers: {exc}") from exc
    if arr.ndim == 0:
        return as_radius(value)
    if arr.dtype.kind not in "iuf" or arr.shape != (n,):
        raise ValueError(f"radius must be one positive finite number or an array of shape ({n},) of them, "
                         f"got shape {arr.shape} and dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    bad = ~np.isfinite(arr) | (arr <= 0)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"radius must be positive and finite for every particle; radius[{k}] = {arr[k]!r}")
    return arr


def as_index_pairs(name: str, value, n: int) -> np.ndarray:
    """(e, 2) int64 pairs of indices in [0, n), or ValueError."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name} must be an (e, 2) array of integer indices: {exc}") from exc
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if not np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_:
        raise ValueError(f"{name} must hold integer indices, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (e, 2), got {arr.shape}")
    lowest, highest = int(arr.min()), int(arr.max())  # in the array's own dtype: a uint64 above 2^63 stays itself
    if lowest < 0 or highest >= n:
        raise ValueError(f"{name} indices must lie in [0, {n}), found range [{lowest}, {highest}]")
    return arr.astype(np.int64)


def blocks_for(n: int, tpb: int) -> int:
    """Blocks of ``tpb`` threads that cover n items (at least one: a launch of 0 blocks is an error)."""
    return max(1, (n + tpb - 1) // tpb)


# The simulator runs every CUDA thread of a launch in Python, one after another, and pays for each thread it
# sets up, so kernels written as grid-stride loops (any launch size covers all items) get one small block
# there: the same kernel, the same items, two simulated threads instead of one per item.
SIMULATOR_STRIDE_THREADS = 2


def stride_launch(kernel, items: int, tpb: int, stream, *args) -> None:
    """Launch a grid-stride kernel over ``items``: a thread an item on a GPU, one small block in the simulator."""
    from .backend import IS_SIMULATOR

    if IS_SIMULATOR:
        kernel[1, SIMULATOR_STRIDE_THREADS, stream](*args)
    else:
        kernel[blocks_for(items, tpb), tpb, stream](*args)


def exclusion_csr(pairs: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric CSR table of excluded partners: row i = sorted unique partners of i."""
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    both = np.concatenate([pairs, pairs[:, ::-1]])
    # sorted, then duplicates dropped: np.unique hashes unsorted integer keys in numpy >= 2.3, which was most of
    # a 1M-particle cloth's set-up time
    keys = np.sort(both[:, 0] * np.int64(n) + both[:, 1])
    keys = keys[np.concatenate([[True], keys[1:] != keys[:-1]])] if keys.size else keys
    rows, cols = keys // n, keys % n
    off = np.zeros(n + 1, dtype=np.int64)
    off[1:] = np.cumsum(np.bincount(rows, minlength=n))
    nbr = cols.astype(np.int32) if cols.size else np.full(1, -1, dtype=np.int32)  # never empty on device
    return off, nbr
