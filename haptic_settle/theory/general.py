"""Theory of the delayed virtual wall on any sampled plant (rigid, flexible, ...).

The loop of Fig. 2 with the plant replaced by an exact discrete model
(:func:`.plants.sampled_plant`), in physical units (SI, the plant's period ``T``)::

    tau_d,k = tau0 - K y_{k-d} - B (y_{k-d} - y_{k-d-1}) / T

held over ``[k, k + 1)``; ``d = n + f`` splits a period into a first part driven by
the older and a second part driven by the newer command (as in :mod:`.stability`; a
flexible plant's inner loop reads ``tau_d`` at its substeps, so there the switch moves to
the next substep, :meth:`.plants.SampledPlant.hold_fraction`).  On the samples
``x_{k+1} = Phi x_k + G_late tau_{k-n} + G_early tau_{k-n-1}`` and the pulse transfer
function ``y/tau = num(z) / den(z)``, ``num = C adj(zI - Phi) (G_late z + G_early)``,
``den = z^(n + [f > 0]) det(zI - Phi)``.  The characteristic polynomial

    P(z) = z den(z) + K z num(z) + (B / T) (z - 1) num(z)

stays linear in ``K`` and ``B`` for every plant, so the D-decomposition of
:mod:`.stability` applies unchanged: this module hands it the polynomials of the plant
(in the normalized gains ``alpha = K T^2 / I``, ``beta = B T / I`` of Table I with the
plant's low-frequency inertia ``I``, so that the rigid plant reproduces
:mod:`.stability` and :mod:`.optimum`).  ``C*`` is exact as in :mod:`.settling`: a
modal bound proves the horizon after which no sample leaves the band, and the samples
before it are scanned backwards.
"""

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import settling, stability
from .normalization import Record, validate_threshold
from .plants import Plant, sampled_plant, SampledPlant
from .response import split_delay

__all__ = [
    'DelayedLoop', 'LoopOptimum', 'Region', 'closed_loop_matrix', 'loop_poles',
    'loop_cost_map', 'delayed_loop', 'discrete_cost', 'discrete_costs', 'loop_optimum',
    'loop_is_stable', 'sampled_response', 'step_samples', 'loop_stability_region',
]

Array = NDArray[np.float64]

#: Checks of the fitted modal expansion beyond the fitted periods (as :mod:`.settling`).
_CHECKS = 2
#: Relative safety margin of the horizon bound against rounding.
_MARGIN = 1e-9
#: First backward scan window (periods, doubling) and its maximum.
_WINDOW = 16
_MAX_WINDOW = 2 ** 16
#: Periods of a window evaluated from one ``exp`` of the poles by multiplication.
_SEGMENT = 16
#: Complex numbers per block of a modal window evaluation (memory bound).
_BLOCK = 2 ** 22
#: Longest horizon scanned with the recursion where the modal form does not fit.
_DIRECT_LIMIT = 2 ** 16
#: Matrix entries per chunk of points (memory bound).
_CHUNK = 2 ** 21
#: Grid of the optimum search (the paper's 251, footnote 1) and its nested coarse grids.
_RESOLUTION = 251
_COARSE = (11, 51)
#: Refinement of the discrete optimum: costs above the best whose cells are surveyed, and
#: points per axis and half width (cells) of the survey; then rounds, points per axis
#: and seeds per round of the local grids (the optimal islands are small).
_SLACK = 1.0
_SURVEY = 17
_SURVEY_SPAN = 2.0
_ROUNDS = 3
_LOCAL = 21
_SEEDS = 8


@dataclass(frozen=True)
class DelayedLoop:
    """The sampled plant with the loop delay: every matrix of the loop but the gains.

    Attributes
    ----------
    plant : SampledPlant
    delay : float
        Delay ``d`` (periods) asked for; ``effective_delay`` is where the command acts
        (differs only for a fractional delay on a plant with an inner loop).
    whole, early : int, bool
        ``n`` and ``[f > 0]`` of the module docstring.
    g_late, g_early : ndarray
        Input vectors of the newer and the older command (``g_early = 0`` if not early).
    inertia : float
        The plant's low-frequency inertia (kg m^2), the scale of ``alpha``, ``beta``.
    polynomials : stability.LoopPolynomials
        ``P = a + alpha b1 + beta b2`` in the normalized gains.
    """

    plant: SampledPlant
    delay: float
    effective_delay: float
    whole: int
    early: bool
    g_late: Array
    g_early: Array
    inertia: float
    polynomials: stability.LoopPolynomials

    @property
    def period(self) -> float:
        """Sampling period ``T``, s."""
        return self.plant.period

    def normalized(self, stiffness: ArrayLike, damping: ArrayLike) -> tuple[Array, Array]:
        """Return ``(alpha, beta)`` for ``K`` (Nm/rad) and ``B`` (Nms/rad) (Table I)."""
        t, i = self.period, self.inertia
        return (np.asarray(stiffness, dtype=float) * t * t / i,
                np.asarray(damping, dtype=float) * t / i)

    def physical(self, alpha: ArrayLike, beta: ArrayLike) -> tuple[Array, Array]:
        """Return ``(K, B)`` for normalized gains (inverse of :meth:`normalized`)."""
        t, i = self.period, self.inertia
        return (np.asarray(alpha, dtype=float) * i / (t * t),
                np.asarray(beta, dtype=float) * i / t)

    def final_value(self, stiffness: ArrayLike, tau0: float = 1.0) -> Array:
        """Return the final position (rad), ``tau0 num(1) / (den(1) + K num(1))`` (stable loop)."""
        polys = self.polynomials
        alpha, _ = self.normalized(stiffness, 0.0)
        den_one = polys.a_at(np.array(1.0 + 0j)).real  # factored: exact 0 at an integrator
        num_one = np.polyval(polys.num, 1.0)
        with np.errstate(divide='ignore'):
            gain = tau0 * self.period ** 2 / self.inertia
            return gain * num_one / (den_one + alpha * num_one)


def _plant_poles(phi: Array) -> NDArray[np.complex128]:
    """Eigenvalues of ``Phi``; leading exact integrators (column ``e_0``) deflated exactly."""
    poles = []
    while phi.shape[0] and np.array_equal(phi[:, 0], np.eye(phi.shape[0])[0]):
        poles.append(1.0 + 0j)
        phi = phi[1:, 1:]
    return np.concatenate([np.array(poles, dtype=complex),
                           np.linalg.eigvals(phi).astype(complex)])


def _numerator(phi: Array, charpoly: Array, g: Array) -> Array:
    """``C adj(zI - Phi) g`` for ``C = e_0``: Markov parameters convolved with ``det``."""
    size = phi.shape[0]
    markov, power = [], g.copy()
    for _ in range(size):
        markov.append(power[0])
        power = phi @ power
    return np.array([sum(charpoly[j] * markov[k - j] for j in range(k + 1))
                     for k in range(size)])


def _split(plant: SampledPlant, delay: float) -> tuple[int, float, float]:
    """Return ``(n, f, effective delay)`` of ``d = n + f`` on the plant's switching grid.

    With an inner loop the command acts from the next substep on: ``f`` is kept as
    given (:meth:`.plants.SampledPlant.hold_fraction` rounds it), but becomes 0 or moves
    ``n`` up when it rounds to a whole period.
    """
    whole, fraction = split_delay(delay)
    if plant.substeps == 1 or not fraction:
        return whole, fraction, whole + fraction
    early = plant.early_substeps(fraction)
    if early == plant.substeps:
        return whole + 1, 0.0, whole + 1.0
    return whole, fraction if early else 0.0, whole + early / plant.substeps


def delayed_loop(plant: Plant | SampledPlant, delay: float, period: float | None = None
                 ) -> DelayedLoop:
    """Build the loop of ``plant`` (a plant and ``period``, or a sampled plant) at delay ``d``.

    Parameters
    ----------
    plant : RigidPlant, FlexiblePlant or SampledPlant
    delay : float
        Loop delay ``d = t_d / T`` in periods; >= 0, any real value.
    period : float, optional
        Sampling period ``T`` (s); required unless ``plant`` is already sampled.
    """
    if not isinstance(plant, SampledPlant):
        if period is None:
            raise ValueError('give the sampling period of the plant')
        plant = sampled_plant(plant, period)
    whole, fraction, effective = _split(plant, delay)
    size = plant.phi.shape[0]
    if fraction:
        phi_early, gamma_early = plant.hold_fraction(fraction)
        phi_late, g_late = plant.hold_after(fraction)
        g_early = phi_late @ gamma_early
    else:
        g_late, g_early = plant.gamma, np.zeros(size)
    poles = _plant_poles(plant.phi)
    charpoly = np.poly(poles).real
    num = _numerator(plant.phi, charpoly, g_late)
    if fraction:
        num = np.polyadd(np.polymul(num, [1.0, 0.0]), _numerator(plant.phi, charpoly, g_early))
    inertia = plant.plant.low_frequency_inertia
    num = num * inertia / plant.period ** 2  # alpha multiplies it: K = alpha I / T^2
    den = np.polymul(charpoly, np.eye(1, whole + 1 + int(bool(fraction)))[0])
    a = np.polymul(den, [1.0, 0.0])

    def padded(poly: Array) -> Array:
        return np.concatenate([np.zeros(len(a) - len(poly)), poly])

    polynomials = stability.LoopPolynomials(
        a=a, b1=padded(np.polymul(num, [1.0, 0.0])), b2=padded(np.polymul(num, [1.0, -1.0])),
        num=num, den=den, plant_poles=poles)
    return DelayedLoop(plant, float(delay), float(effective), whole, bool(fraction), g_late,
                       g_early, float(inertia), polynomials)


def closed_loop_matrix(loop: DelayedLoop, stiffness: ArrayLike, damping: ArrayLike
                       ) -> tuple[Array, Array]:
    """Return ``(A, b)`` of ``s_{k+1} = A s_k + b tau0``, ``s = [x, y_{k-1}, .., y_{k-L}]``.

    ``A`` has shape ``broadcast(K, B).shape + (dim, dim)``; ``s_0 = 0`` is the joint at
    rest at the set point, ``y_k = s_k[0]``; the eigenvalues of ``A`` are the roots of ``P``.
    """
    stiffness, damping = np.broadcast_arrays(np.asarray(stiffness, dtype=float),
                                             np.asarray(damping, dtype=float))
    phi = loop.plant.phi
    size = phi.shape[0]
    memory = loop.whole + 1 + int(loop.early)
    dim = size + memory
    base, on_k, on_b = np.zeros((dim, dim)), np.zeros((dim, dim)), np.zeros((dim, dim))

    def y_row(lag: int) -> Array:
        return np.eye(dim)[0 if lag == 0 else size + lag - 1]

    base[:size, :size] = phi
    inputs = [(loop.whole, loop.g_late)] + ([(loop.whole + 1, loop.g_early)] if loop.early
                                            else [])
    for lag, g in inputs:
        # tau_{k-lag} = tau0 - K y_{k-lag} - (B / T) (y_{k-lag} - y_{k-lag-1})
        on_k[:size] -= np.outer(g, y_row(lag))
        on_b[:size] -= np.outer(g, y_row(lag) - y_row(lag + 1))
    for lag in range(memory):
        base[size + lag] = y_row(lag)
    gain_b = damping / loop.period
    a = base + stiffness[..., None, None] * on_k + gain_b[..., None, None] * on_b
    b = np.zeros(dim)
    b[:size] = loop.plant.gamma
    return a, np.broadcast_to(b, a.shape[:-1])


def sampled_response(loop: DelayedLoop, stiffness: float, damping: float, steps: int,
                     tau0: float = 1.0) -> Array:
    """Return the samples ``y_0 .. y_{steps-1}`` (rad) of the step ``tau0`` (Nm) from rest."""
    a, b = closed_loop_matrix(loop, stiffness, damping)
    state, samples = np.zeros(a.shape[-1]), np.empty(steps)
    for k in range(steps):
        samples[k] = state[0]
        state = a @ state + b * tau0
    return samples


def loop_poles(loop: DelayedLoop, stiffness: ArrayLike, damping: ArrayLike
               ) -> NDArray[np.complex128]:
    """Closed-loop poles (z-plane), shape ``broadcast(K, B).shape + (dim,)``."""
    return np.linalg.eigvals(closed_loop_matrix(loop, stiffness, damping)[0])


def loop_is_stable(loop: DelayedLoop, stiffness: ArrayLike, damping: ArrayLike
                   ) -> NDArray[np.bool_]:
    """Whether all closed-loop poles lie strictly inside the unit circle (Schur-Cohn on P).

    ``P(1) > 0`` (the pole at ``z = 1``) is applied exactly from the factored ``den``.
    """
    alpha, beta = loop.normalized(stiffness, damping)
    polys = loop.polynomials
    at_one = polys.a_at(np.array(1.0 + 0j)).real + alpha * np.polyval(polys.num, 1.0)
    return (at_one > 0.0) & stability._schur_cohn(polys.coefficients(alpha, beta))


@dataclass(frozen=True)
class Region(Record):
    """Stable region in the ``(K, B)`` plane around small positive gains (SI units).

    ``boundary`` is a closed ``(N, 2)`` curve of ``[K, B]`` points, each with a pole on
    the unit circle; ``K_max`` the largest stable stiffness over all dampings (at
    ``B_at_K_max``), ``B_max`` the largest stable damping over all stiffnesses;
    ``bounding_box = (K_min, K_max, B_min, B_max)``.
    """

    delay: float
    boundary: NDArray[np.float64]
    K_max: float  # noqa: N815 (the paper's symbols)
    B_at_K_max: float  # noqa: N815
    B_max: float  # noqa: N815
    bounding_box: tuple[float, float, float, float]


def loop_stability_region(loop: DelayedLoop, n_points: int = 512) -> Region:
    """Stable region of the loop by D-decomposition (:func:`.stability.stability_region`).

    The characteristic polynomial of the plant is handed to the D-decomposition of
    :mod:`.stability` (curve for a pole pair on the unit circle, lines for ``z = +-1``,
    pieces along which all other poles are stable, joined into loops; the loop around
    small positive gains is the region); the extremes are refined along the curve.
    Raises ValueError if no bounded stable region is found.
    """
    polys = loop.polynomials
    # The z = 1 line is alpha = -den(1) / num(1) (-gamma for the rigid plant).
    line = -float(polys.a_at(np.array(1.0 + 0j)).real / np.polyval(polys.num, 1.0))
    try:
        loops = stability._boundary_loops(polys, -line)
    except ValueError as error:
        radius = float(np.abs(polys.plant_poles).max())
        why = f'; the plant itself is unstable (pole radius {radius:.6g})' if radius > 1.0 \
            else ''
        raise ValueError(f'{error} (d={loop.delay:g}){why}') from None
    region = max(loops, key=lambda pieces: stability._winding(
        np.vstack([p.points for p in pieces])))

    def extreme(column: int) -> tuple[float, float]:
        best = (-np.inf, np.nan)
        for piece in region:
            values = piece.points[:, column]
            if piece.omega is None:
                best = max(best, (float(values.max()), np.nan))
            else:
                best = max(best, stability._refined_maximum(
                    lambda w: stability._curve_point(polys, w)[column], piece.omega,
                    values)[::-1])
        return best

    alpha_max, omega_star = extreme(0)
    beta_max, _ = extreme(1)
    points = np.vstack([p.points for p in region])
    if np.isnan(omega_star):
        beta_at = float(points[np.argmax(points[:, 0]), 1])
    else:
        beta_at = stability._curve_point(polys, omega_star)[1]
    lengths = [np.hypot(*np.diff(p.points, axis=0).T).sum() if p.omega is not None else 0.0
               for p in region]
    total = sum(lengths) or 1.0
    boundary = np.vstack([stability._resampled(polys, piece,
                                               max(2, round(n_points * length / total)))[:-1]
                          for piece, length in zip(region, lengths, strict=True)])
    boundary = np.vstack([boundary, boundary[:1]])
    k_boundary, b_boundary = loop.physical(boundary[:, 0], boundary[:, 1])
    k_max, b_at = loop.physical(alpha_max, beta_at)
    k_min, b_min = loop.physical(points[:, 0].min(), points[:, 1].min())
    _, b_max = loop.physical(0.0, beta_max)
    return Region(loop.delay, np.column_stack([k_boundary, b_boundary]), float(k_max),
                  float(b_at), float(b_max),
                  (float(k_min), float(k_max), float(b_min), float(b_max)))


def step_samples(a: Array, b: Array, steps: int) -> Array:
    """Return ``y_0 .. y_{steps-1}`` of ``s_{k+1} = A s_k + b`` from rest, ``(steps, point)``.

    ``a``: ``(point, dim, dim)``, ``b``: ``(point, dim)``; ``y_k = s_k[0]``.  In blocks of
    ``w ~ sqrt(steps)`` samples, ``y_{n w + j} = e_0^T A^j s_{n w} + y_j``, so the loop runs
    ``~4 sqrt(steps)`` array operations instead of ``steps`` (the rounding stays ~1e-15).
    """
    points, dim = b.shape
    width = max(1, min(steps, math.isqrt(max(steps, 1))))
    rows, free = np.empty((width, points, dim)), np.empty((width, points))
    row, state = np.zeros((points, dim)), np.zeros((points, dim))
    row[:, 0] = 1.0
    for j in range(width):          # e_0^T A^j and the response from rest, j < width
        rows[j], free[j] = row, state[:, 0]
        row = np.einsum('pi,pij->pj', row, a)
        state = np.einsum('pij,pj->pi', a, state) + b
    power = np.linalg.matrix_power(a, width)
    samples, start = np.empty((steps, points)), np.zeros((points, dim))
    for first in range(0, steps, width):
        count = min(width, steps - first)
        samples[first:first + count] = (np.einsum('jpi,pi->jp', rows[:count], start)
                                        + free[:count])
        start = np.einsum('pij,pj->pi', power, start) + state
    return samples


def _last_exit(deviation: Array, band: Array) -> NDArray[np.int64]:
    """Index of the last sample outside the band along axis 0 (-1 if none)."""
    outside = ~(np.abs(deviation) <= band)
    last = deviation.shape[0] - 1 - np.argmax(outside[::-1], axis=0)
    return np.where(outside.any(axis=0), last, -1)


def _modal_window(coefficients: NDArray[np.complex128], log_poles: NDArray[np.complex128],
                  first: NDArray[np.int64], width: int) -> Array:
    """``sum_i c_i lambda_i^k`` for ``k = first .. first + width - 1``, ``(width, point)``.

    ``lambda^k`` from ``exp`` at the start of every segment of ``_SEGMENT`` periods, by
    multiplication within it (rounding stays ~1e-15).
    """
    segments = -(-width // _SEGMENT)
    starts = first[None, :] + _SEGMENT * np.arange(segments)[:, None]
    terms = coefficients[None] * np.exp(starts[:, None, :] * log_poles[None])
    poles = np.exp(log_poles)[None]
    values = np.empty((segments, _SEGMENT, first.size))
    for j in range(_SEGMENT):
        np.sum(terms.real, axis=1, out=values[:, j])
        terms *= poles
    return values.reshape(segments * _SEGMENT, first.size)[:width]


def _window_exits(coefficients: NDArray[np.complex128], log_poles: NDArray[np.complex128],
                  band: Array, first: NDArray[np.int64], count: NDArray[np.int64]
                  ) -> NDArray[np.int64]:
    """Last sample outside the band among ``first_i .. first_i + count_i - 1`` (offset, -1).

    Blocks of points keep the modal terms under ``_BLOCK`` complex numbers.
    """
    found = np.empty(first.size, dtype=np.int64)
    width = int(count.max())
    rows = max(1, _BLOCK // (-(-width // _SEGMENT) * _SEGMENT * coefficients.shape[0]))
    for block in np.array_split(np.arange(first.size), -(-first.size // rows)):
        values = _modal_window(coefficients[:, block], log_poles[:, block], first[block],
                               int(count[block].max()))
        values[np.arange(values.shape[0])[:, None] >= count[block][None]] = 0.0
        found[block] = _last_exit(values, band[block])
    return found


def _exact(a: Array, b: Array, final: Array, band: Array) -> Array:
    """Exact ``C*`` of a chunk of stable points (modal horizon, backward scan)."""
    dim = a.shape[-1]
    poles = np.linalg.eigvals(a).T  # (mode, point)
    deviation = step_samples(a, b, dim + _CHECKS) - final
    coefficients, proven = settling._fit(poles, deviation[:, None, :], 0)
    coefficients = coefficients[:, 0]
    with np.errstate(divide='ignore'):
        log_radius = np.maximum(np.log(np.abs(poles)), -700.0)
    log_poles = log_radius + 1j * np.angle(poles)
    limit = band * (1.0 - _MARGIN)
    amplitude = np.where(proven, np.abs(coefficients), 0.0)
    horizon = settling._horizon(amplitude, limit, log_radius)
    exit_ = np.full(b.shape[0], -1)
    todo, end, window = np.flatnonzero(proven), horizon[proven], _WINDOW
    while todo.size:
        first = np.maximum(end - window, 0)
        found = _window_exits(coefficients[:, todo], log_poles[:, todo], band[todo], first,
                              end - first)
        exit_[todo[found >= 0]] = (first + found)[found >= 0]
        more = (found < 0) & (first > 0)
        todo, end, window = todo[more], first[more], min(2 * window, _MAX_WINDOW)
    costs = np.where(proven, exit_ + 1.0, np.nan)
    unproven = np.flatnonzero(~proven)
    if unproven.size:  # (almost) repeated poles: the Newton-form bound, then the recursion
        bound, ok = settling._confluent_horizon(poles[:, unproven], deviation[:, None, unproven],
                                                [1.0], limit[unproven])
        ok &= bound <= _DIRECT_LIMIT
        rows = unproven[ok]
        if rows.size:
            samples = step_samples(a[rows], b[rows], int(bound[ok].max()) + 1) - final[rows]
            samples[np.arange(samples.shape[0])[:, None] >= bound[ok][None]] = 0.0
            costs[rows] = _last_exit(samples, band[rows]) + 1.0
    return costs


def discrete_costs(loop: DelayedLoop, stiffness: ArrayLike, damping: ArrayLike,
                   threshold: float = 0.02, cap: float = np.inf) -> Array:
    """Exact discrete settling costs ``C*`` (samples) of gain pairs ``K``, ``B`` (broadcast).

    ``C*`` is the first sample from which all samples stay in the band ``p |y_inf|``
    around the final value (Sect. IV.A); ``inf`` where unstable.  With a finite ``cap``
    a point seen outside the band at or after sample ``cap - 1`` gets that lower bound
    ``>= cap`` instead (the optimum search skips it).  NaN only where no horizon could be
    proven (repeated poles with a horizon beyond ``2^16`` samples).

    Parameters
    ----------
    loop : DelayedLoop
    stiffness, damping : array_like
        Wall gains ``K`` (Nm/rad) and ``B`` (Nms/rad).
    threshold : float
        Band as a fraction of the step, in (0, 1).
    cap : float
        Costs at or above this are not resolved (lower bounds).
    """
    p = validate_threshold(threshold)
    stiffness, damping = np.broadcast_arrays(np.asarray(stiffness, dtype=float),
                                             np.asarray(damping, dtype=float))
    shape = stiffness.shape
    stiffness, damping = stiffness.ravel(), damping.ravel()
    costs = np.full(stiffness.size, np.inf)
    final = loop.final_value(stiffness)
    band = p * np.abs(final)
    todo = np.flatnonzero(loop_is_stable(loop, stiffness, damping))
    a, b = closed_loop_matrix(loop, stiffness[todo], damping[todo])
    if np.isfinite(cap) and todo.size:
        deviation = step_samples(a, b, int(np.ceil(cap)) + 1) - final[todo]
        bound = _last_exit(deviation, band[todo]) + 1.0
        hopeless = bound >= cap
        costs[todo[hopeless]] = bound[hopeless]
        todo, a, b = todo[~hopeless], a[~hopeless], b[~hopeless]
    dim = a.shape[-1]
    chunks = max(1, -(-todo.size * dim ** 2 // _CHUNK))
    for chunk in np.array_split(np.arange(todo.size), chunks):
        if chunk.size:
            rows = todo[chunk]
            costs[rows] = _exact(a[chunk], b[chunk], final[rows], band[rows])
    return costs.reshape(shape)


def discrete_cost(loop: DelayedLoop, stiffness: float, damping: float,
                  threshold: float = 0.02) -> float:
    """Exact ``C*`` of one gain pair (see :func:`discrete_costs`)."""
    return float(discrete_costs(loop, stiffness, damping, threshold))


def loop_cost_map(loop: DelayedLoop, threshold: float = 0.02, resolution: int = _RESOLUTION,
                  box: tuple[float, float, float, float] | None = None
                  ) -> tuple[Array, Array, Array]:
    """``C*`` on a grid over the region's bounding box: ``(K, B, costs[j, i])`` (Fig. 9)."""
    if resolution < 2:
        raise ValueError(f'resolution must be >= 2, got {resolution!r}')
    box = loop_stability_region(loop).bounding_box if box is None else box
    stiffness = np.linspace(box[0], box[1], resolution)
    damping = np.linspace(box[2], box[3], resolution)
    return stiffness, damping, discrete_costs(loop, stiffness[None, :], damping[:, None],
                                              threshold)


@dataclass(frozen=True)
class LoopOptimum(Record):
    """Gains (SI units) with the least discrete cost ``C*`` (samples)."""

    K: float  # noqa: N815 (the paper's symbols)
    B: float  # noqa: N815
    discrete_cost: float


def _refine(loop: DelayedLoop, points: tuple[Array, Array, Array], cell: tuple[float, float],
            seeds: NDArray[np.int64], count: int, span: float, threshold: float
            ) -> tuple[tuple[Array, Array, Array], tuple[float, float]]:
    """Evaluate ``count``^2 grids over ``+-span`` cells around the points ``seeds``.

    Returns the seeds with the new points and their costs, and the new cell size.
    """
    stiffness, damping, costs = points
    offsets = np.linspace(-span, span, count)
    local_k, local_b = (q.ravel() for q in np.broadcast_arrays(
        stiffness[seeds, None, None] + cell[0] * offsets[None, None, :],
        damping[seeds, None, None] + cell[1] * offsets[None, :, None]))
    local = discrete_costs(loop, local_k, local_b, threshold,
                           cap=float(np.min(costs[seeds])) + 0.5)
    local[np.isnan(local)] = np.inf
    points = (np.append(stiffness[seeds], local_k), np.append(damping[seeds], local_b),
              np.append(costs[seeds], local))
    return points, (2.0 * span * cell[0] / (count - 1), 2.0 * span * cell[1] / (count - 1))


def loop_optimum(loop: DelayedLoop, threshold: float = 0.02) -> LoopOptimum:
    """Gains with the least ``C*``: the paper's grid, then finer grids around the best cells.

    As :func:`.optimum.discrete_optimum`: the 251 x 251 grid over the region's bounding
    box, with the hopeless points pruned by the bounds of nested coarse grids.  Without
    a continuous optimum to seed the refinement, the cells around every grid point
    within ``_SLACK`` samples of the best are first surveyed at a quarter cell
    (``_SURVEY``^2 points over +-``_SURVEY_SPAN`` cells): the optimal islands are thin
    bands, a tenth of a cell wide, along the edge between the best grid cost and a
    worse one, which the grid alone misses (d = 1, 3, 5, 8 for the rigid plant), and
    may lie in a cell next to the seed's cells (the flexible joint of the tests at
    d = 5), hence two cells around.  Then
    ``_ROUNDS`` rounds of ``_LOCAL``^2 grids refine the cells around the ``_SEEDS``
    best points.  For the rigid plant this finds :func:`.optimum.discrete_optimum`'s
    ``C*`` at d = 0..8.
    """
    validate_threshold(threshold)
    box = loop_stability_region(loop).bounding_box
    stiffness = np.linspace(box[0], box[1], _RESOLUTION)
    damping = np.linspace(box[2], box[3], _RESOLUTION)
    cap = np.inf
    for size in (*_COARSE, _RESOLUTION):
        step = (_RESOLUTION - 1) // (size - 1)
        k, b = (q.ravel() for q in np.meshgrid(stiffness[::step], damping[::step]))
        costs = discrete_costs(loop, k, b, threshold, cap=cap + _SLACK + 0.5)
        costs[~(costs <= cap + _SLACK)] = np.inf  # lower bounds, unproven (NaN)
        if np.isfinite(costs).any():
            cap = float(np.min(costs))
    if not np.isfinite(cap):
        raise ValueError(f'no settling gains found for delay {loop.delay!r}')
    points = (k, b, costs)
    cell = (stiffness[1] - stiffness[0], damping[1] - damping[0])
    points, cell = _refine(loop, points, cell, np.flatnonzero(costs <= cap + _SLACK), _SURVEY,
                           _SURVEY_SPAN, threshold)
    for _ in range(_ROUNDS):
        costs = points[2]
        order = np.argsort(costs, kind='stable')
        seeds = order[costs[order] == costs[order[0]]][:_SEEDS]
        points, cell = _refine(loop, points, cell, seeds, _LOCAL, 1.0, threshold)
    i = int(np.argmin(points[2]))
    return LoopOptimum(float(points[0][i]), float(points[1][i]), float(points[2][i]))
