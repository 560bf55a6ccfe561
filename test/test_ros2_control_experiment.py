"""The experiment end to end on the ros2_control layout of config/ros2_control_example.yaml.

Real processes: ``haptic-settle bringup`` with that config (three joints, the wall on
``joint5``, ``Float64MultiArray`` commands on ``/effort_controller/commands``) and the
experiment with ``joint_name: joint5`` on a small grid.  Every trial must settle with the
theory engine's C*, the config record must name the joint and the topics, and the offline
analysis must take the joint from it.
"""

import sys

from haptic_settle.analysis import analyze_bag
from haptic_settle.bag.writer import read_trials
from haptic_settle.theory.costmap import settling_costs
import pytest

INERTIA = 0.19
PERIOD = 1e-3
INTRINSIC = 2
COMMANDS = '/effort_controller/commands'


def start_bringup(graph):
    return graph.start('haptic-settle', 'bringup', '--config', 'ros2_control_example.yaml',
                       node='joint_driver', remap={'joint_command': COMMANDS})


def start_experiment(graph, bag, **params):
    return graph.start(sys.executable, '-m', 'haptic_settle.nodes.experiment', node=None,
                       expect_exit=True, params={'bag': str(bag), 'mode': 'grid', **params})


@pytest.mark.ros
def test_grid_on_the_ros2_control_layout_settles_with_the_theory_cost(ros_graph, tmp_path):
    start_bringup(ros_graph)
    bag = tmp_path / 'bag'
    experiment = start_experiment(ros_graph, bag, joint_name='joint5',
                                  grid_K_list=[1000.0, 2000.0], grid_B_list=[20.0])
    assert experiment.wait(240) == 0, experiment.tail()
    config, trials = read_trials(bag)
    assert config['joint_name'] == 'joint5', config
    assert config['topics']['joint_states'] == '/joint_states', config
    assert [t['verdict'] for t in trials] == ['settled', 'settled'], trials
    for trial in trials:
        alpha, beta = trial['K'] * PERIOD ** 2 / INERTIA, trial['B'] * PERIOD / INERTIA
        assert trial['Cstar'] == settling_costs(alpha, beta, INTRINSIC, discrete=True), trial
    results = analyze_bag(bag, figures=False)
    assert results['joint'] == 'joint5'
    assert [t['Cstar'] for t in results['trials']] == [t['Cstar'] for t in trials]


@pytest.mark.ros
def test_several_joints_and_no_joint_name_ends_the_experiment_with_the_joints(
        ros_graph, tmp_path):
    start_bringup(ros_graph)
    experiment = start_experiment(ros_graph, tmp_path / 'bag', grid_K_list=[1000.0])
    assert experiment.wait(60) == 2, experiment.tail()
    ros_graph.processes.remove(experiment)                # exit code 2 on purpose
    assert "['shoulder', 'joint5', 'wrist']" in experiment.stderr(), experiment.tail()
    assert 'Traceback' not in experiment.stderr(), experiment.tail()
    config, trials = read_trials(tmp_path / 'bag')        # the bag is closed, readable
    assert config['joint_name'] == '' and trials == []
