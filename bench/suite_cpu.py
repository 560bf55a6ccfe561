"""Where the test suite's CPU goes: each test's wall time and CPU time, the heaviest first.

On 2 cores ``make test`` is CPU-bound (docs/benchmarks.md, Test suite): the wall time of a
test on a loaded worker says little, its CPU time says what it costs the run.  This runs
``pytest`` with the arguments given (after ``--``) and this file as a plugin, which takes
``getrusage`` of the test process (``RUSAGE_SELF``) and of its reaped children
(``RUSAGE_CHILDREN``: the node processes, the CLI runs) around every test, on every xdist
worker, then prints the totals and the ``--top`` heaviest tests.  A child still running
when its test ends is counted where it is reaped.  Usage::

    python bench/suite_cpu.py [--top 30] -- -n 4 --dist loadgroup -m 'not serial'
    python bench/suite_cpu.py -- -m serial
"""

import argparse
import os
from pathlib import Path
import resource
import subprocess
import sys
import tempfile
import time

import pytest

OUT_VARIABLE = 'HAPTIC_SETTLE_SUITE_CPU_DIR'
"""Where the plugin writes one ``<pid>.tsv`` per pytest process (set by :func:`main`)."""


def _cpu() -> tuple[float, float]:
    """CPU time (s, user + system) of this process and of its reaped children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Time one test (setup, call, teardown): a row ``nodeid, wall, own CPU, children CPU``."""
    began, (own, children) = time.monotonic(), _cpu()
    yield
    wall, (own_end, children_end) = time.monotonic() - began, _cpu()
    with open(Path(os.environ[OUT_VARIABLE]) / f'{os.getpid()}.tsv', 'a') as out:
        out.write(f'{item.nodeid}\t{wall:.3f}\t{own_end - own:.3f}\t'
                  f'{children_end - children:.3f}\n')


def read_rows(directory: Path) -> list[tuple[str, float, float, float]]:
    """Return ``(nodeid, wall s, own CPU s, children CPU s)`` of every test, heaviest first."""
    rows = []
    for path in directory.glob('*.tsv'):
        for line in path.read_text().splitlines():
            nodeid, *figures = line.split('\t')
            rows.append((nodeid, *map(float, figures)))
    return sorted(rows, key=lambda row: -(row[2] + row[3]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--top', type=int, default=30, help='tests listed (default 30)')
    parser.add_argument('pytest_args', nargs=argparse.REMAINDER,
                        help="after --: pytest's arguments")
    args = parser.parse_args(argv)
    pytest_args = args.pytest_args[1:] if args.pytest_args[:1] == ['--'] else args.pytest_args
    with tempfile.TemporaryDirectory() as directory:
        env = {**os.environ, OUT_VARIABLE: directory,
               'PYTHONPATH': os.pathsep.join(filter(None, (str(Path(__file__).parent),
                                                           os.environ.get('PYTHONPATH'))))}
        began = time.monotonic()
        code = subprocess.call([sys.executable, '-m', 'pytest', '-p', Path(__file__).stem,
                                '-q', *pytest_args], env=env)
        elapsed = time.monotonic() - began
        rows = read_rows(Path(directory))
    wall, own, children = (sum(row[i] for row in rows) for i in (1, 2, 3))
    total = own + children
    print(f'\n{len(rows)} tests in {elapsed:.0f} s (pytest exit code {code}); summed over the '
          f'tests: wall {wall:.0f} s, CPU {total:.0f} s ({own:.0f} s in the test processes, '
          f'{children:.0f} s in their children)')
    heaviest = rows[:args.top]
    share = sum(row[2] + row[3] for row in heaviest) / total if total else 0.0
    print(f'the {len(heaviest)} heaviest: {share:.0%} of the CPU\n')
    print('| CPU s | wall s | test |\n| ---: | ---: | --- |')
    for nodeid, test_wall, test_own, test_children in heaviest:
        print(f'| {test_own + test_children:.1f} | {test_wall:.1f} | `{nodeid}` |')
    return code


if __name__ == '__main__':
    sys.exit(main())
