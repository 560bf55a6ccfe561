"""The node runtime (haptic_settle.nodes.runtime) and the CDR reader (haptic_settle.nodes.cdr)."""

import math
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time

from haptic_settle.nodes import cdr
from haptic_settle.nodes.runtime import (
    INTERRUPTED,
    rcl_environment,
    run,
    Runtime,
    STACKS_SIGNAL,
    TEARDOWN_TIMEOUT_LINE,
    TEARDOWN_TIMEOUT_S,
)
import pytest
import rclpy
from rclpy.serialization import serialize_message
from rclpy.task import Future
from ros_harness import DomainLease, RosGraph, TeardownTimeout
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


# A process running one node in a Runtime until SIGINT; its node's destroy_node waits HANG s
# (a middleware that does not finish destroying it).
RUNTIME_SCRIPT = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from haptic_settle.nodes.runtime import Runtime
    HANG = float(sys.argv[1])

    class Stuck(Node):
        def destroy_node(self):
            time.sleep(HANG)
            super().destroy_node()

    with Runtime(['test']) as runtime:
        runtime.add(lambda: Stuck('stuck', start_parameter_services=False))
        print('spinning', flush=True)
        runtime.spin()
    print('done', flush=True)
""")


def start_runtime(domain_id, hang):
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id), **LOCALHOST}
    process = subprocess.Popen([sys.executable, '-c', RUNTIME_SCRIPT, str(hang)], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout.readline() == 'spinning\n'
    return process


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_teardown_that_does_not_finish_ends_with_the_stacks(domain_id):
    process = start_runtime(domain_id, hang=3600.0)
    try:
        process.send_signal(signal.SIGINT)
        start = time.monotonic()
        out, err = process.communicate(timeout=TEARDOWN_TIMEOUT_S + 20)
        took = time.monotonic() - start
    finally:
        process.kill()
    assert process.returncode == 1 and out == ''
    assert TEARDOWN_TIMEOUT_S - 0.5 < took < TEARDOWN_TIMEOUT_S + 15
    assert TEARDOWN_TIMEOUT_LINE in err.splitlines() and TEARDOWN_TIMEOUT_LINE == (
        f'Timeout (0:00:{TEARDOWN_TIMEOUT_S:02d})!')
    assert 'in destroy_node' in err and 'in __exit__' in err    # where it stopped


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_the_stacks_signal_prints_them_and_the_node_goes_on(domain_id):
    process = start_runtime(domain_id, hang=0.5)    # a slow teardown within the limit
    try:
        time.sleep(1.0)                             # in the spin by then
        process.send_signal(STACKS_SIGNAL)
        time.sleep(1.0)
        assert process.poll() is None
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == 0 and out == 'done\n'
    assert '(most recent call first)' in err and 'in spin' in err and 'Timeout' not in err


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_the_harness_takes_a_teardown_timeout_for_what_the_node_does(tmp_path):
    """No problem of the test, and stopped (0), but a warning with the node's stacks, once."""
    graph = RosGraph(tmp_path)
    process = graph.start(sys.executable, '-c', RUNTIME_SCRIPT, '3600', node=None)
    graph.spin_until(lambda: 'spinning' in process.stdout(), what='the node spinning')
    with pytest.warns(TeardownTimeout, match='teardown timed out') as warned:
        assert graph.stop(process) == 0 and graph.close() == []
    assert len(warned) == 1 and process.returncode == 1
    assert 'in destroy_node' in str(warned[0].message)
