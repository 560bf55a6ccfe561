"""Figures 8, 9 and 10 of the paper from an analyzed bag (matplotlib object API, PNG).

The theory is drawn for the *selected* model of the analysis (docs/models.md): the
estimated rigid model (the paper's, the plant of the momentum balance), or the model the
identification selected (:class:`ModelCurves`), with the estimated rigid one beside it
(grey, dashed).  Every curve's label names its model.

- Fig. 8: stability boundaries in the (K, B) plane per total delay, theory (left) and
  experiment (right: largest stable K for each tested B; disturbed trials, left out, as
  red diamonds).
- Fig. 9 (one per delay): discrete cost maps ``C*`` with contour lines every 10
  samples and the optimum marked (blue plus), the selected model's (left: 251 x 251 grid
  over the bounding box of the stable region, footnote 1; ``theory.costmap.cost_map``
  for the rigid model, ``theory.general.loop_cost_map`` for another) and the experiment's
  (right: each trial a dot, disturbed trials as red diamonds, left out; the selected
  model's boundary and optimum in red); below, the front view (smallest cost for each K).
- Fig. 10: optimal costs over the total delay: experiment (blue plus), the selected
  model's discrete optima (red crosses, when it is not the estimated rigid one), the
  rigid model's discrete optima for ``delta = 0`` (green stars), its continuous optimum
  for ``delta = 0`` (solid) and for the estimated damping (dashed), and the linear rule
  ``C0 (d + 1)`` (eq. 6, dotted).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

from haptic_settle.records.comparison import DelayComparison
from haptic_settle.records.plant import PlantEstimate
from haptic_settle.theory import costmap, general, optimum, rule, stability
from haptic_settle.theory.plants import Plant
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.tri import Triangulation
import numpy as np

__all__ = ['CONTOUR_STEP', 'ESTIMATED', 'ModelCurves', 'figure_8', 'figure_9', 'figure_10',
           'write_figures']

#: Cost difference between two contour lines, in samples (Fig. 9).
CONTOUR_STEP = 10
#: Contour lines drawn at most (the costs near the boundary grow without bound).
MAX_LINES = 25
#: Triangles of the trial mesh longer than this many median edges are not contoured.
MESH_EDGES = 3.0
#: How the labels name the estimated rigid model (docs/models.md).
ESTIMATED = 'estimated rigid'
#: The estimated rigid model's colour beside a selected model.
BESIDE = '0.55'


@dataclass(frozen=True)
class ModelCurves:
    """The selected model of an analysis, when it is not the estimated rigid one.

    Attributes
    ----------
    label : str
        How the figures name it: ``'<source> <model>'``, e.g. ``'identified flexible'``.
    plant : RigidPlant or FlexiblePlant
        Its plant (SI units), for :mod:`haptic_settle.theory.general`.
    theory : dict
        Per total delay the analysis' theory of this model: ``boundary`` (``[[K, B],
        ...]``), ``K_opt``, ``B_opt``, ``Cstar_opt`` (or ``error``), as in
        ``results['identification']['predictions']['theory']``.
    """

    label: str
    plant: Plant
    theory: dict[int, dict] = field(default_factory=dict)

    def at(self, delay: int) -> dict | None:
        """Return the theory at a total delay (None where it has none)."""
        found = self.theory.get(delay)
        return found if found and 'boundary' in found else None


def _gains(plant: PlantEstimate, alpha, beta):
    """``(K, B)`` of normalized gains for the estimated plant (eq. 5)."""
    return (np.asarray(alpha) * plant.inertia / plant.period ** 2,
            np.asarray(beta) * plant.inertia / plant.period)


def _colors(count: int):
    """Return ``count`` colours of the viridis map, one per delay."""
    return colormaps['viridis'](np.linspace(0.0, 0.9, max(count, 1)))


def _estimated_text(plant: PlantEstimate) -> str:
    """Return the estimated rigid model's parameters for a title."""
    damping = plant.delta * (plant.inertia or 0.0) / plant.period
    return f'I = {plant.inertia or math.nan:.4g} kg m², b = {damping:.3g} Nms/rad, k = 0'


def figure_8(plant: PlantEstimate, comparisons: list[DelayComparison], path: Path,
             selected: ModelCurves | None = None) -> Path:
    """Stability boundaries, theory (left) and experiment (right), per total delay.

    Parameters
    ----------
    plant, comparisons, selected
        As in :func:`figure_10`.
    path : Path
        The PNG to write.

    Returns
    -------
    Path
        ``path``, for :func:`write_figures`.
    """
    fig = Figure(figsize=(11, 4.6))
    left, right = fig.subplots(1, 2, sharex=True, sharey=True)
    boundaries = 0
    for color, comparison in zip(_colors(len(comparisons)), comparisons, strict=True):
        label = f'd = {comparison.total_delay_ticks}'
        theory = selected.at(comparison.total_delay_ticks) if selected else None
        if theory:
            boundary = np.asarray(theory['boundary'])
            left.plot(boundary[:, 0], boundary[:, 1], color=color,
                      label=f'{label}, {selected.label}')
        if plant.inertia:
            region = stability.stability_region(comparison.total_delay_ticks, delta=plant.delta)
            stiffness, damping = _gains(plant, region.boundary[:, 0], region.boundary[:, 1])
            left.plot(stiffness, damping, '--' if selected else '-', color=color,
                      label=f'{label}, {ESTIMATED}')
        # A B whose largest tested K was stable has no boundary in the data: left out.
        rows = [r for r in comparison.boundary
                if r['K_max_stable'] is not None and r['K_min_unstable'] is not None]
        if rows:
            right.plot([r['K_max_stable'] for r in rows], [r['B'] for r in rows], '.-',
                       color=color, label=label)
            boundaries += 1
        _plot_disturbed(right, comparison, label)
    left.set_title(f'theory: {selected.label} (solid), {ESTIMATED} (dashed)\n'
                   f'{ESTIMATED}: {_estimated_text(plant)}' if selected else
                   f'theory: {ESTIMATED} ({_estimated_text(plant)})', fontsize=10)
    right.set_title('experiment (largest stable K per B)')
    if not boundaries:
        right.text(0.5, 0.5, 'no B with an unstable trial above a stable one:\n'
                   'the boundary was not reached', ha='center', transform=right.transAxes)
    for axes in (left, right):
        axes.set_xlabel('K (Nm/rad)')
        axes.grid(alpha=0.3)
        axes.set_xlim(left=0.0)
        axes.set_ylim(bottom=0.0)
        if axes.lines:
            axes.legend(fontsize=8, loc='upper right')
    left.set_ylabel('B (Nms/rad)')
    fig.suptitle('Fig. 8: stability boundaries for the total delays tested')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _plot_disturbed(axes, comparison: DelayComparison, label: str = '') -> None:
    """Mark the disturbed trials (not the paper's loop, left out of the results)."""
    disturbed = [m for m in comparison.measurements if m.disturbed]
    if disturbed:
        axes.plot([m.stiffness for m in disturbed], [m.damping for m in disturbed], 'D',
                  mfc='none', mec='tab:red', markersize=6, mew=1.2,
                  label=f'disturbed trial, left out{", " + label if label else ""} '
                        f'({len(disturbed)})')


def _levels(costs: np.ndarray) -> np.ndarray:
    """Contour levels every CONTOUR_STEP samples from the best cost, at most MAX_LINES."""
    finite = costs[np.isfinite(costs)]
    if not finite.size:
        return np.array([CONTOUR_STEP])
    low = CONTOUR_STEP * (np.floor(finite.min() / CONTOUR_STEP) + 1)
    high = min(float(finite.max()), low + CONTOUR_STEP * (MAX_LINES - 1))
    return np.arange(low, high + CONTOUR_STEP / 2, CONTOUR_STEP)


def _theory_map(plant: PlantEstimate, delay: float, threshold: float):
    """``(K, B, C*)`` on the discrete cost map over the stable region's bounding box."""
    grid = costmap.cost_map(delay, delta=plant.delta, threshold=threshold, discrete=True)
    stiffness, damping = _gains(plant, *np.meshgrid(grid.alpha, grid.beta))
    return stiffness, damping, np.asarray(grid.costs, dtype=float)


def _trial_mesh(stiffness: np.ndarray, damping: np.ndarray) -> Triangulation:
    """Delaunay mesh of the settled trials, made on axes scaled to equal range.

    K steps (hundreds of Nm/rad) and B steps (1 Nms/rad) differ by orders of magnitude;
    triangles longer than a few typical edges (bridging untested or unstable gaps) are
    masked, so that the contour lines stay inside the tested region.
    """
    scaled = Triangulation(stiffness / np.ptp(stiffness), damping / np.ptp(damping))
    corners = np.stack((scaled.x[scaled.triangles], scaled.y[scaled.triangles]), axis=-1)
    edges = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=-1).max(axis=1)
    mesh = Triangulation(stiffness, damping, scaled.triangles)
    mesh.set_mask(edges > MESH_EDGES * np.median(edges))
    return mesh


def figure_9(plant: PlantEstimate, comparison: DelayComparison, threshold: float,
             path: Path, selected: ModelCurves | None = None) -> Path:
    """Theoretical and experimental cost maps at one total delay, with front views (Fig. 9).

    Parameters
    ----------
    plant : PlantEstimate
        The estimated plant (inertia in kg m^2, normalized damping ``delta``).
    comparison : DelayComparison
        The trials and the optimum at this total delay.
    threshold : float
        Settling band as a fraction of the step.
    path : Path
        Where the PNG goes (overwritten).
    selected : ModelCurves, optional
        The selected model when it is not the estimated rigid one: its cost map on the
        left (the estimated rigid boundary and optimum in grey beside it), its boundary
        and optimum on the experiment's map (red).

    Returns
    -------
    Path
        ``path``.
    """
    delay = comparison.total_delay_ticks
    fig = Figure(figsize=(11, 6.8))
    axes = fig.subplots(2, 2, sharex='col', gridspec_kw={'height_ratios': [3, 1.3]})
    (theory_map, experiment_map), (theory_front, experiment_front) = axes
    k_limit = b_limit = 0.0
    theory = selected.at(delay) if selected else None
    if theory:
        k_limit, b_limit = _draw_model_map(selected, theory, delay, plant.period, threshold,
                                           theory_map, theory_front)
        title = f'theory: {selected.label}, d = {delay}'
    elif selected:
        why = selected.theory.get(delay, {}).get('error', 'no theory')
        title = f'theory: {selected.label}, d = {delay}: {why}'
    else:
        title = (f'theory: {ESTIMATED}, d = {delay} (I = {plant.inertia or math.nan:.4g} kg m², '
                 f'δ = {plant.delta:.3g})')
    if plant.inertia:
        extent = _draw_theory_map(plant, delay, threshold, theory_map, theory_front,
                                  beside=selected is not None)
        k_limit, b_limit = max(k_limit, extent[0]), max(b_limit, extent[1])
    _draw_trials(comparison, experiment_map, experiment_front)
    if theory:
        boundary = np.asarray(theory['boundary'])
        experiment_map.plot(boundary[:, 0], boundary[:, 1], '--', color='tab:red',
                            label=f'{selected.label}: boundary')
        experiment_map.plot(theory['K_opt'], theory['B_opt'], 'x', color='tab:red',
                            markersize=11, mew=2,
                            label=f'{selected.label}: C*_opt = {theory["Cstar_opt"]:.0f}')
    measurements = comparison.measurements
    k_limit = max(k_limit, max(m.stiffness for m in measurements))
    b_limit = max(b_limit, max(m.damping for m in measurements))
    theory_map.set_title(title, fontsize=10)
    stuck = f', {comparison.stuck_trials} of them stuck' if comparison.stuck_trials else ''
    experiment_map.set_title(f'experiment, d = {delay} ({comparison.trials} trials, '
                             f'{comparison.stable_trials} stable{stuck})', fontsize=10)
    best = (theory or {}).get('Cstar_opt') or comparison.theory_Cstar_opt or 0.0
    for top, bottom in ((theory_map, theory_front), (experiment_map, experiment_front)):
        top.set_ylabel('B (Nms/rad)')
        top.set_xlim(0.0, k_limit * 1.02 or 1.0)
        top.set_ylim(0.0, b_limit * 1.05 or 1.0)
        top.legend(fontsize=8, loc='upper right')
        top.grid(alpha=0.3)
        bottom.set_xlabel('K (Nm/rad)')
        bottom.set_ylabel('min C* (samples)')
        bottom.grid(alpha=0.3)
        bottom.set_ylim(0.0, 6.0 * max(comparison.Cstar_opt or 0.0, best, 10.0))
    fig.suptitle(f'Fig. 9: {threshold:.0%} discrete settling cost C*, contour lines every '
                 f'{CONTOUR_STEP} samples')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _draw_contours(stiffness: np.ndarray, damping: np.ndarray, costs: np.ndarray, top,
                   bottom, color: str) -> None:
    """Draw a cost map's contour lines (top) and its front view, least cost per K (bottom)."""
    shown = np.where(np.isfinite(costs), costs, np.nan)
    lines = top.contour(stiffness, damping, shown, levels=_levels(costs), cmap='viridis',
                        linewidths=0.8)
    top.clabel(lines, lines.levels[:6], fontsize=7, fmt='%d')
    front = np.min(np.where(np.isfinite(costs), costs, np.inf), axis=0)
    front[~np.isfinite(front)] = np.nan  # columns without a settling pair
    bottom.plot(stiffness[0], front, color=color)


def _draw_model_map(selected: ModelCurves, theory: dict, delay: int, period: float,
                    threshold: float, top, bottom) -> tuple[float, float]:
    """Draw the selected model's cost map and front view; return its K, B extent."""
    loop = general.delayed_loop(selected.plant, float(delay), period)
    k_axis, b_axis, costs = general.loop_cost_map(loop, threshold)
    stiffness, damping = np.meshgrid(k_axis, b_axis)
    _draw_contours(stiffness, damping, np.asarray(costs, dtype=float), top, bottom,
                   'tab:green')
    top.plot(theory['K_opt'], theory['B_opt'], 'b+', markersize=14, mew=2,
             label=f'{selected.label}: C*_opt = {theory["Cstar_opt"]:g}')
    bottom.plot(theory['K_opt'], theory['Cstar_opt'], 'b+', markersize=12, mew=2)
    return float(k_axis.max()), float(b_axis.max())


def _draw_theory_map(plant: PlantEstimate, delay: float, threshold: float, top, bottom,
                     beside: bool = False) -> tuple[float, float]:
    """Draw the estimated rigid model's map (top) and front view (bottom); return its extent.

    ``beside``: another model is selected; draw only this one's boundary, optimum and
    front view, in grey.
    """
    best = optimum.discrete_optimum(delay, delta=plant.delta, threshold=threshold)
    k_best, b_best = _gains(plant, best.alpha, best.beta)
    label = f'{ESTIMATED}: C*_opt = {best.discrete_cost:g}'
    if beside:
        region = stability.stability_region(delay, delta=plant.delta)
        stiffness, damping = _gains(plant, region.boundary[:, 0], region.boundary[:, 1])
        top.plot(stiffness, damping, '--', color=BESIDE, label=f'{ESTIMATED}: boundary')
        top.plot(k_best, b_best, '+', color=BESIDE, markersize=12, mew=2, label=label)
        bottom.plot(k_best, best.discrete_cost, '+', color=BESIDE, markersize=10, mew=2)
        return float(stiffness.max()), float(damping.max())
    stiffness, damping, costs = _theory_map(plant, delay, threshold)
    _draw_contours(stiffness, damping, costs, top, bottom, 'tab:green')
    top.plot(k_best, b_best, 'b+', markersize=14, mew=2, label=label)
    bottom.plot(k_best, best.discrete_cost, 'b+', markersize=12, mew=2)
    return float(stiffness.max()), float(damping.max())


def _draw_trials(comparison: DelayComparison, top, bottom) -> None:
    """Draw the trials' costs as a map (top) and the best per K (bottom)."""
    measurements = comparison.measurements
    stable = [m for m in measurements if m.stable and not m.disturbed]
    unstable = [m for m in measurements if not m.bounded and not m.left_out]
    outside = [m for m in measurements if m.bounded and not m.stable and not m.left_out]
    _plot_disturbed(top, comparison)
    if unstable:
        top.plot([m.stiffness for m in unstable], [m.damping for m in unstable],
                 'x', color='0.6', markersize=3, label='unstable / not settled')
    if outside:
        top.plot([m.stiffness for m in outside], [m.damping for m in outside],
                 's', color='tab:orange', markersize=3, label='stuck outside the band')
    if not stable:
        return
    k = np.array([m.stiffness for m in stable])
    b = np.array([m.damping for m in stable])
    c = np.array([m.Cstar for m in stable])
    top.plot(k, b, '.', color='tab:green', markersize=4, label='settled trial')
    if len(stable) >= 3 and np.ptp(k) > 0 and np.ptp(b) > 0:
        lines = top.tricontour(_trial_mesh(k, b), c, levels=_levels(c), cmap='viridis',
                               linewidths=0.8)
        top.clabel(lines, lines.levels[:6], fontsize=7, fmt='%d')
    top.plot(comparison.K_opt, comparison.B_opt, 'b+', markersize=14, mew=2,
             label=f'measured optimum C* = {comparison.Cstar_opt:g}')
    for value in np.unique(k):
        bottom.plot(value, c[k == value].min(), '.', color='tab:green')
    bottom.plot(comparison.K_opt, comparison.Cstar_opt, 'b+', markersize=12, mew=2)


def figure_10(plant: PlantEstimate, comparisons: list[DelayComparison], threshold: float,
              path: Path, selected: ModelCurves | None = None) -> Path:
    """Optimal costs over the total delay: experiment against theory and the linear rule.

    Parameters
    ----------
    plant : PlantEstimate
        The estimated plant (period in s, inertia in kg m^2, damping in Nms/rad).
    comparisons : list of DelayComparison
        One per total delay.
    threshold : float
        Settling band as a fraction of the step, in (0, 1).
    path : Path
        The PNG to write.
    selected : ModelCurves, optional
        The selected model when it is not the estimated rigid one: its discrete optima
        over the delays (the analysis' at the tested delays, computed at the others).

    Returns
    -------
    Path
        ``path``.
    """
    top = max([8] + [c.total_delay_ticks for c in comparisons])
    delays = np.arange(0, top + 1)
    fig = Figure(figsize=(7.5, 5))
    axes = fig.subplots()
    undamped = [rule.optimal_cost(float(d), threshold=threshold) for d in delays]
    axes.plot(delays, undamped, '-', color='tab:green',
              label='rigid C_opt, δ = 0 (the paper' + ('' if plant.delta else
                                                       f'; the {ESTIMATED} model') + ')')
    if plant.delta:
        damped = [rule.optimal_cost(float(d), delta=plant.delta, threshold=threshold)
                  for d in delays]
        axes.plot(delays, damped, '--', color='tab:green',
                  label=f'{ESTIMATED} C_opt, δ = {plant.delta:.3g}')
    stars = [optimum.discrete_optimum(float(d), threshold=threshold).discrete_cost
             for d in delays]
    axes.plot(delays, stars, '*', color='tab:green', markersize=9,
              label='rigid C*_opt, δ = 0 (the paper)')
    axes.plot(delays, rule.slope(threshold=threshold) * (delays + 1), ':',
              color='0.4', label='rule of thumb C0 (d + 1)')
    if selected:
        shown = [(d, cost) for d in delays
                 if (cost := _selected_optimum(selected, int(d), plant.period, threshold))
                 is not None]
        if shown:
            axes.plot(*zip(*shown, strict=True), 'x-', color='tab:red', markersize=9, mew=2,
                      lw=0.8, label=f'{selected.label} C*_opt')
    found = [c for c in comparisons if c.Cstar_opt is not None]
    axes.plot([c.total_delay_ticks for c in found], [c.Cstar_opt for c in found], 'b+',
              markersize=13, mew=2, label='experiment C*_opt')
    axes.set_xlabel('total delay d = t_d / T (sampling periods)')
    axes.set_ylabel(f'optimal {threshold:.0%} settling cost (sampling periods)')
    axes.set_xlim(-0.3, top + 0.3)
    axes.set_ylim(bottom=0.0)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8, loc='upper left')
    axes.set_title('Fig. 10: optimal costs over the delay, experiment and theory')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _selected_optimum(selected: ModelCurves, delay: int, period: float, threshold: float
                      ) -> float | None:
    """Return the selected model's least ``C*`` at a delay (None: none there).

    The analysis' at the delays it tested, else computed.
    """
    if delay in selected.theory:
        return selected.theory[delay].get('Cstar_opt')
    try:
        loop = general.delayed_loop(selected.plant, float(delay), period)
        return general.loop_optimum(loop, threshold).discrete_cost
    except ValueError:      # no stable region or no settling gains at this delay
        return None


def write_figures(plant: PlantEstimate, comparisons: list[DelayComparison], threshold: float,
                  out_dir: Path, selected: ModelCurves | None = None) -> dict[str, str]:
    """Write all figures into ``out_dir``; return ``{name: file name}``.

    Parameters
    ----------
    plant, comparisons, threshold, selected
        As in :func:`figure_10`.
    out_dir : Path
        Where the PNGs go (created if missing).

    Returns
    -------
    dict
        Figure name (``fig8``, ``fig9_d<d>``, ``fig10``) to file name.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {'fig8': figure_8(plant, comparisons, out_dir / 'fig8_stability.png', selected)}
    for comparison in comparisons:
        name = f'fig9_d{comparison.total_delay_ticks}'
        paths[name] = figure_9(plant, comparison, threshold, out_dir / f'{name}_costmap.png',
                               selected)
    paths['fig10'] = figure_10(plant, comparisons, threshold, out_dir / 'fig10_optimal_costs.png',
                               selected)
    return {name: path.name for name, path in paths.items()}
