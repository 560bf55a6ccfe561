"""The linear rule of thumb between delay and optimal settling time (Sect. V, Fig. 7).

Eq. (6): ``C~(d) = C~(0) (d + 1)``, with the slope ``C0 = C~(0) = C_opt(32) / 33``
(Table II, last column); eq. (7): the relative error
``rho(d) = (C_opt(d) - C~(d)) / C_opt(d)``; eq. (8): the decisive total time
``t_total = t_d + T``, so that the optimal settling time is about ``C0 t_total``.
All optima are those of :func:`.optimum.continuous_optimum` (``gamma = delta = 0``
unless given).
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .normalization import validate_threshold
from .optimum import continuous_optimum

__all__ = ['REFERENCE_DELAY', 'Rule', 'linear_rule', 'max_delay', 'optimal_cost', 'slope',
           't_total']

#: Delay factor from which the slope C0 of eq. (6) is taken (Sect. V).
REFERENCE_DELAY = 32


def optimal_cost(delay: float, *, gamma: float = 0.0, delta: float = 0.0,
                 threshold: float = 0.02) -> float:
    """Return ``C_opt(d)``, the least continuous cost at delay factor ``d`` (cached).

    Parameters
    ----------
    delay, gamma, delta, threshold : float
        As in :func:`.optimum.continuous_optimum`.

    Returns
    -------
    float
        ``C_opt(d)`` in sampling periods (Table II, Fig. 7).
    """
    return _optimal_cost(float(delay), float(threshold), float(gamma), float(delta))


@lru_cache(maxsize=256)
def _optimal_cost(delay: float, threshold: float, gamma: float, delta: float) -> float:
    """Cache of :func:`optimal_cost` keyed by the four numbers."""
    return continuous_optimum(delay, gamma=gamma, delta=delta, threshold=threshold)[2]


def slope(*, threshold: float = 0.02) -> float:
    """Return ``C0 = C_opt(32) / 33`` of eq. (6) (Table II: 5.812, 4.896, 3.772).

    Parameters
    ----------
    threshold : float
        Settling band as a fraction of the step, in (0, 1) (0.02: the 2 % criterion).

    Returns
    -------
    float
        ``C0`` in sampling periods per sampling period of ``d + 1``.
    """
    return (optimal_cost(REFERENCE_DELAY, threshold=validate_threshold(threshold))
            / (REFERENCE_DELAY + 1))


@dataclass(frozen=True)
class Rule:
    """Eq. (6) and (7) for one threshold: ``costs[i] = C_opt(delays[i])``, ``rho[i]``."""

    threshold: float
    C0: float  # noqa: N815 (the paper's symbol)
    delays: tuple[int, ...]
    costs: tuple[float, ...]
    rho: tuple[float, ...]

    def to_dict(self) -> dict:
        """Return the rule as a JSON-ready dict.

        Returns
        -------
        dict
            ``threshold``, ``C0``, ``delays``, ``costs``, ``rho``.
        """
        return {'threshold': self.threshold, 'C0': self.C0, 'delays': list(self.delays),
                'costs': list(self.costs), 'rho': list(self.rho)}


def linear_rule(*, threshold: float = 0.02, delays: tuple[int, ...] = tuple(range(9))) -> Rule:
    """Return the rule of Fig. 7: ``C0``, ``C_opt(d)`` and ``rho(d)`` (eq. (7)).

    Parameters
    ----------
    threshold : float
        Settling band as a fraction of the step, in (0, 1) (0.02: the 2 % criterion).
    delays : tuple of int
        Delay factors ``d`` at which ``C_opt`` and ``rho`` are computed.

    Returns
    -------
    Rule
        ``C0``, ``C_opt(d)`` and ``rho(d)`` (eqs. (6), (7)).
    """
    threshold = validate_threshold(threshold)
    c0 = slope(threshold=threshold)
    costs = tuple(optimal_cost(float(d), threshold=threshold) for d in delays)
    rho = tuple((c - c0 * (d + 1)) / c for d, c in zip(delays, costs, strict=True))
    return Rule(threshold, c0, tuple(delays), costs, rho)


def t_total(*, period: float, delay_s: float) -> float:
    """Eq. (8): the decisive time ``t_total = t_d + T`` (s).

    Parameters
    ----------
    period : float
        Sampling period ``T`` (s); > 0.
    delay_s : float
        Total loop delay ``t_d`` (s); >= 0.

    Returns
    -------
    float
        ``t_total`` (s).
    """
    if not (np.isfinite(delay_s) and np.isfinite(period)) or delay_s < 0.0 or period <= 0.0:
        raise ValueError(f'need delay >= 0 and period > 0, got {delay_s!r}, {period!r}')
    return delay_s + period


def max_delay(target_cost: float, *, gamma: float = 0.0, delta: float = 0.0,
              threshold: float = 0.02) -> float:
    """Largest delay factor ``d`` whose optimal cost still meets ``target_cost`` periods.

    The inverse question of the rule: solves ``C_opt(d) = target_cost`` over real
    ``d >= 0`` (``brentq``; ``C_opt`` increases with ``d``), bracketed by the rule's
    estimate ``target_cost / C0 - 1``.  Raises ValueError if even ``d = 0`` misses it.

    Parameters
    ----------
    target_cost : float
        Settling time to meet, in sampling periods; > 0.
    gamma, delta, threshold : float
        As in :func:`optimal_cost`.

    Returns
    -------
    float
        The delay factor ``d`` (sampling periods) with ``C_opt(d) = target_cost``.
    """
    from scipy.optimize import brentq  # here: see theory/stability.py, _crossings

    if not np.isfinite(target_cost) or target_cost <= 0.0:
        raise ValueError(f'target cost must be finite and > 0, got {target_cost!r}')
    threshold = validate_threshold(threshold)

    def excess(d):
        return optimal_cost(float(d), gamma=gamma, delta=delta, threshold=threshold) - target_cost

    if excess(0.0) > 0.0:
        reachable = optimal_cost(0.0, gamma=gamma, delta=delta, threshold=threshold)
        raise ValueError(f'settling in {target_cost} periods is not reachable even without '
                         f'delay (C_opt(0) = {reachable:.4g})')
    high = max(target_cost / slope(threshold=threshold) - 1.0, 0.5)
    while excess(high) <= 0.0:
        high *= 1.5
    return float(brentq(excess, 0.0, high, xtol=1e-4))
