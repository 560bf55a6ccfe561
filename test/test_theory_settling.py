"""Settling costs: continuous C (eq. (4)) with exact band exit, discrete C*, horizon."""

import math

from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.response import discrete_step_response, step_response
from haptic_settle.theory.settling import discrete_settling_cost, settling_cost
from haptic_settle.theory.stability import is_stable, stability_region
from hypothesis import assume, given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest


def brute_force_cost(alpha, beta, delay, threshold, gamma=0.0, delta=0.0):
    """Last time outside the band on a time grid: 1e-3 everywhere, 1e-6 near the exit."""
    exact = settling_cost(alpha, beta, delay, threshold=threshold, gamma=gamma, delta=delta)
    t = np.union1d(np.arange(0.0, 4 * exact + 50, 1e-3),
                   np.arange(max(exact - 1.0, 0.0), exact + 1.0, 1e-6))
    chi = step_response(alpha, beta, delay, t, gamma=gamma, delta=delta)
    chi_inf = 1.0 / (alpha + gamma)
    outside = np.abs(chi - chi_inf) > threshold * chi_inf
    return exact, t[np.flatnonzero(outside)[-1]]


def test_discrete_cost_of_a_record():
    x = [0.0, 0.5, 1.2, 0.97, 1.01, 0.99, 1.0]
    assert discrete_settling_cost(x, 0.0, 1.0, threshold=0.02) == 4.0
    assert discrete_settling_cost(x, 0.0, 1.0, threshold=0.05) == 3.0
    assert discrete_settling_cost([1.0, 1.0], 0.0, 1.0, threshold=0.02) == 0.0
    assert discrete_settling_cost([0.0, 1.0, 0.5], 0.0, 1.0, threshold=0.02) == math.inf
    assert discrete_settling_cost([0.0, float('nan'), 1.0], 0.0, 1.0, threshold=0.02) == 2.0
    assert discrete_settling_cost([0.0, 1.0, float('nan')], 0.0, 1.0, threshold=0.02) == math.inf
    # Band relative to the deflection, any sign and offset.
    assert discrete_settling_cost([2.0, 1.0, -0.9, -1.01], 2.0, -1.0, threshold=0.02) == 3.0


@pytest.mark.parametrize('args', [([], 0.0, 1.0, 0.02), ([[1.0]], 0.0, 1.0, 0.02),
                                  ([1.0], 0.0, 1.0, 0.0), ([1.0], 0.0, 1.0, 1.0),
                                  ([1.0], float('nan'), 1.0, 0.02)])
def test_discrete_cost_refuses_bad_input(args):
    *samples_initial_final, threshold = args
    with pytest.raises(ValueError):
        discrete_settling_cost(*samples_initial_final, threshold=threshold)


@pytest.mark.parametrize(('alpha', 'beta', 'delay', 'threshold', 'gamma', 'delta'), [
    (0.17705, 0.56865, 0.0, 0.02, 0.0, 0.0),
    (0.1771, 0.5686, 0.0, 0.02, 0.0, 0.0),
    (0.12, 0.45, 0.0, 0.01, 0.0, 0.0),
    (0.04, 0.3, 1.0, 0.05, 0.0, 0.0),
    (0.03, 0.25, 1.5, 0.02, 0.001, 0.02),
    (0.017, 0.19, 2.0, 0.02, 0.0, 0.02),
])
def test_continuous_cost_matches_dense_sampling(alpha, beta, delay, threshold, gamma, delta):
    exact, dense = brute_force_cost(alpha, beta, delay, threshold, gamma, delta)
    assert dense <= exact <= dense + 1.01e-6


def test_rounded_paper_point_pays_a_whole_oscillation():
    # Sect. IV.B: at (0.1771, 0.5686) a dip leaves the 2 % band, the cost is ~6.5 not 5.139.
    assert 6.4 < settling_cost(0.1771, 0.5686, 0.0) < 6.6


def test_unstable_or_unsettled_is_inf():
    region = stability_region(0.0)
    assert settling_cost(region.alpha_max * 1.01, region.beta_at_alpha_max, 0.0) == math.inf
    assert settling_cost(0.0, 0.5, 0.0) == math.inf
    assert settling_cost(0.1, 3.0, 0.0, discrete=True) == math.inf


def test_long_horizon_near_the_boundary_is_exact():
    # Slowly decaying oscillation close to the stability boundary: thousands of periods.
    region = stability_region(0.0)
    alpha, beta = 0.995 * region.alpha_max, region.beta_at_alpha_max
    cost = settling_cost(alpha, beta, 0.0, discrete=True)
    assert 300 < cost < math.inf
    samples = discrete_step_response(alpha, beta, 0.0, int(3 * cost))
    assert discrete_settling_cost(samples, 0.0, 1.0 / alpha, threshold=0.02) == cost


def test_vectorized_costs_equal_pointwise():
    alpha = np.array([0.05, 0.1, 0.17705, 0.3, 0.6, 0.9])
    beta = np.array([0.3, 0.45, 0.56865, 0.9, 1.2, 0.1])
    for discrete in (False, True):
        costs = settling_costs(alpha, beta, 0.5, threshold=0.02, discrete=discrete)
        for a, b, c in zip(alpha, beta, costs, strict=True):
            assert settling_cost(a, b, 0.5, threshold=0.02, discrete=discrete) == c
    assert settling_costs(alpha[:, None], beta[None, :], 0.0).shape == (6, 6)


@st.composite
def stable_points(draw):
    delay = draw(st.sampled_from([0.0, 0.5, 1.0, 2.0, 2.75]))
    gamma, delta = draw(st.sampled_from([(0.0, 0.0), (0.001, 0.0), (0.0, 0.02),
                                         (0.001, 0.02)]))
    box = stability_region(delay, gamma=gamma, delta=delta).bounding_box
    alpha = draw(st.floats(min_value=0.02 * box[1], max_value=box[1]))
    beta = draw(st.floats(min_value=0.0, max_value=box[3]))
    assume(bool(is_stable(alpha, beta, delay, gamma=gamma, delta=delta)))
    threshold = draw(st.sampled_from([0.01, 0.02, 0.05]))
    return alpha, beta, delay, threshold, gamma, delta


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(point=stable_points())
def test_properties_on_random_stable_points(point):
    alpha, beta, delay, threshold, gamma, delta = point
    plant = {'gamma': gamma, 'delta': delta}
    cost = settling_cost(alpha, beta, delay, **plant, threshold=threshold)
    discrete = settling_cost(alpha, beta, delay, **plant, threshold=threshold, discrete=True)
    assume(cost < 3000)
    # Every sample after the last continuous exit is in the band.
    assert discrete <= math.ceil(cost)
    chi_inf = 1.0 / (alpha + gamma)
    band = threshold * chi_inf
    # The response stays in the band after C (dense check over several times C)...
    t = np.linspace(cost, 3 * cost + 20, 4000)
    chi = step_response(alpha, beta, delay, t, gamma=gamma, delta=delta)
    assert np.all(np.abs(chi - chi_inf) <= band * (1 + 1e-9))
    # ...and is on its edge at C, coming from outside.
    edge = step_response(alpha, beta, delay, [cost, max(cost - 1e-6, 0.0)], **plant)
    assert abs(abs(edge[0] - chi_inf) - band) <= 1e-9 * chi_inf
    assert abs(edge[1] - chi_inf) >= band * (1 - 1e-6)
    # C* agrees with the recorded-array definition on a long record.
    samples = discrete_step_response(alpha, beta, delay, int(2 * discrete) + 50, **plant)
    assert discrete_settling_cost(samples, 0.0, chi_inf, threshold=threshold) == discrete


def test_closed_form_poles_at_d0_match_lapack():
    from haptic_settle.theory.response import closed_loop_matrices
    from haptic_settle.theory.settling import _cubic_poles

    box = stability_region(0.0).bounding_box
    # alpha > 0: at alpha = beta = 0 the double pole at 1 is defective (no final value).
    alpha, beta = np.meshgrid(np.linspace(box[1] / 40, box[1], 40), np.linspace(0.0, box[3], 41))
    a, _ = closed_loop_matrices(alpha.ravel(), beta.ravel(), 0.0)
    closed = _cubic_poles(a).T  # (point, pole)
    lapack = np.linalg.eigvals(a)
    distance = np.abs(closed[:, :, None] - lapack[:, None, :]).min(axis=2)
    assert np.all(distance <= 1e-9 * (1 + np.abs(closed)))


def triple_pole_gains():
    """Gains at which the d = 0 loop has a triple pole ``r``: P(z) = (z - r)^3.

    With gamma = delta = 0, ``P(z) = z^3 + ((alpha + beta)/2 - 2) z^2 + (1 + alpha/2) z
    - beta/2``; matching ``(z - r)^3`` gives ``(r + 1)^3 = 4``, ``alpha = 6 r^2 - 2``,
    ``beta = 2 r^3``.
    """
    r = 4.0 ** (1.0 / 3.0) - 1.0
    return 6.0 * r * r - 2.0, 2.0 * r ** 3, r


def test_triple_pole_is_a_repeated_pole():
    from haptic_settle.theory.stability import closed_loop_poles

    alpha, beta, r = triple_pole_gains()
    poles = closed_loop_poles(alpha, beta, 0.0)
    assert np.all(np.abs(poles - r) < 1e-4)  # rounding splits a triple root by eps^(1/3)


@pytest.mark.parametrize('threshold', [0.01, 0.02, 0.05])
def test_repeated_pole_cost_is_exact(threshold):
    # The modal expansion cannot be fitted there (it gave NaN); the Newton form can.
    alpha, beta, _ = triple_pole_gains()
    exact, dense = brute_force_cost(alpha, beta, 0.0, threshold)
    assert math.isfinite(exact)
    assert dense <= exact <= dense + 1.01e-6
    discrete = settling_cost(alpha, beta, 0.0, threshold=threshold, discrete=True)
    samples = discrete_step_response(alpha, beta, 0.0, int(4 * exact) + 50)
    assert discrete_settling_cost(samples, 0.0, 1.0 / alpha, threshold=threshold) == discrete
    # ...and agrees with the modal expansion just off the repeated pole.
    near = settling_costs(alpha * (1 + 1e-7), beta, 0.0, threshold=threshold)
    assert abs(near - exact) < 1e-3


def test_unproven_points_are_nan(monkeypatch):
    from haptic_settle.theory import settling

    # Neither the modal nor the Newton form reproduces the recursion: no number.
    monkeypatch.setattr(settling, '_CHECK_TOLERANCE', -1.0)
    costs = settling_costs([0.17705, 0.1, 2.0], [0.56865, 0.45, 0.5], 0.0)
    assert np.isnan(costs[:2]).all() and costs[2] == math.inf


@pytest.mark.parametrize('discrete', [False, True])
def test_closed_form_poles_fall_back_to_lapack(monkeypatch, discrete):
    from haptic_settle.theory import settling

    box = stability_region(0.0).bounding_box
    alpha, beta = np.meshgrid(np.linspace(box[1] / 30, box[1], 30), np.linspace(0, box[3], 31))
    expected = settling_costs(alpha, beta, 0.0, discrete=discrete)
    calls = []
    eigvals = np.linalg.eigvals

    def counted(a):
        calls.append(len(a))
        return eigvals(a)

    # Closed-form poles 1 % off: the fit check fails everywhere, LAPACK takes over.
    monkeypatch.setattr(settling, '_cubic_poles', lambda a: eigvals(a).T * 0.99)
    monkeypatch.setattr(settling.np.linalg, 'eigvals', counted)
    costs = settling_costs(alpha, beta, 0.0, discrete=discrete)
    assert int(np.isfinite(expected).sum()) in calls  # every stable point retried
    assert np.array_equal(np.isinf(costs), np.isinf(expected))
    assert not np.isnan(costs).any()
    finite = np.isfinite(expected)
    np.testing.assert_allclose(costs[finite], expected[finite], rtol=1e-9)
