"""The gathered curtain (``validation.sim.scenes.gathered_curtain``), Table 1's scene at the paper's scale: its hooks
stay apart, its device step matches the float64 twin once its pleats touch, and a small one penetrates at a small R
and not at a large one (the 24K version's numbers are the GPU run's, in the report's Section 4)."""

import numpy as np
import pytest

from validation.report import config as rc
from validation.sim import scenes
from validation.sim import twin as cloth_reference


@pytest.mark.parametrize("size", [rc.GATHERED_24K.size, rc.SIMULATOR.sweep_scenes[0].size],
                         ids=["gpu 24K", "simulator"])
def test_the_hooks_stay_more_than_2r_apart_at_r_half_l(size):
    """Two pinned particles cannot be pushed apart: the drawn rail must leave every pair of hooks more than 2R = L
    apart at the largest radius the sweep takes (else the step would overlap at every step's end)."""
    cloth = scenes.gathered_curtain(**{k: v for k, v in size.items()})
    hooks = np.flatnonzero(cloth.pinned)
    assert np.array_equal(cloth.pinned, cloth.hooks) and 2 < len(hooks) < cloth.nx  # hooks, not the whole top row
    rest = cloth.model.rest_positions[hooks]
    for step in (cloth.close_steps // 2, cloth.close_steps, cloth.close_steps + 50):
        m = cloth.drive_maps(step, cloth.dt)[0]
        at = rest @ m[:, :3].T + m[:, 3]
        d = np.linalg.norm(at[:, None] - at[None], axis=2)[np.triu_indices(len(hooks), 1)]
        assert d.min() > cloth.rest_length, (step, d.min() / cloth.rest_length)
    assert cloth.gravity[0] < 0  # the draught blows towards the gathered end


def test_bad_arguments_are_refused():
    for bad in (dict(hooks_every=0), dict(close_to=0.0), dict(close_to=1.5), dict(close_steps=0), dict(wind="x")):
        with pytest.raises(ValueError):
            scenes.gathered_curtain(nx=8, ny=4, **bad)


def test_its_device_step_matches_the_twin_where_the_pleats_touch(rng):
    cloth = scenes.gathered_curtain(nx=8, ny=6, hooks_every=4, close_to=0.5, close_steps=6, dt=1 / 200,
                                    radius_over_L=0.5)
    for _ in range(8):
        cloth.step(read_back=False)
    x, v = cloth.x.copy(), cloth.v.copy()
    want, stats = cloth.reference_step(x, v)
    tolerance = cloth_reference.step_tolerance(cloth, cloth_reference.step_run(cloth, x, v), want=want,
                                               seed=int(rng.integers(2**31)))
    _, got = cloth.step()
    cloth_reference.assert_matches_twin(got, want, tolerance)
    assert cloth.history[-1]["frozen"] == stats["frozen"]
    assert sum(h["pairs"] for h in cloth.history) > 0  # contact was in play


def test_a_small_one_penetrates_at_a_small_radius_and_not_at_half_l():
    """In the float64 twin (the device step's twin, a test above): 16 x 6 particles, 30 steps, the draught at 2 m/s^2
    (at the default 1 m/s^2 so small a curtain barely presses at R = 0.2 L)."""
    from validation.report.tasks import Penetrations

    def run(r):
        cloth = scenes.gathered_curtain(nx=16, ny=6, hooks_every=4, close_to=0.4, close_steps=20, dt=1 / 200,
                                        radius_over_L=r, wind=2.0)
        twin = cloth_reference.TwinCloth(cloth)
        truth = Penetrations(cloth)
        for _ in range(30):
            truth.add(*twin.step(read_back=True))
        return truth.record(), twin.guarantees(), sum(h["pairs"] for h in twin.history)

    (small, g_small, _), (large, g_large, pairs) = run(0.2), run(0.5)
    assert small["penetrations_far"] > 0 and large["penetrations_far"] == 0, (small, large)
    assert pairs > 300  # the pleats press together
    for g in (g_small, g_large):
        assert g["max_strain"] <= g["stretch_limit"] and g["frozen_after_step_10"] == 0 and g["end_overlaps_total"] == 0


def test_the_cheap_far_count_is_the_classified_one(rng):
    """Penetrations counts the collisions between elements no spring joins without building neighbourhoods; it must
    agree with classify_collisions' far_true on a step that crosses itself."""
    from validation import ground_truth as gt
    from validation.report.tasks import classify_collisions, far_collisions, one_ring

    cloth = scenes.twist(nx=9, ny=4, turns_per_second=10, slack=0.5, dt=1 / 200, collisions=False)
    springs = set(map(tuple, np.sort(cloth.springs, axis=1).tolist()))
    ring = one_ring(cloth.faces, cloth.n)
    seen = 0
    for _ in range(14):
        a, b = cloth.step()
        truth = gt.triangle_collisions(a, b, cloth.faces)
        want = classify_collisions(np.zeros((0, 2), np.int64), truth, cloth.faces, springs, ring)["far_true"]
        assert far_collisions(truth, cloth.faces, springs) == want
        seen += len(truth.vf) + len(truth.ee)
    assert seen > 0
