"""Benchmark of the haptic loop: lockstep throughput and realtime 1 kHz timing.

For each config (default config/mock.yaml; ``--config mock lwr_arm_mujoco`` also runs the
MuJoCo arm's joint 5, docs/mujoco.md, and gives its rate as a ratio to the first config's,
measured in the same run), each executor (EventsExecutor, SingleThreadedExecutor) and each
layout (three processes, one process, the robot's two) it starts the loop and prints

- lockstep: ticks per second (goal: >= 3000 one-process, i.e. 3x real time) and the
  CPU time per tick of all loop processes (the figure to compare on a loaded machine);
- realtime at 1 kHz: achieved rate, share of ticks whose command arrived within one
  tick (goal: >= 99 %), loop latency p50/p99/max (state published -> its command
  received, includes no injected delay here), and CPU per node process.

Figures are taken between two of the driver's ``tick_stats`` reports after a warm-up
(latency percentiles are the driver's cumulative ones).

``--recorders`` measures what the experiment's recording costs the loop: ``off`` (no
recorder), ``on`` (a recorder process subscribed to ``joint_states`` and ``joint_command``
with the experiment's ``RECORD_QOS``, writing a bag with its ``BagWriter``, scheduled by
the OS anywhere) and ``pinned`` (the driver and the controller on the last core, the
recorder on the others: what ``haptic-settle demo --layout robot`` does) and ``blocked``
(pinned, but the recorder stops taking samples for ``--block`` s out of every
``3 x --block`` s: what a recorder computing in its executor does, as the experiment did
before its schedule computed in a worker thread, :mod:`haptic_settle.experiment.worker`).
``--realtime-priority P`` runs the loop's executor threads under ``SCHED_FIFO``.  Usage::

    python bench/loop.py [--duration 30] [--lockstep-duration 10] [--domain-id 42]
                         [--config mock lwr_arm_mujoco] [--recorders off on pinned blocked]
                         [--block 1.0] [--realtime-priority 40]
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import time

from haptic_settle.cli.bringup import LAYOUTS, Loop, loop_parameters
from haptic_settle.cli.demo import robot_cores
from haptic_settle.nodes.common import executor_names, STATS_QOS
from haptic_settle.records.choices import Clock
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
WARM_UP_S = 3.0
RECORDERS = ('off', 'on', 'pinned', 'blocked')
RECORDED = ('joint_states', 'joint_command')


def record(bag: Path, cores, block_s: float = 0.0) -> int:
    """Record ``joint_states`` and ``joint_command`` into ``bag`` until SIGINT (a process).

    ``block_s`` > 0: the executor stops taking samples for ``block_s`` out of every
    ``3 block_s`` s (a timer callback that sleeps).
    """
    from haptic_settle.bag.writer import BagWriter
    from haptic_settle.loop.realtime import set_cpu_affinity
    from haptic_settle.nodes.experiment import RECORD_QOS
    from haptic_settle.nodes.runtime import Runtime
    from sensor_msgs.msg import JointState

    with Runtime(['bench_recorder']) as runtime, BagWriter(bag) as writer:
        node = runtime.add(lambda: rclpy.create_node('bench_recorder'))
        print(set_cpu_affinity(cores)[1], flush=True)
        for topic in RECORDED:
            node.create_subscription(
                JointState, topic,
                lambda raw, name=f'/{topic}': writer.write(name, time.time_ns(), raw),
                RECORD_QOS, raw=True)
        if block_s > 0:
            node.create_timer(3 * block_s, lambda: time.sleep(block_s))
        return runtime.spin()


def start_recorder(args, env, name, cores, block_s=0.0):
    """Start the recorder process (this script, ``--record-to``); return its Popen."""
    bag = args.log_dir / f'{name}_bag'
    subprocess.run(['rm', '-rf', str(bag)], check=True)
    log = open(args.log_dir / f'{name}_recorder.log', 'wb')  # noqa: SIM115
    with log:
        return subprocess.Popen(
            [sys.executable, __file__, '--record-to', str(bag), '--block', str(block_s),
             '--record-cores', *map(str, cores)],
            env={**os.environ, **env}, stdout=log, stderr=subprocess.STDOUT)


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


def measure(args, config, clock, layout, executor, recorder='off'):
    """Run one configuration; return a dict of figures (or an error)."""
    overrides = {'joint_driver': {'clock': clock, 'stats_interval': 0.5,
                                  'intrinsic_delay_ticks': 2, 'command_timeout': 5.0}}
    loop_cores, recorder_cores = (robot_cores() if recorder in ('pinned', 'blocked')
                                  else ([], []))
    hygiene = {'realtime_priority': args.realtime_priority}
    if loop_cores:
        hygiene['cpu_affinity'] = loop_cores
    overrides['joint_driver'].update(hygiene)
    if layout == 'robot':
        overrides['controller'] = hygiene
    env = {'ROS_DOMAIN_ID': str(args.domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'ROS_LOG_DIR': str(args.log_dir / 'ros')}
    os.environ.update(env)
    probe = StatsProbe(args.domain_id)
    duration = args.duration if clock == Clock.REALTIME else args.lockstep_duration
    name = f'{config}_{clock}_{layout}_{executor}_{recorder}'
    loop = Loop(loop_parameters(config, overrides), layout, executor, env=env,
                log_dir=args.log_dir / name)
    recording = None
    try:
        if recorder != 'off':
            recording = start_recorder(args, env, name, recorder_cores,
                                       args.block if recorder == 'blocked' else 0.0)
        loop.start()
        answered = 'answered_ticks' if clock == Clock.REALTIME else 'ticks'  # realtime: a command
        first = probe.wait_report(60, lambda r: r.get(answered, 0) > 0)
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
        if recording is not None:
            recording.send_signal(2)  # SIGINT: the recorder closes its bag
            recording.wait(30)
    elapsed = last['elapsed_s'] - first['elapsed_s']
    figures = {'rate': (last['ticks'] - first['ticks']) / elapsed, 'cpu_percent': cpu,
               'braked': last['braked']}
    if clock == Clock.REALTIME:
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
    parser.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('ROS_DOMAIN_ID', 42)))
    parser.add_argument('--config', nargs='+', default=['mock'],
                        help='configs to run (default mock); the first is the baseline')
    parser.add_argument('--log-dir', type=Path, default=Path('/tmp/haptic_bench_loop'))
    parser.add_argument('--clocks', nargs='+', choices=Clock.values(), default=Clock.values(),
                        help='clocks to measure (default: both)')
    parser.add_argument('--layouts', nargs='+', choices=LAYOUTS, default=LAYOUTS,
                        help='layouts to measure (default: both)')
    parser.add_argument('--executors', nargs='+', choices=executor_names(),
                        default=executor_names(), help='executors (default: all here)')
    parser.add_argument('--recorders', nargs='+', choices=RECORDERS, default=('off',),
                        help='without / with a recorder subscribed (default: off)')
    parser.add_argument('--block', type=float, default=1.0,
                        help='recorder blocked: s without taking samples, every 3x that')
    parser.add_argument('--realtime-priority', type=int, default=0,
                        help='SCHED_FIFO priority of the loop (default 0: off)')
    parser.add_argument('--record-to', type=Path, help=argparse.SUPPRESS)
    parser.add_argument('--record-cores', type=int, nargs='*', default=[],
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.record_to:
        raise SystemExit(record(args.record_to, args.record_cores, args.block))
    args.log_dir.mkdir(parents=True, exist_ok=True)
    runs = [(config, clock, layout, executor, recorder) for config in args.config
            for clock in args.clocks for layout in args.layouts
            for executor in args.executors for recorder in args.recorders]
    results = {}
    started = time.monotonic()
    for number, run in enumerate(runs, 1):
        left = (time.monotonic() - started) / (number - 1) * (len(runs) - number + 1) \
            if number > 1 else None
        print(f'run {number} of {len(runs)}: {" ".join(run)}'
              + (f' (about {left:.0f} s left)' if left else ''), flush=True)
        results[run] = measure(args, *run)
    if Clock.LOCKSTEP in args.clocks:
        print_lockstep(args, results)
    if Clock.REALTIME in args.clocks:
        print_realtime(args, results)


def print_lockstep(args, results):
    """Print the lockstep table (with the ratio to the first config's rate)."""
    baseline = args.config[0]
    for config in args.config:
        print(f'\nlockstep (config/{config}.yaml, d = 2): ticks per second'
              + (f', x {baseline}' if config != baseline else ''))
        for layout, recorder in ((lay, rec) for lay in args.layouts for rec in args.recorders):
            cells = []
            for executor in args.executors:
                figures = results[(config, Clock.LOCKSTEP, layout, executor, recorder)]
                if 'rate' not in figures:
                    cells.append(f'{executor}: {figures["error"]}')
                    continue
                # CPU time per tick (all loop processes): less sensitive to other load than
                # the rate, which also counts the time the loop waits for a core.
                cpu_us = sum(figures['cpu_percent'].values()) / 100 / figures['rate'] * 1e6
                base = results[(baseline, Clock.LOCKSTEP, layout, executor, recorder)]
                ratio = (f' ({figures["rate"] / base["rate"]:.2f} x)'
                         if config != baseline and 'rate' in base else '')
                cells.append(f"{executor}: {figures['rate']:7.0f} ticks/s{ratio}, "
                             f'{cpu_us:5.0f} us CPU/tick')
            print(f'  {layout:9s}  recorder {recorder:6s}  ' + '   '.join(cells))


def print_realtime(args, results):
    """Print the realtime table."""
    print(f'\nrealtime 1 kHz, {args.duration:g} s per configuration'
          + (f', SCHED_FIFO {args.realtime_priority}' if args.realtime_priority else ''))
    print('  config          layout     executor  recorder  rate/Hz  within 1 tick  '
          'latency p50/p99/max ms  CPU % per node')
    for config, layout, executor, recorder in (
            (con, lay, ex, rec) for con in args.config for lay in args.layouts
            for ex in args.executors for rec in args.recorders):
        figures = results[(config, Clock.REALTIME, layout, executor, recorder)]
        if 'error' in figures:
            print(f'  {config:14s}  {layout:9s}  {executor:8s}  {recorder:8s}  '
                  f'{figures["error"]}')
            continue
        latency = figures['latency'] or {}
        within = figures['within']
        print(f'  {config:14s}  {layout:9s}  {executor:8s}  {recorder:8s}  '
              f"{figures['rate']:7.1f}  "
              f"{'-' if within is None else f'{100 * within:11.2f} %'}  "
              f"{latency.get('p50')}/{latency.get('p99')}/{latency.get('max')}"
              f"{'':>10s}{figures['cpu_percent']}"
              + ('  (braked)' if figures['braked'] else ''))


if __name__ == '__main__':
    main()
