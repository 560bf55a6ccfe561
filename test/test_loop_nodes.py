"""The closed loop over real DDS: joint_driver, delay_injection, virtual_wall as processes.

Lockstep runs are compared sample by sample with the theory engine's discrete step
response; the rest checks braking, resets, run-time delay changes, refused parameters
and the realtime clock's statistics.
"""

from collections import deque
import json
import math
from pathlib import Path
import struct
import sys

from haptic_settle.cli.bringup import (
    loop_commands,
    loop_parameters,
    parse_overrides,
    write_params_file,
)
from haptic_settle.loop.delay_line import DelayLine
from haptic_settle.loop.driver_clock import TickStatistics
from haptic_settle.loop.mock_joint import MockJoint
from haptic_settle.loop.wall import WallLaw, WallLimits
from haptic_settle.nodes import cdr
from haptic_settle.nodes.common import NS_PER_S, stamp_ns, STATS_QOS, STATUS_QOS
from haptic_settle.theory.response import discrete_step_response
from haptic_settle.theory.stability import is_stable
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from std_srvs.srv import Trigger

INERTIA = 0.19
PERIOD = 1e-3
TAU0 = 15.0
LAUNCH_DIR = Path(__file__).resolve().parent.parent / 'launch'
RECORD_QOS = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


def start_loop(graph, tmp_path, layout='processes', **overrides):
    """Start the loop with config/mock.yaml plus ``{node: {param: value}}`` overrides."""
    parameters = loop_parameters('mock', overrides)
    params_file = write_params_file(parameters, tmp_path / 'loop.yaml')
    if layout == 'single':
        graph.start(sys.executable, '-m', 'haptic_settle.cli.bringup', params_file=params_file,
                    node='joint_driver')
        names = ('joint_driver', 'delay_injection', 'virtual_wall')
    else:
        names = [graph.start(name, params_file=params_file) and name
                 for name in ('joint_driver', 'delay_injection', 'virtual_wall')]
    for name in names:
        graph.wait_for_spinning(name)
    return parameters


EFFORT = struct.Struct('<d')


class Messages(dict):
    """Serialized JointStates by tick, deserialized (once) when looked up."""

    def __getitem__(self, tick):
        value = super().__getitem__(tick)
        if isinstance(value, bytes):
            value = deserialize_message(value, JointState)
            self[tick] = value
        return value


class Recorder:
    """Every JointState of a topic by tick (the last one of a tick wins), kept cheaply.

    The subscription is raw (no deserialization while recording, so the probe keeps up
    with a lockstep loop faster than real time); the stamp (:mod:`haptic_settle.nodes.cdr`)
    and ``effort[index]`` (in the last field) are read from the little-endian CDR bytes.
    """

    def __init__(self, graph, topic, joints=1, index=0):
        self._effort_at = -8 * (joints - index)  # effort[index] of `joints` (the last field)
        self.by_tick = Messages()
        self.first = None
        self.last = -1
        self.first_nonzero_effort = None
        self.last_jump = None  # tick of the last effort change by more than 1 Nm
        self._effort = 0.0
        graph.probe.create_subscription(JointState, topic, self._take, RECORD_QOS, raw=True)

    def _take(self, raw):
        assert raw[1] == 1, 'expected little-endian CDR'
        tick = round(cdr.raw_stamp_ns(raw) / (PERIOD * NS_PER_S))
        if self.first is None:
            self.first = tick
        self.by_tick[tick] = raw
        self.last = max(self.last, tick)
        effort, = EFFORT.unpack_from(raw, len(raw) + self._effort_at)
        if self.first_nonzero_effort is None and effort != 0.0:
            self.first_nonzero_effort = tick
        if abs(effort - self._effort) > 1.0:
            self.last_jump = tick
        self._effort = effort

    def latest(self):
        return self.by_tick[self.last]


def excite(graph, torque=TAU0):
    """Publish an excitation torque (one publisher per graph, matched before the first)."""
    if not hasattr(graph, 'excitation'):
        graph.excitation = graph.publisher('excitation', Float64, 10)
        graph.spin_until(lambda: graph.excitation.get_subscription_count() > 0, 20, 'the wall')
    graph.excitation.publish(Float64(data=torque))


def statuses(messages):
    return [json.loads(m.data) for m in messages]


#: The excitation sent once is kept: a free-running lockstep loop on a loaded machine (load
#: 20) took more than the default 2 s excitation_timeout for a 400-tick response, and the
#: wall zeroed the step mid-response.
UNTIMED = {'excitation_timeout': 0.0}


def wait_recording(graph, *recorders, ticks=100):
    """Wait until every recorder has been receiving for ``ticks`` ticks (it is matched)."""
    graph.spin_until(lambda: all(r.first is not None and r.last - r.first >= ticks
                                 for r in recorders), 25, 'the recording')


def wait_ticks(graph, recorder, ticks, timeout=25):
    target = recorder.last + ticks
    graph.spin_until(lambda: recorder.last >= target, timeout, f'{ticks} more ticks')


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize('stiffness, damping, intrinsic, added, layout', [
    (20000.0, 50.0, 0, 0, 'processes'),   # d = 0
    (2000.0, 20.0, 2, 0, 'processes'),    # d = 2: the LWR's own delay
    (1000.0, 12.0, 2, 3, 'processes'),    # d = 5: intrinsic 2 + injected 3
    (2000.0, 20.0, 1, 1, 'single'),       # d = 2, all three nodes in one process
])
def test_lockstep_response_equals_theory(ros_graph, tmp_path, stiffness, damping, intrinsic,
                                         added, layout):
    d = intrinsic + added
    alpha, beta = stiffness * PERIOD ** 2 / INERTIA, damping * PERIOD / INERTIA
    assert is_stable(alpha, beta, d)
    states = Recorder(ros_graph, 'joint_states')
    commands = Recorder(ros_graph, 'joint_command')
    start_loop(ros_graph, tmp_path, layout,
               joint_driver={'intrinsic_delay_ticks': intrinsic},
               delay_injection={'delay_ticks': added},
               virtual_wall={'stiffness': stiffness, 'damping': damping, **UNTIMED})
    wait_recording(ros_graph, states, commands)
    excite(ros_graph)
    n = 400
    ros_graph.spin_until(lambda: commands.first_nonzero_effort is not None, 20, 'the onset')
    n0 = commands.first_nonzero_effort + d  # docs/CONTRACT.md, Stamps: n0 = s_e + d
    ros_graph.spin_until(lambda: states.last >= n0 + n, 25, 'the step response')
    theta = states.by_tick
    missing = [k for k in range(n0 - d - 1, n0 + n) if k not in theta]
    assert not missing, f'the recording lost ticks {missing[:5]}...'
    assert all(theta[k].position[0] == 0.0 for k in range(n0 - d - 1, n0 + 1))  # at rest
    measured = np.array([theta[k].position[0] for k in range(n0, n0 + n)])
    expected = discrete_step_response(alpha, beta, d, n) * TAU0 * PERIOD ** 2 / INERTIA
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(measured, expected, rtol=1e-9, atol=1e-9 * scale)
    # bit for bit: the same as the loop's logic run without ROS
    replay = replay_loop(stiffness, damping, intrinsic, added, commands.first_nonzero_effort,
                         n0 + n)
    assert measured.tolist() == replay[n0:]


def replay_loop(stiffness, damping, intrinsic, added, excited_stamp, ticks):
    """Positions theta_0.. of the lockstep loop computed by its pure modules (no ROS)."""
    mock = loop_parameters('mock')
    joint = MockJoint(INERTIA, period=PERIOD)
    limits = WallLimits(**{k: mock['virtual_wall'][k]
                           for k in ('stiffness_limit', 'damping_limit', 'torque_limit')})
    wall = WallLaw(stiffness, damping, 0.0, PERIOD, limits)
    line = DelayLine(added, added)
    fifo = deque([0.0] * intrinsic)
    positions = []
    for tick in range(ticks):
        positions.append(joint.position)
        stamp, theta = line.push((tick, joint.position))
        wall.excitation = TAU0 if stamp >= excited_stamp else 0.0
        fifo.append(wall.torque(theta))
        joint.step(joint.check_torque(fifo.popleft()))
    return positions


ROBOT_JOINTS = ['shoulder', 'joint5', 'wrist']
COMMANDS_TOPIC = '/effort_controller/commands'


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_ros2_control_style_loop_reproduces_the_single_joint_response(ros_graph, tmp_path):
    """Multi-joint states, Float64MultiArray commands on a controller topic: same response."""
    stiffness, damping, intrinsic, added = 2000.0, 20.0, 1, 1
    d = intrinsic + added
    states = Recorder(ros_graph, 'joint_states', joints=3, index=1)
    commands = ros_graph.subscribe(COMMANDS_TOPIC, Float64MultiArray, RECORD_QOS)
    parameters = loop_parameters('mock', {
        'joint_driver': {'intrinsic_delay_ticks': intrinsic, 'joint_names': ROBOT_JOINTS,
                         'active_joint': 'joint5', 'command_interface': 'float64_multi_array'},
        'delay_injection': {'delay_ticks': added},
        'virtual_wall': {'stiffness': stiffness, 'damping': damping, 'joint_name': 'joint5',
                         'command_interface': 'float64_multi_array',
                         'command_joints': ROBOT_JOINTS, 'hold_efforts': [1.5, 0.0, -2.0],
                         **UNTIMED}})
    params_file = write_params_file(parameters, tmp_path / 'loop.yaml')
    remap = {'joint_command': COMMANDS_TOPIC}
    for name in ('joint_driver', 'delay_injection', 'virtual_wall'):
        ros_graph.start(name, params_file=params_file, remap=remap)
    wait_recording(ros_graph, states)
    excite(ros_graph)
    n = 400
    ros_graph.spin_until(lambda: states.first_nonzero_effort is not None, 20, 'the onset')
    n0 = states.first_nonzero_effort  # the first tick the excitation acts at the plant
    ros_graph.spin_until(lambda: states.last >= n0 + n, 25, 'the step response')
    theta = states.by_tick
    assert all(k in theta for k in range(n0 - d - 1, n0 + n)), 'the recording lost ticks'
    assert theta[n0].name == ROBOT_JOINTS
    others = [theta[k] for k in range(n0, n0 + n, 50)]
    assert all(m.position[0] == m.position[2] == 0.0 == m.effort[0] == m.effort[2]
               for m in others)  # the other joints are held still
    measured = [theta[k].position[1] for k in range(n0, n0 + n)]
    alpha, beta = stiffness * PERIOD ** 2 / INERTIA, damping * PERIOD / INERTIA
    expected = discrete_step_response(alpha, beta, d, n) * TAU0 * PERIOD ** 2 / INERTIA
    np.testing.assert_allclose(measured, expected, rtol=1e-9,
                               atol=1e-9 * np.max(np.abs(expected)))
    # exactly the single-joint loop (which test_lockstep_response_equals_theory shows is
    # bit for bit this replay)
    np.testing.assert_allclose(measured, replay_loop(stiffness, damping, intrinsic, added,
                                                     n0 - d, n0 + n)[n0:], rtol=0, atol=1e-12)
    sample = commands[-1].data
    assert len(sample) == 3 and sample[0] == 1.5 and sample[2] == -2.0  # held efforts


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_wall_refuses_a_joint_name_missing_from_the_states(ros_graph, tmp_path):
    commands = ros_graph.subscribe('joint_command', JointState, RECORD_QOS)
    states = Recorder(ros_graph, 'joint_states', joints=3)
    parameters = loop_parameters('mock', {
        'joint_driver': {'joint_names': ROBOT_JOINTS},
        'virtual_wall': {'joint_name': 'elbow'}})
    params_file = write_params_file(parameters, tmp_path / 'loop.yaml')
    for name in ('joint_driver', 'delay_injection'):
        ros_graph.start(name, params_file=params_file)
    wall = ros_graph.start('virtual_wall', params_file=params_file)
    ros_graph.spin_until(lambda: "joint_name 'elbow' is not in the joint states" in
                         wall.output(), 20, 'the refusal')
    ros_graph.spin_for(1.0)
    assert not commands, 'the wall published a command for a joint it does not have'
    assert states.last == 0  # the lockstep driver still waits for the answer to state 0
    assert wall.output().count('is not in the joint states') == 1  # said once, not per tick


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_unstable_pair_brakes_with_reason_and_reset_recovers(ros_graph, tmp_path):
    alpha = 30000.0 * PERIOD ** 2 / INERTIA
    assert not is_stable(alpha, 0.0, 2)
    status = ros_graph.subscribe('driver_status', String, STATUS_QOS)
    states = Recorder(ros_graph, 'joint_states')
    start_loop(ros_graph, tmp_path, joint_driver={'intrinsic_delay_ticks': 2},
               virtual_wall={'stiffness': 30000.0, 'damping': 0.0, 'torque_limit': 1.0e4})
    wait_ticks(ros_graph, states, 50)
    excite(ros_graph)
    ros_graph.spin_until(lambda: any(s['event'] == 'brake' for s in statuses(status)), 25,
                         'the brake')
    brake = next(s for s in statuses(status) if s['event'] == 'brake')
    assert brake['braked'] and 'exceeds' in brake['why'] and '_limit' in brake['why']
    wait_ticks(ros_graph, states, 60)  # braked: the loop goes on, the joint holds still
    held = [states.by_tick[k] for k in range(states.last - 50, states.last + 1)]
    assert all(m.position[0] == held[0].position[0] and m.velocity[0] == 0.0 for m in held)
    assert all(m.effort[0] == 0.0 for m in held)

    results = ros_graph.set_parameters('virtual_wall', {'stiffness': 2000.0, 'damping': 20.0})
    assert all(r.successful for r in results)
    excite(ros_graph, 0.0)
    results = ros_graph.set_parameters('joint_driver', {'brake_reset': True})
    assert results[0].successful
    ros_graph.spin_until(lambda: any(s['event'] == 'reset' for s in statuses(status)), 10,
                         'the reset')
    assert ros_graph.get_parameters('joint_driver', ['brake_reset']) == {'brake_reset': False}
    wait_ticks(ros_graph, states, 400)
    assert not statuses(status)[-1]['braked'], [(s['event'], s['why']) for s in statuses(status)]
    assert abs(states.latest().position[0]) < 1e-6  # back at rest at the wall (setpoint 0)


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_loop_delay_from_stamps_follows_delay_ticks(ros_graph, tmp_path):
    states = Recorder(ros_graph, 'joint_states')
    commands = Recorder(ros_graph, 'joint_command')
    stats = ros_graph.subscribe('tick_stats', String, STATS_QOS)
    start_loop(ros_graph, tmp_path,
               joint_driver={'intrinsic_delay_ticks': 2, 'stats_interval': 0.2},
               delay_injection={'delay_ticks': 1})
    wait_recording(ros_graph, states, commands)
    for added, torque in ((1, TAU0), (4, -TAU0), (0, TAU0)):
        if added != 1:
            assert ros_graph.set_parameters('delay_injection',
                                            {'delay_ticks': added})[0].successful
        wait_ticks(ros_graph, states, 50)  # past the transition
        mark = commands.last
        excite(ros_graph, torque)
        ros_graph.spin_until(lambda mark=mark: (commands.last_jump or -1) > mark, 20,
                             'the excitation')
        wait_ticks(ros_graph, states, 250)
        d = 2 + added
        theta, answer = states.by_tick, commands.by_tick
        window = range(states.last - 150, states.last - 10)
        ticks = [j for j in window if j in theta and j - d in answer]
        assert len(ticks) > 100
        # effort at tick j is the torque applied over [j, j+1): the command stamped j - d
        assert all(theta[j].effort[0] == answer[j - d].effort[0] for j in ticks)
        assert len({theta[j].effort[0] for j in ticks}) > 50  # a transient, not a constant
        count = len(stats)
        ros_graph.spin_until(lambda count=count: len(stats) > count + 1, 10, 'a tick report')
        assert json.loads(stats[-1].data)['loop_delay_ticks'] == d


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_lockstep_clock_is_each_states_sim_time_from_when_it_is_read(ros_graph, tmp_path):
    # docs/CONTRACT.md, Topics: clock is the sim time j T of the state just published; a
    # reader joining late gets the latched time of the state in hand, then every tick.
    states = Recorder(ros_graph, 'joint_states')
    start_loop(ros_graph, tmp_path, 'single')
    ros_graph.spin_until(lambda: states.last >= 2000, 30, '2000 ticks')
    joined = states.last
    clocks = ros_graph.subscribe('clock', Clock, QoSProfile(
        depth=100000, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    ros_graph.spin_until(lambda: len(clocks) >= 500, 30, '500 clock messages')
    tick_ns = round(PERIOD * NS_PER_S)
    ticks = [stamp_ns(message.clock) // tick_ns for message in clocks]
    assert all(stamp_ns(message.clock) % tick_ns == 0 for message in clocks)
    assert ticks[0] >= joined, (ticks[0], joined)             # now, not the first tick's
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))   # every tick, once
    ros_graph.spin_until(lambda: states.last >= ticks[-1], 10, 'the states of those ticks')
    assert set(ticks) <= set(states.by_tick)                  # each a state's stamp


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_refused_parameters_keep_old_values(ros_graph, tmp_path):
    start_loop(ros_graph, tmp_path, virtual_wall={'stiffness': 500.0, 'damping': 5.0})
    refusals = [
        ('virtual_wall', {'stiffness': math.nan}, 'out of range'),
        ('virtual_wall', {'damping': -1.0}, 'out of range'),
        ('virtual_wall', {'stiffness': 'stiff'}, 'Wrong parameter type'),
        ('virtual_wall', {'stiffness': 2.0e5}, 'out of range'),
        ('virtual_wall', {'setpoint': math.inf}, 'finite'),
        ('virtual_wall', {'period': 0.002}, 'read-only'),
        ('delay_injection', {'delay_ticks': 21}, 'out of range'),
        ('delay_injection', {'delay_ticks': -1}, 'out of range'),
        ('joint_driver', {'inertia': 1.0}, 'read-only'),
        ('joint_driver', {'velocity_limit': math.nan}, 'out of range'),
        ('joint_driver', {'command_timeout': -1.0}, 'out of range'),
    ]
    for node, values, words in refusals:
        result = ros_graph.set_parameters(node, values)[0]
        assert not result.successful, (node, values)
        assert words in result.reason, (node, values, result.reason)
    assert ros_graph.get_parameters('virtual_wall', ['stiffness', 'damping', 'setpoint']) == {
        'stiffness': 500.0, 'damping': 5.0, 'setpoint': 0.0}
    assert ros_graph.get_parameters('delay_injection', ['delay_ticks']) == {'delay_ticks': 0}
    assert ros_graph.get_parameters('joint_driver', ['inertia', 'velocity_limit']) == {
        'inertia': 0.19, 'velocity_limit': 10.0}
    # an integer for a double is taken as the double; a valid change goes through
    assert ros_graph.set_parameters('virtual_wall', {'stiffness': 700})[0].successful
    assert ros_graph.get_parameters('virtual_wall', ['stiffness']) == {'stiffness': 700.0}


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_killing_the_wall_brakes_on_command_timeout(ros_graph, tmp_path):
    status = ros_graph.subscribe('driver_status', String, STATUS_QOS)
    states = Recorder(ros_graph, 'joint_states')
    parameters = loop_parameters('mock', {'joint_driver': {'command_timeout': 0.3}})
    params_file = write_params_file(parameters, tmp_path / 'loop.yaml')
    for name in ('joint_driver', 'delay_injection'):
        ros_graph.start(name, params_file=params_file)
    wall = ros_graph.start('virtual_wall', params_file=params_file)
    wait_ticks(ros_graph, states, 100)
    ros_graph.stop(wall)
    ros_graph.spin_until(lambda: any(s['event'] == 'brake' for s in statuses(status)), 10,
                         'the brake')
    brake = next(s for s in statuses(status) if s['event'] == 'brake')
    assert 'command_timeout 0.3 s' in brake['why']

    response = ros_graph.call(Trigger, 'joint_driver/reset_brake', Trigger.Request(),
                              idempotent=False)
    assert response.success and 'brake released' in response.message
    # still no wall: the re-armed timeout brakes again; a new wall resumes the loop
    ros_graph.spin_until(lambda: sum(s['event'] == 'brake' for s in statuses(status)) == 2,
                         10, 'the second brake')
    ros_graph.start('virtual_wall', params_file=params_file)
    ros_graph.wait_for_spinning('virtual_wall')
    wait_ticks(ros_graph, states, 100)  # the new wall answers: the loop runs on, braked
    response = ros_graph.call(Trigger, 'joint_driver/reset_brake', Trigger.Request(),
                              idempotent=False)
    assert response.success
    ros_graph.spin_until(lambda: sum(s['event'] == 'reset' for s in statuses(status)) == 2,
                         10, 'the second reset')
    wait_ticks(ros_graph, states, 100)
    assert not statuses(status)[-1]['braked'], [(s['event'], s['why']) for s in statuses(status)]


@pytest.mark.ros
@pytest.mark.serial
@pytest.mark.timeout(60)
def test_realtime_runs_and_reports_tick_statistics(ros_graph, tmp_path):
    stats = ros_graph.subscribe('tick_stats', String, STATS_QOS)
    states = Recorder(ros_graph, 'joint_states')
    start_loop(ros_graph, tmp_path, joint_driver={
        'clock': 'realtime', 'intrinsic_delay_ticks': 2, 'stats_interval': 0.5,
        'command_timeout': 5.0})
    ros_graph.spin_until(lambda: any('latency_ms' in json.loads(m.data) for m in stats[1:]),
                         20, 'a realtime tick report')
    report = json.loads(stats[-1].data)
    assert report['clock'] == 'realtime' and report['ticks'] > 0 and report['rate_hz'] > 0
    assert 0.0 <= report['within_one_tick'] <= 1.0
    assert report['late_ticks'] >= 0 and report['commands'] > 0
    latency = report['latency_ms']
    assert 0.0 < latency['p50'] <= latency['p99'] <= latency['max']
    # realtime stamps are start time + j * period: one period per tick
    ticks = np.array(sorted(states.by_tick)[-20:])
    stamps = np.array([stamp_ns(states.by_tick[tick].header.stamp) for tick in ticks])
    assert np.all(np.diff(stamps) == np.diff(ticks) * round(PERIOD * NS_PER_S))


def test_loop_parameters_merge_overrides_and_ignore_other_sections(tmp_path):
    config = tmp_path / 'setup.yaml'
    config.write_text('joint_driver:\n  ros__parameters:\n    inertia: 0.5\n'
                      'experiment:\n  ros__parameters:\n    tau0: 15.0\n')
    parameters = loop_parameters(config, {'virtual_wall': {'stiffness': 10.0}})
    assert parameters == {'joint_driver': {'inertia': 0.5}, 'delay_injection': {},
                          'virtual_wall': {'stiffness': 10.0}}
    written = write_params_file(parameters, tmp_path / 'out.yaml')
    assert loop_parameters(written) == parameters
    assert loop_parameters('lwr_joint5')['joint_driver']['intrinsic_delay_ticks'] == 2
    assert loop_parameters(None)['joint_driver']['clock'] == 'lockstep'  # mock.yaml


@pytest.mark.parametrize('config, overrides, words', [
    ('no_such_setup.yaml', None, 'not found'),
    ('mock', {'joint_drivr': {'x': 1}}, 'unknown loop node'),
])
def test_bad_configs_are_refused(config, overrides, words):
    with pytest.raises((ValueError, FileNotFoundError), match=words):
        loop_parameters(config, overrides)


def test_overrides_and_commands():
    assert parse_overrides(['virtual_wall.stiffness=500.0', 'joint_driver.clock=realtime']) == {
        'virtual_wall': {'stiffness': 500.0}, 'joint_driver': {'clock': 'realtime'}}
    with pytest.raises(ValueError, match='NODE.PARAM=VALUE'):
        parse_overrides(['stiffness=5'])
    processes = loop_commands('/p.yaml', 'processes', 'single')
    assert [name for name, _ in processes] == ['joint_driver', 'delay_injection',
                                               'virtual_wall']
    assert all(argv[-3:] == ['--ros-args', '--params-file', '/p.yaml'] and 'single' in argv
               for _, argv in processes)
    (name, argv), = loop_commands('/p.yaml', 'single')
    assert name == 'joint_driver' and argv[1:3] == ['-m', 'haptic_settle.cli.bringup']
    with pytest.raises(ValueError, match='layout'):
        loop_commands('/p.yaml', 'threads')


@pytest.mark.parametrize('path', sorted(LAUNCH_DIR.glob('*.launch.py')), ids=lambda p: p.name)
def test_launch_files_compile(path):
    compile(path.read_text(), str(path), 'exec')
    assert 'def generate_launch_description' in path.read_text()


#: Start a command with SIGINT ignored, as a script's background job starts (``cmd &``).
SIGINT_IGNORED = ('-c', 'import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); '
                  'os.execvp(sys.argv[1], sys.argv[1:])')


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize(('layout', 'background'), [('processes', False), ('single', False),
                                                    ('processes', True)])
def test_bringup_command_stops_every_node_on_ctrl_c(ros_graph, layout, background):
    command = ('haptic-settle', 'bringup', '--config', 'mock', '--layout', layout, '--set',
               'virtual_wall.stiffness=800.0')
    if background:   # Ctrl-C (SIGINT) stops it all the same, as it stops a node
        command = (sys.executable, *SIGINT_IGNORED, Path(sys.executable).with_name(command[0]),
                   *command[1:])
    bringup = ros_graph.start(*command, node='joint_driver')
    for name in ('joint_driver', 'delay_injection', 'virtual_wall'):
        ros_graph.wait_for_spinning(name)
    assert ros_graph.get_parameters('virtual_wall', ['stiffness']) == {'stiffness': 800.0}
    assert ros_graph.stop(bringup) == 0  # the harness also checks no node outlived it
    assert 'Traceback' not in bringup.output()


def test_tick_statistics_report():
    stats = TickStatistics(max_latency_s=0.1)
    for latency_us in range(1, 101):  # 10 us .. 1 ms
        stats.latency(latency_us * 10_000)
    stats.latency(5 * NS_PER_S)  # beyond the histogram: counted in the last bin
    for delay in (3, 3, 3, 4):
        stats.delay(delay)
    stats.ticks = stats.answered_ticks = 200
    stats.in_sequence_ticks = 199
    report = stats.report()
    assert report['commands'] == 101 and report['loop_delay_ticks'] == 4
    assert report['loop_delay_histogram'] == {3: 3, 4: 1}
    assert report['latency_ms']['p50'] == pytest.approx(0.51, abs=0.011)
    assert report['latency_ms']['max'] >= 100.0
    assert report['within_one_tick'] == 0.995 and report['late_ticks'] == 1


LIVE_PARAMETERS = {
    'joint_driver': {'position_limit', 'velocity_limit', 'torque_limit', 'command_timeout',
                     'brake_reset'},
    'delay_injection': {'delay_ticks'},
    'virtual_wall': {'stiffness', 'damping', 'setpoint'},
    'analysis': set(),
}


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_only_live_parameters_are_writable(ros_graph, tmp_path):
    """The parameter rule: live parameters are writable, every other one is read-only."""
    from rcl_interfaces.srv import DescribeParameters, ListParameters

    start_loop(ros_graph, tmp_path)
    ros_graph.start('analysis')
    for node, live in LIVE_PARAMETERS.items():
        names = ros_graph.call(ListParameters, f'{node}/list_parameters',
                               ListParameters.Request()).result.names
        names = [name for name in names if name != 'use_sim_time']  # rclpy's own
        descriptors = ros_graph.call(DescribeParameters, f'{node}/describe_parameters',
                                     DescribeParameters.Request(names=names)).descriptors
        writable = {d.name for d in descriptors if not d.read_only}
        assert writable == live, node
        assert len(names) > len(live), node
