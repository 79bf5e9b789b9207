"""The cloth step in float64 numpy, for checking ``validation.sim.cloth.Cloth.step`` (the device's float32 step).

The same sequence as the device (see ``validation.sim.cloth``): forces and symplectic Euler, the drive, the
strain-limiting sweeps (the same eight spring colours in the same order, then the tethers), candidates
from ``kernels.reference`` with the radius grown by the margin, the contact rounds (one sweep of the
structural springs, then the same inelastic projection as ``kernels.cloth.response`` with each particle's contacts solved together
by least squares), the exact check, the fail-safe and the end-of-step overlaps.  Whole-array numpy.

How close the device must come (``step_tolerance``, ``assert_matches_twin``). The device computes the step in
float32, so its end positions differ from the twin's by rounding, and by how much depends on the particle: one
that only fell carries an ulp or two of its coordinate, one pulled through a Gauss-Seidel chain at its limits
or a grazing contact (whose time of impact moves with the square root of a perturbation) carries a thousand
times more. A rigorous bound per particle grows with every projection that touches it (each one's Lipschitz
factor multiplies) until it says nothing, and one flat number for the scene either rejects the contacts or
accepts a wrong step elsewhere (2e-5 accepts a 10% error in gravity on a small curtain, whose rounding is a
few 1e-9). So each particle's tolerance is estimated by Monte Carlo arithmetic: the twin runs again with every
stage's result moved, on the particles the stage moved, by a random fraction of float32's unit roundoff of
their coordinates (``float32_rounding``), and the particle's tolerance is ``ROUNDING_SAFETY`` times (its
largest deviation over ``SPREAD_TRIALS`` draws plus one unit roundoff of its coordinate). It is an estimate,
not a proof; the measured ratio it rests on and what it rejects are in ``figures/PERF_NOTES.md`` and the
checker's own tests.
"""

from __future__ import annotations

import time

import numpy as np

from kernels import reference as ref
from kernels.cloth.response import CONTACT_SAFETY, LEAST_SQUARES_EPS, SEPARATE_PER_STEP
from kernels.precision import U32, relative_toi_rounding

from .model import STRUCTURAL, ClothModel, ClothView, StepSettings, colour_limits, guarantees


class Unperturbed:
    """The exact computation: what every function here does by default (``perturb=unperturbed``)."""

    def __call__(self, y: np.ndarray, rows=None) -> np.ndarray:
        return y

    def contact_distance(self, r: np.ndarray, p0: np.ndarray, dv: np.ndarray) -> np.ndarray:
        return r


unperturbed = Unperturbed()


def strain_sweep(cloth: ClothView, x1: np.ndarray, structural_only: bool = False, perturb=unperturbed) -> np.ndarray:
    """One sweep: every colour of springs (or only the structural ones, as a contact round sweeps) projected in
    turn (Gauss-Seidel), then the tethers.  ``perturb(x, rows)`` is applied after each colour and after the
    tethers to the particles they moved (``rounding_spread`` passes a rounding model; by default nothing).
    ``cloth``: anything with a ``model`` (a ``Cloth``, a ``TwinCloth``)."""
    model = cloth.model
    x1 = x1.copy()
    w = model.inv_mass
    for springs, rest, kind in model.colours:
        if structural_only and kind != STRUCTURAL:
            continue
        stretch, compress = colour_limits(kind, model.stretch_limit)
        a, b = springs[:, 0], springs[:, 1]
        wa, wb = w[a], w[b]
        ws = wa + wb
        d = x1[b] - x1[a]
        length = np.linalg.norm(d, axis=1)
        target = np.clip(length, rest * (1 - compress), rest * (1 + stretch))
        ok = (ws > 0) & (length > 0)
        s = np.where(ok, (length - target) / np.where(ok, length * ws, 1.0), 0.0)[:, None] * d
        x1[a] += wa[:, None] * s
        x1[b] -= wb[:, None] * s
        moved = np.any(s != 0, axis=1)
        x1 = perturb(x1, np.concatenate([a[moved], b[moved]]))
    free = model.anchor >= 0
    if free.any():
        i, p = np.flatnonzero(free), model.anchor[free]
        d = x1[i] - x1[p]
        dist = np.linalg.norm(d, axis=1)
        reach = model.tether_length[free] * (1 + model.tether_slack)
        over = dist > reach
        x1[i[over]] = x1[p[over]] + d[over] * (reach[over] / dist[over])[:, None]
        x1 = perturb(x1, i[over])
    return x1


def project(cloth: ClothView, x0: np.ndarray, x1: np.ndarray, pairs: np.ndarray, perturb=unperturbed) -> np.ndarray:
    """One round of inelastic projections over the candidate pairs, each particle's contacts solved together.
    ``perturb`` as for ``strain_sweep``: to the start positions the round reads, and to the particles it moves."""
    if len(pairs) == 0:
        return x1
    x0 = perturb(x0)
    w = cloth.model.inv_mass
    i, j = pairs[:, 0], pairs[:, 1]
    p0, p1 = x0[i] - x0[j], x1[i] - x1[j]
    dv = p1 - p0
    # per pair: the device's root finder rounds as if the contact distance moved (kernels.precision)
    r = perturb.contact_distance(np.full(len(pairs), 2 * cloth.settings.radius * (1 + CONTACT_SAFETY)), p0, dv)
    d0 = np.linalg.norm(p0, axis=1)
    shell = d0 < r  # began within r: contact at t = 0 along the start direction
    t = np.where(shell, 0.0, ref.swept_sphere_toi(x0[i], x1[i], x0[j], x1[j], r / 2))
    t_hit = np.where(np.isfinite(t), t, 0.0)
    n = np.where(shell[:, None], p0 / np.where(d0 > 0, d0, 1)[:, None], (p0 + t_hit[:, None] * dv) / r[:, None])
    closing = np.sum(dv * n, axis=1)
    corr = np.zeros_like(p0)
    inelastic = np.isfinite(t) & (closing < 0) & (d0 > 0)
    corr[inelastic] = (-(1 - t_hit) * closing)[inelastic, None] * n[inelastic]
    e = p1 + corr
    along = np.sum(e * n, axis=1)
    goal = np.minimum(r, d0 + SEPARATE_PER_STEP * r)
    out = shell & (d0 > 0) & (along < goal)
    corr[out] += (goal - along)[out, None] * n[out]
    e = p1 + corr
    de = np.linalg.norm(e, axis=1)
    still = ~shell & (de > 0) & (de < r)
    corr[still] += ((r - de) / np.where(still, de, 1))[still, None] * e[still]
    c = np.linalg.norm(corr, axis=1)
    act = (c > 0) & ((w[i] + w[j]) > 0)
    i, j, corr, c = i[act], j[act], corr[act], c[act]
    unit = corr / c[:, None]
    normal = np.zeros((len(x1), 3, 3))
    rhs = np.zeros((len(x1), 3))
    for p, sign, share in ((i, 1.0, w[i] / (w[i] + w[j])), (j, -1.0, w[j] / (w[i] + w[j]))):
        keep = share > 0
        np.add.at(normal, p[keep], np.einsum("ka,kb->kab", unit[keep], unit[keep]))
        np.add.at(rhs, p[keep], (sign * share * c)[keep, None] * unit[keep])
    touched = np.flatnonzero(np.trace(normal, axis1=1, axis2=2) > 0)
    out = x1.copy()
    if len(touched):
        out[touched] += np.linalg.solve(normal[touched] + LEAST_SQUARES_EPS * np.eye(3), rhs[touched][..., None])[..., 0]
    return perturb(out, touched)


def step(cloth: ClothView, x: np.ndarray, v: np.ndarray, dt: float, perturb=unperturbed):
    """(x1, stats) of one step of ``cloth`` (its ``model``, ``settings`` and ``step_index``) from (x, v), in
    float64 (see the module docstring).  ``perturb`` is applied to the positions after every stage that moves
    them (``rounding_spread``)."""
    model, s = cloth.model, cloth.settings
    a, b = model.springs[:, 0], model.springs[:, 1]
    d = x[b] - x[a]
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    closing = np.sum((v[b] - v[a]) * u, axis=1)
    mag = model.spring_k * (length - model.spring_rest) + model.spring_damp * closing
    f = np.zeros_like(x)
    np.add.at(f, a, mag[:, None] * u)
    np.add.at(f, b, -mag[:, None] * u)
    w = model.inv_mass[:, None]
    v1 = (v + dt * (f * w + np.array(s.gravity))) * (1.0 - s.drag) * (w > 0)
    x1 = x + dt * v1
    driven = model.drive_groups >= 0
    if model.drive is not None and driven.any():
        maps = model.drive_maps(cloth.step_index + 1, dt)
        rest = model.rest_positions
        g = model.drive_groups[driven]
        x1[driven] = np.einsum("kab,kb->ka", maps[g, :, :3], rest[driven]) + maps[g, :, 3]
    x1 = perturb(x1, np.flatnonzero((model.inv_mass > 0) | driven))
    for _ in range(s.limit_iterations):
        x1 = strain_sweep(cloth, x1, perturb=perturb)
    stats = {"candidates": 0, "pairs": 0, "frozen": 0, "end_overlaps": 0}
    if s.collisions:
        lo, hi = ref.swept_sphere_bounds(x, x1, s.radius * (1 + model.candidate_margin))
        candidates = ref.candidate_pairs(lo, hi, model.springs)
        stats["candidates"] = len(candidates)
        for _ in range(s.response_rounds):
            swept = strain_sweep(cloth, x1, structural_only=True, perturb=perturb)
            x1 = project(cloth, x, swept, candidates, perturb=perturb)
        cand, pairs, _ = ref.detect(x, x1, s.radius, model.springs)
        stats["pairs"] = len(cand)
        # the fail-safe is for pairs that were apart at the start and meet during the step
        apart = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) >= 2 * s.radius
        stuck = np.unique(pairs[apart])
        stuck = stuck[model.inv_mass[stuck] > 0]
        x1[stuck] = x[stuck]
        stats["frozen"] = len(stuck)
        if len(cand):
            i, j = cand[:, 0], cand[:, 1]
            r = 2 * s.radius
            stats["end_overlaps"] = int(np.sum((np.linalg.norm(x[i] - x[j], axis=1) >= r)
                                               & (np.linalg.norm(x1[i] - x1[j], axis=1) < r)))
    stats["max_strain"] = float(np.abs(model.strain(x1)[free_structural(model)]).max())
    return x1, stats


def free_structural(model: ClothModel) -> np.ndarray:
    """Which of the structural springs (in ``model.strain``'s order) have a free end: those the step measures."""
    s = model.springs[model.spring_kind == STRUCTURAL]
    return ~(model.pinned[s[:, 0]] & model.pinned[s[:, 1]])


TWIN_ENGINE = "float64-twin"  # the twin's name in run records and file names (run_curtain writes, the report reads)


class TwinCloth(ClothView):
    """A cloth stepped by this module's float64 twin on the CPU, behind the device driver's interface (``step()``,
    ``x``, ``v``, ``history``, ``guarantees()``, and the model's fields).  Made from a ``Cloth`` (its model, its
    settings and its state now), or from a model and settings alone.  ``validation.sim.run --engine twin`` draws
    and records through it the step the device runs, on a machine without a GPU: the twin reproduces the device
    step's positions within each particle's rounding (``step_tolerance``), so its strain, freezes and overlaps
    are the device's; its ``step_ms`` is the twin's CPU time, no measure of the device.  Each step ends as the
    device's does: v = (x1 - x) / dt, and ``step_index`` (which the drive reads) advanced."""

    def __init__(self, cloth: ClothView | None = None, x=None, v=None, *, model: ClothModel | None = None,
                 settings: StepSettings | None = None):
        self.model = cloth.model if model is None else model
        self.settings = cloth.settings if settings is None else settings
        self.step_index = 0 if cloth is None else cloth.step_index
        if x is None:
            x = self.model.rest_positions if cloth is None else cloth.x
        if v is None:
            v = np.zeros((self.model.n, 3)) if cloth is None else cloth.v
        self._x, self._v = np.array(x, np.float64), np.array(v, np.float64)
        self.history: list[dict] = []

    @property
    def x(self) -> np.ndarray:
        return self._x.copy()

    @property
    def v(self) -> np.ndarray:
        return self._v.copy()

    def step(self, read_back: bool = False):
        """One twin step; returns (x0, x1) like ``Cloth.step`` if ``read_back``."""
        t_start, x0, dt = time.perf_counter(), self._x, self.settings.dt
        x1, stats = step(self, x0, self._v, dt)
        self._v, self._x = (x1 - x0) / dt, x1
        self.history.append({"step": self.step_index, **stats, "step_ms": (time.perf_counter() - t_start) * 1e3})
        self.step_index += 1
        return (x0.copy(), x1.copy()) if read_back else None

    def guarantees(self) -> dict:
        return guarantees(self.history, self.stretch_limit)


def advance(cloth: ClothView, x, v, steps: int):
    """``steps`` steps of the twin (``TwinCloth``) from (x, v): (x, v, each step's stats).  The cloth's
    ``step_index`` advances with them, so that its drive continues from there; its state does not (give it the
    result with ``set_state``)."""
    twin = TwinCloth(cloth, x, v)
    for _ in range(steps):
        twin.step()
    cloth.step_index = twin.step_index
    return twin.x, twin.v, twin.history


# draws of the rounding model per tolerance, half of each kind: the spread is the largest of them, and a
# particle's draws can be heavy-tailed, so too few can all land low (figures/PERF_NOTES.md)
SPREAD_TRIALS = 64
# how many times its own estimate a particle may be off: the device's error in units of the estimate is
# measured in figures/PERF_NOTES.md ("How close the device step is"), and this leaves several times its worst
ROUNDING_SAFETY = 8.0


class Float32Rounding(Unperturbed):
    """A rounding model of the device's float32 step, one draw of it per instance: each coordinate a stage writes
    moves by a fraction in [-1, 1] of one unit roundoff of its centred value (what one float32 rounding of the
    stage's result does), and each contact's distance, as its time of impact is solved, by such a fraction of
    the root finder's own rounding (``kernels.precision.relative_toi_rounding``: a grazing root's cancellation
    happens inside the solve, where rounding the positions would not reach it).

    Two kinds of draw.  Fresh: new fractions at every stage, as rounding that varies with the values.
    ``coherent``: fractions drawn once and kept for every stage, as an iteration that has converged rounds: it
    repeats the same float32 operations on the same values round after round, so its roundings add up instead
    of averaging out, and the fixed point it settles on moves by their sum along the iteration's slowest mode.
    Each kind misses what the other sees (fresh draws alone put the estimate eleven times under a drape's first
    contact step, coherent ones alone nine times under a perturbed drape's contacts): ``rounding_spread`` takes
    both (figures/PERF_NOTES.md)."""

    def __init__(self, cloth: ClothView, rng, coherent: bool):
        self.origin, self.rng, self.coherent = cloth.model.origin, rng, coherent
        self.fraction = self.contact_fraction = None

    def __call__(self, y: np.ndarray, rows=None) -> np.ndarray:
        rows = np.arange(len(y)) if rows is None else rows
        if not self.coherent or self.fraction is None:
            self.fraction = self.rng.uniform(-1.0, 1.0, y.shape)
        y = y.copy()
        y[rows] += U32 * np.abs(y[rows] - self.origin) * self.fraction[rows]
        return y

    def contact_distance(self, r: np.ndarray, p0: np.ndarray, dv: np.ndarray) -> np.ndarray:
        if not self.coherent or self.contact_fraction is None or len(self.contact_fraction) != len(r):
            self.contact_fraction = self.rng.uniform(-1.0, 1.0, len(r))
        return r + relative_toi_rounding(p0, dv, r) * self.contact_fraction


def float32_rounding(cloth, rng, coherent: bool = False) -> Float32Rounding:
    return Float32Rounding(cloth, rng, coherent)


def rounding_spread(cloth, run, trials: int = SPREAD_TRIALS, seed: int = 0, want=None) -> np.ndarray:
    """Per particle, the largest distance (max norm) between ``run(unperturbed)`` (or ``want``, if given) and
    ``run(perturb)`` over ``trials`` draws of ``float32_rounding``, fresh and coherent in turn, where
    ``run(perturb)`` is a float64 computation of this module (a step, a sweep) that applies ``perturb`` after
    each of its stages: a Monte Carlo arithmetic estimate (Parker 1997, with a stage rather than each
    operation as the unit that rounds) of how far float32 rounding can move each particle through that
    computation. It is large where the computation amplifies rounding (a Gauss-Seidel chain at its limits, a
    grazing contact) and about a unit roundoff of the coordinate where it does not."""
    want = run(unperturbed) if want is None else want
    rng = np.random.default_rng(seed)
    spread = np.zeros(len(want))
    for k in range(trials):
        spread = np.maximum(spread, np.abs(run(float32_rounding(cloth, rng, coherent=k % 2 == 1)) - want).max(axis=1))
    return spread


def step_run(cloth, x, v):
    """The twin's step from (x, v) as a ``run`` for ``rounding_spread`` and ``step_tolerance``: its end positions,
    under the rounding model it is given."""
    return lambda perturb: step(cloth, x, v, cloth.settings.dt, perturb=perturb)[0]


def step_tolerance(cloth, run, trials: int = SPREAD_TRIALS, seed: int = 0, want=None) -> np.ndarray:
    """Per particle, how far a float32 device computation may end from the float64 ``run(unperturbed)``:
    ``ROUNDING_SAFETY`` times (the particle's ``rounding_spread`` plus one unit roundoff of its centred end
    position, the last rounding every computed coordinate gets).  Each particle's own number: a particle that
    only fell gets a few unit roundoffs, one in a grazing contact what its contact amplifies, and the
    tolerance does not grow with the scene.  ``want``: ``run(unperturbed)``, where the caller has it already."""
    want = run(unperturbed) if want is None else want
    roundoff = U32 * np.abs(want - cloth.model.origin).max(axis=1)
    return ROUNDING_SAFETY * (rounding_spread(cloth, run, trials, seed, want) + roundoff)


def mismatches(got: np.ndarray, want: np.ndarray, tolerance: np.ndarray) -> np.ndarray:
    """Indices of the particles whose position in ``got`` is farther (max norm) from ``want`` than their own
    ``tolerance`` (a NaN is never within it)."""
    err = np.abs(np.asarray(got, np.float64) - want).max(axis=1)
    return np.flatnonzero(~(err <= tolerance))


def assert_matches_twin(got: np.ndarray, want: np.ndarray, tolerance: np.ndarray) -> None:
    """Raise AssertionError naming the worst particles if any lies outside its tolerance (``mismatches``)."""
    bad = mismatches(got, want, tolerance)
    if len(bad):
        err = np.abs(np.asarray(got, np.float64) - want).max(axis=1)
        worst = bad[np.argsort(err[bad] / tolerance[bad])[::-1][:5]]
        raise AssertionError(f"{len(bad)} of {len(want)} particles outside their rounding tolerance; worst: "
                             + ", ".join(f"#{i} off by {err[i]:.2e} (tolerance {tolerance[i]:.2e})" for i in worst))
