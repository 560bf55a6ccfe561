"""``--help`` of every executable: usage and parameters, exit 0, nothing started.

The parameter list is read off the node's own declarations (haptic_settle.nodes.help);
the ROS test compares it with what the running node answers on its parameter services.
"""

import os
from pathlib import Path
import subprocess
import sys

from haptic_settle.cli.main import build_parser
from haptic_settle.nodes.analysis import Analysis
from haptic_settle.nodes.delay_injection import DelayInjection
from haptic_settle.nodes.experiment import Experiment
from haptic_settle.nodes.help import parameter_rows
from haptic_settle.nodes.joint_driver import JointDriver
from haptic_settle.nodes.virtual_wall import VirtualWall
import pytest
from rcl_interfaces.srv import DescribeParameters, ListParameters

BIN = Path(sys.executable).parent
NODES = {'joint_driver': JointDriver, 'virtual_wall': VirtualWall,
         'delay_injection': DelayInjection, 'experiment': Experiment, 'analysis': Analysis}


def sub_commands():
    parser = build_parser()
    (commands,) = [a for a in parser._actions if hasattr(a, 'choices') and a.choices
                   and isinstance(a.choices, dict)]
    return sorted(commands.choices)


def run_help(tmp_path, *argv):
    """Run ``argv --help`` in an empty directory; return its output and what it left there."""
    work = tmp_path / 'cwd'
    work.mkdir()
    env = {**os.environ, 'ROS_LOG_DIR': str(tmp_path / 'ros_log'), 'ROS_DOMAIN_ID': '232'}
    done = subprocess.run([*argv, '--help'], cwd=work, env=env, capture_output=True,
                          text=True, timeout=60)
    left = sorted(p.name for p in work.iterdir()) + (
        ['ros_log'] if (tmp_path / 'ros_log').exists() else [])
    return done, left


@pytest.mark.parametrize('name', sorted(NODES))
def test_node_help_lists_every_declared_parameter_and_starts_nothing(tmp_path, name):
    done, left = run_help(tmp_path, str(BIN / name))
    assert done.returncode == 0, done.stderr
    assert done.stderr == '' and left == []   # no rclpy.init (no log), no ./experiment_bag
    out = done.stdout
    assert out.startswith(f'usage: {name}') and '--ros-args' in out
    rows = parameter_rows(NODES[name])
    assert len(rows) >= 2
    for row in rows:
        line = f'  {row.name} ({row.type}, default {row.default}, range {row.range}, ' \
               f'{row.status})'
        assert line in out.splitlines()
        assert f'      {row.description}' in out


def test_experiment_help_says_every_parameter_is_read_only_and_the_wall_which_are_live():
    assert {r.status for r in parameter_rows(Experiment)} == {'read-only'}
    live = {r.name for r in parameter_rows(VirtualWall) if r.status == 'live'}
    assert live == {'stiffness', 'damping', 'setpoint'}


@pytest.mark.parametrize('command', [None, *sub_commands()])
def test_cli_help_exits_0_and_starts_nothing(tmp_path, command):
    argv = [str(BIN / 'haptic-settle')] + ([command] if command else [])
    done, left = run_help(tmp_path, *argv)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith('usage: haptic-settle') and left == []
    if command == 'bringup':
        for name in ('joint_driver', 'delay_injection', 'virtual_wall'):
            assert f'parameters of {name} ' in done.stdout
        assert '  command_timeout (double, default 0.5, range 0.001..3600.0, live)' \
            in done.stdout


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_help_rows_are_what_the_running_nodes_declare(ros_graph, tmp_path):
    """Name, type, range, read-only and description as the node's parameter services say."""
    for name, node_class in NODES.items():
        params = {'bag': str(tmp_path / 'bag')} if name == 'experiment' else None
        ros_graph.start(name, params=params)
        listed = ros_graph.call(ListParameters, f'/{name}/list_parameters',
                                ListParameters.Request()).result.names
        rows = {row.name: row for row in parameter_rows(node_class)}
        assert set(rows) == set(listed) - {'use_sim_time', 'start_type_description_service'}
        described = ros_graph.call(DescribeParameters, f'/{name}/describe_parameters',
                                   DescribeParameters.Request(names=list(rows))).descriptors
        for descriptor in described:
            row = rows[descriptor.name]
            assert row.description == descriptor.description
            assert row.status == ('read-only' if descriptor.read_only else 'live'), row
            ranges = [*descriptor.floating_point_range, *descriptor.integer_range]
            if ranges:
                low, high = map(float, row.range.split('..'))
                assert (low, high) == (ranges[0].from_value, ranges[0].to_value), row
            else:
                assert row.range == '-', row
