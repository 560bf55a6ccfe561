"""CPU time of the package's numerics with one BLAS thread against OpenBLAS's default.

Run: ``.venv/bin/python bench/blas_threads.py [--runs 3]``.  Each run starts two fresh
processes one after the other, one with ``OPENBLAS_NUM_THREADS=1`` (what
``haptic_settle/__init__.py`` sets unless the user set it) and one with the variable
removed before numpy is imported (OpenBLAS then starts a thread per core), and times the
same work in each: the identification (rigid and flexible fits,
:func:`haptic_settle.analysis.identify.identify`) of a synthetic bag of the rigid LWR
joint 5 (test/synthetic_bags.py; the bag's writing is not timed), beside ``--load`` busy
processes (default 4, as on a CI machine running 4 test workers).  It prints each run's
CPU and wall time and the median ratio.  The default's cost grows with the load: its
worker threads spin while they wait for work.
"""

import argparse
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile

TEST = Path(__file__).resolve().parents[1] / 'test'

WORK = r"""
import os, sys, json, time
if sys.argv[1] == 'default':
    os.environ.pop('OPENBLAS_NUM_THREADS', None)
    import numpy                # before haptic_settle: OpenBLAS starts its threads
sys.path.insert(0, sys.argv[2])
from synthetic_bags import MockPlant, Protocol, write_bag
from haptic_settle.analysis import pipeline
from haptic_settle.analysis.identify import identify
write_bag(sys.argv[3], MockPlant(), Protocol(dampings=(5.0,), added_delays_ticks=(0, 2),
                                             max_ticks=1500))
read = pipeline._read_trials(sys.argv[3], None, topics=None, joint=None, progress=None)
cpu, wall = time.process_time(), time.perf_counter()
identify(read.responses, 1e-3, 0.19, 0.0, read.cutter.declared_plant())
print(json.dumps({'cpu': time.process_time() - cpu, 'wall': time.perf_counter() - wall}))
"""


def measure(setting, bag):
    """Return ``{'cpu': s, 'wall': s}`` of the work in a fresh process."""
    done = subprocess.run([sys.executable, '-c', WORK, setting, str(TEST), str(bag)],
                          capture_output=True,
                          text=True, check=True, env={**os.environ, 'OPENBLAS_NUM_THREADS': '1'})
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--load', type=int, default=4, help='busy processes beside the work')
    args = parser.parse_args(argv)
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(args.load)]
    try:
        run_pairs(args.runs)
    finally:
        for process in busy:
            process.kill()
            process.wait()


def run_pairs(runs):
    """Measure ``runs`` pairs, print them and the median ratio."""
    ratios = []
    print('run  one thread: CPU, wall (s)  default: CPU, wall (s)  CPU ratio  load')
    for run in range(1, runs + 1):
        with tempfile.TemporaryDirectory() as scratch:
            one = measure('one', Path(scratch) / 'one')
            default = measure('default', Path(scratch) / 'default')
        ratios.append(default['cpu'] / one['cpu'])
        print(f'{run:3d}  {one["cpu"]:8.2f} {one["wall"]:8.2f}      '
              f'{default["cpu"]:8.2f} {default["wall"]:8.2f}        {ratios[-1]:6.2f}x  '
              f'{os.getloadavg()[0]:.1f}', flush=True)
    print(f'median: the default costs {statistics.median(ratios):.2f}x the CPU of one thread')


if __name__ == '__main__':
    main()
