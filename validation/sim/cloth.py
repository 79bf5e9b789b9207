"""A mass-spring cloth on a regular grid, stepped on the device as one captured sequence of kernels.

Driver in the style of Warp's examples: ``step()`` advances one time step; ``render()`` draws it.  A ``Cloth``
holds a ``ClothModel`` (what no step changes: ``validation.sim.model``), its ``StepSettings``, the model's
device arrays, the ``ClothState`` a step writes and the step's own buffers (``validation.sim.state``), all in
coordinates centred once on the model's origin, so the detection inside the step takes them as given.  Each
step, in order:

1. ``predict``: keep the start state, gather spring forces and integrate (symplectic Euler) to the end
   positions x1; driven particles go to their targets (an affine map per drive group, written by the host
   into mapped memory before the step);
2. ``limit_iterations`` sweeps of strain limiting (``kernels.cloth.step``: Gauss-Seidel over eight colours
   of structural and shear springs, then the tethers to the pinned particles) keep springs within
   ``stretch_limit`` of their rest length.  Each sweep is a launch a colour (``kernels.cloth.step``), or with
   ``sweep="tiled"`` one launch (``kernels.cloth.sweep_tiled``: a block sweeps its own tile and a halo in
   shared memory), the same positions: inside the step's graph a launch costs less than the halos, so the
   colour launches are the default and the tiled sweep the version kept beside them;
3. detection (``kernels.launch_detection``, the frame ``DetectGraph`` captures) with a radius grown by
   ``candidate_margin``: the pairs whose spheres could meet during the step, even after the response has
   moved them a little;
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
Positions enter through the detection's own input boundary (``kernels.frame.frame_points``: checked,
centred on the model's origin, rounded once).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
from numba import cuda

import kernels
from kernels.capture import Captured
from kernels.cloth.response import (TPB_RESPONSE, apply_freeze, apply_projection, count_end_overlaps,
                                    freeze_colliding, launch_contact_round, launch_project_contacts)
from kernels.cloth.step import (STRAIN_SCALE, TPB_CLOTH, commit, copy_points, max_strain, predict, publish_stats,
                                strain_limit_color, tether_limit)
from kernels.cloth.sweep_tiled import N_COLOURS, N_STRUCTURAL_COLOURS, launch_sweep_tiled
from kernels.frame import frame_points
from kernels.inputs import as_points, stride_launch
from kernels.methods import get as get_method
from kernels.memory import require_frame_memory
from kernels.status import STATUS_TOTAL, grown_capacity, overflowed, raise_on_bad_status

from . import twin
from .model import (DEFAULT_DT, RESPONSE_ROUNDS, SWEEPS, ClothModel, ClothView, check_radius_over_l,  # noqa: F401
                    checked_settings, guarantees)
from .state import STAT_FROZEN, STAT_OVERLAPS, STAT_STRAIN, STAT_SIZE, ClothState, DeviceModel, StepBuffers


class Cloth(ClothView):
    """Grid cloth. ``x`` (n, 3) initial positions, row-major nx x ny; rest spacing ``rest_length``.

    ``pinned`` (n,) bool: particles that do not move by themselves; ``drive_groups`` (n,) int: for pinned
    particles that follow a drive, its group (-1 for none), and ``drive(step, dt)`` returns one affine map
    (G, 3, 4) per group, in world coordinates, applied to the particles' initial positions.

    Between steps, the step settings (``validation.sim.model.RECORDED_SETTINGS``: the radius, dt, gravity,
    drag, the sweep and round counts, collisions, the sweep's launch form) may be set like attributes: the value
    is checked and the step recorded again.  The model's fields (the strain limit, the candidate margin, the
    method, the grid) cannot, and say so.
    """

    def __init__(self, x, nx: int, ny: int, rest_length: float, pinned=None, dt: float = DEFAULT_DT,
                 radius_over_L: float = 0.4, collisions: bool = True, gravity=(0.0, 0.0, -9.81),
                 stretch_limit: float = 0.1, limit_iterations: int = 4, response_rounds: int = RESPONSE_ROUNDS,
                 drive: Callable[[int, float], np.ndarray] | None = None, drive_groups=None, drag: float = 0.002,
                 method: str = "spatial-hash", candidate_margin: float = 0.5, use_graph: bool = True,
                 sweep: str = "colours", tether_slack: float | None = None, scene: dict | None = None):
        if not get_method(method).graphable:
            raise ValueError(f"the cloth step detects with a capturable method ({kernels.GRAPH_METHODS}), "
                             f"got {method!r}")
        extra = {} if tether_slack is None else {"tether_slack": tether_slack}
        model = ClothModel.grid(x, nx, ny, rest_length, pinned=pinned, drive=drive, drive_groups=drive_groups,
                                stretch_limit=stretch_limit, candidate_margin=candidate_margin, method=method,
                                stiffness_dt=dt, scene=scene, **extra)
        n = model.n
        self.model = model
        self.settings = checked_settings(radius=check_radius_over_l(radius_over_L) * model.rest_length, dt=dt,
                                         gravity=gravity, drag=drag, limit_iterations=limit_iterations,
                                         response_rounds=response_rounds, collisions=collisions, sweep=sweep,
                                         capacity=2 * n + 64)
        self.ws = kernels.Workspace()
        self.exclusion = kernels.ExclusionTable(model.springs, n)
        if self.settings.collisions:  # the detection frame's buffers: a clear error before the step's allocations
            self._require_memory("Cloth")
        self.state = ClothState(cuda.device_array((n, 3), np.float32),
                                cuda.to_device(np.zeros((n, 3), np.float32)))
        rest_pos = cuda.device_array((n, 3), np.float32)
        frame_points(x, x, self.ws, into=(self.state.x, rest_pos), n=n, origin=model.origin)
        self.device = DeviceModel.upload(model, rest_pos)
        self.device.set_radius(model, self.settings.radius)
        self.buffers = StepBuffers.allocate(n, model.n_groups)
        self._stats = self.buffers.stats  # numpy views of the mapped memory, made once
        self._flags = self.buffers.flags
        self.tpb = kernels.block_sizes(None, get_method(method))
        self.captured = Captured(self._launch_step, use_graph=use_graph)
        self.step_index = 0
        self.history: list[dict] = []
        self._host_cache = {}

    def _require_memory(self, what: str, capacity: int | None = None) -> None:
        """``kernels.memory.require_frame_memory`` for the step's detection frame (n, ``capacity``: default the
        settings')."""
        require_frame_memory(self.model.n, capacity or self.settings.capacity, self.model.method, self.ws,
                             self.exclusion, what=what)

    def settings_changed(self, name: str) -> None:
        if name == "collisions" and self.settings.collisions:
            self._require_memory("Cloth")
        if name == "radius":
            self.device.set_radius(self.model, self.settings.radius)  # new buffers: the old step points elsewhere
        self.captured.invalidate()

    # --- state the caller may ask for ----------------------------------------------------------------------

    @property
    def x(self) -> np.ndarray:
        """Current positions (n, 3) float64, in world coordinates (a copy from the device, made once per step)."""
        if "x" not in self._host_cache:
            self._host_cache["x"] = self.state.x.copy_to_host().astype(np.float64) + self.origin
        return self._host_cache["x"]

    @property
    def v(self) -> np.ndarray:
        if "v" not in self._host_cache:
            self._host_cache["v"] = self.state.v.copy_to_host().astype(np.float64)
        return self._host_cache["v"]

    def set_state(self, x=None, v=None) -> None:
        """Overwrite positions and/or velocities (world coordinates, float64)."""
        if x is not None:
            frame_points(x, x, self.ws, into=(self.state.x, self.buffers.x1_spare), n=self.n, origin=self.origin)
        if v is not None:
            self.state.v.copy_to_device(as_points("v", v).astype(np.float32))
        self._host_cache.clear()

    # --- the step ----------------------------------------------------------------------------------------

    def _strain_sweeps(self, stream, x1, sweeps: int, structural_only: bool = False, move=None, clear=None):
        """Strain-limiting sweeps of x1: the eight spring colours (or only the four structural ones, as the contact
        rounds sweep), then the tethers.  Returns the buffer that holds the result: x1 itself for the colour-by-
        colour launches, x1 or the step's other buffer for the tiled sweep (each of its sweeps writes the other).
        ``move``, ``clear``: the contact accumulators a tiled sweep applies first and clears
        (``kernels.cloth.sweep_tiled``; the colour path leaves that to ``apply_projection``)."""
        d = self.device
        if self.settings.sweep == "tiled":
            n_colours = N_STRUCTURAL_COLOURS if structural_only else N_COLOURS
            for k in range(sweeps):
                out = self.buffers.other(x1)
                launch_sweep_tiled(stream, x1, out, self.nx, self.ny, d.inv_mass, d.colour_rest, d.colour_limits,
                                   n_colours, d.anchor, d.tether, d.tether_slack,
                                   move=move if k == 0 else None, clear=clear if k == 0 else None)
                x1 = out
            return x1
        colours = d.structural_colours if structural_only else d.colours
        for _ in range(sweeps):
            for springs, rest, stretch, compress in colours:
                stride_launch(strain_limit_color, springs.shape[0], TPB_CLOTH, stream, x1, springs, rest, stretch,
                              compress, d.inv_mass)
            stride_launch(tether_limit, self.n, TPB_CLOTH, stream, x1, d.anchor, d.tether, d.tether_slack)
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
        b, rounds, capacity = self.buffers, self.settings.response_rounds, self.settings.capacity
        args = (found.pairs, found.offsets, self.device.inv_mass, self.device.radius)
        if self.settings.sweep != "tiled":
            normal, rhs = b.contacts[0]
            for _ in range(rounds):
                x1 = self._strain_sweeps(stream, x1, 1, structural_only=True)
                launch_contact_round(stream, b.x0, x1, *args, normal, rhs, capacity)
            return x1
        for k in range(rounds):
            fill = b.contacts[k % 2]
            x1 = self._strain_sweeps(stream, x1, 1, structural_only=True,
                                     move=b.contacts[(k - 1) % 2] if k else None, clear=fill)
            launch_project_contacts(stream, b.x0, x1, *args, *fill, capacity)
        stride_launch(apply_projection, self.n, TPB_RESPONSE, stream, x1, *b.contacts[(rounds - 1) % 2])
        return x1

    def _detect(self, stream, x1, radius, status):
        return kernels.launch_detection(self.method, self.buffers.x0, x1, radius, self.exclusion, status, self.ws,
                                        self.tpb, stream, self.settings.capacity)

    def _launch_step(self, stream) -> None:
        """The whole step as launches on ``stream`` (no allocation after the first call, no host read)."""
        d, b, s, st, n = self.device, self.buffers, self.settings, self.state, self.n
        gx, gy, gz = (np.float32(g) for g in s.gravity)
        stride_launch(predict, n, TPB_CLOTH, stream, st.x, st.v, d.spring_off, d.spring_nbr, d.spring_rest,
                      d.spring_k, d.spring_damp, d.inv_mass, gx, gy, gz, np.float32(s.dt), np.float32(s.drag),
                      d.group, d.rest_pos, b.drive, b.x0, b.v0, b.x1)
        x1 = self._strain_sweeps(stream, b.x1, s.limit_iterations)
        if s.collisions:
            found = self._detect(stream, x1, d.radius_candidates, b.status_candidates)
            x1 = self._contact_rounds(stream, x1, found)
        if x1 is not b.x1:  # an odd number of tiled sweeps ended in the other buffer
            stride_launch(copy_points, n, TPB_CLOTH, stream, x1, b.x1)
        x1 = b.x1
        if s.collisions:
            check = self._detect(stream, x1, d.radius, b.status_verify)
            stride_launch(freeze_colliding, s.capacity, TPB_RESPONSE, stream, b.x0, check.pairs, check.toi,
                          check.offsets, d.inv_mass, d.radius, b.frozen)
            stride_launch(apply_freeze, n, TPB_CLOTH, stream, b.x0, x1, b.frozen, b.stats_dev, STAT_FROZEN)
            stride_launch(count_end_overlaps, s.capacity, TPB_RESPONSE, stream, b.x0, x1, check.pairs,
                          check.offsets, d.radius, b.stats_dev, STAT_OVERLAPS)
        stride_launch(max_strain, d.structural.shape[0], TPB_CLOTH, stream, x1, d.structural, d.structural_rest,
                      b.stats_dev, STAT_STRAIN)
        stride_launch(commit, n, TPB_CLOTH, stream, b.x0, x1, np.float32(1.0 / s.dt), st.x, st.v)
        stride_launch(publish_stats, STAT_SIZE, 32, stream, b.stats_dev, b.stats_mapped)

    def _write_drive(self, step: int, dt: float) -> None:
        """This step's affine map per drive group, moved into the cloth's centred coordinates, to mapped memory."""
        if self.drive is None or self.n_groups == 0:
            return
        maps = self.drive_maps(step, dt)
        a, b = maps[:, :, :3], maps[:, :, 3]
        # world: y = A x + b.  Centred (c = origin): y - c = A (x_c + c) + b - c
        self.buffers.drive[:] = np.concatenate([a, (a @ self.origin + b - self.origin)[:, :, None]], axis=2)

    def step(self, dt: float | None = None, read_back: bool = True):
        """Advance one step; returns (x0, x1) of the step as float64 (n, 3) world arrays if ``read_back``."""
        if dt is not None:
            self.dt = dt  # a new dt records the step again
        t_start = time.perf_counter()
        self._write_drive(self.step_index + 1, self.settings.dt)
        candidates, verify = self._flags
        statuses = (candidates, verify) if self.settings.collisions else ()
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
            self.state.x.copy_to_device(self.buffers.x0)
            self.state.v.copy_to_device(self.buffers.v0)
            grown = grown_capacity(max(overflow), self.settings.capacity)
            self._require_memory("Cloth.step", grown)
            self.capacity = grown  # (records the step again)
        stats = {"step": self.step_index, "candidates": int(candidates[STATUS_TOTAL]),
                 "pairs": int(verify[STATUS_TOTAL]) if self.settings.collisions else 0,
                 "frozen": int(self._stats[STAT_FROZEN]), "end_overlaps": int(self._stats[STAT_OVERLAPS]),
                 "max_strain": float(self._stats[STAT_STRAIN]) / STRAIN_SCALE,
                 "step_ms": (time.perf_counter() - t_start) * 1e3}
        self.step_index += 1
        self.history.append(stats)
        self._host_cache.clear()
        if read_back:
            x0 = self.buffers.x0.copy_to_host().astype(np.float64) + self.origin
            return x0, self.x
        return None

    # --- checks -------------------------------------------------------------------------------------------

    def guarantees(self) -> dict:
        """``guarantees`` (``validation.sim.model``) over the steps taken so far."""
        return guarantees(self.history, self.stretch_limit)

    def reference_step(self, x, v, dt: float | None = None):
        """Float64 numpy twin of ``step`` from state (x, v) (world coordinates): the same forces, integration,
        drive, strain sweeps, candidates (``kernels.reference``, radius grown by the margin), contact rounds,
        exact check and fail-safe.  Returns (x1, stats) with stats like ``history``'s."""
        return twin.step(self, np.asarray(x, np.float64), np.asarray(v, np.float64),
                         self.settings.dt if dt is None else float(dt))

    def render(self, path=None, title: str | None = None, ax=None):
        """Draw the cloth as a shaded triangle mesh; saves a PNG if ``path`` is given."""
        import matplotlib  # here, not at the top: a GPU run that draws nothing needs no plotting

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
