"""Exact hybrid step response (Sect. II): samples, intersample solution, rational delay."""

from haptic_settle.theory.response import (
    closed_loop_matrices,
    discrete_step_response,
    hold_schedule,
    hold_segments,
    split_delay,
    step_response,
)
import numpy as np
import pytest
from scipy.integrate import solve_ivp

CASES = [  # alpha, beta, delay, gamma, delta
    (0.17705, 0.56865, 0.0, 0.0, 0.0),
    (0.05, 0.30, 1.0, 0.0, 0.0),
    (0.03, 0.25, 1.5, 0.0, 0.0),
    (0.02, 0.20, 2.25, 0.001, 0.02),
    (0.17, 0.55, 0.0, 0.001, 0.0),
    (0.01, 0.15, 3.0, 0.0, 0.02),
]


def brute_force(alpha, beta, delay, gamma, delta, t_end):
    """Integrate the hybrid loop with solve_ivp between every sample and force switch."""
    switches = sorted({float(k) for k in range(int(t_end) + 1)}
                      | {j + delay for j in range(int(t_end) + 1) if j + delay < t_end}
                      | {t_end})
    wall = {}  # u_j, computed at sample j
    chi = {-1: 0.0}
    state = np.zeros(2)
    pieces = []
    start = 0.0
    for stop in switches:
        if abs(start - round(start)) < 1e-12:  # a sample: the wall computes u_k
            k = int(round(start))
            chi[k] = state[0]
            wall[k] = -(alpha * chi[k] + beta * (chi[k] - chi[k - 1]))
        if stop <= start:
            continue
        j = int(np.floor(start - delay + 1e-9))
        force = 1.0 + (wall[j] if j >= 0 else 0.0)

        def rhs(_, x, force=force):
            return [x[1], force - delta * x[1] - gamma * x[0]]

        solution = solve_ivp(rhs, (start, stop), state, rtol=1e-12, atol=1e-14,
                             dense_output=True, method='DOP853')
        pieces.append((start, stop, solution.sol))
        state = solution.y[:, -1]
        start = stop
    return pieces


@pytest.mark.parametrize(('alpha', 'beta', 'delay', 'gamma', 'delta'), CASES)
def test_continuous_response_matches_brute_force(alpha, beta, delay, gamma, delta):
    t_end = 30.0
    pieces = brute_force(alpha, beta, delay, gamma, delta, t_end)
    for start, stop, sol in pieces:
        t = np.linspace(start, stop, 7)[:-1]
        expected = sol(t)[0]
        got = step_response(alpha, beta, delay, t, gamma=gamma, delta=delta)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-8 / (alpha + gamma))


@pytest.mark.parametrize(('alpha', 'beta', 'delay', 'gamma', 'delta'), CASES)
def test_samples_match_state_space_and_intersample(alpha, beta, delay, gamma, delta):
    n = 60
    samples = discrete_step_response(alpha, beta, delay, n, gamma=gamma, delta=delta)
    a, b = closed_loop_matrices(alpha, beta, delay, gamma=gamma, delta=delta)
    z = np.zeros(b.size)
    expected = []
    for _ in range(n):
        expected.append(z[0])
        z = a @ z + b
    np.testing.assert_allclose(samples, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        step_response(alpha, beta, delay, np.arange(n), gamma=gamma, delta=delta),
        samples, rtol=1e-12, atol=1e-12)
    assert samples[0] == 0.0


def test_response_converges_to_chi_inf():
    chi = discrete_step_response(0.17705, 0.56865, 0.0, 400)
    assert chi[-1] == pytest.approx(1.0 / 0.17705, rel=1e-9)


def test_broadcasting_over_gains():
    alpha = np.array([[0.1], [0.15]])
    beta = np.array([0.4, 0.5, 0.6])
    out = discrete_step_response(alpha, beta, 1.0, 20)
    assert out.shape == (2, 3, 20)
    np.testing.assert_allclose(out[1, 2], discrete_step_response(0.15, 0.6, 1.0, 20)[()])


def test_state_dimension_is_minimal():
    assert closed_loop_matrices(0.1, 0.5, 0.0)[0].shape == (3, 3)
    assert closed_loop_matrices(0.1, 0.5, 2.0)[0].shape == (5, 5)
    assert closed_loop_matrices(0.1, 0.5, 2.5)[0].shape == (6, 6)


def test_hold_schedule_and_split():
    assert split_delay(2.0) == (2, 0.0)
    assert split_delay(2.25) == (2, 0.25)
    assert split_delay(3.0 - 1e-14) == (3, 0.0)
    (only,) = hold_schedule(1.0)
    assert (only.offset, only.length, only.lag) == (0.0, 1.0, 1)
    first, second = hold_schedule(1.25)
    assert (first.length, first.lag, second.offset, second.lag) == (0.25, 2, 0.25, 1)


def test_segments_tile_the_time_axis():
    segments = hold_segments(0.03, 0.25, 1.5, 10)
    np.testing.assert_allclose(segments.start[1:], segments.start[:-1] + segments.length[:-1])
    chi = step_response(0.03, 0.25, 1.5, segments.start)
    np.testing.assert_allclose(segments.chi, chi, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize('bad', [-1.0, float('nan'), float('inf'), 'two'])
def test_bad_delay(bad):
    with pytest.raises(ValueError, match='delay'):
        split_delay(bad)


def test_bad_gains_and_times():
    with pytest.raises(ValueError, match='finite'):
        discrete_step_response(float('nan'), 0.5, 0.0, 5)
    with pytest.raises(ValueError, match='times'):
        step_response(0.1, 0.5, 0.0, [-1.0])
