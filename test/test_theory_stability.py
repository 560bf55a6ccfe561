"""Closed-loop poles and D-decomposition stability boundary (paper Sect. III, Figs. 3 and 4)."""

from haptic_settle.theory.plant import zoh
from haptic_settle.theory.response import closed_loop_matrices
from haptic_settle.theory.stability import (
    closed_loop_poles,
    d_decomposition,
    delayed_plant,
    is_stable,
    loop_polynomials,
    stability_region,
)
import numpy as np
import pytest
from scipy.signal import cont2discrete

DELAYS = [0.0, 0.25, 0.5, 1.0, 2.0, 3.75, 8.0]
PHYSICAL = [(0.0, 0.0), (0.001, 0.0), (0.0, 0.02), (0.001, 0.02)]


def closed_loop_matrix(alpha, beta, delay, gamma, delta):
    """Closed-loop state matrix of the hybrid loop, built state by state (independent of P).

    State [chi, chi_dot, u_{k-1}, ..., u_{k-L}, chi_{k-1}], L = n + [f > 0]; the force
    u_j acts over [j + d, j + d + 1).
    """
    whole = int(np.floor(delay))
    fraction = delay - whole
    lags = whole + (fraction > 0.0)
    size = 2 + lags + 1
    feedback = np.zeros(size)  # u_k = -(alpha + beta) chi_k + beta chi_{k-1}
    feedback[0] = -(alpha + beta)
    feedback[-1] = beta

    def force(lag):
        if lag == 0:
            return feedback
        row = np.zeros(size)
        row[1 + lag] = 1.0
        return row

    phi_early, gamma_early = zoh(dt=fraction, mass=1.0, stiffness=gamma, damping=delta)
    phi_late, gamma_late = zoh(dt=1.0 - fraction, mass=1.0, stiffness=gamma,
                               damping=delta)
    matrix = np.zeros((size, size))
    matrix[:2, :2] = phi_late @ phi_early
    matrix[:2] += np.outer(gamma_late, force(whole))
    if fraction > 0.0:
        matrix[:2] += np.outer(phi_late @ gamma_early, force(whole + 1))
    for lag in range(1, lags + 1):
        matrix[1 + lag] = force(lag - 1)
    matrix[-1, 0] = 1.0
    return matrix


@pytest.mark.parametrize('delay', [0, 1, 3])
@pytest.mark.parametrize(('gamma', 'delta'), [(0.0, 0.0), (0.001, 0.02), (0.3, 0.5)])
def test_integer_delay_plant_is_zoh_times_z_to_minus_d(delay, gamma, delta):
    numd, dend, _ = cont2discrete(([1.0], [1.0, delta, gamma]), 1.0, 'zoh')
    num, den = delayed_plant(delay, gamma=gamma, delta=delta)
    z = np.exp(1j * np.linspace(0.1, 3.0, 7)) * 1.3
    expected = np.polyval(numd[0], z) / np.polyval(dend, z) * z ** -delay
    np.testing.assert_allclose(np.polyval(num, z) / np.polyval(den, z), expected, rtol=1e-10)


@pytest.mark.parametrize('delay', DELAYS + [0.1, 4.5])
@pytest.mark.parametrize(('gamma', 'delta'), PHYSICAL + [(0.3, 0.5)])
def test_poles_are_eigenvalues_of_closed_loop_state_matrix(delay, gamma, delta):
    rng = np.random.default_rng(int(delay * 100) + int(delta * 1e3))
    for alpha, beta in rng.uniform([0.0, 0.0], [0.8, 2.0], size=(5, 2)):
        poles = closed_loop_poles(alpha, beta, delay, gamma=gamma, delta=delta)
        reference = np.linalg.eigvals(closed_loop_matrix(alpha, beta, delay, gamma, delta))
        assert poles.shape == reference.shape
        # Each pole has a partner among the eigenvalues (and vice versa: equal counts).
        distance = np.abs(poles[:, None] - reference[None, :])
        assert distance.min(axis=1).max() < 1e-7
        assert distance.min(axis=0).max() < 1e-7


@pytest.mark.parametrize('delay', [0.0, 0.5, 2.0, 3.75])
def test_poles_are_eigenvalues_of_the_response_models_matrix(delay):
    alpha, beta = np.meshgrid([0.01, 0.1, 0.5], [0.05, 0.4, 1.5])
    matrices, _ = closed_loop_matrices(alpha, beta, delay, gamma=0.001, delta=0.02)
    reference = np.linalg.eigvals(matrices)
    poles = closed_loop_poles(alpha, beta, delay, gamma=0.001, delta=0.02)
    distance = np.abs(poles[..., :, None] - reference[..., None, :])
    assert distance.min(axis=-1).max() < 1e-7
    assert distance.min(axis=-2).max() < 1e-7


def test_polynomial_is_linear_in_the_gains():
    poly = loop_polynomials(2.5, gamma=0.001, delta=0.02)
    c00, c10, c01 = poly.coefficients(0, 0), poly.coefficients(1, 0), poly.coefficients(0, 1)
    np.testing.assert_allclose(poly.coefficients(0.3, 0.7), c00 + 0.3 * (c10 - c00)
                               + 0.7 * (c01 - c00), atol=1e-15)
    assert poly.a[0] == 1.0


@pytest.mark.parametrize('delay', DELAYS)
@pytest.mark.parametrize(('gamma', 'delta'), PHYSICAL)
def test_is_stable_agrees_with_pole_radius(delay, gamma, delta):
    region = stability_region(delay, gamma=gamma, delta=delta)
    alpha_min, alpha_max, beta_min, beta_max = region.bounding_box
    rng = np.random.default_rng(7)
    alpha = rng.uniform(alpha_min - 0.2 * alpha_max, 1.2 * alpha_max, 4000)
    beta = rng.uniform(beta_min - 0.1, 1.2 * beta_max, 4000)
    radius = np.abs(closed_loop_poles(alpha, beta, delay, gamma=gamma, delta=delta)).max(axis=-1)
    clear = np.abs(radius - 1.0) > 1e-7
    stable = is_stable(alpha, beta, delay, gamma=gamma, delta=delta)
    np.testing.assert_array_equal(stable[clear], radius[clear] < 1.0)
    assert 0.1 < stable.mean() < 0.9


def test_is_stable_broadcasts_and_rejects_the_z_equals_1_line():
    alpha = np.linspace(0.0, 0.1, 3)[:, None]
    beta = np.linspace(0.1, 0.5, 4)
    assert is_stable(alpha, beta, 1.0).shape == (3, 4)
    assert closed_loop_poles(alpha, beta, 1.0).shape == (3, 4, 4)
    assert not is_stable(alpha, beta, 1.0)[0].any()  # alpha = 0: pole at z = 1
    assert not is_stable(-0.001, 0.3, 1.0, gamma=0.001)
    assert is_stable(-0.0009, 0.3, 1.0, gamma=0.001)


def assert_edge_of_stable_region(region):
    """Boundary points have a pole on the unit circle; inside stable, outside unstable.

    Returns the corners (where the boundary turns by more than 0.3 rad per point).
    """
    delay, gamma, delta = region.delay, region.gamma, region.delta
    boundary = region.boundary
    np.testing.assert_array_equal(boundary[0], boundary[-1])
    # Every boundary point has its largest pole exactly on the unit circle.
    radius = np.abs(closed_loop_poles(boundary[:, 0], boundary[:, 1], delay, gamma=gamma,
                                      delta=delta)).max(axis=-1)
    np.testing.assert_allclose(radius, 1.0, atol=1e-6)
    # Just inside (along the inward normal) stable, just outside unstable.
    points = boundary[:-1]
    tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    area = 0.5 * np.sum(points[:, 0] * np.roll(points[:, 1], -1)
                        - np.roll(points[:, 0], -1) * points[:, 1])
    inward = np.sign(area) * np.column_stack([-tangent[:, 1], tangent[:, 0]])
    inward /= np.hypot(inward[:, 0], inward[:, 1])[:, None]
    alpha_min, alpha_max, beta_min, beta_max = region.bounding_box
    step = 1e-4 * min(alpha_max - alpha_min, beta_max - beta_min)
    incoming = points - np.roll(points, 1, axis=0)
    outgoing = np.roll(points, -1, axis=0) - points
    turn = np.angle((outgoing @ [1, 1j]) / (incoming @ [1, 1j]))
    corners = points[np.abs(turn) > 0.3]
    away = np.hypot(*(points[:, None, :] - corners[None]).transpose(2, 0, 1)).min(axis=1)
    keep = away > 50 * step
    assert keep.sum() > 0.9 * len(points)
    inside = points[keep] + step * inward[keep]
    outside = points[keep] - step * inward[keep]
    assert is_stable(inside[:, 0], inside[:, 1], delay, gamma=gamma, delta=delta).all()
    assert not is_stable(outside[:, 0], outside[:, 1], delay, gamma=gamma, delta=delta).any()
    return corners


@pytest.mark.parametrize('delay', DELAYS + [16.0, 32.0])
@pytest.mark.parametrize(('gamma', 'delta'), PHYSICAL)
def test_boundary_is_the_edge_of_the_stable_region(delay, gamma, delta):
    corners = assert_edge_of_stable_region(stability_region(delay, gamma=gamma, delta=delta))
    assert len(corners) == 2  # where the curve meets the line of z = 1
    np.testing.assert_allclose(corners[:, 0], -gamma, atol=1e-15)


@pytest.mark.parametrize(('delay', 'gamma', 'delta'), [
    (31.0, 0.0027, 0.076),  # the curve crosses itself next to the line of z = 1
    (17.0, 0.15, 0.14),  # the origin is inside: the plant alone is stable
    (9.0, 0.165, 0.04),
    (19.7, 0.01, 0.065),
    (2.5, 1.0, 2.0),  # sampling slower than the plant's own dynamics
])
def test_boundary_outside_the_realistic_ranges(delay, gamma, delta):
    assert_edge_of_stable_region(stability_region(delay, gamma=gamma, delta=delta))


@pytest.mark.parametrize('delay', DELAYS)
@pytest.mark.parametrize(('gamma', 'delta'), PHYSICAL)
def test_alpha_max_is_the_rightmost_stable_point(delay, gamma, delta):
    region = stability_region(delay, gamma=gamma, delta=delta)
    alpha_min, alpha_max, beta_min, beta_max = region.bounding_box
    assert alpha_max == region.alpha_max
    assert alpha_min == -gamma
    assert np.all(region.boundary[:, 0] <= alpha_max + 1e-12)
    assert beta_min == pytest.approx(region.boundary[:, 1].min(), abs=1e-6)
    assert beta_max == pytest.approx(region.boundary[:, 1].max(), abs=1e-6)
    beta = np.linspace(beta_min, beta_max, 2001)
    assert is_stable(alpha_max * (1 - 1e-6), region.beta_at_alpha_max, delay, gamma=gamma,
                     delta=delta)
    assert not is_stable(alpha_max * (1 + 1e-6), beta, delay, gamma=gamma, delta=delta).any()


def test_undelayed_double_integrator_matches_jury_conditions():
    # d = 0: P(z) = z (z - 1)^2 + (alpha z + beta (z - 1)) (z + 1) / 2
    #            = z^3 + (alpha/2 + beta/2 - 2) z^2 + (1 + alpha/2) z - beta/2.
    # Jury: P(1) = alpha > 0, -P(-1) = 4 > 0, |a0| < 1, |a0^2 - 1| > |a0 a2 - a1|.
    rng = np.random.default_rng(1)
    alpha, beta = rng.uniform([-0.2, -0.5], [1.0, 2.5], size=(20000, 2)).T
    a2, a1, a0 = alpha / 2 + beta / 2 - 2, 1 + alpha / 2, -beta / 2
    jury = (alpha > 0) & (np.abs(a0) < 1) & (np.abs(a0 ** 2 - 1) > np.abs(a0 * a2 - a1))
    np.testing.assert_array_equal(is_stable(alpha, beta, 0.0), jury)
    # The binding condition is alpha < (4 beta - 2 beta^2) / (2 + beta), maximal at
    # beta = 2 sqrt(2) - 2 with alpha = 12 - 8 sqrt(2); near the origin beta > alpha / 2.
    region = stability_region(0.0)
    assert region.alpha_max == pytest.approx(12 - 8 * np.sqrt(2), rel=1e-10)
    assert region.beta_at_alpha_max == pytest.approx(2 * np.sqrt(2) - 2, rel=1e-6)
    np.testing.assert_allclose(region.bounding_box, (0.0, 12 - 8 * np.sqrt(2), 0.0, 2.0),
                               atol=1e-9)
    curve = region.boundary[1:-2]
    np.testing.assert_allclose(curve[:, 0], (4 * curve[:, 1] - 2 * curve[:, 1] ** 2)
                               / (2 + curve[:, 1]), atol=1e-9)


@pytest.mark.parametrize('delay', [0.0, 0.25, 1.0, 2.5, 8.0])
def test_small_gain_boundary_is_the_linear_stability_condition(delay):
    # Near the origin the lower boundary is beta = (d + 1/2) alpha (linear condition of
    # the paper's ref. [17]: sampling acts like half a period of delay, Sect. V).
    alpha, beta = d_decomposition(np.array([1e-3, 3e-3]), delay)
    np.testing.assert_allclose(beta / alpha, delay + 0.5, rtol=2e-3)


def test_fig4_alpha_max_shrinks_with_delay_and_ranks_the_physical_parameters():
    delays = np.arange(0.0, 8.01, 0.25)
    plain = np.array([stability_region(d).alpha_max for d in delays])
    assert np.all(np.diff(plain) < 0)
    for d in range(9):
        lower = stability_region(d, gamma=0.001).alpha_max
        nominal = stability_region(d).alpha_max
        upper = stability_region(d, delta=0.02).alpha_max
        assert lower < nominal < upper
        # Sect. III: "the values for gamma = delta = 0 are around 0.0005 greater than the
        # lower values".
        assert 0.0004 < nominal - lower < 0.0006
    # Relative effect grows with the delay (Sect. III).
    assert (stability_region(8, delta=0.02).alpha_max / stability_region(8).alpha_max
            > stability_region(0, delta=0.02).alpha_max / stability_region(0).alpha_max)


def test_region_is_continuous_across_integer_delays():
    for d in (0.0, 1.0, 4.0):
        right = stability_region(d + 1e-9).alpha_max
        assert right == pytest.approx(stability_region(d).alpha_max, rel=1e-6)
    assert stability_region(2.0 - 1e-9).alpha_max == pytest.approx(
        stability_region(2.0).alpha_max, rel=1e-6)


@pytest.mark.parametrize('args', [(-1.0,), (float('nan'),), (float('inf'),), (1.0, -0.1),
                                  (1.0, 0.0, float('nan'))])
def test_impossible_parameters_are_refused(args):
    delay, plant = args[0], dict(zip(('gamma', 'delta'), args[1:], strict=False))
    with pytest.raises(ValueError):
        stability_region(delay, **plant)
    with pytest.raises(ValueError):
        is_stable(0.1, 0.3, delay, **plant)


def test_d_decomposition_rejects_frequencies_outside_the_open_half_circle():
    with pytest.raises(ValueError):
        d_decomposition([0.0, 1.0], 1.0)
    with pytest.raises(ValueError):
        d_decomposition(np.pi, 1.0)
