"""Delay injection node: re-publishes each joint state exactly ``delay_ticks`` ticks later.

Subscribes ``joint_states``, publishes ``delayed_joint_states`` (JointState, stamps and
contents unchanged).  The delay is counted in messages (ticks), never in wall time:
after receiving state ``j`` it publishes state ``j - delay_ticks``
(:class:`haptic_settle.loop.delay_line.DelayLine`: pre-filled with the first state, so the
lockstep loop never stalls; on a larger delay the last output is held, on a smaller one
the skipped states are dropped).  The loop delay is then
``d = intrinsic_delay_ticks + delay_ticks``.

Parameters (the rule of every haptic_settle node): a parameter is *live* when changing
it mid-run has a defined effect the node applies at once; every other one is read-only
(``ros2 param set`` is refused with a reason).  Live: ``delay_ticks`` (int,
``0..max_delay_ticks``; the next state received is the first one delayed by the new
value).  Read-only: ``max_delay_ticks`` (int).

Restarts (:class:`haptic_settle.loop.delay_line.StateStream`): a state with the stamp of
the last one taken is a lockstep re-send (see :mod:`haptic_settle.nodes.common`) and is
ignored; a state older than the last one (a restarted lockstep driver) or a
``driver_status`` start event of a new driver session (a restarted realtime driver)
restarts the delay line: it pre-fills with the next state, as at the start, and the loop
goes on.  A restarted delay node takes the driver's next re-send as its first state.
"""

import json

from haptic_settle.loop.delay_line import DelayLine, RESEND, RESTART, StateStream
from haptic_settle.nodes.cdr import stamp_ns
from haptic_settle.nodes.common import (
    declare,
    INPUT_QOS,
    LATCHED_QOS,
    STATUS_QOS,
    validating_callback,
)
from haptic_settle.nodes.runtime import run_nodes
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String


class DelayInjection(Node):
    """The delay injection node (see the module docstring)."""

    def __init__(self, node_name='delay_injection', **kwargs):
        """Declare the parameters and connect the topics."""
        super().__init__(node_name, **kwargs)
        maximum = declare(self, 'max_delay_ticks', 100, 'largest delay_ticks accepted', 0,
                          100000, read_only=True)
        delay = declare(self, 'delay_ticks', 0, 'added loop delay, ticks', 0, maximum)
        self.line = DelayLine(delay, maximum)
        self.add_on_set_parameters_callback(validating_callback(lambda name, value: None))
        self.add_post_set_parameters_callback(self._parameters_set)
        self._publisher = self.create_publisher(JointState, 'delayed_joint_states',
                                                LATCHED_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_state, INPUT_QOS,
                                 raw=True)
        self.create_subscription(String, 'driver_status', self._on_status, STATUS_QOS)
        self.stream = StateStream()
        self.sink = None
        """``sink(raw)`` takes each delayed state before it is published: the wall of the
        same process (:meth:`haptic_settle.nodes.virtual_wall.VirtualWall.take_states_from`)."""
        self.get_logger().info(f'delay injection: {delay} ticks (max {maximum})')

    @property
    def delayed_topic(self) -> str:
        """The fully qualified topic the delayed states are published on."""
        return self._publisher.topic_name

    def _parameters_set(self, parameters):
        for parameter in parameters:
            if parameter.name == 'delay_ticks':
                self.line.resize(parameter.value)
                self.get_logger().info(f'delay_ticks = {parameter.value}')

    def _on_state(self, raw):
        # Serialized pass-through (raw=True): the states are re-published byte for byte,
        # never deserialized; only the stamp is read.
        stamp = stamp_ns(raw)
        kind = self.stream.take(stamp)
        if kind == RESEND:
            return  # a re-send of a state already taken (lockstep driver waiting)
        if kind == RESTART:
            self._restart(f'the stamps went back to {stamp / 1e9:.3f} s')
        delayed = self.line.push(raw)
        if self.sink is not None:
            self.sink(delayed)  # the wall's command first: it is what the driver waits for
        self._publisher.publish(delayed)

    def _on_status(self, msg):
        try:
            status = json.loads(msg.data)
        except ValueError:
            return
        if status.get('event') == 'start' and 'session' in status:
            if self.stream.new_session(status['session']):
                self._restart(f"a new driver session {status['session']} started")

    def _restart(self, why):
        self.line.restart()
        self.get_logger().info(f'new driver run ({why}): delay line restarted')


def main(args=None):
    """Run the delay injection (console script ``delay_injection``)."""
    return run_nodes([DelayInjection], args, prog='delay_injection')


if __name__ == '__main__':
    raise SystemExit(main())
