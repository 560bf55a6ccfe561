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
straight lines (``alpha = -gamma`` and ``alpha + 2 beta = a(-1) / num(-1)``).  The
pieces of these curves along which all other poles are stable bound the stable
regions; joined at their corners they give the boundary of the region around small
positive gains (Fig. 3) as a curve, not a pixel mask.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .plant import free_response
from .response import split_delay

__all__ = [
    'LoopPolynomials', 'StabilityRegion', 'closed_loop_poles', 'd_decomposition',
    'delayed_plant', 'is_stable', 'loop_polynomials', 'stability_region',
]

#: Frequencies (rad per sampling period) sampled on (0, pi) to locate the boundary's
#: pieces before they are refined by root finding.
_SEARCH_POINTS = 4096
#: Rounds and points per round of the multisection that refines a corner of the boundary
#: (the bracket shrinks by 31^7: far below 1e-12 of a search step).
_SECTION_ROUNDS = 7
_SECTION_POINTS = 32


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
        """Return the coefficients of ``P``, shape ``broadcast(alpha, beta).shape + (len(a),)``.

        Parameters
        ----------
        alpha, beta : array_like
            Normalized virtual stiffness ``K T^2 / m`` and damping ``B T / m`` (Table I);
            broadcast together.

        Returns
        -------
        ndarray
            Coefficients of ``P(z)``, highest power first.
        """
        alpha = np.asarray(alpha, dtype=float)[..., None]
        beta = np.asarray(beta, dtype=float)[..., None]
        return self.a + alpha * self.b1 + beta * self.b2

    def a_at(self, z: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """Evaluate ``a(z)`` in factored form (accurate next to the plant poles at ``z = 1``).

        Parameters
        ----------
        z : ndarray, complex
            Points of the z-plane.

        Returns
        -------
        ndarray, complex
            ``a(z)``, the shape of ``z``.
        """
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
    hold = free_response([fraction, 1.0 - fraction], gamma=gamma, delta=delta)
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


def delayed_plant(delay: float, *, gamma: float = 0.0, delta: float = 0.0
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


def loop_polynomials(delay: float, *, gamma: float = 0.0, delta: float = 0.0
                     ) -> LoopPolynomials:
    """Return the characteristic polynomial of the loop, linear in ``alpha`` and ``beta``.

    Parameters are those of :func:`delayed_plant`.

    Returns
    -------
    LoopPolynomials
        ``a``, ``b1``, ``b2`` of ``P(z) = a + alpha b1 + beta b2``, the plant's ``num``,
        ``den`` and poles.
    """
    num, den, phi = _delayed_plant(delay, gamma, delta)
    a = np.polymul(den, [1.0, 0.0])

    def padded(poly: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate([np.zeros(len(a) - len(poly)), poly])

    return LoopPolynomials(a=a, b1=padded(np.polymul(num, [1.0, 0.0])),
                           b2=padded(np.polymul(num, [1.0, -1.0])), num=num, den=den,
                           plant_poles=np.linalg.eigvals(phi).astype(complex))


def closed_loop_poles(alpha: ArrayLike, beta: ArrayLike, delay: float, *,
                      gamma: float = 0.0, delta: float = 0.0) -> NDArray[np.complex128]:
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
    from scipy.linalg import companion  # here: see _crossings

    coefficients = loop_polynomials(delay, gamma=gamma, delta=delta).coefficients(alpha, beta)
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


def is_stable(alpha: ArrayLike, beta: ArrayLike, delay: float, *, gamma: float = 0.0,
              delta: float = 0.0) -> NDArray[np.bool_]:
    """Whether all closed-loop poles lie strictly inside the unit circle.

    Vectorized: Jury's condition ``P(1) > 0``, which reads ``alpha > -gamma`` because
    ``P(1) = num(1) (alpha + gamma)`` (static gain ``1 / gamma``), is applied exactly,
    the rest by the Schur-Cohn-Jury recursion on the coefficients of ``P``.  Agrees with
    ``abs(closed_loop_poles(...)).max(-1) < 1`` except on the curved part of the
    boundary itself, where rounding decides.  Parameters as in :func:`closed_loop_poles`.

    Returns
    -------
    ndarray of bool, shape ``broadcast(alpha, beta).shape``
    """
    coefficients = loop_polynomials(delay, gamma=gamma, delta=delta).coefficients(alpha, beta)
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


def d_decomposition(omega: ArrayLike, delay: float, *, gamma: float = 0.0, delta: float = 0.0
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
    return _curve(loop_polynomials(delay, gamma=gamma, delta=delta), omega)


def _limit(polynomials: LoopPolynomials, z0: float) -> tuple[float, float]:
    """End point of the D-decomposition curve at ``omega -> 0`` (``z0 = 1``) or ``pi`` (-1).

    With ``R(z) = -a(z) / num(z)`` (real on the real axis) and ``s = alpha + beta``:
    ``s -> R'(z0)``, ``beta -> z0 R'(z0) - R(z0)``.  At ``z0 = 1``, ``R(1) = -gamma``
    (static gain ``1 / gamma``): the curve starts on the line of ``z = 1``; at
    ``z0 = -1`` it ends on the line of ``z = -1``.
    """
    a, num = polynomials.a_at(np.array(z0 + 0j)).real, np.polyval(polynomials.num, z0)
    slope = (a * np.polyval(np.polyder(polynomials.num), z0)
             - np.polyval(np.polyder(polynomials.a), z0) * num) / num ** 2
    ratio = -a / num
    beta = z0 * slope - ratio
    return float(slope - beta), float(beta)


def _deflate(coefficients: NDArray[np.float64], divisor: NDArray[np.float64]
             ) -> NDArray[np.float64]:
    """Quotient of polynomials (last axis) by monic divisors (last axis), batched.

    Synthetic division ``q_i = c_i - sum_j d_j q_{i-j}``; the remainder is dropped (it
    vanishes up to rounding where this is used: the divisor's roots are roots of ``c``).
    """
    order = divisor.shape[-1] - 1
    quotient = np.zeros(np.broadcast_shapes(coefficients.shape[:-1], divisor.shape[:-1])
                        + (coefficients.shape[-1] - order,))
    for i in range(quotient.shape[-1]):
        quotient[..., i] = coefficients[..., i] - sum(
            divisor[..., j] * quotient[..., i - j] for j in range(1, min(i, order) + 1))
    return quotient


def _borders_stability(polynomials: LoopPolynomials, alpha: ArrayLike, beta: ArrayLike,
                       divisor: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether all poles but the divisor's roots (on the unit circle) lie strictly inside.

    A point of the D-decomposition curve or of a real-root line is on the boundary of a
    stable region exactly when this holds (a pole pair or a real pole is on the circle,
    all the others are stable).
    """
    return _schur_cohn(_deflate(polynomials.coefficients(alpha, beta), divisor))


def _on_curve_boundary(polynomials: LoopPolynomials, omega: NDArray[np.float64]
                       ) -> NDArray[np.bool_]:
    """:func:`_borders_stability` for the curve points ``(alpha(omega), beta(omega))``."""
    alpha, beta = _curve(polynomials, omega)
    pair = np.stack([np.ones_like(omega), -2.0 * np.cos(omega), np.ones_like(omega)], axis=-1)
    return _borders_stability(polynomials, alpha, beta, pair)


def _transition(flags_at: Callable[[NDArray[np.float64]], NDArray[np.bool_]], low: float,
                high: float) -> float:
    """Locate where ``flags_at`` changes between ``low`` and ``high`` (multisection)."""
    for _ in range(_SECTION_ROUNDS):
        grid = np.linspace(low, high, _SECTION_POINTS)
        flags = flags_at(grid)
        change = int(np.argmax(flags != flags[0]))
        low, high = grid[change - 1], grid[change]
    return 0.5 * (low + high)


@dataclass(frozen=True)
class _Piece:
    """A piece of the boundary: points, and their frequencies if on the curve."""

    points: NDArray[np.float64]
    omega: NDArray[np.float64] | None = None

    def flipped(self) -> '_Piece':
        """Return the piece traversed the other way (a copy)."""
        return _Piece(self.points[::-1].copy(),
                      None if self.omega is None else self.omega[::-1].copy())


def _curve_pieces(polynomials: LoopPolynomials, omega: NDArray[np.float64],
                  alpha: NDArray[np.float64], beta: NDArray[np.float64]) -> list[_Piece]:
    """Maximal arcs of the curve on the boundary, ends refined to the corners."""
    flags = _on_curve_boundary(polynomials, omega)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(int), [0]])))
    pieces = []
    for first, stop in zip(edges[::2], edges[1::2], strict=True):
        ends = []
        for inner, outer, z0 in ((first, first - 1, 1.0), (stop - 1, stop, -1.0)):
            if 0 <= outer < len(omega):
                w = _transition(lambda w: _on_curve_boundary(polynomials, w), omega[outer],
                                omega[inner])
                ends.append((w, *_curve(polynomials, np.array(w))))
            elif np.polyval(polynomials.num, z0) == 0.0:
                raise ValueError('unbounded stable region')
            else:
                ends.append((float(np.arccos(z0)), *_limit(polynomials, z0)))
        (w0, a0, b0), (w1, a1, b1) = ends
        pieces.append(_Piece(
            np.column_stack([np.r_[a0, alpha[first:stop], a1], np.r_[b0, beta[first:stop], b1]]),
            np.r_[w0, omega[first:stop], w1]))
    return pieces


def _line_pieces(polynomials: LoopPolynomials, root: float, line: Callable,
                 breaks: list[float]) -> list[_Piece]:
    """Segments of a real-root line (``line(t) -> (alpha, beta)``) on the boundary.

    ``breaks`` are the parameters where the curve (or the other line) meets the line;
    between two of them the line is on the boundary or not as a whole.
    """
    breaks = np.unique(breaks)
    if len(breaks) == 0:
        return []
    span = 1.0 + np.abs(breaks).max()
    probes = np.concatenate([[breaks[0] - span], 0.5 * (breaks[1:] + breaks[:-1]),
                             [breaks[-1] + span]])
    flags = _borders_stability(polynomials, *line(probes), np.array([1.0, -root]))
    if flags[0] or flags[-1]:
        raise ValueError('unbounded stable region')
    return [_Piece(np.column_stack(line(np.array([low, high]))))
            for low, high, flag in zip(breaks[:-1], breaks[1:], flags[1:-1], strict=True)
            if flag]


def _crossings(distance: NDArray[np.float64], distance_at: Callable[[float], float],
               omega: NDArray[np.float64]) -> list[float]:
    """Frequencies where the curve crosses a line (roots of its signed distance)."""
    from scipy.optimize import brentq  # here: the 1 kHz nodes import this module, not it

    roots = []
    changes = (((distance[:-1] > 0.0) & (distance[1:] <= 0.0))
               | ((distance[:-1] < 0.0) & (distance[1:] >= 0.0)))
    for i in np.flatnonzero(changes):
        low, high = omega[i], omega[i + 1]
        at_low, at_high = distance_at(low), distance_at(high)
        if at_low * at_high < 0.0:
            w = brentq(distance_at, low, high, xtol=1e-15)
        else:  # a root on (or rounded onto) a search point
            w = low if abs(at_low) < abs(at_high) else high
        if abs(distance_at(w)) < 1e-9 * (1.0 + abs(distance[i]) + abs(distance[i + 1])):
            roots.append(w)  # a sign change through a pole of the curve is no crossing
    return roots


def _join(before: _Piece, after: _Piece) -> None:
    """Make two pieces share their corner: a line's exact end wins over the curve's."""
    if before.omega is None:
        after.points[0] = before.points[-1]
    elif after.omega is None:
        before.points[-1] = after.points[0]
    else:
        before.points[-1] = after.points[0] = 0.5 * (before.points[-1] + after.points[0])


def _chain(pieces: list[_Piece], tolerance: float) -> list[list[_Piece]]:
    """Join pieces whose ends meet into closed loops."""
    unused = list(pieces)
    loops = []
    while unused:
        loop = [unused.pop(0)]
        while np.hypot(*(loop[-1].points[-1] - loop[0].points[0])) > tolerance:
            gaps = [(np.hypot(*(loop[-1].points[-1] - piece.points[end])), k, end)
                    for k, piece in enumerate(unused) for end in (0, -1)]
            if not gaps or min(gaps)[0] > tolerance:
                raise ValueError('the stability boundary does not close')
            _, k, end = min(gaps)
            piece = unused.pop(k)
            loop.append(piece if end == 0 else piece.flipped())
            _join(loop[-2], loop[-1])
        _join(loop[-1], loop[0])
        loops.append(loop)
    return loops


def _winding(points: NDArray[np.float64]) -> float:
    """Winding number of a closed polygon around the origin (fractional on a corner)."""
    z = points[:, 0] + 1j * points[:, 1]
    z = z[z != 0.0]
    return float(np.abs(np.sum(np.angle(np.roll(z, -1) / z))) / (2.0 * np.pi))


def _refined_maximum(values_at: Callable[[float], float], omega: NDArray[np.float64],
                     values: NDArray[np.float64]) -> tuple[float, float]:
    """Refine the sampled maximum of ``values_at`` over ``omega``; return ``(omega*, max)``."""
    from scipy.optimize import minimize_scalar  # here: see _crossings

    index = int(np.argmax(values))
    if index in (0, len(omega) - 1):
        return float(omega[index]), float(values[index])
    low, high = sorted((omega[index - 1], omega[index + 1]))
    result = minimize_scalar(lambda w: -values_at(w), method='bounded', bounds=(low, high),
                             options={'xatol': 1e-13})
    return float(result.x), float(-result.fun)


def _resampled(polynomials: LoopPolynomials, piece: _Piece, count: int) -> NDArray[np.float64]:
    """``count`` points of a piece, about equally spaced in arc length, ends kept."""
    if piece.omega is None or count <= 2:
        return piece.points[[0, -1]]
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(piece.points, axis=0).T))])
    inner = np.interp(np.linspace(0.0, arc[-1], count)[1:-1], arc, piece.omega)
    return np.vstack([piece.points[:1], np.column_stack(_curve(polynomials, inner)),
                      piece.points[-1:]])


def _curve_point(polynomials: LoopPolynomials, omega: float) -> tuple[float, float]:
    """``(alpha, beta)`` of the D-decomposition curve at one frequency, as floats."""
    alpha, beta = _curve(polynomials, np.array(omega))
    return float(alpha), float(beta)


def _boundary_loops(polynomials: LoopPolynomials, gamma: float) -> list[list[_Piece]]:
    """Boundary pieces of all stable regions, joined into closed loops."""
    line = 0.0 - float(gamma)  # the line of z = 1 (0.0, not -0.0, for gamma = 0)
    omega = np.linspace(0.0, np.pi, _SEARCH_POINTS + 1)[1:-1]
    alpha, beta = _curve(polynomials, omega)

    one_crossings = _crossings(alpha - line,
                               lambda w: _curve_point(polynomials, w)[0] - line, omega)
    one_breaks = [_limit(polynomials, 1.0)[1]] + [_curve_point(polynomials, w)[1]
                                                  for w in one_crossings]
    num_at_minus_one = np.polyval(polynomials.num, -1.0)
    pieces = []
    crossings = list(one_crossings)
    if num_at_minus_one != 0.0:
        level = np.polyval(polynomials.a, -1.0) / num_at_minus_one  # alpha + 2 beta on z = -1

        def minus_distance(w: float) -> float:
            curve_alpha, curve_beta = _curve_point(polynomials, w)
            return curve_alpha + 2.0 * curve_beta - level

        minus_crossings = _crossings(alpha + 2.0 * beta - level, minus_distance, omega)
        crossings += minus_crossings
        one_breaks.append(0.5 * (level - line))
        pieces += _line_pieces(polynomials, -1.0, lambda t: (t, 0.5 * (level - t)),
                               [line, _limit(polynomials, -1.0)[0]]
                               + [_curve_point(polynomials, w)[0] for w in minus_crossings])
    pieces += _line_pieces(polynomials, 1.0, lambda t: (np.full_like(t, line), t),
                           one_breaks)
    # Arcs of the curve that end on a line can be shorter than a search step: sample
    # both sides of every crossing too.
    step = omega[1] - omega[0]
    near = np.concatenate([np.asarray(crossings) + offset * step for offset in (-1e-6, 1e-6)])
    omega = np.union1d(omega, near[(near > 0.0) & (near < np.pi)])
    alpha, beta = _curve(polynomials, omega)
    pieces += _curve_pieces(polynomials, omega, alpha, beta)
    if not pieces:
        raise ValueError('no bounded stable region')
    extent = np.vstack([piece.points for piece in pieces])
    tolerance = 1e-7 * (1.0 + np.ptp(extent, axis=0).max())
    return _chain(pieces, tolerance)


def stability_region(delay: float, *, gamma: float = 0.0, delta: float = 0.0,
                     n_points: int = 512) -> StabilityRegion:
    """Boundary curve, ``alpha_max`` and bounding box of the stable region (Figs. 3 and 4).

    D-decomposition (module docstring).  The candidates are the curve
    ``(alpha(w), beta(w))``, ``0 < w < pi`` (a pole pair at ``exp(+-j w)``), the line
    ``alpha = -gamma`` (pole at ``z = 1``) and the line ``alpha + 2 beta = a(-1) /
    num(-1)`` (pole at ``z = -1``, absent where ``num(-1) = 0``).  A candidate point
    bounds a stable region exactly where all its other poles are stable (Schur-Cohn on
    the deflated polynomial); those pieces, with their ends refined to the corners
    (multisection on the curve, root finding on the lines), are joined into closed
    loops, and the loop around the origin, i.e. around small positive gains, is the
    region.  The rightmost point and the extremes of ``beta`` are refined by bounded
    minimization along the curve.

    Parameters
    ----------
    delay : float
        Delay factor ``d`` (sampling periods); >= 0, any real value.
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.
    n_points : int
        About the number of points on :attr:`StabilityRegion.boundary` (>= 8),
        spaced about equally in arc length along the curve.

    Returns
    -------
    StabilityRegion

    Raises
    ------
    ValueError
        For impossible parameters, or if no bounded stable region is found.
    """
    if n_points < 8:
        raise ValueError(f'n_points must be >= 8, got {n_points!r}')
    polynomials = loop_polynomials(delay, gamma=gamma, delta=delta)
    try:
        loops = _boundary_loops(polynomials, gamma)
    except ValueError as error:
        raise ValueError(f'{error} (d={delay:g}, gamma={gamma:g}, delta={delta:g})') from None
    region = max(loops, key=lambda loop: _winding(np.vstack([p.points for p in loop])))
    alpha_max, beta_at_alpha_max, box = _extremes(polynomials, region)
    return StabilityRegion(delay=float(delay), gamma=float(gamma), delta=float(delta),
                           boundary=_boundary_points(polynomials, region, n_points),
                           alpha_max=alpha_max, beta_at_alpha_max=beta_at_alpha_max,
                           bounding_box=box)


def _extreme(polynomials: LoopPolynomials, region: list[_Piece], column: int, sign: float
             ) -> tuple[float, float]:
    """Return ``(sign * extreme value, omega or nan)`` of a gain over the region's pieces.

    ``column`` 0 is ``alpha``, 1 is ``beta``; ``sign`` +1 finds the maximum, -1 the
    minimum.  Along a curve piece the sampled extreme is refined by bounded
    minimization; on a line piece it is at a corner (``omega`` nan).
    """
    def values_at(w: float) -> float:
        return _curve_point(polynomials, w)[column]

    best = (-np.inf, np.nan)
    for piece in region:
        values = sign * piece.points[:, column]
        if piece.omega is None:
            best = max(best, (float(values.max()), np.nan))
        else:
            w, value = _refined_maximum(lambda w: sign * values_at(w), piece.omega, values)
            best = max(best, (value, w))
    return best


def _extremes(polynomials: LoopPolynomials, region: list[_Piece]
              ) -> tuple[float, float, tuple[float, float, float, float]]:
    """Return ``alpha_max``, ``beta`` there and the bounding box of the region (Fig. 4)."""
    alpha_max, omega_star = _extreme(polynomials, region, 0, 1.0)
    alpha_min = -_extreme(polynomials, region, 0, -1.0)[0] + 0.0
    beta_max = _extreme(polynomials, region, 1, 1.0)[0]
    beta_min = -_extreme(polynomials, region, 1, -1.0)[0]
    if np.isnan(omega_star):  # the rightmost point is a corner on a line
        points = np.vstack([p.points for p in region])
        beta_at_alpha_max = float(points[np.argmax(points[:, 0]), 1])
    else:
        beta_at_alpha_max = _curve_point(polynomials, omega_star)[1]
    return alpha_max, beta_at_alpha_max, (alpha_min, alpha_max, beta_min, beta_max)


def _boundary_points(polynomials: LoopPolynomials, region: list[_Piece], n_points: int
                     ) -> NDArray[np.float64]:
    """Return the closed boundary curve, about ``n_points`` points equally spaced in arc length.

    The points go to the curve pieces in proportion to their length; a line piece
    needs only its two ends.
    """
    lengths = [np.hypot(*np.diff(p.points, axis=0).T).sum() if p.omega is not None else 0.0
               for p in region]
    total = sum(lengths) or 1.0
    boundary = np.vstack([
        _resampled(polynomials, piece, max(2, round(n_points * length / total)))[:-1]
        for piece, length in zip(region, lengths, strict=True)])
    return np.vstack([boundary, boundary[:1]])
