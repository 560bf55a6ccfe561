"""Benchmark: the experiment's schedules in lockstep and in realtime, per bring-up layout.

For each configuration (clock x layout; ``robot+fifo`` is the robot layout with the loop
processes under ``SCHED_FIFO``) it runs ``haptic-settle demo`` (:func:`haptic_settle.cli.
demo.demo`: the mock loop, the experiment recording a bag, the analysis) twice:

- grid: K in ``--grid-K`` x B in ``--grid-B`` at d = 2 and 5 (added 0 and 3 ticks);
- adaptive: the theory-guided search at d = 2..8 (added 0..6),

and prints, from ``results.json`` (the per-tick timing audit, ``haptic_settle.loop.
timing_audit``): the share of trials clean at the first attempt (no attempt run again,
not unjudged), the attempts run again (and the disturbed ones among them and the final
trials), the trials never judged (no clean attempt), the final trials the offline audit
finds disturbed but the experiment's check judged (missed: must be 0), the settled trials
whose C* differs from the theory without a flag (must be 0), the adaptive optimum C* per
delay against the theory's, and the wall time.  Usage::

    python bench/realtime.py [--configs lockstep/single realtime/robot ...] [--out DIR]
"""

import argparse
import io
import json
import os
from pathlib import Path
import time

from haptic_settle.cli.demo import ADAPTIVE, demo
from haptic_settle.experiment.verdict import UNJUDGED

CONFIGS = ('lockstep/processes', 'lockstep/robot', 'lockstep/single', 'realtime/processes',
           'realtime/robot', 'realtime/single', 'realtime/robot+fifo')
FIFO_PRIORITY = 40
"""SCHED_FIFO priority of the loop processes in ``robot+fifo``."""


def run(config: str, schedule: str, args) -> dict:
    """Run one schedule in one configuration; return the analysis results."""
    clock, layout = config.split('/')
    priority = FIFO_PRIORITY if layout.endswith('+fifo') else 0
    out = args.out / config.replace('/', '_') / schedule
    if schedule == 'grid':
        experiment = {'mode': 'grid', 'added_delays_ticks': [0, 3],
                      'grid_K_list': args.grid_K, 'grid_B_list': args.grid_B}
    else:
        experiment = {**ADAPTIVE, 'added_delays_ticks': args.adaptive_added}
    log = io.StringIO()
    results = demo(out, {schedule: experiment}, domain_id=args.domain_id, stream=log,
                   clock=clock, layout=layout.removesuffix('+fifo'),
                   realtime_priority=priority)[schedule]
    (out / 'demo.log').write_text(log.getvalue())
    return results


def silent(trial: dict) -> bool:
    """Return whether a settled trial not flagged ``disturbed`` has a C* not the theory's."""
    return (trial.get('verdict') == 'settled' and not trial.get('disturbed')
            and trial.get('theory_Cstar') is not None
            and abs(trial['Cstar'] - trial['theory_Cstar']) > 1e-6)


def figures(results: list) -> dict:
    """Return the table's figures over the runs of one configuration."""
    trials = [t for r in results for t in r['trials']]
    repeated = [a for r in results for a in r['attempts_repeated']]
    unjudged = sum(t.get('verdict') in UNJUDGED for t in trials)
    # A trial is clean at its first attempt if attempt 0 was not run again and it was judged.
    first_faulty = sum(len({a['trial'] for a in r['attempts_repeated'] if a['attempt'] == 0}
                           | {t['trial'] for t in r['trials'] if t.get('verdict') in UNJUDGED})
                       for r in results)
    disturbed = (sum(a.get('verdict') == 'disturbed' for a in repeated)
                 + sum(bool(t.get('disturbed')) for t in trials))
    optimum = {}
    for report in (a for r in results for a in r.get('adaptive', [])):
        predicted, measured = report.get('predicted') or {}, report.get('measured') or {}
        optimum[predicted.get('total_delay_ticks')] = (measured.get('Cstar'),
                                                       predicted.get('Cstar'))
    missed = sum(bool(t.get('disturbed')) and t.get('verdict') not in UNJUDGED for t in trials)
    return {'trials': len(trials), 'disturbed': disturbed, 'repeated': len(repeated),
            'unjudged': unjudged, 'missed': missed,
            'clean': 1 - first_faulty / len(trials) if trials else None,
            'silent': sum(silent(t) for t in trials), 'optimum': optimum}


def table(rows: dict) -> str:
    """Markdown table of the figures per configuration."""
    lines = ['| clock / layout | trials | clean at first attempt | attempts run again '
             '(disturbed) | unjudged | missed by the check | silent (C* != theory, no flag) | '
             'adaptive C* = theory (per d) | wall time |',
             '|---|---|---|---|---|---|---|---|---|']
    for config, row in rows.items():
        if 'error' in row:
            lines.append(f'| {config} | {row["error"]} | | | | | | | |')
            continue
        hits = [f'{d}: {m:g}' + ('' if m == p else f' (theory {p:g})')
                for d, (m, p) in sorted(row['optimum'].items()) if m is not None]
        equal = sum(m == p for m, p in row['optimum'].values())
        clean = '-' if row['clean'] is None else f'{100 * row["clean"]:.1f} %'
        lines.append(f'| {config} | {row["trials"]} | {clean} | {row["repeated"]} '
                     f'({row["disturbed"]}) | {row["unjudged"]} | {row["missed"]} | '
                     f'{row["silent"]} | '
                     f'{equal} of {len(row["optimum"])} ({", ".join(hits)}) | '
                     f'{row["wall_s"]:.0f} s |')
    return '\n'.join(lines)


def main():
    """Run every configuration and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--configs', nargs='+', choices=CONFIGS, default=CONFIGS)
    parser.add_argument('--schedules', nargs='+', choices=('grid', 'adaptive'),
                        default=('grid', 'adaptive'))
    parser.add_argument('--grid-K', type=float, nargs='+', default=[1500.0, 3500.0, 5500.0])
    parser.add_argument('--grid-B', type=float, nargs='+', default=[20.0, 30.0, 40.0])
    parser.add_argument('--adaptive-added', type=int, nargs='+', default=list(range(7)),
                        help='adaptive: added delays, ticks (default 0..6: d = 2..8)')
    parser.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('ROS_DOMAIN_ID', 45)))
    parser.add_argument('--out', type=Path, default=Path('/tmp/haptic_bench_realtime'))
    args = parser.parse_args()
    rows = {}
    started = time.monotonic()
    for number, config in enumerate(args.configs, 1):
        print(f'{config} ({number} of {len(args.configs)}, {time.monotonic() - started:.0f} s '
              'elapsed)', flush=True)
        begun = time.monotonic()
        try:
            rows[config] = figures([run(config, s, args) for s in args.schedules])
        except (OSError, RuntimeError, ValueError) as error:
            rows[config] = {'error': str(error).splitlines()[0]}
        rows[config]['wall_s'] = time.monotonic() - begun
        print(f'  {json.dumps(rows[config], default=str)}', flush=True)
    print(table(rows))


if __name__ == '__main__':
    main()
