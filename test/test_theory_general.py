"""Tests of haptic_settle.theory.general: the theory of any sampled plant."""

from example_plants import FLEXIBLE
from haptic_settle.theory.general import (
    closed_loop_matrix,
    delayed_loop,
    discrete_costs,
    loop_cost_map,
    loop_is_stable,
    loop_optimum,
    loop_poles,
    loop_stability_region,
    sampled_response,
)
from haptic_settle.theory.optimum import discrete_optimum as rigid_discrete_optimum
from haptic_settle.theory.plants import FlexiblePlant, RigidPlant
from haptic_settle.theory.settling import discrete_settling_cost, settling_costs_flat
from haptic_settle.theory.stability import stability_region as rigid_region
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

PERIOD = 1e-3
INERTIA = 0.19
PLANTS = [FlexiblePlant(**FLEXIBLE),
          FlexiblePlant(**{**FLEXIBLE, 'torque_gain': 0.0, 'torque_damping': 0.0,
                           'motor_damping': 0.0, 'link_damping': 0.0})]


@pytest.mark.parametrize('delay', [0, 2, 2.5, 7])
def test_rigid_region_is_todays(delay):
    region = loop_stability_region(delayed_loop(RigidPlant(INERTIA), delay, PERIOD))
    today = rigid_region(delay)
    scale = INERTIA / PERIOD ** 2
    assert region.K_max == pytest.approx(today.alpha_max * scale, rel=1e-12)
    assert region.B_max == pytest.approx(today.bounding_box[3] * INERTIA / PERIOD, rel=1e-12)
    if delay == 2:
        assert region.K_max == pytest.approx(11861.8, abs=0.05)


def test_rigid_with_stiffness_and_damping_is_todays():
    plant = RigidPlant(INERTIA, damping=3.0, stiffness=400.0)
    region = loop_stability_region(delayed_loop(plant, 3, PERIOD))
    today = rigid_region(3, gamma=400.0 * PERIOD ** 2 / INERTIA, delta=3.0 * PERIOD / INERTIA)
    assert region.K_max == pytest.approx(today.alpha_max * INERTIA / PERIOD ** 2, rel=1e-9)
    assert region.bounding_box[0] == pytest.approx(-400.0, rel=1e-9)  # the z = 1 line


@pytest.mark.parametrize('delay', [2, 3.5, 7])
def test_rigid_costs_are_todays(delay):
    loop = delayed_loop(RigidPlant(INERTIA), delay, PERIOD)
    stiffness, damping, costs = loop_cost_map(loop, resolution=41)
    alpha, beta = loop.normalized(*np.meshgrid(stiffness, damping))
    today = settling_costs_flat(alpha.ravel(), beta.ravel(), delay, threshold=0.02, discrete=True)
    np.testing.assert_array_equal(costs.ravel(), today)
    assert np.isfinite(costs).mean() > 0.5


@pytest.mark.parametrize('delay, best', [(1, 10.0), (2, 15.0), (3, 20.0), (7, 40.0)])
def test_rigid_discrete_optimum_is_todays(delay, best):
    loop = delayed_loop(RigidPlant(INERTIA), delay, PERIOD)
    found = loop_optimum(loop)
    assert found.discrete_cost == best == rigid_discrete_optimum(delay).discrete_cost
    alpha, beta = loop.normalized(found.K, found.B)
    assert settling_costs_flat(np.array([alpha]), np.array([beta]), delay, threshold=0.02,
                               discrete=True)[0] == best


@pytest.mark.parametrize('plant', PLANTS)
@pytest.mark.parametrize('delay', [0, 2, 5.5])
def test_stability_agrees_with_the_eigenvalues(plant, delay):
    loop = delayed_loop(plant, delay, PERIOD)
    box = loop_stability_region(loop).bounding_box
    stiffness, damping = np.meshgrid(np.linspace(box[0], 1.2 * box[1], 70),
                                     np.linspace(-0.1 * box[3], 1.2 * box[3], 70))
    radius = np.abs(loop_poles(loop, stiffness, damping)).max(axis=-1)
    clear = np.abs(radius - 1.0) > 1e-9
    assert np.array_equal(loop_is_stable(loop, stiffness, damping)[clear], radius[clear] < 1.0)
    assert 0.1 < (radius < 1.0).mean() < 0.9


@pytest.mark.parametrize('plant', PLANTS)
@pytest.mark.parametrize('delay', [0, 2, 5.5])
def test_region_boundary_and_extremes(plant, delay):
    loop = delayed_loop(plant, delay, PERIOD)
    region = loop_stability_region(loop)
    radius = np.abs(loop_poles(loop, region.boundary[:, 0], region.boundary[:, 1]))
    np.testing.assert_allclose(radius.max(axis=-1), 1.0, atol=1e-7)
    assert np.array_equal(region.boundary[0], region.boundary[-1])
    # K_max: stable just left of it, unstable to its right for every damping
    dampings = np.linspace(region.bounding_box[2], region.B_max, 2001)
    assert loop_is_stable(loop, region.K_max * (1 - 1e-6), region.B_at_K_max)
    assert not loop_is_stable(loop, region.K_max * (1 + 1e-6), dampings).any()
    stiffnesses = np.linspace(region.bounding_box[0], region.K_max, 2001)
    assert not loop_is_stable(loop, stiffnesses, region.B_max * (1 + 1e-6)).any()
    assert loop_is_stable(loop, stiffnesses, region.B_max * (1 - 1e-4)).any()


def test_poles_are_the_roots_of_the_characteristic_polynomial():
    loop = delayed_loop(PLANTS[0], 2.5, PERIOD)
    alpha, beta = loop.normalized(900.0, 9.0)
    coefficients = loop.polynomials.coefficients(alpha, beta)
    poles = loop_poles(loop, 900.0, 9.0)
    assert np.abs(np.polyval(coefficients, poles)).max() < 1e-12
    assert len(poles) == len(coefficients) - 1


def test_fractional_delay_acts_from_the_next_torque_substep():
    plant = PLANTS[0]  # 3 substeps per period
    loop = delayed_loop(plant, 2.4, PERIOD)
    assert loop.effective_delay == pytest.approx(2 + 2 / 3)
    same = delayed_loop(plant, 2 + 2 / 3, PERIOD)
    np.testing.assert_allclose(loop.polynomials.a, same.polynomials.a, rtol=1e-14)
    np.testing.assert_allclose(loop.polynomials.num, same.polynomials.num, rtol=1e-12)
    assert delayed_loop(plant, 2.1, PERIOD).effective_delay == pytest.approx(2 + 1 / 3)
    assert delayed_loop(plant, 2.9, PERIOD).effective_delay == pytest.approx(3.0)


@pytest.mark.parametrize('plant', PLANTS)
def test_costs_equal_the_simulated_samples(plant):
    loop = delayed_loop(plant, 2, PERIOD)
    region = loop_stability_region(loop)
    rng = np.random.default_rng(5)
    stiffness = rng.uniform(0.0, region.K_max, 60)
    damping = rng.uniform(0.0, region.B_max, 60)
    costs = discrete_costs(loop, stiffness, damping)
    final = loop.final_value(stiffness)
    checked = 0
    for k, b, cost, y_inf in zip(stiffness, damping, costs, final, strict=True):
        if not np.isfinite(cost) or cost > 6000:
            continue
        samples = sampled_response(loop, k, b, 12000)
        assert discrete_settling_cost(samples, 0.0, y_inf, threshold=0.02) == cost
        checked += 1
    assert checked >= 10
    assert np.isinf(costs[~loop_is_stable(loop, stiffness, damping)]).all()


def test_cap_gives_lower_bounds_and_keeps_the_cheap_points():
    loop = delayed_loop(PLANTS[0], 2, PERIOD)
    stiffness, damping, costs = loop_cost_map(loop, resolution=31)
    capped = discrete_costs(loop, stiffness[None, :], damping[:, None], cap=150.0)
    cheap = costs < 150.0
    np.testing.assert_array_equal(capped[cheap], costs[cheap])
    assert (capped[~cheap] >= 150.0).all() and (costs[~cheap] >= capped[~cheap]).all()


def test_final_value_and_closed_loop_matrix():
    loop = delayed_loop(PLANTS[0], 2, PERIOD)
    samples = sampled_response(loop, 800.0, 8.0, 20000, tau0=15.0)
    assert samples[-1] == pytest.approx(15.0 / 800.0, rel=1e-9)
    assert loop.final_value(800.0, 15.0) == pytest.approx(15.0 / 800.0, rel=1e-12)
    a, b = closed_loop_matrix(loop, [800.0, 900.0], [8.0, 9.0])
    assert a.shape == (2, 7, 7) and b.shape == (2, 7)


def test_stiff_joint_approaches_the_rigid_plant():
    stiff = FlexiblePlant(motor_inertia=0.1, link_inertia=0.09, joint_stiffness=1e9,
                          joint_damping=10.0, torque_rate=1000.0)
    region = loop_stability_region(delayed_loop(stiff, 2, PERIOD))
    rigid = loop_stability_region(delayed_loop(RigidPlant(0.19), 2, PERIOD))
    assert region.K_max == pytest.approx(rigid.K_max, rel=1e-3)
    assert region.B_max == pytest.approx(rigid.B_max, rel=1e-3)


@pytest.mark.parametrize('delay, resolution', [(2, 101), (5, 701)])
def test_flexible_optimum_is_a_verified_island(delay, resolution):
    loop = delayed_loop(PLANTS[0], delay, PERIOD)
    found = loop_optimum(loop)
    assert discrete_costs(loop, found.K, found.B) == found.discrete_cost
    # d = 5: the optimal island is one point of a 701 x 701 map, next to a cliff; no
    # point of the map is better (capped: the others are lower bounds above the optimum)
    box = loop_stability_region(loop).bounding_box
    costs = discrete_costs(loop, np.linspace(box[0], box[1], resolution)[None, :],
                           np.linspace(box[2], box[3], resolution)[:, None],
                           cap=found.discrete_cost + 0.5)
    assert found.discrete_cost <= np.nanmin(costs)


def test_unstable_plant_says_so():
    wild = FlexiblePlant(**{**FLEXIBLE, 'joint_stiffness': 1e7, 'torque_gain': 2.0,
                            'torque_damping': 0.0})
    with pytest.raises(ValueError, match='plant itself is unstable'):
        loop_stability_region(delayed_loop(wild, 2, PERIOD))
    with pytest.raises(ValueError, match='period'):
        delayed_loop(wild, 2)
