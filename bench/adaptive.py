"""Benchmark: the adaptive experiment against the paper's protocol, d = 2..8 (prints a table).

::

    python bench/adaptive.py [--delays 0,1,..] [--dampings N] [--domain-id N]

For each added delay (total d = 2 + added on the mock LWR joint 5, lockstep), one fresh
loop runs ``mode: adaptive`` (3 probes, prediction, search) and another the paper's
protocol (Sect. VI.A: B = 0..40 Nms/rad, K steps of 200 Nm/rad refined by 20 %).
Printed per delay: the theory's discrete optimum, the best C* each found, their trials
and wall times, and the ratios (the protocol is the baseline).  ``--dampings N`` runs
the protocol over the first N dampings only (quicker, and a coarser baseline).
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

from experiment import run  # bench/experiment.py: one experiment on a fresh mock loop

from haptic_settle.bag_writer import read_trials
from haptic_settle.theory.optimum import discrete_optimum

INTRINSIC = 2


def best_cost(bag: Path):
    _, trials = read_trials(bag)
    costs = [t['Cstar'] for t in trials if t['verdict'] == 'settled']
    return min(costs) if costs else None, sum(t['verdict'] == 'safety_stop' for t in trials)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--delays', default='0,1,2,3,4,5,6',
                        help='added delays, ticks (default 0..6: d = 2..8)')
    parser.add_argument('--dampings', type=int, default=41,
                        help='protocol: the first N dampings of 0..40 (default all 41)')
    parser.add_argument('--domain-id', type=int, default=48)
    args = parser.parse_args(argv)
    delays = [int(x) for x in args.delays.split(',')]
    dampings = [float(b) for b in range(args.dampings)]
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
                'mode': 'adaptive', 'added_delays_ticks': [added]}, 'lockstep', args.domain_id)
            protocol = run(directory, f'protocol_{d}', {
                'mode': 'protocol', 'added_delays_ticks': [added], 'damping_list': dampings,
                'K_coarse_step': 200.0}, 'lockstep', args.domain_id)
            a_cost, a_stops = best_cost(directory / f'adaptive_{d}')
            p_cost, _ = best_cost(directory / f'protocol_{d}')
            found = f'{a_cost} ({a_stops} safety stops)' if a_stops else f'{a_cost}'
            rows.append((d, f'{discrete_optimum(d).discrete_cost:.0f}', found,
                         adaptive['trials'], f'{adaptive["seconds"]:.1f}', p_cost,
                         protocol['trials'], f'{protocol["seconds"]:.1f}',
                         f'{protocol["trials"] / adaptive["trials"]:.1f}x',
                         f'{protocol["seconds"] / adaptive["seconds"]:.1f}x'))
            print('  ' + ', '.join(f'{h} {v}' for h, v in zip(header, rows[-1], strict=True)),
                  file=sys.stderr)
    widths = [max(len(str(x)) for x in column) for column in zip(header, *rows, strict=True)]
    print(f'adaptive vs the paper\'s protocol (B = 0..{dampings[-1]:g}, K step 200), mock LWR '
          'joint 5, lockstep, one fresh loop per run:')
    for row in (header, *rows):
        print('  ' + ' | '.join(str(x).rjust(w) for x, w in zip(row, widths, strict=True)))
    total = [sum(r[i] for r in rows) for i in (3, 6)]
    print(f'  total: adaptive {total[0]} trials, protocol {total[1]} trials '
          f'({total[1] / total[0]:.1f}x)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
