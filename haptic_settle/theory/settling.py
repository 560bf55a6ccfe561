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
windows evaluated from the same modal expansion (vectorized over periods, so a
slowly decaying response costs no loop); the expansion is fitted to the exact sample
recursion on the first periods and confirmed on the next ones.
Unstable loops (spectral radius >= 1) cost ``inf``.
"""

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import elementwise

from .normalization import validate_threshold
from .plant import free_response, velocity_zero
from .response import (
    LoopSimulator,
    SubInterval,
    closed_loop_matrices,
    hold_schedule,
    steady_state,
)
from .stability import is_stable

__all__ = ['discrete_settling_cost', 'settling_cost', 'settling_costs_flat']

Array = NDArray[np.float64]

#: Horizon (periods) beyond which each mode's own intersample maximum is computed.
_TIGHTEN = 48
#: Length of the first backward window in front of the horizon (doubles each time,
#: up to the maximum); the last exit is within 16 periods of it for 98 % of a map.
_WINDOW = 16
_MAX_WINDOW = 2 ** 16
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
#: Relative safety margin of the horizon bound against rounding.
_MARGIN = 1e-9


def discrete_settling_cost(samples: ArrayLike, initial: float, final: float,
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


def settling_cost(alpha: float, beta: float, delay: float, threshold: float = 0.02,
                  gamma: float = 0.0, delta: float = 0.0, discrete: bool = False) -> float:
    """Exact settling cost of one gain pair (``C`` of eq. (4), or ``C*`` if ``discrete``)."""
    return float(settling_costs_flat(np.array([alpha], dtype=float),
                                     np.array([beta], dtype=float), delay, threshold,
                                     gamma, delta, discrete)[0])


def _deviation(parts: list[tuple[Array, Array, Array]], chi_inf: Array, gamma: float
               ) -> list[tuple[Array, Array, Array]]:
    """Deviations ``(dchi, dchi', dF)`` from the steady state at the start of each part."""
    return [(chi - chi_inf, velocity, force - gamma * chi_inf) for chi, velocity, force in parts]


def _intersample(gamma: float, delta: float, e0: Array, dv: Array, dforce: Array,
                 s: Array) -> Array:
    """Deviation ``chi(s) - chi_inf`` a time ``s`` into a hold (analytic solution)."""
    basis = free_response(gamma, delta, s)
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
            vertex = -dv / dforce
            interior = (vertex > 0.0) & (vertex < length)
            return outside | (interior & (np.abs(e0 + 0.5 * dv * vertex) > band))
    peak = velocity_zero(gamma, delta, dv, dforce - delta * dv - gamma * e0)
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
    simulator = LoopSimulator(alpha[index], beta[index], delay, gamma, delta)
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
    in which the band can be left.  Attributes cover the stable points ``stable``.
    """

    def __init__(self, alpha: Array, beta: Array, delay: float, gamma: float, delta: float,
                 band: Array, discrete: bool):
        a, _ = closed_loop_matrices(alpha, beta, delay, gamma, delta)
        dim = a.shape[-1]
        poles = _cubic_poles(a) if dim == 3 else np.linalg.eigvals(a)
        self.stable = np.flatnonzero(np.abs(poles).max(axis=1) < 1.0)
        alpha, beta = alpha[self.stable], beta[self.stable]
        chi_inf = steady_state(alpha, gamma)
        simulator = LoopSimulator(alpha, beta, delay, gamma, delta)
        lengths = [part.length for part in simulator.schedule]
        weights = np.array([1.0] if discrete else
                           [w for length in lengths for w in (1.0, length, 0.5 * length ** 2)])
        values = np.empty((alpha.size, dim + _CHECKS, weights.size))
        for k in range(dim + _CHECKS):
            parts = _deviation(simulator.step(), chi_inf, gamma)
            values[:, k] = np.stack([q for part in parts for q in part],
                                    axis=1)[:, :weights.size]
        self.poles = poles[self.stable]
        self.coefficients, self.proven = _fit(self.poles, values, dim)
        if dim == 3 and not self.proven.all():  # closed form not accurate: LAPACK there
            retry = np.flatnonzero(~self.proven)
            self.poles[retry] = np.linalg.eigvals(a[self.stable[retry]])
            self.coefficients[retry], self.proven[retry] = _fit(self.poles[retry],
                                                                values[retry], 0)
        limit = band[self.stable] * (1.0 - _MARGIN)
        amplitude = np.abs(self.coefficients) @ weights
        amplitude[~self.proven] = 0.0
        self.horizon = self._horizon(amplitude, limit)
        late = self.horizon > _TIGHTEN
        if not discrete and late.any():  # worth a tighter bound
            amplitude[late] = self._peak_amplitude(gamma, delta, simulator.schedule, late)
            self.horizon[late] = self._horizon(amplitude[late], limit[late], late)

    def _peak_amplitude(self, gamma: float, delta: float, schedule: Sequence[SubInterval],
                        rows: NDArray[np.bool_]) -> Array:
        """Per mode ``max_s |g(s)|``, ``g = c_chi p11 + c_v p12 + c_F g1``, over every hold.

        Evaluated on ``_GRID`` times plus the interpolation margin ``h^2/8 max|g''|``,
        with ``g'' = c_F - delta g' - gamma g`` and the energy bounds
        ``|g| <= |c_chi| + s |c_v| + s^2/2 |c_F|``, ``|g'| <= gamma s |c_chi| + |c_v| +
        s |c_F|``.
        """
        peak = np.zeros((int(np.count_nonzero(rows)), self.poles.shape[1]))
        for j, part in enumerate(schedule):
            c = self.coefficients[rows][..., 3 * j:3 * j + 3]
            size = np.abs(c)
            s = np.linspace(0.0, part.length, _GRID)
            basis = free_response(gamma, delta, s)
            values = (c[..., 0, None] * basis.p11 + c[..., 1, None] * basis.p12
                      + c[..., 2, None] * basis.g1)
            length = part.length
            slope = gamma * length * size[..., 0] + size[..., 1] + length * size[..., 2]
            value = size[..., 0] + length * size[..., 1] + 0.5 * length ** 2 * size[..., 2]
            curvature = size[..., 2] + delta * slope + gamma * value
            margin = (s[1] - s[0]) ** 2 / 8.0 * curvature
            peak = np.maximum(peak, np.abs(values).max(axis=-1) + margin)
        return peak

    def _horizon(self, amplitude: Array, limit: Array,
                 rows: NDArray[np.bool_] | slice = slice(None)) -> NDArray[np.int64]:
        """Smallest ``k`` with ``sum_i M_i |lambda_i|^k <= limit`` (bisection, monotone)."""
        dim = amplitude.shape[1]
        with np.errstate(divide='ignore', invalid='ignore'):
            log_radius = np.maximum(np.log(np.abs(self.poles[rows])), -700.0)
            each = np.log(dim * amplitude / limit[:, None]) / -log_radius
            alone = np.log(amplitude / limit[:, None]) / -log_radius  # one mode's term
        high = np.nanmax(np.where(amplitude > 0, each, 0.0), axis=1, initial=0.0)
        high = np.ceil(np.clip(high, 0, 2 ** 62)).astype(np.int64)
        low = np.nanmax(np.where(amplitude > 0, alone, 0.0), axis=1, initial=0.0)
        # invariant: bound(high) <= limit < bound(low)
        low = np.minimum(np.ceil(np.clip(low, 0, 2 ** 62)).astype(np.int64) - 1, high - 1)
        open_ = np.flatnonzero(high - low > 1)
        while open_.size:
            middle = (low[open_] + high[open_]) // 2
            bound = np.sum(amplitude[open_] * np.exp(middle[:, None] * log_radius[open_]),
                           axis=1)
            ok = bound <= limit[open_]
            high[open_[ok]] = middle[ok]
            low[open_[~ok]] = middle[~ok]
            open_ = open_[high[open_] - low[open_] > 1]
        return high

    def scan(self, gamma: float, delta: float, schedule: Sequence[SubInterval], band: Array,
             discrete: bool, index: NDArray[np.int64], first: NDArray[np.int64],
             count: NDArray[np.int64], record: _LastExit) -> None:
        """Scan periods ``first_i .. first_i + count_i - 1`` of stable points ``index``.

        ``index`` numbers the stable points; ``record`` is indexed like the chunk.
        """
        width = int(count.max())
        rows = max(1, _BLOCK // (width * self.poles.shape[1]))
        nparts = 1 if discrete else len(schedule)
        for block in np.array_split(np.arange(index.size), max(1, -(-index.size // rows))):
            local = index[block]
            offset = np.arange(width)
            periods = first[block, None] + offset
            valid = offset < count[block, None]
            poles = self.poles[local, None, :]
            powers = np.cumprod(np.broadcast_to(poles, (block.size, width, poles.shape[2])),
                                axis=1) * (poles ** (first[block, None, None] - 1))
            values = (powers @ self.coefficients[local]).real
            latest = np.full(periods.shape, -1)
            for j in range(nparts):
                e0, dv, dforce = (values[..., 0], None, None) if discrete else \
                    (values[..., 3 * j], values[..., 3 * j + 1], values[..., 3 * j + 2])
                outside = _leaves_band(gamma, delta, e0, dv, dforce, schedule[j].length,
                                       band[self.stable[local], None], discrete) & valid
                latest = np.where(outside, periods * nparts + j, latest)
            best = latest.max(axis=1)
            hit = best >= 0
            column = np.argmax(latest, axis=1)
            part = np.where(hit, best % nparts, 0)
            rows_ = np.arange(block.size)
            if discrete:
                start = (values[rows_, column, 0],) * 3
            else:
                start = [values[rows_, column, 3 * part + q] for q in range(3)]
            record.update(self.stable[local], best // nparts, part, start, hit)


def _exit_time(gamma: float, delta: float, band: Array, record: _LastExit,
               schedule: Sequence[SubInterval], discrete: bool) -> Array:
    """Exact cost from the last hold leaving the band (root of the intersample solution)."""
    if discrete:
        return record.period + 1.0
    offsets = np.array([part.offset for part in schedule])[record.part]
    lengths = np.array([part.length for part in schedule])[record.part]
    e0, dv, dforce = record.start.T
    peak = velocity_zero(gamma, delta, dv, dforce - delta * dv - gamma * e0)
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
                        threshold: float, gamma: float = 0.0, delta: float = 0.0,
                        discrete: bool = False, cap: float = np.inf) -> NDArray[np.float64]:
    """Exact costs ``C`` (or ``C*``) of 1-D arrays of gain pairs; the engine of this module.

    With a finite ``cap`` the points whose response is seen outside the band at or
    after ``cap`` are not analysed further: their entry is a lower bound ``>= cap``
    (the optimum search uses this to skip hopeless points).  All other entries are
    exact, ``inf`` where unstable or without a finite final value, NaN in the
    degenerate case of an (almost) exactly repeated closed-loop pole, where the modal
    expansion does not reproduce the recursion (no proof of the horizon).
    """
    p = validate_threshold(threshold)
    schedule = hold_schedule(delay)
    alpha = np.asarray(alpha, dtype=float).ravel()
    beta = np.asarray(beta, dtype=float).ravel()
    costs = np.full(alpha.size, np.inf)
    chi_inf = steady_state(alpha, gamma)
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
        todo = todo[is_stable(alpha[todo], beta[todo], delay, gamma, delta)]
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
    todo = np.arange(modes.stable.size)
    end = modes.horizon.copy()
    window = _WINDOW
    while todo.size:
        first = np.maximum(end - window, 0)
        window = min(2 * window, _MAX_WINDOW)  # a loose bound costs O(log) windows
        modes.scan(gamma, delta, schedule, band, discrete, todo, first, end - first, record)
        searching = (record.period[modes.stable[todo]] < 0) & (first > 0)
        todo, end = todo[searching], first[searching]
    stable = modes.stable
    costs[stable] = 0.0
    found = stable[record.period[stable] >= 0]
    exits = _LastExit(found.size)
    exits.period, exits.part, exits.start = (record.period[found], record.part[found],
                                             record.start[found])
    costs[found] = _exit_time(gamma, delta, band[found], exits, schedule, discrete)
    costs[stable[~modes.proven]] = np.nan  # no proof of the horizon: no number
    return costs


def _cubic_poles(a: Array) -> NDArray[np.complex128]:
    """Eigenvalues of 3 x 3 matrices (d = 0) in closed form, polished by Newton steps.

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
    q = 2.0 * shift ** 3 - shift * c1 + c0
    root = np.sqrt((0.5 * q) ** 2 + (p / 3.0) ** 3 + 0j)
    w = np.where(np.abs(-0.5 * q + root) >= np.abs(-0.5 * q - root), -0.5 * q + root,
                 -0.5 * q - root)
    u = w ** (1.0 / 3.0)
    with np.errstate(divide='ignore', invalid='ignore'):
        v = np.where(u != 0.0, -p / (3.0 * u), 0.0)
    turn = np.exp(2j * np.pi / 3.0)
    z = np.stack([u + v, turn * u + v / turn, u / turn + turn * v], axis=1) - shift[:, None]
    with np.errstate(divide='ignore', invalid='ignore'):
        for _ in range(2):
            value = ((z + c2[:, None]) * z + c1[:, None]) * z + c0[:, None]
            slope = (3.0 * z + 2.0 * c2[:, None]) * z + c1[:, None]
            z = np.where(slope != 0.0, z - value / slope, z)
    return z


def _fit(poles: NDArray[np.complex128], values: Array, dim: int
         ) -> tuple[NDArray[np.complex128], NDArray[np.bool_]]:
    """Modal coefficients of the simulated ``values`` (points, periods, quantities).

    Fitted on the first ``size`` periods (closed-form Lagrange inverse of the
    Vandermonde matrix if ``dim == 3``, else a batched solve) and confirmed on the
    remaining ``_CHECKS`` ones: returns the coefficients and where they are confirmed.
    """
    size = poles.shape[1]
    powers = np.ones((poles.shape[0], size + _CHECKS, size), dtype=complex)
    np.cumprod(np.broadcast_to(poles[:, None, :], powers[:, 1:].shape), axis=1,
               out=powers[:, 1:])
    fitted = values[:, :size]
    if dim == 3:  # c_i = (l_j l_m y0 - (l_j + l_m) y1 + y2) / ((l_i - l_j)(l_i - l_m))
        l0, l1, l2 = poles[:, 0, None], poles[:, 1, None], poles[:, 2, None]
        y0, y1, y2 = fitted[:, 0], fitted[:, 1], fitted[:, 2]
        with np.errstate(divide='ignore', invalid='ignore'):
            coefficients = np.stack([
                (l1 * l2 * y0 - (l1 + l2) * y1 + y2) / ((l0 - l1) * (l0 - l2)),
                (l0 * l2 * y0 - (l0 + l2) * y1 + y2) / ((l1 - l0) * (l1 - l2)),
                (l0 * l1 * y0 - (l0 + l1) * y1 + y2) / ((l2 - l0) * (l2 - l1))], axis=1)
    else:
        try:
            coefficients = np.linalg.solve(powers[:, :size], fitted.astype(complex))
        except np.linalg.LinAlgError:  # an exactly repeated pole somewhere in the chunk
            coefficients = np.stack([_solve_or_nan(v, y) for v, y in
                                     zip(powers[:, :size], fitted, strict=True)])
    # The expansion must reproduce the recursion (it does to ~1e-13) on every period.
    error = np.abs((powers @ coefficients).real - values)
    scale = np.abs(values).max(axis=(1, 2))
    with np.errstate(invalid='ignore'):
        proven = np.isfinite(coefficients).all(axis=(1, 2)) & (
            error.max(axis=(1, 2)) <= _CHECK_TOLERANCE * scale)
    return coefficients, proven


def _solve_or_nan(matrix: NDArray[np.complex128], values: Array) -> NDArray[np.complex128]:
    """Solve one Vandermonde system; NaN if it is singular (repeated pole)."""
    try:
        return np.linalg.solve(matrix, values.astype(complex))
    except np.linalg.LinAlgError:
        return np.full(values.shape, np.nan, dtype=complex)
