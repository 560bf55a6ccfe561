"""Virtual wall node: answers every (delayed) joint state with the spring-damper torque.

``tau = -K (theta - setpoint) - B (theta_k - theta_{k-1}) / T + excitation`` (eq. (1),
:class:`haptic_settle.loop.wall.WallLaw`), saturated to ``+-torque_limit``, published on
``joint_command`` stamped with the state it answers (docs/CONTRACT.md, Topics, Stamps).
Live parameters: ``stiffness``, ``damping``, ``setpoint``; the theory guard
(:mod:`haptic_settle.loop.guard`) refuses a change that leaves the region, and every
refused change is logged with the caller's name (:mod:`haptic_settle.nodes.callers`).
An excitation not re-sent within ``excitation_timeout`` is zeroed. In one process with
the delay node (``controller``) it takes the delayed states in place of the topic.
Every parameter, the ros2_control interop (``joint_name``, ``command_interface``) and the
guard's rules: docs/CONTRACT.md, Parameters.
"""

import math
import os

from haptic_settle.loop.delay_line import StateStream, STREAM_GAP_TICKS
from haptic_settle.loop.guard import guard_from_parameters, GUARD_PARAMETERS, GuardedLoop
from haptic_settle.loop.stall import STALL_VARIABLE, StallPlan
from haptic_settle.loop.wall import (
    check_command_layout,
    check_wall_parameter,
    GAINS,
    INTERFACE_PARAMETERS,
    JointPicker,
    LIVE,
    WALL_PARAMETERS,
    WallLaw,
    WallLimits,
)
from haptic_settle.loop.wall_responder import WallResponder
from haptic_settle.nodes.callers import log_refused_changes
from haptic_settle.nodes.cdr import joint_state_picked
from haptic_settle.nodes.common import (
    COMMAND_QOS,
    declare_parameters,
    EVENT_QOS,
    integers_as_doubles,
    LATCHED_QOS,
    period_ns,
    set_stamp,
    stamp_ns,
    validating_callback,
)
from haptic_settle.nodes.remote_parameters import fully_qualified, RemoteParameters
from haptic_settle.nodes.runtime import run_nodes
from rcl_interfaces.msg import ParameterEvent, SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_parameter_events
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray


class VirtualWall(Node):
    """The virtual wall node (see the module docstring)."""

    def __init__(self, node_name='virtual_wall', **kwargs):
        """Declare the parameters and connect the topics."""
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, WALL_PARAMETERS, LIVE)
        limits = WallLimits(p['stiffness_limit'], p['damping_limit'], p['torque_limit'])
        self.wall = WallLaw(p['stiffness'], p['damping'], p['setpoint'], p['period'], limits,
                            excitation_timeout=p['excitation_timeout'])
        stall = StallPlan.parse(os.environ.get(STALL_VARIABLE))  # tests, setup checks
        if stall.stall_ms:
            self.get_logger().warning(f'{STALL_VARIABLE}: a stall of {stall.stall_ms:g} '
                                      f'ms in every {stall.every}th step')
        guard = declare_parameters(self, GUARD_PARAMETERS)
        self._declare_interface()   # last: its publisher ends what --help lists
        self._start_guard(guard)
        log = self.get_logger()
        self.responder = WallResponder(
            self.wall, self._picker, self.loop,
            StateStream(gap_ns=STREAM_GAP_TICKS * period_ns(self.wall.period)), stall,
            self._publish, log.info, log.warning, log.error)
        # Registered after every declaration: rclpy runs the callbacks on each one.
        self.add_pre_set_parameters_callback(integers_as_doubles(self))
        self.add_on_set_parameters_callback(validating_callback(
            lambda name, value: check_wall_parameter(name, value, limits)
            if name in LIVE else None))
        self.add_on_set_parameters_callback(self._guard_gains)
        self.add_post_set_parameters_callback(
            lambda parameters: self.responder.set_live({p.name: p.value for p in parameters}))
        log_refused_changes(self, LIVE)
        self._states = self.create_subscription(JointState, 'delayed_joint_states',
                                                self._on_state, LATCHED_QOS)
        self.create_subscription(Float64, 'excitation', lambda msg: self.responder.excite(
            msg.data), EVENT_QOS)
        self.get_logger().info(f'virtual wall: K={self.wall.stiffness} Nm/rad, '
                               f'B={self.wall.damping} Nms/rad, setpoint {self.wall.setpoint}')
        self._follow_delay()

    def _start_guard(self, values):
        """Make the guard of its parameters ``values``; refuse to start with gains outside it."""
        guard = guard_from_parameters({**values, 'period': self.wall.period})
        self._delay_node = values['delay_node'] and fully_qualified(self, values['delay_node'])
        self.loop = GuardedLoop(guard, self.wall.stiffness, self.wall.damping,
                                None if self._delay_node else 0,
                                self._delay_node or 'no delay node')
        """What the wall knows of the guarded loop (shared with the delay node in one process)."""
        self._delay = None
        if guard is None:
            return
        reason = guard.reason(self.wall.stiffness, self.wall.damping, 0)
        if reason:
            raise ValueError(f'start refused: {reason}')
        self.get_logger().info(guard.describe())

    def _follow_delay(self):
        """Learn the delay node's ``delay_ticks`` (guarded, unless one process wires it)."""
        if self.loop.guard is None or self.loop.delay_ticks is not None:
            return
        self._delay = RemoteParameters(
            self, self._delay_node, ('delay_ticks',),
            lambda values, _: self.responder.delay_known(values.get('delay_ticks'),
                                                         self._delay_node))
        self._delay_events = self.create_subscription(
            ParameterEvent, '/parameter_events', self._delay.take_event,
            qos_profile_parameter_events)
        self.responder.recheck()

    def share_guard(self, delay) -> None:
        """Share the guarded loop with the delay node ``delay`` of this process.

        It then checks its ``delay_ticks`` against the wall's guard and gains, and the wall
        its gains against that delay, on one executor: no change of one can slip past the
        other's.  The parameter services and events are no longer needed for it.

        Raises
        ------
        ValueError
            One line: the gains in force are outside the guard at the delay node's delay.
        """
        delay.guarded = self.loop
        self.loop.delay_ticks = delay.line.delay_ticks
        self.loop.delay_source = delay.get_fully_qualified_name()
        if self._delay is not None:
            self._delay.close()
            self.destroy_subscription(self._delay_events)
            self._delay = None
        delay.stop_following()
        reason = self.loop.violation()
        if reason:
            raise ValueError(f'start refused: {reason}')
        self.responder.recheck()

    def _guard_gains(self, parameters):
        """Refuse a change of the gains that the guard refuses (all of the request at once)."""
        reason = self.responder.gains_refused({p.name: p.value for p in parameters
                                               if p.name in GAINS})
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def _declare_interface(self):
        """Declare the ros2_control interop parameters; make the command publisher."""
        joint_name = declare_parameters(self, INTERFACE_PARAMETERS[:1])['joint_name']
        p = declare_parameters(self, INTERFACE_PARAMETERS[1:],
                               defaults={'command_joints': [joint_name or 'joint']})
        interface, command_joints = p['command_interface'], p['command_joints']
        hold_efforts = p['hold_efforts']
        reason = check_command_layout(interface, joint_name, command_joints, hold_efforts)
        if reason:
            raise ValueError(reason)
        self._array = interface == 'float64_multi_array'
        self._picker = JointPicker(joint_name, command_joints if self._array else None)
        self._named_for = None
        if self._array:
            if len(hold_efforts) == 1:
                hold_efforts = hold_efforts * len(command_joints)
            self._command = Float64MultiArray(data=[float(v) for v in hold_efforts])
            command_type = Float64MultiArray
        else:
            self._command = JointState(effort=[0.0])
            command_type = JointState
        self._publisher = self.create_publisher(command_type, 'joint_command', COMMAND_QOS)

    def take_states_from(self, delay) -> bool:
        """Take the delayed states from the delay node of this process, not from the topic.

        ``delay`` is a :class:`~haptic_settle.nodes.delay_injection.DelayInjection` on the
        same executor.  The ``delayed_joint_states`` subscription is dropped, and each
        state reaches the wall within the delay node's callback, before the delay node
        publishes it: one callback per state instead of two, with no pass through the
        middleware and no second wake-up of the executor on the way to the command.
        Only if the wall reads the topic the delay node publishes (a remapping may point
        it elsewhere: then it stays on its subscription); return whether it does now.
        """
        if self._states.topic_name != delay.delayed_topic:
            return False
        self.destroy_subscription(self._states)
        delay.sink = self._on_serialized
        return True

    def _on_state(self, msg):
        """Answer a delayed state from the topic."""
        if self.responder.picks(msg.name):
            index = self._picker.index
            self.responder.answer(stamp_ns(msg.header.stamp), msg.position[index]
                                  if index < len(msg.position) else math.nan)

    def _on_serialized(self, raw):
        """Answer a serialized delayed state (the delay node's, read in place: nodes.cdr)."""
        picked = joint_state_picked(raw, self._index_in)
        if picked is not None:
            self.responder.answer(picked[0], picked[1])

    def _index_in(self, names):
        """Return the wall's joint's index in raw ``names`` (None: refused, logged)."""
        return (self._picker.index if self.responder.picks([name.decode('utf-8', 'replace')
                                                            for name in names]) else None)

    def _publish(self, stamp, torque):
        """Publish the command answering the state stamped ``stamp`` (ns) with ``torque``."""
        command, picker = self._command, self._picker
        if self._array:
            command.data[picker.slot] = torque
        else:
            if self._named_for is not picker.names:  # the name list changed
                self._named_for = picker.names
                command.name = [picker.names[picker.index]]
            set_stamp(command.header.stamp, stamp)
            command.effort[0] = torque
        self._publisher.publish(command)


def main(args=None):
    """Run the virtual wall (console script ``virtual_wall``)."""
    return run_nodes([VirtualWall], args, prog='virtual_wall')


if __name__ == '__main__':
    raise SystemExit(main())
