"""What a cloth is and how it is stepped: ``ClothModel`` (fixed when the cloth is made) and ``StepSettings``.

Split as Warp splits ``Model`` from ``State``: the model is what no step changes (the grid, its springs in
their colours, stiffness, inverse masses, the tethers to the pinned particles, the drive, the origin every
device coordinate is measured from); the state (``validation.sim.state``) is what a step writes.  Both the
device step (``validation.sim.cloth.Cloth``) and its float64 twin (``validation.sim.twin``) read the same
model through its public fields, so the two cannot disagree about what the cloth is.

``StepSettings`` are the values the step's launches read when they are recorded (dt, gravity, drag, the
sweep and round counts, collisions, the sweep's launch form, the output capacity, the radius).  They may
change between steps; the driver records its graph again when one does.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from scipy import ndimage

from kernels.cloth.step import STRAIN_AIM, TETHER_SLACK
from kernels.frame import centre_and_round, check_float32_radius, robust_centre
from kernels.inputs import as_number, as_points

from ..grids import triangulate_grid

STRUCTURAL, SHEAR, BEND = 0, 1, 2
# how a strain sweep is launched: "colours", a launch a colour (kernels.cloth.step.strain_limit_color), or "tiled",
# one launch a sweep (kernels.cloth.sweep_tiled); the same positions either way.  Inside a CUDA graph a launch
# costs less than the tiled sweep's halo work (1.56 to 2.25 times the tile's own), so the colour launches are the
# default, measured faster at 24K and at 1M (figures/PERF_NOTES.md); the tiled sweep is kept beside them
SWEEPS = ("colours", "tiled")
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


# --- checks of the values a cloth is made with -------------------------------------------------------------

def check_grid_side(name: str, value) -> int:
    """A cloth grid side: an integer >= 2 (a grid of one row or column has no quads, so no triangles)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 2:
        raise ValueError(f"{name} must be an integer >= 2 (a cloth grid needs at least 2 x 2 particles), got {value!r}")
    return int(value)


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


def check_radius_over_l(value) -> float:
    if not 0.0 < as_number("radius_over_L", value, positive=True) <= 0.5:
        raise ValueError(f"radius_over_L must lie in (0, 0.5] (the paper's R <= L/2), got {value}")
    return float(value)


# --- the grid's springs, colours and tethers ---------------------------------------------------------------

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


def stiffness(kind: np.ndarray, dt: float):
    """(k, damping) per spring for a stable explicit step of ``dt``: the stiffest particle sees about 6.4 k
    (4 structural, 4 half-stiff shear, 4 tenth-stiff bend springs); keep omega dt = sqrt(6.4 k / m) dt at 0.5."""
    k = (0.5 / dt) ** 2 / 6.4
    k_of_kind = np.array([k, 0.5 * k, 0.1 * k])[kind]
    return k_of_kind, 0.05 * 2.0 * np.sqrt(k_of_kind)


# --- the model ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ClothModel:
    """A grid cloth as no step changes it (float64 host arrays; ``validation.sim.state.DeviceModel`` uploads
    them).  Make one with ``ClothModel.grid``."""

    nx: int
    ny: int
    rest_length: float  # L, the structural springs' rest length
    origin: np.ndarray  # (3,) float64: subtracted from every coordinate on the device (the rest shape's robust centre)
    rest_centred: np.ndarray  # (n, 3) float32: the rest positions minus the origin, rounded once (what the device holds)
    pinned: np.ndarray  # (n,) bool: particles that do not move by themselves
    inv_mass: np.ndarray  # (n,) float64: 0 for pinned particles, else 1
    drive_groups: np.ndarray  # (n,) int32: a pinned particle's drive group, -1 for none
    drive: Callable[[int, float], np.ndarray] | None  # drive(step, dt) -> (groups, 3, 4) affine maps, world coordinates
    faces: np.ndarray  # (f, 3) triangles, each quad split along its shorter diagonal
    springs: np.ndarray  # (s, 2) structural, shear and bend springs
    spring_kind: np.ndarray  # (s,) STRUCTURAL, SHEAR or BEND
    spring_rest: np.ndarray  # (s,) rest lengths
    spring_k: np.ndarray  # (s,) stiffness
    spring_damp: np.ndarray  # (s,) damping
    colours: list  # [(springs (k, 2), rest (k,), kind)] x 8, spring_colours' order
    anchor: np.ndarray  # (n,) each free particle's tether anchor (-1: none)
    tether_length: np.ndarray  # (n,) rest distance to the anchor
    stretch_limit: float  # the structural strain the step guarantees (the limiters aim at STRAIN_AIM of it)
    candidate_margin: float  # the candidates' radius is R (1 + margin): pairs that could meet after the response
    method: str  # the detection method inside the step (one of kernels.GRAPH_METHODS)
    tether_slack: float = TETHER_SLACK  # stretch a tether allows along its path
    stiffness_dt: float = DEFAULT_DT  # the dt the springs' stiffness was chosen for
    scene: dict = field(default_factory=dict)  # what the scene that made the cloth says about it (upper_layer, ...)

    @classmethod
    def grid(cls, x, nx: int, ny: int, rest_length: float, *, pinned=None, drive=None, drive_groups=None,
             stretch_limit: float = 0.1, candidate_margin: float = 0.5, method: str = "spatial-hash",
             stiffness_dt: float = DEFAULT_DT, tether_slack: float = TETHER_SLACK, scene: dict | None = None):
        """The model of a row-major nx x ny grid with initial (rest) positions ``x`` (n, 3), checked."""
        nx, ny = check_grid_side("nx", nx), check_grid_side("ny", ny)
        n = nx * ny
        x = as_points("x", x)
        if x.shape != (n, 3):
            raise ValueError(f"x must have shape ({n}, 3) for a {nx} x {ny} grid, got {x.shape}")
        rest_length = as_number("rest_length", rest_length, positive=True)
        pinned = np.zeros(n, bool) if pinned is None else np.asarray(pinned, bool).copy()
        if pinned.shape != (n,):
            raise ValueError(f"pinned must have shape ({n},), got {pinned.shape}")
        groups = np.full(n, -1, np.int32) if drive_groups is None else np.asarray(drive_groups, np.int32)
        if groups.shape != (n,) or (drive is None and np.any(groups >= 0)) or np.any(groups[~pinned] >= 0):
            raise ValueError("drive_groups must be (n,) ints, >= 0 only for pinned particles and only with a drive")
        springs, kind, rest = grid_spring_table(nx, ny, rest_length)
        k, damp = stiffness(kind, as_number("dt", stiffness_dt, positive=True))
        anchor, tether_length = tethers(pinned, nx, ny, rest_length)
        # one origin for every device coordinate of the run, chosen as the input boundary chooses a frame's
        # (kernels.frame): the detection inside the step then takes its device arrays as given
        origin = robust_centre(x, x)
        rest_centred, _ = centre_and_round(x, x, origin)
        return cls(nx=nx, ny=ny, rest_length=rest_length, origin=origin, rest_centred=rest_centred, pinned=pinned,
                   inv_mass=np.where(pinned, 0.0, 1.0), drive_groups=groups, drive=drive,
                   faces=triangulate_grid(x, nx, ny), springs=springs, spring_kind=kind, spring_rest=rest,
                   spring_k=k, spring_damp=damp, colours=spring_colours(nx, ny, rest_length), anchor=anchor,
                   tether_length=tether_length,
                   stretch_limit=as_number("stretch_limit", stretch_limit, positive=False),
                   candidate_margin=as_number("candidate_margin", candidate_margin, positive=False),
                   method=method, tether_slack=float(tether_slack), stiffness_dt=float(stiffness_dt),
                   scene=dict(scene or {}))

    @property
    def n(self) -> int:
        return self.nx * self.ny

    @property
    def n_groups(self) -> int:
        return int(self.drive_groups.max()) + 1 if np.any(self.drive_groups >= 0) else 0

    @property
    def rest_positions(self) -> np.ndarray:
        """(n, 3) float64 world coordinates of the rest shape as the device holds it (rounded once)."""
        return self.rest_centred.astype(np.float64) + self.origin

    @property
    def structural_free(self) -> np.ndarray:
        """The structural springs with a free end: the springs the strain guarantee is about."""
        s = self.springs[self.spring_kind == STRUCTURAL]
        return s[~(self.pinned[s[:, 0]] & self.pinned[s[:, 1]])]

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

    def strain(self, x: np.ndarray) -> np.ndarray:
        """Per-spring relative stretch (length / rest - 1) of the structural springs, at positions ``x``."""
        s = self.springs[self.spring_kind == STRUCTURAL]
        return np.linalg.norm(x[s[:, 0]] - x[s[:, 1]], axis=1) / self.rest_length - 1.0


@dataclass(frozen=True)
class StepSettings:
    """What a step's launches read when they are recorded; ``RECORDED_SETTINGS`` checks each one."""

    radius: float  # R
    dt: float = DEFAULT_DT
    gravity: tuple = (0.0, 0.0, -9.81)
    drag: float = 0.002
    limit_iterations: int = 4  # strain sweeps before detection
    response_rounds: int = RESPONSE_ROUNDS  # contact rounds (a structural sweep, then the projections)
    collisions: bool = True
    sweep: str = "colours"  # SWEEPS
    capacity: int = 64  # detection output slots (grown when a step overflows them)


# Each setting's check.  Setting one on a Cloth records its step again: a replayed CUDA graph keeps the value it
# was recorded with, while the simulator, which launches every step anew, would honour the change, and the two
# would silently part.
def check_radius(value) -> float:
    """A positive radius inside the certified domain (``kernels.precision``: 2^-100 <= R <= 1e37), or ValueError."""
    radius = as_number("radius", value, positive=True)
    check_float32_radius(radius)
    return radius


RECORDED_SETTINGS = {
    "radius": check_radius,
    "dt": lambda v: as_number("dt", v, positive=True),
    "gravity": check_gravity,
    "drag": lambda v: as_number("drag", v, positive=False),
    "limit_iterations": lambda v: check_count("limit_iterations", v, 0),
    "response_rounds": lambda v: check_count("response_rounds", v, 1),
    "collisions": bool,
    "sweep": check_sweep,
    "capacity": lambda v: check_count("capacity", v, 1),
}


def checked_settings(**values) -> StepSettings:
    """``StepSettings`` with every value given checked (``RECORDED_SETTINGS``)."""
    return StepSettings(**{name: RECORDED_SETTINGS[name](v) for name, v in values.items()})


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


class ClothView:
    """What every driver of a cloth (the device's ``Cloth``, the twin's ``TwinCloth``) reads off its ``model``
    and ``settings``: the model's fields are read-only here (a new cloth is the only way to change them)."""

    model: ClothModel
    settings: StepSettings

    n = property(lambda self: self.model.n)
    nx = property(lambda self: self.model.nx)
    ny = property(lambda self: self.model.ny)
    rest_length = property(lambda self: self.model.rest_length)
    origin = property(lambda self: self.model.origin)
    pinned = property(lambda self: self.model.pinned)
    drive_groups = property(lambda self: self.model.drive_groups)
    drive = property(lambda self: self.model.drive)
    faces = property(lambda self: self.model.faces)
    springs = property(lambda self: self.model.springs)
    spring_kind = property(lambda self: self.model.spring_kind)
    colours = property(lambda self: self.model.colours)
    anchor = property(lambda self: self.model.anchor)
    tether_length = property(lambda self: self.model.tether_length)
    stretch_limit = property(lambda self: self.model.stretch_limit)
    candidate_margin = property(lambda self: self.model.candidate_margin)
    method = property(lambda self: self.model.method)
    n_groups = property(lambda self: self.model.n_groups)

    def __getattr__(self, name):
        """The scene's own facts (``upper_layer``, ``close_steps``) and the step settings, by name."""
        if name in ("model", "settings"):  # not set yet: no recursion
            raise AttributeError(name)
        if name in self.model.scene:
            return self.model.scene[name]
        if name in RECORDED_SETTINGS:
            return getattr(self.settings, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name, value):
        """A step setting (``RECORDED_SETTINGS``) is checked and replaces the settings (``settings_changed`` is
        told); a model field is refused: it is built into the cloth's device arrays when the cloth is made."""
        if name in RECORDED_SETTINGS:
            value = RECORDED_SETTINGS[name](value)
            if "settings" in self.__dict__ and value != getattr(self.settings, name):
                object.__setattr__(self, "settings", replace(self.settings, **{name: value}))
                self.settings_changed(name)
            return
        if name == "drive":  # read by the host each step, not built into device arrays: a model with another drive
            object.__setattr__(self, "model", replace(self.model, drive=value))
            return
        if isinstance(ClothView.__dict__.get(name), property):  # a model field
            raise AttributeError(f"{type(self).__name__}.{name} is built into the cloth's device arrays when it is "
                                 f"made; make a new {type(self).__name__} to change it")
        object.__setattr__(self, name, value)

    def settings_changed(self, name: str) -> None:
        """Called after a step setting changed (the device driver records its step again)."""

    def strain(self, x=None) -> np.ndarray:
        """Per-spring relative stretch (length / rest - 1) of structural springs (now, or at ``x``)."""
        return self.model.strain(self.x if x is None else x)

    def drive_maps(self, step: int, dt: float) -> np.ndarray:
        return self.model.drive_maps(step, dt)
