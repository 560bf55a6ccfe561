"""Benchmark of the haptic loop: lockstep throughput and realtime 1 kHz timing.

For each executor (EventsExecutor, SingleThreadedExecutor) and each layout (three
processes, one process) it starts the loop with config/mock.yaml and prints

- lockstep: ticks per second (goal: >= 3000 one-process, i.e. 3x real time) and the
  CPU time per tick of all loop processes (the figure to compare on a loaded machine);
- realtime at 1 kHz: achieved rate, share of ticks whose command arrived within one
  tick (goal: >= 99 %), loop latency p50/p99/max (state published -> its command
  received, includes no injected delay here), and CPU per node process.

Figures are taken between two of the driver's ``tick_stats`` reports after a warm-up
(latency percentiles are the driver's cumulative ones).  Usage::

    python bench/loop.py [--duration 30] [--lockstep-duration 10] [--domain-id 42]
"""

import argparse
import json
import os
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from haptic_settle.cli.bringup import LAYOUTS, Loop, loop_parameters
from haptic_settle.nodes.common import STATS_QOS, executor_names

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
WARM_UP_S = 3.0
CLOCKS = ('lockstep', 'realtime')


def cpu_seconds(pid):
    """User + system CPU time of process ``pid`` in s (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


class StatsProbe:
    """Subscribes to the driver's ``tick_stats`` on its own context."""

    def __init__(self, domain_id):
        """Create the probe node on ``domain_id``."""
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('bench_probe', context=self.context,
                                      start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.reports = []
        self.node.create_subscription(String, 'tick_stats',
                                      lambda m: self.reports.append(json.loads(m.data)),
                                      STATS_QOS)

    def wait_report(self, timeout, predicate=lambda r: True):
        """Spin until a new report satisfying ``predicate`` arrives; return it (or None)."""
        count = len(self.reports)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.1)
            if len(self.reports) > count and predicate(self.reports[-1]):
                return self.reports[-1]
        return None

    def close(self):
        """Destroy the probe."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def measure(args, clock, layout, executor):
    """Run one configuration; return a dict of figures (or an error)."""
    overrides = {'joint_driver': {'clock': clock, 'stats_interval': 0.5,
                                  'intrinsic_delay_ticks': 2, 'command_timeout': 5.0}}
    env = {'ROS_DOMAIN_ID': str(args.domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'ROS_LOG_DIR': str(args.log_dir / 'ros')}
    os.environ.update(env)
    probe = StatsProbe(args.domain_id)
    duration = args.duration if clock == 'realtime' else args.lockstep_duration
    loop = Loop(loop_parameters(args.config, overrides), layout, executor, env=env,
                log_dir=args.log_dir / f'{clock}_{layout}_{executor}')
    try:
        loop.start()
        first = probe.wait_report(60, lambda r: r.get('answered_ticks', r['ticks']) > 0)
        if first is None:
            return {'error': 'no tick report within 60 s'}
        probe.wait_report(WARM_UP_S + 1)
        first = probe.reports[-1]
        cpu0 = {name: cpu_seconds(p.pid) for name, p in loop.processes.items()}
        wall0 = time.monotonic()
        end = time.monotonic() + duration
        while time.monotonic() < end:
            probe.wait_report(end - time.monotonic())
        last = probe.reports[-1]
        cpu = {name: round(100 * (cpu_seconds(p.pid) - cpu0[name])
                           / (time.monotonic() - wall0), 1)
               for name, p in loop.processes.items()}
    finally:
        loop.stop()
        probe.close()
    elapsed = last['elapsed_s'] - first['elapsed_s']
    figures = {'rate': (last['ticks'] - first['ticks']) / elapsed, 'cpu_percent': cpu,
               'braked': last['braked']}
    if clock == 'realtime':
        answered = last['answered_ticks'] - first['answered_ticks']
        late = last['late_ticks'] - first['late_ticks']
        figures.update(within=1 - late / answered if answered else None,
                       latency=last.get('latency_ms'))
    return figures


def main():
    """Run every configuration and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=30.0,
                        help='realtime measurement per configuration, s')
    parser.add_argument('--lockstep-duration', type=float, default=10.0,
                        help='lockstep measurement per configuration, s')
    parser.add_argument('--domain-id', type=int, default=int(os.environ.get('ROS_DOMAIN_ID',
                                                                             42)))
    parser.add_argument('--config', default='mock')
    parser.add_argument('--log-dir', type=Path, default=Path('/tmp/haptic_bench_loop'))
    parser.add_argument('--clocks', nargs='+', choices=CLOCKS, default=CLOCKS,
                        help='clocks to measure (default: both)')
    parser.add_argument('--layouts', nargs='+', choices=LAYOUTS, default=LAYOUTS,
                        help='layouts to measure (default: both)')
    parser.add_argument('--executors', nargs='+', choices=executor_names(),
                        default=executor_names(), help='executors (default: all here)')
    args = parser.parse_args()
    args.log_dir.mkdir(parents=True, exist_ok=True)
    runs = [(clock, layout, executor) for clock in args.clocks
            for layout in args.layouts for executor in args.executors]
    results = {}
    started = time.monotonic()
    for number, run in enumerate(runs, 1):
        left = (time.monotonic() - started) / (number - 1) * (len(runs) - number + 1) \
            if number > 1 else None
        print(f'run {number} of {len(runs)}: {" ".join(run)}'
              + (f' (about {left:.0f} s left)' if left else ''), flush=True)
        results[run] = measure(args, *run)
    if 'lockstep' in args.clocks:
        print_lockstep(args, results)
    if 'realtime' in args.clocks:
        print_realtime(args, results)


def print_lockstep(args, results):
    """Print the lockstep table."""
    print('\nlockstep (config/mock.yaml, d = 2): ticks per second')
    for layout in args.layouts:
        cells = []
        for executor in args.executors:
            figures = results[('lockstep', layout, executor)]
            if 'rate' not in figures:
                cells.append(f'{executor}: {figures["error"]}')
                continue
            # CPU time per tick (all loop processes): less sensitive to other load than
            # the rate, which also counts the time the loop waits for a core.
            cpu_us = sum(figures['cpu_percent'].values()) / 100 / figures['rate'] * 1e6
            cells.append(f"{executor}: {figures['rate']:7.0f} ticks/s, {cpu_us:5.0f} us CPU/tick")
        print(f'  {layout:9s}  ' + '   '.join(cells))


def print_realtime(args, results):
    """Print the realtime table."""
    print(f'\nrealtime 1 kHz, {args.duration:g} s per configuration')
    print('  layout     executor  rate/Hz  within 1 tick  latency p50/p99/max ms  CPU % per node')
    for layout in args.layouts:
        for executor in args.executors:
            figures = results[('realtime', layout, executor)]
            if 'error' in figures:
                print(f'  {layout:9s}  {executor:8s}  {figures["error"]}')
                continue
            latency = figures['latency'] or {}
            within = figures['within']
            print(f"  {layout:9s}  {executor:8s}  {figures['rate']:7.1f}  "
                  f"{'-' if within is None else f'{100 * within:11.2f} %'}  "
                  f"{latency.get('p50')}/{latency.get('p99')}/{latency.get('max')}"
                  f"{'':>10s}{figures['cpu_percent']}"
                  + ('  (braked)' if figures['braked'] else ''))


if __name__ == '__main__':
    main()
