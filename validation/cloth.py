"""A mass-spring cloth on a regular grid, stepped by the Numba CUDA kernels in ``kernels.cloth``.

Driver in the style of Warp's examples: ``step()`` advances one time step and
returns that step's ``(x0, x1)``; ``render()`` draws it.  Each step:

1. spring forces (structural, shear, bend) and symplectic Euler give a
   predicted end position x1 (driven particles, e.g. a moving rail, are set to
   their targets);
2. a few Jacobi sweeps of strain limiting keep structural and shear springs
   within 10% of rest length (the paper needs springs that do not over-stretch,
   or collisions slip between particles);
3. with collisions on, ``kernels.detect`` finds the particle pairs whose swept
   spheres meet during (x0 -> x1), and ``kernels.response`` corrects x1 at the
   time of impact; detection and response repeat for a few rounds, and
   particles still colliding after the last round keep their start position for
   this step (a fail-safe in the spirit of Bridson et al. 2002);
4. the velocity is the step's displacement over dt.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
from numba import cuda

import kernels
from kernels.methods import get as get_method
from kernels.cloth import STRAIN_RELAX, TPB_CLOTH, spring_forces, strain_limit, symplectic_euler, velocity_from_positions
from kernels.inputs import as_number, as_points, blocks_for
from kernels.response import TPB_RESPONSE, accumulate_corrections, apply_corrections

from .grids import triangulate_grid

STRUCTURAL, SHEAR, BEND = 0, 1, 2


def check_grid_side(name: str, value) -> int:
    """A cloth grid side: an integer >= 2 (a grid of one row or column has no quads, so no triangles)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 2:
        raise ValueError(f"{name} must be an integer >= 2 (a cloth grid needs at least 2 x 2 particles), got {value!r}")
    return int(value)


def grid_spring_table(nx: int, ny: int, spacing: float):
    """(springs (s, 2), kind (s,), rest (s,)) of a row-major grid with rest spacing L."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    parts = [
        (idx[:, :-1], idx[:, 1:], STRUCTURAL, 1.0), (idx[:-1, :], idx[1:, :], STRUCTURAL, 1.0),
        (idx[:-1, :-1], idx[1:, 1:], SHEAR, np.sqrt(2)), (idx[:-1, 1:], idx[1:, :-1], SHEAR, np.sqrt(2)),
        (idx[:, :-2], idx[:, 2:], BEND, 2.0), (idx[:-2, :], idx[2:, :], BEND, 2.0),
    ]
    springs, kind, rest = [], [], []
    for a, b, k, length in parts:
        if a.size:
            springs.append(np.stack([a.ravel(), b.ravel()], 1))
            kind.append(np.full(a.size, k))
            rest.append(np.full(a.size, length * spacing))
    return np.concatenate(springs).astype(np.int64), np.concatenate(kind), np.concatenate(rest)


class Cloth:
    """Grid cloth. ``x`` (n, 3) initial positions, row-major nx x ny; rest spacing ``rest_length``."""

    def __init__(self, x, nx: int, ny: int, rest_length: float, pinned=None, dt: float = 1 / 400,
                 radius_over_L: float = 0.4, collisions: bool = True, gravity=(0.0, 0.0, -9.81),
                 stretch_limit: float = 0.1, limit_iterations: int = 8, response_rounds: int = 3,
                 drive: Callable[[int, float], np.ndarray] | None = None, drag: float = 0.002,
                 method: str = "balanced-direct"):
        check_grid_side("nx", nx)
        check_grid_side("ny", ny)
        x = as_points("x", x)
        if x.shape != (nx * ny, 3):
            raise ValueError(f"x must have shape ({nx * ny}, 3) for a {nx} x {ny} grid, got {x.shape}")
        rest_length = as_number("rest_length", rest_length, positive=True)
        dt = as_number("dt", dt, positive=True)
        stretch_limit = as_number("stretch_limit", stretch_limit, positive=False)
        drag = as_number("drag", drag, positive=False)
        if not 0.0 < as_number("radius_over_L", radius_over_L, positive=True) <= 0.5:
            raise ValueError(f"radius_over_L must lie in (0, 0.5] (the paper's R <= L/2), got {radius_over_L}")
        for name, value, least in (("limit_iterations", limit_iterations, 0), ("response_rounds", response_rounds, 1)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
        get_method(method)  # ValueError naming the choices
        self.nx, self.ny, self.n = nx, ny, nx * ny
        self.rest_length = float(rest_length)
        self.radius = radius_over_L * self.rest_length
        self.collisions, self.dt, self.drive, self.method = collisions, float(dt), drive, method
        self.gravity, self.drag = tuple(float(g) for g in gravity), float(drag)
        self.limit_iterations, self.response_rounds = limit_iterations, response_rounds
        self.faces = triangulate_grid(x, nx, ny)
        self.springs, self.spring_kind, spring_rest = grid_spring_table(nx, ny, self.rest_length)
        self.pinned = np.zeros(self.n, bool) if pinned is None else np.asarray(pinned, bool).copy()
        inv_mass = np.where(self.pinned, 0.0, 1.0)

        # Stiffness for a stable explicit step: the stiffest particle sees about
        # 6.4 k (4 structural, 4 half-stiff shear, 4 tenth-stiff bend springs); keep
        # omega dt = sqrt(6.4 k / m) dt at 0.5.
        k = (0.5 / self.dt) ** 2 / 6.4
        k_of_kind = np.array([k, 0.5 * k, 0.1 * k])[self.spring_kind]
        damp = 0.05 * 2.0 * np.sqrt(k_of_kind)
        limit = np.where(self.spring_kind == BEND, 0.0, stretch_limit)
        both = np.concatenate([self.springs, self.springs[:, ::-1]])
        order = np.lexsort((both[:, 1], both[:, 0]))
        rows = both[order, 0]
        per_edge = lambda a: np.concatenate([a, a])[order].astype(np.float32)  # noqa: E731
        off = np.zeros(self.n + 1, np.int64)
        np.add.at(off, rows + 1, 1)
        np.cumsum(off, out=off)
        self._host = dict(k=k_of_kind, damp=damp, rest=spring_rest, limit=limit, inv_mass=inv_mass,
                          stretch_limit=stretch_limit)
        self._d = dict(off=cuda.to_device(off), nbr=cuda.to_device(both[order, 1].astype(np.int32)),
                       rest=cuda.to_device(per_edge(spring_rest)), k=cuda.to_device(per_edge(k_of_kind)),
                       damp=cuda.to_device(per_edge(damp)), limit=cuda.to_device(per_edge(limit)),
                       inv_mass=cuda.to_device(inv_mass.astype(np.float32)))
        self.exclusion = kernels.ExclusionTable(self.springs, self.n)
        self.x = x.copy()
        self.v = np.zeros_like(self.x)
        self._d_x = cuda.to_device(self.x.astype(np.float32))
        self._d_v = cuda.to_device(self.v.astype(np.float32))
        self.step_index = 0
        self.history: list[dict] = []

    def step(self, dt: float | None = None):
        """Advance one step; returns (x0, x1) of the step as float64 (n, 3) arrays."""
        dt = self.dt if dt is None else float(dt)
        d, n = self._d, self.n
        t_start = time.perf_counter()
        x0 = self.x.copy()
        d_f = cuda.device_array((n, 3), np.float32)
        d_x1 = cuda.device_array((n, 3), np.float32)
        d_v1 = cuda.device_array((n, 3), np.float32)
        grid = blocks_for(n, TPB_CLOTH)
        spring_forces[grid, TPB_CLOTH](self._d_x, self._d_v, d["off"], d["nbr"], d["rest"], d["k"], d["damp"], d_f)
        gx, gy, gz = (np.float32(g) for g in self.gravity)
        symplectic_euler[grid, TPB_CLOTH](self._d_x, self._d_v, d_f, d["inv_mass"], gx, gy, gz, np.float32(dt),
                                          np.float32(self.drag), d_x1, d_v1)
        if self.drive is not None:
            x1 = d_x1.copy_to_host()
            x1[self.pinned] = self.drive(self.step_index + 1, dt)
            d_x1 = cuda.to_device(x1)
        d_tmp = cuda.device_array_like(d_x1)
        for _ in range(self.limit_iterations):
            strain_limit[grid, TPB_CLOTH](d_x1, d["off"], d["nbr"], d["rest"], d["limit"], d["inv_mass"], d_tmp)
            d_x1, d_tmp = d_tmp, d_x1
        x1 = d_x1.copy_to_host().astype(np.float64)
        # the device holds float32; keep pinned particles exact on the host side
        if self.drive is None:
            x1[self.pinned] = x0[self.pinned]
        else:
            x1[self.pinned] = self.drive(self.step_index + 1, dt)
        stats = {"step": self.step_index, "pairs": 0, "rounds": 0, "detect_ms": 0.0, "detect_stage_ms": {}}
        if self.collisions:
            x1 = self._respond(x0, x1, stats)
        d_x1 = cuda.to_device(x1.astype(np.float32))
        velocity_from_positions[grid, TPB_CLOTH](cuda.to_device(x0.astype(np.float32)), d_x1, np.float32(1.0 / dt),
                                                 self._d_v)
        self._d_x = d_x1
        self.x = x1
        self.step_index += 1
        stats["step_ms"] = (time.perf_counter() - t_start) * 1e3
        self.history.append(stats)
        return x0, x1

    def _detect(self, x0, x1):
        grid = {"grid": (self.nx, self.ny)} if self.method in kernels.TOPOLOGY_METHODS else {}
        return kernels.detect(x0, x1, self.radius, method=self.method, exclude=self.exclusion, **grid)

    def _respond(self, x0, x1, stats):
        d = self._d
        d_x0 = cuda.to_device(x0.astype(np.float32))
        for _ in range(self.response_rounds):
            res = self._detect(x0, x1)
            stats["rounds"] += 1
            stats["detect_ms"] += res.timings.get("total", 0.0)
            for key, ms in res.timings.items():
                stats["detect_stage_ms"][key] = stats["detect_stage_ms"].get(key, 0.0) + ms
            if stats["rounds"] == 1:
                stats["pairs"] = len(res.pairs)
            if len(res.pairs) == 0:
                break
            d_x1 = cuda.to_device(x1.astype(np.float32))
            d_dx = cuda.to_device(np.zeros((self.n, 3), np.float32))
            d_hits = cuda.to_device(np.zeros(self.n, np.int32))
            m = len(res.pairs)
            accumulate_corrections[blocks_for(m, TPB_RESPONSE), TPB_RESPONSE](
                d_x0, d_x1, cuda.to_device(res.pairs), cuda.to_device(res.toi.astype(np.float32)),
                d["inv_mass"], np.float32(2.0 * self.radius), d_dx, d_hits)
            apply_corrections[blocks_for(self.n, TPB_RESPONSE), TPB_RESPONSE](d_x1, d_dx, d_hits)
            moved = d_x1.copy_to_host().astype(np.float64)
            moved[self.pinned] = x1[self.pinned]
            x1 = moved
        else:
            # Fail-safe: pairs still colliding after every round stop where they
            # started the step (zero motion), which was collision-free; repeat
            # while that uncovers new pairs.
            for _ in range(self.response_rounds):
                res = self._detect(x0, x1)
                stats["rounds"] += 1
                if len(res.pairs) == 0:
                    break
                stuck = np.unique(res.pairs)
                x1[stuck] = x0[stuck]
                stats["frozen"] = stats.get("frozen", 0) + len(stuck)
        return x1

    def reference_step(self, x, v, dt: float | None = None):
        """Float64 numpy version of the predicted step (forces, integration, strain limiting, no collisions).

        Drive targets are not applied: compare on scenes without a drive, or on the free particles.
        """
        dt = self.dt if dt is None else float(dt)
        h = self._host
        a, b = self.springs[:, 0], self.springs[:, 1]
        d = x[b] - x[a]
        length = np.linalg.norm(d, axis=1)
        u = d / length[:, None]
        closing = np.sum((v[b] - v[a]) * u, axis=1)
        mag = h["k"] * (length - h["rest"]) + h["damp"] * closing
        f = np.zeros_like(x)
        np.add.at(f, a, mag[:, None] * u)
        np.add.at(f, b, -mag[:, None] * u)
        w = h["inv_mass"][:, None]
        v1 = (v + dt * (f * w + np.array(self.gravity))) * (1.0 - self.drag) * (w > 0)
        x1 = x + dt * v1
        lim = h["limit"]
        limited = lim > 0
        wa, wb = h["inv_mass"][a], h["inv_mass"][b]
        degree = np.zeros(len(x1))
        np.add.at(degree, a, limited)
        np.add.at(degree, b, limited)
        step_scale = np.where(degree > 0, STRAIN_RELAX / np.maximum(degree, 1), 0.0)[:, None]
        share_a = np.where(limited & (wa > 0), wa / np.maximum(wa + wb, 1e-300), 0.0)
        share_b = np.where(limited & (wb > 0), wb / np.maximum(wa + wb, 1e-300), 0.0)
        for _ in range(self.limit_iterations):
            d = x1[b] - x1[a]
            length = np.linalg.norm(d, axis=1)
            target = np.clip(length, h["rest"] * (1 - lim), h["rest"] * (1 + lim))
            excess = np.where(length > 0, (length - target) / np.where(length > 0, length, 1.0), 0.0)
            corr = np.zeros_like(x1)
            np.add.at(corr, a, (share_a * excess)[:, None] * d)
            np.add.at(corr, b, -(share_b * excess)[:, None] * d)
            x1 = x1 + step_scale * corr
        return x1

    def strain(self, x=None) -> np.ndarray:
        """Per-spring relative stretch (length / rest - 1) of structural springs."""
        x = self.x if x is None else x
        s = self.springs[self.spring_kind == STRUCTURAL]
        return np.linalg.norm(x[s[:, 0]] - x[s[:, 1]], axis=1) / self.rest_length - 1.0

    def render(self, path=None, title: str | None = None, ax=None):
        """Draw the cloth as a shaded triangle mesh; saves a PNG if ``path`` is given."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        own = ax is None
        if own:
            fig = plt.figure(figsize=(6, 5))
            ax = fig.add_subplot(projection="3d")
        ax.plot_trisurf(self.x[:, 0], self.x[:, 1], self.x[:, 2], triangles=self.faces, cmap="viridis",
                        linewidth=0.1, edgecolor="k", antialiased=True)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(title or f"{self.n} particles, step {self.step_index}")
        ax.set_box_aspect(np.ptp(self.x, axis=0) + 1e-9)
        if own and path is not None:
            fig.savefig(path, dpi=110, bbox_inches="tight")
            plt.close(fig)
        return ax
