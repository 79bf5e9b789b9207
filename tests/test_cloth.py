"""Cloth workloads: triangulation, the cloth step against float64, scenes, response, frames."""

import numpy as np
import pytest
from numba import cuda

from validation.sim import twin as cloth_reference
from validation.sim import scenes
from validation.sim.model import SWEEPS
from validation.frames import export_mesh, load_frame, read_mesh, save_frame
from validation.grids import flat_grid, triangulate_grid


def test_triangulation_uses_shorter_diagonal(rng):
    nx, ny = 5, 4
    x = flat_grid(nx, ny, 1.0) + rng.normal(0, 0.15, (nx * ny, 3))
    faces = triangulate_grid(x, nx, ny)
    assert faces.shape == (2 * (nx - 1) * (ny - 1), 3)
    # every quad appears as two triangles sharing its shorter diagonal
    for iy in range(ny - 1):
        for ix in range(nx - 1):
            a, b, c, d = iy * nx + ix, iy * nx + ix + 1, (iy + 1) * nx + ix, (iy + 1) * nx + ix + 1
            short = (a, d) if np.linalg.norm(x[a] - x[d]) <= np.linalg.norm(x[b] - x[c]) else (b, c)
            quad = [f for f in faces.tolist() if set(f) <= {a, b, c, d}]
            assert len(quad) == 2 and all(set(short) <= set(f) for f in quad)


def test_sheared_quad_picks_short_diagonal():
    x = np.array([[0, 0, 0], [1, 0, 0], [1.8, 1, 0], [2.8, 1, 0]], float)  # a, b, c, d: b-c is short
    faces = triangulate_grid(x, 2, 2)
    assert all({1, 2} <= set(f) for f in faces.tolist())


SMALL = {"curtain": dict(nx=9, ny=7), "drape": dict(nx=4, ny=10, dt=1 / 200), "twist": dict(nx=9, ny=4)}


def strain_tolerance(cloth, tolerance) -> float:
    """How far the largest structural strain may move when every particle is within its own tolerance (a spring's
    length by at most sqrt(3) times its two ends' max-norm tolerances), plus the device's integer millionths."""
    s = cloth.springs[cloth.spring_kind == 0]
    return float(np.sqrt(3) * (tolerance[s[:, 0]] + tolerance[s[:, 1]]).max() / cloth.rest_length) + 2e-6


def device_step_tolerance(cloth):
    """Taken before a step: on a GPU, where atomics sum contacts in no fixed order and two kernels may fuse
    multiply-adds differently, two device runs of the step from the cloth's state may each be off the twin by its
    own rounding, so off each other by twice that; None in the simulator, whose runs are equal to the last bit
    (the same Python float32 operations in the same order)."""
    import kernels

    if kernels.IS_SIMULATOR:
        return None
    # 32 draws (half the time of the default's 64 in a GPU call): with the factor two on top, their worst
    # estimate seen (2.4 of the error, figures/PERF_NOTES.md) leaves a margin of about seven
    return 2 * cloth_reference.step_tolerance(cloth, cloth_reference.step_run(cloth, cloth.x, cloth.v), trials=32)


def assert_same_device_step(a, b, tolerance):
    """Two device runs of one step: bit-equal where ``tolerance`` is None (``device_step_tolerance``), else each
    particle within its own."""
    if tolerance is None:
        np.testing.assert_array_equal(a, b)
    else:
        cloth_reference.assert_matches_twin(a, b, tolerance)


def below_table(cloth, x=None) -> int:
    """Particles of the drape's falling layer that end below the table layer, over it."""
    x = cloth.x if x is None else x
    table = x[cloth.pinned]
    over = (x[:, 1] >= table[:, 1].min()) & (x[:, 1] <= table[:, 1].max())
    return int((cloth.upper_layer & over & (x[:, 2] < 0)).sum())


@pytest.mark.parametrize("name, size, noise", [
    ("curtain", SMALL["curtain"], 1e-4), ("drape", SMALL["drape"], 1e-4), ("twist", SMALL["twist"], 1e-4),
    # unperturbed: the falling layer lands straight on the table's particles, so its contact normals are
    # axis-aligned exactly (noise would hide that case: a device-only bug in the contact round lived there)
    ("drape", dict(nx=5, ny=10, dt=1 / 200, radius_over_L=0.375), 0.0),
])
def test_cloth_step_on_the_device_matches_float64(rng, name, size, noise):
    """The device step (forces, drive, strain sweeps, detection, contact rounds, check, fail-safe) against its
    float64 numpy twin, from the same state, with contacts in play (the drape after its layer has landed)."""
    cloth = scenes.SCENES[name](**size)
    if noise:
        cloth.set_state(cloth.x + rng.normal(0, noise, cloth.x.shape))  # not a symmetric rest state
    warm = 12 if name == "drape" else 2
    for _ in range(warm):
        cloth.step(read_back=False)
    for _ in range(2):
        x, v = cloth.x.copy(), cloth.v.copy()
        want, stats = cloth.reference_step(x, v)
        tolerance = cloth_reference.step_tolerance(cloth, cloth_reference.step_run(cloth, x, v), want=want,
                                                   seed=int(rng.integers(2**31)))
        _, got = cloth.step()
        cloth_reference.assert_matches_twin(got, want, tolerance)  # each particle within its own rounding
        # and the velocity the step leaves (the next step's start): (x1 - x0) / dt, x1 within its tolerance and
        # the float32 subtraction and division rounding on top
        from kernels.precision import U32

        rounding = 4 * U32 * (np.abs(x - cloth.origin).max(axis=1) + np.abs(want - cloth.origin).max(axis=1))
        cloth_reference.assert_matches_twin(cloth.v, (want - x) / cloth.dt, (tolerance + rounding) / cloth.dt
                                            + 4 * U32 * np.abs(want - x).max(axis=1) / cloth.dt)
        assert cloth.history[-1]["frozen"] == stats["frozen"]
        assert abs(cloth.history[-1]["max_strain"] - stats["max_strain"]) <= strain_tolerance(cloth, tolerance)
        assert np.abs(got - x).max() > 1e-6  # it moved
    if name == "drape":
        assert cloth.history[-1]["pairs"] > 0  # contacts were in play in the compared steps


@pytest.mark.parametrize("name, steps, scene", [
    ("drape", 40, dict(nx=6, ny=12, dt=1 / 200)),
    ("curtain", 120, dict(nx=16, ny=12, close_to=0.3, close_steps=60)),  # its folds meet from step ~90
    ("twist", 100, dict(nx=16, ny=5, turns_per_second=3.0, slack=0.5)),  # the strip wraps on itself from ~40
])
def test_the_step_keeps_its_guarantees_over_many_steps(name, steps, scene):
    """On the float64 twin of the step (the device step matches it, above): after the first 10 steps no
    fail-safe freeze, never an end-of-step overlap of a pair that was apart, structural strain within 10%."""
    cloth = scenes.SCENES[name](**scene)
    x, v, history = cloth_reference.advance(cloth, cloth.x, cloth.v, steps)
    assert sum(h["frozen"] for h in history[10:]) == 0
    assert sum(h["end_overlaps"] for h in history) == 0
    assert max(h["max_strain"] for h in history) <= cloth.stretch_limit
    assert sum(h["pairs"] for h in history) > 0  # the scene collides: the guarantees were exercised
    if name == "drape":
        assert below_table(cloth, x) == 0


@pytest.mark.parametrize("size, radius_over_L, steps, stays_on_top", [
    (SMALL["drape"], 0.4, 18, True),
    # the report's drape: its falling particles land straight on the table's, so contact normals have n_x = 0
    # exactly; a device-only bug in the contact round froze 1-3 particles a step here and stretched 49%
    (dict(nx=5, ny=10, dt=1 / 200), 0.375, 14, True),
    # the report's staggered drape, hanging half a cell over the table's side and folding over its edge: contact
    # normals nearly along stretched springs, where the rounds converge slowest (12 rounds of the full sweep
    # stretched 14.9% here, and froze 6 particles at R = 0.35 L).  Below sqrt(2)/4 L its particles slip through
    # the table's quads (Fig. 9: what the paper's radius bound is for), which breaks none of the step's guarantees
    (dict(nx=5, ny=10, dt=1 / 200, stagger=True), 0.375, 20, True),
    (dict(nx=5, ny=10, dt=1 / 200, stagger=True), 0.35, 20, False),
])
def test_the_guarantees_hold_on_the_device(size, radius_over_L, steps, stays_on_top):
    """The same guarantees read from the device step's own statistics (a drape landing on its table)."""
    cloth = scenes.drape(radius_over_L=radius_over_L, **size)
    for _ in range(steps):
        cloth.step(read_back=False)
    h = cloth.history
    assert sum(s["pairs"] for s in h) > 0
    assert sum(s["frozen"] for s in h[10:]) == 0 and sum(s["end_overlaps"] for s in h) == 0
    assert max(s["max_strain"] for s in h) <= cloth.stretch_limit
    assert (below_table(cloth) == 0) == stays_on_top
    # the twin's driver (``run_curtain --engine twin``) from the same start counts the same step by step
    twin = cloth_reference.TwinCloth(scenes.drape(radius_over_L=radius_over_L, **size))
    for _ in range(steps):
        twin.step()
    assert [(s["step"], s["pairs"], s["frozen"], s["end_overlaps"]) for s in twin.history] == [
        (s["step"], s["pairs"], s["frozen"], s["end_overlaps"]) for s in h]
    # (the largest strain is not compared step by step: over 20 steps float32 moves which spring is the largest)
    assert twin.guarantees()["max_strain"] <= cloth.stretch_limit
    assert twin.guarantees().keys() == cloth.guarantees().keys() and twin.step_index == cloth.step_index == steps


def test_the_guarantees_count_what_breaks_them():
    """``guarantees`` (what ``Cloth``, the twin's driver and every stored run report): a freeze is counted from
    step 10 on, an overlap and the largest strain at any step; no steps is an error, not a run that held."""
    from validation.sim.model import guarantees

    ok = [{"max_strain": 0.05, "frozen": 0, "end_overlaps": 0} for _ in range(20)]
    assert guarantees(ok, 0.1) == {"max_strain": 0.05, "stretch_limit": 0.1, "frozen_after_step_10": 0,
                                   "end_overlaps_total": 0}
    early, late = [dict(s) for s in ok], [dict(s) for s in ok]
    early[9]["frozen"], late[10]["frozen"] = 4, 3
    assert guarantees(early, 0.1)["frozen_after_step_10"] == 0 and guarantees(late, 0.1)["frozen_after_step_10"] == 3
    overlap, stretched = [dict(s) for s in ok], [dict(s) for s in ok]
    overlap[0]["end_overlaps"], stretched[3]["max_strain"] = 1, 0.12
    assert guarantees(overlap, 0.1)["end_overlaps_total"] == 1 and guarantees(stretched, 0.1)["max_strain"] == 0.12
    with pytest.raises(ValueError, match="no steps"):
        guarantees([], 0.1)


def test_a_step_that_overflows_its_capacity_is_redone(rng):
    """A capacity far too small: the step is undone from its kept start, the output grown, the step run again;
    the result, and its statistics, are the step a roomy cloth takes (the overflowed run's counts do not leak
    into the redone step's: publish_stats leaves the device counters at zero after every run)."""
    roomy = scenes.drape(**SMALL["drape"])
    tight = scenes.drape(**SMALL["drape"])
    for _ in range(12):  # to the first contacts; the tight cloth takes the same state rather than 12 more steps
        roomy.step(read_back=False)
    tight.set_state(x=roomy.x, v=roomy.v)
    tight.capacity = 2
    tight.captured.invalidate()
    tolerance = device_step_tolerance(roomy)
    _, a = roomy.step()
    _, b = tight.step()
    assert tight.capacity > 2 and roomy.history[-1]["candidates"] > 2
    assert_same_device_step(b, a, tolerance)
    for key in ("pairs", "frozen", "end_overlaps"):
        assert tight.history[-1][key] == roomy.history[-1][key], key
    assert tight.history[-1]["max_strain"] == pytest.approx(roomy.history[-1]["max_strain"], abs=1e-6)
    assert roomy.history[-1]["pairs"] > 0 and roomy.history[-1]["max_strain"] > 0
    for cloth in (roomy, tight):
        assert not cloth.buffers.stats_dev.copy_to_host().any()  # the next step's atomics start from zero


def test_a_setting_changed_after_construction_records_the_step_again():
    """A replayed graph keeps the values it was recorded with, while the simulator launches every step anew and
    would honour a change anyway: so changing a recorded setting must record the step again (the GPU's only way
    to see it), a bad value is refused as at construction, and the settings built into device arrays refuse to
    change at all."""
    cloth = scenes.curtain(nx=6, ny=5)
    cloth.step(read_back=False)
    records = []
    invalidate = cloth.captured.invalidate
    cloth.captured.invalidate = lambda: (records.append(1), invalidate())
    cloth.gravity = (0.0, 0.0, -1.0)
    cloth.gravity = [0, 0, -1]  # the same value: nothing to record
    cloth.drag = 0.01
    cloth.response_rounds = 2
    cloth.sweep = "tiled"  # not the default: a change to record
    assert len(records) == 4
    assert cloth.gravity == (0.0, 0.0, -1.0) and cloth.response_rounds == 2
    cloth.step(read_back=False)
    for name, bad in [("response_rounds", 0), ("gravity", (0, 0)), ("sweep", "rows"), ("dt", -1.0), ("drag", -0.1),
                      ("limit_iterations", 1.5)]:
        with pytest.raises(ValueError, match=name):
            setattr(cloth, name, bad)
    for name in ("stretch_limit", "candidate_margin", "method"):
        with pytest.raises(AttributeError, match="new Cloth"):
            setattr(cloth, name, getattr(cloth, name))
    assert len(records) == 4


@pytest.mark.parametrize("what, bad", [  # each takes the two right maps and spoils them
    ("NaN", lambda maps: np.where(np.arange(24).reshape(2, 3, 4) == 5, np.nan, maps)),
    ("inf", lambda maps: np.where(np.arange(24).reshape(2, 3, 4) == 23, np.inf, maps)),
    ("a map too few", lambda maps: maps[:1]),
    ("the wrong shape", lambda maps: maps[:, :, :3]),
])
def test_a_bad_drive_is_refused_by_name(what, bad):
    """A drive whose maps are not finite (3, 4) ones, one a group, is refused before it reaches the device, by the
    device step and its twin alike, instead of surfacing as NaN positions in some kernel."""
    cloth = scenes.twist(nx=6, ny=3)
    assert cloth.n_groups == 2
    good = cloth.drive
    cloth.drive = lambda step, dt: bad(np.asarray(good(step, dt), np.float64).reshape(2, 3, 4))
    for step in (lambda: cloth.step(read_back=False), lambda: cloth.reference_step(cloth.x, cloth.v)):
        with pytest.raises(ValueError, match=r"drive\(1, .*\) must return 2 finite \(3, 4\) affine maps"):
            step()
    assert cloth.step_index == 0 and not cloth.history


def test_the_strain_of_a_nan_position_is_the_cap():
    """A NaN position gives the largest strain the statistics hold (the cap), on a GPU as in the simulator,
    instead of an error in the simulator and the other operand of ``min`` on a GPU."""
    from kernels.cloth.step import _STRAIN_CAP, STRAIN_SCALE, max_strain
    from kernels.inputs import blocks_for

    x = np.array([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0], [2, 0, 0.5]], np.float32)
    springs = np.array([[0, 1], [1, 2], [1, 3]], np.int32)
    stats = cuda.to_device(np.zeros(2, np.int64))
    max_strain[blocks_for(3, 32), 32](cuda.to_device(x), cuda.to_device(springs),
                                      cuda.to_device(np.ones(3, np.float32)), stats, 1)
    assert stats.copy_to_host().tolist() == [0, int(_STRAIN_CAP * np.float32(STRAIN_SCALE))]


def test_strain_limit_holds(rng):
    cloth = scenes.drape(nx=6, ny=10, collisions=False)
    for _ in range(15):
        cloth.step(read_back=False)
    assert max(h["max_strain"] for h in cloth.history) <= cloth.stretch_limit
    assert np.abs(cloth.strain()[~cloth.pinned[cloth.springs[cloth.spring_kind == 0][:, 0]]]).max() <= 0.1 + 1e-6


@pytest.mark.parametrize("name", ["curtain", "drape", "twist"])
def test_scenes_have_the_contract(name):
    small = {"curtain": dict(nx=9, ny=7), "drape": dict(nx=5, ny=10), "twist": dict(nx=9, ny=4)}[name]
    cloth = scenes.SCENES[name](collisions=False, **small)
    n = cloth.x.shape[0]
    assert cloth.v.shape == (n, 3) and cloth.faces.shape[1] == 3 and cloth.springs.shape[1] == 2
    assert cloth.rest_length == pytest.approx(scenes.SPACING)
    x0, x1 = cloth.step()
    assert x0.shape == x1.shape == (n, 3) and np.all(np.isfinite(x1))
    assert np.abs(x1 - x0).max() > 0
    x0b, _ = cloth.step(dt=cloth.dt / 2)
    np.testing.assert_array_equal(x0b, x1)


def test_response_prevents_pass_through():
    """A folded sheet's upper layer falls through the lower one without response, not with it."""
    below = {}
    for collisions in (False, True):
        cloth = scenes.drape(nx=4, ny=10, collisions=collisions, dt=1 / 200)
        for _ in range(18):
            cloth.step(read_back=False)
        below[collisions] = below_table(cloth)
        if collisions:
            assert sum(h["pairs"] for h in cloth.history) > 0
    assert below[False] >= cloth.upper_layer.sum() // 2  # most of it fell through the table layer
    assert below[True] == 0


def test_frames_roundtrip(tmp_path, rng):
    x0 = rng.random((12, 3))
    x1 = x0 + 0.01
    faces = triangulate_grid(x0, 4, 3)
    path = save_frame(tmp_path / "f.npz", x0, x1, faces)
    a, b, f = load_frame(path)
    np.testing.assert_array_equal(a, x0)
    np.testing.assert_array_equal(b, x1)
    np.testing.assert_array_equal(f, faces)
    for suffix in (".obj", ".ply"):
        pts, tris = read_mesh(export_mesh(tmp_path / f"m{suffix}", x1, faces))
        np.testing.assert_allclose(pts, x1)
        np.testing.assert_array_equal(tris, faces)


def test_render(tmp_path):
    cloth = scenes.twist(nx=6, ny=3, collisions=False)
    cloth.step()
    cloth.render(tmp_path / "twist.png")
    assert (tmp_path / "twist.png").stat().st_size > 1000


def test_tethers_catch_a_hanging_curtain_at_once():
    """A curtain hung at its rest length must not fall: without contact rounds a step has six sweeps, which reach
    about 12 rows, so below them only the tethers hold it.  At the rest distance (``TETHER_SLACK`` = 0) they
    do; tethers that allow the limiters' 7% let the rows below the sweeps' reach fall freely (g t = 0.74 m/s
    after 30 steps) until the springs take it, and in a tall curtain the catch overshoots the strain limit."""
    from kernels.cloth.step import TETHER_SLACK
    from validation.sim.scenes import hanging_curtain_bottom_speed

    assert TETHER_SLACK == 0.0 and scenes.curtain(nx=3, ny=3).model.tether_slack == TETHER_SLACK
    assert hanging_curtain_bottom_speed(TETHER_SLACK) < 0.05
    assert hanging_curtain_bottom_speed(0.07) > 0.5  # the mutation: the same check sees the old fall


@pytest.mark.parametrize("sweep", SWEEPS)
@pytest.mark.parametrize("structural_only", [False, True], ids=["full", "structural"])
@pytest.mark.parametrize("name", ["curtain", "twist"])
def test_one_strain_sweep_on_the_device_matches_float64(rng, name, structural_only, sweep):
    """One sweep (eight colours, or the four structural ones a contact round sweeps, then the tethers) from a
    state that violates every kind of limit, stretch and compression, structural and shear: the device's limits
    per colour and its tether slack must be the twin's, which the full-step comparison above would not show where
    the limiters are barely active."""
    from numba import cuda

    cloth = scenes.SCENES[name](sweep=sweep, **SMALL[name])
    x = cloth.x + rng.normal(0, 0.3 * cloth.rest_length, cloth.x.shape) * (~cloth.pinned)[:, None]
    strain = cloth.strain(x)
    assert strain.max() > 0.2 and strain.min() < -0.2  # both limits in play
    want = cloth_reference.strain_sweep(cloth, x, structural_only=structural_only)
    # the device starts from x rounded to float32: the rounding model's first stage
    tolerance = cloth_reference.step_tolerance(
        cloth, lambda perturb: cloth_reference.strain_sweep(cloth, perturb(x), structural_only, perturb=perturb),
        seed=int(rng.integers(2**31)))
    start = cuda.to_device((x - cloth.origin).astype(np.float32))
    got = cloth._strain_sweeps(cuda.default_stream(), start, 1, structural_only=structural_only)
    cloth_reference.assert_matches_twin(got.copy_to_host() + cloth.origin, want, tolerance)
    assert np.abs(want - x).max() > 0.05 * cloth.rest_length  # the sweep did move particles
    other = cloth_reference.strain_sweep(cloth, x, structural_only=not structural_only)
    assert np.abs(other - want).max() > 1e-3 * cloth.rest_length  # the two kinds of sweep differ from this state


@pytest.mark.parametrize("sweep", SWEEPS)
def test_a_tether_slack_on_the_device_is_the_twins(rng, sweep):
    """The scenes tether with no slack, where any sign or scale of the slack passes the sweep test above; with a
    slack of 7% (what the curtain once used) the device's tethers must still let a particle as far as the twin's,
    in the tiled sweep and in the colour launches."""
    from numba import cuda

    cloth = scenes.curtain(sweep=sweep, tether_slack=0.07, **SMALL["curtain"])
    x = cloth.x + rng.normal(0, 0.3 * cloth.rest_length, cloth.x.shape) * (~cloth.pinned)[:, None]
    slack_free = cloth_reference.strain_sweep(scenes.curtain(sweep=sweep, **SMALL["curtain"]), x)
    want = cloth_reference.strain_sweep(cloth, x)
    assert np.abs(want - slack_free).max() > 1e-3 * cloth.rest_length  # the slack moves particles from here
    tolerance = cloth_reference.step_tolerance(
        cloth, lambda perturb: cloth_reference.strain_sweep(cloth, perturb(x), perturb=perturb),
        seed=int(rng.integers(2**31)))
    start = cuda.to_device((x - cloth.origin).astype(np.float32))
    got = cloth._strain_sweeps(cuda.default_stream(), start, 1)
    cloth_reference.assert_matches_twin(got.copy_to_host() + cloth.origin, want, tolerance)


def test_the_contact_rounds_sweep_what_the_twin_sweeps(rng):
    """A whole step with no sweep before detection and one contact round, from a state whose shear springs are
    far outside their limits: the round's sweep is all the strain limiting the step does, so a device step whose
    rounds swept other colours than the twin's (all eight, say) would end elsewhere."""
    cloth = scenes.curtain(nx=8, ny=6, limit_iterations=0, response_rounds=1)
    x = cloth.x + rng.normal(0, 0.3 * cloth.rest_length, cloth.x.shape) * (~cloth.pinned)[:, None]
    cloth.set_state(x)
    x, v = cloth.x.copy(), cloth.v.copy()
    want, _ = cloth.reference_step(x, v)
    tolerance = cloth_reference.step_tolerance(cloth, cloth_reference.step_run(cloth, x, v), want=want,
                                               seed=int(rng.integers(2**31)))
    _, got = cloth.step()
    cloth_reference.assert_matches_twin(got, want, tolerance)


def twin_warmed(name, size, steps, rng):
    """A small scene, slightly perturbed, after ``steps`` steps of the twin: (cloth, x, v)."""
    cloth = scenes.SCENES[name](**size)
    x, v, _ = cloth_reference.advance(cloth, cloth.x + rng.normal(0, 1e-4, cloth.x.shape), cloth.v, steps)
    return cloth, x, v


@pytest.mark.parametrize("name, warm", [("curtain", 2), ("drape", 12), ("twist", 2)])
def test_the_step_tolerance_rejects_a_slightly_wrong_step(rng, monkeypatch, name, warm):
    """The per-particle tolerance the device step is held to (``cloth_reference.step_tolerance``) must reject
    steps that the flat 2e-5 it replaced accepted: gravity 1% off (5% on the drape, whose particles all sit in
    contacts or in its strain-limited fold, where rounding adds up over the rounds), 50% more drag, on the drape
    one contact pair dropped from the candidates, on the twist its drive 1% ahead; and one particle moved by
    twice its own tolerance, or a NaN.  The unmutated twin, and a particle moved by half its tolerance, pass."""
    cloth, x, v = twin_warmed(name, SMALL[name], warm, rng)
    step = cloth.step_index
    want, stats = cloth.reference_step(x, v)
    tolerance = cloth_reference.step_tolerance(cloth, cloth_reference.step_run(cloth, x, v), want=want,
                                               seed=int(rng.integers(2**31)))

    def mutant(setting, value):
        kept = getattr(cloth, setting)
        setattr(cloth, setting, value)
        try:
            return cloth.reference_step(x, v)[0]
        finally:
            setattr(cloth, setting, kept)

    wrong = {"gravity off": mutant("gravity", tuple((1.05 if name == "drape" else 1.01) * np.array(cloth.gravity))),
             "more drag": mutant("drag", 1.5 * cloth.drag + 1e-3)}
    if name == "drape":
        import kernels.reference

        assert stats["pairs"] > 0
        every = kernels.reference.candidate_pairs

        def without_the_closest(*args, **kwargs):
            found = every(*args, **kwargs)
            return np.delete(found, np.linalg.norm(x[found[:, 0]] - x[found[:, 1]], axis=1).argmin(), axis=0)

        monkeypatch.setattr(kernels.reference, "candidate_pairs", without_the_closest)
        wrong["a contact dropped"] = cloth.reference_step(x, v)[0]
        monkeypatch.undo()
    if name == "twist":
        drive = cloth.drive
        cloth.drive = lambda k, dt: drive(k, 1.01 * dt)  # (drive is not a setting: nothing recorded again)
        try:
            wrong["drive 1% ahead"] = cloth.reference_step(x, v)[0]
        finally:
            cloth.drive = drive
    assert cloth.step_index == step
    for what, got in wrong.items():
        assert len(cloth_reference.mismatches(got, want, tolerance)), what
    assert np.abs(wrong["gravity off"] - want).max() < 2e-5  # what the flat tolerance let through
    k = int(rng.integers(cloth.n))
    for factor, rejected in ((2.0, True), (0.5, False)):
        moved = want.copy()
        moved[k, int(rng.integers(3))] += factor * tolerance[k]
        assert (k in cloth_reference.mismatches(moved, want, tolerance)) == rejected
    moved[k, 0] = np.nan
    assert k in cloth_reference.mismatches(moved, want, tolerance)
    assert not len(cloth_reference.mismatches(want, want, tolerance))
    with pytest.raises(AssertionError, match=f"#{k} off by"):
        cloth_reference.assert_matches_twin(moved, want, tolerance)


def test_the_gpu_comparison_of_two_device_steps_can_fail(rng, monkeypatch):
    """The GPU branch of ``device_step_tolerance``, which the simulator never takes: a tolerance per particle, which
    passes a step moved by less than it and rejects one particle moved by twice its own."""
    import kernels

    cloth, x, v = twin_warmed("drape", SMALL["drape"], 12, rng)
    cloth.set_state(x=x, v=v)
    monkeypatch.setattr(kernels, "IS_SIMULATOR", False)
    tolerance = device_step_tolerance(cloth)
    monkeypatch.undo()
    assert tolerance.shape == (cloth.n,) and np.all(np.isfinite(tolerance) & (tolerance > 0))
    a, _ = cloth.reference_step(cloth.x, cloth.v)
    assert_same_device_step(a, a + 0.4 * tolerance[:, None] * rng.choice([-1, 1], a.shape), tolerance)
    k = int(rng.integers(cloth.n))
    b = a.copy()
    b[k, 2] += 2 * tolerance[k]
    with pytest.raises(AssertionError, match=f"#{k} off by"):
        assert_same_device_step(a, b, tolerance)
    with pytest.raises(AssertionError):
        assert_same_device_step(a, b, None)


WIDE_DRAPE = dict(nx=18, ny=20, fold_radius=0.6, dt=1 / 200)  # two tiles each way, tile edges in the falling layer


@pytest.mark.parametrize("size, limit_iterations, response_rounds", [
    (SMALL["drape"], 4, 6), (SMALL["drape"], 3, 4), (SMALL["drape"], 4, 5), (SMALL["drape"], 3, 1),
    (WIDE_DRAPE, 3, 3),
], ids=["even", "odd-sweeps", "odd-rounds", "one-round", "across-tiles"])
def test_the_tiled_step_takes_the_colour_by_colour_step(size, limit_iterations, response_rounds):
    """The whole step with the tiled sweep (two position buffers, two sets of contact accumulators that the
    rounds alternate, the last round's moves applied apart, a copy back after an odd number of sweeps) against
    the step launched colour by colour, on a drape whose layer is thrown onto its table: the same positions and
    the same statistics, step after step, for even and odd counts of sweeps and rounds, and on a drape wider
    and taller than a tile, where blocks read each other's halos (an in-place sweep, or one set of accumulators
    read and cleared in one launch, is a race there and nowhere else)."""
    import kernels

    size = dict(size, limit_iterations=limit_iterations, response_rounds=response_rounds)
    tiled, colours = (scenes.drape(sweep=sweep, **size) for sweep in ("tiled", "colours"))
    for cloth in (tiled, colours):
        thrown = np.zeros((cloth.n, 3))
        thrown[cloth.upper_layer, 2] = -1.0  # m/s: in contact within a few steps
        cloth.set_state(v=thrown)
    # the simulator runs the same Python either way (equal to the last bit); a GPU compiles the shared device
    # functions into two kernels, where the compiler may fuse a multiply-add differently, and sums the contacts
    # with atomics in no fixed order, so there each step starts both cloths from the same state (a last-bit
    # difference must not compound over steps into a flaky failure)
    for _ in range(8):
        tolerance = device_step_tolerance(colours)
        _, a = tiled.step()
        _, b = colours.step()
        assert_same_device_step(a, b, tolerance)
        if not kernels.IS_SIMULATOR:
            colours.set_state(x=tiled.x, v=tiled.v)
    assert sum(s["pairs"] for s in tiled.history[-4:]) > 0  # the compared steps had contacts
    if kernels.IS_SIMULATOR:  # (on a GPU a last-bit difference may move a pair across a threshold)
        for key in ("pairs", "frozen", "end_overlaps", "max_strain"):
            assert [s[key] for s in tiled.history] == [s[key] for s in colours.history], key


def rail_end_peak_speed(cloth) -> float:
    """The fastest any pinned particle of a curtain moves over its rail's whole close, in m/s."""
    rest = cloth.model.rest_positions[cloth.pinned]
    at = [np.einsum("ab,kb->ka", m[0, :, :3], rest) + m[0, :, 3]
          for m in (cloth.drive(s, cloth.dt) for s in range(cloth.close_steps + 2))]
    return float(max(np.linalg.norm(b - a, axis=1).max() for a, b in zip(at, at[1:])) / cloth.dt)


def test_a_wide_curtains_rail_never_outruns_the_peak_speed():
    # a 1000-wide rail closed over the 24K curtain's 220 steps drags its ends at 4.2 m/s (a twin of its edge
    # strip reaches 64% strain); the default spreads the close so the ends stay at RAIL_PEAK_SPEED
    wide = scenes.curtain(nx=1000, ny=2, collisions=False)
    assert wide.close_steps > 1000
    assert rail_end_peak_speed(wide) <= scenes.RAIL_PEAK_SPEED * (1 + 1e-6)  # a step's peak <= the curve's
    assert rail_end_peak_speed(scenes.curtain(nx=1000, ny=2, close_steps=220, collisions=False)) > 4.0
    narrow = scenes.curtain(nx=160, ny=2, collisions=False)  # the 24K curtain keeps its 220 steps, just inside
    assert narrow.close_steps == scenes.RAIL_LEAST_STEPS
    assert 0.9 * scenes.RAIL_PEAK_SPEED < rail_end_peak_speed(narrow) <= scenes.RAIL_PEAK_SPEED * (1 + 1e-6)


def _contact_round_on_the_device(cloth, x0, x1, pairs):
    """One contact round of the step's kernels (project_contacts, then apply_projection) on (x0, x1, pairs)."""
    from numba import cuda

    from kernels.cloth.response import launch_contact_round

    n = len(x0)
    d_x1 = cuda.to_device(x1.astype(np.float32))
    normal, rhs = cuda.to_device(np.zeros((n, 6), np.float32)), cuda.to_device(np.zeros((n, 3), np.float32))
    m_of = cuda.to_device(np.array([0, len(pairs)], np.int64))
    launch_contact_round(0, cuda.to_device(x0.astype(np.float32)), d_x1, cuda.to_device(pairs.astype(np.int32)),
                         m_of, cloth.device.inv_mass, cloth.device.radius, normal, rhs, len(pairs))
    return d_x1.copy_to_host().astype(np.float64), normal.copy_to_host(), rhs.copy_to_host()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_contact_round_on_the_device_matches_float64(seed):
    # a 7 x 5 grid layer (particle 0 pinned) falling onto a copy of itself below, shifted by random amounts;
    # seed 0 keeps the layers aligned in x, so that contact normals have n_x = 0 exactly (the case a check of
    # one diagonal entry skipped, while the twin solved it); seed 2 starts the layers deep inside each other,
    # half the contact distance apart and still, where a round separates each pair by SEPARATE_PER_STEP r only
    from kernels.reference import candidate_pairs, swept_sphere_bounds

    rng = np.random.default_rng(100 + seed)
    nx, ny = 7, 5
    cloth = scenes.twist(nx=nx, ny=2 * ny, collisions=False)  # only its inverse masses and radius are used
    L, R = cloth.rest_length, cloth.radius
    grid = np.stack(np.meshgrid(np.arange(nx) * L, np.arange(ny) * L), -1).reshape(-1, 2)
    top = np.column_stack([grid, np.full(len(grid), 2.2 * R)])
    bottom = np.column_stack([grid, np.zeros(len(grid))])
    fall = np.zeros(top.shape)
    fall[:, 2] = -rng.uniform(0.6, 1.0, len(top)) * R  # straight down: each pair's normal is (0, 0, 1)
    if seed == 1:
        top[:, :2] += rng.uniform(-0.2, 0.2, top[:, :2].shape) * L
        fall += rng.uniform(-0.1, 0.1, top.shape) * L
    if seed == 2:
        top[:, 2] = R * rng.uniform(0.9, 1.1, len(top))  # r = 2R: about half of it
        fall[:] = 0.0
    x0 = np.concatenate([bottom, top])
    x1 = x0 + np.concatenate([np.zeros_like(bottom), fall])
    lo, hi = swept_sphere_bounds(x0, x1, 1.5 * R)
    pairs = candidate_pairs(lo, hi)
    assert len(pairs) > 20 and len(pairs) % 32
    want = cloth_reference.project(cloth, x0, x1, pairs)
    got, normal, rhs = _contact_round_on_the_device(cloth, x0, x1, pairs)
    moved = np.linalg.norm(want - x1, axis=1)
    assert (moved > 0.05 * R).sum() >= 10  # the round does move the falling layer
    # float32 bound per particle: the solve's condition (trace + eps) / eps times a few ulps of what it adds;
    # the trace is the particle's number of contacts, the pairs that move something when projected alone
    trace = np.zeros(len(x0))
    for k in range(len(pairs)):
        alone = cloth_reference.project(cloth, x0, x1, pairs[k:k + 1])
        np.add.at(trace, pairs[k][np.linalg.norm(alone[pairs[k]] - x1[pairs[k]], axis=1) > 0], 1.0)
    bound = 8 * np.finfo(np.float32).eps * (trace + 1e-2) / 1e-2 * (np.abs(x1).max(axis=1) + moved) + 1e-9
    err = np.linalg.norm(got - want, axis=1)
    assert np.all(err <= bound), f"worst {err.max():.3g} against {bound[err.argmax()]:.3g} at {err.argmax()}"
    assert not normal.any() and not rhs.any()  # the accumulators are left at zero for the next round
    if seed == 2:  # each stacked pair opened by at most SEPARATE_PER_STEP of r, and most by about that much
        from kernels.cloth.response import SEPARATE_PER_STEP

        below, above = np.arange(len(bottom)), len(bottom) + np.arange(len(top))
        opened = np.linalg.norm(got[above] - got[below], axis=1) - np.linalg.norm(x0[above] - x0[below], axis=1)
        assert opened.max() <= SEPARATE_PER_STEP * 2 * R * (1 + 1e-4)
        assert np.median(opened) >= 0.5 * SEPARATE_PER_STEP * 2 * R
