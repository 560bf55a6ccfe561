"""Benchmark: the adaptive experiment against the paper's protocol, d = 2..8 (prints a table).

::

    python bench/adaptive.py [--delays 0,1,..] [--dampings N] [--config FILE] [--domain-id N]
    python bench/adaptive.py --robustness [--delays 0,1,..]

For each added delay (total d = 2 + added on the mock LWR joint 5, lockstep), one fresh
loop runs ``mode: adaptive`` (3 probes, prediction, search) and another the paper's
protocol (Sect. VI.A: B = 0..40 Nms/rad, K steps of 200 Nm/rad refined by 20 %).
Printed per delay: the theory's discrete optimum of the plant the mock runs
(:mod:`haptic_settle.theory.general`), the best C* each found, their trials and wall
times, and the ratios (the protocol is the baseline).  ``--dampings N`` runs the protocol
over the first N dampings only (quicker, and a coarser baseline); ``--config FILE`` runs
another mock loop, e.g. ``config/lwr_joint5_flexible.yaml`` (the flexible joint).

``--robustness``: no loop; the adaptive schedule is run against the theory of the mock
plant while its probes report a wrong plant
(:func:`haptic_settle.experiment.adaptive.dry_run`), for
inertia estimates off by -40 % .. +90 % and an unmodelled damping; printed per case and
delay: the best C* found / the true optimum, and the trials.
"""

import argparse
from pathlib import Path
import sys
import tempfile
import time

from experiment import run  # bench/experiment.py: one experiment on a fresh mock loop
from haptic_settle.bag.writer import read_trials
from haptic_settle.cli.bringup import resolve_config
from haptic_settle.cli.demo import MOCK_PARKING
from haptic_settle.experiment.adaptive import AdaptiveSchedule, dry_run
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory import general
from haptic_settle.theory.optimum import discrete_optimum
from haptic_settle.theory.plants import read_plant_file

INTRINSIC = 2
INERTIA = 0.19
PERIOD = 1e-3
#: (label, true damping Nms/rad, estimated inertia / true, estimated damping Nms/rad)
CASES = [('exact', 0.0, 1.0, 0.0), ('I -40 %', 0.0, 0.6, 0.0), ('I -20 %', 0.0, 0.8, 0.0),
         ('I +20 %', 0.0, 1.2, 0.0), ('I +50 %', 0.0, 1.5, 0.0), ('I +90 %', 0.0, 1.9, 0.0),
         ('b 2.47 unseen', 0.013 * INERTIA / PERIOD, 1.0, 0.0),
         ('b 2.47 unseen, I +20 %', 0.013 * INERTIA / PERIOD, 1.2, 0.0),
         ('b 3.8 unseen, I -30 %', 0.02 * INERTIA / PERIOD, 0.7, 0.0)]


def robustness(delays: list[int]) -> None:
    """Print the dry runs of :data:`CASES` (see the module docstring)."""
    park = (MOCK_PARKING['park_stiffness'], MOCK_PARKING['park_damping'])
    rows = []
    started = time.monotonic()
    for n, (label, damping, inertia_factor, estimated_damping) in enumerate(CASES, 1):
        print(f'case {n} of {len(CASES)} ({label}), {time.monotonic() - started:.0f} s '
              'elapsed', file=sys.stderr)
        schedule = AdaptiveSchedule(delays, park, PERIOD, 0.02)
        dry_run(schedule, INERTIA, INTRINSIC, damping,
                estimate=(INERTIA * inertia_factor, estimated_damping))
        delta = damping * PERIOD / INERTIA
        cells = []
        for report in schedule.reports:
            d = INTRINSIC + report['added_delay_ticks']
            best = discrete_optimum(d, delta=delta).discrete_cost
            found = (report['measured'] or {}).get('Cstar')
            mark = '' if found == best else ' MISSED'
            cells.append(f'{found}/{best:.0f} ({report["trials"]}){mark}')
        rows.append((label, *cells, sum(r['trials'] for r in schedule.reports)))
    header = ('case', *(f'd = {INTRINSIC + a}' for a in delays), 'trials')
    widths = [max(len(str(x)) for x in column) for column in zip(header, *rows, strict=True)]
    print('adaptive search against the theory of the mock while the probes report a wrong '
          'plant: best C* / true optimum (trials):')
    for row in (header, *rows):
        print('  ' + ' | '.join(str(x).rjust(w) for x, w in zip(row, widths, strict=True)))


def best_cost(bag: Path):
    _, trials = read_trials(bag)
    costs = [t['Cstar'] for t in trials if t['verdict'] == Verdict.SETTLED]
    return min(costs) if costs else None, sum(t['verdict'] == Verdict.SAFETY_STOP for t in trials)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--delays', default='0,1,2,3,4,5,6',
                        help='added delays, ticks (default 0..6: d = 2..8)')
    parser.add_argument('--dampings', type=int, default=41,
                        help='protocol: the first N dampings of 0..40 (default all 41)')
    parser.add_argument('--config', default='mock.yaml',
                        help='loop parameters file (default the built-in mock.yaml)')
    parser.add_argument('--domain-id', type=int, default=48)
    parser.add_argument('--robustness', action='store_true',
                        help='dry runs against mis-estimated plants instead (no loop)')
    args = parser.parse_args(argv)
    delays = [int(x) for x in args.delays.split(',')]
    if args.robustness:
        robustness(delays)
        return 0
    dampings = [float(b) for b in range(args.dampings)]
    plant = read_plant_file(resolve_config(args.config)).plant
    header = ('d', 'theory C*', 'adaptive C*', 'trials', 'wall s', 'protocol C*', 'trials',
              'wall s', 'trials ratio', 'time ratio')
    rows = []
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix='bench_adaptive_') as tmp:
        directory = Path(tmp)
        for n, added in enumerate(delays, 1):
            d = INTRINSIC + added
            print(f'delay {n} of {len(delays)} (d = {d}), {time.monotonic() - started:.0f} s '
                  'elapsed', file=sys.stderr)
            adaptive = run(directory, f'adaptive_{d}', {
                'mode': 'adaptive', 'added_delays_ticks': [added]}, 'lockstep', args.domain_id,
                args.config)
            protocol = run(directory, f'protocol_{d}', {
                'mode': 'protocol', 'added_delays_ticks': [added], 'damping_list': dampings,
                'K_coarse_step': 200.0}, 'lockstep', args.domain_id, args.config)
            best = general.loop_optimum(general.delayed_loop(plant, d, PERIOD))
            a_cost, a_stops = best_cost(directory / f'adaptive_{d}')
            p_cost, _ = best_cost(directory / f'protocol_{d}')
            found = f'{a_cost} ({a_stops} safety stops)' if a_stops else f'{a_cost}'
            rows.append((d, f'{best.discrete_cost:.0f}', found,
                         adaptive['trials'], f'{adaptive["seconds"]:.1f}', p_cost,
                         protocol['trials'], f'{protocol["seconds"]:.1f}',
                         f'{protocol["trials"] / adaptive["trials"]:.1f}x',
                         f'{protocol["seconds"] / adaptive["seconds"]:.1f}x'))
            print('  ' + ', '.join(f'{h} {v}' for h, v in zip(header, rows[-1], strict=True)),
                  file=sys.stderr)
    widths = [max(len(str(x)) for x in column) for column in zip(header, *rows, strict=True)]
    print(f"adaptive vs the paper's protocol (B = 0..{dampings[-1]:g}, K step 200), mock "
          f'{plant} ({args.config}), lockstep, one fresh loop per run:')
    for row in (header, *rows):
        print('  ' + ' | '.join(str(x).rjust(w) for x, w in zip(row, widths, strict=True)))
    total = [sum(r[i] for r in rows) for i in (3, 6)]
    print(f'  total: adaptive {total[0]} trials, protocol {total[1]} trials '
          f'({total[1] / total[0]:.1f}x)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
