"""Every way out of the experiment leaves the loop as it found it (real processes, DDS).

Done, SIGINT and SIGTERM during a step: the excitation ends at 0, the wall's gains and
setpoint and the delay node's ``delay_ticks`` are back at their values before the run,
and the restore file is gone.  SIGKILL during a step: the wall zeroes the stale
excitation within its ``excitation_timeout``, a brake reset does not brake again, and the
next start (``resume:=true``) restores the values first and again at its end.
"""

import json
import os
import signal
import sys
import time

from haptic_settle.bag.writer import read_trials
from haptic_settle.experiment.restore import load, sidecar_path
from haptic_settle.nodes.common import PACE_SILENCE_S
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
import test_loop_nodes as loop_nodes

WALL = {'stiffness': 50.0, 'damping': 3.0, 'setpoint': 0.01}
DELAY = {'delay_ticks': 1}
TAU0 = 15.0
EXCITATION_TIMEOUT = 2.0
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
KILLED_EXCITATION_TIMEOUT = PACE_SILENCE_S + EXCITATION_TIMEOUT
"""The wall's ``excitation_timeout`` when the experiment is killed in a step: the driver
holds the lockstep loop for the killed recorder for ``PACE_SILENCE_S``, then the joint gets
the stale step's torque for 2 s of loop (with both 2 s, the excitation was zeroed before the
loop went on, 2 runs in 6 under load, and the joint never reached its limit)."""
EXPERIMENT = {'damping_list': [25.0], 'K_coarse_step': 2000.0, 'added_delays_ticks': [0, 2],
              'trial_ticks': 20000}
#: One slow trial, the SIGKILL's: K = 2000 Nm/rad, B = 6 Nms/rad (lightly damped at d = 2)
#: settle in 1843 samples (C*), and the band is held a quarter of that, so its step lasts
#: about 2300 samples, where the staircase's first trial (B = 25) settles in 44: the kill
#: came after such a step had ended once under load (no stale excitation to zero).  The
#: resume runs it again, not a whole staircase.
SLOW_TRIAL = {'mode': 'grid', 'grid_K_list': [2000.0], 'grid_B_list': [6.0],
              'added_delays_ticks': [0]}


def start_loop(graph, tmp_path, layout='processes', excitation_timeout=EXCITATION_TIMEOUT):
    """Start the loop (test_loop_nodes.start_loop); return the excitations it is sent."""
    loop_nodes.start_loop(graph, tmp_path, layout, delay_injection=DELAY, virtual_wall={
        **WALL, 'excitation_timeout': excitation_timeout})
    return graph.subscribe('excitation', Float64)


def start_experiment(graph, bag, **params):
    return graph.start(sys.executable, '-m', 'haptic_settle.nodes.experiment', node=None,
                       expect_exit=True, params={'bag': str(bag), **EXPERIMENT, **params})


def loop_values(graph):
    return (graph.get_parameters('/virtual_wall', WALL),
            graph.get_parameters('/delay_injection', DELAY))


def wait_for_step(graph, excitations):
    """Wait until the experiment applies a step (the loop is then far from as found)."""
    graph.spin_until(lambda: any(m.data == TAU0 for m in excitations), timeout=90.0,
                     what='a step')
    assert loop_values(graph) != (WALL, DELAY)


@pytest.mark.ros
@pytest.mark.timeout(300)
@pytest.mark.parametrize('stop', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_a_step_restores_the_loop(ros_graph, tmp_path, stop):
    excitations = start_loop(ros_graph, tmp_path)
    bag = tmp_path / 'bag'
    experiment = start_experiment(ros_graph, bag)
    wait_for_step(ros_graph, excitations)
    assert load(sidecar_path(bag)) == {'virtual_wall': WALL, 'delay_injection': DELAY}
    os.killpg(experiment.pid, stop)
    assert experiment.wait(30) == 130, experiment.tail()
    ros_graph.processes.remove(experiment)            # stopped on purpose, code checked
    ros_graph.spin_until(lambda: excitations[-1].data == 0.0, timeout=5.0,
                         what='the excitation 0')
    assert loop_values(ros_graph) == (WALL, DELAY)
    assert not sidecar_path(bag).exists()
    assert 'loop restored as found' in experiment.output()
    assert read_trials(bag)[0]['event'] == 'config'     # the bag is intact


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_sigkill_during_a_step_then_the_next_start_restores_first(ros_graph, tmp_path):
    excitations = start_loop(ros_graph, tmp_path, excitation_timeout=KILLED_EXCITATION_TIMEOUT)
    commands = ros_graph.subscribe('joint_command', JointState, 100)
    status = ros_graph.subscribe('driver_status', String, STATUS)
    bag = tmp_path / 'bag'
    experiment = start_experiment(ros_graph, bag, **SLOW_TRIAL)
    wait_for_step(ros_graph, excitations)
    os.killpg(experiment.pid, signal.SIGKILL)
    killed_at = time.monotonic()
    experiment.wait(10)
    ros_graph.processes.remove(experiment)            # killed on purpose
    # The wall's torque is its excitation alone with K = B = 0: 15 Nm until it is stale.
    assert all(r.successful for r in ros_graph.set_parameters(
        '/virtual_wall', {'stiffness': 0.0, 'damping': 0.0}))
    ros_graph.spin_until(lambda: commands and commands[-1].effort[0] == 0.0,
                         timeout=KILLED_EXCITATION_TIMEOUT + 3.0,
                         what='the stale excitation zeroed')
    assert time.monotonic() - killed_at < KILLED_EXCITATION_TIMEOUT + 3.0
    wall = next(p for p in ros_graph.processes if p.label.endswith('virtual_wall'))
    assert (f'excitation {TAU0:g} Nm not re-sent within excitation_timeout '
            f'{KILLED_EXCITATION_TIMEOUT:g} s: zeroed') in wall.stderr(), wall.tail()
    # The step's velocity stays (no torque, no damping): the joint coasts to its position
    # limit (how far it got depends on how long the loop was held for the killed recorder,
    # loop.pace); then it is braked and still.
    ros_graph.spin_until(lambda: any(json.loads(m.data)['event'] == 'brake' for m in status),
                         timeout=30.0, what='the brake at the position limit')
    # Released now, the joint must not brake again from the old step.
    assert all(r.successful for r in ros_graph.set_parameters(
        '/joint_driver', {'brake_reset': True}))
    count = len(status)
    ros_graph.spin_for(1.5)
    assert not any(json.loads(m.data)['event'] == 'brake' for m in status[count:])
    assert all(c.effort[0] == 0.0 for c in commands[-100:])
    # What the killed run found is kept; the next start puts it back before anything else.
    assert load(sidecar_path(bag)) == {'virtual_wall': WALL, 'delay_injection': DELAY}
    again = start_experiment(ros_graph, bag, resume=True, **SLOW_TRIAL)
    assert again.wait(240) == 0, again.tail()
    output = again.output()
    assert 'did not restore the loop: restoring' in output
    assert output.index('restoring') < output.index('loop found: ')   # before the trials
    assert loop_values(ros_graph) == (WALL, DELAY)
    assert not sidecar_path(bag).exists() and excitations[-1].data == 0.0


@pytest.mark.ros
@pytest.mark.timeout(300)
def test_a_finished_run_restores_the_loop(ros_graph, tmp_path):
    # A whole staircase (a trial of 9274 samples): on one process, a tenth of the CPU.
    excitations = start_loop(ros_graph, tmp_path, 'single')
    bag = tmp_path / 'bag'
    experiment = start_experiment(ros_graph, bag, added_delays_ticks=[0])
    assert experiment.wait(240) == 0, experiment.tail()
    assert loop_values(ros_graph) == (WALL, DELAY)
    ros_graph.spin_until(lambda: excitations and excitations[-1].data == 0.0, timeout=5.0)
    assert not sidecar_path(bag).exists()
    assert len(read_trials(bag)[1]) > 0
