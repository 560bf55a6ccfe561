"""The guarded loop over real DDS: refusals, start order, restarts, a foreign participant.

docs/CONTRACT.md, Parameters (Guard) and Services.  The wall and the delay node as
separate processes learn each other's parameters in either start order and across a
restart of either; gains outside the guard refuse the start; in the robot layout
(``joint_driver`` + ``controller``) a second process on the domain, with its own node
name and namespace, tries to change the gains and the delay while an experiment runs and
while the loop is idle: every change outside the stable region is refused and logged with
its node name, the one inside is accepted and the experiment repeats the attempt it
disturbed, and every command of the run is the wall's law with gains the theory calls
stable at the delay in force.
"""

from pathlib import Path
import re
import sys

from haptic_settle.bag import writer
from haptic_settle.cli.bringup import loop_parameters, write_params_file
from haptic_settle.nodes import cdr, controller, virtual_wall
from haptic_settle.nodes.callers import LOOKUP_S
import pytest
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import qos_profile_parameter_events
from ros_harness import DomainLease
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from test_controller import start_robot
from test_experiment_node import assert_trials_match_theory, start_experiment
from test_guard import pole_radius
from test_loop_nodes import RECORD_QOS

INTRINSIC, PERIOD, TAU0 = 2, 1e-3, 15.0
GUARD = {'guard': 'stable', 'guard_margin': 0.1, 'inertia': 0.19, 'plant_damping': 0.0,
         'intrinsic_delay_ticks': INTRINSIC}
FOREIGN = Path(__file__).with_name('foreign_node.py')
MEDDLER = '/intruder/meddler'


class Commands:
    """The stamps (ticks) of the wall's commands, as they arrive."""

    def __init__(self, graph):
        self.ticks = []
        graph.probe.create_subscription(JointState, 'joint_command', self._take, RECORD_QOS,
                                        raw=True)

    def _take(self, raw):
        self.ticks.append(round(cdr.raw_stamp_ns(raw) / (PERIOD * 1e9)))

    def arrive(self, graph, count=50, timeout=30.0, what='commands'):
        """Wait until ``count`` more commands came."""
        start = len(self.ticks)
        graph.spin_until(lambda: len(self.ticks) >= start + count, timeout, what)


class ParameterHistory:
    """Every value the loop nodes' parameters had, in the order their events came."""

    def __init__(self, graph):
        self.events = []
        graph.probe.create_subscription(ParameterEvent, '/parameter_events', self.events.append,
                                        qos_profile_parameter_events)

    def states(self, node, names):
        """Return each state of ``names`` of ``node`` (a tuple) as its events made it."""
        values, states = {}, []
        for event in self.events:
            if event.node != node:
                continue
            for parameter in (*event.new_parameters, *event.changed_parameters):
                if parameter.name in names:
                    values[parameter.name] = parameter_value_to_python(parameter.value)
            if len(values) == len(names):
                states.append(tuple(values[name] for name in names))
        return states


def params_file(tmp_path, name='loop.yaml', **overrides):
    return write_params_file(loop_parameters('mock', overrides), tmp_path / name)


def guarded(**wall):
    return {'virtual_wall': {**GUARD, 'stiffness': 2000.0, 'damping': 20.0, **wall}}


def refused(results):
    (result,) = results
    assert not result.successful
    return result.reason


def refusal(graph, node, values, undo):
    """Return the reason once ``node`` refuses ``values``.

    A node that does not know the other yet (just started, or the other just restarted)
    refuses nothing: an acceptance is undone with ``undo`` and the change asked again.
    """
    def refused_now():
        (result,) = graph.set_parameters(node, values)
        if result.successful:
            graph.set_parameters(node, undo)
            return ''
        return result.reason
    return graph.spin_until(refused_now, 20, f'{node} to refuse {values}')


@pytest.mark.ros
@pytest.mark.timeout(300)
def test_separate_processes_in_any_start_order_and_across_restarts(quiet_ros_graph, tmp_path):
    ros_graph = quiet_ros_graph
    loop = params_file(tmp_path, **guarded())
    commands = Commands(ros_graph)
    ros_graph.start('joint_driver', params_file=loop)
    wall = ros_graph.start('virtual_wall', params_file=loop)
    ros_graph.spin_for(1.0)                    # no delay node yet: the delay is not known
    assert not commands.ticks
    assert 'the loop delay is not known yet (no delay_ticks from /delay_injection)' in (
        wall.output())
    delay = ros_graph.start('delay_injection', params_file=loop)
    commands.arrive(ros_graph, what='commands once the wall knows the delay')

    # Each checks against what it learned of the other.
    reason = refused(ros_graph.set_parameters('virtual_wall', {'stiffness': 50000.0}))
    assert reason.startswith('guard stable: K 50000 Nm/rad, B 20 Nms/rad at d = 2 ticks')
    reason = refusal(ros_graph, 'delay_injection', {'delay_ticks': 6}, {'delay_ticks': 0})
    assert 'K 2000 Nm/rad, B 20 Nms/rad at d = 8 ticks (intrinsic 2 + delay_ticks 6)' in reason
    assert pole_radius(2000.0, 20.0, 8) > 1.0
    assert ros_graph.set_parameters('virtual_wall', {'stiffness': 500.0})[0].successful
    ros_graph.spin_until(lambda: 'K 500 Nm/rad' in refused(ros_graph.set_parameters(
        'delay_injection', {'delay_ticks': 14})), 10, 'the delay node to hear K 500')
    assert ros_graph.set_parameters('delay_injection', {'delay_ticks': 6})[0].successful
    ros_graph.spin_until(lambda: 'delay_ticks 6 of /delay_injection: d = 8 ticks' in
                         wall.output(), 10, 'the wall to hear delay_ticks 6')
    assert 'd = 8 ticks' in refused(ros_graph.set_parameters('virtual_wall',
                                                             {'stiffness': 2000.0}))
    assert ros_graph.get_parameters('virtual_wall', ['stiffness']) == {'stiffness': 500.0}
    assert ros_graph.get_parameters('delay_injection', ['delay_ticks']) == {'delay_ticks': 6}
    assert f'refused a change of stiffness from {ros_graph.probe.get_fully_qualified_name()}' \
        in wall.output()

    # A delay node restarted with a delay its wall's gains do not allow: no command.
    assert pole_radius(500.0, 20.0, INTRINSIC + 14) > 1.0 > pole_radius(500.0, 20.0, 8)
    mark = len(wall.output())

    def since():
        return wall.output()[mark:]

    ros_graph.stop(delay)
    disagreeing = params_file(tmp_path, 'delay14.yaml', delay_injection={'delay_ticks': 14})
    delay = ros_graph.start('delay_injection', params_file=disagreeing)
    ros_graph.spin_until(lambda: 'K 500 Nm/rad, B 20 Nms/rad at d = 16 ticks' in since()
                         and 'no command until the loop is inside again' in since(), 20,
                         'the wall to stop answering')
    # Back to an allowed delay: the wall answers again.
    ros_graph.spin_until(lambda: ros_graph.set_parameters(
        'delay_injection', {'delay_ticks': 6})[0].successful, 20, 'delay_ticks 6 accepted')
    ros_graph.spin_until(lambda: 'inside: commands published' in since(), 20,
                         'the wall to answer again')

    # A wall restarted with gains outside at the delay in force: no command; the delay
    # node learns its gains again and refuses what they do not allow.
    ros_graph.stop(wall)
    wall = ros_graph.start('virtual_wall', params_file=loop)        # K 2000 again
    ros_graph.spin_until(lambda: 'K 2000 Nm/rad, B 20 Nms/rad at d = 8 ticks' in wall.output()
                         and 'no command until the loop is inside again' in wall.output(),
                         20, 'the restarted wall to find the loop outside')
    ros_graph.spin_until(lambda: ros_graph.set_parameters(
        'delay_injection', {'delay_ticks': 0})[0].successful, 20, 'delay_ticks 0 accepted')
    ros_graph.spin_until(lambda: 'inside: commands published' in wall.output(), 20,
                         'the restarted wall to answer')
    assert 'K 2000 Nm/rad, B 20 Nms/rad at d = 8 ticks' in refusal(
        ros_graph, 'delay_injection', {'delay_ticks': 6}, {'delay_ticks': 0})
    assert ros_graph.set_parameters('joint_driver', {'brake_reset': True})[0].successful
    commands.arrive(ros_graph, what='the loop to run again')

    # Both gains at once: set_parameters sets one after the other, and the mix (K 9000,
    # B 20) is outside: the stiffness is refused, the damping taken; atomically both pass.
    assert pole_radius(9000.0, 20.0, INTRINSIC) > 1.0 > pole_radius(9000.0, 55.0, INTRINSIC)
    gains = {'stiffness': 9000.0, 'damping': 55.0}
    one_by_one = ros_graph.set_parameters('virtual_wall', gains)
    assert [result.successful for result in one_by_one] == [False, True]
    assert ros_graph.get_parameters('virtual_wall', gains) == {'stiffness': 2000.0,
                                                               'damping': 55.0}
    request = SetParametersAtomically.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()
                    for name, value in gains.items()])
    assert ros_graph.call(SetParametersAtomically, '/virtual_wall/set_parameters_atomically',
                          request).result.successful
    assert ros_graph.get_parameters('virtual_wall', gains) == gains
    assert 'Traceback' not in wall.output() + delay.output()


@pytest.fixture
def domain_id():
    lease = DomainLease()
    yield lease.domain_id
    lease.release()


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize('layout, overrides, expected', [
    (virtual_wall, guarded(stiffness=20000.0),
     'virtual_wall: error: start refused: guard stable: K 20000 Nm/rad, B 20 Nms/rad at d = 2'),
    (controller, {**guarded(), 'delay_injection': {'delay_ticks': 6}},
     'controller: error: start refused: guard stable: K 2000 Nm/rad, B 20 Nms/rad at d = 8'),
    (virtual_wall, guarded(guard='passive'),
     'virtual_wall: error: guard passive needs a rigid plant with physical damping b > 0'),
], ids=['wall', 'controller', 'passive'])
def test_gains_outside_the_guard_refuse_the_start_in_one_line(capfd, monkeypatch, domain_id,
                                                              tmp_path, layout, overrides,
                                                              expected):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    name = layout.__name__.rsplit('.', 1)[-1]
    assert layout.main([name, '--ros-args', '--params-file',
                        str(params_file(tmp_path, **overrides))]) == 2
    err = capfd.readouterr().err
    errors = [line for line in err.splitlines() if 'error' in line.lower()]
    assert errors == [err.strip().splitlines()[-1]] and 'Traceback' not in err, err
    assert errors[0].startswith(expected), err


def meddle(graph, changes, when_excited=False):
    """Start the foreign participant (/intruder/meddler) with ``changes`` [(node, a=v)]."""
    argv = [str(FOREIGN), *(['--when-excited'] if when_excited else [])]
    for node, assignment in changes:
        argv += ['--set', node, assignment]
    return graph.start(sys.executable, *argv, node=None, expect_exit=True,
                       ros_args=['-r', '__node:=meddler', '-r', '__ns:=/intruder'])


def answers(process):
    """Return ``[(node, assignment, answer)]`` of the foreign participant's lines."""
    return [re.match(r'set (\S+) (\S+): (.*)', line).groups()
            for line in process.stdout().splitlines() if line.startswith('set ')]


def bag_loop(bag):
    """Return the bag's joint positions by tick and its commands ``[(tick, effort)]``."""
    positions, commands = {}, []
    with AnyReader([Path(bag)]) as reader:
        for connection, _, raw in reader.messages():
            if connection.topic not in ('/joint_states', '/joint_command'):
                continue
            message = reader.deserialize(raw, connection.msgtype)
            stamp = message.header.stamp
            tick = round((stamp.sec * 10 ** 9 + stamp.nanosec) / (PERIOD * 1e9))
            if connection.topic == '/joint_states':
                positions[tick] = float(message.position[0])
            elif connection.topic == '/joint_command':
                commands.append((tick, float(message.effort[0])))
    return positions, commands


def off_the_law(positions, commands, gains):
    """Return the commands no law ``-K (x - set) - B (x - x_prev) / T + e`` of ``gains`` makes.

    ``gains``: every ``(K, B, setpoint)`` the wall had; ``e`` is 0 or the step ``tau0``.
    Each command answers the state of its stamp; its damper term the one before.
    """
    off = []
    for tick, effort in commands:
        if tick not in positions or tick - 1 not in positions:
            continue
        x, previous = positions[tick], positions[tick - 1]
        if not any(abs(effort - (-k * (x - s) - b * (x - previous) / PERIOD + e)) < 1e-6 * TAU0
                   for k, b, s in gains for e in (0.0, TAU0)):
            off.append((tick, effort))
    return off


@pytest.mark.ros
@pytest.mark.timeout(600)
def test_a_foreign_participant_cannot_leave_the_stable_region(quiet_ros_graph, tmp_path):
    ros_graph = quiet_ros_graph
    history = ParameterHistory(ros_graph)
    driver, controller = start_robot(ros_graph, tmp_path, **guarded())
    outside = [('/virtual_wall', 'stiffness=50000.0'), ('/virtual_wall', 'damping=95.0'),
               ('/delay_injection', 'delay_ticks=15')]
    inside = ('/virtual_wall', 'stiffness=1600.0')
    bag = tmp_path / 'bag'
    # During the experiment: the change inside the region as soon as a step is on, then
    # the ones outside, three times each.  The participant listens before the experiment
    # starts (its four trials may take 2 s).
    during = meddle(ros_graph, [inside, *outside * 3], when_excited=True)
    ros_graph.spin_until(lambda: any(
        info.node_name == 'meddler'
        for info in ros_graph.probe.get_subscriptions_info_by_topic('/excitation')),
        timeout=30, what='the foreign participant listening to /excitation')
    experiment = start_experiment(ros_graph, bag, mode='grid', grid_K_list=[1000.0, 2000.0],
                                  grid_B_list=[20.0, 30.0], park_stiffness=300.0,
                                  park_damping=15.0)
    assert during.wait(240) == 0, during.tail()
    assert experiment.wait(300) == 0, experiment.tail()
    # The loop idle (the experiment gone, the loop as it found it): again.
    idle = meddle(ros_graph, [*outside, inside])
    assert idle.wait(120) == 0, idle.tail()

    told = answers(during) + answers(idle)
    assert len(told) == (1 + 3 * len(outside)) + (len(outside) + 1)
    for node, assignment, answer in told:
        if (node, assignment) == inside:
            assert answer == 'accepted'
        else:
            assert answer.startswith('refused: guard stable: ')
            assert re.search(r'; (K_max at B = [\d.]+ Nms/rad is [\d.]+ Nm/rad|no stiffness '
                             r'lies in the stable region at B = [\d.]+ Nms/rad) \(d = \d+\)$',
                             answer), answer

    # Every refusal is logged with the foreign node's name (a line may wait for the graph to
    # learn the name: nodes/callers.py).
    def logged():
        return re.findall(r'refused a change of (\w+) from (\S+): guard stable',
                          controller.output())

    named = [(name, MEDDLER) for name in ('stiffness', 'damping', 'delay_ticks')]
    ros_graph.wait_until(lambda: len(logged()) >= 12, timeout=LOOKUP_S + 5, poll=0.2,
                         what='12 refusals logged')
    assert [logged().count(change) for change in named] == [4, 4, 4], logged()

    # The refusals were right: each change outside is unstable with every gain pair the
    # wall had, and the delay never changed.
    def walls():
        return history.states('/virtual_wall', ('stiffness', 'damping', 'setpoint'))

    # The change inside, twice (the idle one's event may still be on its way).
    ros_graph.spin_until(lambda: sum(k == 1600.0 for k, _, _ in set(walls())) >= 2,
                         timeout=10, what='both changes inside in the parameter events')
    ros_graph.spin_for(0.5)
    gains = set(walls())
    delays = {state[0] for state in history.states('/delay_injection', ('delay_ticks',))}
    assert delays == {0}
    assert sum(k == 1600.0 for k, _, _ in gains) == 2, walls()
    for k, b, _ in gains:
        assert pole_radius(k, b, INTRINSIC) < 1.0, (k, b)       # every pair the wall had
        assert pole_radius(50000.0, b, INTRINSIC) > 1.0
        assert pole_radius(k, 95.0 * 1.1, INTRINSIC) > 1.0     # B 95: within the margin
        assert pole_radius(k, b, INTRINSIC + 15) > 1.0
    # The torque never left the wall's law with those (stable) gains.
    positions, commands = bag_loop(bag)
    assert len(commands) > 1000
    assert off_the_law(positions, commands, gains) == []

    # The experiment noticed the change it did not make: that attempt was run again.
    _, records = writer.read_trials(bag)
    flagged = [r for r in records if r['repeated']]
    assert flagged and all(r['verdict'] == 'disturbed' and 'not by the experiment' in r['reason']
                           for r in flagged)
    assert '/virtual_wall: stiffness set to 1600.0, not by the experiment' in experiment.output()
    finals = [r for r in records if not r['repeated']]
    assert sorted((r['K'], r['B']) for r in finals) == [(1000.0, 20.0), (1000.0, 30.0),
                                                        (2000.0, 20.0), (2000.0, 30.0)]
    assert all(r['verdict'] == 'settled' for r in finals)
    assert_trials_match_theory(finals)
    assert ros_graph.stop(controller) == 0 and ros_graph.stop(driver) == 0
