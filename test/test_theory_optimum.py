"""Optimal points: Table II, Fig. 6, the discrete optima of Sect. VI.E, gamma/delta effects."""

import math

from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.optimum import (
    centered_optimum,
    continuous_optimum,
    discrete_optimum,
    optimum,
)
from haptic_settle.theory.response import extrema, steady_state
from haptic_settle.theory.settling import settling_cost
import numpy as np
import pytest

TABLE_II = {  # threshold: (alpha_opt, beta_opt, C_opt) as printed
    0.01: (0.1521, 0.5304, 6.159),
    0.02: (0.1771, 0.5686, 5.139),
    0.05: (0.2303, 0.6462, 3.876),
}


@pytest.fixture(scope='module')
def optima():
    return {p: continuous_optimum(0.0, threshold=p) for p in TABLE_II}


@pytest.mark.parametrize('threshold', sorted(TABLE_II))
def test_table_ii(optima, threshold):
    alpha, beta, cost = optima[threshold]
    expected = TABLE_II[threshold]
    assert round(alpha, 4) == expected[0]
    assert round(beta, 4) == expected[1]
    assert round(cost, 3) == expected[2]
    # The reported cost is the exact cost at the reported gains.
    assert settling_cost(alpha, beta, 0.0, threshold=threshold) == pytest.approx(cost, rel=1e-12)


def test_fig6_touches_both_band_edges(optima):
    alpha, beta, cost = optima[0.02]
    chi_inf = steady_state(alpha)
    times, chi = extrema(alpha, beta, 0.0, 40)
    values = (chi - chi_inf) / (0.02 * chi_inf)
    after = values[times > cost]
    assert after.max() == pytest.approx(1.0, abs=1e-6)   # global maximum on the upper edge
    assert after.min() == pytest.approx(-1.0, abs=1e-6)  # following minimum on the lower edge
    assert np.argmax(after) < np.argmin(after)
    # Fig. 6 caption values.
    assert round(float(steady_state(0.17705)), 3) == 5.648
    assert round(alpha, 5) == 0.17705 and round(beta, 5) == 0.56865


def test_optimum_dataclass():
    result = optimum(2.0)
    assert result.discrete_cost == 15.0
    assert result.chi_inf == pytest.approx(1.0 / result.alpha)
    assert result.cost < result.discrete_cost
    assert set(result.to_dict()) == {'alpha', 'beta', 'cost', 'discrete_cost', 'chi_inf'}


@pytest.mark.parametrize(('delay', 'expected'), [(2.0, 15.0), (7.0, 40.0)])
def test_discrete_optima_of_sect_vi_e(delay, expected):
    result = discrete_optimum(delay)
    assert result.discrete_cost == expected
    assert settling_cost(result.alpha, result.beta, delay, discrete=True) == expected


@pytest.mark.parametrize('delay', range(9))
def test_discrete_optimum_reaches_the_ceiling_of_the_continuous_one(delay):
    # The samples of a response settled at C are in the band from ceil(C) on, so
    # C*_opt <= ceil(C_opt); the 251 grid alone gave ceil + 1 at d = 1, 3, 5, 8.
    _, _, cost = continuous_optimum(float(delay))
    result = discrete_optimum(float(delay))
    assert result.discrete_cost <= math.ceil(cost)
    assert settling_cost(result.alpha, result.beta, delay, discrete=True) == \
        result.discrete_cost


@pytest.mark.parametrize(('delay', 'delta'), [(2.0, 0.0), (5.0, 0.0), (7.0, 0.02)])
def test_centered_optimum_keeps_the_optimal_cost_around_it(delay, delta):
    found = discrete_optimum(delay, delta=delta)
    center = centered_optimum(delay, delta=delta)
    assert center.discrete_cost == found.discrete_cost
    assert center.radius >= 0.002          # the islands are ~0.5 % of the gains across
    angle = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    for share in (0.5, 0.9):
        e = share * center.radius
        costs = settling_costs(center.alpha * (1.0 + e * np.cos(angle)),
                               center.beta * (1.0 + e * np.sin(angle)), delay, delta=delta,
                               discrete=True)
        assert np.all(costs == center.discrete_cost)
    # The island is small: 3 radii away some direction costs more.
    e = 3.0 * center.radius
    costs = settling_costs(center.alpha * (1.0 + e * np.cos(angle)),
                           center.beta * (1.0 + e * np.sin(angle)), delay, delta=delta,
                           discrete=True)
    assert np.any(costs > center.discrete_cost)


def test_physical_damping_and_stiffness_help_a_little(optima):
    base = optima[0.02][2]
    damped = continuous_optimum(0.0, threshold=0.02, delta=0.02)[2]
    stiff = continuous_optimum(0.0, threshold=0.02, gamma=0.001)[2]
    assert 0.0 < (base - damped) / base < 0.02
    assert 0.0 < (base - stiff) / base < 0.005


def test_bad_input():
    with pytest.raises(ValueError, match='threshold'):
        continuous_optimum(0.0, threshold=1.5)
    with pytest.raises(ValueError, match='delay'):
        discrete_optimum(-1.0)


@pytest.mark.parametrize(('delay', 'threshold'), [(0.0, 0.02), (0.5, 0.05)])
def test_no_nearby_gains_settle_faster(delay, threshold):
    alpha, beta, cost = continuous_optimum(delay, threshold=threshold)
    rng = np.random.default_rng(7)
    for spread in (0.03, 0.003):
        a = alpha * (1 + spread * rng.uniform(-1, 1, 4000))
        b = beta * (1 + spread * rng.uniform(-1, 1, 4000))
        assert np.min(settling_costs(a, b, delay, threshold=threshold)) >= cost - 1e-9
