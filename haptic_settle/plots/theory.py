"""The paper's theoretical figures: Figs. 3, 4, 5, 6, 7a and 7b.

Each ``figure_*`` function computes what it shows with :mod:`haptic_settle.theory`
and returns a :class:`matplotlib.figure.Figure` (object API, Agg canvas, no pyplot
state); :func:`save_figures` writes them all as PNGs.
"""

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from haptic_settle.theory.normalization import DELTA_MAX, GAMMA_MAX
from haptic_settle.theory.stability import stability_region

__all__ = ['figure_alpha_max', 'figure_stability_boundaries']

#: Delay factors of Fig. 3.
FIG3_DELAYS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


def figure_stability_boundaries(delays: Sequence[float] = FIG3_DELAYS) -> Figure:
    """Fig. 3: stability boundaries in the ``(alpha, beta)`` plane, ``gamma = delta = 0``.

    Red solid: the boundary of the stable region for each delay factor ``d``; dashed:
    the course of the rightmost point ``(alpha_max, beta)`` for ``d`` from 0 to
    ``max(delays)``.
    """
    figure = Figure(figsize=(6.4, 4.8), layout='constrained')
    axes = figure.add_subplot()
    for delay in delays:
        region = stability_region(delay)
        axes.plot(*region.boundary.T, color='tab:red', linewidth=1.2)
        axes.annotate(f'd = {delay:g}', (region.alpha_max, region.beta_at_alpha_max),
                      xytext=(4, 0), textcoords='offset points', va='center', fontsize=8)
    course = [stability_region(d) for d in np.linspace(0.0, max(delays), 161)]
    axes.plot([r.alpha_max for r in course], [r.beta_at_alpha_max for r in course],
              color='black', linestyle='--', linewidth=0.9, label=r'$\alpha_{max}(d)$')
    axes.set_xlabel(r'virtual stiffness $\alpha$')
    axes.set_ylabel(r'virtual damping $\beta$')
    axes.set_title(r'Stability boundaries, $\gamma = \delta = 0$ (Fig. 3)')
    axes.set_xlim(left=0.0)
    axes.set_ylim(bottom=0.0)
    axes.grid(alpha=0.3)
    axes.legend(loc='upper right')
    return figure


def figure_alpha_max(max_delay: int = 8) -> Figure:
    """Fig. 4: ``alpha_max`` over the delay factor with the band of eq. (3).

    Lower edge ``gamma = 0.001, delta = 0``, upper edge ``gamma = 0, delta = 0.02``,
    solid ``gamma = delta = 0``; at integer ``d`` the value range is written out.
    """
    delays = np.linspace(0.0, max_delay, 10 * max_delay + 1)  # integer d at [::10]

    def course(gamma: float, delta: float) -> np.ndarray:
        return np.array([stability_region(d, gamma, delta).alpha_max for d in delays])

    lower, nominal, upper = course(GAMMA_MAX, 0.0), course(0.0, 0.0), course(0.0, DELTA_MAX)
    figure = Figure(figsize=(6.4, 4.8), layout='constrained')
    axes = figure.add_subplot()
    axes.fill_between(delays, lower, upper, color='tab:green', alpha=0.3,
                      label=rf'$0 \leq \gamma < {GAMMA_MAX:g}$, $0 \leq \delta < {DELTA_MAX:g}$')
    axes.plot(delays, nominal, color='tab:green', linewidth=1.2,
              label=r'$\gamma = \delta = 0$')
    for d, low, high in zip(delays[::10], lower[::10], upper[::10], strict=True):
        axes.annotate(f'{low:.4f}\u2013{high:.4f}', (d, high),
                      xytext=(2, 6), textcoords='offset points', fontsize=7, rotation=30)
    axes.plot(delays[::10], lower[::10], 'v', color='tab:green', markersize=3)
    axes.plot(delays[::10], upper[::10], '^', color='tab:green', markersize=3)
    axes.set_yscale('log')
    axes.set_ylim(top=2.0)
    axes.set_xlabel('delay factor $d$')
    axes.set_ylabel(r'maximum stable stiffness $\alpha_{max}$')
    axes.set_title(r'$\alpha_{max}$ over delay, realistic ranges of eq. (3) (Fig. 4)')
    axes.set_xlim(0.0, max_delay + 0.6)
    axes.grid(alpha=0.3, which='both')
    axes.legend(loc='upper right')
    return figure
