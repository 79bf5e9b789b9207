"""``method="auto"``: a chooser in front of the method registry, not a method of its own.

``choose_method(n, stats, graph)`` names one of the registered methods from the frame's size n and the density of
the last frame (``FrameStats``: candidates per particle, which every method reports as m, so the statistic does not
depend on which method ran).  ``detect`` and ``DetectGraph`` resolve ``"auto"`` through ``resolve`` and then run
the chosen method exactly as if it had been named: the same pairs, the same times of impact, and a result whose
``method`` is the chosen name.  Both keep the last frame's ``FrameStats`` in their ``Workspace``
(``Workspace.frame_stats``); ``DetectGraph`` chooses again before each frame and, when the choice changes, records
its graph again (as it does when the capacity grows).

The thresholds are read off ``figures/bench.json`` (``device_ms`` of each record, NVIDIA H100 80GB HBM3; eager =
``detect(..., output="device")``, graph = ``DetectGraph.run``, the records named ``METHOD+graph``).  They were tuned
on the H100 frames at about 4K, 24K and 1M particles only; the H100 frames at 96K and 384K and every H200 frame are
held out, and ``validation.bench.auto_check`` reports auto against the best fixed method on all of them.  Where
two measured sizes bracket a crossover, the threshold is where the log of the time ratio, interpolated linearly in
log n, crosses zero: no record lies in between, so the crossover itself is not measured.
"""

from __future__ import annotations

from dataclasses import dataclass

from .methods import REGISTRY

AUTO = "auto"

# Candidates per particle at and above which a frame counts as dense (folded cloth).  The records' flat curtains
# have 0 to 0.0018 candidates a particle, their folded sheets 0.989 to 0.999 (``candidates`` / ``n`` of every
# record); 0.5 lies between.
DENSE_PER_PARTICLE = 0.5

# Eager frames: balanced-tiled below, spatial-hash from here up.  H100 records: curtain 4032 balanced-tiled
# 1.707 ms, spatial-hash 2.654 ms (balanced 1.592 is 7% faster than tiled there, within the 10% tolerance, and tiled
# is the balanced variant that the H200 held-out frames favour: 1.202 against 1.845 ms at folded 3960); folded 3960
# tiled 2.138 ms (the best), spatial-hash 3.181; curtain 24000 spatial-hash 0.724 ms against tiled 3.288; folded
# 23980 spatial-hash 0.853 against tiled 3.384.  Interpolated crossovers: 6031 (curtain) and 5924 (folded), so
# one threshold for both densities.  (The 4K spatial-hash records date from 2026-12-13, before the walk of
# 2026-12-22 that the 24K records time: the crossover may lie lower with today's walk.)
EAGER_SMALL, EAGER_LARGE = "balanced-tiled", "spatial-hash"
EAGER_SPATIAL_FROM_N = 6_000

# Captured frames (DetectGraph): spatial-hash-layers below, spatial-hash (one thread a particle) from here up.
# H100 records (``+graph``): curtain 24000 layers 0.0832 ms, spatial-hash 0.1007, rows 0.0931; folded 23980
# layers 0.1164, spatial-hash 0.1435, rows 0.1200; curtain 1000000 spatial-hash 1.6253, layers 1.8246, rows
# 2.0301; folded 999698 spatial-hash 1.5972, layers 2.1016.  Interpolated crossovers: 244057 on the flat curtain,
# 120266 on the folded sheet (three threads a particle reload each box and its exclusions, which costs more where
# every particle has a neighbour).  spatial-hash-rows is never the fastest in any record, so auto never picks it.
GRAPH_SMALL, GRAPH_LARGE = "spatial-hash-layers", "spatial-hash"
GRAPH_ONE_THREAD_FROM_N_FLAT = 240_000
GRAPH_ONE_THREAD_FROM_N_DENSE = 120_000


@dataclass(frozen=True)
class FrameStats:
    """What a frame leaves for the next one's choice: its particles and its candidate slots (m)."""

    n: int
    candidates: int

    @property
    def per_particle(self) -> float:
        return self.candidates / max(self.n, 1)


def density(stats) -> float:
    """Candidates per particle of ``stats``: a ``FrameStats``, a number, or None (no frame yet: taken as flat, 0)."""
    if stats is None:
        return 0.0
    if isinstance(stats, FrameStats):
        return stats.per_particle
    value = float(stats)
    if not value >= 0.0:
        raise ValueError(f"density must be a non-negative number of candidates per particle, got {stats!r}")
    return value


def choose_method(n: int, stats=None, graph: bool = False) -> str:
    """The method auto runs for a frame of n particles after a frame of ``stats`` (``FrameStats``, candidates per
    particle, or None), eagerly (``graph=False``: ``detect``) or captured (``graph=True``: ``DetectGraph``).
    Reads the module's thresholds when called (so a test may set them)."""
    if isinstance(n, bool) or int(n) != n or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    dense = density(stats) >= DENSE_PER_PARTICLE
    if not graph:  # both scenes' eager crossovers agree (6031, 5924): the density does not move it
        return EAGER_LARGE if n >= EAGER_SPATIAL_FROM_N else EAGER_SMALL
    cut = GRAPH_ONE_THREAD_FROM_N_DENSE if dense else GRAPH_ONE_THREAD_FROM_N_FLAT
    return GRAPH_LARGE if n >= cut else GRAPH_SMALL


def choices() -> tuple[str, ...]:
    """Every name ``detect`` takes: the registry's methods, then ``"auto"``."""
    return (*REGISTRY, AUTO)


def check_name(name) -> str:
    """``name`` if it is a registered method or ``"auto"``; otherwise ValueError listing the choices."""
    if not isinstance(name, str) or (name != AUTO and name not in REGISTRY):
        raise ValueError(f"method must be one of {choices()}, got {name!r}")
    return name


def resolve(name, n: int, stats=None, graph: bool = False) -> str:
    """The registered method to run for ``name``: itself, or for ``"auto"`` ``choose_method``'s pick."""
    return choose_method(n, stats, graph) if check_name(name) == AUTO else name
