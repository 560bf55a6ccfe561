"""Cost maps over the stable region's bounding box and the optimal curves of Fig. 5."""

import math

from haptic_settle.theory.costmap import cost_map, RESOLUTION, settling_costs
from haptic_settle.theory.stability import is_stable, stability_region
import numpy as np


def test_map_covers_the_bounding_box_and_marks_unstable_points():
    m = cost_map(0.0, resolution=41)
    box = stability_region(0.0).bounding_box
    assert (m.alpha[0], m.alpha[-1], m.beta[0], m.beta[-1]) == box
    assert m.costs.shape == (41, 41)
    stable = is_stable(m.alpha[None, :], m.beta[:, None], 0.0)
    finite = np.isfinite(m.costs)
    assert not np.any(finite & ~stable)
    assert np.all(~finite[:, 0])  # alpha = 0: no finite final value
    assert finite.sum() > 0.5 * stable.sum()


def test_grid_best_is_near_table_ii():
    m = cost_map(0.0, resolution=RESOLUTION // 2 + 1)
    alpha, beta, cost = m.best()
    assert 5.139 < cost < 5.6
    assert abs(alpha - 0.1771) < 0.01 and abs(beta - 0.5686) < 0.02


def test_optimal_curves_are_row_and_column_minima():
    m = cost_map(1.0, resolution=31)
    curves = m.optimal_curves()
    for i, a in enumerate(m.alpha):
        column = m.costs[:, i]
        if np.isfinite(column).any():
            assert curves.cost_of_alpha[i] == np.min(column)
            assert settling_costs(a, curves.beta_of_alpha[i], 1.0) == curves.cost_of_alpha[i]
        else:
            assert math.isnan(curves.beta_of_alpha[i])
    for j in range(m.beta.size):
        row = m.costs[j]
        if np.isfinite(row).any():
            assert curves.cost_of_beta[j] == np.min(row)
    # Both curves meet at the optimum (Fig. 5).
    assert np.nanmin(curves.cost_of_alpha) == np.nanmin(curves.cost_of_beta) == m.best()[2]


def test_discrete_map_never_exceeds_ceiled_continuous_map():
    continuous = cost_map(2.0, resolution=25)
    discrete = cost_map(2.0, resolution=25, discrete=True)
    finite = np.isfinite(continuous.costs)
    assert np.array_equal(finite, np.isfinite(discrete.costs))
    assert np.all(discrete.costs[finite] <= np.ceil(continuous.costs[finite]))
    assert np.all(discrete.costs[finite] == np.round(discrete.costs[finite]))


def test_physical_damping_and_stiffness_map():
    m = cost_map(0.0, gamma=0.001, delta=0.02, resolution=21)
    assert m.alpha[0] == -0.001  # the stable region starts at alpha = -gamma
    assert np.all(~np.isfinite(m.costs[:, 0]))  # alpha + gamma = 0: no final value
    assert np.isfinite(m.costs).any()
