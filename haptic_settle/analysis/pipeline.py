"""The offline analysis of one bag: :func:`analyze_bag` (used by the CLI, the node, the demo).

One streaming pass over the bag (:mod:`~haptic_settle.bag.reader`) feeds the
segmentation (:mod:`~haptic_settle.analysis.trials`); each trial is measured
(:mod:`~haptic_settle.analysis.measure`) as soon as its samples are complete and
its samples are dropped, so memory does not grow with the bag; its energy observer
runs then too (:mod:`~haptic_settle.analysis.observer`).  Then the plant is estimated
(:mod:`~haptic_settle.analysis.estimate`), optionally identified
(:mod:`~haptic_settle.analysis.identify`), the model of the headline comparison selected
(:mod:`~haptic_settle.analysis.models`), each delay is compared with it and with the
estimated rigid model (:mod:`~haptic_settle.analysis.compare`), and figures,
``report.md`` and ``results.json`` are written (:mod:`~haptic_settle.plots.experiment`,
:mod:`~haptic_settle.analysis.report`).  A bag whose driver declares no rigid plant is
read a second time for the observer's device terms with the estimated plant (its
samples are gone after the first pass).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
import json
import math
from pathlib import Path
import time

from haptic_settle.analysis.compare import (
    compare_delays,
    compare_model,
    estimated_comparison,
    model_costs,
    predicted_settled,
    SettlingRule,
)
from haptic_settle.analysis.estimate import estimate_plant
from haptic_settle.analysis.identify import (
    Identification,
    identification_dict,
    identify,
    ResponseRecorder,
)
from haptic_settle.analysis.measure import measure_trial
from haptic_settle.analysis.models import (
    configured_model,
    estimated_model,
    identified_model,
    PlantModel,
    selected_model,
)
from haptic_settle.analysis.observer import EnergyRecorder, observer_plant
from haptic_settle.analysis.selection import select, Selection
from haptic_settle.analysis.trials import TrialCutter, TrialData
from haptic_settle.bag.reader import BagError, stream_bag, StreamReport
from haptic_settle.records.choices import PlantKind
from haptic_settle.records.comparison import DelayComparison, jsonable
from haptic_settle.records.measurement import TrialMeasurement
from haptic_settle.records.plant import PlantEstimate
import numpy as np

__all__ = ['DEFAULT_THRESHOLD', 'analyze_bag']

#: Settling band when neither the caller nor the bag gives one (2 %, Sect. IV).
DEFAULT_THRESHOLD = 0.02
#: Trials left out that are named one by one in the problems.
_LISTED = 10


def _trial_dict(m: TrialMeasurement, theory_cost: float, predicted: tuple[float, bool | None],
                observed: dict) -> dict:
    """Return the entry of ``results.json``'s ``trials`` list for one measured trial.

    ``theory_cost``: the estimated rigid model's ``C*``; ``predicted``: the selected
    model's ``C*`` and whether it predicts the trial to settle; ``observed``: the energy
    observer's fields (:data:`~haptic_settle.analysis.observer.FIELDS`).
    """
    return {'trial': m.trial, 'K': m.stiffness, 'B': m.damping,
            'added_delay_ticks': m.added_delay_ticks, 'delay_ticks': m.delay_ticks,
            'delay_stamps': m.delay_stamps, 'delay_onset': m.delay_onset,
            'verdict': m.verdict, 'stable': m.stable, 'Cstar': m.Cstar,
            'Cstar_recorded': m.Cstar_recorded, 'theory_Cstar': theory_cost,
            'predicted_Cstar': predicted[0], 'predicted_settled': predicted[1],
            'inertia': m.inertia, 'damping': m.physical_damping, 'missing': m.missing,
            **(m.timing.as_dict() if m.timing is not None else {'disturbed': None}),
            **observed}


class _Progress:
    """Turns message counts into a progress callback line every ``every`` seconds."""

    def __init__(self, report: Callable[[str], None], trials: Callable[[], int],
                 every: float = 2.0) -> None:
        self.report = report
        self.trials = trials
        self.every = every
        self.start = time.monotonic()
        self.last = self.start

    def __call__(self, done: int, expected: int) -> None:
        """Report ``done`` of ``expected`` messages, at most every ``every`` seconds."""
        now = time.monotonic()
        if now - self.last < self.every:
            return
        self.last = now
        share = done / expected if expected else 0.0
        left = (now - self.start) * (1.0 - share) / share if share > 0 else math.nan
        self.report(f'read {done} of {expected} messages ({share:.0%}), '
                    f'{self.trials()} trials, about {left:.0f} s left')


def analyze_bag(path: str | Path, out_dir: str | Path | None = None,
                threshold: float | None = None, *, figures: bool = True,
                topics: dict[str, str] | None = None, namespace: str | None = None,
                joint: str | None = None, identify_plant: bool = False,
                progress: Callable[[str], None] | None = None) -> dict:
    """Analyze an experiment bag; return the results (the content of ``results.json``).

    Parameters
    ----------
    path : str or Path
        rosbag2 bag (directory, MCAP or sqlite3) or a storage file.
    out_dir : str or Path, optional
        Where ``results.json``, ``report.md`` and the PNG figures go; nothing is
        written without it.
    threshold : float, optional
        Settling band in (0, 1); default: the bag's (trial events), else 2 %.
    figures : bool
        Draw Figs. 8, 9, 10 (only with ``out_dir``).
    topics, namespace, joint
        The topic names (``{'joint_states': '/lwr/joint_states', ...}``), their
        namespace (``'/lwr'``), the joint; default: what the bag's ``config`` record
        names, else the only candidate (:func:`~haptic_settle.analysis.selection.select`).
    identify_plant : bool
        Also fit the rigid and the flexible model to the responses
        (:mod:`~haptic_settle.analysis.identify`, ``results['identification']``; seconds
        to tens of seconds per bag).
    progress : callable, optional
        Receives a progress line (messages read, trials, time left) every 2 s.

    Returns
    -------
    dict
        docs/CONTRACT.md, Analysis results: ``plant`` (``delay_ticks``, ``inertia``,
        ``damping``, their spreads, ...), ``selected_model`` and ``models`` (the plant
        models compared with), ``delays`` (one entry per total delay: ``total_delay_ticks``,
        ``trials``, ``stable_trials``, ``Cstar_opt``, ``K_opt``, ``B_opt``, the estimated
        rigid model's ``theory_*``, ``models``: the experiment against each model, the
        selected first), ``trials`` (one entry per trial, with the selected model's
        ``predicted_Cstar`` and the energy observer), ``adaptive`` (the adaptive
        schedule's reports, one per delay), ``problems`` (one sentence per problem found
        in the bag), ``topics`` and ``joint`` (what was read), counts.

    Raises
    ------
    BagError
        Nothing could be analyzed (no bag, unreadable, no topics, no complete trial), or
        the topics or the joint cannot be told (the message lists the candidates).
    """
    if threshold is not None and not 0.0 < threshold < 1.0:
        raise ValueError(f'threshold must be in (0, 1), got {threshold}')
    path = Path(path)
    chosen = select(path, topics, namespace, joint)
    read = _read_trials(path, threshold, topics=chosen.topics, joint=chosen.joint,
                        progress=progress)
    problems = _problems(read)
    if not read.measurements:
        what = '; '.join(problems + _events_seen(read.cutter))
        raise BagError(f'{path}: no complete trial to analyze ({what})')
    if problems:
        problems.append(f'analyzed the {len(read.measurements)} complete trials')
    if threshold is None:
        threshold = Counter(m.threshold for m in read.measurements).most_common(1)[0][0]
    cutter = read.cutter
    period = cutter.period or float(cutter.config.get('period') or 1e-3)
    plant = estimate_plant(read.measurements, period)
    comparisons = compare_delays(read.measurements, plant, threshold)
    found, identification = (_identification(read, plant, comparisons, threshold)
                             if identify_plant else (None, None))
    models = _Models(estimated_model(plant), None if found is None else identified_model(found),
                     configured_model(cutter.declared_plant()))
    _observe_pending(path, chosen, read, models, progress)
    results = _results(path, read, problems, threshold, plant, comparisons, models,
                       SettlingRule.of(cutter.config), identification)
    results['identification'] = jsonable(identification) if identify_plant else None
    if out_dir is not None:
        from haptic_settle.analysis.report import write_outputs  # matplotlib only when drawing
        write_outputs(results, plant, comparisons, threshold, Path(out_dir), figures=figures,
                      selected=models.selected, energies=read.energies)
    return results


@dataclass(frozen=True)
class _Models:
    """The models of an analysis (:mod:`~haptic_settle.analysis.models`)."""

    estimated: PlantModel | None
    identified: PlantModel | None
    configured: PlantModel | None

    @property
    def selected(self) -> PlantModel | None:
        """The model of the headline comparison."""
        return selected_model(self.estimated, self.identified)

    def used(self) -> list[PlantModel]:
        """Return the selected model, the estimated one and the configured one, each once."""
        used = []
        for model in (self.selected, self.estimated, self.configured):
            if model is not None and all(model.key != other.key for other in used):
                used.append(model)
        return used


@dataclass
class _Read:
    """What one streaming pass over a bag gave: measured and incomplete trials."""

    stream: StreamReport
    cutter: TrialCutter
    measurements: list[TrialMeasurement]
    incomplete: list[int]
    """Numbers of the trials whose samples end before the trial (truncated bag)."""
    responses: ResponseRecorder
    """The first samples of the usable trials, for :mod:`~haptic_settle.analysis.identify`."""
    energies: EnergyRecorder
    """The energy observer of every trial (:mod:`~haptic_settle.analysis.observer`)."""
    pending: set[int]
    """Trials whose driver declared no plant: their device terms wait for the estimate."""


def _read_trials(path: Path, threshold: float | None, *, topics: dict[str, str] | None,
                 joint: str | None, progress: Callable[[str], None] | None) -> _Read:
    """Stream the bag, cut it into trials and measure each one as it completes.

    Parameters are those of :func:`analyze_bag`; ``threshold`` None measures each trial
    with the band its trial event names.
    """
    measurements: list[TrialMeasurement] = []
    incomplete: list[int] = []
    responses = ResponseRecorder()
    energies = EnergyRecorder()
    pending: set[int] = set()

    def on_trial(data: TrialData) -> None:
        # The recording ended inside the trial (truncated bag): its response is cut short.
        if np.isnan(data.position[-1]):
            incomplete.append(int(data.event.get('trial', -1)))
            return
        measurements.append(measure_trial(data, threshold))
        responses.add(data, measurements[-1])
        plant, why = observer_plant(configured_model(cutter.declared_plant()))
        if plant is None and not why:
            pending.add(measurements[-1].trial)
        energies.add(data, measurements[-1].delay_ticks, plant, why,
                     cutter.config.get('rest_tolerance'))

    cutter = TrialCutter(on_trial=on_trial)
    reporter = _Progress(progress, lambda: len(measurements)) if progress else None
    stream = stream_bag(path, cutter, topics=topics, joint=joint, progress=reporter)
    cutter.finish()
    return _Read(stream, cutter, measurements, incomplete, responses, energies, pending)


def _observe_pending(path: Path, chosen: Selection, read: _Read, models: _Models,
                     progress: Callable[[str], None] | None) -> None:
    """Give the pending trials the device terms of the estimated plant (a second pass).

    Only when the selected model is rigid (a flexible joint's dampers are not seen from
    the link); otherwise, or without an estimate, they keep the wall's terms and say why.
    """
    if not read.pending:
        return
    selected = models.selected
    plant, why = observer_plant(models.estimated)
    if selected is not None and selected.model != PlantKind.RIGID:
        plant, why = None, observer_plant(selected)[1]
    if plant is None:
        why = why or 'the driver declares no plant and the inertia could not be estimated'
        for trial in read.pending:
            read.energies.observed[trial]['energy_why'] = \
                read.energies.observed[trial]['energy_why'] or why
        return
    delays = {m.trial: m.delay_ticks for m in read.measurements}

    def on_trial(data: TrialData) -> None:
        trial = int(data.event.get('trial', -1))
        if trial in read.pending and not np.isnan(data.position[-1]):
            read.energies.add(data, delays[trial], plant,
                              rest_tolerance=read.cutter.config.get('rest_tolerance'))

    cutter = TrialCutter(on_trial=on_trial)
    reporter = _Progress(lambda line: progress(f'energy observer: {line}'),
                         lambda: len(read.pending)) if progress else None
    stream_bag(path, cutter, topics=chosen.topics, joint=chosen.joint, progress=reporter)
    cutter.finish()


def _identification(read: _Read, plant: PlantEstimate, comparisons: list[DelayComparison],
                    threshold: float) -> tuple[Identification | None, dict | None]:
    """Fit the rigid and the flexible model to the responses (:mod:`.identify`).

    Returns the identification and ``results.json``'s ``identification`` (None, None
    without a usable trial).
    """
    found = identify(read.responses, plant.period, plant.inertia, plant.damping,
                     read.cutter.declared_plant())
    return found, identification_dict(found, read.responses, plant.period,
                                      [c.total_delay_ticks for c in comparisons], threshold,
                                      SettlingRule.of(read.cutter.config))


def _problems(read: _Read) -> list[str]:
    """One sentence per problem of the bag: the reader's, then the trials' and events'."""
    problems = list(read.stream.problems)
    incomplete, cutter = read.incomplete, read.cutter
    if incomplete:
        problems.append(f'{len(incomplete)} trials whose samples end before the trial left out '
                        f'(trials {incomplete[:5]}{"..." if len(incomplete) > 5 else ""})')
    if unjudged := [m.trial for m in read.measurements if m.unjudged]:
        problems.append(f'{len(unjudged)} trials the experiment could not judge (no clean '
                        f'attempt) left out of the boundary and the optimum (trials '
                        f'{unjudged[:_LISTED]}{"..." if len(unjudged) > _LISTED else ""})')
    if gaps := [m for m in read.measurements if m.missing]:
        problems.append(f'{len(gaps)} trials miss {sum(m.missing for m in gaps)} samples of '
                        'their response; a missing sample counts as outside the band')
    for number, why in cutter.skipped[:_LISTED]:
        problems.append(f'trial {number} left out: {why}')
    if len(cutter.skipped) > _LISTED:
        problems.append(f'{len(cutter.skipped) - _LISTED} more trials left out (trials '
                        f'{[n for n, _ in cutter.skipped[_LISTED:]][:10]})')
    if cutter.bad_events:
        problems.append(f'{cutter.bad_events} unreadable trial events skipped')
    if cutter.dropped_samples:
        problems.append(f'{cutter.dropped_samples} samples outside any trial window dropped')
    return problems


def _events_seen(cutter: TrialCutter) -> list[str]:
    """Say what the trials topic held when no trial could be analyzed."""
    verdicts = Counter(str(e.get('verdict')) for e in cutter.without_response)
    seen = [f'{count} {verdict} trials without a response' for verdict, count in
            sorted(verdicts.items())]
    reports = [note for note in cutter.notes if note.get('event') != 'driver']
    if reports:
        seen.append(f'{len(reports)} schedule reports')
    return seen or ['no trial events' + ('' if cutter.config else ' and no config event')]


def _delay_models(comparison: DelayComparison, plant: PlantEstimate, models: _Models,
                  theory: dict[int, dict], rule: SettlingRule, threshold: float
                  ) -> tuple[list, np.ndarray]:
    """Compare one delay with the selected model and the estimated rigid one (where they differ).

    Returns the ``delays[].models`` entries, the selected first, and the selected
    model's predicted ``C*`` of each trial (NaN without a model).
    """
    selected, entries = models.selected, []
    costs = np.full(len(comparison.measurements), math.nan)
    if selected is not None and selected.source == 'identified':
        stiffness = np.array([m.stiffness for m in comparison.measurements])
        damping = np.array([m.damping for m in comparison.measurements])
        costs = model_costs(selected.plant, plant.period, comparison.total_delay_ticks,
                            threshold, stiffness, damping)
        entries.append(compare_model(selected.model, selected.source, True,
                                     comparison.measurements, costs, rule,
                                     theory.get(comparison.total_delay_ticks, {})))
    estimated = estimated_comparison(comparison, plant, rule, not entries)
    if estimated is not None:
        entries.append(estimated)
        if estimated.selected:
            costs = comparison.theory_trial_costs
    return [entry.as_dict() for entry in entries], costs


def _results(path: Path, read: _Read, problems: list[str], threshold: float,
             plant: PlantEstimate, comparisons: list[DelayComparison], models: _Models,
             rule: SettlingRule, identification: dict | None) -> dict:
    """Return the content of ``results.json`` (see :func:`analyze_bag`, Returns).

    ``identification``: as in ``results['identification']``; its theory per delay is the
    identified model's in ``delays[].models``.
    """
    stream, cutter = read.stream, read.cutter
    theory = {t['total_delay_ticks']: t for t in identification['predictions']['theory']} \
        if identification else {}
    trials, delays = [], []
    for comparison in comparisons:
        entries, costs = _delay_models(comparison, plant, models, theory, rule, threshold)
        delays.append({**comparison.as_dict(), 'models': entries})
        settles = predicted_settled(comparison.measurements, costs, rule)
        for m, cost, predicted, settled in zip(comparison.measurements,
                                               comparison.theory_trial_costs, costs, settles,
                                               strict=True):
            trials.append(_trial_dict(m, float(cost), (
                float(predicted), None if math.isnan(predicted) else bool(settled)),
                read.energies.observed.get(m.trial, {})))
    selected = models.selected
    return jsonable({
        'bag': str(path), 'storage': stream.storage, 'topics': stream.topics,
        'joint': stream.joint,
        'messages': stream.messages, 'problems': problems, 'threshold': threshold,
        'config': cutter.config, 'trials_analyzed': len(read.measurements),
        'trials_incomplete': len(read.incomplete),
        'trials_left_out': [{'trial': number, 'why': why} for number, why in cutter.skipped],
        'attempts_repeated': [{k: e.get(k) for k in ('trial', 'attempt', 'verdict', 'reason')}
                              for e in cutter.repeated],
        'trials_without_response': [
            {k: e.get(k) for k in ('trial', 'K', 'B', 'added_delay_ticks', 'verdict', 'reason')}
            for e in cutter.without_response],
        'plant': plant.as_dict(),
        'selected_model': None if selected is None else {'model': selected.model,
                                                         'source': selected.source},
        'models': [{**m.as_dict(), 'selected': m is selected} for m in models.used()],
        'delays': delays,
        'adaptive': [n for n in cutter.notes if n.get('event') == 'adaptive'],
        'trials': sorted(trials, key=lambda t: t['trial']), 'figures': {},
    })


def load_results(out_dir: str | Path) -> dict:
    """Read back ``results.json`` from an output directory.

    Parameters
    ----------
    out_dir : str or Path
        The output directory of :func:`analyze_bag`.

    Returns
    -------
    dict
        The results.
    """
    return json.loads((Path(out_dir) / 'results.json').read_text())
