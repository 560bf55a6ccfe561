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
value).  Read-only: ``max_delay_ticks`` (int), ``wall_node`` (the wall whose guard limits
``delay_ticks``; ``''``: none).

A guarded wall (:mod:`haptic_settle.loop.guard`) limits ``delay_ticks`` too: a change
that would put the wall's gains in force outside its region at the new loop delay is
refused with the reason and ``K_max`` there.  The delay node learns the wall's guard,
plant and gains: in one process with it (``controller``) directly
(:meth:`haptic_settle.nodes.virtual_wall.VirtualWall.share_guard`), else through the
wall's ``get_parameters`` service and ``/parameter_events``
(:mod:`haptic_settle.nodes.remote_parameters`).  Until it knows them (a wall not
started yet, or restarting) it refuses nothing: the wall checks the delay it learns and
publishes no command while the loop is outside its guard.  Every refused change is
logged with the caller's node name (:mod:`haptic_settle.nodes.callers`).

Restarts (:class:`haptic_settle.loop.delay_line.StateStream`): a state with the stamp of
the last one taken is a lockstep re-send (see :mod:`haptic_settle.nodes.common`) and is
ignored; a state older than the last one (a restarted lockstep driver) or a
``driver_status`` start event of a new driver session (a restarted realtime driver)
restarts the delay line: it pre-fills with the next state, as at the start, and the loop
goes on.  A restarted delay node takes the driver's next re-send as its first state.
"""

import json

from haptic_settle.loop.delay_line import DelayLine, RESEND, RESTART, StateStream
from haptic_settle.loop.guard import guard_from_parameters, GuardedLoop, WALL_GUARD_NAMES
from haptic_settle.nodes.callers import log_refused_changes
from haptic_settle.nodes.cdr import raw_stamp_ns
from haptic_settle.nodes.common import (
    declare_parameters,
    INPUT_QOS,
    LATCHED_QOS,
    STATUS_QOS,
    validating_callback,
)
from haptic_settle.nodes.remote_parameters import fully_qualified, RemoteParameters
from haptic_settle.nodes.runtime import run_nodes
from haptic_settle.records.parameters import ParameterSpec
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.qos import qos_profile_parameter_events
from sensor_msgs.msg import JointState
from std_msgs.msg import String

_P = ParameterSpec
PARAMETERS = (
    _P('max_delay_ticks', 100, 'largest delay_ticks accepted', 0, 100000),
    _P('delay_ticks', 0, 'added loop delay, ticks', 0, 'max_delay_ticks'),
    _P('wall_node', 'virtual_wall', "the wall whose guard limits delay_ticks ('': none)"),
)
LIVE = ('delay_ticks',)
"""The parameter applied at once when set; the others are read-only."""


class DelayInjection(Node):
    """The delay injection node (see the module docstring)."""

    def __init__(self, node_name='delay_injection', **kwargs):
        """Declare the parameters and connect the topics."""
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS, LIVE)
        maximum, delay, wall = p['max_delay_ticks'], p['delay_ticks'], p['wall_node']
        self.line = DelayLine(delay, maximum)
        self.guarded = GuardedLoop(delay_ticks=delay)
        """What the delay node knows of the guarded loop (shared with the wall in one process)."""
        self.add_on_set_parameters_callback(validating_callback(
            lambda name, value: self.guarded.delay_refused(value)
            if name == 'delay_ticks' else None))
        self.add_post_set_parameters_callback(self._parameters_set)
        log_refused_changes(self, ('delay_ticks',))
        self._wall = None
        if wall:
            self._wall = RemoteParameters(self, fully_qualified(self, wall),
                                          (*WALL_GUARD_NAMES, 'stiffness', 'damping'),
                                          self._wall_known)
            self._wall_events = self.create_subscription(
                ParameterEvent, '/parameter_events', self._wall.take_event,
                qos_profile_parameter_events)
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

    def stop_following(self) -> None:
        """Stop reading the wall's parameters (one process: the wall shares its guard)."""
        if self._wall is not None:
            self._wall.close()
            self.destroy_subscription(self._wall_events)
            self._wall = None

    def _wall_known(self, values, changed):
        """Take what the wall's parameters say of its guard and gains."""
        guarded, log = self.guarded, self.get_logger()
        guarded.stiffness, guarded.damping = values.get('stiffness'), values.get('damping')
        if not self._wall.complete:
            guarded.guard = None          # (re)starting: the wall checks the delay it learns
            return
        if changed & set(WALL_GUARD_NAMES):
            try:
                guarded.guard = guard_from_parameters(values)
            except ValueError as error:
                guarded.guard = None
                log.error(f'the guard of {self._wall.target} is not usable here: {error}')
                return
            if guarded.guard is not None:
                log.info(f'{self._wall.target}: {guarded.guard.describe()}: delay_ticks is '
                         'checked against it')
        reason = guarded.delay_refused(self.line.delay_ticks)
        if reason:
            log.warning(f'the loop in force is outside the guard of {self._wall.target}: '
                        f'{reason}')

    def _parameters_set(self, parameters):
        for parameter in parameters:
            if parameter.name == 'delay_ticks':
                self.line.resize(parameter.value)
                self.guarded.delay_ticks = parameter.value
                self.get_logger().info(f'delay_ticks = {parameter.value}')

    def _on_state(self, raw):
        # Serialized pass-through (raw=True): the states are re-published byte for byte,
        # never deserialized; only the stamp is read.
        stamp = raw_stamp_ns(raw)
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
