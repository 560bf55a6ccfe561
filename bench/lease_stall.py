"""Benchmark: how long the robot's loop stalls when Fast DDS drops a silent workstation.

Two hosts (test/two_hosts.py): the mock's robot layout on the robot PC in ``clock:
realtime`` (SCHED_FIFO 40 on the last core when root), a watcher of its states there
(test/robot_monitor.py, a line every 20 ms), the experiment recording on the workstation
(a grid it does not finish: it records only).  After ``--before`` s the link goes down for
``--cut`` s (longer than Fast DDS's participant lease of 20 s).  Printed per run: the
longest time the robot's ``joint_states`` did not move, when it began (s after the cut),
the driver's latency maximum and share of commands within one tick (its ``tick_stats``),
and the median over the runs.  A stall at about 20 s after the cut is Fast DDS dropping
the workstation's participant and the joint states kept unacknowledged for it.

Usage::

    python bench/lease_stall.py [--runs 3] [--cut 26] [--before 5] [--out DIR]
"""

import argparse
import json
import os
from pathlib import Path
import re
import statistics
import sys
import tempfile
import time

from haptic_settle.cli.bringup import loop_commands, loop_parameters, write_params_file
from haptic_settle.cli.demo import MOCK_PARKING, robot_cores

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from two_hosts import ROBOT, TwoHosts, WORKSTATION  # noqa: E402

MONITOR = Path(__file__).resolve().parents[1] / 'test' / 'robot_monitor.py'
STATS = re.compile(r'tick stats: .*?([\d.]+) % within one tick.*?latency p50/p99/max '
                   r'[\d.]+/[\d.]+/([\d.]+) ms')
RECORD = {'mode': 'grid', 'grid_K_list': [1500.0] * 1000, 'grid_B_list': [30.0],
          'loop_timeout': 600.0, 'service_timeout': 600.0, **MOCK_PARKING}


def longest_gap(lines, since):
    """Return (gap s, its start s after ``since``) of the joint lines' state counter."""
    best, moved = (0.0, None), None
    for line in lines:
        if moved is not None and line['states'] == moved['states']:
            gap = line['t'] - moved['t']
            if gap > best[0]:
                best = (gap, moved['t'] - since)
        else:
            moved = line
    return best


def one_run(out, cut_s, before_s, privileged):
    """Run once; return (longest gap s, its start after the cut s, latency max ms, within)."""
    hosts = TwoHosts(out, user_namespace=not privileged)
    try:
        hygiene = {'realtime_priority': 40 if privileged else 0,
                   'cpu_affinity': robot_cores()[0]}
        loop = loop_parameters('mock', {'joint_driver': {'clock': 'realtime', **hygiene},
                                        'controller': hygiene})
        params_file = write_params_file(loop, out / 'loop.yaml')
        driver = None
        for node, argv in loop_commands(params_file, 'robot'):
            process = hosts.start_argv(ROBOT, node, argv)
            driver = driver or process
        monitor = hosts.start(ROBOT, sys.executable, MONITOR, name='monitor',
                              params={'every': 0.02})
        experiment = hosts.start(WORKSTATION, sys.executable, '-m',
                                 'haptic_settle.nodes.experiment', name='experiment',
                                 params={'bag': str(out / 'bag'), **RECORD}, expect_exit=True)
        hosts.wait_until(lambda: 'loop found' in experiment.stderr(), 120, 'the loop found')
        time.sleep(before_s)
        down = time.monotonic()
        hosts.link_down()
        time.sleep(cut_s)
        hosts.link_up()
        time.sleep(2.0)
        lines = [json.loads(text) for text in monitor.stdout().splitlines()
                 if text.startswith('{')]
        stats = STATS.findall(driver.stderr())
    finally:
        problems = hosts.close()
    if problems:
        print('lease_stall: ' + '; '.join(problems), file=sys.stderr)
    gap, at = longest_gap([r for r in lines if r['kind'] == 'joint' and r['t'] >= down], down)
    within, latency = stats[-1] if stats else (None, None)
    return gap, at, latency and float(latency), within and float(within)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--cut', type=float, default=26.0, help='link down for, s')
    parser.add_argument('--before', type=float, default=5.0, help='recording before, s')
    parser.add_argument('--out', type=Path, default=None)
    parser.add_argument('--unprivileged', action='store_true')
    args = parser.parse_args(argv)
    privileged = os.geteuid() == 0 and not args.unprivileged
    out = args.out or Path(tempfile.mkdtemp(prefix='bench_lease_stall_'))
    print(f'bench/lease_stall.py: {args.runs} runs, link down {args.cut:g} s after '
          f'{args.before:g} s of recording; output in {out}', flush=True)
    gaps = []
    for number in range(1, args.runs + 1):
        (out / f'run{number}').mkdir(parents=True)
        gap, at, latency, within = one_run(out / f'run{number}', args.cut, args.before,
                                           privileged)
        gaps.append(gap)
        began = '-' if at is None else f'{at:.1f}'
        print(f"run {number}: the robot's states stood still {gap:.2f} s from {began} s "
              f'after the cut; driver latency max {latency} ms, {within} % within one tick',
              flush=True)
    print(f'median over {args.runs} runs: {statistics.median(gaps):.2f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
