"""The benchmark's frames: a cloth frame centred and rounded to float32 as ``detect`` does, with its topology, and
the boxes its count passes start from.

``Frame("curtain", n, settle)`` is a step of ``scenes.curtain`` after ``settle`` steps of closing its rail (sparse
contact); ``Frame("folded", n, settle)`` the Fig. 12 sheet, whose upper layer falls onto the lower one (dense).
Used by the benchmark (``validation.bench.benchmark``), ``profile_frame`` and ``graph_overhead``.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

import kernels
from kernels.frame import centred_float32
from validation.bench import peers
from validation.sim.scenes import RAIL_LEAST_STEPS, curtain

SHAPES = {4000: (64, 63), 24000: (160, 150), 96000: (320, 300), 384000: (640, 600), 1000000: (1000, 1000)}
RADIUS_OVER_L = 0.4


def shape_for(n: int) -> tuple[int, int]:
    if n in SHAPES:
        return SHAPES[n]
    nx = max(2, int(round(np.sqrt(n * 16 / 15))))
    return nx, max(2, n // nx)


class Frame:
    """One frame, centred and rounded to float32 as ``detect`` does, plus its topology.

    scene "curtain": a step of ``scenes.curtain(nx, ny)`` after ``settle`` steps of closing the rail (a
    real frame: folds apart, so few candidates beyond the neighbours); scene "folded": the Fig. 12 sheet
    (``fig12.sheet_of``), whose upper layer falls onto the lower one, so every particle has candidates.
    """

    def __init__(self, scene: str, n_target: int, settle: int):
        if scene == "curtain":
            nx, ny = shape_for(n_target)
            # the rail of the stored frames: closing over 220 steps at every size (the scene's default now spreads
            # a wide rail's close over more steps; a detection frame needs only its folds, not its strain)
            cloth = curtain(nx, ny, collisions=False, radius_over_L=RADIUS_OVER_L, close_steps=RAIL_LEAST_STEPS)
            for _ in range(settle):
                cloth.step()
            x0, x1 = cloth.step()
            self.grid, self.radius = (nx, ny), cloth.radius
            self.springs, self.faces, self.table = cloth.springs, cloth.faces, cloth.exclusion
        elif scene == "folded":
            from validation.bench.fig12 import sheet_of

            x0, x1, self.springs, self.faces = sheet_of(n_target)
            nx = max(2, int(round(np.sqrt(n_target / 2))))
            self.grid, self.radius = (nx, len(x0) // nx), RADIUS_OVER_L * 0.01
            self.table = kernels.ExclusionTable(self.springs, len(x0))
        else:
            raise ValueError(f"unknown scene {scene!r}")
        _, self.x0, self.x1 = centred_float32(x0, x1)
        self.scene, self.n = scene, len(x0)
        self.keys = peers.spring_keys(self.springs, self.n)
        self.d_x0, self.d_x1 = cuda.to_device(self.x0), cuda.to_device(self.x1)

    @property
    def label(self) -> str:
        return f"{self.scene} {self.grid[0]}x{self.grid[1]}"

    def kwargs(self, method: str) -> dict:
        return {"grid": self.grid} if method in kernels.TOPOLOGY_METHODS else {}


def device_boxes(frame: Frame):
    """The frame's swept boxes on the device, as stage 1 writes them (what a count pass alone starts from)."""
    from kernels.bounds import TPB_BOUNDS, swept_sphere_bounds
    from kernels.inputs import blocks_for
    from kernels.status import new_status

    d_r = cuda.to_device(np.full(frame.n, frame.radius, np.float32))
    d_lo, d_hi = cuda.device_array((frame.n, 3), np.float32), cuda.device_array((frame.n, 3), np.float32)
    swept_sphere_bounds[blocks_for(frame.n, TPB_BOUNDS), TPB_BOUNDS](frame.d_x0, frame.d_x1, d_r, d_lo, d_hi,
                                                                    new_status())
    return d_lo, d_hi

