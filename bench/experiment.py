"""Benchmark of the step-excitation experiment on the mock (prints figures, asserts nothing).

::

    python bench/experiment.py [--dampings N] [--skip-grid] [--skip-protocol]
                               [--park K,B] [--records FILE] [--domain-id N]

1. trials per minute on the same small grid (K 2000..6000 x B 20, 30 at d = 2) in
   lockstep and in realtime (the realtime run is the baseline: the loop at 1 kHz);
2. the wall time of the paper's d = 2 protocol (Sect. VI.A: B = 0..40 Nms/rad, K steps
   of 200 Nm/rad refined by 20 %) on the mock in lockstep; on the robot 1025 step
   responses took about six minutes (goal here: under three).  ``--dampings N`` runs the
   first N dampings only.  Where the time goes: the joint states the runner took in each
   phase of a trial (:class:`~haptic_settle.experiment.runner.Phase`; ``+pending``: its
   parameter changes not yet confirmed) and the wall time until the next state, the
   driver's brakes (one before the step starts the trial over, without a record), and the
   CPU time of the experiment (this process) and of the loop (its child).  ``--park K,B``
   parks with other gains than the mock's (``MOCK_PARKING``); ``--records FILE`` writes
   the protocol's trial records ``[K, B, verdict, Cstar, repeated]`` as JSON (compare two
   runs: the same sequence).
"""

import argparse
from collections import Counter
from contextlib import contextmanager
import json
import os
from pathlib import Path
import resource
import sys
import tempfile
import time

from haptic_settle.bag.writer import read_trials
from haptic_settle.cli.bringup import Loop, loop_parameters
from haptic_settle.cli.demo import MOCK_PARKING, run_experiment
from haptic_settle.experiment.runner import Runner
from haptic_settle.records.verdict import Verdict

GRID = {'mode': 'grid', 'grid_K_list': [2000.0, 3000.0, 4000.0, 5000.0, 6000.0],
        'grid_B_list': [20.0, 30.0], 'added_delays_ticks': [0]}


@contextmanager
def phases(states: Counter, seconds: Counter):
    """Count the states the runner takes per phase, the wall time until the next one, brakes."""
    take, brake = Runner.on_state, Runner.on_brake
    last = [None, None]

    def on_state(runner, *args, **kwargs):
        now, trial = time.monotonic(), runner.trial
        phase = ('between trials' if trial is None else
                 trial.phase.value + ('+pending' if trial.pending else ''))
        states[phase] += 1
        if last[0] is not None:
            seconds[last[1]] += now - last[0]
        last[:] = now, phase
        return take(runner, *args, **kwargs)

    def on_brake(runner, *args, **kwargs):
        states['brakes'] += 1     # not a phase: the driver's brake reports
        return brake(runner, *args, **kwargs)

    Runner.on_state, Runner.on_brake = on_state, on_brake
    try:
        yield
    finally:
        Runner.on_state, Runner.on_brake = take, brake


def cpu_seconds(who: int) -> float:
    """Return the user and system CPU time of ``who`` (``resource.RUSAGE_*``), s."""
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def run(directory: Path, name: str, experiment: dict, clock: str, domain_id: int,
        config: str = 'mock.yaml') -> dict:
    """Run one experiment against a fresh mock loop of ``config``; return trials, time, ticks."""
    env = {'ROS_DOMAIN_ID': str(domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'ROS_LOG_DIR': str(directory / 'ros_log')}
    bag = directory / name
    parameters = loop_parameters(config, {'joint_driver': {'clock': clock}})
    states, seconds = Counter(), Counter()
    cpu = cpu_seconds(resource.RUSAGE_SELF), cpu_seconds(resource.RUSAGE_CHILDREN)
    started = time.monotonic()
    with Loop(parameters, layout='single', env=env, log_dir=directory / f'{name}_loop'):
        loop_up = time.monotonic()
        with phases(states, seconds):
            run_experiment({**MOCK_PARKING, **experiment}, bag, domain_id, environment=env)
        finished = time.monotonic()
    cpu_experiment = cpu_seconds(resource.RUSAGE_SELF) - cpu[0]
    cpu_loop = cpu_seconds(resource.RUSAGE_CHILDREN) - cpu[1]  # the loop, waited for
    _, trials = read_trials(bag)
    stamps = [t[key] for t in trials for key in ('start_ns', 'end_ns') if t[key] is not None]
    ticks = (max(stamps) - min(stamps)) / 1e6 if stamps else 0.0   # first onset to last end
    brakes = states.pop('brakes', 0)
    return {'trials': len(trials), 'seconds': finished - loop_up,
            'startup_s': loop_up - started, 'ticks': ticks,
            'settled': sum(t['verdict'] == Verdict.SETTLED for t in trials),
            'states': states, 'phase_seconds': seconds, 'cpu_experiment': cpu_experiment,
            'cpu_loop': cpu_loop, 'brakes': brakes,
            'records': [[t['K'], t['B'], str(t['verdict']), t['Cstar'], bool(t.get('repeated'))]
                        for t in trials]}


def print_phases(row: dict) -> None:
    """Print where the time of a run went: states and wall time per phase, CPU per state."""
    total = sum(row['states'].values())
    for phase, count in row['states'].most_common():
        wall = row['phase_seconds'][phase]
        print(f'  {phase:16s} {count:8d} states ({count / total:5.1%}), {wall:6.1f} s wall '
              f'({wall / row["seconds"]:5.1%})')
    rest = row['seconds'] - sum(row['phase_seconds'].values())
    print(f'  before the first state and after the last: {rest:.1f} s wall '
          f'({rest / row["seconds"]:5.1%}; the run\'s start and end)')
    print(f'  driver brakes: {row["brakes"]}')
    print(f'  CPU per state taken: experiment {1e6 * row["cpu_experiment"] / total:.0f} us, '
          f'loop {1e6 * row["cpu_loop"] / total:.0f} us ({row["cpu_experiment"]:.0f} s and '
          f'{row["cpu_loop"]:.0f} s in all)')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--dampings', type=int, default=41,
                        help='protocol: the first N dampings of 0..40 (default all 41)')
    parser.add_argument('--skip-grid', action='store_true')
    parser.add_argument('--skip-protocol', action='store_true')
    parser.add_argument('--park', type=parking, metavar='K,B',
                        help='protocol: park with these gains (Nm/rad, Nms/rad; default '
                        f"the mock's {MOCK_PARKING['park_stiffness']:g}, "
                        f"{MOCK_PARKING['park_damping']:g})")
    parser.add_argument('--records', type=Path, metavar='FILE',
                        help="protocol: write the trials' [K, B, verdict, Cstar, repeated]")
    parser.add_argument('--domain-id', type=int, default=49)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='bench_experiment_') as tmp:
        directory = Path(tmp)
        rows = {}
        for clock in () if args.skip_grid else ('realtime', 'lockstep'):
            rows[clock] = run(directory, f'grid_{clock}', GRID, clock, args.domain_id)
        if rows:
            print('grid of 10 trials (K 2000..6000 x B 20, 30, d = 2), mock LWR joint 5:')
        for clock, row in rows.items():
            rate = 60.0 * row['trials'] / row['seconds']
            print(f'  {clock:9s}: {row["trials"]} trials in {row["seconds"]:6.1f} s = '
                  f'{rate:6.1f} trials/min, {row["ticks"] / row["seconds"]:7.0f} ticks/s '
                  f'of simulated time per wall second')
        if rows:
            speedup = rows['realtime']['seconds'] / rows['lockstep']['seconds']
            print(f'  lockstep / realtime speed: {speedup:.2f}x')
        if not args.skip_protocol:
            dampings = [float(b) for b in range(args.dampings)]
            protocol = {'mode': 'protocol', 'added_delays_ticks': [0],
                        'damping_list': dampings, 'K_coarse_step': 200.0}
            if args.park:
                protocol['park_stiffness'], protocol['park_damping'] = args.park
            row = run(directory, 'protocol', protocol, 'lockstep', args.domain_id)
            print(f"paper's d = 2 protocol, B = 0..{dampings[-1]:g} Nms/rad, lockstep: "
                  f"{row['trials']} step responses ({row['settled']} settled) in "
                  f"{row['seconds']:.1f} s ({row['seconds'] / 60:.2f} min; goal < 3 min; "
                  f"the robot: 1025 in ~6 min), {60 * row['trials'] / row['seconds']:.1f} "
                  f"trials/min, {row['ticks']:.0f} ticks, "
                  f"{row['ticks'] / row['seconds']:.0f} ticks/s; loop start-up "
                  f"{row['startup_s']:.1f} s")
            print_phases(row)
            print('  load average (1, 5, 15 min) at the end: '
                  + ', '.join(f'{load:.1f}' for load in os.getloadavg()))
            if args.records:
                args.records.write_text(json.dumps(row['records']))
    return 0


def parking(text: str) -> tuple[float, float]:
    """Parse ``K,B`` (Nm/rad, Nms/rad)."""
    try:
        stiffness, damping = (float(value) for value in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected K,B (two numbers), got {text!r}') from None
    return stiffness, damping


if __name__ == '__main__':
    sys.exit(main())
