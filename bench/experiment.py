"""Benchmark of the step-excitation experiment on the mock (prints figures, asserts nothing).

::

    python bench/experiment.py [--dampings N] [--skip-protocol] [--domain-id N]

1. trials per minute on the same small grid (K 2000..6000 x B 20, 30 at d = 2) in
   lockstep and in realtime (the realtime run is the baseline: the loop at 1 kHz);
2. the wall time of the paper's d = 2 protocol (Sect. VI.A: B = 0..40 Nms/rad, K steps
   of 200 Nm/rad refined by 20 %) on the mock in lockstep; on the robot 1025 step
   responses took about six minutes (goal here: under three).  ``--dampings N`` runs the
   first N dampings only.
"""

import argparse
from pathlib import Path
import sys
import tempfile
import time

from haptic_settle.bag.writer import read_trials
from haptic_settle.cli.bringup import Loop, loop_parameters
from haptic_settle.cli.demo import MOCK_PARKING, run_experiment
from haptic_settle.records.verdict import Verdict

GRID = {'mode': 'grid', 'grid_K_list': [2000.0, 3000.0, 4000.0, 5000.0, 6000.0],
        'grid_B_list': [20.0, 30.0], 'added_delays_ticks': [0]}


def run(directory: Path, name: str, experiment: dict, clock: str, domain_id: int,
        config: str = 'mock.yaml') -> dict:
    """Run one experiment against a fresh mock loop of ``config``; return trials, time, ticks."""
    env = {'ROS_DOMAIN_ID': str(domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'ROS_LOG_DIR': str(directory / 'ros_log')}
    bag = directory / name
    parameters = loop_parameters(config, {'joint_driver': {'clock': clock}})
    started = time.monotonic()
    with Loop(parameters, layout='single', env=env, log_dir=directory / f'{name}_loop'):
        loop_up = time.monotonic()
        run_experiment({**MOCK_PARKING, **experiment}, bag, domain_id, environment=env)
        finished = time.monotonic()
    _, trials = read_trials(bag)
    stamps = [t[key] for t in trials for key in ('start_ns', 'end_ns') if t[key] is not None]
    ticks = (max(stamps) - min(stamps)) / 1e6 if stamps else 0.0   # first onset to last end
    return {'trials': len(trials), 'seconds': finished - loop_up,
            'startup_s': loop_up - started, 'ticks': ticks,
            'settled': sum(t['verdict'] == Verdict.SETTLED for t in trials)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--dampings', type=int, default=41,
                        help='protocol: the first N dampings of 0..40 (default all 41)')
    parser.add_argument('--skip-protocol', action='store_true')
    parser.add_argument('--domain-id', type=int, default=49)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='bench_experiment_') as tmp:
        directory = Path(tmp)
        rows = {}
        for clock in ('realtime', 'lockstep'):
            rows[clock] = run(directory, f'grid_{clock}', GRID, clock, args.domain_id)
        print('grid of 10 trials (K 2000..6000 x B 20, 30, d = 2), mock LWR joint 5:')
        for clock, row in rows.items():
            rate = 60.0 * row['trials'] / row['seconds']
            print(f'  {clock:9s}: {row["trials"]} trials in {row["seconds"]:6.1f} s = '
                  f'{rate:6.1f} trials/min, {row["ticks"] / row["seconds"]:7.0f} ticks/s '
                  f'of simulated time per wall second')
        speedup = rows['realtime']['seconds'] / rows['lockstep']['seconds']
        print(f'  lockstep / realtime speed: {speedup:.2f}x')
        if not args.skip_protocol:
            dampings = [float(b) for b in range(args.dampings)]
            protocol = {'mode': 'protocol', 'added_delays_ticks': [0],
                        'damping_list': dampings, 'K_coarse_step': 200.0}
            row = run(directory, 'protocol', protocol, 'lockstep', args.domain_id)
            print(f"paper's d = 2 protocol, B = 0..{dampings[-1]:g} Nms/rad, lockstep: "
                  f"{row['trials']} step responses ({row['settled']} settled) in "
                  f"{row['seconds']:.1f} s ({row['seconds'] / 60:.2f} min; goal < 3 min; "
                  f"the robot: 1025 in ~6 min), {60 * row['trials'] / row['seconds']:.1f} "
                  f"trials/min, {row['ticks'] / row['seconds']:.0f} ticks/s; loop start-up "
                  f"{row['startup_s']:.1f} s")
    return 0


if __name__ == '__main__':
    sys.exit(main())
