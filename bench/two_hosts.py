"""Benchmark: the realtime loop with its recorder on another host, against one host.

Each run measures, one after the other on the same machine:

- ``one host``: the mock's robot layout (``joint_driver`` | ``controller``) and the
  experiment on this machine, as a lab PC runs them (localhost discovery, shared memory);
- ``two hosts``: the same with the loop on a robot PC and the experiment on a workstation
  (test/two_hosts.py: network namespaces joined by a veth pair, UDP only),

both in ``clock: realtime`` at 1 kHz, the loop on the last core under SCHED_FIFO 40 (and
``cpu_dma_latency`` 0) when this process may (root: the hosts are then made without a user
namespace; ``--unprivileged`` makes them in one, where the loop runs without either), the
experiment on the other cores.  The experiment runs a grid (K 1500, 3500, 5500 x B 20, 30,
40 at d = 2) and then the adaptive search at d = 2, each attempt run again up to 12 times.

Printed per run and setup: the driver's share of commands within one tick (its
``tick_stats`` at the end), the share of trials clean at their first attempt (not run
again, judged; as bench/realtime.py counts it), the trials, attempts run again and trials
never judged, the adaptive optimum against the theory's, and the wall time; then the
ratios two hosts / one host of the first two, and the medians over the runs.

Usage::

    python bench/two_hosts.py [--runs 3] [--out DIR] [--unprivileged]
"""

import argparse
import os
from pathlib import Path
import re
import statistics
import sys
import tempfile
import time

from haptic_settle.analysis import analyze_bag
from haptic_settle.cli.bringup import (
    loop_commands,
    loop_parameters,
    resolve_config,
    write_params_file,
)
from haptic_settle.cli.demo import MOCK_PARKING, robot_cores
from haptic_settle.nodes.params_file import parameters_for, read_sections
from realtime import figures

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from ros_harness import DomainLease, Processes  # noqa: E402
from two_hosts import ROBOT, TwoHosts, WORKSTATION  # noqa: E402

SETUPS = ('one host', 'two hosts')
EXPERIMENTS = {
    'grid': {'mode': 'grid', 'grid_K_list': [1500.0, 3500.0, 5500.0],
             'grid_B_list': [20.0, 30.0, 40.0], 'added_delays_ticks': [0]},
    'adaptive': {'mode': 'adaptive', 'added_delays_ticks': [0]},
}
COMMON = {**MOCK_PARKING, 'disturbed_retries': 12}
WITHIN = re.compile(r'tick stats: .*?([\d.]+) % within one tick')
RUN_TIMEOUT_S = 600.0


class OneHost(Processes):
    """The processes of the one-host setup: this machine, a leased domain, localhost."""

    def __init__(self, tmp_dir):
        self._lease = DomainLease()
        env = {k: v for k, v in os.environ.items() if k != 'ROS_LOCALHOST_ONLY'}
        env.update(ROS_DOMAIN_ID=str(self._lease.domain_id),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOG_DIR=str(tmp_dir / 'log'),
                   PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
        super().__init__(tmp_dir, env, pass_fds=(self._lease.fd,))

    def start_argv(self, host, name, argv, env=None, expect_exit=False):
        """Start ``argv`` as ``name`` (``host`` only labels it: there is one)."""
        return self.spawn(f'{host}_{name}', argv, env, expect_exit=expect_exit)

    def close(self):
        """Stop every process, release the domain; return the problems found."""
        try:
            return self.problems()
        finally:
            self._lease.release()


def loop_file(path, privileged):
    hygiene = {'realtime_priority': 40 if privileged else 0,
               'cpu_affinity': robot_cores()[0], 'cpu_dma_latency': 0 if privileged else -1}
    parameters = loop_parameters('mock', {'joint_driver': {'clock': 'realtime', **hygiene},
                                          'controller': hygiene})
    return write_params_file(parameters, path)


def experiment_file(path, bag, values):
    mock = parameters_for(read_sections(resolve_config('mock')), '/experiment')
    return write_params_file({'experiment': {**mock, **COMMON, **values, 'bag': str(bag)}},
                             path)


def one_setup(setup, out, privileged):
    """Run the loop and the two experiments in ``setup``; return its figures."""
    out.mkdir(parents=True)
    hosts = (TwoHosts(out, user_namespace=not privileged) if setup == 'two hosts'
             else OneHost(out))
    began = time.monotonic()
    results, codes = [], []
    try:
        params_file = loop_file(out / 'loop.yaml', privileged)
        driver = None
        for node, argv in loop_commands(params_file, 'robot'):
            process = hosts.start_argv(ROBOT, node, argv)
            driver = driver or process
        cores = ','.join(map(str, robot_cores()[1]))
        for name, values in EXPERIMENTS.items():
            bag = out / name
            argv = ['taskset', '-c', cores, sys.executable, '-m',
                    'haptic_settle.nodes.experiment', '--ros-args', '--params-file',
                    str(experiment_file(out / f'{name}.yaml', bag, values))]
            experiment = hosts.start_argv(WORKSTATION, name, argv, expect_exit=True)
            codes.append(experiment.wait(RUN_TIMEOUT_S))
            results.append(analyze_bag(bag, figures=False))
        within = WITHIN.findall(driver.stderr())
    finally:
        problems = hosts.close()
    if problems:
        print(f'{setup}: {problems}', file=sys.stderr)
    found = figures(results, [])
    found.update(within=float(within[-1]) / 100 if within else None, codes=codes,
                 wall=time.monotonic() - began)
    return found


def line(setup, found):
    optimum = ', '.join(f'd = {d}: {m} vs {p}' for d, (m, p) in found['optimum'].items())
    within = '-' if found['within'] is None else f'{100 * found["within"]:.2f} %'
    clean = '-' if found['clean'] is None else f'{100 * found["clean"]:.1f} %'
    return (f'{setup:>9}: within one tick {within}, clean at the first attempt {clean} of '
            f'{found["trials"]} trials ({found["repeated"]} attempts run again, '
            f'{found["unjudged"]} never judged, {found["missed"]} missed, {found["silent"]} '
            f'silent), adaptive C* {optimum or "-"}, exit codes {found["codes"]}, '
            f'{found["wall"]:.0f} s')


def ratio(found, key):
    one, two = found['one host'][key], found['two hosts'][key]
    return two / one if one and two is not None else None


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--out', type=Path, default=None,
                        help='output directory (default: a temporary one)')
    parser.add_argument('--unprivileged', action='store_true',
                        help='the hosts in a user namespace: no SCHED_FIFO, no polling idle')
    args = parser.parse_args(argv)
    privileged = os.geteuid() == 0 and not args.unprivileged
    out = args.out or Path(tempfile.mkdtemp(prefix='bench_two_hosts_'))
    print(f'bench/two_hosts.py: {args.runs} runs, '
          f'{"SCHED_FIFO 40 and cpu_dma_latency 0" if privileged else "no real-time settings"}'
          f'; output in {out}', flush=True)
    ratios = {'within': [], 'clean': []}
    medians = {setup: {'within': [], 'clean': []} for setup in SETUPS}
    for number in range(1, args.runs + 1):
        found = {setup: one_setup(setup, out / f'run{number}' / setup.replace(' ', '_'),
                                  privileged) for setup in SETUPS}
        print(f'run {number}:', flush=True)
        for setup in SETUPS:
            print('  ' + line(setup, found[setup]), flush=True)
            for key in ('within', 'clean'):
                medians[setup][key].append(found[setup][key])
        for key in ratios:
            ratios[key].append(ratio(found, key))
        print(f'  two hosts / one host: within one tick '
              f'{_number(ratios["within"][-1])}, clean at the first attempt '
              f'{_number(ratios["clean"][-1])}', flush=True)
    print(f'medians over {args.runs} runs:')
    for setup in SETUPS:
        print(f'  {setup:>9}: within one tick {_percent(medians[setup]["within"])}, '
              f'clean at the first attempt {_percent(medians[setup]["clean"])}')
    print(f'  two hosts / one host: within one tick {_median(ratios["within"])}, clean at '
          f'the first attempt {_median(ratios["clean"])}')
    return 0


def _number(value):
    return '-' if value is None else f'{value:.4f}'


def _median(values):
    values = [v for v in values if v is not None]
    return _number(statistics.median(values)) if values else '-'


def _percent(values):
    values = [v for v in values if v is not None]
    return f'{100 * statistics.median(values):.2f} %' if values else '-'


if __name__ == '__main__':
    sys.exit(main())
