"""Exact zero-order-hold (ZOH) discretization of the physical plant (paper Sect. III, step 1).

The plant is the combined device/arm mass of eq. (1),

    m x'' + b x' + k x = u(t),        state [x, x_dot],

driven by a force ``u`` that is held constant over each interval.  The ZOH
equivalent is not an approximation: it reproduces the hybrid system exactly at the
ends of every hold interval.  In normalized form (Table I, time in sampling periods)
the plant is ``chi'' + delta chi' + gamma chi = F`` and its ZOH over one period is
``zoh(1, delta, gamma, 1)``.
"""

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

__all__ = ['continuous_matrices', 'zoh', 'zoh_normalized']


def continuous_matrices(mass: float, damping: float, stiffness: float
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return ``(A, B)`` of ``x_dot = A x + B u`` for ``m x'' + b x' + k x = u``.

    Parameters
    ----------
    mass : float
        Mass ``m`` (kg), or inertia (kg m^2) for a rotational joint; > 0.
    damping : float
        Physical damping ``b`` (Ns/m or Nms/rad); >= 0.
    stiffness : float
        Physical stiffness ``k`` (N/m or Nm/rad); >= 0.
    """
    for name, value in (('mass', mass), ('damping', damping), ('stiffness', stiffness)):
        if not np.isfinite(value):
            raise ValueError(f'{name} must be finite, got {value!r}')
    if mass <= 0.0:
        raise ValueError(f'mass must be > 0, got {mass!r}')
    if damping < 0.0 or stiffness < 0.0:
        raise ValueError(f'damping and stiffness must be >= 0, got {damping!r}, {stiffness!r}')
    a = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])
    b = np.array([0.0, 1.0 / mass])
    return a, b


def zoh(mass: float, damping: float, stiffness: float, dt: float
        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact ZOH discretization of ``m x'' + b x' + k x = u`` over a hold of length ``dt``.

    Computed with the matrix exponential of the augmented matrix
    ``[[A, B], [0, 0]] * dt`` (Van Loan), valid for every ``b, k >= 0``, including the
    double integrator ``b = k = 0``.

    Parameters
    ----------
    mass, damping, stiffness : float
        ``m`` (kg or kg m^2), ``b`` (Ns/m or Nms/rad), ``k`` (N/m or Nm/rad).
    dt : float
        Hold length (s); >= 0.

    Returns
    -------
    Phi : ndarray, shape (2, 2)
        State transition over ``dt``.
    Gamma : ndarray, shape (2,)
        Input vector: ``x_next = Phi @ x + Gamma * u`` for a force ``u`` (N or Nm)
        held constant over ``dt``.
    """
    if not np.isfinite(dt) or dt < 0.0:
        raise ValueError(f'dt must be finite and >= 0, got {dt!r}')
    a, b = continuous_matrices(mass, damping, stiffness)
    augmented = np.zeros((3, 3))
    augmented[:2, :2] = a
    augmented[:2, 2] = b
    exponential = expm(augmented * dt)
    return exponential[:2, :2], exponential[:2, 2]


def zoh_normalized(gamma: float, delta: float, tau: ArrayLike
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ZOH of the normalized plant ``chi'' + delta chi' + gamma chi = F`` (Fig. 2).

    Vectorized over hold lengths: the intersample solution of the step response
    evaluates the plant's analytic solution at arbitrary times with this.

    Parameters
    ----------
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.
    tau : array_like
        Hold lengths in sampling periods (``t/T``); >= 0.

    Returns
    -------
    Phi : ndarray, shape tau.shape + (2, 2)
    Gamma : ndarray, shape tau.shape + (2,)
    """
    tau = np.asarray(tau, dtype=float)
    if np.any(~np.isfinite(tau)) or np.any(tau < 0.0):
        raise ValueError('hold lengths must be finite and >= 0')
    if gamma == 0.0 and delta == 0.0:
        # Double integrator, closed form: Phi = [[1, t], [0, 1]], Gamma = [t^2/2, t].
        phi = np.zeros(tau.shape + (2, 2))
        phi[..., 0, 0] = 1.0
        phi[..., 0, 1] = tau
        phi[..., 1, 1] = 1.0
        return phi, np.stack([0.5 * tau * tau, tau], axis=-1)
    a, b = continuous_matrices(1.0, delta, gamma)
    augmented = np.zeros((3, 3))
    augmented[:2, :2] = a
    augmented[:2, 2] = b
    exponential = expm(tau[..., None, None] * augmented)
    return exponential[..., :2, :2], exponential[..., :2, 2]
