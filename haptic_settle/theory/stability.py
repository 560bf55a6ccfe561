"""Closed-loop poles and the stability boundary of the delayed virtual wall (Sect. III).

The loop of Fig. 2 in the normalized parameters of Table I (time in sampling periods):
the plant ``chi'' + delta chi' + gamma chi = F`` and the discrete spring-damper
``u_k = -(alpha chi_k + beta (chi_k - chi_{k-1}))``, whose value is held (ZOH) over
``[k + d, k + d + 1)``.  With ``d = n + f`` (``n`` integer, ``0 <= f < 1``) every
sampling interval ``[k, k + 1)`` sees ``u_{k-n-1}`` during its first part of length
``f`` and ``u_{k-n}`` during the rest, so on the samples (two ZOH sub-steps, the
plant's modified z-transform)::

    x_{k+1} = Phi(1) x_k + Gamma(1 - f) u_{k-n} + Phi(1 - f) Gamma(f) u_{k-n-1}.

This is exact for the hybrid system at every rational or real ``d``.  The paper
(Sect. II) reaches rational ``d`` by a substitution of ``z`` that runs the system at
a multiple of the sampling rate; on the sampling instants the model here coincides
with a plant simulated at that multiple rate under a force held for one whole
period, and it needs no choice of the multiple.

The pulse transfer function from ``u`` to ``chi`` is ``num(z) / den(z)`` with
``den(z) = z^(n + [f > 0]) det(zI - Phi(1))`` and, with ``C = [1, 0]``,
``num(z) = C adj(zI - Phi(1)) (Gamma(1 - f) z + Phi(1 - f) Gamma(f))`` (the last
term only for ``f > 0``).  The controller is ``((alpha + beta) z - beta) / z``, so the
characteristic polynomial

    P(z) = z den(z) + alpha z num(z) + beta (z - 1) num(z)            (degree n + 3 + [f > 0])

is linear in ``alpha`` and ``beta``.  That makes the stability boundary computable by
D-decomposition: on ``z = exp(j w)`` the equation ``P = 0`` is a real 2 x 2 linear
system for ``(alpha(w), beta(w))``, and the real roots ``z = 1`` and ``z = -1`` give
straight lines.  The boundary of the stable region that contains small positive gains
(Fig. 3) is the curve from ``w = 0`` (where it starts on the line of ``z = 1``,
``alpha = -gamma``) to its first return to one of the lines, closed along that line.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import companion
from scipy.optimize import brentq, minimize_scalar

from .plant import free_response
from .response import split_delay

__all__ = [
    'LoopPolynomials', 'StabilityRegion', 'closed_loop_poles', 'd_decomposition',
    'delayed_plant', 'is_stable', 'loop_polynomials', 'stability_region',
]

#: Frequencies (rad per sampling period) sampled on (0, pi) to locate the boundary's
#: pieces before they are refined by root finding.
_SEARCH_POINTS = 4096


@dataclass(frozen=True)
class LoopPolynomials:
    """Characteristic polynomial ``P(z) = a(z) + alpha b1(z) + beta b2(z)`` of the loop.

    Coefficient arrays are in :func:`numpy.polyval` order (highest power first) and
    have equal length ``n + 4 + [f > 0]``; ``a`` is monic.

    Attributes
    ----------
    a, b1, b2 : ndarray
        ``z den(z)``, ``z num(z)`` and ``(z - 1) num(z)`` of the module docstring.
    num, den : ndarray
        Pulse transfer function of the delayed plant, ``chi(z) / u(z)``.
    plant_poles : ndarray
        Eigenvalues of ``Phi(1)``, the roots of ``den`` apart from ``z = 0``.
    """

    a: NDArray[np.float64]
    b1: NDArray[np.float64]
    b2: NDArray[np.float64]
    num: NDArray[np.float64]
    den: NDArray[np.float64]
    plant_poles: NDArray[np.complex128]

    def coefficients(self, alpha: ArrayLike, beta: ArrayLike) -> NDArray[np.float64]:
        """Return the coefficients of ``P``, shape ``broadcast(alpha, beta).shape + (len(a),)``."""
        alpha = np.asarray(alpha, dtype=float)[..., None]
        beta = np.asarray(beta, dtype=float)[..., None]
        return self.a + alpha * self.b1 + beta * self.b2

    def a_at(self, z: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """Evaluate ``a(z)`` in factored form (accurate next to the plant poles at ``z = 1``)."""
        zero_poles = len(self.a) - 1 - len(self.plant_poles)
        return z ** zero_poles * np.prod(z[..., None] - self.plant_poles, axis=-1)


@dataclass(frozen=True)
class StabilityRegion:
    """Stable region in the ``(alpha, beta)`` plane for one ``(d, gamma, delta)`` (Fig. 3).

    Attributes
    ----------
    delay, gamma, delta : float
        Delay factor ``d`` and normalized physical stiffness and damping (Table I).
    boundary : ndarray, shape (N, 2)
        Closed curve of ``[alpha, beta]`` points (``boundary[0] == boundary[-1]``), each
        with a closed-loop pole on the unit circle: the D-decomposition curve, then the
        straight piece on ``alpha = -gamma`` (pole at ``z = 1``).
    alpha_max : float
        Maximum stable virtual stiffness, the rightmost boundary point (Figs. 3 and 4).
    beta_at_alpha_max : float
        Virtual damping at that point.
    bounding_box : tuple of float
        ``(alpha_min, alpha_max, beta_min, beta_max)`` of the region; the cost maps'
        grids span it (footnote 1).
    """

    delay: float
    gamma: float
    delta: float
    boundary: NDArray[np.float64]
    alpha_max: float
    beta_at_alpha_max: float
    bounding_box: tuple[float, float, float, float]


def _delayed_plant(delay: float, gamma: float, delta: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Return ``num``, ``den`` of :func:`delayed_plant` and ``Phi(1)``."""
    whole, fraction = split_delay(delay)
    # Closed-form ZOH of the two sub-steps (no expm), [early f, late 1 - f].
    hold = free_response(gamma, delta, [fraction, 1.0 - fraction])
    phis = np.array([[hold.p11, hold.p12], [hold.p21, hold.p22]]).transpose(2, 0, 1)
    (phi_early, phi_late), (gamma_early, gamma_late) = phis, np.column_stack([hold.g1, hold.g2])
    phi = phi_late @ phi_early
    if fraction > 0.0:
        # Input polynomial vector Gamma(1 - f) z + Phi(1 - f) Gamma(f), per state.
        inputs = np.column_stack([gamma_late, phi_late @ gamma_early])
    else:
        inputs = gamma_late[:, None]
    # C adj(zI - Phi) = [z - Phi_22, Phi_12] for C = [1, 0].
    num = np.polyadd(np.polymul([1.0, -phi[1, 1]], inputs[0]), phi[0, 1] * inputs[1])
    den = np.polymul(np.poly(phi), np.eye(1, whole + 1 + int(fraction > 0.0))[0])
    return num, den, phi


def delayed_plant(delay: float, gamma: float = 0.0, delta: float = 0.0
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pulse transfer function ``chi(z) / u(z) = num(z) / den(z)`` of the delayed plant.

    The force computed at sample ``k`` acts over ``[k + d, k + d + 1)`` on
    ``chi'' + delta chi' + gamma chi = F`` (Fig. 2), exactly (modified z-transform, see
    the module docstring).  For integer ``d`` this is the ZOH equivalent times ``z^-d``.

    Parameters
    ----------
    delay : float
        Delay factor ``d = t_d / T`` (sampling periods); >= 0, any real value (a
        fractional part within 1e-12 of 0 or 1 counts as integer, as in
        :func:`.response.split_delay`).
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.

    Returns
    -------
    num, den : ndarray
        Coefficients, highest power first (the ``scipy.signal`` convention, ``dt = 1``).
    """
    num, den, _ = _delayed_plant(delay, gamma, delta)
    return num, den


def loop_polynomials(delay: float, gamma: float = 0.0, delta: float = 0.0) -> LoopPolynomials:
    """Return the characteristic polynomial of the loop, linear in ``alpha`` and ``beta``.

    Parameters are those of :func:`delayed_plant`.
    """
    num, den, phi = _delayed_plant(delay, gamma, delta)
    a = np.polymul(den, [1.0, 0.0])

    def padded(poly: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate([np.zeros(len(a) - len(poly)), poly])

    return LoopPolynomials(a=a, b1=padded(np.polymul(num, [1.0, 0.0])),
                           b2=padded(np.polymul(num, [1.0, -1.0])), num=num, den=den,
                           plant_poles=np.linalg.eigvals(phi).astype(complex))


def closed_loop_poles(alpha: ArrayLike, beta: ArrayLike, delay: float, gamma: float = 0.0,
                      delta: float = 0.0) -> NDArray[np.complex128]:
    """Closed-loop poles of the loop of Fig. 2 (roots of ``P(z)``, eigenvalues of its companion).

    Parameters
    ----------
    alpha, beta : array_like
        Normalized virtual stiffness and damping (Table I); broadcast together.
    delay, gamma, delta : float
        Delay factor ``d`` and normalized physical stiffness and damping.

    Returns
    -------
    ndarray, complex, shape ``broadcast(alpha, beta).shape + (n + 3 + [f > 0],)``
        The poles in the z-plane (z per sampling period ``T``).
    """
    coefficients = loop_polynomials(delay, gamma, delta).coefficients(alpha, beta)
    return np.linalg.eigvals(companion(coefficients))


def _schur_cohn(coefficients: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether every root of each polynomial (last axis) lies strictly inside ``|z| = 1``.

    Schur-Cohn-Jury recursion: ``p`` is stable iff ``|p_K / p_0| < 1`` and the
    degree-reduced ``(p - (p_K / p_0) reversed(p)) / z`` is stable.  ``O(K^2)`` array
    operations, far cheaper than one eigenvalue problem per grid point.
    """
    stable = np.ones(coefficients.shape[:-1], dtype=bool)
    with np.errstate(divide='ignore', invalid='ignore'):
        for degree in range(coefficients.shape[-1] - 1, 0, -1):
            reflection = coefficients[..., degree] / coefficients[..., 0]
            stable &= np.abs(reflection) < 1.0
            coefficients = (coefficients[..., :degree]
                            - reflection[..., None] * coefficients[..., degree:0:-1])
    return stable


def is_stable(alpha: ArrayLike, beta: ArrayLike, delay: float, gamma: float = 0.0,
              delta: float = 0.0) -> NDArray[np.bool_]:
    """Whether all closed-loop poles lie strictly inside the unit circle.

    Vectorized: Jury's condition ``P(1) > 0``, which reads ``alpha > -gamma`` because
    ``P(1) = num(1) (alpha + gamma)`` (static gain ``1 / gamma``), is applied exactly,
    the rest by the Schur-Cohn-Jury recursion on the coefficients of ``P``.  Agrees with
    ``abs(closed_loop_poles(...)).max(-1) < 1`` except on the curved part of the
    boundary itself, where rounding decides.

    Parameters
    ----------
    alpha, beta : array_like
        Normalized virtual stiffness and damping (Table I); broadcast together.
    delay, gamma, delta : float
        Delay factor ``d`` and normalized physical stiffness and damping.

    Returns
    -------
    ndarray of bool, shape ``broadcast(alpha, beta).shape``
    """
    coefficients = loop_polynomials(delay, gamma, delta).coefficients(alpha, beta)
    return (np.asarray(alpha) > -gamma) & _schur_cohn(coefficients)


def _curve(polynomials: LoopPolynomials, omega: NDArray[np.float64]
           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """D-decomposition: the gains that put a closed-loop pole at ``exp(j omega)``."""
    z = np.exp(1j * omega)
    # P(z) = 0  <=>  alpha z + beta (z - 1) = (alpha + beta) z - beta = -a(z) / num(z).
    ratio = -polynomials.a_at(z) / np.polyval(polynomials.num, z)
    total = ratio.imag / np.sin(omega)
    beta = total * np.cos(omega) - ratio.real
    return total - beta, beta


def d_decomposition(omega: ArrayLike, delay: float, gamma: float = 0.0, delta: float = 0.0
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gains ``(alpha(omega), beta(omega))`` that place a closed-loop pole at ``exp(j omega)``.

    On ``z = exp(j omega)`` the characteristic equation ``P(z) = 0`` is the real 2 x 2
    linear system ``Re/Im[(alpha + beta) z - beta] = Re/Im[-a(z) / num(z)]``, with
    determinant ``sin(omega)``: one point for every ``0 < omega < pi``.

    Parameters
    ----------
    omega : array_like
        Pole frequency in rad per sampling period, in ``(0, pi)``.
    delay, gamma, delta : float
        Delay factor ``d`` and normalized physical stiffness and damping.

    Returns
    -------
    alpha, beta : ndarray, shape of ``omega``
    """
    omega = np.asarray(omega, dtype=float)
    if np.any(~((omega > 0.0) & (omega < np.pi))):
        raise ValueError('omega must lie in (0, pi)')
    return _curve(loop_polynomials(delay, gamma, delta), omega)


def _start_beta(polynomials: LoopPolynomials) -> float:
    """``beta`` at the start (``omega -> 0``) of the D-decomposition curve.

    With ``R(z) = -a(z) / num(z)`` (real on the real axis) the curve tends to
    ``alpha = R(1)``, ``beta = R'(1) - R(1)``; ``R(1) = -gamma`` (static gain
    ``1 / gamma``), so it starts on the line of ``z = 1``.
    """
    a, num = polynomials.a_at(np.array(1.0 + 0j)).real, np.polyval(polynomials.num, 1.0)
    slope = (np.polyval(np.polyder(polynomials.a), 1.0) * num
             - a * np.polyval(np.polyder(polynomials.num), 1.0)) / num ** 2
    return float(a / num - slope)


def _refined_maximum(values_at: Callable[[float], float], omega: NDArray[np.float64],
                     values: NDArray[np.float64]) -> tuple[float, float]:
    """Refine the sampled maximum of ``values_at`` over ``omega``; return ``(omega*, max)``."""
    index = int(np.argmax(values))
    if index in (0, len(omega) - 1):
        return float(omega[index]), float(values[index])
    result = minimize_scalar(lambda w: -values_at(w), method='bounded',
                             bounds=(omega[index - 1], omega[index + 1]),
                             options={'xatol': 1e-13})
    return float(result.x), float(-result.fun)


def stability_region(delay: float, gamma: float = 0.0, delta: float = 0.0,
                     n_points: int = 512) -> StabilityRegion:
    """Boundary curve, ``alpha_max`` and bounding box of the stable region (Figs. 3 and 4).

    D-decomposition (module docstring): the curve ``(alpha(w), beta(w))`` leaves the
    line ``alpha = -gamma`` (pole at ``z = 1``) at ``w -> 0`` into ``alpha > -gamma``
    and bounds the stable region until its first return to that line at ``w_c``; the
    region is closed along the line.  ``w_c``, the rightmost point and the extremes of
    ``beta`` are refined by root finding and bounded minimization.

    Parameters
    ----------
    delay : float
        Delay factor ``d`` (sampling periods); >= 0, any real value.
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.
    n_points : int
        Number of points on :attr:`StabilityRegion.boundary` (>= 8), spaced about
        equally in arc length.

    Returns
    -------
    StabilityRegion

    Raises
    ------
    ValueError
        For impossible parameters, or if the line of ``z = -1``
        (``alpha + 2 beta = a(-1) / num(-1)``) cuts the region so constructed, a shape
        this construction does not cover (it does not occur for the realistic ranges
        of eq. (3)).
    """
    if n_points < 8:
        raise ValueError(f'n_points must be >= 8, got {n_points!r}')
    polynomials = loop_polynomials(delay, gamma, delta)
    alpha_min = 0.0 - float(gamma)  # the alpha_min of z = 1 (0.0, not -0.0, for gamma = 0)
    omega = np.linspace(0.0, np.pi, _SEARCH_POINTS + 1)[1:-1]
    alpha, beta = _curve(polynomials, omega)
    returns = np.flatnonzero((alpha[:-1] > alpha_min) & (alpha[1:] <= alpha_min))
    if len(returns) == 0:
        raise ValueError(f'no bounded stable region for d={delay}, gamma={gamma}, '
                         f'delta={delta}')
    last = returns[0]
    omega_c = brentq(lambda w: _curve(polynomials, w)[0] - alpha_min, omega[last],
                     omega[last + 1], xtol=1e-15)
    start_beta = _start_beta(polynomials)
    end_beta = float(_curve(polynomials, omega_c)[1])

    dense = np.concatenate([[0.0], omega[: last + 1], [omega_c]])
    dense_alpha = np.concatenate([[alpha_min], alpha[: last + 1], [alpha_min]])
    dense_beta = np.concatenate([[start_beta], beta[: last + 1], [end_beta]])
    num_at_minus_one = np.polyval(polynomials.num, -1.0)
    if num_at_minus_one != 0.0:
        # Pole at z = -1: the alpha_min alpha + 2 beta = level.
        level = np.polyval(polynomials.a, -1.0) / num_at_minus_one
        side = np.sign(dense_alpha + 2.0 * dense_beta - level)
        if np.any(side != side[0]):
            raise ValueError(f'the z = -1 boundary cuts the stable region for d={delay}, '
                             f'gamma={gamma}, delta={delta}; not supported')

    def alpha_at(w: float) -> float:
        return float(_curve(polynomials, w)[0])

    def beta_at(w: float) -> float:
        return float(_curve(polynomials, w)[1])

    omega_star, alpha_max = _refined_maximum(alpha_at, dense, dense_alpha)
    beta_max = _refined_maximum(beta_at, dense, dense_beta)[1]
    beta_min = -_refined_maximum(lambda w: -beta_at(w), dense, -dense_beta)[1]

    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(dense_alpha),
                                                    np.diff(dense_beta)))])
    inner = np.interp(np.linspace(0.0, arc[-1], n_points - 1)[1:-1], arc, dense)
    curve_alpha, curve_beta = _curve(polynomials, inner)
    boundary = np.column_stack([
        np.concatenate([[alpha_min], curve_alpha, [alpha_min, alpha_min]]),
        np.concatenate([[start_beta], curve_beta, [end_beta, start_beta]]),
    ])
    return StabilityRegion(delay=float(delay), gamma=float(gamma), delta=float(delta),
                           boundary=boundary, alpha_max=alpha_max,
                           beta_at_alpha_max=beta_at(omega_star),
                           bounding_box=(alpha_min, alpha_max, beta_min, beta_max))
