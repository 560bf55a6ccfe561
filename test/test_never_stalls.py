"""The loop and the experiment never stall: the sequences that stalled, as a user meets them.

Each test starts the loop's three processes with ``config/mock.yaml`` (lockstep) and lets
it run long enough to have a history (15000 ticks), as a loop on a lab PC
has, before anything joins it.  Before the fixes (docs/benchmarks.md, Never stalls): the
first experiment on such a loop waited minutes for its first command, the loop crawled
and stopped after an experiment, a driver restarted after an experiment never ticked or
braked at tick 0, and a resumed experiment got no parameter answer for 30 s; all from the
wall's 100000-deep transient-local command history, which Fast DDS sends to every reader
that joins later.  Bounded in time; the waits are generous against the measured figures.
"""

import os
import signal
import sys
import time

from haptic_settle.bag.writer import read_trials
from haptic_settle.cli.bringup import loop_parameters, write_params_file
from haptic_settle.nodes.common import STATUS_QOS
import pytest
from std_msgs.msg import String
from test_loop_nodes import statuses
from test_restarts import LOOP, resumes, Ticks

#: Ticks the loop runs before the experiment joins: half as many again as the 10000 after
#: which the old command history stalled a reader that joined (bench/qos.py).
HISTORY_TICKS = 15000
#: The experiment finds the loop within this (s; measured 1 to 3 s, 110 to 200 s before).
FIND_WITHIN_S = 30.0
#: A restarted driver's loop answers again within this (s; measured under 1 s).
RESUME_WITHIN_S = 15.0
GRID = {'mode': 'grid', 'grid_K_list': [2000.0, 3000.0], 'grid_B_list': [30.0],
        'added_delays_ticks': [1]}


@pytest.fixture
def loop_file(tmp_path):
    parameters = loop_parameters('mock', {'joint_driver': {'command_timeout': 0.5}})
    return write_params_file(parameters, tmp_path / 'loop.yaml')


def run_loop(graph, loop_file):
    """Start the loop's three processes; let it run ``HISTORY_TICKS``; return them and ticks."""
    processes = {name: graph.start(name, params_file=loop_file) for name in LOOP}
    ticks = Ticks(graph)
    graph.spin_until(lambda: ticks.state >= HISTORY_TICKS, 120, f'{HISTORY_TICKS} ticks')
    return processes, ticks


def start_experiment(graph, loop_file, bag, **params):
    """Start the experiment on the loop; return it once it has found the loop, and the wait."""
    began = time.monotonic()
    experiment = graph.start(sys.executable, '-m', 'haptic_settle.nodes.experiment', node=None,
                             expect_exit=True, params_file=loop_file,
                             params={'bag': str(bag), **GRID, **params})
    graph.spin_until(lambda: 'loop found' in experiment.output() or not experiment.running(),
                     FIND_WITHIN_S + 60, 'the experiment to find the loop')
    return experiment, time.monotonic() - began


def gaps(graph, ticks, seconds):
    """Count the loop's ticks in each 1 s window for ``seconds`` s."""
    counts = []
    for _ in range(round(seconds)):
        before = ticks.states
        graph.spin_for(1.0)
        counts.append(ticks.states - before)
    return counts


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(400)
def test_an_experiment_then_a_driver_restart_on_a_loop_with_a_history(ros_graph, loop_file,
                                                                      tmp_path):
    processes, ticks = run_loop(ros_graph, loop_file)
    # The first experiment on this loop: it finds the loop at once and runs (was: "no
    # command has arrived yet" for minutes, the loop falling from 1900 to 300 ticks/s).
    experiment, waited = start_experiment(ros_graph, loop_file, tmp_path / 'bag')
    assert waited < FIND_WITHIN_S, (waited, experiment.tail())
    assert experiment.wait(120) == 0, experiment.tail()
    _, records = read_trials(tmp_path / 'bag')
    assert [r['verdict'] for r in records] == ['settled', 'settled'], records
    # The loop goes on after the experiment left (was: 624, then 0 ticks in 2 s windows).
    after = gaps(ros_graph, ticks, 5)
    assert min(after) > 0, after
    # A driver restarted after the experiment: the loop answers again (was: "0 ticks" every
    # second for good, or a brake at tick 0 after a stall of up to 52 s).
    status = ros_graph.subscribe('driver_status', String, STATUS_QOS)
    ros_graph.stop(processes['joint_driver'])
    began = time.monotonic()
    ros_graph.start('joint_driver', params_file=loop_file)
    resumes(ros_graph, ticks, 'the loop after the driver restart', timeout=RESUME_WITHIN_S,
            advance=1000)
    events = statuses(status)
    current = [e for e in events if e['session'] == events[-1]['session']]
    assert not [e for e in current if e['event'] == 'brake'], current
    print(f'experiment found the loop after {waited:.1f} s; ticks per s after it: {after}; '
          f'restarted driver answered after {time.monotonic() - began:.1f} s')
    # A second experiment on the restarted loop finds it at once too.
    experiment, waited = start_experiment(ros_graph, loop_file, tmp_path / 'bag2')
    assert waited < FIND_WITHIN_S, (waited, experiment.tail())
    assert experiment.wait(120) == 0, experiment.tail()


#: A resumed experiment finds the loop within this of the kill (s; measured 3 to 8 s under
#: load; before, up to 30 s, or never).
RESUME_FIND_WITHIN_S = 15.0


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_an_experiment_killed_and_resumed_on_a_loop_with_a_history(ros_graph, loop_file,
                                                                   tmp_path):
    # A SIGKILLed experiment leaves its readers behind until its participant's lease
    # expires (20 s): the driver's writer kept every state they had not acknowledged, and
    # a resumed experiment joining meanwhile got none for up to 30 s ("not started: the
    # loop nodes did not answer within 30.0 s" once in CI).  Three kills and resumes.
    run_loop(ros_graph, loop_file)
    grid = {'grid_K_list': [1000.0, 2000.0, 3000.0, 4000.0], 'grid_B_list': [25.0, 35.0]}
    for cycle in range(3):
        bag = tmp_path / f'bag{cycle}'
        experiment, _ = start_experiment(ros_graph, loop_file, bag, **grid)
        ros_graph.spin_until(lambda e=experiment: 'trial 2:' in e.output(), 60, 'three trials')
        os.killpg(experiment.pid, signal.SIGKILL)
        experiment.popen.wait(10)
        killed = time.monotonic()
        ros_graph.processes.remove(experiment)          # killed on purpose
        resumed, _ = start_experiment(ros_graph, loop_file, bag, resume=True, **grid)
        waited = time.monotonic() - killed
        assert waited < RESUME_FIND_WITHIN_S, (cycle, waited, resumed.tail())
        assert resumed.wait(120) == 0, resumed.tail()
        _, records = read_trials(bag)
        finals = [r for r in records if not r.get('repeated')]
        assert [r['trial'] for r in finals] == list(range(8)), finals
        assert all(r['verdict'] in ('settled', 'unstable') for r in finals), finals
        print(f'cycle {cycle}: the resumed experiment found the loop {waited:.1f} s after the '
              'kill')
