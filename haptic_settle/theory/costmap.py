"""Settling-cost maps over the (alpha, beta) plane and the optimal curves of Fig. 5.

The map is the paper's grid (footnote 1): 251 x 251 equally spaced points over the
bounding box of the stable region, each with the exact cost ``C`` (eq. (4)) or the
discrete cost ``C*`` of :mod:`.settling`.  The whole grid is one batched numpy
computation (:func:`settling_costs`).
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .settling import settling_costs_flat
from .stability import stability_region

__all__ = ['CostMap', 'OptimalCurves', 'RESOLUTION', 'cost_map', 'settling_costs']

#: Grid points per axis of the paper's cost maps (footnote 1).
RESOLUTION = 251


def settling_costs(alpha: ArrayLike, beta: ArrayLike, delay: float, *, gamma: float = 0.0,
                   delta: float = 0.0, threshold: float = 0.02, discrete: bool = False
                   ) -> NDArray[np.float64]:
    """Exact settling costs ``C`` (eq. (4)) or ``C*`` for arrays of gains (broadcasting).

    Parameters
    ----------
    alpha, beta : array_like
        Normalized virtual stiffness and damping (Table I), broadcast together.
    delay : float
        Delay factor ``d = t_d / T`` (rational or real, >= 0).
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.
    threshold : float
        Band as a fraction of the step, in (0, 1).
    discrete : bool
        ``C*`` from the samples instead of the continuous ``C``.

    Returns
    -------
    ndarray
        Costs in sampling periods, shape ``broadcast(alpha, beta).shape``; ``inf``
        where the loop is unstable or never settles.
    """
    alpha, beta = np.broadcast_arrays(np.asarray(alpha, dtype=float),
                                      np.asarray(beta, dtype=float))
    costs = settling_costs_flat(alpha.ravel(), beta.ravel(), delay, gamma=gamma, delta=delta,
                                threshold=threshold, discrete=discrete)
    return costs.reshape(alpha.shape)


@dataclass(frozen=True)
class OptimalCurves:
    """The two optimal curves of Fig. 5.

    ``beta_of_alpha[i]`` is the best damping for stiffness ``alpha[i]`` (solid curve),
    with cost ``cost_of_alpha[i]``; ``alpha_of_beta[j]`` the best stiffness for damping
    ``beta[j]`` (dashed curve), cost ``cost_of_beta[j]``.  NaN where a row or column
    has no finite cost.
    """

    alpha: NDArray[np.float64]
    beta_of_alpha: NDArray[np.float64]
    cost_of_alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    alpha_of_beta: NDArray[np.float64]
    cost_of_beta: NDArray[np.float64]


@dataclass(frozen=True)
class CostMap:
    """Costs on a grid: ``costs[j, i]`` belongs to ``(alpha[i], beta[j])``."""

    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    costs: NDArray[np.float64]
    delay: float
    gamma: float
    delta: float
    threshold: float
    discrete: bool

    def best(self) -> tuple[float, float, float]:
        """Return ``(alpha, beta, cost)`` of the lowest cost on the grid (inf if none).

        Returns
        -------
        alpha, beta, cost : float
            The grid point of least cost (periods); nan, nan, inf if none settles.
        """
        if not np.isfinite(self.costs).any():
            return float('nan'), float('nan'), float('inf')
        j, i = np.unravel_index(np.argmin(self.costs), self.costs.shape)
        return float(self.alpha[i]), float(self.beta[j]), float(self.costs[j, i])

    def optimal_curves(self) -> OptimalCurves:
        """Best beta for each alpha and best alpha for each beta (Fig. 5).

        Returns
        -------
        OptimalCurves
            Solid and dashed curves of Fig. 5 with their costs.
        """
        finite = np.isfinite(self.costs)

        def along(axis, values):
            masked = np.where(finite, self.costs, np.inf)
            index = np.argmin(masked, axis=axis)
            cost = np.min(masked, axis=axis)
            best = np.where(np.isfinite(cost), values[index], np.nan)
            return best, np.where(np.isfinite(cost), cost, np.nan)

        beta_of_alpha, cost_of_alpha = along(0, self.beta)
        alpha_of_beta, cost_of_beta = along(1, self.alpha)
        return OptimalCurves(self.alpha, beta_of_alpha, cost_of_alpha, self.beta,
                             alpha_of_beta, cost_of_beta)


def cost_map(delay: float, *, gamma: float = 0.0, delta: float = 0.0, threshold: float = 0.02,
             discrete: bool = False, resolution: int = RESOLUTION,
             box: tuple[float, float, float, float] | None = None) -> CostMap:
    """Cost map of Fig. 5 (or Fig. 9 with ``discrete``) on the stable region's box.

    Parameters
    ----------
    delay, gamma, delta, threshold, discrete
        As in :func:`settling_costs`.
    resolution : int
        Grid points per axis, edges included (footnote 1: 251).
    box : (alpha_min, alpha_max, beta_min, beta_max), optional
        Grid extent; default the bounding box of
        :func:`.stability.stability_region`.

    Returns
    -------
    CostMap
        ``costs[j, i]`` at ``(alpha[i], beta[j])``, in sampling periods.
    """
    if resolution < 2:
        raise ValueError(f'resolution must be >= 2, got {resolution!r}')
    if box is None:
        box = stability_region(delay, gamma=gamma, delta=delta).bounding_box
    alpha = np.linspace(box[0], box[1], resolution)
    beta = np.linspace(box[2], box[3], resolution)
    costs = settling_costs(alpha[None, :], beta[:, None], delay, gamma=gamma, delta=delta,
                           threshold=threshold, discrete=discrete)
    return CostMap(alpha, beta, costs, delay=float(delay), gamma=float(gamma),
                   delta=float(delta), threshold=float(threshold), discrete=bool(discrete))
