"""Optimal gains for the settling-time criterion (Sect. IV.B, Table II, Fig. 6).

The continuous cost ``C`` is discontinuous: at the optimum the response enters the
band and then touches both band edges (Fig. 6: the upper edge at its global
maximum, the lower edge at the following local minimum), and a slightly different
gain pair lets one of those extrema out, which costs a whole oscillation more.
Hence the search is:

1. the paper's 251 x 251 grid over the stable region's bounding box (footnote 1),
   with the hopeless points pruned by cost bounds from nested coarse sub-grids
   (``settling_costs_flat(..., cap=...)``);
2. from the best grid points, the touching configuration: the highest and the
   lowest extremum after the band entry are put on the upper and lower edge
   (``scipy.optimize.least_squares`` on the two touching equations), shrunk by a
   relative ``1e-9`` so that the solution lies on the feasible side;
3. the exact cost of every solution is evaluated again (:mod:`.settling`) and the
   best verified point wins.

With ``passive=True`` the gains are constrained to the passive region of the plant's
damping ``delta`` (:mod:`.passivity`) as they are otherwise to the stable region: the
grid spans its bounding box, and every cost outside it is ``inf``.  The optimum then
usually lies on the region's boundary, where one more extremum leaving the band costs a
whole oscillation: the boundary (:func:`.passivity.passive_region`) is scanned and the
jumps of ``C`` along it located by bisection.

The discrete cost ``C*`` is integer valued and piecewise constant; its optimum is
searched on the grid and refined on finer grids around the best cells and around the
continuous optimum: the samples of a response settled at ``C`` are in the band from
``ceil(C)`` on, so ``C*_opt <= ceil(C_opt)``, and the optimal plateaus are so small
(about 0.5 % of the gains across) that the 251 grid alone misses them at d = 1, 3, 5, 8.
:func:`centered_optimum` then moves to the centre of the optimal plateau, the gains
that keep ``C*_opt`` under the largest relative error of both gains.
Both optima are cached per process (the comparison with an experiment and its figures
ask for the same ones) and stored on disk for the next ones (:mod:`.stored`).
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from .costmap import RESOLUTION
from .normalization import Record, validate_threshold
from .passivity import is_passive, passive_boundary, passive_region
from .response import extrema, split_delay, steady_state
from .settling import settling_costs_flat
from .stability import stability_region
from .stored import stored

__all__ = ['CenteredOptimum', 'DiscreteOptimum', 'Optimum', 'centered_optimum',
           'continuous_optimum', 'discrete_optimum', 'optimum']

#: Nested sub-grids of the 251 grid (every 25th, 5th point) that bound the optimal cost.
_COARSE = (11, 51)
#: Best grid points from which the touching configuration is solved.
_SEEDS = 6
#: Evaluations allowed per touching solve (converging ones need fewer than 15).
_MAX_EVALUATIONS = 40
#: Relative shrink of the band edges for the touching equations (feasible side).
_INSIDE = 1e-9
#: Refinement rounds and points per axis of the discrete search around the best cells.
_DISCRETE_ROUNDS = 3
_DISCRETE_LOCAL = 21
#: Half width (relative to the gains) and points per axis of the plateau map of
#: :func:`centered_optimum`; re-centred this many times while the plateau touches its edge.
_PLATEAU_SPAN = 0.03
_PLATEAU_POINTS = 121
_PLATEAU_MOVES = 4
#: Bisection steps along the passive boundary (the step in ``phi`` shrinks by 2^-50).
_EDGE_STEPS = 50
#: Smallest angle (rad) from the corner ``(0, delta)`` of the boundary scan.
_CORNER = 1e-7


@dataclass(frozen=True)
class Optimum(Record):
    """Optimal point of the continuous cost (Table II row) and the discrete optimum."""

    alpha: float
    beta: float
    cost: float
    discrete_cost: float
    chi_inf: float


@dataclass(frozen=True)
class DiscreteOptimum(Record):
    """Gains with the least discrete cost ``C*`` (Sect. VI.E, Fig. 10 stars)."""

    alpha: float
    beta: float
    discrete_cost: float


@dataclass(frozen=True)
class CenteredOptimum(Record):
    """The centre of the optimal ``C*`` plateau and how far the gains may stray from it.

    Every ``(alpha (1 + e_a), beta (1 + e_b))`` with ``hypot(e_a, e_b) < radius``
    (relative errors; to the resolution of the plateau map) keeps ``discrete_cost``.
    """

    alpha: float
    beta: float
    discrete_cost: float
    radius: float


def _costs(alpha: NDArray[np.float64], beta: NDArray[np.float64], delay: float,
           threshold: float, gamma: float, delta: float, discrete: bool = False,
           cap: float = np.inf, passive: bool = False) -> NDArray[np.float64]:
    """Return :func:`.settling.settling_costs_flat`, ``inf`` outside the passive region."""
    kind = {'gamma': gamma, 'delta': delta, 'threshold': threshold, 'discrete': discrete,
            'cap': cap}
    if not passive:
        return settling_costs_flat(alpha, beta, delay, **kind)
    costs = np.full(alpha.shape, np.inf)
    inside = is_passive(alpha, beta, delay, delta=delta)
    costs[inside] = settling_costs_flat(alpha[inside], beta[inside], delay, **kind)
    return costs


def _grid(delay: float, threshold: float, gamma: float, delta: float, discrete: bool,
          passive: bool = False) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                          NDArray[np.float64], tuple[float, float]]:
    """Return the grid points and their exact costs (inf at and above the coarse best)."""
    if passive:
        box = passive_region(delay, delta=delta).bounding_box
    else:
        box = stability_region(delay, gamma=gamma, delta=delta).bounding_box
    alpha = np.linspace(box[0], box[1], RESOLUTION)
    beta = np.linspace(box[2], box[3], RESOLUTION)
    cap = np.inf
    for size in (*_COARSE, RESOLUTION):  # nested grids: each bounds the next one's best
        step = (RESOLUTION - 1) // (size - 1)
        a, b = np.meshgrid(alpha[::step], beta[::step])
        costs = _costs(a.ravel(), b.ravel(), delay, threshold, gamma, delta, discrete, cap,
                       passive)
        costs[~(costs < cap)] = np.inf  # lower bounds of pruned points, unproven (NaN)
        if np.isfinite(costs).any():
            cap = np.min(costs) * (1.0 + 1e-12) + (0.5 if discrete else 1e-12)
    return a.ravel(), b.ravel(), costs, (alpha[1] - alpha[0], beta[1] - beta[0])


def _touching(alpha: float, beta: float, cost: float, delay: float, threshold: float,
              gamma: float, delta: float) -> NDArray[np.float64] | None:
    """Solve for the gains at which the two most extreme post-entry extrema touch the band.

    Returns the refined ``(alpha, beta)``, or None if the configuration is not found.
    """
    from scipy.optimize import least_squares  # here: see theory/stability.py, _crossings

    periods = 3 * int(np.ceil(cost)) + 8  # the post-entry extrema, Fig. 6

    def deviations(x):
        chi_inf = steady_state(x[0], gamma=gamma)
        times, chi = extrema(x[0], x[1], delay, periods, gamma=gamma, delta=delta)
        return times, (chi - chi_inf) / (threshold * chi_inf)

    times, values = deviations((alpha, beta))
    after = np.flatnonzero(times > cost)
    if after.size < 2:
        return None
    top, bottom = after[np.argmax(values[after])], after[np.argmin(values[after])]
    if values[top] <= 0.0 or values[bottom] >= 0.0:
        return None
    count = times.size

    def residual(x):
        _, v = deviations(x)
        if v.size != count:  # an extremum appeared or vanished: off the configuration
            return np.array([1.0, 1.0])
        return np.array([v[top] - (1.0 - _INSIDE), v[bottom] + (1.0 - _INSIDE)])

    solution = least_squares(residual, [alpha, beta], x_scale=[alpha, beta], xtol=1e-15,
                             ftol=1e-15, gtol=1e-15, diff_step=1e-8, max_nfev=_MAX_EVALUATIONS)
    if np.max(np.abs(solution.fun)) > 1e-9:
        return None
    return solution.x


def _boundary_costs(phi: NDArray[np.float64], delay: float, threshold: float, gamma: float,
                    delta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the passive boundary points of the directions ``phi`` and their costs ``C``.

    The points are moved inside by the relative ``_INSIDE`` (as the touching solutions).
    """
    points = passive_boundary(phi, delay, delta=delta) * (1.0 - _INSIDE)
    costs = settling_costs_flat(points[..., 0].ravel(), points[..., 1].ravel(), delay,
                                gamma=gamma, delta=delta, threshold=threshold)
    return points, np.where(np.isnan(costs), np.inf, costs).reshape(np.shape(phi))


def _boundary_optimum(delay: float, threshold: float, gamma: float, delta: float
                      ) -> tuple[float, float]:
    """Return the point of least ``C`` on the passive boundary, at a jump of ``C``.

    Along the boundary (the directions ``phi`` of :func:`.passivity.passive_boundary`)
    ``C`` falls continuously until an extremum reaches a band edge and leaves it, where
    ``C`` jumps up by an oscillation.  Between every two neighbouring directions a
    bisection in ``phi`` starts at the cheaper end and moves there whenever the middle
    costs no more, towards the other end otherwise: it ends at the jump (or the least
    cost) of that stretch, all stretches at once.
    """
    # Equal steps, and steps growing geometrically from the corner (0, delta): for small
    # delta the optimum comes close to it (beta ~ delta - alpha / 2, alpha ~ delta^2).
    corner = np.geomspace(_CORNER, np.pi, RESOLUTION)
    phi = np.union1d(np.linspace(-0.5 * np.pi, 0.5 * np.pi, RESOLUTION), 0.5 * np.pi - corner)
    _, costs = _boundary_costs(phi, delay, threshold, gamma, delta)
    first = costs[:-1] <= costs[1:]
    inner = np.where(first, phi[:-1], phi[1:])
    outer = np.where(first, phi[1:], phi[:-1])
    cost = np.minimum(costs[:-1], costs[1:])
    finite = np.isfinite(cost)
    inner, outer, cost = inner[finite], outer[finite], cost[finite]
    for _ in range(_EDGE_STEPS):
        middle = 0.5 * (inner + outer)
        value = _boundary_costs(middle, delay, threshold, gamma, delta)[1]
        better = value <= cost
        inner, outer = np.where(better, middle, inner), np.where(better, outer, middle)
        cost = np.where(better, value, cost)
    points, _ = _boundary_costs(inner[np.argmin(cost)][None], delay, threshold, gamma, delta)
    return tuple(points[0])


@lru_cache(maxsize=256)
@stored()
def continuous_optimum(delay: float, *, gamma: float = 0.0, delta: float = 0.0,
                       threshold: float = 0.02, passive: bool = False
                       ) -> tuple[float, float, float]:
    """Return ``(alpha, beta, C)`` of the least continuous cost, refined beyond the grid.

    Parameters
    ----------
    delay : float
        Delay factor ``d = t_d / T`` of the loop (sampling periods; >= 0).
    gamma, delta, threshold : float
        The plant (Table I) and the band, as in :func:`.settling.settling_cost`.
    passive : bool
        Only gains that are passive with the plant's damping ``delta``
        (:func:`.passivity.is_passive`; ``d`` whole, ``delta > 0``).

    Returns
    -------
    alpha, beta : float
        Optimal normalized gains (Table II).
    cost : float
        Their continuous cost ``C`` (eq. (4)), sampling periods.

    Raises
    ------
    ValueError
        For impossible parameters, or if no gain pair settles.
    """
    validate_threshold(threshold)
    split_delay(delay)
    a, b, costs, _ = _grid(delay, threshold, gamma, delta, discrete=False, passive=passive)
    order = np.argsort(costs)[:_SEEDS]
    order = order[np.isfinite(costs[order])]
    if not order.size:
        raise ValueError(f'no settling gains found for delay {delay!r}')
    candidates = [(a[order[0]], b[order[0]])]
    for i in order:
        refined = _touching(a[i], b[i], costs[i], delay, threshold, gamma, delta)
        if refined is not None:
            candidates.append(tuple(refined))
    if passive:
        candidates.append(_boundary_optimum(delay, threshold, gamma, delta))
    points = np.array(candidates)
    verified = _costs(points[:, 0], points[:, 1], delay, threshold, gamma, delta,
                      passive=passive)
    best = int(np.argmin(np.where(np.isnan(verified), np.inf, verified)))
    return float(points[best, 0]), float(points[best, 1]), float(verified[best])


@lru_cache(maxsize=256)
@stored(encode=DiscreteOptimum.to_dict, decode=lambda fields: DiscreteOptimum(**fields))
def discrete_optimum(delay: float, *, gamma: float = 0.0, delta: float = 0.0,
                     threshold: float = 0.02, seed: tuple[float, float] | None = None,
                     passive: bool = False) -> DiscreteOptimum:
    """Return gains with the least discrete cost ``C*`` (grid + local refinement).

    ``C*`` is piecewise constant: after the grid and the continuous optimum ``seed``
    (``(alpha, beta)``; computed when not given), finer grids of
    ``_DISCRETE_LOCAL``^2 points over the cells around every point that reaches the
    least value are searched, ``_DISCRETE_ROUNDS`` times.  The point returned may lie
    on the edge of the optimal plateau; :func:`centered_optimum` gives its centre.

    Parameters
    ----------
    delay, gamma, delta, threshold : float
        As in :func:`continuous_optimum`.
    seed : (float, float), optional
        ``(alpha, beta)`` of the continuous optimum, if already known.
    passive : bool
        As in :func:`continuous_optimum`.

    Returns
    -------
    DiscreteOptimum
        Gains and their ``C*`` (samples).
    """
    validate_threshold(threshold)
    split_delay(delay)
    a, b, costs, (da, db) = _grid(delay, threshold, gamma, delta, discrete=True,
                                  passive=passive)
    if seed is None:
        seed = continuous_optimum(delay, gamma=gamma, delta=delta, threshold=threshold,
                                  passive=passive)[:2]
    seed_cost = _costs(np.array([seed[0]]), np.array([seed[1]]), delay, threshold, gamma,
                       delta, discrete=True, passive=passive)
    a, b = np.append(seed[0], a), np.append(seed[1], b)
    costs = np.append(np.where(np.isnan(seed_cost), np.inf, seed_cost), costs)
    best = np.min(costs)
    if not np.isfinite(best):
        raise ValueError(f'no settling gains found for delay {delay!r}')
    for _ in range(_DISCRETE_ROUNDS):
        winners = np.flatnonzero(costs == best)[:_SEEDS]
        offsets = np.linspace(-1.0, 1.0, _DISCRETE_LOCAL)
        local_a = (a[winners, None, None] + da * offsets[None, None, :]).ravel()
        local_b = (b[winners, None, None] + db * offsets[None, :, None]).ravel()
        local = _costs(local_a, local_b, delay, threshold, gamma, delta, discrete=True,
                       cap=best + 0.5, passive=passive)
        local[np.isnan(local)] = np.inf
        a, b, costs = np.append(a[winners], local_a), np.append(b[winners], local_b), \
            np.append(costs[winners], local)
        best = np.min(costs)
        da, db = da / (_DISCRETE_LOCAL - 1), db / (_DISCRETE_LOCAL - 1)
    i = int(np.argmin(costs))
    return DiscreteOptimum(float(a[i]), float(b[i]), float(costs[i]))


def optimum(delay: float, *, gamma: float = 0.0, delta: float = 0.0,
            threshold: float = 0.02) -> Optimum:
    """Optimal point of the settling-time criterion (Table II, Fig. 6).

    Parameters
    ----------
    delay : float
        Delay factor ``d = t_d / T``.
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.
    threshold : float
        Band as a fraction of the step (0.01, 0.02, 0.05 in Table II).

    Returns
    -------
    Optimum
        ``alpha``, ``beta`` and ``cost`` (continuous ``C``, eq. (4)) of the refined
        optimum, ``discrete_cost`` (the least ``C*``, :func:`discrete_optimum`) and
        ``chi_inf = 1 / (alpha + gamma)``.
    """
    alpha, beta, cost = continuous_optimum(delay, gamma=gamma, delta=delta, threshold=threshold)
    discrete = discrete_optimum(delay, gamma=gamma, delta=delta, threshold=threshold,
                                seed=(alpha, beta))
    return Optimum(alpha, beta, cost, discrete.discrete_cost,
                   float(steady_state(alpha, gamma=gamma)))


def centered_optimum(delay: float, *, gamma: float = 0.0, delta: float = 0.0,
                     threshold: float = 0.02) -> CenteredOptimum:
    """Return the gains at the centre of the least-``C*`` plateau (robust optimal gains).

    The optimal ``C*`` holds on small islands of the gain plane (Fig. 10 stars; about
    0.5 % of the gains across for d = 2..8), and the point of :func:`discrete_optimum`
    may sit on an island's edge, where a gain or model error of 1e-6 costs a sample.
    This maps ``C*`` on a ``_PLATEAU_POINTS``^2 grid of relative deviations
    ``+-_PLATEAU_SPAN`` around it and returns the point of the island farthest from
    any other cost (Euclidean distance transform, ``scipy.ndimage``), re-centring the
    map while the island reaches its edge.

    Parameters
    ----------
    delay, gamma, delta, threshold : float
        As in :func:`continuous_optimum`.

    Returns
    -------
    CenteredOptimum
        Gains, their ``C*`` (samples) and the relative ``radius`` that keeps it.
    """
    from scipy.ndimage import distance_transform_edt  # here: see theory/stability.py, _crossings

    found = discrete_optimum(delay, gamma=gamma, delta=delta, threshold=threshold)
    best = found.discrete_cost
    alpha, beta = found.alpha, found.beta
    relative = np.linspace(-_PLATEAU_SPAN, _PLATEAU_SPAN, _PLATEAU_POINTS)
    step = relative[1] - relative[0]
    for _ in range(_PLATEAU_MOVES):
        a, b = np.meshgrid(alpha * (1.0 + relative), beta * (1.0 + relative))
        costs = settling_costs_flat(a.ravel(), b.ravel(), delay, gamma=gamma, delta=delta,
                                    threshold=threshold, discrete=True,
                                    cap=best + 0.5).reshape(a.shape)
        plateau = costs == best
        # Padding: the map's edge counts as "other cost" (the plateau may go on beyond it).
        distance = distance_transform_edt(np.pad(plateau, 1))[1:-1, 1:-1]
        row, column = np.unravel_index(int(np.argmax(distance)), distance.shape)
        alpha, beta = float(a[row, column]), float(b[row, column])
        if distance[row, column] < min(row, column, _PLATEAU_POINTS - 1 - row,
                                       _PLATEAU_POINTS - 1 - column) + 1:
            break
    return CenteredOptimum(alpha, beta, best, float(distance[row, column] * step))
