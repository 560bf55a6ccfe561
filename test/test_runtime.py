"""The node runtime (haptic_settle.nodes.runtime) and the CDR reader (haptic_settle.nodes.cdr)."""

import math
import os
import signal
import struct

from haptic_settle.nodes import cdr
from haptic_settle.nodes.runtime import (
    INTERRUPTED,
    rcl_environment,
    run,
    Runtime,
)
import pytest
import rclpy
from rclpy.serialization import serialize_message
from rclpy.task import Future
from ros_harness import DomainLease
from sensor_msgs.msg import JointState

LOCALHOST = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


def joint_state(sec, nanosec, names=(), position=(), velocity=(), effort=(), frame_id=''):
    msg = JointState(name=list(names), position=list(position), velocity=list(velocity),
                     effort=list(effort))
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = frame_id
    return serialize_message(msg)


@pytest.mark.parametrize('fields', [
    {'names': ['joint5'], 'position': [0.25], 'velocity': [-1.5], 'effort': [3.0]},
    {'names': ['a', 'bc', 'def'], 'position': [1.0, 2.0, 3.0], 'velocity': [4.0, 5.0, 6.0],
     'effort': [7.0, 8.0, 9.0], 'frame_id': 'world'},
    {'names': ['j'], 'position': [0.5], 'frame_id': 'xy'},
    {},
])
def test_joint_state_fields_equal_the_deserialized_message(fields):
    raw = joint_state(12, 345_678_901, **fields)
    stamp, position, velocity, effort = cdr.joint_state_fields(raw)
    assert stamp == cdr.raw_stamp_ns(raw) == 12_345_678_901
    expected = [fields.get(name, [math.nan])[0] if fields.get(name) else math.nan
                for name in ('position', 'velocity', 'effort')]
    assert [position, velocity, effort] == pytest.approx(expected, nan_ok=True)


def test_stamp_of_a_big_endian_message():
    raw = b'\x00\x00\x00\x00' + struct.pack('>iI', 7, 9)
    assert cdr.raw_stamp_ns(raw) == 7_000_000_009
    assert cdr.raw_stamp_ns(b'\x00\x01\x00\x00' + struct.pack('<iI', 7, 9)) == 7_000_000_009


def test_rcl_environment_is_restored():
    os.environ.pop('HAPTIC_SETTLE_TEST_VARIABLE', None)
    with rcl_environment({'HAPTIC_SETTLE_TEST_VARIABLE': 'x', 'HOME': '/nowhere'}):
        assert os.environ['HAPTIC_SETTLE_TEST_VARIABLE'] == 'x'
    assert 'HAPTIC_SETTLE_TEST_VARIABLE' not in os.environ
    assert os.environ['HOME'] != '/nowhere'


@pytest.fixture
def domain_id():
    lease = DomainLease()
    yield lease.domain_id
    lease.release()


def node_with_timer(name, period, action):
    def factory():
        node = rclpy.create_node(name, start_parameter_services=False, enable_rosout=False)
        node.create_timer(period, lambda: action(node))
        return node
    return factory


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_spin_until_done_runs_exit_hooks_and_restores_signals(domain_id):
    handler = signal.getsignal(signal.SIGTERM)
    done = Future()
    closed = []
    with Runtime(['test'], domain_id=domain_id, environment=LOCALHOST) as runtime:
        node = runtime.add(node_with_timer('done_node', 0.05, lambda node: done.set_result(1)
                                           if not done.done() else None),
                           on_exit=lambda node: closed.append(rclpy.ok()))
        assert node.get_name() == 'done_node'
        assert signal.getsignal(signal.SIGTERM) is not handler
        ticks = []
        assert runtime.spin(done, tick=lambda: ticks.append(1)) == 0
    assert closed == [True]                      # the hook ran before the shutdown
    assert not rclpy.ok()
    assert signal.getsignal(signal.SIGTERM) is handler


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize('number', [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_ends_the_spin_without_an_exception(domain_id, number):
    def send(node):
        os.kill(os.getpid(), number)
    with Runtime(['test'], domain_id=domain_id, environment=LOCALHOST) as runtime:
        runtime.add(node_with_timer('signal_node', 0.05, send))
        assert runtime.spin(Future()) == INTERRUPTED    # a node with an end, not done
        assert runtime.stop_signals[0] == number
    with Runtime(['test'], domain_id=domain_id, environment=LOCALHOST) as runtime:
        runtime.add(node_with_timer('signal_node', 0.05, send))
        assert runtime.spin() == 0                      # a node without an end


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_run_reports_a_refusal_in_one_line(capfd, monkeypatch, domain_id):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

    def body(runtime):
        raise ValueError('joint_names has repeated names')
    assert run(body, ['prog'], prog='prog') == 2
    assert capfd.readouterr().err == 'prog: error: joint_names has repeated names\n'
    assert not rclpy.ok()
    assert run(lambda runtime: 7, ['prog', '--executor', 'single'], prog='prog') == 7
    with pytest.raises(SystemExit):
        run(lambda runtime: 0, ['prog', '--executor', 'none'], prog='prog')


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_an_out_of_range_start_up_parameter_is_one_sentence(capfd, monkeypatch, domain_id):
    from haptic_settle.nodes.joint_driver import main
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    assert main(['joint_driver', '--ros-args', '-p', 'inertia:=-1.0']) == 2
    assert capfd.readouterr().err.splitlines()[-1] == (
        'joint_driver: error: inertia must be from 1e-09 to 1e+06 (joint inertia I, kg m^2), '
        'not -1.0')
