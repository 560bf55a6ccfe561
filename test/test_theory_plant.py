"""Exact ZOH of the plant (paper Sect. III step 1) against scipy.signal.cont2discrete."""

import numpy as np
import pytest
from scipy.signal import cont2discrete

from haptic_settle.theory.plant import continuous_matrices, zoh, zoh_normalized


@pytest.mark.parametrize(('mass', 'damping', 'stiffness', 'dt'), [
    (1.0, 0.0, 0.0, 1.0),
    (0.19, 0.0, 0.0, 1e-3),
    (0.19, 3.8, 0.0, 1e-3),
    (2.0, 0.5, 190.0, 1e-3),
    (1.0, 0.02, 0.001, 1.0),
    (1.0, 3.0, 1.0, 0.7),  # overdamped
])
def test_zoh_matches_cont2discrete(mass, damping, stiffness, dt):
    a, b = continuous_matrices(mass, damping, stiffness)
    ad, bd, _, _, _ = cont2discrete((a, b[:, None], np.eye(2), np.zeros((2, 1))), dt, 'zoh')
    phi, gamma = zoh(mass, damping, stiffness, dt)
    np.testing.assert_allclose(phi, ad, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(gamma, bd[:, 0], rtol=1e-12, atol=1e-18)


def test_double_integrator_closed_form():
    phi, gamma = zoh(2.0, 0.0, 0.0, 0.5)
    np.testing.assert_allclose(phi, [[1.0, 0.5], [0.0, 1.0]])
    np.testing.assert_allclose(gamma, [0.5 ** 2 / 2 / 2.0, 0.5 / 2.0])


def test_zoh_normalized_vectorized_matches_scalar():
    # Closed form; g1 = (1 - p11) / gamma loses ~eps / (gamma tau^2) to rounding.
    taus = np.array([0.0, 0.25, 1.0, 3.5])
    for gamma, delta in ((0.0, 0.0), (0.001, 0.02)):
        phis, gammas = zoh_normalized(gamma, delta, taus)
        for tau, phi, g in zip(taus, phis, gammas, strict=True):
            phi_ref, g_ref = zoh(1.0, delta, gamma, tau)
            np.testing.assert_allclose(phi, phi_ref, rtol=1e-11, atol=1e-15)
            np.testing.assert_allclose(g, g_ref, rtol=1e-11, atol=1e-15)


@pytest.mark.parametrize('args', [
    (-1.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0), (1.0, -0.1, 0.0, 1.0),
    (1.0, 0.0, -1.0, 1.0), (1.0, 0.0, 0.0, -1.0), (float('nan'), 0.0, 0.0, 1.0),
    (1.0, 0.0, 0.0, float('inf')),
])
def test_zoh_refuses_impossible_input(args):
    with pytest.raises(ValueError):
        zoh(*args)
