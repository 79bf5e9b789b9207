"""Device buffers kept between frames (``Workspace``) and the prepared exclusion table (``ExclusionTable``)."""

from __future__ import annotations

import numpy as np
from numba import cuda

from .inputs import as_index_pairs, exclusion_csr
from .status import STATUS_SIZE


class Workspace:
    """Device buffers kept from one ``detect`` call to the next, as a simulation loop would.

    Without one every call allocates its buffers afresh (safe, slower).  With
    one, buffers only grow, and device results (``output="device"``) stay
    valid until the next call that uses the same workspace.
    """

    def __init__(self):
        self._buffers: dict[str, object] = {}
        self._views: dict[str, tuple] = {}
        self._radius_key = None
        self.capacity: int | None = None  # output slots of the last frame of fixed capacity (grown on overflow)
        self.frame_stats = None  # the last frame's ``kernels.auto.FrameStats`` (n, m): what method="auto" reads

    def array(self, name: str, shape, dtype):
        shape = (int(shape),) if np.isscalar(shape) else tuple(int(s) for s in shape)
        size = max(1, int(np.prod(shape)))
        buf = self._buffers.get(name)
        if buf is None or buf.dtype != np.dtype(dtype) or buf.size < size:
            buf = self._buffers[name] = cuda.device_array(size, dtype)
        # a device-array view costs tens of microseconds of Python to make; a frame makes dozens,
        # so the same (buffer, shape) hands back the same view
        cached = self._views.get(name)  # the latest view of each buffer only, so the cache stays small
        if cached is None or cached[0] is not buf or cached[1] != shape:
            cached = self._views[name] = (buf, shape, buf[:size].reshape(shape) if len(shape) > 1 else buf[:size])
        return cached[2]

    def status(self):
        """The frame's flags (``kernels.status``) in mapped host memory, zeroed.

        The kernels write it across the bus and the host reads it after a sync without a copy call.
        Zeroing from the host is safe because every frame ends synchronised.
        """
        buf = self._buffers.get("status")
        if buf is None:
            buf = self._buffers["status"] = cuda.mapped_array(STATUS_SIZE, np.int64)
        buf[:] = 0
        return buf

    def radii(self, radius, n: int):
        """Device radii from a host scalar or (n,) array; a scalar is uploaded once per (R, n), not every frame."""
        key = (float(radius), n) if np.ndim(radius) == 0 else None
        if key is not None and key == self._radius_key:
            return self.array("radius", n, np.float32)
        r32 = np.ascontiguousarray(np.broadcast_to(radius, (n,)), dtype=np.float32)
        d_r = self.array("radius", n, np.float32)
        d_r.copy_to_device(r32)
        self._radius_key = key
        return d_r


class ExclusionTable:
    """Pairs never reported, prepared once (CSR on the device) for many ``detect`` calls on the same n.

    A cloth's springs do not change between steps; building the table costs a
    sort of all springs, which would otherwise be paid on every call.
    """

    def __init__(self, pairs, n: int):
        if isinstance(n, bool) or int(n) != n or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        self.n = int(n)
        self.pairs = as_index_pairs("exclude", pairs, self.n)
        self.off, self.nbr = exclusion_csr(self.pairs, max(self.n, 1))
        self.d_off, self.d_nbr = cuda.to_device(self.off), cuda.to_device(self.nbr)

    @classmethod
    def of(cls, exclude, n: int) -> "ExclusionTable":
        """``exclude`` as a table for n particles: a prepared table is checked, index pairs (or None) are built."""
        if isinstance(exclude, cls):
            if exclude.n != n:
                raise ValueError(f"exclude was prepared for {exclude.n} particles, got {n}")
            return exclude
        return cls([] if exclude is None else exclude, n)
