"""Theory sub-commands of ``haptic-settle``: optimum, stability, passivity, rule, design, figures.

Every command prints an aligned table, or with ``--json`` one JSON object whose keys
are fixed (scripts rely on them).  Thresholds are fractions of the deflection, given
as ``0.02`` or ``2%``.  Invalid numbers raise :class:`ValueError`, which the
``haptic-settle`` entry point prints as one line with exit code 2.  Long computations
report their progress on stderr.
"""

import argparse
from collections.abc import Callable, Iterable, Sequence
from fractions import Fraction
import json
import math
from pathlib import Path
import sys
import time
from typing import TextIO

from haptic_settle.theory.design import (
    delay_budget,
    DelayBudget,
    design,
    passive_design,
    robust_gains,
)
from haptic_settle.theory.normalization import check_number, normalize, validate_threshold
from haptic_settle.theory.optimum import optimum
from haptic_settle.theory.passivity import b_min, passive_limit, passivity_bound
from haptic_settle.theory.rule import linear_rule, optimal_cost, REFERENCE_DELAY
from haptic_settle.theory.stability import stability_region

__all__ = ['Progress', 'register']

#: Delay factors of the ``rule`` table (Fig. 7).
RULE_DELAYS = tuple(range(9))
THRESHOLD_HELP = 'settling band as a fraction of the deflection: 0.02 or 2%%'


class Progress:
    """Report ``step N of M`` with elapsed and estimated remaining time on a stream.

    Called as ``progress(step, total, what)`` after step ``step`` of ``total`` is done;
    the estimate assumes the remaining steps take as long as the finished ones did on
    average.
    """

    def __init__(self, task: str, stream: TextIO | None = None):
        self.task = task
        self.stream = sys.stderr if stream is None else stream
        self.start = time.monotonic()

    def __call__(self, step: int, total: int, what: str) -> None:
        """Print one progress line for finished step ``step`` of ``total``."""
        elapsed = time.monotonic() - self.start
        left = elapsed / step * (total - step) if step else math.nan
        print(f'{self.task}: step {step} of {total} ({what}), elapsed {elapsed:.1f} s, '
              f'about {left:.1f} s left', file=self.stream, flush=True)


def _number(text: str, option: str, *, minimum: float | None = None,
            positive: bool = False) -> float:
    """Parse a finite number (``0.5``, ``2e-3`` or a fraction ``1/3``), with a one-line error."""
    try:
        value = float(text)
    except ValueError:
        try:
            value = float(Fraction(text))
        except (ValueError, ZeroDivisionError):
            raise ValueError(f'{option} must be a number, got {text!r}') from None
    return check_number(option, value, minimum=minimum, positive=positive, given=text)


def _threshold(text: str) -> float:
    """Parse ``0.02`` or ``2%`` into the fraction 0.02."""
    stripped = text.strip()
    percent = stripped.endswith('%')
    value = _number(stripped.removesuffix('%'), '--threshold') / (100.0 if percent else 1.0)
    try:
        return validate_threshold(value)
    except ValueError:
        raise ValueError(f'--threshold must be a fraction in (0, 1) such as 0.02, or a '
                         f'percentage such as 2%, got {text!r}') from None


def _json_value(value):
    """Map non-finite floats to ``null`` (strict JSON) and tuples to lists, recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _json_value(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_json_value(item) for item in value]
    return value


def _format(value) -> str:
    """Format one table cell: floats to 6 significant digits, sequences comma-separated."""
    if isinstance(value, float):
        return f'{value:.6g}'
    if isinstance(value, list | tuple):
        return ', '.join(_format(item) for item in value)
    return str(value)


def _table(rows: Iterable[Sequence], header: Sequence[str] | None = None) -> str:
    """Return ``rows`` as text columns, left-aligned labels, right-aligned numbers."""
    cells = [[_format(value) for value in row] for row in rows]
    if header is not None:
        cells.insert(0, list(header))
    widths = [max(len(row[i]) for row in cells) for i in range(len(cells[0]))]
    lines = []
    for row in cells:
        first, *rest = row
        lines.append('  '.join([first.ljust(widths[0])]
                               + [cell.rjust(width) for cell, width in zip(rest, widths[1:],
                                                                           strict=True)]
                               ).rstrip())
    if header is not None:
        lines.insert(1, '  '.join('-' * width for width in widths))
    return '\n'.join(lines)


def _emit(args: argparse.Namespace, payload: dict, text: Callable[[], str]) -> int:
    """Print ``payload`` as JSON with ``--json``, else the human-readable ``text()``."""
    if args.json:
        print(json.dumps(_json_value(payload), allow_nan=False))
    else:
        print(text())
    return 0


def _physical(args: argparse.Namespace) -> tuple[float, float]:
    """Return ``(gamma, delta)`` of ``--gamma``/``--delta`` (normalized, Table I)."""
    return (_number(args.gamma, '--gamma', minimum=0.0),
            _number(args.delta, '--delta', minimum=0.0))


def _stability(args: argparse.Namespace) -> int:
    """Run ``stability``: the stable region (Figs. 3 and 4)."""
    delay = _number(args.delay, '--delay', minimum=0.0)
    gamma, delta = _physical(args)
    region = stability_region(delay, gamma=gamma, delta=delta)
    payload = {
        'delay': delay, 'gamma': gamma, 'delta': delta,
        'alpha_max': region.alpha_max, 'beta_at_alpha_max': region.beta_at_alpha_max,
        'bounding_box': list(region.bounding_box),
        'boundary': region.boundary.tolist(),
    }
    alpha_min, alpha_max, beta_min, beta_max = region.bounding_box

    def text() -> str:
        summary = _table([
            ('delay d', delay), ('gamma', gamma), ('delta', delta),
            ('alpha_max', region.alpha_max), ('beta_at_alpha_max', region.beta_at_alpha_max),
            ('alpha range', (alpha_min, alpha_max)), ('beta range', (beta_min, beta_max)),
        ])
        return f'{summary}\n\n{_boundary_text(region.boundary, ("alpha", "beta"))}'

    return _emit(args, payload, text)


def _boundary_text(boundary, header: tuple[str, str]) -> str:
    """Return a region's boundary as text: its size and about 17 of its points."""
    step = max(1, (len(boundary) - 1) // 16)
    points = _table(boundary[::step].tolist(), header=header)
    return f'boundary: {len(boundary)} points, 1 in {step} shown (--json gives all)\n{points}'


def _optimum(args: argparse.Namespace) -> int:
    """Run ``optimum``: the optimal gains (Table II)."""
    delay = _number(args.delay, '--delay', minimum=0.0)
    threshold = _threshold(args.threshold)
    gamma, delta = _physical(args)
    best = optimum(delay, threshold=threshold, gamma=gamma, delta=delta)
    payload = {'delay': delay, 'threshold': threshold, 'gamma': gamma, 'delta': delta,
               'alpha': best.alpha, 'beta': best.beta, 'cost': best.cost,
               'discrete_cost': best.discrete_cost, 'chi_inf': best.chi_inf}
    labels = {'alpha': 'alpha_opt', 'beta': 'beta_opt', 'cost': 'C_opt (continuous)',
              'discrete_cost': 'C*_opt (discrete optimum)', 'chi_inf': 'chi_inf'}
    return _emit(args, payload, lambda: _table((labels.get(key, key), value)
                                               for key, value in payload.items()))


def _rule(args: argparse.Namespace) -> int:
    """Run ``rule``: the rule of thumb (eqs. (6)-(7))."""
    threshold = _threshold(args.threshold)
    progress = Progress('rule')
    total = len(RULE_DELAYS) + 1
    for step, delay in enumerate((REFERENCE_DELAY, *RULE_DELAYS), 1):
        optimal_cost(delay, threshold=threshold)  # cached: linear_rule reuses it
        progress(step, total, f'optimum at d = {delay}')
    fit = linear_rule(threshold=threshold, delays=RULE_DELAYS)
    payload = {'threshold': threshold, 'C0': fit.C0, 'delays': list(fit.delays),
               'costs': list(fit.costs), 'rho': list(fit.rho)}

    def text() -> str:
        rows = [(f'{d:g}', cost, fit.C0 * (d + 1), f'{100 * rho:.2f} %')
                for d, cost, rho in zip(fit.delays, fit.costs, fit.rho, strict=True)]
        return (f'C0 = C~(0) = {fit.C0:.4f} (eq. (6), from d = 32)\n\n'
                + _table(rows, header=('d', 'C_opt', 'C~(d)', 'rho')))

    return _emit(args, payload, text)


#: Targets of the delay budget without ``--target-ms``: these multiples of the optimal
#: settling time at the measured delay.
BUDGET_FACTORS = (1.25, 1.5, 2.0)
DESIGN_UNITS = {'mass': 'kg or kg m^2', 'rate_hz': 'Hz', 'delay_s': 's',
                'delay_samples': 'periods', 'physical_damping': 'Ns/m or Nms/rad',
                'physical_stiffness': 'N/m or Nm/rad', 'K_opt': 'N/m or Nm/rad',
                'K_max': 'N/m or Nm/rad', 'B_opt': 'Ns/m or Nms/rad', 'settling_time_s': 's',
                'settling_samples': 'periods (C)', 'discrete_settling_samples': 'periods (C*)',
                'b_min': 'Ns/m or Nms/rad (device damping for passivity)'}
PASSIVITY_UNITS = {'mass': 'kg or kg m^2', 'rate_hz': 'Hz', 'delay_samples': 'periods',
                   'damping': 'Ns/m or Nms/rad (device b)', 'delta': 'b T / m',
                   'K_max_passive': 'N/m or Nm/rad', 'B_at_K_max_passive': 'Ns/m or Nms/rad',
                   'alpha_max_passive': 'K T^2 / m', 'beta_at_alpha_max_passive': 'B T / m',
                   'theta_at_K_max_passive': 'rad per period', 'K': 'N/m or Nm/rad',
                   'B': 'Ns/m or Nms/rad', 'b_min': 'Ns/m or Nms/rad', 'delta_min': 'b_min T / m',
                   'theta_star': 'rad per period', 'frequency_star_hz': 'Hz'}


def _plant_from_bag(bag: str) -> dict:
    """Return the plant the offline analysis estimates from an experiment bag."""
    from haptic_settle.analysis.pipeline import analyze_bag  # rosbags: only this path

    results = analyze_bag(bag, figures=False)
    plant = results['plant']
    if not plant['inertia'] or plant['inertia'] <= 0.0:
        raise ValueError(f'{bag}: no inertia estimate (no settled trial with a usable '
                         'momentum balance)')
    if plant['delay_ticks'] is None:
        raise ValueError(f'{bag}: the loop delay could not be measured')
    # delta is the analysis' damping rounded to zero below its resolution (>= 0).
    return {'bag': str(bag), 'trials': results['trials_analyzed'], 'period': plant['period'],
            'inertia': plant['inertia'], 'damping': plant['delta'] * plant['inertia']
            / plant['period'], 'delay_ticks': plant['delay_ticks'],
            'inertia_std': plant['inertia_spread']['std'], 'delta': plant['delta']}


def _design_plant(args: argparse.Namespace) -> tuple[dict | None, dict]:
    """Return the bag's plant (None without ``--from-bag``) and the keywords of ``design``.

    The keywords are ``rate_hz``, ``mass``, the delay (``delay_s`` or ``delay_samples``),
    ``physical_stiffness`` and ``physical_damping``, from the bag or from the command line.
    """
    manual = [name for name in ('mass', 'rate', 'delay_ms', 'delay_samples')
              if getattr(args, name) is not None]
    if args.from_bag:
        if manual:
            raise ValueError('give either --from-bag or the plant (--mass, --rate, --delay-*), '
                             f'not both (got --{manual[0].replace("_", "-")})')
        plant = _plant_from_bag(args.from_bag)
        return plant, {'rate_hz': 1.0 / plant['period'], 'mass': plant['inertia'],
                       'delay_samples': float(plant['delay_ticks']),
                       'physical_stiffness': 0.0, 'physical_damping': plant['damping']}
    missing = [name for name in ('mass', 'rate') if getattr(args, name) is None]
    if missing or (args.delay_ms is None and args.delay_samples is None):
        raise ValueError('give --mass, --rate and --delay-ms or --delay-samples '
                         '(or --from-bag BAG)')
    mass = _number(args.mass, '--mass', positive=True)
    rate = _number(args.rate, '--rate', positive=True)
    if args.delay_ms is not None:
        delay = {'delay_s': _number(args.delay_ms, '--delay-ms', minimum=0.0) / 1000.0}
    else:
        delay = {'delay_samples': _number(args.delay_samples, '--delay-samples',
                                          minimum=0.0)}
    damping = _number(args.damping, '--damping', minimum=0.0)
    stiffness = _number(args.stiffness, '--stiffness', minimum=0.0)
    return None, {'rate_hz': rate, 'mass': mass, **delay, 'physical_stiffness': stiffness,
                  'physical_damping': damping}


def _passivity(args: argparse.Namespace) -> int:
    """Run ``passivity``: the stiffest passive wall, and the check of given gains."""
    mass = _number(args.mass, '--mass', positive=True)
    rate = _number(args.rate, '--rate', positive=True)
    delay = _number(args.delay_samples, '--delay-samples', minimum=0.0)
    damping = _number(args.damping, '--damping', minimum=0.0)
    if (args.K is None) != (args.B is None):
        raise ValueError('give the wall gains --K and --B together (or neither)')
    period = 1.0 / rate
    limit = passive_limit(period=period, delay_samples=delay, physical_damping=damping)
    payload = {'mass': mass, 'rate_hz': rate, 'delay_samples': delay, 'damping': damping,
               'delta': normalize(period=period, mass=mass, physical_damping=damping).delta,
               'K_max_passive': limit.K_max_passive,
               'B_at_K_max_passive': limit.B_at_K_max_passive,
               'alpha_max_passive': limit.K_max_passive * period ** 2 / mass,
               'beta_at_alpha_max_passive': limit.B_at_K_max_passive * period / mass,
               'theta_at_K_max_passive': limit.theta_star}
    if args.K is not None:
        stiffness = _number(args.K, '--K', minimum=0.0)
        wall_damping = _number(args.B, '--B')
        bound = passivity_bound(stiffness * period, wall_damping, delay)
        payload.update({'K': stiffness, 'B': wall_damping, 'b_min': bound.delta_min,
                        'delta_min': bound.delta_min * period / mass,
                        'passive': bool(damping >= bound.delta_min),
                        'theta_star': bound.theta_star,
                        'frequency_star_hz': bound.theta_star / (2.0 * math.pi * period)})
    return _emit(args, payload, lambda: _table(
        (key, value, PASSIVITY_UNITS.get(key, '')) for key, value in payload.items()))


def _passivity_of(result) -> dict:
    """Return ``b_min`` and ``passive`` of a design's optimum (None for a fractional delay)."""
    try:
        needed = b_min(period=1.0 / result.rate_hz, delay_samples=result.delay_samples,
                       stiffness=result.K_opt, damping=result.B_opt)
    except ValueError:  # the criterion covers whole delays only
        return {'b_min': None, 'passive': None}
    return {'b_min': needed, 'passive': bool(result.physical_damping >= needed)}


def _design(args: argparse.Namespace) -> int:
    """Run ``design``: optimal K, B (eq. (5)), passivity, delay budget and robust gains."""
    threshold = _threshold(args.threshold)
    plant, device = _design_plant(args)
    mass, stiffness, damping = (device['mass'], device['physical_stiffness'],
                                device['physical_damping'])
    result = design(**device, threshold=threshold)
    payload = result.to_dict() | _passivity_of(result)
    period = 1.0 / result.rate_hz
    if args.target_ms is not None:
        targets = [_number(args.target_ms, '--target-ms', positive=True) / 1000.0]
    else:
        targets = [factor * result.settling_time_s for factor in BUDGET_FACTORS]
    budgets = []
    if plant is not None or args.target_ms is not None:
        gamma, delta = stiffness * period ** 2 / mass, damping * period / mass
        progress = Progress('design: delay budget')
        for i, target in enumerate(targets, 1):
            budgets.append(delay_budget(target, period=period, delay_samples=result.delay_samples,
                                        gamma=gamma, delta=delta, threshold=threshold))
            progress(i, len(targets), f'target {target * 1e3:.4g} ms')
        payload['budgets'] = [budget.to_dict() for budget in budgets]
    if plant is not None:
        payload['plant'] = plant
        payload['recommended'] = robust_gains(
            period=period, mass=mass, delay_samples=result.delay_samples,
            physical_stiffness=stiffness, physical_damping=damping, threshold=threshold).to_dict()
    if args.passive:
        progress = Progress('design: passive optimum')
        payload['passive_optimum'] = passive_design(
            rate_hz=result.rate_hz, mass=mass, delay_samples=result.delay_samples,
            physical_damping=damping, physical_stiffness=stiffness, threshold=threshold).to_dict()
        progress(1, 1, 'fastest passive gains and the stable optimum')
    return _emit(args, payload, lambda: _design_text(payload, plant, budgets))


def _design_text(payload: dict, plant: dict | None, budgets: list[DelayBudget]) -> str:
    """Return the text output of ``design``: plant, table, recommendation, budgets."""
    rows = [(key, value, DESIGN_UNITS.get(key, '')) for key, value in payload.items()
            if not isinstance(value, dict | list)]
    parts = []
    if plant is not None:
        parts.append(f'plant from {plant["bag"]} ({plant["trials"]} trials): inertia '
                     f'{plant["inertia"]:.6g} kg m^2, damping {plant["damping"]:.4g} '
                     f'Nms/rad, loop delay {plant["delay_ticks"]} periods of '
                     f'{plant["period"] * 1e3:g} ms\n')
    parts.append(_table(rows))
    if plant is not None:
        rec = payload['recommended']
        parts.append(f'\nrecommended (centre of the C* = {rec["discrete_settling_samples"]:g}'
                     f' island, holds for gain or inertia errors up to '
                     f'{100 * rec["margin"]:.2g} %): K = {rec["K"]:.6g}, '
                     f'B = {rec["B"]:.6g}')
    if 'passive_optimum' in payload:
        best = payload['passive_optimum']
        parts.append(
            f'\nfastest passive gains (device damping {payload["physical_damping"]:.6g}): '
            f'K = {best["K_opt"]:.6g}, B = {best["B_opt"]:.6g}, C = '
            f'{best["settling_samples"]:.6g} ({1e3 * best["settling_time_s"]:.4g} ms); '
            f'least C* = {best["discrete_settling_samples"]:g} at K = '
            f'{best["K_discrete"]:.6g}, B = {best["B_discrete"]:.6g}\n'
            f'price of passivity: C + {best["price_samples"]:.6g} periods '
            f'({best["price_ratio"]:.3g} times the stable optimum), C* + '
            f'{best["discrete_price_samples"]:g}; the stiffest passive wall is K = '
            f'{best["K_max_passive"]:.6g} at B = {best["B_at_K_max_passive"]:.6g}')
    if 'budgets' in payload:
        parts.append('\ndelay budget (delay that may be added before the optimal '
                     'settling time exceeds the target):\n' + _table(
                         [(f'{b.target_time_s * 1e3:.4g} ms', b.target_samples,
                           b.budget_ms_rule, b.budget_ms) for b in budgets],
                         header=('target', 'C_target', 'rule of thumb ms', 'exact ms')))
    return '\n'.join(parts)


def _figures(args: argparse.Namespace) -> int:
    """Run ``figures``: write the theoretical figures as PNGs."""
    from haptic_settle.plots.theory import save_figures  # matplotlib: only this command
    max_delay = _number(args.max_delay, '--max-delay', minimum=1.0)
    if max_delay != int(max_delay):
        raise ValueError(f'--max-delay must be a whole number, got {args.max_delay!r}')
    for path in save_figures(Path(args.out), int(max_delay), progress=Progress('figures')):
        print(path)
    return 0


def _add_common(parser: argparse.ArgumentParser, *, physical: bool = True) -> None:
    """Add ``--gamma``/``--delta`` (with ``physical``) and ``--json``."""
    if physical:
        parser.add_argument('--gamma', default='0', metavar='G',
                            help='normalized physical stiffness k T^2 / m (Table I; default 0)')
        parser.add_argument('--delta', default='0', metavar='X',
                            help='normalized physical damping b T / m (Table I; default 0)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def _command(subparsers: argparse._SubParsersAction, name: str,
             func: Callable[[argparse.Namespace], int], summary: str,
             description: str, *, delay: bool = False) -> argparse.ArgumentParser:
    """Add sub-command ``name`` running ``func`` (with ``--delay D`` if ``delay``)."""
    parser = subparsers.add_parser(name, help=summary, description=description)
    if delay:
        parser.add_argument('--delay', required=True, metavar='D',
                            help='delay factor d = t_d / T in sampling periods '
                                 '(a fraction such as 1/3 is fine)')
    parser.set_defaults(func=func)
    return parser


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the theory sub-commands to the ``haptic-settle`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``haptic-settle`` sub-commands to add the theory commands to.
    """
    parser = _command(
        subparsers, 'optimum', _optimum,
        'optimal (alpha, beta) for the settling time (Table II, Fig. 6)',
        'Gains of minimal continuous settling cost C = T_settle / T (eq. (4)), refined '
        'beyond the grid, and the best discrete cost C*.', delay=True)
    parser.add_argument('--threshold', required=True, metavar='P', help=THRESHOLD_HELP)
    _add_common(parser)

    parser = _command(
        subparsers, 'stability', _stability, 'stable region of (alpha, beta) (Figs. 3 and 4)',
        'Stability boundary of the virtual wall by D-decomposition: alpha_max, the damping '
        'there, the bounding box and the boundary curve.', delay=True)
    _add_common(parser)

    _register_passivity(subparsers)

    parser = _command(
        subparsers, 'rule', _rule,
        'linear rule of thumb C_opt(d) ~ C0 (d + 1) (eqs. (6)-(7), Fig. 7)',
        'Optimal costs for d = 0..8, the slope C0 from d = 32 and the relative error rho '
        'of the linear approximation (gamma = delta = 0).')
    parser.add_argument('--threshold', required=True, metavar='P', help=THRESHOLD_HELP)
    _add_common(parser, physical=False)
    _register_design(subparsers)

    parser = _command(
        subparsers, 'figures', _figures,
        'write Figs. 3, 4, 5, 6, 7a, 7b and the passivity figures as PNG files',
        'Compute and draw the theoretical figures of the paper, and the passive region and '
        'the price of passivity, into a directory.')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory')
    parser.add_argument('--max-delay', default='8', metavar='N',
                        help='largest delay factor of Figs. 4 and 7 and of the passivity '
                             'figures (default 8, as in the paper; each step adds eleven '
                             'refined optima)')


def _register_design(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``design`` sub-command (eq. (5)) and its plant options."""
    parser = _command(
        subparsers, 'design', _design, 'optimal wall gains K, B for a device (eq. (5))',
        'Optimal virtual stiffness and damping, the predicted settling time and the maximum '
        'stable stiffness for a mass, sampling rate and delay, or for the plant measured '
        'in an experiment bag (--from-bag), with the delay budget for a settling target.')
    parser.add_argument('--from-bag', metavar='BAG',
                        help='take inertia, damping, rate and loop delay from the analysis of '
                             'an experiment bag; adds the robust gains and the delay budget')
    parser.add_argument('--mass', metavar='M',
                        help='mass m (kg) or inertia (kg m^2) of device plus arm, eq. (1)')
    parser.add_argument('--rate', metavar='HZ', help='sampling rate 1/T (Hz)')
    parser.add_argument('--target-ms', metavar='MS',
                        help='settling-time target of the delay budget, ms (default with '
                             '--from-bag: 1.25, 1.5 and 2 times the optimal settling time)')
    delay = parser.add_mutually_exclusive_group()
    delay.add_argument('--delay-ms', metavar='MS', help='total loop delay t_d (ms)')
    delay.add_argument('--delay-samples', metavar='D', help='delay factor d (sampling periods)')
    parser.add_argument('--damping', default='0', metavar='b',
                        help='physical damping b (Ns/m or Nms/rad; default 0)')
    parser.add_argument('--stiffness', default='0', metavar='k',
                        help='physical stiffness k (N/m or Nm/rad; default 0)')
    parser.add_argument('--threshold', default='0.02', metavar='P',
                        help=THRESHOLD_HELP + ' (default 2%%)')
    parser.add_argument('--passive', action='store_true',
                        help='also the fastest-settling gains that are passive with the '
                             'device damping (--damping > 0, whole delay) and their price')
    _add_common(parser, physical=False)


def _register_passivity(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``passivity`` sub-command (Colgate-Schenkel criterion with the delay)."""
    parser = _command(
        subparsers, 'passivity', _passivity,
        'stiffest passive wall for a device damping; is (K, B) passive?',
        'Colgate-Schenkel passivity of the delayed wall on a device with physical damping '
        'b: K_max_passive and the damping gain there; with --K and --B also the damping '
        'b_min these gains need and whether the device has it.')
    parser.add_argument('--mass', required=True, metavar='M',
                        help='mass m (kg) or inertia (kg m^2) of device plus arm, eq. (1)')
    parser.add_argument('--rate', required=True, metavar='HZ', help='sampling rate 1/T (Hz)')
    parser.add_argument('--delay-samples', required=True, metavar='D',
                        help='loop delay factor d (sampling periods, a whole number)')
    parser.add_argument('--damping', required=True, metavar='b',
                        help='physical damping b of device plus arm (Ns/m or Nms/rad)')
    parser.add_argument('--K', metavar='K', help='virtual stiffness (N/m or Nm/rad)')
    parser.add_argument('--B', metavar='B', help='virtual damping (Ns/m or Nms/rad)')
    _add_common(parser, physical=False)
