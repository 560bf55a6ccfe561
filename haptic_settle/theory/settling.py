"""Settling costs of the step response: continuous ``C`` (eq. (4)) and discrete ``C*``.

The response settles when it enters the band ``|chi - chi_inf| <= p chi_inf`` (``p``
the threshold, ``chi_inf - chi_0 = chi_inf`` the initial deflection) and never
leaves it again.  ``C = T_settle / T`` is the last time the continuous response is
outside the band (exact: root of the intersample solution in the last sub-interval
where the band is left); ``C*`` is the number of the first sample after which all
samples are in the band (Sect. IV.A).

Exactness of the horizon: the deviation ``z_k - z_inf`` of the closed loop is
``sum_i c_i lambda_i^k`` over its poles, and on period ``k`` the intersample deviation
is bounded by ``|dchi_k| + L |dchi'_k| + L^2/2 |dF_k|`` for each hold of length
``L <= 1`` (energy argument: ``|Phi11| <= 1``, ``|Phi12(s)| <= s``,
``|Gamma1(s)| <= s^2 / 2`` for ``gamma, delta >= 0``).  Summing the modal envelopes
gives a decreasing bound ``B(k) = sum_i M_i |lambda_i|^k`` (for late-settling points
``M_i`` is tightened to each mode's own intersample maximum, see
``_Modes._peak_amplitude``); after the first ``k`` with
``B(k) <= band`` nothing can leave the band, so the search for the last exit stops
there, wherever that is.  The periods are scanned backwards from the horizon in
windows: the modal expansion gives the first ``dim`` periods of every segment of a
window, the recurrence of the characteristic polynomial (the loop's own recursion)
the rest, vectorized over points and segments, so a slowly decaying response costs
no long loop; the expansion is fitted to the exact sample recursion on the first
periods and confirmed on the next ones.  Arrays keep the points along their last
axis, so that every numpy operation runs over the points.
Where the modal expansion cannot be fitted (an (almost) repeated pole), the Newton
form of the expansion bounds the horizon instead and the periods before it are
scanned with the exact recursion.  Unstable loops (spectral radius >= 1) cost ``inf``.
"""

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .normalization import validate_threshold
from .plant import free_response, velocity_zero
from .response import (
    closed_loop_matrices,
    hold_schedule,
    LoopSimulator,
    steady_state,
    SubInterval,
)
from .stability import is_stable, loop_polynomials

__all__ = ['discrete_settling_cost', 'settling_cost', 'settling_costs_flat']

Array = NDArray[np.float64]

#: Horizon (periods) beyond which each mode's own intersample maximum is computed.
_TIGHTEN = 48
#: Length of the first backward window in front of the horizon (doubles each time,
#: up to the maximum); the last exit is within 16 periods of it for 98 % of a map.
_WINDOW = 8
_MAX_WINDOW = 2 ** 16
#: Periods of a window evaluated from one modal seed by the loop's recurrence.
_SEGMENT = 16
#: Complex numbers per block of a modal window evaluation (memory bound).
_BLOCK = 2 ** 22
#: Matrix entries per chunk of points in the modal analysis (bounds memory at large d).
_CHUNK = 2 ** 21
#: Grid of intersample times for the tight modal bound of late-settling points.
_GRID = 9
#: Extra periods on which the fitted modal expansion is checked against the recursion,
#: and the relative error allowed there.
_CHECKS = 2
_CHECK_TOLERANCE = 1e-9
#: Longest horizon (periods) scanned with the exact recursion at a repeated pole (the
#: Newton-form bound is loose; beyond this the cost is NaN rather than a long loop).
_DIRECT_LIMIT = 2 ** 16
#: Relative safety margin of the horizon bound against rounding.
_MARGIN = 1e-9


def discrete_settling_cost(samples: ArrayLike, initial: float, final: float, *,
                           threshold: float) -> float:
    """Discrete settling cost ``C*`` of a recorded or computed sampled response.

    Smallest ``k`` such that ``|x_j - final| <= threshold |final - initial|`` for all
    ``j >= k`` (``j < len(samples)``); ``inf`` if the last sample is outside the band
    (or not a number): never settled within the record.

    Parameters
    ----------
    samples : array_like, 1-D
        Positions ``x_0, x_1, ...`` (any unit), ``samples[0]`` at the step onset.
    initial, final : float
        Position before the step and the final value.
    threshold : float
        Band as a fraction of the deflection, in (0, 1) (0.02 for 2 %).

    Returns
    -------
    float
        ``C*`` in samples; ``inf`` if never settled within the record.
    """
    samples = np.asarray(samples, dtype=float)
    if samples.ndim != 1 or samples.size == 0:
        raise ValueError('samples must be a non-empty 1-D array')
    if not (np.isfinite(initial) and np.isfinite(final)):
        raise ValueError(f'initial and final must be finite, got {initial!r}, {final!r}')
    band = validate_threshold(threshold) * abs(final - initial)
    outside = ~(np.abs(samples - final) <= band)
    if outside[-1]:
        return float('inf')
    hits = np.flatnonzero(outside)
    return float(hits[-1] + 1) if hits.size else 0.0


def settling_cost(alpha: float, beta: float, delay: float, *, gamma: float = 0.0,
                  delta: float = 0.0, threshold: float = 0.02, discrete: bool = False) -> float:
    """Exact settling cost of one gain pair (``C`` of eq. (4), or ``C*`` if ``discrete``).

    Parameters
    ----------
    alpha, beta : float
        Normalized virtual stiffness and damping (Table I).
    delay : float
        Delay factor ``d = t_d / T`` (sampling periods; >= 0, any real value).
    gamma, delta : float
        Normalized physical stiffness ``k T^2 / m`` and damping ``b T / m`` (Table I); >= 0.
    threshold : float
        Settling band as a fraction of the step, in (0, 1) (0.02: the 2 % criterion).
    discrete : bool
        ``C*`` from the samples instead of the continuous ``C``.

    Returns
    -------
    float
        Cost in sampling periods; ``inf`` if unstable or never settled.
    """
    return float(settling_costs_flat(np.array([alpha], dtype=float),
                                     np.array([beta], dtype=float), delay, gamma=gamma,
                                     delta=delta, threshold=threshold, discrete=discrete)[0])


def _deviation(parts: list[tuple[Array, Array, Array]], chi_inf: Array, gamma: float
               ) -> list[tuple[Array, Array, Array]]:
    """Deviations ``(dchi, dchi', dF)`` from the steady state at the start of each part."""
    return [(chi - chi_inf, velocity, force - gamma * chi_inf) for chi, velocity, force in parts]


def _intersample(gamma: float, delta: float, e0: Array, dv: Array, dforce: Array,
                 s: Array) -> Array:
    """Deviation ``chi(s) - chi_inf`` a time ``s`` into a hold (analytic solution)."""
    basis = free_response(s, gamma=gamma, delta=delta)
    return basis.p11 * e0 + basis.p12 * dv + basis.g1 * dforce


def _leaves_band(gamma: float, delta: float, e0: Array, dv: Array | None,
                 dforce: Array | None, length: float, band: Array, discrete: bool
                 ) -> NDArray[np.bool_]:
    """Whether ``|chi - chi_inf| > band`` somewhere on ``[0, length)`` of a hold."""
    outside = np.abs(e0) > band
    if discrete:
        return outside
    if gamma == 0.0 and delta == 0.0:  # quadratic: vertex at -dv/dF, value e0 - dv^2/(2 dF)
        with np.errstate(divide='ignore', invalid='ignore'):
            vertex = np.divide(dv, dforce)
            np.negative(vertex, out=vertex)
            interior = vertex > 0.0
            interior &= vertex < length
            vertex *= 0.5 * dv  # the value at the vertex, e0 + dv vertex / 2, in place
            vertex += e0
            np.abs(vertex, out=vertex)
            interior &= vertex > band
            outside |= interior
            return outside
    peak = velocity_zero(dv, dforce - delta * dv - gamma * e0, gamma=gamma, delta=delta)
    interior = peak < length
    if np.any(interior):
        at_peak = _intersample(gamma, delta, e0, dv, dforce, np.where(interior, peak, 0.0))
        outside = outside | (interior & (np.abs(at_peak) > band))
    return outside


class _LastExit:
    """Per point: the last hold seen leaving the band (period, part, start deviations).

    With ``starts=False`` only the period is kept (enough for a lower bound).
    """

    def __init__(self, size: int, starts: bool = True):
        self.period = np.full(size, -1, dtype=np.int64)
        self.part = np.zeros(size, dtype=np.int64)
        self.start = np.zeros((size, 3)) if starts else None

    def update(self, index: NDArray[np.int64], period: NDArray[np.int64], part: int | NDArray,
               start: Sequence[Array], mask: NDArray[np.bool_]) -> None:
        """Store the hold for the points ``index[mask]`` (``start``: deviation arrays)."""
        if not mask.any():
            return
        chosen = index[mask]
        self.period[chosen] = period[mask]
        self.part[chosen] = part if np.ndim(part) == 0 else part[mask]
        if self.start is not None:
            for q, values in enumerate(start):
                self.start[chosen, q] = values[mask]


def _scan(alpha: Array, beta: Array, delay: float, gamma: float, delta: float, band: Array,
          chi_inf: Array, discrete: bool, index: NDArray[np.int64], count: NDArray[np.int64],
          record: '_LastExit') -> None:
    """Scan periods ``0 .. count_i - 1`` from rest with the exact sample recursion."""
    simulator = LoopSimulator(alpha[index], beta[index], delay, gamma=gamma, delta=delta)
    band, chi_inf = band[index], chi_inf[index]
    step = 0
    while True:
        alive = count > step
        if not alive.all():
            simulator.keep(alive)
            index, count, band, chi_inf = index[alive], count[alive], band[alive], \
                chi_inf[alive]
        if not index.size:
            return
        parts = _deviation(simulator.step(), chi_inf, gamma)
        periods = np.full(index.size, step)
        for j, (part, (e0, dv, dforce)) in enumerate(zip(simulator.schedule, parts,
                                                         strict=True)):
            if discrete and j:
                break
            outside = _leaves_band(gamma, delta, e0, dv, dforce, part.length, band, discrete)
            record.update(index, periods, j, (e0, dv, dforce), outside)
        step += 1


class _Modes:
    """Modal expansion ``q_k = sum_i c_iq lambda_i^k`` of the deviations of a chunk.

    ``q`` runs over ``(dchi, dchi', dF)`` at the start of each part of a period
    (only ``dchi`` if discrete); ``horizon`` is the proven last period (exclusive)
    in which the band can be left.  Attributes cover the stable points ``stable``,
    along the last axis of every array (``poles``: mode, point; ``coefficients``:
    mode, quantity, point), so that the operations run over the points.
    """

    def __init__(self, alpha: Array, beta: Array, delay: float, gamma: float, delta: float,
                 band: Array, discrete: bool):
        a, _ = closed_loop_matrices(alpha, beta, delay, gamma=gamma, delta=delta)
        dim = a.shape[-1]
        poles = _cubic_poles(a) if dim == 3 else np.linalg.eigvals(a).T
        self.stable = np.flatnonzero(np.abs(poles).max(axis=0) < 1.0)
        alpha, beta = alpha[self.stable], beta[self.stable]
        chi_inf = steady_state(alpha, gamma=gamma)
        simulator = LoopSimulator(alpha, beta, delay, gamma=gamma, delta=delta)
        lengths = [part.length for part in simulator.schedule]
        weights = [1.0] if discrete else [w for length in lengths
                                          for w in (1.0, length, 0.5 * length ** 2)]
        values = np.empty((dim + _CHECKS, len(weights), alpha.size))
        for k in range(dim + _CHECKS):
            parts = _deviation(simulator.step(), chi_inf, gamma)
            for q, quantity in enumerate([x for part in parts for x in part][:len(weights)]):
                values[k, q] = quantity
        self.poles = np.ascontiguousarray(poles[:, self.stable])
        self.coefficients, self.proven = _fit(self.poles, values, dim)
        if dim == 3 and not self.proven.all():  # closed form not accurate: LAPACK there
            retry = np.flatnonzero(~self.proven)
            self.poles[:, retry] = np.linalg.eigvals(a[self.stable[retry]]).T
            self.coefficients[..., retry], self.proven[retry] = _fit(
                self.poles[:, retry], values[..., retry], 0)
        # P(z) = z^dim + p_1 z^(dim - 1) + ... + p_dim: -p_m, m = 1..dim, per point.
        polynomials = loop_polynomials(delay, gamma=gamma, delta=delta)
        self.recurrence = -polynomials.coefficients(alpha, beta).T[1:]
        with np.errstate(divide='ignore'):  # a pole at 0: lambda^0 = 1, lambda^k ~ 0
            log_radius = np.maximum(np.log(np.abs(self.poles)), -700.0)
        self.log_poles = log_radius + 1j * np.angle(self.poles)
        limit = band[self.stable] * (1.0 - _MARGIN)
        size = np.abs(self.coefficients)
        amplitude = weights[0] * size[:, 0]
        for q in range(1, len(weights)):
            amplitude += weights[q] * size[:, q]
        amplitude[:, ~self.proven] = 0.0
        self.horizon = _horizon(amplitude, limit, log_radius)
        late = np.flatnonzero(self.horizon > _TIGHTEN)
        if not discrete and late.size:  # worth a tighter bound
            self.horizon[late] = _horizon(
                self._peak_amplitude(gamma, delta, simulator.schedule, late), limit[late],
                log_radius[:, late])
        # (Almost) repeated poles: the Newton form proves a horizon, scanned directly.
        self.direct = np.zeros(self.stable.size, dtype=bool)
        unproven = np.flatnonzero(~self.proven)
        if unproven.size:
            horizon, proven = _confluent_horizon(self.poles[:, unproven], values[..., unproven],
                                                 weights, limit[unproven])
            proven &= horizon <= _DIRECT_LIMIT
            self.horizon[unproven[proven]] = horizon[proven]
            self.direct[unproven[proven]] = True

    def _peak_amplitude(self, gamma: float, delta: float, schedule: Sequence[SubInterval],
                        rows: NDArray[np.int64]) -> Array:
        """Per mode ``max_s |g(s)|``, ``g = c_chi p11 + c_v p12 + c_F g1``, over every hold.

        Evaluated on ``_GRID`` times plus the interpolation margin ``h^2/8 max|g''|``,
        with ``g'' = c_F - delta g' - gamma g`` and the energy bounds
        ``|g| <= |c_chi| + s |c_v| + s^2/2 |c_F|``, ``|g'| <= gamma s |c_chi| + |c_v| +
        s |c_F|``.  Returns shape ``(mode, row)``.
        """
        coefficients = np.take(self.coefficients, rows, axis=2)
        size = np.abs(coefficients)
        peak = np.zeros((coefficients.shape[0], rows.size))
        for j, part in enumerate(schedule):
            # (Re c, Im c) interleaved along the points: one real product with the basis
            pairs = np.ascontiguousarray(coefficients[:, 3 * j:3 * j + 3]).view(np.float64)
            s = np.linspace(0.0, part.length, _GRID)
            basis = free_response(s, gamma=gamma, delta=delta)
            # einsum, not matmul: a multithreaded BLAS call costs more than it saves here
            g = np.einsum('sq,iqm->sim', np.stack([basis.p11, basis.p12, basis.g1], axis=1),
                          pairs)
            g *= g
            square = g[..., 0::2]
            square += g[..., 1::2]
            magnitude = np.sqrt(square.max(axis=0))
            c = size[:, 3 * j:3 * j + 3]
            length = part.length
            slope = gamma * length * c[:, 0] + c[:, 1] + length * c[:, 2]
            value = c[:, 0] + length * c[:, 1] + 0.5 * length ** 2 * c[:, 2]
            curvature = c[:, 2] + delta * slope + gamma * value
            magnitude += (s[1] - s[0]) ** 2 / 8.0 * curvature
            np.maximum(peak, magnitude, out=peak)
        return peak

    def scan(self, gamma: float, delta: float, schedule: Sequence[SubInterval], band: Array,
             discrete: bool, index: NDArray[np.int64], first: NDArray[np.int64],
             count: NDArray[np.int64], record: _LastExit) -> None:
        """Scan periods ``first_i .. first_i + count_i - 1`` of stable points ``index``.

        ``index`` numbers the stable points; ``record`` is indexed like the chunk.
        """
        width = int(count.max())
        nparts = 1 if discrete else len(schedule)
        length = min(width, _SEGMENT)
        segments = -(-width // length)
        rows = max(1, _BLOCK // (segments * length * self.poles.shape[0]))
        offsets = np.arange(segments * length).reshape(segments, length, 1, 1)
        for block in np.array_split(np.arange(index.size), max(1, -(-index.size // rows))):
            local = index[block]
            values = self._window(local, first[block], segments, length)
            outside = np.empty((segments, length, nparts, block.size), dtype=bool)
            band_ = band[self.stable[local]]
            for j in range(nparts):
                e0, dv, dforce = (values[:, 0], None, None) if discrete else \
                    (values[:, 3 * j], values[:, 3 * j + 1], values[:, 3 * j + 2])
                outside[:, :, j] = _leaves_band(gamma, delta, e0, dv, dforce,
                                                schedule[j].length, band_,
                                                discrete).swapaxes(0, 1)
            if np.any(count[block] < segments * length):
                outside &= offsets < count[block]
            # The latest hold outside the band: last true entry in (period, part) order.
            flat = outside.reshape(-1, block.size)
            latest = flat.shape[0] - 1 - np.argmax(flat[::-1], axis=0)
            columns = np.arange(block.size)
            hit = flat[latest, columns]
            period, part = np.divmod(latest, nparts)
            segment, offset = np.divmod(period, length)
            if discrete:
                start = (values[offset, 0, segment, columns],) * 3
            else:
                start = [values[offset, 3 * part + q, segment, columns] for q in range(3)]
            record.update(self.stable[local], first[block] + period, part, start, hit)

    def _window(self, local: NDArray[np.int64], first: NDArray[np.int64], segments: int,
                length: int) -> Array:
        """Deviations ``q_k`` at ``k = first + s length + j``, shape ``(length, q, s, point)``.

        The expansion gives the first ``dim`` periods of each of the ``segments``; the
        rest follows from the recurrence of the characteristic polynomial,
        ``q_k = -(p_1 q_{k-1} + ... + p_dim q_{k-dim})``, the loop's own recursion in
        ``dim`` products per quantity and period.  Points along the last axis.
        """
        log_poles = np.take(self.log_poles, local, axis=1)  # (mode, point)
        dim, n = log_poles.shape
        periods = first + length * np.arange(segments)[:, None]  # (segment, point)
        # c_iq lambda_i^k at the segment starts, (mode, q, segment, point)
        terms = np.take(self.coefficients, local, axis=2)[:, :, None] * np.exp(
            periods * log_poles[:, None])[:, None]
        poles = np.take(self.poles, local, axis=1)[:, None, None]
        values = np.empty((length, terms.shape[1], segments, n))
        seeds = min(dim, length)
        for j in range(seeds):
            if j:
                terms *= poles
            np.sum(terms.real, axis=0, out=values[j])
        recurrence = np.take(self.recurrence, local, axis=1)
        for j in range(seeds, length):
            now = values[j]
            np.multiply(values[j - 1], recurrence[0], out=now)
            for m in range(1, dim):
                now += values[j - 1 - m] * recurrence[m]
        return values


def _horizon(amplitude: Array, limit: Array, log_radius: Array) -> NDArray[np.int64]:
    """Smallest ``k`` with ``sum_i M_i |lambda_i|^k <= limit`` (bisection, monotone).

    ``amplitude`` (``M_i``) and ``log_radius`` (``log |lambda_i|``) have shape
    ``(mode, point)``.
    """
    dim = amplitude.shape[0]
    with np.errstate(divide='ignore', invalid='ignore'):
        log_radius = np.maximum(log_radius, -700.0)
        ratio = amplitude / limit
        rate = -log_radius
        each = np.log(dim * ratio) / rate
        alone = np.log(ratio) / rate  # one mode's term alone
    positive = amplitude > 0.0
    # fmax ignores NaN: the largest of the modes' exponents, 0 if none
    high = np.fmax.reduce(np.where(positive, each, 0.0), axis=0, initial=0.0)
    high = np.ceil(np.clip(high, 0, 2 ** 62)).astype(np.int64)
    low = np.fmax.reduce(np.where(positive, alone, 0.0), axis=0, initial=0.0)
    # invariant: bound(high) <= limit < bound(low)
    low = np.minimum(np.ceil(np.clip(low, 0, 2 ** 62)).astype(np.int64) - 1, high - 1)
    # Bisection over the open points (dropped once a quarter of them has closed; a
    # closed point stays closed, middle = low, until then).
    open_ = np.flatnonzero(high - low > 1)
    amplitude, log_radius = (np.take(q, open_, axis=1) for q in (amplitude, log_radius))
    limit, lows, highs = limit[open_], low[open_], high[open_]
    while open_.size:
        middle = (lows + highs) // 2
        terms = np.multiply(middle.astype(np.float64), log_radius)
        np.exp(terms, out=terms)
        terms *= amplitude
        bound = terms[0]
        for term in terms[1:]:  # the same order as a sum over the modes
            bound += term
        ok = bound <= limit
        np.copyto(highs, middle, where=ok)
        np.copyto(lows, middle, where=~ok)
        closed = highs - lows <= 1
        if 4 * np.count_nonzero(closed) >= open_.size:
            high[open_[closed]] = highs[closed]
            keep = np.flatnonzero(~closed)
            open_, lows, highs, limit = (q[keep] for q in (open_, lows, highs, limit))
            amplitude, log_radius = (np.take(q, keep, axis=1) for q in (amplitude, log_radius))
    return high


def _confluent_horizon(poles: NDArray[np.complex128], values: Array, weights: list[float],
                       limit: Array) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Horizon from the Newton (divided-difference) form, exact for repeated poles too.

    ``q_k = sum_j d_j f_k[lambda_0..lambda_j]`` with ``f_k(z) = z^k``: the divided
    differences are the complete homogeneous polynomials ``h_{k-j}(lambda_0..lambda_j)``
    (triangular in ``k``, so the ``d_j`` follow by forward substitution without
    dividing by pole differences), and by Hermite-Genocchi ``|f_k[..]| <= C(k, j)
    rho^(k-j)``, ``rho = max |lambda_i|``: the ``k^j |lambda|^(k-j)`` terms of a Jordan
    block.  The bound ``B(k) = sum_j M_j C(k, j) rho^(k-j)`` decreases from
    ``k0 = (dim - 1) / (1 - rho)``; the horizon is the first ``k >= k0`` with
    ``B(k) <= limit``.  Shapes as in :func:`_fit`; returns the horizons and where the
    form reproduces the recursion on the check periods.
    """
    dim, n = poles.shape
    newton = np.zeros((values.shape[0], dim, n), dtype=complex)  # f_k[lambda_0..lambda_j]
    newton[0, 0] = 1.0
    for k in range(1, values.shape[0]):
        newton[k] = poles * newton[k - 1]
        newton[k, 1:] += newton[k - 1, :-1]
    d = np.zeros((dim,) + values.shape[1:], dtype=complex)
    for k in range(dim):
        d[k] = values[k] - (newton[k, :k, None] * d[:k]).sum(axis=0)
    modelled = np.einsum('kjn,jqn->kqn', newton, d).real
    with np.errstate(invalid='ignore'):
        proven = (np.abs(modelled - values).max(axis=(0, 1))
                  <= _CHECK_TOLERANCE * np.abs(values).max(axis=(0, 1)))
    size = np.abs(d)
    amplitude = sum(w * size[:, q] for q, w in enumerate(weights))
    with np.errstate(divide='ignore'):
        log_amplitude = np.log(amplitude)
        log_rho = np.log(np.abs(poles).max(axis=0))
    j = np.arange(dim)[:, None]
    from scipy.special import gammaln  # here: the 1 kHz nodes import this module, not it

    def log_bound(k):
        terms = (log_amplitude + gammaln(k + 1.0) - gammaln(j + 1.0) - gammaln(k - j + 1.0)
                 + (k - j) * log_rho)
        return np.log(np.exp(terms).sum(axis=0))

    low = np.ceil((dim - 1) / -np.expm1(log_rho))  # B non-increasing from here
    high = low.copy()
    log_limit = np.log(limit)
    above = log_bound(high) > log_limit
    while above.any():  # doubling: B(low) > limit >= B(high) where it was above
        low = np.where(above, high, low)
        high = np.where(above, 2.0 * high + 1.0, high)
        above = log_bound(high) > log_limit
    open_ = high - low > 1
    while open_.any():
        middle = np.floor(0.5 * (low + high))
        ok = log_bound(middle) <= log_limit
        high = np.where(open_ & ok, middle, high)
        low = np.where(open_ & ~ok, middle, low)
        open_ = high - low > 1
    return high.astype(np.int64), proven & np.isfinite(high)


def _exit_time(gamma: float, delta: float, band: Array, record: _LastExit,
               schedule: Sequence[SubInterval], discrete: bool) -> Array:
    """Exact cost from the last hold leaving the band (root of the intersample solution)."""
    if discrete:
        return record.period + 1.0
    offsets = np.array([part.offset for part in schedule])[record.part]
    lengths = np.array([part.length for part in schedule])[record.part]
    e0, dv, dforce = record.start.T
    peak = velocity_zero(dv, dforce - delta * dv - gamma * e0, gamma=gamma, delta=delta)
    peak = np.where(peak < lengths, peak, 0.0)
    at_peak = _intersample(gamma, delta, e0, dv, dforce, peak)
    # e is monotone on [0, peak] and [peak, length]: the exit is the band crossing on
    # [peak, length] if the peak is outside, else on [0, peak] (or [0, length]).
    late = np.abs(at_peak) > band
    low = np.where(late, peak, 0.0)
    high = np.where(late | (peak == 0.0), lengths, peak)
    level = np.where(late, np.sign(at_peak), np.sign(e0)) * band

    if gamma == 0.0 and delta == 0.0:
        root = _quadratic_crossing(e0 - level, dv, 0.5 * dforce, low, high)
    else:
        def excess(s, e0, dv, dforce, level):
            return (_intersample(gamma, delta, e0, dv, dforce, s) - level) * np.sign(level)

        from scipy.optimize import elementwise  # here: see _confluent_horizon

        result = elementwise.find_root(excess, (low, high), args=(e0, dv, dforce, level))
        # A failed bracket means the hold ends on the band edge (rounding): exit at its end.
        root = np.where(result.success, result.x, high)
    return record.period + offsets + root


def _quadratic_crossing(c: Array, b: Array, a: Array, low: Array, high: Array) -> Array:
    """Root of ``c + b s + a s^2`` in ``[low, high]`` (one there; gamma = delta = 0).

    Numerically stable pair ``q / a``, ``c / q`` with ``q = -(b + sign(b) sqrt(D)) / 2``;
    the (latest) root in the bracket is taken, clipped against rounding.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        q = -0.5 * (b + np.copysign(np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0)), b))
        roots = np.stack([np.where(a != 0.0, q / a, np.nan),
                          np.where(q != 0.0, c / q, -c / b)])
    slack = 1e-9 * (1.0 + high)
    inside = (roots >= low - slack) & (roots <= high + slack)
    root = np.max(np.where(inside, roots, -np.inf), axis=0)
    return np.clip(np.where(np.isfinite(root), root, high), low, high)


def settling_costs_flat(alpha: NDArray[np.float64], beta: NDArray[np.float64], delay: float,
                        *, gamma: float = 0.0, delta: float = 0.0, threshold: float,
                        discrete: bool = False, cap: float = np.inf) -> NDArray[np.float64]:
    """Exact costs ``C`` (or ``C*``) of 1-D arrays of gain pairs; the engine of this module.

    With a finite ``cap`` the points whose response is seen outside the band at or
    after ``cap`` are not analysed further: their entry is a lower bound ``>= cap``
    (the optimum search uses this to skip hopeless points).  All other entries are
    exact, ``inf`` where unstable or without a finite final value.  At an (almost)
    repeated closed-loop pole, where the modal expansion does not reproduce the
    recursion, the Newton form bounds the horizon (:func:`_confluent_horizon`) and the
    periods before it are scanned with the exact recursion; NaN only where neither
    form reproduces the recursion (no proof of the horizon).

    Parameters
    ----------
    alpha, beta : ndarray, 1-D
        Normalized virtual stiffness and damping (Table I), of equal length.
    delay, gamma, delta, threshold, discrete
        As in :func:`settling_cost`.
    cap : float
        Costs at or above this (periods) need not be exact (lower bounds).

    Returns
    -------
    ndarray
        Costs in sampling periods, one per gain pair.
    """
    p = validate_threshold(threshold)
    schedule = hold_schedule(delay)
    alpha = np.asarray(alpha, dtype=float).ravel()
    beta = np.asarray(beta, dtype=float).ravel()
    costs = np.full(alpha.size, np.inf)
    chi_inf = steady_state(alpha, gamma=gamma)
    band = p * chi_inf
    todo = np.flatnonzero(alpha + gamma > 0.0)
    with np.errstate(over='ignore', invalid='ignore'):
        if np.isfinite(cap) and todo.size:
            seen = _LastExit(alpha.size, starts=False)
            _scan(alpha, beta, delay, gamma, delta, band, chi_inf, discrete, todo,
                  np.full(todo.size, int(np.ceil(cap)) + 1), seen)
            bound = seen.period[todo] + (1.0 if discrete else 0.0)  # C > k after exit in k
            hopeless = bound >= cap
            costs[todo[hopeless]] = bound[hopeless]
            todo = todo[~hopeless]
        todo = todo[is_stable(alpha[todo], beta[todo], delay, gamma=gamma, delta=delta)]
        dim = closed_loop_matrices(0.0, 0.0, delay)[1].size
        for chunk in np.array_split(todo, max(1, -(-todo.size * dim ** 2 // _CHUNK))):
            if chunk.size:
                costs[chunk] = _exact(alpha[chunk], beta[chunk], delay, gamma, delta,
                                      band[chunk], chi_inf[chunk], discrete, schedule)
    return costs


def _exact(alpha: Array, beta: Array, delay: float, gamma: float, delta: float, band: Array,
           chi_inf: Array, discrete: bool, schedule: Sequence[SubInterval]) -> Array:
    """Exact costs of a chunk of points (see :func:`settling_costs_flat`)."""
    costs = np.full(alpha.size, np.inf)
    modes = _Modes(alpha, beta, delay, gamma, delta, band, discrete)
    record = _LastExit(alpha.size)
    # Windows from the horizon backwards until an exit is found (period 0 is outside).
    todo = np.flatnonzero(modes.proven)
    end = modes.horizon[todo]
    window = _WINDOW
    while todo.size:
        first = np.maximum(end - window, 0)
        window = min(2 * window, _MAX_WINDOW)  # a loose bound costs O(log) windows
        modes.scan(gamma, delta, schedule, band, discrete, todo, first, end - first, record)
        searching = (record.period[modes.stable[todo]] < 0) & (first > 0)
        todo, end = todo[searching], first[searching]
    direct = np.flatnonzero(modes.direct)  # repeated poles: the exact recursion
    if direct.size:
        _scan(alpha, beta, delay, gamma, delta, band, chi_inf, discrete, modes.stable[direct],
              modes.horizon[direct], record)
    stable = modes.stable
    costs[stable] = 0.0
    found = stable[record.period[stable] >= 0]
    exits = _LastExit(found.size)
    exits.period, exits.part, exits.start = (record.period[found], record.part[found],
                                             record.start[found])
    costs[found] = _exit_time(gamma, delta, band[found], exits, schedule, discrete)
    costs[stable[~(modes.proven | modes.direct)]] = np.nan  # no proof of the horizon
    return costs


def _cubic_poles(a: Array) -> NDArray[np.complex128]:
    """Eigenvalues ``(3, point)`` of 3 x 3 matrices (d = 0) in closed form, polished by Newton.

    Cardano on the characteristic polynomial, ~30x faster than batched LAPACK for
    small matrices; :func:`_fit` checks the result and falls back to ``eigvals``.
    """
    c2 = -np.trace(a, axis1=-2, axis2=-1)
    c1 = (a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0] + a[:, 0, 0] * a[:, 2, 2]
          - a[:, 0, 2] * a[:, 2, 0] + a[:, 1, 1] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 1])
    c0 = -(a[:, 0, 0] * (a[:, 1, 1] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 1])
           - a[:, 0, 1] * (a[:, 1, 0] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 0])
           + a[:, 0, 2] * (a[:, 1, 0] * a[:, 2, 1] - a[:, 1, 1] * a[:, 2, 0]))
    shift = c2 / 3.0  # z = t - shift:  t^3 + p t + q = 0
    p = c1 - c2 * shift
    q = (2.0 * shift * shift * shift - shift * c1) + c0
    half = -0.5 * q
    third = p / 3.0
    discriminant = half * half + third * third * third
    # w = -q/2 +- sqrt(discriminant), the sign that avoids cancellation
    w = np.empty(half.shape, dtype=complex)
    w.real = half
    w.imag = np.sqrt(np.maximum(-discriminant, 0.0))
    w.real += np.copysign(np.sqrt(np.maximum(discriminant, 0.0)), half)
    u = np.cbrt(np.abs(w)) * np.exp(1j * (np.angle(w) / 3.0))  # principal cube root
    with np.errstate(divide='ignore', invalid='ignore'):
        v = np.where(u != 0.0, -p / (3.0 * u), 0.0)
    turn = np.exp(2j * np.pi / 3.0)
    z = np.stack([u + v, turn * u + v / turn, u / turn + turn * v])
    z -= shift
    step = np.empty_like(z)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        for _ in range(2):  # Newton: z -= P(z) / P'(z) where P'(z) != 0
            value = z + c2
            value *= z
            value += c1
            value *= z
            value += c0
            slope = 3.0 * z
            slope += 2.0 * c2
            slope *= z
            slope += c1
            step[...] = 0.0
            np.divide(value, slope, out=step, where=slope != 0.0)
            z -= step
    return z


def _fit(poles: NDArray[np.complex128], values: Array, dim: int
         ) -> tuple[NDArray[np.complex128], NDArray[np.bool_]]:
    """Modal coefficients ``(mode, quantity, point)`` of the simulated ``values``.

    ``poles`` has shape ``(mode, point)``, ``values`` ``(period, quantity, point)``.
    Fitted on the first ``size`` periods (closed-form Lagrange inverse of the
    Vandermonde matrix if ``dim == 3``, else a batched solve) and confirmed on the
    remaining ``_CHECKS`` ones: returns the coefficients and where they are confirmed.
    """
    size = poles.shape[0]
    fitted = values[:size]
    if dim == 3:  # c_i = (l_j l_m y0 - (l_j + l_m) y1 + y2) / ((l_i - l_j)(l_i - l_m))
        l0, l1, l2 = poles
        y0, y1, y2 = fitted
        with np.errstate(divide='ignore', invalid='ignore'):
            coefficients = np.stack([
                (l1 * l2 * y0 - (l1 + l2) * y1 + y2) / ((l0 - l1) * (l0 - l2)),
                (l0 * l2 * y0 - (l0 + l2) * y1 + y2) / ((l1 - l0) * (l1 - l2)),
                (l0 * l1 * y0 - (l0 + l1) * y1 + y2) / ((l2 - l0) * (l2 - l1))])
    else:
        vandermonde = np.ones((poles.shape[1], size, size), dtype=complex)
        np.cumprod(np.broadcast_to(poles.T[:, None, :], vandermonde[:, 1:].shape), axis=1,
                   out=vandermonde[:, 1:])
        rhs = fitted.transpose(2, 0, 1).astype(complex)
        try:
            solved = np.linalg.solve(vandermonde, rhs)
        except np.linalg.LinAlgError:  # an exactly repeated pole somewhere in the chunk
            solved = np.stack([_solve_or_nan(v, y) for v, y in
                               zip(vandermonde, rhs, strict=True)])
        coefficients = np.ascontiguousarray(solved.transpose(1, 2, 0))
    # The expansion must reproduce the recursion (it does to ~1e-13) on every period;
    # a coefficient that is not finite makes its error NaN or inf, never proven.
    terms = coefficients.copy()
    error = np.zeros(poles.shape[1])
    scale = np.zeros(poles.shape[1])
    with np.errstate(invalid='ignore'):
        for k, exact in enumerate(values):
            if k:
                terms *= poles[:, None]
            for deviation, modal in zip(exact, terms.real.sum(axis=0), strict=True):
                np.maximum(error, np.abs(modal - deviation), out=error)
                np.maximum(scale, np.abs(deviation), out=scale)
        proven = error <= _CHECK_TOLERANCE * scale
    return coefficients, proven


def _solve_or_nan(matrix: NDArray[np.complex128], values: NDArray[np.complex128]
                  ) -> NDArray[np.complex128]:
    """Solve one Vandermonde system; NaN if it is singular (repeated pole)."""
    try:
        return np.linalg.solve(matrix, values)
    except np.linalg.LinAlgError:
        return np.full(values.shape, np.nan, dtype=complex)
