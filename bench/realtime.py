"""Benchmark: the experiment's schedules in lockstep and in realtime, per bring-up layout.

For each configuration (clock x layout; ``robot+fifo`` is the robot layout with the loop
processes under ``SCHED_FIFO``, ``robot+fifo+poll`` also with ``cpu_dma_latency`` 0: idle
CPUs poll) it runs ``haptic-settle demo`` (:func:`haptic_settle.cli.
demo.demo`: the mock loop, the experiment recording a bag, the analysis) twice:

- grid: K in ``--grid-K`` x B in ``--grid-B`` at d = 2 and 5 (added 0 and 3 ticks);
- adaptive: the theory-guided search at d = 2..8 (added 0..6),

and prints, from ``results.json`` (the per-tick timing audit, ``haptic_settle.loop.
timing_audit``): the share of trials clean at the first attempt (no attempt run again,
not unjudged), the attempts run again (and the disturbed ones among them and the final
trials), the trials never judged (no clean attempt), the final trials the offline audit
finds disturbed but the experiment's check judged (missed: must be 0), the settled trials
whose C* differs from the theory without a flag (must be 0), the adaptive optimum C* per
delay against the theory's, and the wall time.

Around each configuration's runs (before and after, ``--host-seconds`` each) it measures
the host's wake-up latency on the loop's core at the loop's priority
(:mod:`haptic_settle.loop.host_latency`) and prints the host's bound: the share of the
run's trial windows (their ``audited_ticks``) that no wake-up later than one period
touches (no loop can be on time across such a stall), and later than the period minus
``LOOP_LATENCY_S`` (this loop's round trip).  Clean at the first attempt cannot exceed it
while the host behaves as measured (it is measured around the run, not during it).
Usage::

    python bench/realtime.py [--configs lockstep/single realtime/robot ...] [--out DIR]
                             [--host-seconds 30]
"""

import argparse
from collections import Counter
import io
import json
import os
from pathlib import Path
import time

from haptic_settle.cli.bringup import loop_parameters
from haptic_settle.cli.demo import ADAPTIVE, demo, robot_cores
from haptic_settle.cli.host import DEFAULT_LOOP_LATENCY_MS, DEFAULT_WINDOW_TICKS
from haptic_settle.loop.host_latency import measure_wakeups, stall_free_share
from haptic_settle.records.verdict import UNJUDGED

CONFIGS = ('lockstep/processes', 'lockstep/robot', 'lockstep/single', 'realtime/processes',
           'realtime/robot', 'realtime/single', 'realtime/robot+fifo',
           'realtime/robot+fifo+poll')
FIFO_PRIORITY = 40
"""SCHED_FIFO priority of the loop processes in ``robot+fifo`` (and ``+poll``)."""
POLL_LATENCY_US = 0
"""``cpu_dma_latency`` of the loop processes in ``+poll``: idle CPUs poll."""
PERIOD_S = loop_parameters('mock')['joint_driver']['period']
"""The mock's period T (config/mock.yaml), s."""
LOOP_LATENCY_S = DEFAULT_LOOP_LATENCY_MS / 1e3
"""Round trip of the loop (``bench/loop.py``), s: the second host bound's budget is T minus it."""


def settings_of(config: str) -> tuple[str, str, int, int]:
    """Return clock, layout, SCHED_FIFO priority and ``cpu_dma_latency`` of ``config``."""
    clock, layout = config.split('/')
    layout, *flags = layout.split('+')
    return (clock, layout, FIFO_PRIORITY if 'fifo' in flags else 0,
            POLL_LATENCY_US if 'poll' in flags else -1)


def host_bounds(hosts: list, trials: list) -> dict:
    """Return the host's bounds on clean trials: any loop, and a loop with this round trip.

    The mean over the trials (with an ``audited_ticks`` window) and the host measurements
    of the share of windows that long free of a stall over the budget
    (:func:`~haptic_settle.loop.host_latency.stall_free_share`).
    """
    windows = Counter(t['audited_ticks'] for t in trials if t.get('audited_ticks'))
    count = len(hosts) * sum(windows.values())
    bounds = {}
    for key, budget in (('any_loop', PERIOD_S), ('this_loop', PERIOD_S - LOOP_LATENCY_S)):
        # Each window length once per host, weighted by the trials that long.
        total = sum(stall_free_share(h.lateness_s, w, budget) * n
                    for h in hosts for w, n in windows.items())
        bounds[key] = total / count if count else None
    return bounds


def run(config: str, schedule: str, args) -> dict:
    """Run one schedule in one configuration; return the analysis results."""
    clock, layout, priority, latency = settings_of(config)
    out = args.out / config.replace('/', '_') / schedule
    if schedule == 'grid':
        experiment = {'mode': 'grid', 'added_delays_ticks': [0, 3],
                      'grid_K_list': args.grid_K, 'grid_B_list': args.grid_B}
    else:
        experiment = {**ADAPTIVE, 'added_delays_ticks': args.adaptive_added}
    log = io.StringIO()
    results = demo(out, {schedule: experiment}, domain_id=args.domain_id, stream=log,
                   clock=clock, layout=layout, realtime_priority=priority,
                   cpu_dma_latency=latency)[schedule]
    (out / 'demo.log').write_text(log.getvalue())
    return results


def silent(trial: dict) -> bool:
    """Return whether a settled trial not flagged ``disturbed`` has a C* not the theory's."""
    return (trial.get('verdict') == 'settled' and not trial.get('disturbed')
            and trial.get('theory_Cstar') is not None
            and abs(trial['Cstar'] - trial['theory_Cstar']) > 1e-6)


def figures(results: list, hosts: list) -> dict:
    """Return the table's figures over the runs of one configuration and its host."""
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
            'silent': sum(silent(t) for t in trials), 'optimum': optimum,
            'host_bound': host_bounds(hosts, trials)}


def _percent(share: float | None) -> str:
    return '-' if share is None else f'{100 * share:.1f} %'


def measure_host(config: str, args) -> list:
    """Measure the host's wake-ups on the loop's core at the loop's priority (or nothing)."""
    clock, _, priority, latency = settings_of(config)
    if args.host_seconds <= 0 or clock == 'lockstep':  # lockstep has no deadline to miss
        return []
    host = measure_wakeups(args.host_seconds, PERIOD_S, robot_cores()[0][0], priority,
                           latency)
    print(f'  host: {host.summary(DEFAULT_WINDOW_TICKS, LOOP_LATENCY_S)[1]}', flush=True)
    return [host]


def table(rows: dict) -> str:
    """Markdown table of the figures per configuration."""
    lines = ['| clock / layout | trials | clean at first attempt | host bound: any loop / '
             'this loop | attempts run again (disturbed) | unjudged | missed by the check | '
             'silent (C* != theory, no flag) | adaptive C* = theory (per d) | wall time |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for config, row in rows.items():
        if 'error' in row:
            lines.append(f'| {config} | {row["error"]} | | | | | | | | |')
            continue
        hits = [f'{d}: {m:g}' + ('' if m == p else f' (theory {p:g})')
                for d, (m, p) in sorted(row['optimum'].items()) if m is not None]
        equal = sum(m == p for m, p in row['optimum'].values())
        clean, bounds = (_percent(row['clean']),
                         ' / '.join(map(_percent, row['host_bound'].values())))
        lines.append(f'| {config} | {row["trials"]} | {clean} | {bounds} | {row["repeated"]} '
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
    parser.add_argument('--host-seconds', type=float, default=30.0,
                        help="measure the host's wake-ups this long before and after each "
                             'configuration (0: not)')
    parser.add_argument('--out', type=Path, default=Path('/tmp/haptic_bench_realtime'))
    args = parser.parse_args()
    rows = {}
    started = time.monotonic()
    for number, config in enumerate(args.configs, 1):
        print(f'{config} ({number} of {len(args.configs)}, {time.monotonic() - started:.0f} s '
              'elapsed)', flush=True)
        begun = time.monotonic()
        try:
            hosts = measure_host(config, args)
            results = [run(config, s, args) for s in args.schedules]
            rows[config] = figures(results, hosts + measure_host(config, args))
        except (OSError, RuntimeError, ValueError) as error:
            rows[config] = {'error': str(error).splitlines()[0]}
        rows[config]['wall_s'] = time.monotonic() - begun
        print(f'  {json.dumps(rows[config], default=str)}', flush=True)
    print(table(rows))


if __name__ == '__main__':
    main()
