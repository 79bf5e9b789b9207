"""A mass-spring cloth on a regular grid, stepped on the device as one captured sequence of kernels.

Driver in the style of Warp's examples: ``step()`` advances one time step; ``render()`` draws it.
The state (positions, velocities, drive targets, pinned particles) lives on the device, in
coordinates centred once on the cloth's robust centre (``kernels.frame``), so the detection inside
the step takes them as given.  Each step, in order:

1. ``predict``: keep the start state, gather spring forces and integrate (symplectic Euler) to the end
   positions x1; driven particles go to their targets (an affine map per drive group, written by the host
   into mapped memory before the step);
2. ``limit_iterations`` sweeps of strain limiting (``kernels.cloth.step``: Gauss-Seidel over eight colours
   of structural and shear springs, then the tethers to the pinned particles) keep springs within
   ``stretch_limit`` of their rest length.  Each sweep is a launch a colour (``kernels.cloth.step``), or with
   ``sweep="tiled"`` one launch (``kernels.cloth.sweep_tiled``: a block sweeps its own tile and a halo in shared
   memory), the same positions: inside the step's graph a launch costs less than the halos, so the colour
   launches are the default and the tiled sweep the version kept beside them;
3. detection (``kernels.detect.launch_frame``, the frame ``DetectGraph`` captures) with a radius
   grown by ``candidate_margin``: the pairs whose spheres could meet during the step, even after the
   response has moved them a little;
4. ``response_rounds`` rounds of: one sweep of the structural springs and the tethers, then inelastic contact
   projections over those candidates (``kernels.cloth.response``: the approaching motion after the time of
   impact removed, each particle's contacts solved together), so that contact and strain limit converge
   together instead of undoing each other, the contacts last.  Tiled, a round is two launches (the sweep
   also applies the round before's contact moves);
5. detection again, exactly (radius R): a pair that was apart at the start and still collides is
   unconverged; its particles keep their start position for this step (the fail-safe, which should be
   rare: ``history`` counts it);
6. the end-of-step overlaps (pairs apart at the start and overlapping at the end: must be 0) and the
   largest structural strain (springs with a free end) are measured on the device; ``commit`` makes
   x1 the new state.

On a GPU the whole step is one CUDA graph (``kernels.capture.Captured``); in the CUDA simulator the
same launches run eagerly.  The host reads back only what it is asked for: ``x`` and ``v`` copy on
demand, ``step()`` returns the step's two ends only if ``read_back`` is true (the default), and the
statistics come through one small buffer of mapped memory.  A step whose detection overflows its
output capacity is undone (from the kept start state), the capacity grown, and the step run again.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
from numba import cuda

import kernels
from kernels.capture import Captured
from kernels.cloth.step import (STRAIN_AIM, STRAIN_SCALE, TETHER_SLACK, TPB_CLOTH, commit, copy_points, max_strain,
                           predict, publish_stats, strain_limit_color, tether_limit)
from kernels.cloth.sweep_tiled import N_COLOURS, N_STRUCTURAL_COLOURS, launch_sweep_tiled
from kernels.detect import block_sizes, launch_frame
from kernels.frame import robust_centre
from kernels.inputs import as_number, as_points, stride_launch
from kernels.methods import Frame
from kernels.methods import get as get_method
from kernels.cloth.response import (TPB_RESPONSE, apply_freeze, apply_projection, count_end_overlaps, freeze_colliding,
                              launch_contact_round, launch_project_contacts)
from scipy import ndimage
from kernels.status import STATUS_TOTAL, grown_capacity, host_view, new_status, overflowed, raise_on_bad_status

from ..grids import triangulate_grid

STRUCTURAL, SHEAR, BEND = 0, 1, 2
# how a strain sweep is launched: "colours", a launch a colour (kernels.cloth.step.strain_limit_color), or "tiled", one
# launch a sweep (kernels.cloth.sweep_tiled); the same positions either way.  Inside a CUDA graph a launch costs less
# than the tiled sweep's halo work (1.56 to 2.25 times the tile's own), so the colour launches are the default,
# measured faster at 24K and at 1M (figures/PERF_NOTES.md); the tiled sweep is kept beside them
SWEEPS = ("colours", "tiled")
# the step's statistics, one int64 each, in mapped memory
STAT_FROZEN, STAT_OVERLAPS, STAT_STRAIN, STAT_SIZE = 0, 1, 2, 4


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


def spring_colours(nx: int, ny: int, spacing: float):
    """The structural and shear springs of a row-major grid in eight colours, no particle twice in a colour:
    [(springs (k, 2), rest (k,), kind), ...] (along x, along y, the two diagonals; each by the parity of its
    first particle's column, or row for springs along y; kind STRUCTURAL or SHEAR)."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    colours = []
    for parity in (0, 1):
        colours.append((idx[:, parity:-1:2], idx[:, parity + 1::2], spacing, STRUCTURAL))
        colours.append((idx[parity:-1:2, :], idx[parity + 1::2, :], spacing, STRUCTURAL))
    for parity in (0, 1):
        colours.append((idx[:-1, parity:-1:2], idx[1:, parity + 1::2], spacing * np.sqrt(2), SHEAR))
        colours.append((idx[:-1, parity + 1::2], idx[1:, parity:-1:2], spacing * np.sqrt(2), SHEAR))
    return [(np.stack([a.ravel(), b.ravel()], 1).astype(np.int64), np.full(a.size, rest), kind)
            for a, b, rest, kind in colours]


def colour_limits(kind: int, stretch_limit: float) -> tuple[float, float]:
    """(stretch, compress) a strain sweep allows a colour of springs, as fractions of the rest length: both
    ``STRAIN_AIM`` x the limit for structural springs; shear springs are held against stretch only (compress 1:
    any shortening), since a curtain squeezed by its rail shears (see ``kernels.cloth.step``)."""
    aim = stretch_limit * STRAIN_AIM
    return (aim, aim) if kind == STRUCTURAL else (aim, 1.0)


def tethers(pinned: np.ndarray, nx: int, ny: int, spacing: float):
    """(anchor (n,) int, length (n,)): each free particle's nearest pinned particle along the rest grid and the
    rest distance to it (-1 and 0 where there is none, or for pinned particles)."""
    n = nx * ny
    if not pinned.any():
        return np.full(n, -1, np.int64), np.zeros(n)
    grid = ~pinned.reshape(ny, nx)
    dist, (iy, ix) = ndimage.distance_transform_edt(grid, return_indices=True)
    anchor = (iy * nx + ix).ravel().astype(np.int64)
    anchor[pinned] = -1
    return anchor, dist.ravel() * spacing


def check_count(name: str, value, least: int) -> int:
    """An integer (not a bool) of at least ``least``, or ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    return int(value)


def check_gravity(value) -> tuple[float, float, float]:
    """Three finite numbers (m/s^2), or ValueError."""
    g = np.asarray(value, np.float64) if not isinstance(value, (str, bytes)) else np.zeros(0)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"gravity must be three finite numbers, got {value!r}")
    return tuple(float(a) for a in g)


def check_sweep(value) -> str:
    if value not in SWEEPS:
        raise ValueError(f"sweep must be one of {SWEEPS}, got {value!r}")
    return value


# The settings the step's launches read when they are recorded, each with its check.  Setting one after the cloth
# is made records the step again: a replayed CUDA graph keeps the value it was recorded with, while the simulator,
# which launches every step anew, would honour the change, and the two would silently part.
RECORDED_SETTINGS = {
    "dt": lambda v: as_number("dt", v, positive=True),
    "gravity": check_gravity,
    "drag": lambda v: as_number("drag", v, positive=False),
    "limit_iterations": lambda v: check_count("limit_iterations", v, 0),
    "response_rounds": lambda v: check_count("response_rounds", v, 1),
    "collisions": bool,
    "sweep": check_sweep,
    "capacity": lambda v: check_count("capacity", v, 1),
}
# settings built into the cloth's device arrays (spring limits, candidate radii, the detection method, the grid)
# when it is made: refused afterwards, since a new Cloth is the only way to change them
FIXED_SETTINGS = frozenset({"stretch_limit", "candidate_margin", "method", "nx", "ny", "n", "rest_length",
                            "origin", "pinned", "drive_groups"})

DEFAULT_DT = 1 / 400  # s: a cloth step, unless a scene asks for another
# Contact rounds a step.  Contact and strain limit are alternating projections, which converge linearly, slowest
# where a contact's normal nearly lines up with a stretched spring (cloth sliding round a table's edge particles).
# A round sweeps only the structural springs (the four colours the strain guarantee is about; the shear colours
# pulled the same particles sideways between two projections), which converges faster per round (and, launched a
# colour at a time, was 7 launches where a full sweep and a contact round are 11; tiled it is 2).  The report's
# staggered drape at R = 0.375 L stretched 14.9% after 12 full rounds; with structural rounds it keeps 10% from 24,
# and the fail-safe stops freezing from 36 (32 still froze at 0.35 L; figures/PERF_NOTES.md has the table).  The
# price: shear springs are limited only before the rounds, and end that drape's steps at up to 15% stretch (the
# strain guarantee and max_strain are about structural springs).
RESPONSE_ROUNDS = 36


def guarantees(history: list[dict], stretch_limit: float) -> dict:
    """A cloth step's three promises over the steps of ``history`` (each step's stats, as ``Cloth.history``
    holds them): the largest structural strain (against ``stretch_limit``), fail-safe freezes after step 10
    (particle-steps) and end-of-step overlaps of pairs that were apart (both must be 0).  The keys are the
    stored runs' own (``validation.sim.run`` writes them; the report reads them)."""
    if not history:
        raise ValueError("no steps taken: a run's guarantees need at least one step")
    return {"max_strain": float(max(s["max_strain"] for s in history)), "stretch_limit": float(stretch_limit),
            "frozen_after_step_10": int(sum(s["frozen"] for s in history[10:])),
            "end_overlaps_total": int(sum(s["end_overlaps"] for s in history))}


class Cloth:
    """Grid cloth. ``x`` (n, 3) initial positions, row-major nx x ny; rest spacing ``rest_length``.

    ``pinned`` (n,) bool: particles that do not move by themselves; ``drive_groups`` (n,) int: for pinned
    particles that follow a drive, its group (-1 for none), and ``drive(step, dt)`` returns one affine map
    (G, 3, 4) per group, in world coordinates, applied to the particles' initial positions.

    Between steps, the settings in ``RECORDED_SETTINGS`` (dt, gravity, drag, the sweep and round counts, collisions,
    the sweep's launch form) may be set like attributes: the value is checked and the step recorded again.  Those
    built into device arrays (``FIXED_SETTINGS``: the strain limit, the candidate margin, the method, the grid)
    cannot, and say so.
    """

    def __init__(self, x, nx: int, ny: int, rest_length: float, pinned=None, dt: float = DEFAULT_DT,
                 radius_over_L: float = 0.4, collisions: bool = True, gravity=(0.0, 0.0, -9.81),
                 stretch_limit: float = 0.1, limit_iterations: int = 4, response_rounds: int = RESPONSE_ROUNDS,
                 drive: Callable[[int, float], np.ndarray] | None = None, drive_groups=None, drag: float = 0.002,
                 method: str = "spatial-hash", candidate_margin: float = 0.5, use_graph: bool = True,
                 sweep: str = "colours"):
        check_grid_side("nx", nx)
        check_grid_side("ny", ny)
        x = as_points("x", x)
        if x.shape != (nx * ny, 3):
            raise ValueError(f"x must have shape ({nx * ny}, 3) for a {nx} x {ny} grid, got {x.shape}")
        self.rest_length = as_number("rest_length", rest_length, positive=True)
        self.dt = dt  # (the settings in RECORDED_SETTINGS are checked by __setattr__)
        self.stretch_limit = as_number("stretch_limit", stretch_limit, positive=False)
        self.drag = drag
        self.candidate_margin = as_number("candidate_margin", candidate_margin, positive=False)
        if not 0.0 < as_number("radius_over_L", radius_over_L, positive=True) <= 0.5:
            raise ValueError(f"radius_over_L must lie in (0, 0.5] (the paper's R <= L/2), got {radius_over_L}")
        self.limit_iterations = limit_iterations
        self.response_rounds = response_rounds
        self._method = get_method(method)
        if not self._method.graphable:
            raise ValueError(f"the cloth step detects with a capturable method ({kernels.GRAPH_METHODS}), "
                             f"got {method!r}")
        self.method = method
        self.sweep = sweep
        self.nx, self.ny, self.n = int(nx), int(ny), int(nx * ny)
        self.collisions, self.drive = collisions, drive
        self.gravity = gravity
        n = self.n
        self.faces = triangulate_grid(x, nx, ny)
        self.springs, self.spring_kind, spring_rest = grid_spring_table(nx, ny, self.rest_length)
        self.pinned = np.zeros(n, bool) if pinned is None else np.asarray(pinned, bool).copy()
        if self.pinned.shape != (n,):
            raise ValueError(f"pinned must have shape ({n},), got {self.pinned.shape}")
        groups = np.full(n, -1, np.int32) if drive_groups is None else np.asarray(drive_groups, np.int32)
        if groups.shape != (n,) or (drive is None and np.any(groups >= 0)) or np.any(groups[~self.pinned] >= 0):
            raise ValueError("drive_groups must be (n,) ints, >= 0 only for pinned particles and only with a drive")
        self.drive_groups = groups
        self.n_groups = int(groups.max()) + 1 if np.any(groups >= 0) else 0
        inv_mass = np.where(self.pinned, 0.0, 1.0)

        # Stiffness for a stable explicit step: the stiffest particle sees about
        # 6.4 k (4 structural, 4 half-stiff shear, 4 tenth-stiff bend springs); keep
        # omega dt = sqrt(6.4 k / m) dt at 0.5.
        k = (0.5 / self.dt) ** 2 / 6.4
        k_of_kind = np.array([k, 0.5 * k, 0.1 * k])[self.spring_kind]
        damp = 0.05 * 2.0 * np.sqrt(k_of_kind)
        both = np.concatenate([self.springs, self.springs[:, ::-1]])
        order = np.lexsort((both[:, 1], both[:, 0]))
        rows = both[order, 0]
        per_edge = lambda a: np.concatenate([a, a])[order].astype(np.float32)  # noqa: E731
        off = np.zeros(n + 1, np.int64)
        np.add.at(off, rows + 1, 1)
        np.cumsum(off, out=off)
        self._host = dict(k=k_of_kind, damp=damp, rest=spring_rest, inv_mass=inv_mass)
        structural = self.springs[self.spring_kind == STRUCTURAL]
        structural = structural[~(self.pinned[structural[:, 0]] & self.pinned[structural[:, 1]])]  # a free end
        self.colours = spring_colours(nx, ny, self.rest_length)
        limited = [(p, r, kind) for p, r, kind in self.colours if len(p)]  # a narrow grid leaves some colours empty
        self.anchor, self.tether_length = tethers(self.pinned, nx, ny, self.rest_length)
        # every coordinate on the device is relative to one origin, chosen once: the detection inside the step
        # takes the device arrays as given, so they must already be centred
        self.origin = robust_centre(x, x)
        self._d = dict(off=cuda.to_device(off), nbr=cuda.to_device(both[order, 1].astype(np.int32)),
                       rest=cuda.to_device(per_edge(spring_rest)), k=cuda.to_device(per_edge(k_of_kind)),
                       damp=cuda.to_device(per_edge(damp)),
                       inv_mass=cuda.to_device(inv_mass.astype(np.float32)),
                       structural=cuda.to_device(structural.astype(np.int32)),
                       structural_rest=cuda.to_device(np.full(len(structural), self.rest_length, np.float32)),
                       group=cuda.to_device(groups), rest_pos=cuda.to_device((x - self.origin).astype(np.float32)),
                       anchor=cuda.to_device(self.anchor.astype(np.int32)),
                       tether=cuda.to_device(self.tether_length.astype(np.float32)),
                       colours=[(cuda.to_device(p.astype(np.int32)), cuda.to_device(r.astype(np.float32)),
                                 *(np.float32(lim) for lim in colour_limits(kind, self.stretch_limit)))
                                for p, r, kind in limited])
        self._d["structural_colours"] = [c for c, (_, _, kind) in zip(self._d["colours"], limited)
                                         if kind == STRUCTURAL]
        # the tiled sweep's colours are all eight, in spring_colours' order (an empty one sweeps nothing)
        self._d["colour_rest"] = cuda.to_device(np.array([r[0] if len(r) else 0.0 for _, r, _ in self.colours],
                                                         np.float32))
        self._d["colour_limits"] = cuda.to_device(np.array([colour_limits(kind, self.stretch_limit)
                                                           for _, _, kind in self.colours], np.float32))
        f32 = lambda: cuda.device_array((n, 3), np.float32)  # noqa: E731
        self._x, self._v = cuda.to_device((x - self.origin).astype(np.float32)), cuda.to_device(np.zeros((n, 3),
                                                                                                      np.float32))
        self._x0, self._v0, self._x1 = f32(), f32(), f32()
        self._x1_spare = f32()  # the tiled sweep writes one buffer while it reads the other
        # the contact rounds' accumulators, two sets: with the tiled sweep, one round's moves are read while the
        # next round's are summed (kernels.cloth.sweep_tiled)
        self._contacts = [(cuda.to_device(np.zeros((n, 6), np.float32)), cuda.to_device(np.zeros((n, 3), np.float32)))
                          for _ in range(2)]
        self._frozen = cuda.to_device(np.zeros(n, np.int8))
        self._drive = cuda.mapped_array((max(self.n_groups, 1), 3, 4), np.float32)
        self._drive[:] = 0.0
        self._stats_mapped = cuda.mapped_array(STAT_SIZE, np.int64)
        # where the step's atomics land: zero at the start of every step (publish_stats clears what it copies)
        self._stats_dev = cuda.to_device(np.zeros(STAT_SIZE, np.int64))
        self._status_candidates, self._status_verify = new_status(), new_status()
        # the same mapped memory as numpy views: what the host reads each step
        self._stats = host_view(self._stats_mapped)
        self._flags = (host_view(self._status_candidates), host_view(self._status_verify))
        self.exclusion = kernels.ExclusionTable(self.springs, n)
        self.ws = kernels.Workspace()
        self.capacity = 2 * n + 64
        self.tpb = block_sizes(None)
        self.radius = radius_over_L * self.rest_length  # sets the device radii (a property)
        self.captured = Captured(self._launch_step, use_graph=use_graph)
        self.step_index = 0
        self.history: list[dict] = []
        self._host_cache = {}

    def __setattr__(self, name, value):
        """Checks the step's settings (``RECORDED_SETTINGS``) and, once the step exists, records it again when one
        changes; refuses ``FIXED_SETTINGS`` after construction."""
        check = RECORDED_SETTINGS.get(name)
        if check is not None:
            value = check(value)
        if "captured" in self.__dict__:
            if name in FIXED_SETTINGS:
                raise AttributeError(f"Cloth.{name} is built into the cloth's device arrays when it is made; make a "
                                     f"new Cloth to change it")
            if check is not None and value != getattr(self, name):
                self.captured.invalidate()
        object.__setattr__(self, name, value)

    # --- state the caller may ask for ----------------------------------------------------------------------

    @property
    def radius(self) -> float:
        return self._radius

    @radius.setter
    def radius(self, value: float) -> None:
        """R; beyond the paper's L/2 only on purpose (the radius sweep goes there to show the distortion)."""
        self._radius = as_number("radius", value, positive=True)
        self._d["r"] = cuda.to_device(np.full(self.n, self._radius, np.float32))
        self._d["r_candidates"] = cuda.to_device(np.full(self.n, self._radius * (1 + self.candidate_margin),
                                                         np.float32))
        if hasattr(self, "captured"):
            self.captured.invalidate()  # the radii live in new buffers: record the step again

    @property
    def x(self) -> np.ndarray:
        """Current positions (n, 3) float64, in world coordinates (a copy from the device, made once per step)."""
        if "x" not in self._host_cache:
            self._host_cache["x"] = self._x.copy_to_host().astype(np.float64) + self.origin
        return self._host_cache["x"]

    @property
    def v(self) -> np.ndarray:
        if "v" not in self._host_cache:
            self._host_cache["v"] = self._v.copy_to_host().astype(np.float64)
        return self._host_cache["v"]

    def set_state(self, x=None, v=None) -> None:
        """Overwrite positions and/or velocities (world coordinates, float64)."""
        if x is not None:
            self._x.copy_to_device((as_points("x", x) - self.origin).astype(np.float32))
        if v is not None:
            self._v.copy_to_device(as_points("v", v).astype(np.float32))
        self._host_cache.clear()

    # --- the step ----------------------------------------------------------------------------------------

    def _other_buffer(self, x):
        return self._x1_spare if x is self._x1 else self._x1

    def _strain_sweeps(self, stream, x1, sweeps: int, structural_only: bool = False, move=None, clear=None):
        """Strain-limiting sweeps of x1: the eight spring colours (or only the four structural ones, as the contact
        rounds sweep), then the tethers.  Returns the buffer that holds the result: x1 itself for the colour-by-
        colour launches, x1 or the step's other buffer for the tiled sweep (each of its sweeps writes the other).
        ``move``, ``clear``: the contact accumulators a tiled sweep applies first and clears (``kernels.cloth.sweep_tiled``;
        the colour path leaves that to ``apply_projection``)."""
        d = self._d
        if self.sweep == "tiled":
            n_colours = N_STRUCTURAL_COLOURS if structural_only else N_COLOURS
            for k in range(sweeps):
                out = self._other_buffer(x1)
                launch_sweep_tiled(stream, x1, out, self.nx, self.ny, d["inv_mass"], d["colour_rest"],
                                   d["colour_limits"], n_colours, d["anchor"], d["tether"], np.float32(TETHER_SLACK),
                                   move=move if k == 0 else None, clear=clear if k == 0 else None)
                x1 = out
            return x1
        colours = d["structural_colours"] if structural_only else d["colours"]
        for _ in range(sweeps):
            for springs, rest, stretch, compress in colours:
                stride_launch(strain_limit_color, springs.shape[0], TPB_CLOTH, stream, x1, springs, rest, stretch,
                              compress, d["inv_mass"])
            stride_launch(tether_limit, self.n, TPB_CLOTH, stream, x1, d["anchor"], d["tether"],
                          np.float32(TETHER_SLACK))
        return x1

    def strain_sweep(self, x, structural_only: bool = False) -> np.ndarray:
        """One strain sweep of positions ``x`` ((n, 3) world coordinates) on the device, launched as the step
        launches its sweeps (``sweep``); returns the swept positions as float64.  For lessons and checks, between
        steps (a tiled sweep uses the step's end-position buffer as its other buffer)."""
        start = cuda.to_device((as_points("x", x) - self.origin).astype(np.float32))
        end = self._strain_sweeps(cuda.default_stream(), start, 1, structural_only=structural_only)
        return end.copy_to_host().astype(np.float64) + self.origin

    def _contact_rounds(self, stream, x1, found):
        """``response_rounds`` rounds of a structural sweep then a contact projection over the candidates
        ``found``; returns the buffer that holds the result.  Colour by colour, a round is the sweep's launches
        and ``launch_contact_round``'s two; tiled, the sweep also applies the round before's moves, so a round is
        two launches and one ``apply_projection`` ends the last."""
        d = self._d
        args = (found.pairs, found.offsets, d["inv_mass"], d["r"])
        if self.sweep != "tiled":
            normal, rhs = self._contacts[0]
            for _ in range(self.response_rounds):
                x1 = self._strain_sweeps(stream, x1, 1, structural_only=True)
                launch_contact_round(stream, self._x0, x1, *args, normal, rhs, self.capacity)
            return x1
        for k in range(self.response_rounds):
            fill = self._contacts[k % 2]
            x1 = self._strain_sweeps(stream, x1, 1, structural_only=True,
                                     move=self._contacts[(k - 1) % 2] if k else None, clear=fill)
            launch_project_contacts(stream, self._x0, x1, *args, *fill, self.capacity)
        last = self._contacts[(self.response_rounds - 1) % 2]
        stride_launch(apply_projection, self.n, TPB_RESPONSE, stream, x1, *last)
        return x1

    def _detect(self, stream, x1, radius, status):
        frame = Frame(self.n, self._x0, x1, radius, self.exclusion.d_off, self.exclusion.d_nbr, status, self.ws,
                      self.tpb, stream=stream)
        return launch_frame(self._method, frame, capacity=self.capacity)

    def _launch_step(self, stream) -> None:
        """The whole step as launches on ``stream`` (no allocation after the first call, no host read)."""
        d, n = self._d, self.n
        gx, gy, gz = (np.float32(g) for g in self.gravity)
        stride_launch(predict, n, TPB_CLOTH, stream, self._x, self._v, d["off"], d["nbr"], d["rest"], d["k"],
                      d["damp"], d["inv_mass"], gx, gy, gz, np.float32(self.dt), np.float32(self.drag), d["group"],
                      d["rest_pos"], self._drive, self._x0, self._v0, self._x1)
        x1 = self._strain_sweeps(stream, self._x1, self.limit_iterations)
        if self.collisions:
            found = self._detect(stream, x1, d["r_candidates"], self._status_candidates)
            x1 = self._contact_rounds(stream, x1, found)
        if x1 is not self._x1:  # an odd number of tiled sweeps ended in the other buffer
            stride_launch(copy_points, n, TPB_CLOTH, stream, x1, self._x1)
        x1 = self._x1
        if self.collisions:
            check = self._detect(stream, x1, d["r"], self._status_verify)
            stride_launch(freeze_colliding, self.capacity, TPB_RESPONSE, stream, self._x0, check.pairs, check.toi,
                          check.offsets, d["inv_mass"], d["r"], self._frozen)
            stride_launch(apply_freeze, n, TPB_CLOTH, stream, self._x0, x1, self._frozen, self._stats_dev, STAT_FROZEN)
            stride_launch(count_end_overlaps, self.capacity, TPB_RESPONSE, stream, self._x0, x1, check.pairs,
                          check.offsets, d["r"], self._stats_dev, STAT_OVERLAPS)
        stride_launch(max_strain, d["structural"].shape[0], TPB_CLOTH, stream, x1, d["structural"],
                      d["structural_rest"], self._stats_dev, STAT_STRAIN)
        stride_launch(commit, n, TPB_CLOTH, stream, self._x0, x1, np.float32(1.0 / self.dt), self._x, self._v)
        stride_launch(publish_stats, STAT_SIZE, 32, stream, self._stats_dev, self._stats_mapped)

    def drive_maps(self, step: int, dt: float) -> np.ndarray:
        """``drive(step, dt)`` checked: (n_groups, 3, 4) finite float64 affine maps (world coordinates), the one
        reading of the drive that the device step and its float64 twin share.  A wrong shape or a NaN would
        otherwise surface later, as NaN positions in some kernel, with nothing naming the drive."""
        got = np.asarray(self.drive(step, dt), np.float64)
        if got.size != self.n_groups * 12 or not np.all(np.isfinite(got)):
            raise ValueError(f"drive({step}, {dt}) must return {self.n_groups} finite (3, 4) affine maps (one per "
                             f"drive group), got shape {got.shape}"
                             + ("" if got.size != self.n_groups * 12 else " with NaN or inf"))
        return got.reshape(self.n_groups, 3, 4)

    def _write_drive(self, step: int, dt: float) -> None:
        """This step's affine map per drive group, moved into the cloth's centred coordinates, to mapped memory."""
        if self.drive is None or self.n_groups == 0:
            return
        maps = self.drive_maps(step, dt)
        a, b = maps[:, :, :3], maps[:, :, 3]
        # world: y = A x + b.  Centred (c = origin): y - c = A (x_c + c) + b - c
        self._drive[:] = np.concatenate([a, (a @ self.origin + b - self.origin)[:, :, None]], axis=2)

    def step(self, dt: float | None = None, read_back: bool = True):
        """Advance one step; returns (x0, x1) of the step as float64 (n, 3) world arrays if ``read_back``."""
        if dt is not None:
            self.dt = dt  # a new dt records the step again (__setattr__)
        t_start = time.perf_counter()
        self._write_drive(self.step_index + 1, self.dt)
        candidates, verify = self._flags
        statuses = (candidates, verify) if self.collisions else ()
        while True:
            self._stats[:] = 0
            candidates[:] = 0
            verify[:] = 0
            self.captured.run()
            for status in statuses:
                raise_on_bad_status_except_overflow(status, self.method)
            overflow = [int(s[STATUS_TOTAL]) for s in statuses if overflowed(s)]
            if not overflow:
                break
            # undo the step from the kept start state, grow the output, record the step again, and redo it
            self._x.copy_to_device(self._x0)
            self._v.copy_to_device(self._v0)
            self.capacity = grown_capacity(max(overflow), self.capacity)  # (records the step again)
        stats = {"step": self.step_index, "candidates": int(candidates[STATUS_TOTAL]),
                 "pairs": int(verify[STATUS_TOTAL]) if self.collisions else 0,
                 "frozen": int(self._stats[STAT_FROZEN]), "end_overlaps": int(self._stats[STAT_OVERLAPS]),
                 "max_strain": float(self._stats[STAT_STRAIN]) / STRAIN_SCALE,
                 "step_ms": (time.perf_counter() - t_start) * 1e3}
        self.step_index += 1
        self.history.append(stats)
        self._host_cache.clear()
        if read_back:
            x0 = self._x0.copy_to_host().astype(np.float64) + self.origin
            return x0, self.x
        return None

    # --- checks -------------------------------------------------------------------------------------------

    def guarantees(self) -> dict:
        """``guarantees`` (the module's function) over the steps taken so far."""
        return guarantees(self.history, self.stretch_limit)

    def reference_step(self, x, v, dt: float | None = None):
        """Float64 numpy twin of ``step`` from state (x, v) (world coordinates): the same forces, integration,
        drive, strain sweeps, candidates (``kernels.reference``, radius grown by the margin), contact rounds,
        exact check and fail-safe.  Returns (x1, stats) with stats like ``history``'s."""
        from validation.sim import twin as cloth_reference

        return cloth_reference.step(self, np.asarray(x, np.float64), np.asarray(v, np.float64),
                                    self.dt if dt is None else float(dt))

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
        x = self.x
        ax.plot_trisurf(x[:, 0], x[:, 1], x[:, 2], triangles=self.faces, cmap="viridis",
                        linewidth=0.1, edgecolor="k", antialiased=True)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(title or f"{self.n} particles, step {self.step_index}")
        ax.set_box_aspect(np.ptp(x, axis=0) + 1e-9)
        if own and path is not None:
            fig.savefig(path, dpi=110, bbox_inches="tight")
            plt.close(fig)
        return ax


def raise_on_bad_status_except_overflow(status, method: str) -> None:
    """The detection's flags inside a step: bad input and a mismatch raise; an overflow is the step's to redo."""
    if overflowed(status):
        return
    raise_on_bad_status(status, method)


