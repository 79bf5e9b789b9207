"""The one input boundary of a frame: every entry point turns its arrays into a ``FrameInput`` here.

    host arrays   -> validate (shape, dtype, finite), choose the origin, check the float32 range,
                     shift in float64, round once to float32, upload (into the workspace, or into
                     the fixed buffers of a captured graph)
    device arrays -> adopt as given (float32 (n, 3), C-contiguous); their values are checked on the
                     device by the bounds pass, which raises its status flags (``kernels.status``)

``detect``, ``DetectGraph``, ``Cloth`` and ``detect_triangles`` all come through ``frame_points``, so
the same checks and the same centring hold on every path.

The origin.  Collision detection is translation invariant, and float32 keeps about 7 digits of a
coordinate's *magnitude*, so the arithmetic is done on ``x - origin``.  The origin is a robust
centre of the cloud: the per-axis median of a sample of both ends of the step (``robust_centre``).
A median, unlike the box centre or the mean, stays with the bulk when a few particles are far
away, so an outlier loses its own precision only (its float32 error bound, ``kernels.precision``,
grows with its own magnitude; everybody else's stays small).  A loop that runs many frames keeps
one origin while the bulk stays near it (``OriginTracker``), so results do not jitter from frame
to frame with a moving origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .inputs import as_device_points, as_device_radii, as_points, as_radii, is_device_array
from .precision import COORDINATE_LIMIT, RADIUS_MAX, RADIUS_MIN
from .workspace import ExclusionTable, Workspace

SAMPLE_ROWS = 4096  # rows of each end sampled for the origin: a median over a million rows would cost more than a frame


def robust_centre(x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """Per-axis median of (a strided sample of) both ends of the step, float64 (3,)."""
    step = max(1, len(x0) // SAMPLE_ROWS)
    return np.median(np.concatenate([x0[::step], x1[::step]]), axis=0)


def robust_spread(x0: np.ndarray, x1: np.ndarray) -> float:
    """Largest per-axis distance between the 10th and 90th percentiles of the sample: the bulk's size."""
    step = max(1, len(x0) // SAMPLE_ROWS)
    q10, q90 = np.percentile(np.concatenate([x0[::step], x1[::step]]), [10, 90], axis=0)
    return float(np.max(q90 - q10))


class OriginTracker:
    """One origin for many frames, moved only when the bulk has drifted a quarter of its own size from it.

    An origin off by d costs every coordinate about d/|bulk| of relative magnitude, so a quarter of the
    bulk's size costs at most 25% more of a float32 error bound, and frames keep one origin for as long
    as that holds.
    """

    DRIFT = 0.25

    def __init__(self):
        self.origin: np.ndarray | None = None
        self.moves = 0

    def __call__(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        centre = robust_centre(x0, x1)
        if self.origin is None or np.max(np.abs(centre - self.origin)) > self.DRIFT * max(robust_spread(x0, x1),
                                                                                            1e-300):
            self.origin = centre
            self.moves += 1
        return self.origin


@dataclass
class FrameInput:
    """One frame's validated float32 device inputs and what was done to get them."""

    n: int
    x0: object  # (n, 3) float32 device array, centred (host inputs) or as given (device inputs)
    x1: object
    radius: object  # (n,) float32 device array
    table: ExclusionTable
    origin: np.ndarray  # float64 (3,): what was subtracted (zeros for device inputs)
    on_device: bool  # the points came as device arrays (checked on the device, by the status flags)


def check_float32_radius(r) -> None:
    """A host radius (scalar or array, already positive and finite) must also lie in the certified domain,
    [RADIUS_MIN, RADIUS_MAX] (``kernels.precision``, "The domain": below it the float32 pads would be subnormal)."""
    r = np.asarray(r, np.float64)
    for k, bad in ((np.argmin(r), np.min(r) < RADIUS_MIN), (np.argmax(r), np.max(r) > RADIUS_MAX)):
        if bad:
            name = "radius" if r.ndim == 0 else f"radius[{int(k)}]"
            raise ValueError(f"{name} = {float(r.flat[int(k)])!r} lies outside the certified domain of radii "
                             f"[2^-100 = {RADIUS_MIN:.3g}, {RADIUS_MAX:.0e}] (kernels.precision)")


def centre_and_round(x0: np.ndarray, x1: np.ndarray, origin: np.ndarray):
    """(x0 - origin, x1 - origin) as contiguous float32, after checking they fit float32's range.

    The subtraction is done in float64 (exactly rounded), then rounded once to float32.
    """
    y0 = x0 - origin
    y1 = x1 - origin
    for name, y in (("x0", y0), ("x1", y1)):
        if len(y) and np.abs(y).max() > COORDINATE_LIMIT:
            row = int(np.argmax(np.abs(y).max(axis=1)))
            raise ValueError(f"{name}[{row}] = {(y[row] + origin).tolist()} lies {np.abs(y[row]).max():.3g} from the "
                             f"origin chosen for the frame ({origin.tolist()}): outside the certified domain "
                             f"(|x - origin| <= {COORDINATE_LIMIT:.0e}, kernels.precision)")
    return y0.astype(np.float32), y1.astype(np.float32)


def centred_float32(x0, x1, origin=None):
    """(origin, x0 - origin, x1 - origin) as float32 host arrays, centred as ``detect`` centres host inputs
    (for callers that upload device inputs themselves: benchmarks, tests)."""
    h0, h1 = as_points("x0", x0), as_points("x1", x1)
    _check_rows(h0.shape, h1.shape, None)
    centre = choose_origin(origin, h0, h1) if len(h0) else np.zeros(3)
    return (centre, *centre_and_round(h0, h1, centre))


def choose_origin(origin, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """None: this frame's robust centre; a callable (``OriginTracker``): its answer; else the given (3,) point."""
    if origin is None:
        return robust_centre(x0, x1)
    chosen = np.asarray(origin(x0, x1) if callable(origin) else origin, np.float64)
    if chosen.shape != (3,) or not np.all(np.isfinite(chosen)):
        raise ValueError(f"origin must be three finite numbers, got {chosen!r}")
    return chosen


def frame_points(x0, x1, ws: Workspace, *, into=None, n: int | None = None, origin=None):
    """(count, d_x0, d_x1, origin, on_device): the two ends of a step through the boundary.

    ``into=(b0, b1)``: write the points into these device buffers (a captured graph replays fixed
    pointers); otherwise device arrays are adopted and host arrays uploaded into the workspace.
    ``n``: the particle count the caller was built for (a graph, a cloth), checked.  ``origin``: a fixed
    (3,) point, or a callable ``origin(x0, x1)`` such as an ``OriginTracker``; default: this frame's
    robust centre.  Device arrays are taken as given (origin zero).
    """
    dev0, dev1 = is_device_array(x0), is_device_array(x1)
    if dev0 != dev1:
        host, dev = ("x1", "x0") if dev0 else ("x0", "x1")
        raise ValueError(f"{dev} is a device array but {host} is a host array: pass both on the device "
                         "(float32) or both on the host")
    if dev0:
        d_x0, d_x1 = as_device_points("x0", x0), as_device_points("x1", x1)
        _check_rows(d_x0.shape, d_x1.shape, n)
        if into is not None:
            into[0].copy_to_device(d_x0)
            into[1].copy_to_device(d_x1)
            d_x0, d_x1 = into
        return d_x0.shape[0], d_x0, d_x1, np.zeros(3), True
    h0, h1 = as_points("x0", x0), as_points("x1", x1)
    _check_rows(h0.shape, h1.shape, n)
    count = h0.shape[0]
    centre = choose_origin(origin, h0, h1) if count else np.zeros(3)
    y0, y1 = centre_and_round(h0, h1, centre)
    if into is None:
        into = (ws.array("x0", (max(count, 1), 3), np.float32)[:count],
                ws.array("x1", (max(count, 1), 3), np.float32)[:count])
    if count:
        into[0].copy_to_device(y0)
        into[1].copy_to_device(y1)
    return count, into[0], into[1], centre, False


def host_radius(radius, n: int):
    """A host radius (scalar or (n,)) checked for the device: positive, finite, in the certified domain."""
    r = as_radii(radius, n)
    if n:
        check_float32_radius(r)
    return r


def frame_radius(radius, n: int, ws: Workspace, on_device: bool):
    """Device float32 radii from a host scalar or (n,) array (checked here) or a device array (checked on the
    device, which needs device points too)."""
    if is_device_array(radius):
        if not on_device:
            raise ValueError("a device array radius needs device arrays x0 and x1 too")
        return as_device_radii(radius, n)
    r = host_radius(radius, n)
    return ws.radii(r, n) if n else None


def frame_input(x0, x1, radius, exclude, ws: Workspace, *, into=None, n: int | None = None,
                origin=None) -> FrameInput:
    """Points, radius and exclusions of one frame through the one boundary (see the module docstring)."""
    count, d_x0, d_x1, centre, on_device = frame_points(x0, x1, ws, into=into, n=n, origin=origin)
    d_r = frame_radius(radius, count, ws, on_device)
    return FrameInput(count, d_x0, d_x1, d_r, ExclusionTable.of(exclude, count), centre, on_device)


def _check_rows(shape0, shape1, n):
    if shape0 != shape1:
        raise ValueError(f"x0 and x1 must have the same shape, got {shape0} and {shape1}")
    if n is not None and shape0[0] != n:
        raise ValueError(f"x0 and x1 must have shape ({n}, 3) (the particle count this was built for), got {shape0}")
