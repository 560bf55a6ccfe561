"""``haptic-settle analyze BAG [--out DIR] [--threshold P] [--joint NAME] [...] [--json]``.

Options ``--joint NAME``, ``--namespace NS``, ``--topics KEY=TOPIC,...`` choose what to
read (default: what the bag's ``config`` record names).

Prints the estimated plant and one line per total delay (or the whole results as
JSON with ``--json``) and writes ``report.md``, ``results.json`` and the figures to
``--out`` (default: ``BAG_analysis`` beside the bag; with ``--json`` none unless ``--out``
is given), saying where.  Problems found in the bag go to stderr as one line; the exit code is
non-zero only when nothing could be analyzed, or when the joint or the topics cannot
be told (several candidates, listed, and the bag's ``config`` record names none).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from haptic_settle.bag.reader import TOPICS

__all__ = ['register']


def _threshold(text: str) -> float:
    """Parse ``--threshold``: a fraction of the step in (0, 1)."""
    value = float(text)
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f'must be in (0, 1), got {text}')
    return value


def _topics(text: str) -> dict[str, str]:
    """Parse ``--topics``: ``KEY=TOPIC`` pairs separated by commas."""
    pairs = [item.partition('=') for item in text.split(',') if item]
    unknown = [key for key, _, _ in pairs if key not in TOPICS]
    if unknown or any(not topic for _, _, topic in pairs):
        raise argparse.ArgumentTypeError(f'expected KEY=TOPIC pairs with KEY in '
                                         f'{", ".join(TOPICS)}, got {text!r}')
    return {key: topic for key, _, topic in pairs}


def register(subparsers) -> None:
    """Add the ``analyze`` sub-command.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``haptic-settle`` sub-commands to add ``analyze`` to.
    """
    parser = subparsers.add_parser(
        'analyze', help='analyze an experiment bag against the theory (Figs. 8, 9, 10)',
        description='Estimate the plant (delay, inertia, damping, friction) from an experiment '
                    'bag, find the experimental stability boundary and optimal settling cost per '
                    'delay, and compare them with the theory.')
    parser.add_argument('bag', help='rosbag2 bag directory (MCAP or sqlite3) or storage file')
    parser.add_argument('--out', metavar='DIR',
                        help='write report.md, results.json and the figures to DIR (default: '
                             'BAG_analysis beside the bag; with --json: none)')
    parser.add_argument('--threshold', metavar='P', type=_threshold,
                        help="settling band, fraction of the step (default: the bag's, else "
                             '0.02)')
    parser.add_argument('--joint', metavar='NAME',
                        help="joint of joint_states to analyze (default: the bag's config "
                             'record, else the only joint)')
    parser.add_argument('--namespace', metavar='NS',
                        help='read NS/joint_states, NS/joint_command, NS/trials (default: '
                             "the bag's config record, else the only trials topic)")
    parser.add_argument('--topics', metavar='KEY=TOPIC,...', type=_topics,
                        help='topic names, e.g. joint_states=/lwr/joint_states,'
                             'trials=/lwr/trials (override --namespace)')
    parser.add_argument('--identify', action='store_true',
                        help='also fit the rigid and the flexible plant model to the responses '
                             '(report section "Identified plant"; seconds to a minute)')
    parser.add_argument('--json', action='store_true', help='print results.json to stdout')
    parser.set_defaults(func=run)


def _value(value, digits: int = 4) -> str:
    """Format a summary cell: '-' for None."""
    return '-' if value is None else f'{value:.{digits}g}'


def _print_summary(results: dict) -> None:
    """Print the plant and, per delay, the experiment against each model as a text table."""
    from haptic_settle.analysis.models import model_label

    plant = results['plant']
    print(f'{results["trials_analyzed"]} trials from {results["bag"]} '
          f'(band {results["threshold"]:.0%}; joint {results["joint"] or "-"} of '
          f'{results["topics"].get("joint_states")})')
    spread = plant['inertia_spread']['std']
    print(f'plant: intrinsic delay {_value(plant["delay_ticks"])} ticks, inertia '
          f'{_value(plant["inertia"], 5)} kg m^2 (std {_value(spread, 2)}), '
          f'damping {_value(plant["damping"], 3)} Nms/rad, delta {_value(plant["delta"], 3)}, '
          f'Coulomb friction {_value(plant["coulomb_friction"], 3)} Nm')
    selected = model_label(results.get('selected_model'))
    print(f'model: {selected} (selected)' + ('' if selected == 'estimated rigid' else
                                             ', the estimated rigid one beside it'))
    print(f'{"d":>3} {"trials":>6} {"stable":>6} {"C*_opt":>6} {"K_opt":>8} {"B_opt":>6}  '
          f'{"model":<20} {"verdicts":>8} {"C*":>7} {"grid":>5} {"theory":>6} {"K_max":>8}')
    for d in results['delays']:
        row = (f'{d["total_delay_ticks"]:>3} {d["trials"]:>6} {d["stable_trials"]:>6} '
               f'{_value(d["Cstar_opt"]):>6} {_value(d["K_opt"]):>8} {_value(d["B_opt"]):>6}')
        for m in d.get('models') or [{}]:
            verdicts = f'{m.get("verdicts_matching", "-")}/{m.get("judged_trials", "-")}'
            costs = f'{m.get("matching_trials", "-")}/{m.get("stable_trials", "-")}'
            print(f'{row}  {model_label(m) if m else "no model":<20} {verdicts:>8} '
                  f'{costs:>7} {_value(m.get("grid_Cstar_opt")):>5} '
                  f'{_value(m.get("Cstar_opt")):>6} {_value(m.get("K_max"), 5):>8}')
            row = ' ' * len(row)


def run(args: argparse.Namespace) -> int:
    """Run the analysis; return 0 (a :class:`ValueError` reaches the CLI's one-line error).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``analyze`` command line.

    Returns
    -------
    int
        The exit status: 0 on success.
    """
    # here: every haptic-settle command imports this module (cli/main.py), few analyze
    from haptic_settle.analysis.pipeline import analyze_bag

    def progress(line: str) -> None:
        print(f'haptic-settle analyze: {line}', file=sys.stderr, flush=True)

    out = args.out
    if out is None and not args.json:
        out = str(Path(args.bag).resolve().with_name(Path(args.bag).resolve().name
                                                     + '_analysis'))
    results = analyze_bag(args.bag, out, args.threshold, topics=args.topics,
                          namespace=args.namespace, joint=args.joint,
                          identify_plant=args.identify, progress=progress)
    if results['problems']:
        print(f'haptic-settle analyze: warning: {args.bag}: ' + '; '.join(results['problems']),
              file=sys.stderr)
    if args.json:
        json.dump(results, sys.stdout, indent=1)
        print()
    else:
        _print_summary(results)
        print(f'report: {out}/report.md, results: {out}/results.json, figures: {out}')
    return 0
