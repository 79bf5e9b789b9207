"""What lives on the device: the model's arrays (``DeviceModel``), the state a step writes (``ClothState``) and the
step's own buffers (``StepBuffers``).

Every coordinate here is relative to the model's origin (``ClothModel.origin``), float32.  ``DeviceModel`` is
uploaded once from a ``ClothModel``; its radii are replaced when the radius setting changes.  ``ClothState`` is
what persists from step to step (positions and velocities) and what ``Cloth.x`` / ``Cloth.v`` read back.
``StepBuffers`` are the step's scratch: the kept start state (a step that overflows its detection output is
undone from it), the end positions, the contact accumulators, the fail-safe's flags, and the small mapped
buffers the host reads each step (statistics, detection flags, the drive's maps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import cuda

from kernels.status import host_view, new_status

from .model import STRUCTURAL, ClothModel, colour_limits

# the step's statistics, one int64 each, in mapped memory
STAT_FROZEN, STAT_OVERLAPS, STAT_STRAIN, STAT_SIZE = 0, 1, 2, 4


@dataclass
class DeviceModel:
    """A ``ClothModel``'s arrays on the device, as the step's kernels take them."""

    spring_off: object  # CSR over each particle's springs (both directions): offsets (n + 1,)
    spring_nbr: object  # the other end (int32)
    spring_rest: object  # per CSR entry, float32
    spring_k: object
    spring_damp: object
    inv_mass: object  # (n,) float32
    structural: object  # (s, 2) int32: structural springs with a free end (the strain measured each step)
    structural_rest: object  # (s,) float32
    group: object  # (n,) int32 drive groups
    rest_pos: object  # (n, 3) float32 rest positions, centred
    anchor: object  # (n,) int32 tether anchors
    tether: object  # (n,) float32 tether lengths
    colours: list  # [(springs (k, 2) int32, rest (k,) float32, stretch, compress)] of the non-empty colours
    structural_colours: list  # the structural ones among them (what a contact round sweeps)
    colour_rest: object  # (8,) float32: each colour's rest length, for the tiled sweep (all eight colours)
    colour_limits: object  # (8, 2) float32: each colour's (stretch, compress)
    tether_slack: np.float32
    radius: object = None  # (n,) float32 R (set by ``set_radius``)
    radius_candidates: object = None  # (n,) float32 R (1 + candidate margin)

    @classmethod
    def upload(cls, model: ClothModel, rest_pos) -> "DeviceModel":
        """The model's arrays on the device; ``rest_pos``: its rest positions, already uploaded through the input
        boundary (``kernels.frame.frame_points``)."""
        n = model.n
        both = np.concatenate([model.springs, model.springs[:, ::-1]])
        order = np.lexsort((both[:, 1], both[:, 0]))
        per_edge = lambda a: cuda.to_device(np.concatenate([a, a])[order].astype(np.float32))  # noqa: E731
        off = np.zeros(n + 1, np.int64)
        np.add.at(off, both[order, 0] + 1, 1)
        np.cumsum(off, out=off)
        structural = model.structural_free
        limited = [(p, r, kind) for p, r, kind in model.colours if len(p)]  # a narrow grid leaves some colours empty
        colours = [(cuda.to_device(p.astype(np.int32)), cuda.to_device(r.astype(np.float32)),
                    *(np.float32(lim) for lim in colour_limits(kind, model.stretch_limit))) for p, r, kind in limited]
        return cls(spring_off=cuda.to_device(off), spring_nbr=cuda.to_device(both[order, 1].astype(np.int32)),
                   spring_rest=per_edge(model.spring_rest), spring_k=per_edge(model.spring_k),
                   spring_damp=per_edge(model.spring_damp),
                   inv_mass=cuda.to_device(model.inv_mass.astype(np.float32)),
                   structural=cuda.to_device(structural.astype(np.int32)),
                   structural_rest=cuda.to_device(np.full(len(structural), model.rest_length, np.float32)),
                   group=cuda.to_device(model.drive_groups), rest_pos=rest_pos,
                   anchor=cuda.to_device(model.anchor.astype(np.int32)),
                   tether=cuda.to_device(model.tether_length.astype(np.float32)),
                   colours=colours,
                   structural_colours=[c for c, (_, _, kind) in zip(colours, limited) if kind == STRUCTURAL],
                   # the tiled sweep's colours are all eight, in spring_colours' order (an empty one sweeps nothing)
                   colour_rest=cuda.to_device(np.array([r[0] if len(r) else 0.0 for _, r, _ in model.colours],
                                                       np.float32)),
                   colour_limits=cuda.to_device(np.array([colour_limits(kind, model.stretch_limit)
                                                          for _, _, kind in model.colours], np.float32)),
                   tether_slack=np.float32(model.tether_slack))

    def set_radius(self, model: ClothModel, radius: float) -> None:
        """New radius buffers (a recorded step keeps pointers to the old ones: record it again after this)."""
        self.radius = cuda.to_device(np.full(model.n, radius, np.float32))
        self.radius_candidates = cuda.to_device(np.full(model.n, radius * (1 + model.candidate_margin), np.float32))


@dataclass
class ClothState:
    """What a step writes and the next step reads: positions and velocities, (n, 3) float32 on the device."""

    x: object
    v: object


@dataclass
class StepBuffers:
    """The step's scratch on the device, and the mapped memory the host reads each step."""

    x0: object  # the step's start state, kept (an overflowing step is undone from it)
    v0: object
    x1: object  # the step's end positions
    x1_spare: object  # the tiled sweep writes one buffer while it reads the other
    # the contact rounds' accumulators (normal sums (n, 6), right-hand sides (n, 3)), two sets: with the tiled
    # sweep, one round's moves are read while the next round's are summed (kernels.cloth.sweep_tiled)
    contacts: list
    frozen: object  # (n,) int8: the fail-safe's particles this step
    drive: object  # (groups, 3, 4) float32 mapped: this step's drive maps, centred
    stats_dev: object  # (STAT_SIZE,) int64: where the step's atomics land, zeroed by publish_stats
    stats_mapped: object  # the same, published to mapped memory
    status_candidates: object  # the two detections' flags (kernels.status), mapped
    status_verify: object

    @classmethod
    def allocate(cls, n: int, n_groups: int) -> "StepBuffers":
        f32 = lambda: cuda.device_array((n, 3), np.float32)  # noqa: E731
        drive = cuda.mapped_array((max(n_groups, 1), 3, 4), np.float32)
        drive[:] = 0.0
        return cls(x0=f32(), v0=f32(), x1=f32(), x1_spare=f32(),
                   contacts=[(cuda.to_device(np.zeros((n, 6), np.float32)), cuda.to_device(np.zeros((n, 3), np.float32)))
                             for _ in range(2)],
                   frozen=cuda.to_device(np.zeros(n, np.int8)), drive=drive,
                   stats_dev=cuda.to_device(np.zeros(STAT_SIZE, np.int64)),
                   stats_mapped=cuda.mapped_array(STAT_SIZE, np.int64),
                   status_candidates=new_status(), status_verify=new_status())

    @property
    def stats(self) -> np.ndarray:
        """The step's statistics as the host reads them (a numpy view of the mapped memory)."""
        return host_view(self.stats_mapped)

    @property
    def flags(self) -> tuple[np.ndarray, np.ndarray]:
        """The candidate and verifying detections' flags as the host reads them."""
        return host_view(self.status_candidates), host_view(self.status_verify)

    def other(self, x):
        """The end-position buffer that is not ``x`` (the tiled sweep's ping-pong)."""
        return self.x1_spare if x is self.x1 else self.x1
