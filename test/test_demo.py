"""``haptic-settle demo``: loop, experiment and analysis end to end (a small sweep)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from ros_harness import DomainLease

from haptic_settle.bag_writer import read_trials
from haptic_settle.demo import progress_bar


def test_progress_bar():
    assert progress_bar(5, 10, 10.0, width=10) == (
        '[#####.....] trial 5 of ~10, 10 s elapsed, ~10 s left')
    assert progress_bar(0, 0, 0.0, width=4) == '[....] trial 0 of ~1, 0 s elapsed, ~? left'


@pytest.mark.ros
def test_demo_runs_the_experiment_and_the_analysis(tmp_path):
    lease = DomainLease()
    try:
        done = subprocess.run(
            [str(Path(sys.executable).parent / 'haptic-settle'), 'demo', '--out',
             str(tmp_path / 'out'), '--dampings', '30', '--delays', '0', '--K-step', '2500',
             '--domain-id', str(lease.domain_id)],
            capture_output=True, text=True, timeout=300)
    finally:
        lease.release()
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / 'out'
    _, trials = read_trials(out / 'bag')
    assert len(trials) >= 4 and {t['verdict'] for t in trials} == {'settled', 'unstable'}
    assert 'trial' in done.stderr and 'of ~' in done.stderr            # the progress bar
    results = json.loads((out / 'analysis' / 'results.json').read_text())
    assert sum(d['trials'] for d in results['delays']) == len(trials)
    assert f'report {out / "analysis" / "report.md"}' in done.stderr
    assert (out / 'analysis' / 'report.md').is_file()
    assert 'Traceback' not in done.stderr
