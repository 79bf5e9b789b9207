"""Cloth scenes used by the tests, lessons, report and benchmarks.

Every scene returns a :class:`validation.sim.cloth.Cloth` with ``x``, ``v``, ``faces``,
``springs``, ``rest_length`` and ``step(dt=None) -> (x0, x1)``.  Keyword arguments
(``radius_over_L``, ``collisions``, ``dt``, ``method``, ...) go to ``Cloth``.

* ``curtain``: the paper's Fig. 7: a curtain hanging from a rail, with folds; the
  rail closes over the first steps, which pushes the folds into each other.
* ``gathered-curtain``: the same curtain hung from hooks and drawn aside on its rail until its pleats
  stack against each other (Table 1 at the paper's scale: the folds really press together).
* ``drape``: a sheet folded over itself; the lower half lies pinned on a table,
  the upper half falls onto it (heavy face-to-face contact).
* ``twist``: a strip twisted about its long axis by rotating one end (tight,
  layered contact).
"""

from __future__ import annotations

import numpy as np

from kernels.inputs import as_number

from . import twin
from .cloth import Cloth
from .model import DEFAULT_DT, check_count, check_grid_side

SPACING = 0.01  # rest length L of a structural spring, metres


def _folded_polyline(count: int, spacing: float, amplitude: float, wavelength: float):
    """``count`` points spaced ``spacing`` apart (arc length) along y = A sin(2 pi x / lambda)."""
    u = np.linspace(0.0, count * spacing * 2.0, 20000)
    y = amplitude * np.sin(2 * np.pi * u / wavelength)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(u), np.diff(y)))])
    at = np.arange(count) * spacing
    if at[-1] > s[-1]:
        raise ValueError("fold too deep for the sampled length")
    return np.interp(at, s, u), np.interp(at, s, y)


RAIL_PEAK_SPEED = 0.7  # m/s: the curtain rail's ends at their fastest (the 24K curtain's 220 steps: 0.67)
RAIL_LEAST_STEPS = 220


def rail_close_steps(nx: int, close_to: float, dt: float = DEFAULT_DT) -> int:
    """The steps a curtain's rail takes to close to ``close_to`` of its width with its ends never faster than
    ``RAIL_PEAK_SPEED`` (at least ``RAIL_LEAST_STEPS``).

    The rail scales x towards the middle, so its ends move (1 - close_to) half-widths, and a smoothstep's peak
    speed is 1.5 times its mean: steps = 1.5 (1 - close_to) (W / 2) / (v dt).  A 160-wide curtain is 1.23 m
    wide: 220 steps.  A 1000-wide one is 7.8 m wide, and over 220 steps its ends would peak at 4.2 m/s,
    dragging 1000-row columns sideways faster than any strain limiter follows (what a twin of its edge does:
    ``figures/PERF_NOTES.md``); bounded, it closes over 1331 steps, so in 300 steps it closes to 95% of its
    width."""
    return max(RAIL_LEAST_STEPS, int(np.ceil(rail_peak_speed(nx, close_to, 1, dt) / RAIL_PEAK_SPEED)))


def rail_peak_speed(nx: int, close_to: float, close_steps: int, dt: float = DEFAULT_DT) -> float:
    """m/s: how fast the ends of an nx-wide curtain's rail move at the smoothstep's peak, 1.5 times the mean."""
    fx, _ = _folded_polyline(nx, SPACING, amplitude=3 * SPACING, wavelength=16 * SPACING)
    half_width = float(np.abs(fx - fx.mean()).max())  # the rail scales about the mean: the farther end
    return 1.5 * (1.0 - close_to) * half_width / (close_steps * dt)


def curtain(nx: int = 160, ny: int = 150, close_to: float = 0.6, close_steps: int | None = None, **kw) -> Cloth:
    """A curtain of nx x ny particles hanging in sine folds from a rail; over ``close_steps`` steps the rail
    closes to ``close_to`` of its width (x scaled towards the middle), easing in and out (a smoothstep: the
    rail starts and stops without a jump in its speed, which a hanging cloth would feel as a whip crack).
    ``close_steps`` defaults to ``rail_close_steps``: 220 up to 166 columns, more for a wider curtain, so
    that the rail's ends never move faster than ``RAIL_PEAK_SPEED``.

    Six strain sweeps before detection instead of four: a correction travels about two rows a sweep, and a
    tall curtain whose rail moves needs it to travel further (what each choice does to the 24K curtain's
    strain is in ``figures/PERF_NOTES.md``)."""
    kw.setdefault("limit_iterations", 6)
    check_grid_side("nx", nx), check_grid_side("ny", ny)
    if not 0.0 < as_number("close_to", close_to, positive=True) <= 1.0:
        raise ValueError(f"close_to must lie in (0, 1] (the rail's final width over its first), got {close_to!r}")
    if close_steps is None:
        close_steps = rail_close_steps(nx, close_to, kw.get("dt", DEFAULT_DT))
    check_count("close_steps", close_steps, 1)
    L = SPACING
    fx, fy = _folded_polyline(nx, L, amplitude=3 * L, wavelength=16 * L)
    fx = fx - fx.mean()
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    x = np.stack([fx[ix.ravel()], fy[ix.ravel()], -(ny - 1 - iy.ravel()) * L], axis=1)
    pinned = iy.ravel() == ny - 1  # the top row hangs on the rail

    def drive(step: int, dt: float) -> np.ndarray:
        """The rail closes: x scaled towards the curtain's middle (x = 0) over close_steps steps."""
        u = min(step / close_steps, 1.0)
        squeeze = 1.0 - (1.0 - close_to) * u * u * (3.0 - 2.0 * u)
        return np.array([[[squeeze, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]], np.float64)

    return Cloth(x, nx, ny, L, pinned=pinned, drive=drive, drive_groups=np.where(pinned, 0, -1),
                 scene={"close_steps": int(close_steps)}, **kw)


# m/s^2 along the rail, towards the gathered end: what presses the hanging pleats together.  At 2 m/s^2 and drawn to
# 20% of its rail, the 24K curtain's stack was too tight for spheres of R = L/2 (in its float64 twin: strain 80%,
# freezes and overlaps from step 370 on); at 1 m/s^2 and 35%, an 80 x 75 one kept 9.0% at R = L/2
GATHER_WIND = 1.0
# m/s: the gathered curtain's far hook at its fastest.  Twice the closing rail's: hooks drag the fabric through
# their tethers, which the strain limiter follows (a 32 x 12 twin: 7.6% strain with its hooks at 1.2 m/s)
GATHER_PEAK_SPEED = 1.4


def gathered_curtain(nx: int = 160, ny: int = 150, hooks_every: int = 8, close_to: float = 0.35,
                     close_steps: int | None = None, wind: float = GATHER_WIND, **kw) -> Cloth:
    """Fig. 7's curtain drawn aside on its rail until its pleats stack: the paper-scale scene of Table 1.

    The curtain hangs in the same sine folds as ``curtain``, but only from hooks (every ``hooks_every``-th particle
    of the top row, and the last one); the fabric between two hooks is free.  Over ``close_steps`` the hooks slide
    along the rail to its left end (x scaled towards the first hook, a smoothstep: no jump in speed), to
    ``close_to`` of the rail's width, so that the spans between them hang in loops that crowd each other; a
    steady draught along the rail towards that end (``wind``, m/s^2, added to gravity) keeps the hanging pleats
    leaning on each other, so the folds press together over the whole height of the stack instead of only at the
    rail.  ``close_steps`` defaults to ``rail_close_steps`` (the far hook never faster than
    ``GATHER_PEAK_SPEED``: for a 160-wide curtain drawn to 35%, 344 steps).  The hooks stay apart: two hooks end
    ``hooks_every`` columns x ``close_to`` of the spacing apart, more than 2R at R = L/2 for the defaults, so no
    contact is ever asked between two particles that cannot move (a pinned pair cannot be pushed apart).

    Eight strain sweeps before detection and 48 contact rounds instead of the curtain's six and 36: the stack's
    contact is dense (20,000 pairs a step at 24K and R = L/2), and with 6 and 36 the 24K twin at R = L/2 ended steps
    at 10.3% strain (with 8 and 48: 9.45%, no freeze, no end overlap over its 420 steps).

    The scene's facts: ``close_steps``, ``hooks`` (the pinned particles) and ``anchor_x`` (the rail's end)."""
    kw.setdefault("limit_iterations", 8)
    kw.setdefault("response_rounds", 48)
    check_grid_side("nx", nx), check_grid_side("ny", ny)
    check_count("hooks_every", hooks_every, 1)
    if not 0.0 < as_number("close_to", close_to, positive=True) <= 1.0:
        raise ValueError(f"close_to must lie in (0, 1] (the rail's final width over its first), got {close_to!r}")
    as_number("wind", wind, positive=False)
    L = SPACING
    fx, fy = _folded_polyline(nx, L, amplitude=3 * L, wavelength=16 * L)
    fx = fx - fx[0]
    if close_steps is None:
        # the far hook moves (1 - close_to) of the width (the rail closes towards its first hook)
        width = float(fx[-1])
        peak = 1.5 * (1.0 - close_to) * width / kw.get("dt", DEFAULT_DT)
        close_steps = max(RAIL_LEAST_STEPS // 2, int(np.ceil(peak / GATHER_PEAK_SPEED)))
    check_count("close_steps", close_steps, 1)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    x = np.stack([fx[ix.ravel()], fy[ix.ravel()], -(ny - 1 - iy.ravel()) * L], axis=1)
    top = iy.ravel() == ny - 1
    hook_column = (ix.ravel() % hooks_every == 0) | (ix.ravel() == nx - 1)
    pinned = top & hook_column
    g = kw.pop("gravity", (0.0, 0.0, -9.81))
    kw["gravity"] = (float(g[0]) - float(wind), float(g[1]), float(g[2]))

    def drive(step: int, dt: float) -> np.ndarray:
        """The hooks slide to the rail's left end: x scaled towards x = 0 (the first hook) over close_steps."""
        u = min(step / close_steps, 1.0)
        squeeze = 1.0 - (1.0 - close_to) * u * u * (3.0 - 2.0 * u)
        return np.array([[[squeeze, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]], np.float64)

    return Cloth(x, nx, ny, L, pinned=pinned, drive=drive, drive_groups=np.where(pinned, 0, -1),
                 scene={"close_steps": int(close_steps), "hooks": pinned, "anchor_x": 0.0}, **kw)


def drape(nx: int = 16, ny: int = 24, fold_radius: float = 1.0, stagger: bool = False, **kw) -> Cloth:
    """``stagger=True`` shifts the falling layer by half a cell in x and y, so its particles fall onto the
    centres of the table layer's quads, the worst case of Fig. 9: they are L/sqrt(2) from the nearest
    particles below, and only R >= (sqrt(2)/4) L stops them.  Unstaggered, each falls onto a particle.
    """
    check_grid_side("nx", nx), check_grid_side("ny", ny)
    rho = as_number("fold_radius", fold_radius, positive=True) * SPACING
    L = SPACING
    s = np.arange(ny) * L
    s0 = (ny // 2) * L - np.pi * rho / 2 + (L / 4 if stagger else 0.0)
    theta = np.clip((s - s0) / rho, 0.0, np.pi)
    y = np.where(s < s0, s, np.where(s <= s0 + np.pi * rho, s0 + rho * np.sin(theta), s0 - (s - s0 - np.pi * rho)))
    z = np.where(s < s0, 0.0, rho * (1 - np.cos(theta)))
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    shift = (L / 2) * theta / np.pi if stagger else np.zeros(ny)  # sheared in gradually through the fold
    x = np.stack([ix.ravel() * L + shift[iy.ravel()], y[iy.ravel()], z[iy.ravel()]], axis=1)
    pinned = s[iy.ravel()] < s0  # the lower layer lies on a table
    # upper_layer: the part that falls onto the table layer
    return Cloth(x, nx, ny, L, pinned=pinned, scene={"upper_layer": s[iy.ravel()] > s0 + np.pi * rho}, **kw)


def twist(nx: int = 40, ny: int = 10, turns_per_second: float = 0.5, slack: float = 0.3, **kw) -> Cloth:
    check_grid_side("nx", nx), check_grid_side("ny", ny)
    as_number("turns_per_second", turns_per_second, positive=False)
    if not 0.0 <= as_number("slack", slack, positive=False) < 1.0:
        raise ValueError(f"slack must lie in [0, 1), got {slack!r}")
    L = SPACING
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    x = np.stack([ix.ravel() * L, (iy.ravel() - (ny - 1) / 2) * L, np.zeros(nx * ny)], axis=1)
    left, right = ix.ravel() == 0, ix.ravel() == nx - 1
    pinned = left | right
    width = (nx - 1) * L
    kw.setdefault("gravity", (0.0, 0.0, -1.0))  # mostly the twist, a little sag

    def drive(step: int, dt: float) -> np.ndarray:
        """Group 0, the left end, stays; group 1, the right end, turns about x and moves in (the strip buckles)."""
        t = step * dt
        angle = 2 * np.pi * turns_per_second * t
        c, s_ = np.cos(angle), np.sin(angle)
        end_x = width * (1.0 - slack * min(t * turns_per_second, 1.0))
        return np.array([[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
                         [[0, 0, 0, end_x], [0, c, -s_, 0], [0, s_, c, 0]]], np.float64)

    return Cloth(x, nx, ny, L, pinned=pinned, drive=drive, drive_groups=np.where(right, 1, np.where(left, 0, -1)),
                 **kw)


SCENES = {"curtain": curtain, "gathered-curtain": gathered_curtain, "drape": drape, "twist": twist}


def hanging_curtain_bottom_speed(tether_slack: float, steps: int = 30) -> float:
    """The largest speed of the bottom row of a 4 x 60 curtain hung at rest (no drive, no contact) after ``steps``
    steps of the float64 twin, with the tethers allowing ``tether_slack`` of stretch along their path instead of
    none: what the slack does to a cloth below the sweeps' reach (lesson 9 and its test)."""
    tall = curtain(nx=4, ny=60, close_to=1.0, collisions=False, tether_slack=tether_slack)
    _, v, _ = twin.advance(tall, tall.x, tall.v, steps)
    return float(np.linalg.norm(v[: tall.nx], axis=1).max())
