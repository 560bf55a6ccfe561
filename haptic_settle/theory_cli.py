"""Theory sub-commands of ``haptic-settle``: optimum, stability, rule, design, figures.

Every command prints an aligned table, or with ``--json`` one JSON object whose keys
are fixed (scripts rely on them).  Thresholds are fractions of the deflection, given
as ``0.02`` or ``2%``.  Invalid numbers raise :class:`ValueError`, which the
``haptic-settle`` entry point prints as one line with exit code 2.  Long computations
report their progress on stderr.
"""

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence

from haptic_settle.theory.normalization import validate_threshold
from haptic_settle.theory.stability import stability_region

__all__ = ['Progress', 'register']

THRESHOLD_HELP = 'settling band as a fraction of the deflection: 0.02 or 2%% (default 2%%)'


class Progress:
    """Report ``step N of M`` with elapsed and estimated remaining time on a stream.

    Called as ``progress(step, total, what)`` after step ``step`` of ``total`` is done;
    the estimate assumes the remaining steps take as long as the finished ones did on
    average.
    """

    def __init__(self, task: str, stream=sys.stderr):
        self.task = task
        self.stream = stream
        self.start = time.monotonic()

    def __call__(self, step: int, total: int, what: str) -> None:
        """Print one progress line for finished step ``step`` of ``total``."""
        elapsed = time.monotonic() - self.start
        left = elapsed / step * (total - step) if step else math.nan
        print(f'{self.task}: step {step} of {total} ({what}), elapsed {elapsed:.1f} s, '
              f'about {left:.1f} s left', file=self.stream, flush=True)


def _number(text: str, option: str, *, minimum: float | None = None,
            positive: bool = False) -> float:
    """Parse a finite number given on the command line, with a one-line error."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f'{option} must be a number, got {text!r}') from None
    if not math.isfinite(value):
        raise ValueError(f'{option} must be finite, got {text!r}')
    if positive and value <= 0.0:
        raise ValueError(f'{option} must be > 0, got {text!r}')
    if minimum is not None and value < minimum:
        raise ValueError(f'{option} must be >= {minimum:g}, got {text!r}')
    return value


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
                                                                           strict=True)]))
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
    return (_number(args.gamma, '--gamma', minimum=0.0),
            _number(args.delta, '--delta', minimum=0.0))


def _stability(args: argparse.Namespace) -> int:
    delay = _number(args.delay, '--delay', minimum=0.0)
    gamma, delta = _physical(args)
    region = stability_region(delay, gamma, delta)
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
        step = max(1, (len(region.boundary) - 1) // 16)
        points = _table(region.boundary[::step].tolist(), header=('alpha', 'beta'))
        return (f'{summary}\n\nboundary: {len(region.boundary)} points, 1 in {step} shown '
                f'(--json gives all)\n{points}')

    return _emit(args, payload, text)


def _add_common(parser: argparse.ArgumentParser, *, physical: bool = True) -> None:
    if physical:
        parser.add_argument('--gamma', default='0', metavar='G',
                            help='normalized physical stiffness k T^2 / m (Table I; default 0)')
        parser.add_argument('--delta', default='0', metavar='X',
                            help='normalized physical damping b T / m (Table I; default 0)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the theory sub-commands to the ``haptic-settle`` parser."""
    parser = subparsers.add_parser(
        'stability', help='stable region of (alpha, beta) (Figs. 3 and 4)',
        description='Stability boundary of the virtual wall by D-decomposition: '
                    'alpha_max, the damping there, the bounding box and the boundary curve.')
    parser.add_argument('--delay', required=True, metavar='D',
                        help='delay factor d = t_d / T in sampling periods (rational ok)')
    _add_common(parser)
    parser.set_defaults(func=_stability)
