"""``report.md`` (figures and tables) and ``results.json`` (every number) of an analysis.

Every comparison names its model, ``<source> <model>`` (docs/models.md): e.g. the
``identified flexible`` model the identification selected, the ``estimated rigid``
model of the momentum balance (the paper's theory).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from haptic_settle.analysis.models import model_label, PlantModel
from haptic_settle.analysis.observer import EnergyRecorder, observer_series
from haptic_settle.plots.energy import EnergyPanel, figure_energy
from haptic_settle.plots.experiment import ModelCurves, write_figures
from haptic_settle.records.comparison import DelayComparison
from haptic_settle.records.plant import PlantEstimate

__all__ = ['render_report', 'write_outputs']

#: Trials listed one by one in the passivity section at most.
_LISTED = 10


def _fmt(value, digits: int = 4) -> str:
    """Format a table cell: '–' for none or not finite, whole floats as integers."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '–'
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e6:
        return str(int(value))
    if isinstance(value, float):
        return f'{value:.{digits}g}'
    return str(value)


def _spread(spread: dict, unit: str) -> str:
    """Format a :class:`~haptic_settle.records.plant.Spread` dict with its unit."""
    if not spread or not spread.get('count'):
        return 'not measured'
    return (f'std {_fmt(spread["std"], 3)} {unit}, range {_fmt(spread["min"])} .. '
            f'{_fmt(spread["max"])}, {spread["count"]} trials')


def render_report(results: dict) -> str:
    """Return the Markdown report of ``results``.

    Parameters
    ----------
    results : dict
        As returned by :func:`~haptic_settle.analysis.pipeline.analyze_bag`.

    Returns
    -------
    str
        Summary, problems, the models, the plant (Sect. VI.B), the experiment against
        the models and the optimal costs per delay (Sect. VI.D-E), the identification,
        passivity, the loop timing, the adaptive searches and the figures, as Markdown.
    """
    lines = [f'# Analysis of `{results["bag"]}`', '',
             f'{results["trials_analyzed"]} trials analyzed from {results["messages"]} messages '
             f'({results["storage"]}); settling band {results["threshold"]:.0%}; '
             f'{len(results["trials_without_response"])} more trials without a recorded '
             'response (refused, or no onset).', '']
    if results['problems']:
        lines += ['**Problems found in the bag:**', '']
        lines += [f'- {p}' for p in results['problems']] + ['']
    lines += _model_lines(results)
    lines += _plant_lines(results['plant']) + _comparison_lines(results['delays'])
    lines += _delay_lines(results['delays'])
    if results.get('identification'):
        lines += _identification_lines(results['identification'])
    lines += _passivity_lines(results)
    lines += _timing_section(results)
    if results.get('adaptive'):
        lines += _adaptive_lines(results['adaptive'])
    figures = results.get('figures') or {}
    if figures:
        lines += _figure_lines(figures)
    return '\n'.join(lines) + '\n'


def _model_lines(results: dict) -> list[str]:
    """Return the models the comparisons use, the selected one first (docs/models.md)."""
    models = results.get('models') or []
    selected = results.get('selected_model')
    why = ('the model the identification selected (lowest BIC); the estimated rigid model, '
           "the paper's theory on the plant of the momentum balance, beside it"
           if (selected or {}).get('source') == 'identified' else
           "the paper's theory on the plant of the momentum balance (no identification ran: "
           '`analyze --identify`)')
    lines = ['## Models', '',
             f'The headline comparison uses the **{model_label(selected)}** model: {why}. '
             'Every table names the model of its numbers.', '',
             '| model | source | selected | parameters | from |', '|---|---|---|---|---|']
    for m in models:
        values = ', '.join(f'{k} = {_fmt(v, 5)}' for k, v in m['parameters'].items())
        lines.append(f'| {m["model"]} | {m["source"]} | {"yes" if m["selected"] else ""} | '
                     f'{values} | {m["how"]} |')
    return lines + ['']


def _comparison_lines(delays: list[dict]) -> list[str]:
    """Return the table of the experiment against each model, per delay (Sect. VI.D-E)."""
    lines = ['## Experiment against the models (Sect. VI.D-E)', '',
             'Per total delay and model (the selected first): the trials it is checked on '
             '(settled or unstable, not left out), those whose verdict it predicts, the '
             'settled trials whose C* it predicts exactly, its best C* over the pairs '
             'tested and over all gains, and its stability limits.', '',
             '| total delay d | model | trials | verdicts predicted | C* predicted exactly | '
             'experiment C*_opt (K, B) | model, tested pairs | model C*_opt (K, B) | K_max | '
             'B_max |', '|---|---|---|---|---|---|---|---|---|---|']
    for d in delays:
        for m in d.get('models', []):
            name = model_label(m) + (' (selected)' if m['selected'] else '')
            best = (f'{_fmt(m["Cstar_opt"])} ({_fmt(m["K_opt"])}, {_fmt(m["B_opt"])})'
                    if not m.get('error') else m['error'])
            lines.append(
                f'| {d["total_delay_ticks"]} | {name} | {m["judged_trials"]} | '
                f'{m["verdicts_matching"]} of {m["judged_trials"]} | '
                f'{m["matching_trials"]} of {m["stable_trials"]} | {_fmt(d["Cstar_opt"])} '
                f'({_fmt(d["K_opt"])}, {_fmt(d["B_opt"])}) | {_fmt(m["grid_Cstar_opt"])} | '
                f'{best} | {_fmt(m["K_max"], 5)} | {_fmt(m["B_max"])} |')
    return lines + ['']


def _plant_lines(plant: dict) -> list[str]:
    """Return the table of the estimated plant and its spreads (Sect. VI.B)."""
    return ['## Plant as seen from the controller (Sect. VI.B): the estimated rigid model', '',
            '| quantity | estimate | spread over trials |', '|---|---|---|',
            f'| intrinsic delay from the stamps (ticks) | {_fmt(plant["delay_ticks"])} | '
            f'{_spread(plant["delay_stamps"], "ticks")} |',
            f'| intrinsic delay from the step onset (ticks) | '
            f'{_fmt(plant["delay_onset"]["value"])} | '
            f'{_spread(plant["delay_onset"], "ticks")} |',
            f'| inertia I (kg m²), momentum balance | {_fmt(plant["inertia"], 5)} | '
            f'{_spread(plant["inertia_spread"], "kg m²")} |',
            f'| physical damping b (Nms/rad) | {_fmt(plant["damping"], 3)} | '
            f'{_spread(plant["damping_spread"], "Nms/rad")} |',
            f'| Coulomb friction F (Nm) | {_fmt(plant["coulomb_friction"], 3)} | '
            f'{_spread(plant["coulomb_friction_spread"], "Nm")} |',
            f'| normalized damping δ = bT/I | {_fmt(plant["delta"], 3)} | |',
            f'| sampling period T (s) | {_fmt(plant["period"])} | |', '']


def _delay_lines(delays: list[dict]) -> list[str]:
    """Return the table of the optimal costs per delay, experiment and theory (Sect. VI.D-E)."""
    lines = ["## The estimated rigid model per total delay (the paper's theory, Sect. VI.D-E)",
             '',
             'The rigid model (eq. 1) of the estimated plant, whatever model is selected. Costs '
             'are discrete settling costs C* in sampling periods. "tested pairs" is its best '
             'over the (K, B) pairs the experiment tried; "C*_opt" its best over all gains, for '
             "the estimated damping and for δ = 0 (the paper's assumption); the rule of thumb "
             'is C0 (d + 1) (eq. 6).', '',
             '| total delay d | added | trials | stable | experiment C*_opt (K, B) | '
             'estimated rigid, tested pairs | estimated rigid C*_opt (K, B) | rigid, δ = 0 | '
             'estimated rigid C_opt (continuous) | rule of thumb | trials matching the '
             'estimated rigid model |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for d in delays:
        lines.append(
            f'| {d["total_delay_ticks"]} | {d["added_delay_ticks"]} | {d["trials"]} | '
            f'{_stable(d)} | {_fmt(d["Cstar_opt"])} ({_fmt(d["K_opt"])}, '
            f'{_fmt(d["B_opt"])}) | {_fmt(d["theory_grid_Cstar_opt"])} | '
            f'{_fmt(d["theory_Cstar_opt"])} ({_fmt(d["theory_K_opt"])}, '
            f'{_fmt(d["theory_B_opt"])}) | {_fmt(d["theory_Cstar_opt_undamped"])} | '
            f'{_fmt(d["theory_C_opt"])} | {_fmt(d["rule_of_thumb"])} | '
            f'{d["matching_trials"]} of {d["stable_trials"]} |')
    return lines


def _stable(delay: dict) -> str:
    """Return the stable trials of a delay, and how many of them stuck (if any)."""
    stuck = delay.get('stuck_trials')
    return f'{delay["stable_trials"]}' + (f' ({stuck} stuck)' if stuck else '')


def _identification_lines(found: dict) -> list[str]:
    """Return the fits of the rigid and the flexible model, the choice and its predictions."""
    lines = ['', '## Identified plant (rigid and flexible model, step responses)', '',
             f'Least squares over {found["trials_used"]} settled trials '
             f'({found["trials_skipped"]} not used); residuals as a share of each step. '
             f'{found["criterion"]}. Known (not fitted): '
             + ', '.join(f'{k} = {_fmt(v)}' for k, v in found['known'].items()) + '.', '',
             '| model | parameters | rms residual | BIC |', '|---|---|---|---|']
    for fit in (found['rigid'], found['flexible']):
        if fit:
            values = ', '.join(f'{k} = {_fmt(fit["parameters"][k], 5)}' for k in fit['fitted'])
            lines.append(f'| {fit["model"]} | {values} | {_fmt(fit["rms_residual"], 3)} | '
                         f'{_fmt(fit["bic"], 6)} |')
    p = found['predictions']
    lines += ['', f'The identified ({found["chosen"]}) plant predicts {p["verdicts_matching"]} of '
              f'{len(p["trials"])} verdicts (stable or not) and the C* of '
              f'{p["Cstar_exact"]} of {p["settled_trials"]} settled trials exactly '
              f'({p["Cstar_within_one"]} within one sample).', '',
              '| total delay d | K_max | B_max | C*_opt (K, B) |', '|---|---|---|---|']
    for t in p['theory']:
        lines.append(f'| {t["total_delay_ticks"]} | {_fmt(t.get("K_max"))} | '
                     f'{_fmt(t.get("B_max"))} | {_fmt(t.get("Cstar_opt"))} '
                     f'({_fmt(t.get("K_opt"))}, {_fmt(t.get("B_opt"))}) |')
    return lines


def _observer_damping(results: dict, trial: dict) -> float | None:
    """Return the damping (Nms/rad) of the plant a trial's observer used (``models``)."""
    for m in results.get('models') or []:
        if (m['model'], m['source']) == (trial.get('energy_model'), trial.get('energy_source')):
            return m['parameters'].get('damping')
    return None


def _gave_out(trial: dict) -> bool:
    """Whether the trial's wall gave out energy beyond the observer's tolerance."""
    least = trial.get('wall_energy_min')
    return least is not None and least < -(trial.get('energy_tolerance') or 0.0)


def _passivity_lines(results: dict) -> list[str]:
    """Return the passivity section: the observer's verdict per trial against ``b_min``."""
    trials = results['trials']
    lines = ['', '## Passivity (energy observer)', '',
             "From each trial's onset (docs/passivity.md): the energy the wall absorbs, E "
             "(J); where the damping b of a rigid plant is known, the device's dissipation D "
             'and the coupled port E + D, which *generated energy* when it went below 0 (below '
             "the observer's tolerance: rounding and the residual torque of the rest before "
             'the step). '
             'Beside it the theory: the device damping b_min the pair (K, B) needs at its '
             'delay to be passive (Colgate-Schenkel, `theory/passivity.py`); passive when '
             'b >= b_min. A step shows non-passivity only rarely (a held torque cannot show '
             'every violation, docs/passivity.md): an active pair that generated nothing is '
             'no contradiction, a passive pair that generated energy would be one.', '']
    observed = [t for t in trials if t.get('energy_model')]
    if observed:
        first = observed[0]
        damping = _observer_damping(results, first)
        lines += [f'Device terms with the {first["energy_source"]} {first["energy_model"]} '
                  f'plant, b = {_fmt(damping, 4)} Nms/rad.', '']
    whys = sorted({t['energy_why'] for t in trials if t.get('energy_why')})
    lines += [f'Not observed in full: {why} ('
              f'{sum(t.get("energy_why") == why for t in trials)} trials).' for why in whys]
    lines += ['' if whys else None,
              '| total delay d | trials | wall gave out energy (E < 0) | with the device '
              'terms | passive by the theory | generated energy | passive and generated | '
              'b_min (Nms/rad) |', '|---|---|---|---|---|---|---|---|']
    for d in results['delays']:
        mine = [t for t in trials if t['added_delay_ticks'] == d['added_delay_ticks']]
        needed = [t['b_min'] for t in mine if t.get('b_min') is not None]
        lines.append(
            f'| {d["total_delay_ticks"]} | {len(mine)} | '
            f'{sum(_gave_out(t) for t in mine)} | '
            f'{sum(bool(t.get("energy_model")) for t in mine)} | '
            f'{sum(t.get("passive") is True for t in mine)} | '
            f'{sum(t.get("energy_generated") is True for t in mine)} | '
            f'{sum(t.get("passive") is True and t.get("energy_generated") is True for t in mine)}'
            f' | {_fmt(min(needed, default=None), 3)} .. {_fmt(max(needed, default=None), 3)} |')
    groups = (
        ('Passive by the theory and by the observer (no energy generated)',
         lambda t: t.get('passive') is True and t.get('energy_generated') is False),
        ('Passive by the theory, yet the coupled port generated energy',
         lambda t: t.get('passive') is True and t.get('energy_generated') is True),
        ('Active by the theory (b < b_min), and the coupled port generated energy',
         lambda t: t.get('passive') is False and t.get('energy_generated') is True),
        ('Active by the theory, no energy generated under the step',
         lambda t: t.get('passive') is False and t.get('energy_generated') is False))
    for title, belongs in groups:
        found = [t for t in trials if belongs(t)]
        if found:
            listed = ', '.join(_passivity_cell(t) for t in found[:_LISTED])
            lines += ['', f'{title} ({len(found)}): {listed}'
                      + (', ...' if len(found) > _LISTED else '') + '.']
    return [line for line in lines if line is not None]


def _passivity_cell(trial: dict) -> str:
    """Name one trial of the passivity section: its pair, ``b_min`` and least port energy."""
    return (f'{trial["trial"]} (K {_fmt(trial["K"])}, B {_fmt(trial["B"])}, d '
            f'{_fmt(trial["delay_ticks"])}: b_min {_fmt(trial["b_min"], 3)}, E + D down to '
            f'{_fmt(trial["coupled_energy_min"], 3)} J)')


def _adaptive_lines(reports: list[dict]) -> list[str]:
    """Return the table of the adaptive searches: predicted and measured optimum per delay."""
    lines = ['', '## Adaptive search (`mode: adaptive`)', '',
             'Per added delay: the optimum the search predicted with its model of the probes '
             '(estimated rigid: their momentum balance; identified flexible: the fit to their '
             'responses), the best measured, the trials it took (probes included at the '
             'first) and why the search stopped.', '',
             '| total delay d | predicted by | predicted C*_opt (K, B) | measured C*_opt (K, B) '
             '| trials | stopped |', '|---|---|---|---|---|---|']
    for report in reports:
        predicted, measured = report.get('predicted') or {}, report.get('measured') or {}
        lines.append(
            f'| {_fmt(predicted.get("total_delay_ticks"))} | '
            f'{model_label(predicted) if predicted else "–"} | '
            f'{_fmt(predicted.get("Cstar"))} ({_fmt(predicted.get("K"))}, '
            f'{_fmt(predicted.get("B"))}) | {_fmt(measured.get("Cstar"))} '
            f'({_fmt(measured.get("K"))}, {_fmt(measured.get("B"))}) | '
            f'{report.get("trials")} | {report.get("stopped")} |')
    return lines


def _figure_lines(figures: dict[str, str]) -> list[str]:
    """Return the figures (name -> file) with their captions (Figs. 8, 9, 10)."""
    lines = ['', '## Figures', '']
    captions = {'fig8': 'Fig. 8: stability boundaries, theory (left), experiment (right)',
                'fig10': 'Fig. 10: optimal costs over the total delay',
                'energy': 'Energy observer of a passive and an active pair'}
    for name, file in figures.items():
        caption = captions.get(name) or (f'Fig. 9: cost maps at d = {name[len("fig9_d"):]} '
                                         '(theory left, experiment right)')
        lines += [f'### {caption}', '', f'![{caption}]({file})', '']
    return lines


def _timing_section(results: dict) -> list[str]:
    """Lines of "Loop timing": per delay, the trials, the disturbed ones, the applied delays."""
    lines = ['', '## Loop timing', '',
             'Which command the joint applied at each tick from the excitation to the end of '
             'each trial (from `joint_states.effort`, else from the momentum balance). A trial '
             'is *disturbed* when a tick applied other than the nominal delay (a late, held, '
             'skipped or early command); disturbed trials are left out of the stability '
             'boundary, the cost map and the optimum, and drawn apart in Figs. 8 and 9.', '',
             '| total delay d | added | trials | disturbed | late ticks | skipped commands | '
             'not audited | applied delay: ticks |', '|---|---|---|---|---|---|---|---|']
    for d in results['delays']:
        trials = [t for t in results['trials']
                  if t['added_delay_ticks'] == d['added_delay_ticks']]
        histogram: dict[int, int] = {}
        for trial in trials:
            for lag, count in (trial.get('applied_delay_histogram') or {}).items():
                histogram[int(lag)] = histogram.get(int(lag), 0) + count
        shown = ', '.join(f'{lag}: {count}' for lag, count in sorted(histogram.items()))
        lines.append(
            f'| {d["total_delay_ticks"]} | {d["added_delay_ticks"]} | {len(trials)} | '
            f'{sum(bool(t.get("disturbed")) for t in trials)} | '
            f'{sum(t.get("late_ticks") or 0 for t in trials)} | '
            f'{sum(t.get("skipped_commands") or 0 for t in trials)} | '
            f'{sum(t.get("disturbed") is None for t in trials)} | {shown or "–"} |')
    disturbed = [t for t in results['trials'] if t.get('disturbed')]
    if disturbed:
        lines += ['', f'Disturbed trials ({len(disturbed)}): ' + ', '.join(
            f'{t["trial"]} (K {_fmt(t["K"])}, B {_fmt(t["B"])}, applied delay '
            f'{"..".join(map(str, t["applied_delay_ticks"] or ["?"]))})'
            for t in disturbed[:20])
            + (', ...' if len(disturbed) > 20 else '') + '.']
    return lines


def write_outputs(results: dict, plant: PlantEstimate, comparisons: list[DelayComparison],
                  threshold: float, out_dir: Path, figures: bool = True,
                  selected: PlantModel | None = None,
                  energies: EnergyRecorder | None = None) -> None:
    """Write the figures (optional), ``report.md`` and ``results.json`` into ``out_dir``.

    Fills ``results['figures']`` (name -> file) and ``results['report']`` in place.

    Parameters
    ----------
    results : dict
        As returned by :func:`~haptic_settle.analysis.pipeline.analyze_bag`.
    plant : PlantEstimate
        The estimated plant (period in s, inertia in kg m^2, damping in Nms/rad).
    comparisons : list of DelayComparison
        One per delay.
    threshold : float
        Settling band as a fraction of the step, in (0, 1).
    out_dir : Path
        Created if missing.
    figures : bool
        Draw Figs. 8, 9, 10 (only with a known inertia) and the energy observer.
    selected : PlantModel, optional
        The model of the headline comparison (None or the estimated one: the figures'
        theory is the estimated rigid model's).
    energies : EnergyRecorder, optional
        The observer of the trials; its passive and active pair are drawn.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    results['figures'] = {}
    if figures and plant.inertia:
        curves = None
        if selected is not None and selected.source == 'identified' \
                and results.get('identification'):
            curves = ModelCurves(selected.label, selected.plant, {
                t['total_delay_ticks']: t
                for t in results['identification']['predictions']['theory']})
        results['figures'] = write_figures(plant, comparisons, threshold, out_dir, curves)
    if figures and energies is not None and energies.shown:
        results['figures']['energy'] = _energy_figure(results, energies,
                                                      out_dir / 'energy_observer.png').name
    results['report'] = 'report.md'
    (out_dir / 'report.md').write_text(render_report(results))
    (out_dir / 'results.json').write_text(json.dumps(results, indent=1, allow_nan=False))


def _energy_figure(results: dict, energies: EnergyRecorder, path: Path) -> Path:
    """Draw the observer of the recorder's passive and active pair (those it has)."""
    delays = {t['trial']: t['delay_ticks'] for t in results['trials']}
    panels = []
    for name in ('passive', 'active'):
        if name not in energies.shown:
            continue
        data, plant, fields = energies.shown[name]
        trial = int(data.event.get('trial', -1))
        relation = '>=' if fields['passive'] else '<'
        generated = ('generated energy' if fields['energy_generated']
                     else 'generated no energy')
        panels.append(EnergyPanel(
            f'{name} pair: trial {trial}, K = {_fmt(data.event["K"])} Nm/rad, '
            f'B = {_fmt(data.event["B"])} Nms/rad, d = {delays.get(trial)}\n'
            f'{plant.source} {plant.model} b = {_fmt(plant.damping, 3)} {relation} b_min = '
            f'{_fmt(fields["b_min"], 3)} Nms/rad; {generated}',
            *observer_series(data, plant)))
    missing = [name for name in ('passive', 'active') if name not in energies.shown]
    note = (f'no {missing[0]} pair in the bag (by the theory, with the device damping)'
            if missing else '')
    return figure_energy(panels, path, note)
