"""Experiment against theory, per total delay (paper Sect. VI.C-E, Figs. 8, 9, 10).

For each added delay the trials give the experimental stability boundary (largest
stable ``K`` for each ``B``, Fig. 8) and the experimental optimum (smallest ``C*`` of
a stable trial, Fig. 9).  A ``disturbed`` trial (a tick at another than the nominal
delay, :mod:`haptic_settle.loop.timing_audit`) is not the paper's loop: it counts in
``trials`` and ``disturbed_trials`` only, never in the boundary, the optimum or
``stable_trials``; so does a trial the experiment could not judge (``incomplete`` or
``disturbed`` at every attempt).  A ``stuck`` trial (friction held the joint) counts as
stable in the boundary and ``stable_trials``, with its ``C*`` in the optimum when it
rests inside the band (``stuck_trials`` counts them).  The theory is evaluated for the
estimated plant
(``alpha = K T^2 / I``, ``beta = B T / I``, ``delta = b T / I``, ``gamma = 0``, Table I)
at the measured total delay ``d``:

- ``theory_grid_Cstar_opt``: the best discrete cost over the pairs actually tested
  (``theory.costmap.settling_costs(..., discrete=True)``);
- ``theory_Cstar_opt``: the best discrete cost over all gains
  (``theory.optimum.discrete_optimum``); ``theory_Cstar_opt_undamped`` the same for
  ``delta = 0``, the paper's assumption (15 at ``d = 2``, 40 at ``d = 7``);
- ``theory_C_opt`` / ``theory_C_opt_undamped``: the continuous optimal cost
  (``theory.rule.optimal_cost``), and ``rule_of_thumb`` = ``C0 (d + 1)`` (eq. 6,
  ``C0 = theory.rule.slope``).

These ``theory_*`` fields are the estimated rigid model's (``theory_model``,
``theory_source``; :mod:`.models`).  :func:`compare_model` compares any model with the
trials of one delay in one form (:class:`ModelComparison`): the verdicts and ``C*`` it
predicts, its best over the tested pairs and over all gains, its stability limits.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
import math

from haptic_settle.records.comparison import DelayComparison, jsonable
from haptic_settle.records.measurement import TrialMeasurement
from haptic_settle.records.plant import PlantEstimate
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory import costmap, general, optimum, rule, stability
from haptic_settle.theory.plants import Plant
import numpy as np

__all__ = ['ModelComparison', 'compare_delays', 'compare_model',
           'estimated_comparison', 'model_costs', 'predicted_settled',
           'SettlingRule', 'theory_costs']


def normalized(plant: PlantEstimate, stiffness, damping):
    """``(alpha, beta)`` of gains ``K`` (Nm/rad), ``B`` (Nms/rad) for the plant (Table I).

    Parameters
    ----------
    plant : PlantEstimate
        The estimated plant (period in s, inertia in kg m^2, damping in Nms/rad).
    stiffness, damping : array_like
        Virtual wall gains ``K`` (Nm/rad) and ``B`` (Nms/rad).

    Returns
    -------
    alpha, beta : ndarray
        ``K T^2 / I`` and ``B T / I``.
    """
    period, inertia = plant.period, plant.inertia
    return (np.asarray(stiffness, float) * period ** 2 / inertia,
            np.asarray(damping, float) * period / inertia)


def theory_costs(plant: PlantEstimate, delay: float, threshold: float, stiffness, damping):
    """Discrete costs ``C*`` the theory predicts for gains ``(K, B)`` on the estimated plant.

    Parameters
    ----------
    plant : PlantEstimate
        The estimated plant (period in s, inertia in kg m^2, damping in Nms/rad).
    delay : float
        Total delay factor ``d`` (ticks).
    threshold : float
        Settling band as a fraction of the step, in (0, 1).
    stiffness, damping : array_like
        Virtual wall gains ``K`` (Nm/rad) and ``B`` (Nms/rad).

    Returns
    -------
    ndarray
        ``C*`` in samples (inf where unstable), the shape of the gains.
    """
    alpha, beta = normalized(plant, stiffness, damping)
    return np.asarray(costmap.settling_costs(alpha, beta, delay, delta=plant.delta,
                                             threshold=threshold, discrete=True),
                      dtype=float)


def model_costs(plant: Plant, period: float, delay: float, threshold: float, stiffness,
                damping) -> np.ndarray:
    """Discrete costs ``C*`` any plant model predicts for gains ``(K, B)`` (the general theory).

    Parameters
    ----------
    plant : RigidPlant or FlexiblePlant
        The model's plant (SI units).
    period : float
        Sampling period ``T`` (s).
    delay : float
        Total delay factor ``d`` (ticks).
    threshold : float
        Settling band as a fraction of the step, in (0, 1).
    stiffness, damping : array_like
        Virtual wall gains ``K`` (Nm/rad) and ``B`` (Nms/rad).

    Returns
    -------
    ndarray
        ``C*`` in samples (inf where unstable;
        :func:`haptic_settle.theory.general.discrete_costs`).
    """
    loop = general.delayed_loop(plant, float(delay), period)
    return np.asarray(general.discrete_costs(loop, stiffness, damping, threshold), dtype=float)


def _boundary(stable_by_b: dict, unstable_by_b: dict) -> list[dict]:
    """Largest stable ``K`` and smallest unstable ``K`` above it, for each tested ``B``."""
    rows = []
    for damping in sorted(set(stable_by_b) | set(unstable_by_b)):
        stable = max(stable_by_b.get(damping, []), default=None)
        above = [k for k in unstable_by_b.get(damping, []) if stable is None or k > stable]
        rows.append({'B': damping, 'K_max_stable': stable,
                     'K_min_unstable': min(above, default=None)})
    return rows


def _best(costs: np.ndarray, stiffness: np.ndarray, damping: np.ndarray):
    """Smallest finite cost with its gains (ties: smallest ``K``, then ``B``)."""
    finite = np.isfinite(costs)
    if not finite.any():
        return None, None, None
    order = np.lexsort((damping[finite], stiffness[finite], costs[finite]))
    i = np.flatnonzero(finite)[order[0]]
    return float(costs[i]), float(stiffness[i]), float(damping[i])


def _total_delay(measurements: list[TrialMeasurement], plant: PlantEstimate) -> int:
    """Return the total delay (ticks) of one added delay's trials: the most frequent measured.

    Without a measured one: the plant's intrinsic delay plus the added delay.
    """
    measured = [m.delay_ticks for m in measurements if m.delay_ticks is not None]
    if measured:
        return max(set(measured), key=measured.count)
    return (plant.delay_ticks or 0) + measurements[0].added_delay_ticks


def compare_delay(measurements: list[TrialMeasurement], plant: PlantEstimate,
                  threshold: float) -> DelayComparison:
    """Compare the trials of one added delay with the theory for the estimated plant.

    Parameters
    ----------
    measurements : list of TrialMeasurement
        The measured trials of one added delay.
    plant : PlantEstimate
        The estimated plant (period in s, inertia in kg m^2, damping in Nms/rad).
    threshold : float
        Settling band as a fraction of the step, in (0, 1).

    Returns
    -------
    DelayComparison
        Experiment and theory side by side (Sect. VI.D-E, Figs. 9 and 10).
    """
    added = measurements[0].added_delay_ticks
    total = _total_delay(measurements, plant)
    stiffness = np.array([m.stiffness for m in measurements])
    damping = np.array([m.damping for m in measurements])
    disturbed = np.array([m.disturbed for m in measurements])
    left_out = np.array([m.left_out for m in measurements], dtype=bool)
    stable = np.array([m.stable for m in measurements]) & ~left_out
    bounded = np.array([m.bounded for m in measurements]) & ~left_out
    stuck = np.array([m.verdict == Verdict.STUCK for m in measurements]) & ~left_out
    costs = np.array([m.Cstar if ok else math.inf
                      for m, ok in zip(measurements, stable, strict=True)])
    stable_by_b, unstable_by_b = defaultdict(list), defaultdict(list)
    for m, ok, bad in zip(measurements, bounded, left_out, strict=True):
        if not bad:             # disturbed or unjudged: says nothing of the boundary
            (stable_by_b if ok else unstable_by_b)[m.damping].append(m.stiffness)
    best = _best(costs, stiffness, damping)
    if plant.inertia and plant.inertia > 0:
        predicted = theory_costs(plant, total, threshold, stiffness, damping)
        grid = _best(predicted, stiffness, damping)
        matching = int(np.count_nonzero(stable & (predicted == costs)))
        discrete = optimum.discrete_optimum(total, delta=plant.delta, threshold=threshold)
        theory_k = discrete.alpha * plant.inertia / plant.period ** 2
        theory_b = discrete.beta * plant.inertia / plant.period
        theory_cost = float(discrete.discrete_cost)
    else:
        predicted = np.full(len(measurements), math.nan)
        grid, matching = (None, None, None), 0
        theory_k = theory_b = None
        theory_cost = math.nan
    undamped = optimum.discrete_optimum(total, threshold=threshold)
    return DelayComparison(
        added_delay_ticks=added, total_delay_ticks=int(total), trials=len(measurements),
        stable_trials=int(bounded.sum()), stuck_trials=int(stuck.sum()), Cstar_opt=best[0],
        K_opt=best[1], B_opt=best[2],
        theory_grid_Cstar_opt=grid[0], theory_grid_K_opt=grid[1], theory_grid_B_opt=grid[2],
        theory_Cstar_opt=theory_cost, theory_K_opt=theory_k, theory_B_opt=theory_b,
        theory_Cstar_opt_undamped=float(undamped.discrete_cost),
        theory_C_opt=rule.optimal_cost(total, delta=plant.delta, threshold=threshold),
        theory_C_opt_undamped=rule.optimal_cost(total, threshold=threshold),
        rule_of_thumb=rule.slope(threshold=threshold) * (total + 1), matching_trials=matching,
        disturbed_trials=int(disturbed.sum()),
        boundary=_boundary(stable_by_b, unstable_by_b), measurements=measurements,
        theory_trial_costs=predicted)


def compare_delays(measurements: list[TrialMeasurement], plant: PlantEstimate,
                   threshold: float) -> list[DelayComparison]:
    """One :class:`DelayComparison` per added delay, in increasing order of delay.

    Parameters
    ----------
    measurements : list of TrialMeasurement
        The measured trials, of any added delays.
    plant, threshold
        As in :func:`compare_delay`.

    Returns
    -------
    list of DelayComparison
        One per added delay.
    """
    groups: dict[int, list[TrialMeasurement]] = defaultdict(list)
    for m in measurements:
        groups[m.added_delay_ticks].append(m)
    return [compare_delay(groups[added], plant, threshold) for added in sorted(groups)]


@dataclass(frozen=True)
class ModelComparison:
    """One model against the trials of one total delay (an entry of ``delays[].models``).

    Field names are the keys of ``results.json``; gains in Nm/rad and Nms/rad, costs in
    samples, None where the model gives none (unstable everywhere, or ``error``).

    Attributes
    ----------
    model, source : str
        The model (:mod:`.models`).
    selected : bool
        The model of the headline comparison.
    judged_trials : int
        Trials it is checked on: verdict ``settled`` or ``unstable``, not left out.
    verdicts_matching : int
        Of those, the trials whose verdict it predicts (:class:`SettlingRule`).
    stable_trials, matching_trials : int
        Settled trials (not left out), and those whose ``C*`` it predicts exactly.
    grid_Cstar_opt, grid_K_opt, grid_B_opt
        Its least ``C*`` over the pairs tested, and that pair.
    Cstar_opt, K_opt, B_opt
        Its least ``C*`` over all gains, and those gains.
    K_max, B_max
        Its largest stable stiffness and damping.
    error : str or None
        Why the theory of this model gave nothing at this delay.
    """

    model: str
    source: str
    selected: bool
    judged_trials: int
    verdicts_matching: int
    stable_trials: int
    matching_trials: int
    grid_Cstar_opt: float | None  # noqa: N815 (results.json key)
    grid_K_opt: float | None  # noqa: N815 (results.json key)
    grid_B_opt: float | None  # noqa: N815 (results.json key)
    Cstar_opt: float | None  # noqa: N815 (results.json key)
    K_opt: float | None  # noqa: N815 (results.json key)
    B_opt: float | None  # noqa: N815 (results.json key)
    K_max: float | None  # noqa: N815 (results.json key)
    B_max: float | None  # noqa: N815 (results.json key)
    error: str | None = None

    def as_dict(self) -> dict:
        """JSON-ready entry of ``delays[].models``."""
        return jsonable(dict(self.__dict__))


@dataclass(frozen=True)
class SettlingRule:
    """When a model predicts a trial to settle: the experiment's verdict, from its config.

    docs/CONTRACT.md, The trials topic: a trial is ``settled`` once it stayed in the band
    for ``hold_ticks`` samples and ``hold_fraction`` of its settling time within its
    window of ``trial_ticks`` samples, else ``unstable``.  A model predicts ``settled``
    for a stable pair whose ``C* + max(hold_ticks, hold_fraction C*)`` fits in the
    window.  Without ``trial_ticks`` (a bag of another producer) the window of a trial
    that did not settle is the samples it recorded, and that of a settled one is
    unbounded (its recording ended when it settled).
    """

    hold_ticks: int = 0
    trial_ticks: int | None = None
    hold_fraction: float = 0.0

    @classmethod
    def of(cls, config: dict) -> SettlingRule:
        """Read ``hold_ticks``, ``trial_ticks``, ``hold_fraction`` from a bag's config."""
        def number(name, kind):
            value = config.get(name)
            return value if isinstance(value, kind) and not isinstance(value, bool) else None
        fraction = number('hold_fraction', (int, float))
        return cls(number('hold_ticks', int) or 0, number('trial_ticks', int),
                   float(fraction) if fraction is not None and math.isfinite(fraction) else 0.0)

    def settles(self, costs, samples, stable) -> np.ndarray:
        """Whether each predicted ``C*`` (inf: unstable) means a settled trial.

        Parameters
        ----------
        costs : array_like
            Predicted ``C*`` (samples).
        samples : array_like
            Samples each trial recorded from the onset on.
        stable : array_like of bool
            Whether each trial settled (measured).

        Returns
        -------
        ndarray of bool
        """
        costs = np.asarray(costs, dtype=float)
        if self.trial_ticks is not None:
            window = np.full(costs.shape, float(self.trial_ticks))
        else:
            window = np.where(np.asarray(stable, dtype=bool), np.inf,
                              np.asarray(samples, dtype=float))
        with np.errstate(invalid='ignore'):
            hold = np.maximum(self.hold_ticks, self.hold_fraction * costs)
            return np.isfinite(costs) & (costs + hold <= window)


def predicted_settled(measurements: list[TrialMeasurement], costs, rule: SettlingRule
                      ) -> np.ndarray:
    """Whether a model predicts each trial to settle (:class:`SettlingRule`)."""
    return rule.settles(costs, [m.samples for m in measurements],
                        [m.stable for m in measurements])


def compare_model(model: str, source: str, selected: bool,
                  measurements: list[TrialMeasurement], costs, rule: SettlingRule,
                  theory: dict) -> ModelComparison:
    """Compare one model's predictions with the trials of one total delay.

    Parameters
    ----------
    model, source : str
        The model (:mod:`.models`).
    selected : bool
        The model of the headline comparison.
    measurements : list of TrialMeasurement
        The trials of one total delay.
    costs : array_like
        The ``C*`` the model predicts for each trial's gains (samples; inf: unstable).
    rule : SettlingRule
        When a predicted ``C*`` means a settled trial.
    theory : dict
        The model's ``Cstar_opt``, ``K_opt``, ``B_opt``, ``K_max``, ``B_max`` at this
        delay, or ``error``.

    Returns
    -------
    ModelComparison
    """
    costs = np.asarray(costs, dtype=float)
    stiffness = np.array([m.stiffness for m in measurements])
    damping = np.array([m.damping for m in measurements])
    kept = ~np.array([m.left_out for m in measurements], dtype=bool)
    judged = kept & np.array([m.verdict in (Verdict.SETTLED, Verdict.UNSTABLE)
                              for m in measurements], dtype=bool)
    stable = kept & np.array([m.stable for m in measurements], dtype=bool)
    measured = np.array([m.Cstar for m in measurements], dtype=float)
    settles = predicted_settled(measurements, costs, rule)
    grid = _best(costs, stiffness, damping)
    return ModelComparison(
        model=model, source=source, selected=selected, judged_trials=int(judged.sum()),
        verdicts_matching=int(np.count_nonzero(judged & (settles == stable))),
        stable_trials=int(stable.sum()),
        matching_trials=int(np.count_nonzero(stable & (costs == measured))),
        grid_Cstar_opt=grid[0], grid_K_opt=grid[1], grid_B_opt=grid[2],
        Cstar_opt=theory.get('Cstar_opt'), K_opt=theory.get('K_opt'),
        B_opt=theory.get('B_opt'), K_max=theory.get('K_max'), B_max=theory.get('B_max'),
        error=theory.get('error'))


def estimated_comparison(comparison: DelayComparison, plant: PlantEstimate,
                         rule: SettlingRule, selected: bool) -> ModelComparison | None:
    """Return the estimated rigid model's :class:`ModelComparison` of one delay (``theory_*``).

    None without an inertia estimate (no model to compare with).
    """
    if not plant.inertia or plant.inertia <= 0.0:
        return None
    region = stability.stability_region(comparison.total_delay_ticks, delta=plant.delta)
    theory = {'Cstar_opt': comparison.theory_Cstar_opt, 'K_opt': comparison.theory_K_opt,
              'B_opt': comparison.theory_B_opt,
              'K_max': region.alpha_max * plant.inertia / plant.period ** 2,
              'B_max': region.bounding_box[3] * plant.inertia / plant.period}
    return compare_model(comparison.theory_model, comparison.theory_source, selected,
                         comparison.measurements, comparison.theory_trial_costs, rule, theory)
