"""The wall taking its states from the delay node of its process (controller, single layout).

In-process nodes on their own context (a leased ROS_DOMAIN_ID, localhost); the states are
handed to the delay node's callback as the bytes a raw subscription gives, and the wall's
commands are caught at its publisher.
"""

from haptic_settle.nodes.common import set_stamp, stamp_ns
from haptic_settle.nodes.controller import connect_wall
from haptic_settle.nodes.delay_injection import DelayInjection
from haptic_settle.nodes.virtual_wall import VirtualWall
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from ros_harness import DomainLease
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros

STIFFNESS = 1000.0
PERIOD_NS = 1_000_000


class Sent(list):
    """Stands in for the wall's publisher: keeps (stamp ns, torque) of each command."""

    def publish(self, msg):
        self.append((stamp_ns(msg.header.stamp), msg.effort[0]))


@pytest.fixture
def context(monkeypatch):
    lease = DomainLease()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = Context()
    rclpy.init(args=['test'], context=context, domain_id=lease.domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    yield context
    rclpy.try_shutdown(context=context)
    lease.release()


def loop(context, delay_ticks=0, wall_args=()):
    delay = DelayInjection(context=context, start_parameter_services=False,
                           parameter_overrides=[Parameter('delay_ticks', value=delay_ticks)])
    wall = VirtualWall(context=context, start_parameter_services=False,
                       cli_args=['--ros-args', *wall_args] if wall_args else None,
                       parameter_overrides=[Parameter('stiffness', value=STIFFNESS)])
    wall._publisher = Sent()
    return delay, wall


def state(tick, positions=(0.01,), names=('joint5',)):
    msg = JointState(name=list(names), position=list(positions), velocity=[0.0] * len(names),
                     effort=[0.0] * len(names))
    set_stamp(msg.header.stamp, tick * PERIOD_NS)
    return serialize_message(msg)


def wall_topics(wall):
    return [subscription.topic_name for subscription in wall.subscriptions]


def test_each_delayed_state_is_answered_inside_the_delay_nodes_callback(context):
    delay, wall = loop(context, delay_ticks=2)
    assert '/delayed_joint_states' in wall_topics(wall)
    connect_wall([delay, wall])
    assert '/delayed_joint_states' not in wall_topics(wall)
    for tick in range(6):
        delay._on_state(state(tick, (0.001 * tick,)))
        # Answered at once: the state delay_ticks older (the line starts full of state 0).
        answered = max(tick - 2, 0)
        assert wall._publisher[-1] == (answered * PERIOD_NS,
                                       pytest.approx(-STIFFNESS * 0.001 * answered))
    assert len(wall._publisher) == 6


def test_a_state_without_a_finite_position_is_not_answered(context):
    delay, wall = loop(context)
    assert wall.take_states_from(delay)
    delay._on_state(state(0))
    delay._on_state(state(1, positions=()))                 # no position for the joint
    delay._on_state(state(2, positions=(float('nan'),)))
    assert [stamp for stamp, _ in wall._publisher] == [0]
    delay._on_state(state(3))                                # the wall goes on as before
    assert wall._publisher[-1] == (3 * PERIOD_NS, pytest.approx(-STIFFNESS * 0.01))


def test_a_remapped_wall_stays_on_its_topic(context):
    delay, wall = loop(context, wall_args=['-r', 'delayed_joint_states:=elsewhere'])
    assert not wall.take_states_from(delay)
    assert '/elsewhere' in wall_topics(wall)
    delay._on_state(state(0))
    assert wall._publisher == [] and delay.sink is None
