"""Exact ZOH of the plant (paper Sect. III step 1) against scipy.signal.cont2discrete."""

from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.plant import continuous_matrices, free_response, zoh, zoh_normalized
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.signal import cont2discrete


@pytest.mark.parametrize(('mass', 'damping', 'stiffness', 'dt'), [
    (1.0, 0.0, 0.0, 1.0),
    (0.19, 0.0, 0.0, 1e-3),
    (0.19, 3.8, 0.0, 1e-3),
    (2.0, 0.5, 190.0, 1e-3),
    (1.0, 0.02, 0.001, 1.0),
    (1.0, 3.0, 1.0, 0.7),  # overdamped
])
def test_zoh_matches_cont2discrete(mass, damping, stiffness, dt):
    a, b = continuous_matrices(mass=mass, stiffness=stiffness, damping=damping)
    ad, bd, _, _, _ = cont2discrete((a, b[:, None], np.eye(2), np.zeros((2, 1))), dt, 'zoh')
    phi, gamma = zoh(dt=dt, mass=mass, stiffness=stiffness, damping=damping)
    np.testing.assert_allclose(phi, ad, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(gamma, bd[:, 0], rtol=1e-12, atol=1e-18)


def test_double_integrator_closed_form():
    phi, gamma = zoh(dt=0.5, mass=2.0, stiffness=0.0, damping=0.0)
    np.testing.assert_allclose(phi, [[1.0, 0.5], [0.0, 1.0]])
    np.testing.assert_allclose(gamma, [0.5 ** 2 / 2 / 2.0, 0.5 / 2.0])


def test_zoh_normalized_vectorized_matches_scalar():
    # Closed form; g1 = (1 - p11) / gamma loses ~eps / (gamma tau^2) to rounding.
    taus = np.array([0.0, 0.25, 1.0, 3.5])
    for gamma, delta in ((0.0, 0.0), (0.001, 0.02)):
        phis, gammas = zoh_normalized(taus, gamma=gamma, delta=delta)
        for tau, phi, g in zip(taus, phis, gammas, strict=True):
            phi_ref, g_ref = zoh(dt=tau, mass=1.0, stiffness=gamma, damping=delta)
            np.testing.assert_allclose(phi, phi_ref, rtol=1e-11, atol=1e-15)
            np.testing.assert_allclose(g, g_ref, rtol=1e-11, atol=1e-15)


@pytest.mark.parametrize('args', [
    (-1.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0), (1.0, -0.1, 0.0, 1.0),
    (1.0, 0.0, -1.0, 1.0), (1.0, 0.0, 0.0, -1.0), (float('nan'), 0.0, 0.0, 1.0),
    (1.0, 0.0, 0.0, float('inf')),
])
def test_zoh_refuses_impossible_input(args):
    mass, damping, stiffness, dt = args
    with pytest.raises(ValueError):
        zoh(dt=dt, mass=mass, stiffness=stiffness, damping=damping)


@pytest.mark.parametrize('gamma', [0.0, 1e-17, 1e-9, 1e-4, 0.001, 0.1, 1.0, 3.0])
@pytest.mark.parametrize('delta', [0.0, 1e-17, 1e-9, 0.02, 0.5, 2.0, 5.0])
def test_held_force_position_has_no_cancellation(gamma, delta):
    # g1 = position under a unit held force from rest: [expm(M s)]_{0,2} of the augmented plant.
    s = np.array([1e-3, 0.1, 0.5, 1.0, 2.0, 10.0])
    augmented = np.array([[0.0, 1.0, 0.0], [-gamma, -delta, 1.0], [0.0, 0.0, 0.0]])
    expected = [expm(augmented * si)[0, 2] for si in s]
    np.testing.assert_allclose(free_response(s, gamma=gamma, delta=delta).g1, expected, rtol=1e-12)


@pytest.mark.parametrize('tiny', [1e-17, 1e-13])
def test_tiny_physical_terms_cost_what_zero_costs(tiny):
    # An estimated damping of 1e-17 is zero to rounding: so must be its settling cost.
    args = (0.0201, 0.205, 2)
    for kwargs in ({'delta': tiny}, {'gamma': tiny}, {'gamma': tiny, 'delta': tiny}):
        for discrete in (False, True):
            np.testing.assert_allclose(
                settling_costs(*args, **kwargs, threshold=0.02, discrete=discrete),
                settling_costs(*args, threshold=0.02, discrete=discrete), rtol=1e-9)
