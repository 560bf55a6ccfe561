"""Exact zero-order-hold (ZOH) discretization of the physical plant (paper Sect. III, step 1).

The plant is the combined device/arm mass of eq. (1),

    m x'' + b x' + k x = u(t),        state [x, x_dot],

driven by a force ``u`` that is held constant over each interval.  The ZOH
equivalent is not an approximation: it reproduces the hybrid system exactly at the
ends of every hold interval.  In normalized form (Table I, time in sampling periods)
the plant is ``chi'' + delta chi' + gamma chi = F`` and its ZOH over one period is
``zoh(dt=1, mass=1, stiffness=gamma, damping=delta)``.
"""

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['FreeResponse', 'continuous_matrices', 'free_response', 'velocity_zero', 'zoh',
           'zoh_normalized']


def continuous_matrices(*, mass: float, stiffness: float, damping: float
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return ``(A, B)`` of ``x_dot = A x + B u`` for ``m x'' + b x' + k x = u`` (eq. (1)).

    Parameters
    ----------
    mass : float
        Mass ``m`` (kg), or inertia (kg m^2) for a rotational joint; > 0.
    stiffness : float
        Physical stiffness ``k`` (N/m or Nm/rad); >= 0.
    damping : float
        Physical damping ``b`` (Ns/m or Nms/rad); >= 0.

    Returns
    -------
    A : ndarray, shape (2, 2)
        System matrix of the state ``[x, x_dot]`` (m and m/s, or rad and rad/s).
    B : ndarray, shape (2,)
        Input vector of the force ``u`` (N or Nm).
    """
    for name, value in (('mass', mass), ('stiffness', stiffness), ('damping', damping)):
        if not np.isfinite(value):
            raise ValueError(f'{name} must be finite, got {value!r}')
    if mass <= 0.0:
        raise ValueError(f'mass must be > 0, got {mass!r}')
    if damping < 0.0 or stiffness < 0.0:
        raise ValueError(f'damping and stiffness must be >= 0, got {damping!r}, {stiffness!r}')
    a = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])
    b = np.array([0.0, 1.0 / mass])
    return a, b


def zoh(*, dt: float, mass: float, stiffness: float, damping: float
        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact ZOH discretization of ``m x'' + b x' + k x = u`` over a hold of length ``dt``.

    Computed with the matrix exponential of the augmented matrix
    ``[[A, B], [0, 0]] * dt`` (Van Loan), valid for every ``b, k >= 0``, including the
    double integrator ``b = k = 0``.

    Parameters
    ----------
    dt : float
        Hold length (s); >= 0.
    mass, stiffness, damping : float
        ``m`` (kg or kg m^2), ``k`` (N/m or Nm/rad), ``b`` (Ns/m or Nms/rad), eq. (1).

    Returns
    -------
    Phi : ndarray, shape (2, 2)
        State transition over ``dt``.
    Gamma : ndarray, shape (2,)
        Input vector: ``x_next = Phi @ x + Gamma * u`` for a force ``u`` (N or Nm)
        held constant over ``dt``.
    """
    from scipy.linalg import expm  # here: see theory/stability.py, _crossings

    if not np.isfinite(dt) or dt < 0.0:
        raise ValueError(f'dt must be finite and >= 0, got {dt!r}')
    a, b = continuous_matrices(mass=mass, stiffness=stiffness, damping=damping)
    augmented = np.zeros((3, 3))
    augmented[:2, :2] = a
    augmented[:2, 2] = b
    exponential = expm(augmented * dt)
    return exponential[:2, :2], exponential[:2, 2]


def zoh_normalized(tau: ArrayLike, *, gamma: float, delta: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ZOH of the normalized plant ``chi'' + delta chi' + gamma chi = F`` (Fig. 2).

    The same matrices as ``zoh(dt=tau, mass=1, stiffness=gamma, damping=delta)``,
    vectorized over hold lengths and computed from the closed form :func:`free_response`.

    Parameters
    ----------
    tau : array_like
        Hold lengths in sampling periods (``t/T``); >= 0.
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.

    Returns
    -------
    Phi : ndarray, shape tau.shape + (2, 2)
        State transitions of the normalized state ``[chi, chi']`` (Fig. 2).
    Gamma : ndarray, shape tau.shape + (2,)
        Input vectors of the held normalized force ``F`` (N or Nm).
    """
    tau = np.asarray(tau, dtype=float)
    if np.any(~np.isfinite(tau)) or np.any(tau < 0.0):
        raise ValueError('hold lengths must be finite and >= 0')
    basis = free_response(tau, gamma=gamma, delta=delta)
    phi = np.stack([np.stack([basis.p11, basis.p12], axis=-1),
                    np.stack([basis.p21, basis.p22], axis=-1)], axis=-2)
    return phi, np.stack([basis.g1, basis.g2], axis=-1)


class FreeResponse(NamedTuple):
    """Entries of ``Phi(s)`` and ``Gamma(s)`` of the normalized plant at hold lengths ``s``.

    Position and velocity after a hold of length ``s`` from ``(chi, v)`` under a
    constant force ``F`` are ``p11 chi + p12 v + g1 F`` and ``p21 chi + p22 v + g2 F``.
    """

    p11: NDArray[np.float64]
    p12: NDArray[np.float64]
    g1: NDArray[np.float64]
    p21: NDArray[np.float64]
    p22: NDArray[np.float64]
    g2: NDArray[np.float64]


def _modes(gamma: float, delta: float) -> tuple[float, complex]:
    """Return ``(mu, q)``: the plant's poles are ``mu +- q`` (``q`` real or imaginary)."""
    if not (np.isfinite(gamma) and np.isfinite(delta)) or gamma < 0.0 or delta < 0.0:
        raise ValueError(f'gamma and delta must be finite and >= 0, got {gamma!r}, {delta!r}')
    mu = -0.5 * delta
    return mu, np.sqrt(complex(mu * mu - gamma))


def free_response(s: ArrayLike, *, gamma: float, delta: float) -> FreeResponse:
    """Analytic solution of ``chi'' + delta chi' + gamma chi = F`` under a held force.

    Closed form of the matrix exponential (the same numbers as :func:`zoh`, vectorized
    over arbitrary times without ``expm``): with poles ``mu +- q``,
    ``Phi(s) = e^{mu s} [cosh(q s) I + sinh(q s)/q (A - mu I)]`` and
    ``Gamma = [int_0^s p12, p12]``.  Valid for every ``gamma, delta >= 0``.

    Parameters
    ----------
    s : array_like
        Times since the start of the hold, in sampling periods.
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.

    Returns
    -------
    FreeResponse
        The entries of ``Phi(s)`` and ``Gamma(s)``, each of the shape of ``s``.
    """
    s = np.asarray(s, dtype=float)
    mu, q = _modes(gamma, delta)
    decay = np.exp(mu * s)
    if q == 0.0:
        cosh, sinhq = np.ones_like(s), s
    else:
        cosh = np.cosh(q * s).real
        sinhq = (np.sinh(q * s) / q).real
    p11 = decay * (cosh - mu * sinhq)
    p12 = decay * sinhq
    p21 = -gamma * p12
    p22 = decay * (cosh + mu * sinhq)
    return FreeResponse(p11, p12, _held_force_position(gamma, delta, s, p11), p21, p22, p12)


_SERIES_TERMS = 24  # x^24 / 24! < 1e-24 for x <= 1: below rounding


def _held_force_position(gamma: float, delta: float, s: NDArray[np.float64],
                         p11: NDArray[np.float64]) -> NDArray[np.float64]:
    """``g1(s)``: the position under a unit held force from rest, without cancellation.

    The closed forms ``(1 - p11) / gamma`` and ``(delta s + expm1(-delta s)) / delta^2``
    lose ``eps / (gamma s^2)`` and ``eps / (delta s)^2`` to cancellation, so they are
    worthless for tiny but non-zero ``gamma`` or ``delta`` (an estimated damping of 1e-17,
    say).  Where both ``gamma s^2`` and ``delta s`` are small the power series of the ODE
    ``g'' + delta g' + gamma g = 1`` is used instead (``c_2 = 1/2``,
    ``n (n - 1) c_n = -delta (n - 1) c_{n-1} - gamma c_{n-2}``); elsewhere, where
    ``gamma < 4e-3 delta^2``, the poles ``lambda_1,2`` are real and far apart and the
    divided difference ``s (phi_1(lambda_1 s) - phi_1(lambda_2 s)) / (lambda_1 - lambda_2)``
    with ``phi_1(x) = expm1(x) / x`` is exact (``lambda_1 s`` is never 0 there).
    """
    if gamma == 0.0 and delta == 0.0:
        return 0.5 * s * s
    coefficients = [0.0, 0.0, 0.5]
    for n in range(3, _SERIES_TERMS + 3):
        coefficients.append((-delta * (n - 1) * coefficients[-1] - gamma * coefficients[-2])
                            / (n * (n - 1)))
    series = np.polynomial.polynomial.polyval(s, coefficients)
    small = (delta * s <= 0.5) & (gamma * s * s <= 0.25)
    if gamma == 0.0:
        closed = (delta * s + np.expm1(-delta * s)) / delta ** 2
    else:
        closed = (1.0 - p11) / gamma  # loses eps / (gamma s^2) <= 2e-13 here
        far = ~small & (gamma < 4e-3 * delta * delta)
        if np.any(far):
            # Real poles, the slow one from the product
            # gamma = lambda_1 lambda_2 (mu + q would cancel).
            mu, q = _modes(gamma, delta)
            fast = mu - q.real
            lambdas = (gamma / fast, fast)
            sf = s[far]
            phi = [np.expm1(lam * sf) / (lam * sf) for lam in lambdas]
            closed[far] = sf * (phi[0] - phi[1]) / (lambdas[0] - lambdas[1])
    return np.where(small, series, closed)


def velocity_zero(velocity: ArrayLike, acceleration: ArrayLike, *, gamma: float, delta: float
                  ) -> NDArray[np.float64]:
    """First time ``s > 0`` at which the velocity vanishes under a held force (inf if never).

    Under a constant force the velocity solves ``v'' + delta v' + gamma v = 0``; from
    ``v(0) = velocity`` and ``v'(0) = acceleration`` its first positive zero (an
    extremum of the position) has a closed form.  Between two zeros of a non-trivial
    solution lie ``pi / omega`` sampling periods, so a hold of at most one period
    contains at most one extremum when ``gamma < pi^2``.

    Parameters
    ----------
    velocity, acceleration : array_like
        ``chi'`` and ``chi''`` at the start of the hold (normalized, per sampling period
        and per sampling period squared); broadcast together.
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.

    Returns
    -------
    ndarray
        Times of the first velocity zero after the start, in sampling periods.
    """
    v0 = np.asarray(velocity, dtype=float)
    a0 = np.asarray(acceleration, dtype=float)
    mu, q = _modes(gamma, delta)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        kappa = (a0 - mu * v0) / -v0  # the zero solves q coth(q s) = kappa
        if q == 0.0:
            s = 1.0 / kappa
        elif q.imag != 0.0:
            omega = q.imag
            s = np.arctan2(omega, kappa) / omega
        else:
            ratio = q.real / kappa
            s = np.where((ratio > 0.0) & (ratio < 1.0), np.arctanh(ratio), np.nan) / q.real
    return np.where(np.isfinite(s) & (s > 0.0), s, np.inf)
