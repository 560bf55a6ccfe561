"""Identification of the joint from the recorded step responses: rigid or flexible model.

Every trial of a bag is a closed-loop step response with known gains ``K``, ``B``,
loop delay ``d`` and excitation ``tau0`` (Sect. VI.A).  For a candidate plant the
exact discrete model of the loop (:func:`haptic_settle.theory.general.delayed_loop`,
:func:`~haptic_settle.theory.general.closed_loop_matrix`) predicts each trial's samples
``y_k = theta_{n0 + k} - setpoint`` from rest; the residuals, each trial's divided by
its step ``tau0 / K`` (so that every trial weighs alike), are minimized over the plant
parameters by ``scipy.optimize.least_squares``, pooled over the settled trials (an
unstable trial's growing oscillation makes the least-squares landscape rough; the
unstable trials check the identified model instead: its predicted verdicts).

Two models are fitted:

- rigid (the paper's eq. 1, ``k = 0`` as in Sect. VI.B): ``inertia``, ``damping``;
- flexible (:class:`~haptic_settle.theory.plants.FlexiblePlant`): ``link_inertia``,
  ``motor_inertia``, ``joint_stiffness``, ``joint_damping``, ``motor_damping``.  The
  torque controller's settings (``torque_gain``, ``torque_damping``, ``torque_rate``)
  and ``link_damping`` are taken as known (the bag's config, else the defaults of
  :data:`~haptic_settle.theory.plants.PLANT_PARAMETERS`): from the link position alone
  the transfer function ``th_l / tau_d`` fixes only five combinations of the six
  mechanical parameters (the motor side enters through ``I_m / (1 + K_T)``,
  ``(d_j + D_T k_j) / (1 + K_T)`` and ``b_m / (1 + K_T)``; ``b_m`` and ``b_l``
  trade against each other), so one of them must be known.

The model is chosen by the Bayesian information criterion of a least-squares fit with
Gaussian residuals, ``BIC = n ln(RSS / n) + p ln n`` (``n`` residuals, ``p`` fitted
parameters): the flexible model must lower the residual by more than its three extra
parameters are worth.  ``RSS / n`` is floored at :data:`RESOLUTION` squared (rounding
of exact data), so that two fits both at the rounding floor keep the simpler model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
import math

from haptic_settle.analysis.compare import SettlingRule
from haptic_settle.analysis.trials import TrialData
from haptic_settle.records.choices import PlantKind
from haptic_settle.records.measurement import TrialMeasurement
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory.general import (
    closed_loop_matrix,
    delayed_loop,
    discrete_cost,
    loop_is_stable,
    loop_optimum,
    loop_stability_region,
    step_samples,
)
from haptic_settle.theory.plants import (
    FlexiblePlant,
    Plant,
    PLANT_PARAMETERS,
    RigidPlant,
    substeps,
)
import numpy as np
from numpy.typing import NDArray

__all__ = ['FLEXIBLE_FITTED', 'FLEXIBLE_KNOWN', 'Fit', 'Identification', 'RecordedResponse',
           'ResponseRecorder', 'fit_model', 'identify', 'predictions', 'recorded_response',
           'simulate']

Array = NDArray[np.float64]

#: Parameters of the flexible model fitted to the data, and those taken as known.
FLEXIBLE_FITTED = ('link_inertia', 'motor_inertia', 'joint_stiffness', 'joint_damping',
                   'motor_damping')
FLEXIBLE_KNOWN = ('link_damping', 'torque_gain', 'torque_damping', 'torque_rate')
#: Samples of a response used from the onset on (the transient; the rest is the band).
MAX_SAMPLES = 250
#: Trials used at most, spread evenly over the bag (the fit's cost grows with them).
MAX_TRIALS = 16
#: Relative rounding floor of the residuals (of the step), see the module docstring.
RESOLUTION = 1e-9
#: A prediction is clipped at this many steps (an unstable candidate must not overflow).
_CLIP = 20.0
#: Starts of the flexible fit: share of the low-frequency inertia on the motor side and
#: joint resonance (Hz), on a grid; at each resonance the share that fits best is refined.
_SHARES = (0.25, 0.5, 0.75)
_RESONANCES = (5.0, 10.0, 20.0, 40.0, 80.0)
#: Residual evaluations of one fit, per fitted parameter.
_EVALUATIONS = 60
_SPECS = {spec.name: spec for spec in PLANT_PARAMETERS}


@dataclass(frozen=True)
class RecordedResponse:
    """One trial reduced to what the fit needs: gains, delay, step and samples."""

    trial: int
    stiffness: float
    damping: float
    delay_ticks: int
    tau0: float
    samples: Array
    """``theta_{n0 + k} - setpoint`` for ``k = 0 ..`` (rad, NaN where missing)."""
    stable: bool
    Cstar: float
    threshold: float
    length: int
    """Samples the trial recorded from the onset (a trial that had not settled by then
    is ``unstable``, whether it diverged or settles later)."""

    @property
    def step(self) -> float:
        """The response's final value ``tau0 / K`` (rad), the scale of its residuals."""
        return self.tau0 / self.stiffness


@dataclass
class ResponseRecorder:
    """Keeps the first :data:`MAX_SAMPLES` samples of every usable trial of a stream.

    A trial is usable when it settled or went unstable (no safety stop, no
    saturation), has a measured delay, ``K > 0``, and ran on the nominal timing.
    """

    responses: list[RecordedResponse] = field(default_factory=list)
    skipped: int = 0

    def add(self, data: TrialData, measurement: TrialMeasurement) -> None:
        """Keep the trial's response if it is usable (see the class docstring)."""
        self.keep(recorded_response(data, measurement))

    def keep(self, response: RecordedResponse | None) -> None:
        """Keep a response of :func:`recorded_response` (None: an unusable trial)."""
        if response is None:
            self.skipped += 1
        else:
            self.responses.append(response)


def recorded_response(data: TrialData, measurement: TrialMeasurement
                      ) -> RecordedResponse | None:
    """Return what the fit needs of a trial, or None if it is not usable (ResponseRecorder).

    A ``stuck`` trial is not: friction stopped it, which neither model has.
    """
    event = data.event
    tau0, setpoint = event.get('tau0'), event.get('setpoint', 0.0)
    usable = (measurement.verdict in (Verdict.SETTLED, Verdict.UNSTABLE)
              and measurement.delay_ticks is not None and measurement.stiffness > 0.0
              and not measurement.disturbed and isinstance(tau0, (int, float))
              and isinstance(setpoint, (int, float)))
    if not usable:
        return None
    samples = np.array(data.response[:MAX_SAMPLES], dtype=float) - float(setpoint)
    return RecordedResponse(
        measurement.trial, measurement.stiffness, measurement.damping,
        int(measurement.delay_ticks), float(tau0), samples, measurement.stable,
        measurement.Cstar, measurement.threshold, int(data.response.size))


def simulate(plant: Plant, period: float, responses: list[RecordedResponse]) -> list[Array]:
    """Predicted samples of each recorded response under ``plant`` (rad, same lengths).

    The trials of one delay share one loop; their closed loops run side by side.
    """
    predicted: list[Array] = [np.empty(0)] * len(responses)
    for delay in sorted({r.delay_ticks for r in responses}):
        rows = [i for i, r in enumerate(responses) if r.delay_ticks == delay]
        loop = delayed_loop(plant, float(delay), period)
        a, b = closed_loop_matrix(loop, np.array([responses[i].stiffness for i in rows]),
                                  np.array([responses[i].damping for i in rows]))
        samples = step_samples(a, b, max(responses[i].samples.size for i in rows))
        for column, i in enumerate(rows):  # linear in tau0: simulated with tau0 = 1
            r = responses[i]
            predicted[i] = samples[:r.samples.size, column] * r.tau0
    return predicted


def _residuals(plant: Plant, period: float, responses: list[RecordedResponse]) -> Array:
    """Residuals of all trials, each in units of its step, clipped (see :data:`_CLIP`)."""
    parts = []
    for r, y in zip(responses, simulate(plant, period, responses), strict=True):
        with np.errstate(over='ignore', invalid='ignore'):
            model = np.clip(np.nan_to_num(y / r.step, nan=_CLIP), -_CLIP, _CLIP)
        measured = r.samples / r.step
        good = np.isfinite(measured)
        parts.append(model[good] - measured[good])
    return np.concatenate(parts) if parts else np.zeros(0)


@dataclass(frozen=True)
class Fit:
    """A least-squares fit of one model: the plant, its residual and its criterion."""

    model: str
    plant: Plant
    fitted: tuple[str, ...]
    rms: float
    """Root-mean-square residual, as a share of the step (1 = 100 %)."""
    residuals: int
    bic: float
    converged: bool

    def as_dict(self) -> dict:
        """JSON-ready: model, parameters, fitted names, rms, n, BIC, converged."""
        return {'model': self.model, 'parameters': asdict(self.plant),
                'fitted': list(self.fitted), 'rms_residual': self.rms, 'residuals': self.residuals,
                'bic': self.bic, 'converged': self.converged}


def _bic(residuals: Array, count: int) -> float:
    """``n ln(max(RSS / n, RESOLUTION^2)) + p ln n`` (module docstring)."""
    n = max(residuals.size, 1)
    mean_square = max(float(residuals @ residuals) / n, RESOLUTION ** 2)
    return n * math.log(mean_square) + count * math.log(n)


def fit_model(kind: type, start: Mapping[str, float], fitted: tuple[str, ...], period: float,
              responses: list[RecordedResponse], at_zero: tuple[str, ...] = ()) -> Fit:
    """Least-squares fit of the parameters ``fitted`` of ``kind``.

    The unknowns are the logarithms of the parameters relative to their start (a
    damping starting at 0, or below ``1e-9 I / T``, starts at ``1e-3 I / T``: a logarithm
    does not climb from ``1e-35``), so that every parameter stays
    positive and the steps are relative (Levenberg-Marquardt); a value that leaves the
    ranges of :data:`~haptic_settle.theory.plants.PLANT_PARAMETERS` gets the clipped
    residual.  The parameters ``at_zero`` (dampings) are fitted linearly instead, bounded
    at 0 (trust region reflective): in a logarithm a damping only tends to 0, and an
    undamped joint's fit then keeps a residual of the model's (5e-9 of the step for the
    rigid LWR mock, above :data:`RESOLUTION`: the flexible model's extra parameters
    absorbed it and won the criterion on rigid data).
    """
    from scipy.optimize import least_squares  # here: see theory/stability.py, _crossings

    inertia = start.get('inertia', start.get('link_inertia', 0.19))
    least = 1e-3 * inertia / period
    scale = np.array([start[name] if start[name] > 1e-6 * least else least for name in fitted])
    linear = np.array([name in at_zero for name in fitted])
    x0 = np.where(linear, np.array([start[name] for name in fitted]) / scale, 0.0)

    def plant_of(x: Array) -> Plant:
        values = (scale * np.where(linear, x, np.exp(np.clip(x, -50.0, 50.0)))).tolist()
        return kind(**{**start, **dict(zip(fitted, values, strict=True))})

    size = sum(int(np.isfinite(r.samples).sum()) for r in responses)

    def residuals(x: Array) -> Array:
        try:
            return _residuals(plant_of(x), period, responses)
        except (ValueError, np.linalg.LinAlgError):
            return np.full(size, _CLIP)

    solution = least_squares(residuals, x0, method='trf' if linear.any() else 'lm',
                             bounds=(np.where(linear, 0.0, -np.inf), np.inf), xtol=1e-10,
                             ftol=1e-12, gtol=1e-12, max_nfev=_EVALUATIONS * len(fitted))
    plant = plant_of(solution.x)
    model = (PlantKind.RIGID if kind is RigidPlant else PlantKind.FLEXIBLE).value
    return Fit(model, plant, fitted, float(np.sqrt(np.mean(solution.fun ** 2))),
               int(solution.fun.size), _bic(solution.fun, len(fitted)), bool(solution.success))


def _flexible_starts(inertia: float, damping: float, known: Mapping[str, float]
                     ) -> list[list[dict]]:
    """Return the starts of the flexible fit: per joint resonance, one per share.

    The grid is the module constants ``_RESONANCES`` (Hz) and ``_SHARES``.
    """
    gain = known['torque_gain']
    groups = []
    for hertz in _RESONANCES:
        group = []
        for share in _SHARES:
            motor = share * inertia  # I_m / (1 + K_T)
            link = inertia - motor
            reduced = link * motor / inertia
            stiffness = reduced * (2.0 * math.pi * hertz) ** 2
            group.append({**known, 'link_inertia': link, 'motor_inertia': motor * (1.0 + gain),
                          'joint_stiffness': stiffness,
                          'joint_damping': 0.1 * math.sqrt(stiffness * reduced),
                          'motor_damping': max(damping, 0.0) * (1.0 + gain)})
        groups.append(group)
    return groups


@dataclass(frozen=True)
class Identification:
    """Both fits, the model the criterion picks, and what the picked plant predicts."""

    rigid: Fit
    flexible: Fit | None
    chosen: str
    criterion: str
    trials_used: int
    trials_skipped: int
    known: dict

    @property
    def plant(self) -> Plant:
        """The identified plant, of the chosen model."""
        return self.flexible.plant if self.chosen == PlantKind.FLEXIBLE else self.rigid.plant


def identify(recorder: ResponseRecorder, period: float, inertia: float | None,
             damping: float | None, known: Mapping[str, object] | None = None
             ) -> Identification | None:
    """Fit the rigid and the flexible model to the recorded responses; pick one (BIC).

    Parameters
    ----------
    recorder : ResponseRecorder
        The usable trials of the bag.
    period : float
        Sampling period ``T`` (s).
    inertia, damping : float or None
        Starting values (the momentum-balance estimate of Sect. VI.B), kg m^2, Nms/rad.
    known : mapping, optional
        Values of :data:`FLEXIBLE_KNOWN` (e.g. the bag's config); missing ones take
        their defaults.

    Returns
    -------
    Identification or None
        None without a usable trial.
    """
    responses = [r for r in recorder.responses if r.stable]
    if not responses:
        return None
    if len(responses) > MAX_TRIALS:
        pick = np.unique(np.linspace(0, len(responses) - 1, MAX_TRIALS).round().astype(int))
        responses = [responses[i] for i in pick]
    inertia = inertia if inertia and inertia > 0.0 else _SPECS['inertia'].default
    damping = damping if damping and damping > 0.0 else 0.0
    rigid = fit_model(RigidPlant, {'inertia': inertia, 'damping': damping, 'stiffness': 0.0},
                      ('inertia', 'damping'), period, responses, at_zero=('damping',))
    known = {name: float(known[name]) if known and isinstance(known.get(name), (int, float))
             else float(_SPECS[name].default) for name in FLEXIBLE_KNOWN}
    flexible = _fit_flexible(rigid.plant, known, period, responses)
    chosen = (PlantKind.FLEXIBLE if flexible is not None and flexible.bic < rigid.bic
              else PlantKind.RIGID).value
    criterion = (f'BIC = n ln(RSS/n) + p ln n: rigid {rigid.bic:.6g} (p = 2), flexible '
                 + (f'{flexible.bic:.6g} (p = {len(FLEXIBLE_FITTED)})' if flexible else
                    'not fitted') + f'; lower wins: {chosen}')
    return Identification(rigid, flexible, chosen, criterion, len(responses),
                          recorder.skipped + len(recorder.responses) - len(responses), known)


def _fit_flexible(rigid: RigidPlant, known: dict, period: float,
                  responses: list[RecordedResponse]) -> Fit | None:
    """Fit the flexible model from a grid of starts; None if unsampleable.

    At each joint resonance of the grid the start that fits best is refined, and the
    refined fit with the lowest BIC wins.  The resonance is what a local fit does not
    cross: refining only the best few starts overall (they shared one resonance) ended in
    a local minimum with the motor damping at 0 (rms 9e-3 of the step against 3e-15 for
    the exact plant, on one CPU and not on another).
    """
    try:
        substeps(FlexiblePlant(1.0, 1.0, 1.0, torque_rate=known['torque_rate']), period)
    except ValueError:
        return None
    fits = []
    for starts in _flexible_starts(rigid.inertia, rigid.damping, known):
        scored = []
        for start in starts:
            try:
                residual = _residuals(FlexiblePlant(**start), period, responses)
            except (ValueError, np.linalg.LinAlgError):
                continue
            scored.append((float(residual @ residual), start))
        if scored:
            best = min(scored, key=lambda item: item[0])[1]
            fits.append(fit_model(FlexiblePlant, best, FLEXIBLE_FITTED, period, responses))
    return min(fits, key=lambda fit: fit.bic) if fits else None


def predictions(identification: Identification, recorder: ResponseRecorder, period: float,
                delays: list[int], threshold: float, rule: SettlingRule | None = None
                ) -> dict:
    """Return what the identified plant predicts: per trial verdict and ``C*``, the theory.

    A trial is predicted to settle when the loop is stable and ``C* + max(hold_ticks,
    hold_fraction C*)`` fits in the experiment's window (``rule``,
    :class:`~haptic_settle.analysis.compare.SettlingRule`; None: no hold, the window each
    trial recorded).  Returns a JSON-ready dict: ``trials`` (trial, settled measured,
    stable and settled predicted, ``C*`` measured/predicted), counts of matching verdicts
    and ``C*`` (exact, and within one sample), and ``theory`` per total delay (``K_max``,
    ``B_max``, the optimum, the boundary) of the identified plant.
    """
    plant = identification.plant
    rule = rule or SettlingRule()
    loops = {d: delayed_loop(plant, float(d), period)
             for d in sorted({r.delay_ticks for r in recorder.responses} | set(delays))}
    trials = []
    for r in recorder.responses:
        loop = loops[r.delay_ticks]
        stable = bool(loop_is_stable(loop, r.stiffness, r.damping))
        cost = discrete_cost(loop, r.stiffness, r.damping, r.threshold) if stable else math.inf
        settles = bool(rule.settles([cost], [r.length], [r.stable])[0])
        trials.append({'trial': r.trial, 'K': r.stiffness, 'B': r.damping,
                       'delay_ticks': r.delay_ticks, 'stable': r.stable,
                       'predicted_stable': stable, 'predicted_settled': settles,
                       'Cstar': r.Cstar, 'predicted_Cstar': cost})
    settled = [t for t in trials if t['stable']]
    theory = []
    for d in delays:
        loop = loops[d]
        try:
            region = loop_stability_region(loop)
            best = loop_optimum(loop, threshold)
        except ValueError as error:
            theory.append({'total_delay_ticks': d, 'error': str(error)})
            continue
        theory.append({'total_delay_ticks': d, 'K_max': region.K_max, 'B_max': region.B_max,
                       'K_opt': best.K, 'B_opt': best.B, 'Cstar_opt': best.discrete_cost,
                       'boundary': region.boundary[::4].tolist()})
    return {
        'trials': trials,
        'verdicts_matching': sum(t['stable'] == t['predicted_settled'] for t in trials),
        'Cstar_exact': sum(t['Cstar'] == t['predicted_Cstar'] for t in settled),
        'Cstar_within_one': sum(abs(t['Cstar'] - t['predicted_Cstar']) <= 1.0
                                for t in settled),
        'settled_trials': len(settled), 'theory': theory}


def identification_dict(identification: Identification | None, recorder: ResponseRecorder,
                        period: float, delays: list[int], threshold: float,
                        rule: SettlingRule | None = None) -> dict | None:
    """``results.json``'s ``identification``: both fits, the choice, the predictions."""
    if identification is None:
        return None
    return {'rigid': identification.rigid.as_dict(),
            'flexible': identification.flexible.as_dict() if identification.flexible else None,
            'chosen': identification.chosen, 'criterion': identification.criterion,
            'known': identification.known, 'trials_used': identification.trials_used,
            'trials_skipped': identification.trials_skipped,
            'predictions': predictions(identification, recorder, period, delays, threshold,
                                       rule)}
