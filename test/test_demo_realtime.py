"""``haptic-settle demo --clock realtime --layout robot``: the flags and a tiny run."""

import argparse
import json
from pathlib import Path
import re
import subprocess
import sys

from haptic_settle.bag.writer import read_trials
from haptic_settle.cli import demo
import pytest
from ros_harness import DomainLease


def parse(*argv):
    parser = argparse.ArgumentParser()
    demo.register(parser.add_subparsers())
    return parser.parse_args(['demo', *argv])


def test_demo_flags_default_to_todays_loop_and_parse():
    args = parse()
    assert (args.clock, args.layout, args.realtime_priority, args.no_pin) == (
        'lockstep', 'single', 0, False)
    args = parse('--clock', 'realtime', '--layout', 'robot', '--realtime-priority', '20')
    assert (args.clock, args.layout, args.realtime_priority) == ('realtime', 'robot', 20)
    for layout in ('processes', 'robot', 'single'):
        assert parse('--layout', layout).layout == layout


@pytest.mark.parametrize('argv', [['--clock', 'sim'], ['--layout', 'threads']])
def test_demo_refuses_an_unknown_clock_or_layout(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        parse(*argv)
    assert stop.value.code == 2 and 'invalid choice' in capsys.readouterr().err


def test_each_kind_of_run_is_said_in_a_few_words():
    assert demo._what({'mode': 'grid', 'added_delays_ticks': [0, 3],
                       'grid_K_list': [1500.0, 3500.0], 'grid_B_list': [20.0]}) == (
        'grid, K 1500, 3500 Nm/rad x B 20 Nms/rad at added delays [0, 3]')
    assert demo._what({'mode': 'adaptive', 'added_delays_ticks': [0]}) == (
        'adaptive search at added delays [0]')
    assert demo._what({'added_delays_ticks': [0], 'damping_list': [0.0, 5.0, 10.0]}) == (
        'protocol, dampings 0..10 Nms/rad (3) at added delays [0]')


def test_robot_cores_keep_the_loop_off_the_experiments_cores():
    assert demo.robot_cores(2) == ([1], [0])
    assert demo.robot_cores(4) == ([3], [0, 1, 2])
    assert demo.robot_cores(1) == ([0], [0])  # one core: nothing to separate


@pytest.mark.ros
@pytest.mark.serial
@pytest.mark.timeout(300)
def test_tiny_realtime_robot_demo_runs_end_to_end(tmp_path):
    lease = DomainLease()
    try:
        done = subprocess.run(
            [str(Path(sys.executable).parent / 'haptic-settle'), 'demo', '--out',
             str(tmp_path / 'out'), '--clock', 'realtime', '--layout', 'robot',
             '--dampings', '30', '--delays', '0', '--K-step', '2500',
             '--domain-id', str(lease.domain_id)],
            capture_output=True, text=True, timeout=280)
    finally:
        lease.release()
    # Without SCHED_FIFO a loaded 2-core machine may disturb every attempt of a trial: the
    # experiment runs it again, records it unjudged after its retries and goes on (exit
    # code 5), or stops once three trials in a row had no clean attempt (3); it says why.
    assert done.returncode in (0, 3, 5), done.stderr[-3000:]
    assert 'mock LWR joint 5 (realtime, layout robot)' in done.stderr
    out = tmp_path / 'out'
    logs = {p.stem: p.read_text() for p in (out / 'loop_log').glob('*.log')}
    assert set(logs) == {'joint_driver', 'controller'}
    assert all('cpu_affinity: off' in text for text in logs.values())  # no priority: no pin
    if 'nothing to analyze' in done.stderr:
        # Stopped in its first trial (no clean attempt): nothing to analyze, the reason said,
        # every attempt in the bag.
        assert done.returncode == 3
        assert re.search(r'did not run cleanly \(exit code 3\): trial 0: ', done.stderr)
        _, records = read_trials(out / 'protocol' / 'bag')
        assert records and all(r['repeated'] for r in records), records
    else:
        results = json.loads((out / 'protocol' / 'analysis' / 'results.json').read_text())
        if done.returncode == 0:
            assert results['trials'] and all('disturbed' in t for t in results['trials'])
        else:
            assert re.search(r'did not run cleanly \(exit code [35]\): trials? ', done.stderr)
            assert results['attempts_repeated'], 'the attempts run again are in the bag'
    assert 'Traceback' not in done.stderr
