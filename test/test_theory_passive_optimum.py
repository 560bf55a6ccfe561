"""The optimum search constrained to the passive region (``passive=True``)."""

from haptic_settle.theory.design import passive_design
from haptic_settle.theory.optimum import continuous_optimum, discrete_optimum
from haptic_settle.theory.passivity import is_passive, passivity_bound
from haptic_settle.theory.response import extrema
from haptic_settle.theory.settling import settling_cost, settling_costs_flat
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # seconds each: left out of make test-fast

DELTA = 0.02


@pytest.fixture(scope='module', params=[0, 1, 2])
def best(request):
    d = request.param
    return d, continuous_optimum(d, delta=DELTA, passive=True)


def test_the_passive_optimum_is_passive_and_on_the_boundary(best):
    d, (alpha, beta, cost) = best
    assert is_passive(alpha, beta, d, delta=DELTA)
    assert passivity_bound(alpha, beta, d).delta_min == pytest.approx(DELTA, rel=1e-8)
    assert cost == settling_cost(alpha, beta, float(d), delta=DELTA)
    # The constraint is active: the same direction a little further out settles faster.
    assert settling_cost(alpha * (1 + 1e-6), beta * (1 + 1e-6), float(d), delta=DELTA) < cost
    # The overshoot touches the upper band edge (from inside, by the 1e-9 of the search).
    times, chi = extrema(alpha, beta, float(d), int(3 * cost), delta=DELTA)
    deviation = (chi * alpha - 1.0) / 0.02
    assert deviation.max() == pytest.approx(1.0, abs=1e-8) and deviation.max() <= 1.0


def test_no_passive_point_of_a_dense_grid_settles_faster(best):
    """201 x 201 points around the corner (0, delta) where the passive optimum lies."""
    d, (alpha, beta, cost) = best
    grid_a, grid_b = np.meshgrid(np.linspace(0.5 * alpha, 1.5 * alpha, 201),
                                 np.linspace(0.9 * DELTA, DELTA, 201))
    inside = is_passive(grid_a, grid_b, d, delta=DELTA)
    costs = settling_costs_flat(grid_a[inside], grid_b[inside], float(d), delta=DELTA,
                                threshold=0.02)
    assert inside.sum() > 10_000
    assert np.nanmin(costs) >= cost


def test_the_least_passive_discrete_cost_is_passive_and_not_beaten_on_a_grid(best):
    d, (alpha, beta, cost) = best
    found = discrete_optimum(d, delta=DELTA, passive=True, seed=(alpha, beta))
    assert is_passive(found.alpha, found.beta, d, delta=DELTA)
    assert found.discrete_cost <= np.ceil(cost)
    assert settling_cost(found.alpha, found.beta, float(d), delta=DELTA,
                         discrete=True) == found.discrete_cost
    grid_a, grid_b = np.meshgrid(np.linspace(0.5 * alpha, 1.5 * alpha, 101),
                                 np.linspace(0.9 * DELTA, DELTA, 101))
    inside = is_passive(grid_a, grid_b, d, delta=DELTA)
    costs = settling_costs_flat(grid_a[inside], grid_b[inside], float(d), delta=DELTA,
                                threshold=0.02, discrete=True)
    assert np.nanmin(costs) >= found.discrete_cost


def test_with_more_damping_the_passive_optimum_is_dearer_than_the_stable_one():
    alpha, beta, cost = continuous_optimum(2, delta=0.2, passive=True)
    assert passivity_bound(alpha, beta, 2).delta_min <= 0.2
    assert cost > continuous_optimum(2, delta=0.2)[2]


def test_the_passive_design_in_physical_units():
    """The LWR joint (0.19 kg m^2, 1 kHz, d = 2) with 3.8 Nms/rad of damping."""
    result = passive_design(rate_hz=1000.0, mass=0.19, delay_samples=2, physical_damping=3.8)
    alpha, beta, cost = continuous_optimum(2, delta=DELTA, passive=True)
    assert result.K_opt == pytest.approx(alpha * 0.19e6, rel=1e-12)
    assert result.B_opt == pytest.approx(beta * 190.0, rel=1e-12)
    assert result.b_min <= 3.8 and result.b_min == pytest.approx(3.8, rel=1e-8)
    assert result.price_ratio == pytest.approx(cost / result.settling_samples_stable)
    assert result.K_max_passive == pytest.approx(2 * 3.8e3 * np.tan(np.pi / 12))


@pytest.mark.parametrize(('delay', 'delta', 'message'), [
    (2, 0.0, 'delta must be > 0'),
    (2.5, 0.02, 'whole delays only'),
])
def test_a_passive_search_needs_damping_and_a_whole_delay(delay, delta, message):
    with pytest.raises(ValueError, match=message):
        continuous_optimum(delay, delta=delta, passive=True)
    with pytest.raises(ValueError, match=message):
        discrete_optimum(delay, delta=delta, passive=True)
