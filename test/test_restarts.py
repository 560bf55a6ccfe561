"""Restarting any node of the loop: the loop resumes, or the driver brakes with a reason.

The pure rules first (``StateStream``, the driver clock's arming, the delay line's
restart), then each restart with real processes over DDS (docs/CONTRACT.md, Stamps).
"""

import json
import time

from haptic_settle.cli.bringup import loop_parameters, write_params_file
from haptic_settle.loop.delay_line import DelayLine, NEW, RESEND, RESTART, StateStream
from haptic_settle.loop.driver_clock import DriverClock, physical
from haptic_settle.loop.mock_joint import MockJoint
from haptic_settle.loop.wall import WallLaw
from haptic_settle.nodes.common import NS_PER_S, stamp_ns, STATUS_QOS
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_loop_nodes import excite, RECORD_QOS, statuses

MS = 1_000_000
PERIOD_NS = MS
LOOP = ('joint_driver', 'delay_injection', 'virtual_wall')


# -- the rules, without ROS ------------------------------------------------------------

def test_state_stream_tells_resends_and_restarts_apart():
    stream = StateStream()
    assert [stream.take(s) for s in (0, 1, 1, 2, 3, 3)] == [NEW, NEW, RESEND, NEW, NEW, RESEND]
    assert stream.take(0) == RESTART                    # a lockstep driver from 0 again
    assert stream.take(0) == RESEND and stream.take(1) == NEW
    assert stream.take(10**6) == NEW                    # no gap rule by default


def test_state_stream_with_a_gap_rule():
    stream = StateStream(gap_ns=100)
    assert [stream.take(s) for s in (0, 100, 201, 150)] == [NEW, NEW, RESTART, RESTART]


def test_a_new_session_restarts_once():
    stream = StateStream()
    assert not stream.new_session(7)                    # the running driver's
    stream.take(5)
    assert not stream.new_session(7)                    # seen again (latched history)
    assert stream.new_session(8)                        # a restarted (realtime) driver
    assert stream.take(5) == NEW                        # whatever its stamp
    # a lockstep restart seen in the stamps first is not restarted again by its event
    stream.take(9)
    assert stream.take(0) == RESTART
    assert not stream.new_session(9)
    assert stream.new_session(10)


def test_delay_line_restart_prefills_again():
    line = DelayLine(2, 5)
    assert [line.push(k) for k in range(4)] == [0, 0, 0, 1]
    line.restart()
    assert [line.push(k) for k in (100, 101, 102)] == [100, 100, 100]


def test_wall_restart_drops_the_damper_term_once():
    wall = WallLaw(0.0, 10.0, 0.0, 1e-3)
    wall.torque(0.5)
    assert wall.torque(0.4) == pytest.approx(1000.0)   # -B (0.4 - 0.5) / T
    wall.restart()
    assert wall.torque(0.0) == 0.0                      # no kick across the restart
    assert wall.torque(0.001) == pytest.approx(-10.0)


def joint():
    return MockJoint(0.19, period=1e-3)


def test_lockstep_timeout_armed_by_a_matched_wall_counts_from_the_arming():
    clock = DriverClock(joint(), PERIOD_NS, 1, command_timeout_s=0.5)
    clock.publish(0)
    clock.watchdog(10_000 * MS)
    assert not clock.joint.braked                       # nobody there: not armed
    clock.arm(10_000 * MS, grace_ns=5000 * MS)
    clock.watchdog(15_400 * MS)
    assert not clock.joint.braked                       # within grace + timeout
    clock.watchdog(15_600 * MS)
    assert clock.joint.braked and 'command_timeout 0.5 s' in clock.joint.why
    clock.arm(0)                                        # armed already: no change
    assert clock.armed_ns == 15_000 * MS


def test_realtime_brakes_when_armed_and_nothing_comes():
    clock = DriverClock(joint(), PERIOD_NS, 1, 'realtime', command_timeout_s=0.01)
    clock.arm(0)
    clock.realtime_torque(5 * MS)
    assert not clock.joint.braked
    clock.realtime_torque(20 * MS)
    assert clock.joint.braked and 'realtime' in clock.joint.why


def test_realtime_ignores_commands_of_a_previous_run():
    clock = DriverClock(joint(), PERIOD_NS, 1, 'realtime', t0_ns=10**12)
    clock.receive(50.0, clock.stamp_tick(10**12 - 5 * MS), 10**12)  # stamped before t0
    assert clock.newest is None
    assert clock.realtime_torque(10**12 + MS) == 0.0


def test_status_reports_no_subnormal_residue():
    assert physical(5e-324) == 0.0 and physical(-1e-310) == 0.0
    assert physical(1e-300) == 1e-300 and physical(-0.25) == -0.25
    clock = DriverClock(joint(), PERIOD_NS, 1)
    clock.joint.position, clock.joint.velocity = 5e-324, -2.87e-321
    status = clock.status('brake')
    assert status['position'] == 0.0 and status['velocity'] == 0.0


# -- real processes ----------------------------------------------------------------------

class Ticks:
    """The newest state stamp and the newest command stamp, in ticks (both topics)."""

    def __init__(self, graph):
        self.state = self.command = -1
        self.states = self.commands = 0
        self.went_back = 0  # states older than the one before (a new driver run)
        graph.probe.create_subscription(JointState, 'joint_states', self._state, RECORD_QOS)
        graph.probe.create_subscription(JointState, 'joint_command', self._command, RECORD_QOS)

    def _state(self, msg):
        tick = stamp_ns(msg.header.stamp) // PERIOD_NS
        self.went_back += tick < self.state
        self.state = tick
        self.states += 1

    def _command(self, msg):
        self.command = stamp_ns(msg.header.stamp) // PERIOD_NS
        self.commands += 1


def start(graph, params_file, name):
    return graph.start(name, params_file=params_file)


def resumes(graph, ticks, what, timeout=30.0, advance=200):
    """Wait until states advance by ``advance`` ticks and commands answer them."""
    states, commands = ticks.states, ticks.commands
    graph.spin_until(lambda: ticks.states >= states + advance
                     and ticks.commands >= commands + advance
                     and 0 <= ticks.state - ticks.command <= 5, timeout, what)


@pytest.fixture
def loop_file(tmp_path):
    parameters = loop_parameters('mock', {'joint_driver': {'command_timeout': 0.5}})
    return write_params_file(parameters, tmp_path / 'loop.yaml')


@pytest.mark.ros
@pytest.mark.timeout(150)
@pytest.mark.parametrize('restarted', LOOP)
def test_restarting_a_node_resumes_the_loop(ros_graph, loop_file, restarted):
    ticks = Ticks(ros_graph)
    status = ros_graph.subscribe('driver_status', String, STATUS_QOS)
    processes = {name: start(ros_graph, loop_file, name) for name in LOOP}
    resumes(ros_graph, ticks, 'the loop', advance=500)
    excite(ros_graph, 5.0)                              # a joint away from its start
    resumes(ros_graph, ticks, 'the excited loop', advance=500)
    before = ticks.state
    ros_graph.stop(processes[restarted])
    ros_graph.spin_for(1.0)
    began = time.monotonic()
    start(ros_graph, loop_file, restarted)
    if restarted == 'virtual_wall':
        excite(ros_graph, 5.0)
    resumes(ros_graph, ticks, f'the loop after restarting {restarted}', advance=500)
    took = time.monotonic() - began
    events = statuses(status)
    if restarted == 'joint_driver':
        # A new run from tick 0: the probe sees the stamps go back once, unless it matches
        # the new driver's publisher only after that run has passed the old one's last tick
        # (a lockstep loop runs thousands of ticks a second); the start events tell for sure.
        assert ticks.went_back <= 1
        sessions = {s['session'] for s in events if s['event'] == 'start'}
        assert len(sessions) == 2, events
    else:
        assert ticks.state > before
    # The driver that runs now braked only for the time its loop was down (longer than
    # command_timeout), with that reason; after a reset the loop runs unbraked.
    current = [s for s in events if s['session'] == events[-1]['session']]
    brakes = [s['why'] for s in current if s['event'] == 'brake']
    assert all('command_timeout 0.5 s' in why for why in brakes), brakes
    if restarted == 'joint_driver':
        assert not brakes
    if brakes:
        assert ros_graph.call(Trigger, 'joint_driver/reset_brake', Trigger.Request()).success
        ros_graph.spin_until(lambda: statuses(status)[-1]['event'] == 'reset', 10, 'the reset')
        resumes(ros_graph, ticks, 'the loop after the reset', advance=300)
        assert not statuses(status)[-1]['braked'], statuses(status)[-1]
    print(f'{restarted}: loop resumed {took:.1f} s after the restart began')


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_driver_restarted_without_a_delay_node_brakes_with_a_reason(ros_graph, loop_file):
    ticks = Ticks(ros_graph)
    status = ros_graph.subscribe('driver_status', String, STATUS_QOS)
    processes = {name: start(ros_graph, loop_file, name) for name in LOOP}
    resumes(ros_graph, ticks, 'the loop')
    for name in ('joint_driver', 'delay_injection'):
        ros_graph.stop(processes[name])
    start(ros_graph, loop_file, 'joint_driver')     # the wall is up, the delay node is not
    began = time.monotonic()
    ros_graph.spin_until(lambda: any(s['event'] == 'brake' for s in statuses(status)), 30,
                         'the brake')
    brake = next(s for s in statuses(status) if s['event'] == 'brake')
    assert 'command_timeout 0.5 s' in brake['why'] and brake['tick'] == 0
    assert time.monotonic() - began < 30
    assert json.loads(status[-1].data)['braked']


@pytest.mark.ros
@pytest.mark.serial
@pytest.mark.timeout(150)
def test_restarting_a_realtime_driver_resumes_the_loop(ros_graph, tmp_path):
    parameters = loop_parameters('mock', {'joint_driver': {
        'clock': 'realtime', 'intrinsic_delay_ticks': 2, 'command_timeout': 5.0}})
    params_file = write_params_file(parameters, tmp_path / 'loop.yaml')
    ticks = Ticks(ros_graph)
    status = ros_graph.subscribe('driver_status', String, STATUS_QOS)
    processes = {name: start(ros_graph, params_file, name) for name in LOOP}
    resumes(ros_graph, ticks, 'the loop', advance=300)
    ros_graph.stop(processes['joint_driver'])
    started = time.time_ns()
    start(ros_graph, params_file, 'joint_driver')
    resumes(ros_graph, ticks, 'the loop after the restart', advance=300)
    assert ticks.command * PERIOD_NS > started          # commands answer the new run
    sessions = [s['session'] for s in statuses(status) if s['event'] == 'start']
    assert len(set(sessions)) == 2
    assert not any(s['event'] == 'brake' for s in statuses(status)), statuses(status)
    assert ticks.state * PERIOD_NS / NS_PER_S > started / NS_PER_S
