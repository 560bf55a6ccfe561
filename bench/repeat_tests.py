"""Run a selection of tests N times in a row; print each run's outcome and the tally.

For tests that must not be flaky, e.g. the two-host fault tests (10 runs in a row)::

    python bench/repeat_tests.py --runs 10 test/test_two_hosts.py -k 'outage or killed'

Each run is one ``pytest`` process (``-p no:cacheprovider``, its output in
``OUT/runN.log``); the line per run gives its exit code, the tests passed and failed (from
pytest's summary line) and its wall time.  ``--until-failure`` stops at the first failing
run.  The exit code is 0 if every run passed, else 1.
"""

import argparse
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

SUMMARY = re.compile(r'(\d+) (passed|failed|error|errors)\b')


def tally(text):
    """Return ``{'passed': n, 'failed': n, 'error': n}`` from pytest's last summary line."""
    counts = {'passed': 0, 'failed': 0, 'error': 0}
    lines = [line for line in text.splitlines() if SUMMARY.search(line)]
    for number, kind in SUMMARY.findall(lines[-1] if lines else ''):
        counts['error' if kind.startswith('error') else kind] += int(number)
    return counts


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=10)
    parser.add_argument('--out', type=Path, default=None, help='where the logs go')
    parser.add_argument('--until-failure', action='store_true')
    parser.add_argument('pytest_args', nargs=argparse.REMAINDER,
                        help='the tests and pytest options (after the options above)')
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix='repeat_tests_'))
    out.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
               *args.pytest_args]
    print(f'repeat_tests: {args.runs} runs of {" ".join(command[3:])}; logs in {out}',
          flush=True)
    passed_runs, durations = 0, []
    for number in range(1, args.runs + 1):
        began = time.monotonic()
        log = out / f'run{number}.log'
        with open(log, 'w') as output:
            code = subprocess.call(command, stdout=output, stderr=subprocess.STDOUT)
        durations.append(time.monotonic() - began)
        counts = tally(log.read_text(errors='replace'))
        ok = code == 0 and counts['passed'] > 0
        passed_runs += ok
        print(f'run {number}: {"passed" if ok else "FAILED"} (exit {code}; '
              f'{counts["passed"]} passed, {counts["failed"]} failed, {counts["error"]} '
              f'errors) in {durations[-1]:.0f} s', flush=True)
        if not ok and args.until_failure:
            break
    runs = len(durations)
    print(f'repeat_tests: {passed_runs} of {runs} runs passed, '
          f'{sum(durations) / runs:.0f} s per run on average')
    return 0 if passed_runs == runs else 1


if __name__ == '__main__':
    sys.exit(main())
