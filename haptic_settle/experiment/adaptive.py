"""The theory-guided adaptive experiment (``mode: adaptive``) as pure logic (no rclpy).

The paper's protocol (Sect. VI.A) spends about 1025 step responses at d = 2 and still
misses the optimum at d = 7 (41 found, 40 possible) because its grid is coarse; the
optimal ``C*`` holds on islands about 0.5 % of the gains across
(:func:`haptic_settle.theory.optimum.centered_optimum`).  :class:`AdaptiveSchedule`
lets the theory choose instead:

1. **Probe**: a few trials at safe, well-damped gains (scaled parking gains) at the
   first added delay.
2. **Estimate** the plant from them with the offline analysis' code
   (:func:`haptic_settle.analysis.estimate.estimate_plant`: intrinsic delay from the
   stamps, inertia, physical damping and Coulomb friction from the momentum balance:
   with friction in the balance the damping is the joint's, not friction read as
   damping, which would move the predicted optimum), and **identify** it: the rigid and
   the flexible model fitted to the probes' step responses
   (:func:`haptic_settle.analysis.identify.identify`; the torque loop's settings from
   the plant the driver declares, :meth:`AdaptiveSchedule.declare`).  A settled or
   stuck probe counts (friction stopped a stuck one after the motion the balance uses);
   the fits take only settled ones (neither model has friction).
3. **Predict**, for every added delay, the optimal gains of that plant: the centre of
   the least-``C*`` island (normalized by Table I; ``gamma = 0`` as in the paper) and
   the stability region (:mod:`haptic_settle.theory.stability`); when the flexible
   model wins, the identified plant's exact discrete optimum and region
   (:func:`predict_identified`, :mod:`haptic_settle.theory.general`), searched without
   the calibration below.
4. **Search** locally on the measured ``C*``, never testing a pair unless every gain
   pair within ``+-safety_margin`` (relative, both gains) of it is predicted stable:

   - *calibration*: hypotheses "the plant is ``s`` times the estimate (inertia and
     damping; ``s`` from 1/2 to 2) with normalized damping ``delta``" are scored by how
     far their predicted ``C*`` of every trial so far is from the measured one (clipped
     at ``_MISMATCH_CLIP`` samples, robust to an odd trial); the island centre of the
     best hypothesis is tried next, the damping grid refined when they are used up.  The
     first trial is the prediction itself (``s = 1``, the estimated ``delta``); the
     scale and damping found carry over to the next delay.
   - *pattern search* from the best point in relative gain steps (``search_step``,
     halved down to ``search_min_step``) over its 8 neighbours, the theory's most promising
     first, moving on every strict improvement.

   A delay ends when the best measured ``C*`` has not improved for ``patience`` trials,
   the step is below ``search_min_step``, or ``max_trials_per_delay`` trials were spent.  The
   computations run between trials with the joint parked (:data:`~haptic_settle.
   experiment.schedules.WAIT`).

Each delay ends with a report (a ``/trials`` event ``{"event": "adaptive", ...}``): the
measured optimum, the predicted one, the plant, the trials it took and why it stopped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
import math

from haptic_settle.analysis.estimate import estimate_plant
from haptic_settle.analysis.identify import (
    Identification,
    identify,
    RecordedResponse,
    ResponseRecorder,
)
from haptic_settle.experiment.schedules import check_list, Schedule, WAIT
from haptic_settle.records.choices import Mode, PlantKind
from haptic_settle.records.measurement import TrialMeasurement
from haptic_settle.records.parameters import ParameterSpec
from haptic_settle.records.plant import PlantEstimate
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory import general
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.normalization import denormalize
from haptic_settle.theory.optimum import centered_optimum, continuous_optimum
from haptic_settle.theory.plants import Plant, plant_parameters
from haptic_settle.theory.settling import settling_costs_flat
from haptic_settle.theory.stability import is_stable, stability_region
import numpy as np

__all__ = ['PROBE_SCALES', 'AdaptiveSchedule', 'Prediction', 'SearchSettings', 'dry_run',
           'predict', 'predict_identified']

#: Probing gains as multiples of the parking gains ``(K, B)``: three distinct responses,
#: each more damped or softer than the parking gains' own.
PROBE_SCALES = ((1.0, 1.0), (0.5, 1.0), (1.0, 0.6), (0.75, 0.8), (0.5, 0.7), (0.6, 1.2))
#: The 8 neighbours of the pattern search (relative steps of both gains).
_NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1))
#: Hypotheses of the calibration: the plant is this many times the estimate (1/2 to 2,
#: 0.1 % steps; the islands are ~0.5 % across) ...
_SCALES = np.exp(np.linspace(-math.log(2.0), math.log(2.0), 1387))
#: ... and normalized damping (Table I): this many values from 0 to
#: ``max(_DELTA_SPAN, 2 delta_estimated)``, the estimate and the previous delay's finding;
#: refined by halving the spacing around the best down to ``_DELTA_RESOLUTION``.
_DELTAS = 21
_DELTA_SPAN = 0.05
_DELTA_RESOLUTION = 1e-4
#: A trial's mismatch (samples) is at most this: one odd trial does not rule out the
#: plant (noise), and costs beyond it need not be computed (``cap``).
_MISMATCH_CLIP = 5.0
#: Relative deviations within the safety margin checked for predicted stability.
_STENCIL = np.array([(i, j) for i in (-1.0, 0.0, 1.0) for j in (-1.0, 0.0, 1.0)])

_P = ParameterSpec
#: The experiment node's parameters of :class:`SearchSettings` (one table with the others,
#: :data:`haptic_settle.experiment.parameters.PARAMETERS`; ``adaptive_probes`` is
#: ``probes`` here).
SEARCH_PARAMETERS = (
    _P('adaptive_probes', 3, 'adaptive: probing trials for the plant estimate', 1,
       len(PROBE_SCALES)),
    _P('safety_margin', 0.1, 'adaptive: test gains only if all within this relative '
       'deviation are predicted stable', 0.0, 0.99),
    _P('patience', 12, 'adaptive: end a delay after this many trials without a better C*',
       1, 10**6),
    _P('max_trials_per_delay', 60, 'adaptive: trials at most per delay', 2, 10**6),
    _P('search_step', 0.01, 'adaptive: first relative step of the pattern search',
       1e-6, 0.5),
    _P('search_min_step', 0.0025, 'adaptive: smallest relative step', 1e-6, 0.5),
)
_DEFAULT = {spec.name: spec.default for spec in SEARCH_PARAMETERS}


@dataclass(frozen=True)
class SearchSettings:
    """How the adaptive schedule probes and searches (experiment parameters of these names)."""

    probes: int = _DEFAULT['adaptive_probes']
    """Probing trials before the plant is estimated (1..6)."""
    safety_margin: float = _DEFAULT['safety_margin']
    """Every gain pair within this relative deviation of a candidate (both gains) must be
    predicted stable for the candidate to be tested."""
    patience: int = _DEFAULT['patience']
    """A delay ends after this many trials without a better measured ``C*``."""
    max_trials_per_delay: int = _DEFAULT['max_trials_per_delay']
    """Trials at most per delay (the probes included at the first)."""
    search_step: float = _DEFAULT['search_step']
    """First relative step of the pattern search (the islands are ~0.5 % across)."""
    search_min_step: float = _DEFAULT['search_min_step']
    """The search ends when the halved step falls below this."""

    def check(self) -> None:
        """Raise ValueError naming the first unusable setting."""
        if not 1 <= self.probes <= len(PROBE_SCALES):
            raise ValueError(f'adaptive_probes must be in 1..{len(PROBE_SCALES)}, '
                             f'got {self.probes}')
        if not 0.0 <= self.safety_margin < 1.0:
            raise ValueError(f'safety_margin must be in [0, 1), got {self.safety_margin}')
        if self.patience < 1:
            raise ValueError(f'patience must be >= 1, got {self.patience}')
        if self.max_trials_per_delay < self.probes + 1:
            raise ValueError(f'max_trials_per_delay ({self.max_trials_per_delay}) must exceed '
                             f'adaptive_probes ({self.probes})')
        if not 0.0 < self.search_min_step <= self.search_step < 1.0:
            raise ValueError(f'need 0 < search_min_step ({self.search_min_step}) <= search_step '
                             f'({self.search_step}) < 1')


@dataclass(frozen=True)
class Prediction:
    """The theory's optimum for an estimated plant at one total delay (SI units)."""

    total_delay_ticks: int
    alpha: float
    beta: float
    gamma: float
    delta: float
    K: float  # noqa: N815 (the paper's symbols)
    """Stiffness at the centre of the least-``C*`` island, Nm/rad."""
    B: float  # noqa: N815
    """Damping there, Nms/rad."""
    Cstar: float  # noqa: N815
    """The least discrete settling cost, samples."""
    radius: float | None
    """Relative gain error the island tolerates around ``(K, B)`` (None: not computed)."""
    C: float | None  # noqa: N815
    """The least continuous settling cost (eq. (4)), periods (None: not the rigid model)."""
    K_max: float  # noqa: N815
    """The largest stable stiffness (Fig. 4), Nm/rad."""
    model: str = PlantKind.RIGID.value
    """The plant model predicted with: ``rigid`` (normalized, Table I) or ``flexible``."""
    source: str = 'estimated'
    """Where its parameters come from (docs/models.md): ``estimated`` (the probes'
    momentum balance) or ``identified`` (the fit to the probes' step responses)."""
    loop: general.DelayedLoop | None = field(default=None, repr=False, compare=False)
    """The identified plant's loop (:mod:`haptic_settle.theory.general`); None: rigid."""

    def as_dict(self) -> dict:
        """JSON-ready dictionary (without the loop)."""
        return {name: value for name, value in asdict(self).items() if name != 'loop'}


def predict(plant: PlantEstimate, total_delay_ticks: int, threshold: float) -> Prediction:
    """Return the theory's optimum for ``plant`` at a total delay (see the module docstring).

    Parameters
    ----------
    plant : PlantEstimate
        The estimated plant (inertia kg m^2, damping Nms/rad, stiffness Nm/rad).
    total_delay_ticks : int
        The loop delay ``d``, ticks.
    threshold : float
        Settling band (fraction of the step).

    Returns
    -------
    Prediction
        The centre of the least-``C*`` island and the stability limit.
    """
    inertia, period = plant.inertia, plant.period
    gamma = plant.stiffness * period ** 2 / inertia
    delta = plant.delta
    center = centered_optimum(total_delay_ticks, gamma=gamma, delta=delta, threshold=threshold)
    gains = denormalize(center.alpha, center.beta, period=period, mass=inertia)
    cost = continuous_optimum(total_delay_ticks, gamma=gamma, delta=delta, threshold=threshold)[2]
    alpha_max = stability_region(total_delay_ticks, gamma=gamma, delta=delta).alpha_max
    return Prediction(total_delay_ticks, center.alpha, center.beta, gamma, delta,
                      gains.stiffness, gains.damping, center.discrete_cost, center.radius,
                      cost, alpha_max * inertia / period ** 2)


def predict_identified(plant: Plant, period: float, total_delay_ticks: int,
                       threshold: float) -> Prediction:
    """Return the general theory's optimum for an identified plant at a total delay.

    For a plant that is not the rigid mass (:mod:`haptic_settle.theory.general`: the
    exact discrete optimum and the D-decomposition region of its sampled loop); the
    normalized gains are those of its low-frequency inertia.

    Parameters
    ----------
    plant : RigidPlant or FlexiblePlant
        The identified plant (SI units).
    period : float
        Sampling period T, s.
    total_delay_ticks : int
        The loop delay ``d``, ticks.
    threshold : float
        Settling band (fraction of the step).
    """
    loop = general.delayed_loop(plant, float(total_delay_ticks), period)
    best = general.loop_optimum(loop, threshold)
    inertia = plant.low_frequency_inertia
    return Prediction(total_delay_ticks, best.K * period ** 2 / inertia, best.B * period / inertia,
                      0.0, 0.0, best.K, best.B, best.discrete_cost, None, None,
                      general.loop_stability_region(loop).K_max,
                      plant_parameters(plant)['plant_model'], 'identified', loop)


@dataclass
class _Search:
    """The state of the search at one delay (:meth:`AdaptiveSchedule._search`)."""

    prediction: Prediction
    rows: dict
    """Normalized damping ``delta`` -> total mismatch (samples) per scale (``_SCALES``)."""
    spacing: float
    """Spacing of the damping grid of ``rows`` (halved by each refinement)."""
    observations: list = field(default_factory=list)
    """``((u, v), C*)`` of the trials that are evidence (``inf``: not settled)."""
    tested: dict = field(default_factory=dict)
    """Key of each tested ``(u, v)`` -> its ``C*``."""
    hypotheses: dict = field(default_factory=dict)
    """Key of each calibration point -> its hypothesis ``(scale, delta)``."""
    best: tuple[float, float] = (0.0, 0.0)
    best_cost: float = math.inf
    best_trial: int | None = None
    since: int = 0
    """Trials since the best ``C*`` improved."""
    step: float = 0.0
    """Relative step of the pattern search."""
    queue: list = field(default_factory=list)
    """Points of the current ring left to test."""
    calibrating: bool = True


class AdaptiveSchedule(Schedule):
    """Probe, estimate, predict and search (see the module docstring).

    Parameters
    ----------
    added_delays_ticks : sequence of int
        Added delays to search, ticks; probed at the first.
    probe_gains : tuple of float
        ``(K, B)`` of the first probe, Nm/rad and Nms/rad (the parking gains at the
        first delay); the others are multiples of it (:data:`PROBE_SCALES`).
    period : float
        Sampling period T, s.
    threshold : float
        Settling band of the trials' ``C*`` (fraction of the step).
    settings : SearchSettings
        Search settings.
    intrinsic_delay_ticks : int or None
        The loop's own delay if the measurements give none, ticks.
    stiffness_max : float
        No trial above this stiffness, Nm/rad (the wall's limit).
    """

    mode = Mode.ADAPTIVE
    measures = True

    def __init__(self, added_delays_ticks: Sequence[int], probe_gains: tuple[float, float],
                 period: float, threshold: float, settings: SearchSettings = SearchSettings(),
                 intrinsic_delay_ticks: int | None = None, stiffness_max: float = math.inf):
        self.delays = [int(d) for d in check_list('added_delays_ticks', added_delays_ticks, 0)]
        stiffness, damping = probe_gains
        if not (stiffness > 0.0 and damping > 0.0):
            raise ValueError(f'the probing gains must be > 0, got K={stiffness}, B={damping}')
        settings.check()
        self.probe_gains = (float(stiffness), float(damping))
        self.period = period
        self.threshold = threshold
        self.settings = settings
        self.intrinsic_delay_ticks = intrinsic_delay_ticks
        self.stiffness_max = stiffness_max
        self.measurements: dict[int, TrialMeasurement] = {}
        self.plant: PlantEstimate | None = None
        self.declared: dict = {}
        """The plant parameters the driver declares (:meth:`declare`)."""
        self.identification: Identification | None = None
        """The rigid and flexible fits to the probes' responses (None: no responses)."""
        self.predictions: list[Prediction] = []
        self._responses = ResponseRecorder()
        self.reports: list[dict] = []
        self._awaited: set[int] = set()
        self._delay_trials = 0
        self._scale = 1.0
        self._delta: float | None = None
        self._centres: dict = {}
        super().__init__()

    # -- Schedule -----------------------------------------------------------------------

    def observe(self, measurement: TrialMeasurement,
                response: RecordedResponse | None = None) -> None:
        """Keep every trial's measurement and, before the estimate, the probes' responses."""
        self.measurements[measurement.trial] = measurement
        if self.plant is None:
            self._responses.keep(response)

    def declare(self, plant: dict) -> None:
        """Take the driver's plant parameters: the identification's known torque loop."""
        self.declared = dict(plant)

    def _ready(self) -> bool:
        return self._awaited <= self.measurements.keys()

    def stop_waiting(self) -> None:
        """Estimate from the probes measured so far."""
        self._awaited &= self.measurements.keys()

    def estimated_total(self) -> int:
        """Trials so far plus the mean per finished delay (else ``patience + 1``) for the rest."""
        if self._pending is None and not self._waiting:
            return self._count
        left = len(self.delays) - len(self.reports)
        finished = [r['trials'] for r in self.reports]
        mean = (sum(finished) / len(finished) if finished else self.settings.patience + 1)
        if not self.plant:
            return self._count + self.settings.probes - min(self._count, self.settings.probes) \
                + round(mean * left)
        return self._count + max(round(mean) - self._delay_trials, 1) + round(mean * (left - 1))

    # -- the trials ---------------------------------------------------------------------

    def _trials(self):
        settings = self.settings
        stiffness, damping = self.probe_gains
        for k_scale, b_scale in PROBE_SCALES[:settings.probes]:
            outcome = yield stiffness * k_scale, damping * b_scale, self.delays[0]
            if outcome.stable:
                self._awaited.add(self._count - 1)
        yield WAIT
        # A disturbed probe (the loop applied another delay) is no evidence of the plant.
        probes = [self.measurements[t] for t in sorted(self._awaited)
                  if not self.measurements[t].disturbed]
        self.plant = estimate_plant(probes, self.period)
        intrinsic = self.plant.delay_ticks
        if intrinsic is None:
            intrinsic = self.intrinsic_delay_ticks
        problem = self._unusable(intrinsic)
        if problem:
            self._report({'added_delay_ticks': self.delays[0], 'stopped': problem,
                          'trials': self._count})
            return
        identified = self._identify(probes)
        self._delay_trials = self._count
        for added in self.delays:
            if identified is None:
                prediction = predict(self.plant, intrinsic + added, self.threshold)
            else:
                yield WAIT                    # the joint parked while the theory computes
                prediction = predict_identified(identified, self.period, intrinsic + added,
                                                self.threshold)
            self.predictions.append(prediction)
            yield from self._search(added, prediction)
            self._delay_trials = 0

    def _identify(self, probes: list[TrialMeasurement]) -> Plant | None:
        """Return the flexible plant fitted to the probes' responses if chosen, else None.

        Both models are fitted (:func:`haptic_settle.analysis.identify.identify`).  A joint
        that is not the rigid mass (an elastic joint under a torque loop) moves the optimum
        away from the rigid theory's by more than the search's steps (20 % at d = 2 for
        config/lwr_joint5_flexible.yaml): the identified plant's own optimum is then the
        prediction.  The probes' step responses fix it (exactly on the exact mock).
        """
        used = {m.trial for m in probes}
        self._responses.responses = [r for r in self._responses.responses if r.trial in used]
        if not self._responses.responses:
            return None
        self.identification = identify(self._responses, self.period, self.plant.inertia,
                                       self.plant.damping, self.declared)
        found = self.identification
        return found.plant if found is not None and found.chosen == PlantKind.FLEXIBLE else None

    def _unusable(self, intrinsic: int | None) -> str:
        plant = self.plant
        if not self._awaited:
            return ('no probing trial settled or stuck: no plant estimate (lower the parking '
                    'gains)')
        if intrinsic is None:
            return 'the probes did not measure the loop delay'
        if not (plant.inertia and plant.inertia > 0.0 and math.isfinite(plant.inertia)):
            return f'the probes gave no usable inertia ({plant.inertia})'
        return ''

    def _gains(self, prediction: Prediction, u: float, v: float) -> tuple[float, float]:
        return prediction.K * (1.0 + u), prediction.B * (1.0 + v)

    def _safe(self, prediction: Prediction, points: np.ndarray) -> np.ndarray:
        """Whether every pair within the safety margin of each ``(u, v)`` is predicted stable."""
        margin = self.settings.safety_margin
        k = (1.0 + points[:, None, 0]) * (1.0 + margin * _STENCIL[:, 0])   # relative gains
        b = (1.0 + points[:, None, 1]) * (1.0 + margin * _STENCIL[:, 1])
        if prediction.loop is None:
            stable = is_stable(prediction.alpha * k, prediction.beta * b,
                               prediction.total_delay_ticks, gamma=prediction.gamma,
                               delta=prediction.delta)
        else:
            stable = general.loop_is_stable(prediction.loop, (prediction.K * k).ravel(),
                                            (prediction.B * b).ravel()).reshape(k.shape)
        allowed = prediction.K * (1.0 + points[:, 0]) <= self.stiffness_max
        return np.all(stable, axis=1) & np.all(prediction.beta * b >= 0.0, axis=1) & allowed

    def _ring(self, prediction: Prediction, center: tuple[float, float], step: float,
              tested: dict) -> list[tuple[float, float]]:
        """Return the untested, safe neighbours of ``center``, the theory's cheapest first."""
        points = np.array([(center[0] + i * step, center[1] + j * step) for i, j in _NEIGHBOURS])
        keep = self._safe(prediction, points) & np.array(
            [_key(p) not in tested for p in points])
        points = points[keep]
        if not points.size:
            return []
        if prediction.loop is None:
            costs = settling_costs(prediction.alpha * (1.0 + points[:, 0]),
                                   prediction.beta * (1.0 + points[:, 1]),
                                   prediction.total_delay_ticks, gamma=prediction.gamma,
                                   delta=prediction.delta, threshold=self.threshold,
                                   discrete=True)
        else:
            costs = general.discrete_costs(prediction.loop, prediction.K * (1.0 + points[:, 0]),
                                           prediction.B * (1.0 + points[:, 1]), self.threshold)
        order = np.lexsort((np.hypot(points[:, 0] - center[0], points[:, 1] - center[1]),
                            np.where(np.isnan(costs), np.inf, costs)))
        return [tuple(map(float, points[i])) for i in order]

    def _hypotheses(self, rows: dict) -> list[tuple[float, float]]:
        """Return the hypotheses ``(scale, delta)`` that best explain the measured ``C*``.

        Of those with the least total mismatch, one per damping, the damping nearest the
        prior (the estimate, or what the previous delay found) first; per damping the
        middle of the run of scales nearest the prior scale.
        """
        least = min(float(row.min()) for row in rows.values()) + 1e-9
        found = []
        for delta in sorted(rows, key=lambda x: abs(x - self._delta)):
            run = rows[delta] <= least
            if not run.any():
                continue
            nearest = int(np.argmin(np.where(run, np.abs(np.log(_SCALES)), np.inf)))
            low = high = nearest
            while low > 0 and run[low - 1]:
                low -= 1
            while high < _SCALES.size - 1 and run[high + 1]:
                high += 1
            found.append((float(_SCALES[(low + high) // 2]) * self._scale, delta))
        return found

    def _mismatch(self, prediction: Prediction, delta: float, point: tuple[float, float],
                  cost: float, alive: np.ndarray | None = None) -> np.ndarray:
        """Per scale hypothesis, how far its predicted ``C*`` of a trial is from the measured.

        ``alive``: a mask of the scales to evaluate (default all); the result has its size.
        """
        scales = _SCALES * self._scale if alive is None else _SCALES[alive] * self._scale
        alpha = prediction.alpha * (1.0 + point[0]) / scales
        beta = prediction.beta * (1.0 + point[1]) / scales
        if math.isfinite(cost):
            predicted = settling_costs_flat(
                alpha, beta, prediction.total_delay_ticks, gamma=prediction.gamma, delta=delta,
                threshold=self.threshold, discrete=True, cap=cost + _MISMATCH_CLIP + 0.5)
            error = np.abs(predicted - cost)
            return np.where(np.isnan(error), _MISMATCH_CLIP, np.minimum(error, _MISMATCH_CLIP))
        stable = is_stable(alpha, beta, prediction.total_delay_ticks, gamma=prediction.gamma,
                           delta=delta)
        return np.where(stable, _MISMATCH_CLIP, 0.0)  # not settled: a stable one mismatches

    def _centre(self, prediction: Prediction, delta: float):
        """Return the normalized island centre for ``delta`` (a generator: WAIT to compute)."""
        key = (prediction.total_delay_ticks, delta)
        if key not in self._centres:
            yield WAIT                         # the joint parked while the theory computes
            center = centered_optimum(prediction.total_delay_ticks, gamma=prediction.gamma,
                                      delta=delta, threshold=self.threshold)
            self._centres[key] = (center.alpha, center.beta)
        return self._centres[key]

    def _calibrate(self, prediction: Prediction, rows: dict, observations: list,
                   tested: dict, spacing: float):
        """Return the next calibration point, or None when exhausted (a generator).

        The best hypotheses' island centres are tried in order; when all were tested,
        the damping grid (``spacing`` apart) is refined around the best ones.
        """
        while True:
            hypotheses = self._hypotheses(rows)
            for scale, delta in hypotheses[:1]:  # ties: the prior's damping, not a new one
                alpha, beta = yield from self._centre(prediction, delta)
                point = (scale * alpha / prediction.alpha - 1.0,
                         scale * beta / prediction.beta - 1.0)
                if _key(point) not in tested and self._safe(prediction, np.array([point]))[0]:
                    return point, (scale, delta)
            spacing /= 2.0
            if spacing < _DELTA_RESOLUTION:
                return None, None
            yield WAIT
            for _, delta in hypotheses[:2]:
                for new in (delta - spacing, delta + spacing):
                    if new >= 0.0 and new not in rows:
                        rows[new] = sum((self._mismatch(prediction, new, p, c)
                                         for p, c in observations), np.zeros(_SCALES.size))

    def _search(self, added: int, prediction: Prediction):
        """Calibrate the plant on the measured ``C*``, then pattern-search (a generator).

        Yields trials, and :data:`WAIT` before each computation, so that it runs with the
        joint parked.
        """
        search = self._start_search(prediction)
        while True:
            stopped = self._spent(search)
            if stopped:
                break
            point = yield from self._next_point(search)
            if point is None:
                stopped = (f'step below {self.settings.search_min_step:g}' if search.tested else
                           f'the predicted optimum is within the safety margin '
                           f'({self.settings.safety_margin:g}) of the predicted stability '
                           'boundary')
                break
            outcome = yield (*self._gains(prediction, *point), added)
            self._delay_trials += 1
            yield WAIT                        # the joint parked while the evidence is weighed
            self._learn(search, point, outcome)
        self._end_search(added, search, stopped)

    def _start_search(self, prediction: Prediction) -> _Search:
        """Return the search state at a new delay: the hypotheses' rows, nothing tested."""
        if self._delta is None:
            self._delta = prediction.delta
        if prediction.loop is not None:       # the identified plant: its optimum, searched
            return _Search(prediction, {}, 0.0, step=self.settings.search_step,
                           calibrating=False)
        top = max(_DELTA_SPAN, 2.0 * prediction.delta)
        rows = {float(delta): np.zeros(_SCALES.size) for delta in np.append(
            np.linspace(0.0, top, _DELTAS), [prediction.delta, self._delta])}
        self._centres[(prediction.total_delay_ticks, prediction.delta)] = (prediction.alpha,
                                                                           prediction.beta)
        return _Search(prediction, rows, top / (_DELTAS - 1), step=self.settings.search_step)

    def _spent(self, search: _Search) -> str:
        """Return why the delay's search ends before its next trial ('' if it goes on)."""
        settings = self.settings
        if self._delay_trials >= settings.max_trials_per_delay:
            return f'{settings.max_trials_per_delay} trials spent'
        if search.since >= settings.patience:
            return f'no better C* in {settings.patience} trials'
        return ''

    def _next_point(self, search: _Search):
        """Return the next ``(u, v)`` to test, or None (a generator: WAIT to compute).

        A calibration point while there is one, then the pattern search's ring around
        the best point, halving the step while a ring has nothing left to test.
        """
        point = None
        if search.calibrating:
            point, hypothesis = yield from self._calibrate(
                search.prediction, search.rows, search.observations, search.tested,
                search.spacing)
            search.calibrating = point is not None
            if search.calibrating:
                search.hypotheses[_key(point)] = hypothesis
        while point is None and search.step >= self.settings.search_min_step:
            if not search.queue:
                search.queue = self._ring(search.prediction, search.best, search.step,
                                          search.tested)
            if search.queue:
                point = search.queue.pop(0)
            else:                             # ring done without a better C*: finer
                search.step /= 2.0
        return point

    def _learn(self, search: _Search, point: tuple[float, float], outcome) -> None:
        """Take a trial's outcome: score the hypotheses by it, move the best point.

        An unjudged trial (:attr:`Verdict.unjudged`) leaves the pair untested: a later
        ring may try it again.  A stuck one (friction held the joint) moves the best point
        by its ``C*`` (inside the band: the joint stayed there) but scores no hypothesis:
        they predict the linear loop's ``C*``.
        """
        if outcome.verdict.unjudged:
            search.since += 1
            return
        cost = outcome.cost if outcome.stable and outcome.cost is not None else math.inf
        search.tested[_key(point)] = cost
        # A stuck trial's C* is friction's, not the linear loop's: no test of a hypothesis.
        if outcome.verdict.is_evidence and outcome.verdict is not Verdict.STUCK \
                and search.rows:
            search.observations.append((point, cost))
            # A hypothesis a whole clip behind the best is ruled out: charged the clip
            # instead of computed (its mismatch only grows; it stays behind).
            least = min(float(row.min()) for row in search.rows.values())
            for delta, row in search.rows.items():
                alive = row <= least + _MISMATCH_CLIP
                row[~alive] += _MISMATCH_CLIP
                if alive.any():
                    row[alive] += self._mismatch(search.prediction, delta, point, cost, alive)
        if cost < search.best_cost:
            search.best, search.best_cost, search.best_trial = point, cost, self._count - 1
            search.since = 0
            search.queue = []                 # a new centre: its own ring, same step
        else:
            search.since += 1

    def _end_search(self, added: int, search: _Search, stopped: str) -> None:
        """Carry what was learnt to the next delay; report the delay's outcome."""
        prediction, best, measured = search.prediction, search.best, None
        if search.best_trial is not None:
            self._scale, self._delta = search.hypotheses.get(
                _key(best), (1.0 + (best[0] + best[1]) / 2.0, self._delta))
            stiffness, damping = self._gains(prediction, *best)
            measured = {'trial': search.best_trial, 'K': round(stiffness, 9),
                        'B': round(damping, 9),
                        'Cstar': search.best_cost if math.isfinite(search.best_cost) else None}
        self._report({'added_delay_ticks': added, 'trials': self._delay_trials,
                      'stopped': stopped, 'predicted': prediction.as_dict(),
                      'measured': measured,
                      'found_predicted': bool(measured and measured['Cstar'] is not None
                                              and measured['Cstar'] <= prediction.Cstar)})

    def _report(self, fields: dict) -> None:
        plant = self.plant
        found = self.identification
        report = {'event': 'adaptive', **fields,
                  'plant': None if plant is None else {
                      'intrinsic_delay_ticks': plant.delay_ticks, 'inertia': plant.inertia,
                      'damping': plant.damping, 'delta': plant.delta,
                      'coulomb_friction': plant.coulomb_friction,
                      'probes': len(self._awaited)},
                  'identified': None if found is None else {
                      'chosen': found.chosen, 'plant': plant_parameters(found.plant),
                      'rms_residual': {fit.model: fit.rms for fit in (found.rigid, found.flexible)
                                       if fit is not None and math.isfinite(fit.rms)}}}
        self.reports.append(report)
        self._events.append(report)


def _key(point) -> tuple[float, float]:
    return round(float(point[0]), 9), round(float(point[1]), 9)


def dry_run(schedule: AdaptiveSchedule, inertia: float, delay_ticks: int, damping: float = 0.0,
            estimate: tuple[float, float] | None = None) -> list:
    """Run ``schedule`` against the theory of a plant, without a loop; return its trials.

    A preview of an experiment, and a test of the search against a wrong model: every
    trial's verdict and ``C*`` are the theory's for the plant, while the probes measure
    ``estimate`` with the stamps' delay.  ``schedule.reports`` holds the outcome.

    Parameters
    ----------
    schedule : AdaptiveSchedule
        The schedule to run (not started).
    inertia : float
        The plant's inertia, kg m^2.
    delay_ticks : int
        The plant's intrinsic delay, ticks.
    damping : float
        The plant's physical damping, Nms/rad.
    estimate : tuple of float, optional
        ``(inertia, damping)`` the probes measure (default: the plant's own).

    Returns
    -------
    list of TrialSpec
        The trials run, in order.
    """
    measured = estimate or (inertia, damping)
    trials = []
    while True:
        spec = schedule.next_trial()
        if spec is None:
            if not schedule.waiting:
                return trials
            if not schedule.ready:
                for trial in range(schedule.done):   # each probe: exactly the estimate
                    schedule.observe(_exact_probe(schedule, trial, delay_ticks, *measured))
            schedule.resume()
            continue
        trials.append(spec)
        schedule.record(*_theory_outcome(schedule, spec, inertia, delay_ticks, damping))


def _exact_probe(schedule: AdaptiveSchedule, trial: int, delay_ticks: int, inertia: float,
                 damping: float) -> TrialMeasurement:
    """Return the measurement of a probe that estimates the plant exactly as given."""
    delay = delay_ticks + schedule.delays[0]
    return TrialMeasurement(
        trial=trial, stiffness=math.nan, damping=math.nan,
        added_delay_ticks=schedule.delays[0], verdict=Verdict.SETTLED,
        threshold=schedule.threshold, Cstar=math.nan, Cstar_recorded=None,
        excitation_tick=None, delay_stamps=delay, delay_onset=delay, inertia=inertia,
        physical_damping=damping, coulomb_friction=0.0, gram=np.eye(3),
        rhs=np.array([inertia, damping, 0.0]), missing=0)


def _theory_outcome(schedule: AdaptiveSchedule, spec, inertia: float, delay_ticks: int,
                    damping: float) -> tuple[Verdict, int | None]:
    """Return the theory's verdict and ``C*`` of a trial on the plant (Table I normalized)."""
    period = schedule.period
    d = delay_ticks + spec.added_delay_ticks
    alpha, beta = spec.K * period ** 2 / inertia, spec.B * period / inertia
    delta = damping * period / inertia
    cost = float(settling_costs(alpha, beta, d, delta=delta, threshold=schedule.threshold,
                                discrete=True))
    if is_stable(alpha, beta, d, delta=delta) and math.isfinite(cost):
        return Verdict.SETTLED, int(cost)
    return Verdict.UNSTABLE, None
