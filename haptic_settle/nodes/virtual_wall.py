"""Virtual wall node: answers every (delayed) joint state with the spring-damper torque.

Subscribes ``delayed_joint_states`` (JointState) and ``excitation`` (std_msgs/Float64,
Nm); publishes ``joint_command`` (JointState, ``effort[0]`` = torque in Nm, stamp =
stamp of the state it answers) with
``tau = -K (theta - setpoint) - B (theta_k - theta_{k-1}) / T + excitation``
(:mod:`haptic_settle.loop.wall`), saturated to ``+-torque_limit``.  In one process with
the delay node (``controller``, ``bringup --layout single``) it takes the delayed states
from it in place of the topic (:meth:`VirtualWall.take_states_from`).

Parameters (the rule of every haptic_settle node): a parameter is *live* when changing
it mid-run has a defined effect the node applies at once; every other one is read-only
(``ros2 param set`` is refused with a reason).  Live here: ``stiffness`` K (Nm/rad,
``0..stiffness_limit``), ``damping`` B (Nms/rad, ``0..damping_limit``), ``setpoint``
(rad), from the next state answered on, also together (``set_parameters_atomically``).
Read-only: ``period`` T (s), ``torque_limit`` (Nm), ``stiffness_limit``,
``damping_limit`` and the interop parameters below.  A NaN, a negative gain, a wrong
type or a gain above its limit is refused with a reason and the old values stay in
force.  An integer given for a double parameter is taken as that double.  The
excitation in force is the last one received (0 at start); one not re-sent within the
read-only ``excitation_timeout`` (s of wall time, default 2; 0: kept) is zeroed, with one
warning line.

The theory guard (:mod:`haptic_settle.loop.guard`; read-only ``guard``: ``off`` (default),
``stable`` or ``passive``, with ``guard_margin``): a change of ``stiffness`` or ``damping``
whose gains, at the loop delay in force, leave the theory's region for the wall's plant
(``plant_file``, or ``inertia``, ``plant_damping``, ``plant_stiffness``) less the margin is
refused with the reason and ``K_max`` at that ``B``; set both gains with
``set_parameters_atomically`` to move between two pairs whose mix is outside (the
``set_parameters`` service sets one parameter after the other).  The loop delay is
``intrinsic_delay_ticks`` plus the delay node's ``delay_ticks`` (``delay_node``), which the
wall learns: in one process with the delay node (``controller``) directly, else through
the delay node's ``get_parameters`` service and ``/parameter_events``
(:mod:`haptic_settle.nodes.remote_parameters`).  The gains given at the start are checked
at ``intrinsic_delay_ticks`` (in one process: plus the delay node's ``delay_ticks``):
outside, the node does not start (one line).  While the delay is not known, or the gains
are outside the region at the delay learned (two changes at once in two processes, or
configs that disagree), the wall publishes no command (one line when that starts and
ends): a driver waiting for it brakes on its ``command_timeout``.  Every refused change
of a live parameter is logged with the caller's node name
(:mod:`haptic_settle.nodes.callers`).

A new driver run (:class:`haptic_settle.loop.delay_line.StateStream`: stamps that go back,
or jump ahead by more than ``STREAM_GAP_TICKS`` ticks) is answered without a damper term
for its first state, so a restart of the driver or the delay node gives no kick.

ros2_control interop (defaults = the single-joint loop):

- ``joint_name`` (default ``''``: the first/only joint): the joint picked by name out of
  a multi-joint JointState (as ``joint_state_broadcaster`` publishes).  A name missing
  from the states is refused with one error line (repeated only when the name list
  changes) and no command is published: a driver waiting for it brakes on its
  ``command_timeout``.
- ``command_interface``: ``joint_state`` (default: JointState with ``name=[joint]``,
  ``effort=[tau]``, stamped) or ``float64_multi_array``: ``std_msgs/Float64MultiArray``
  for a ``forward_command_controller`` with the effort interface, ``data`` = one effort
  per ``command_joints`` entry (the controller's joints in its order), the wall's joint
  getting ``tau`` and every other joint its ``hold_efforts`` value (one per
  ``command_joints`` entry, or one for all: default ``[0.0]``, 0 Nm).  ``command_joints``
  defaults to ``[joint_name]`` (``['joint']``, the mock driver's joint, for ``''``).
  Such a command has no header: a lockstep driver takes it as the answer to the state
  it is waiting for (the wall sends one command per state it receives).  Remap
  ``joint_command`` to the controller's topic (e.g. ``/effort_controller/commands``).

An injected stall (tests, setup checks; :mod:`haptic_settle.loop.stall`), off unless the
environment variable ``HAPTIC_SETTLE_STALL`` sets it (e.g. ``stall_ms=1.5,every=2,after=20``:
1.5 ms before the 20th command of every second step), one warning line per stall once the
excitation is off again (a log line in the loop would lengthen the stall).
"""

import math
import os
import time

from haptic_settle.loop.delay_line import RESTART, StateStream, STREAM_GAP_TICKS
from haptic_settle.loop.guard import guard_from_parameters, GUARD_PARAMETERS, GuardedLoop
from haptic_settle.loop.stall import STALL_VARIABLE, StallPlan
from haptic_settle.loop.wall import (
    check_command_layout,
    check_wall_parameter,
    JointPicker,
    WallLimits,
)
from haptic_settle.loop.wall import VirtualWall as WallLaw
from haptic_settle.nodes.callers import log_refused_changes
from haptic_settle.nodes.cdr import joint_state_fields, joint_state_names
from haptic_settle.nodes.common import (
    COMMAND_QOS,
    declare,
    declare_list,
    declare_table,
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
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_parameter_events
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

GAINS = ('stiffness', 'damping')
GUARD_LIVE = ()
"""The guard's parameters are all read-only (:data:`.loop.guard.GUARD_PARAMETERS`)."""


class VirtualWall(Node):
    """The virtual wall node (see the module docstring)."""

    def __init__(self, node_name='virtual_wall', **kwargs):
        """Declare the parameters and connect the topics."""
        super().__init__(node_name, **kwargs)
        limits = WallLimits(
            stiffness_limit=declare(self, 'stiffness_limit', 1.0e5,
                                    'largest accepted stiffness, Nm/rad', 1e-9, 1e12,
                                    read_only=True),
            damping_limit=declare(self, 'damping_limit', 1.0e3,
                                  'largest accepted damping, Nms/rad', 1e-9, 1e9,
                                  read_only=True),
            torque_limit=declare(self, 'torque_limit', 100.0,
                                 'commanded torque saturated to +- this, Nm', 1e-9, 1e9,
                                 read_only=True))
        self.wall = WallLaw(
            stiffness=declare(self, 'stiffness', 0.0, 'virtual stiffness K, Nm/rad', 0.0,
                              limits.stiffness_limit),
            damping=declare(self, 'damping', 0.0, 'virtual damping B, Nms/rad', 0.0,
                            limits.damping_limit),
            setpoint=declare(self, 'setpoint', 0.0, 'wall equilibrium, rad'),
            period=declare(self, 'period', 0.001, 'sampling period T, s', 1e-6, 1.0,
                           read_only=True),
            limits=limits, excitation_timeout=declare(
                self, 'excitation_timeout', 2.0, 'an excitation not re-sent within this is '
                'zeroed, s of wall time (0: kept)', 0.0, 3600.0, read_only=True))
        self.stall = StallPlan.parse(os.environ.get(STALL_VARIABLE))  # tests, setup checks
        if self.stall.stall_ms:
            self.get_logger().warning(f'{STALL_VARIABLE}: a stall of {self.stall.stall_ms:g} '
                                      f'ms in every {self.stall.every}th step')
        guard = declare_table(self, GUARD_PARAMETERS, GUARD_LIVE)
        self._declare_interface()   # last: its publisher ends what --help lists
        self._start_guard(guard)
        # Registered after every declaration: rclpy runs the callbacks on each one.
        self.add_pre_set_parameters_callback(integers_as_doubles(self))
        self.add_on_set_parameters_callback(validating_callback(
            lambda name, value: check_wall_parameter(name, value, limits)
            if name in ('stiffness', 'damping', 'setpoint') else None))
        self.add_on_set_parameters_callback(self._guard_gains)
        self.add_post_set_parameters_callback(self._parameters_set)
        log_refused_changes(self, ('stiffness', 'damping', 'setpoint'))
        self.stream = StateStream(gap_ns=STREAM_GAP_TICKS * period_ns(self.wall.period))
        self._states = self.create_subscription(JointState, 'delayed_joint_states',
                                                self._on_state, LATCHED_QOS)
        self.create_subscription(Float64, 'excitation', self._on_excitation, EVENT_QOS)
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
        self._blocked = None
        """Why no command is published (the guard: the loop in force is outside it)."""
        self._unanswered = None
        """(stamp ns, position) of the last state not answered while blocked: a lockstep
        driver waits for its answer (its re-sends of it do not pass the delay node)."""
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
        self._delay = RemoteParameters(self, self._delay_node, ('delay_ticks',),
                                       self._delay_known)
        self._delay_events = self.create_subscription(
            ParameterEvent, '/parameter_events', self._delay.take_event,
            qos_profile_parameter_events)
        self._recheck()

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
        self._recheck()

    def _delay_known(self, values, _changed):
        delay = values.get('delay_ticks')
        if delay is not None and delay != self.loop.delay_ticks:
            self.get_logger().info(
                f'guard {self.loop.guard.mode}: delay_ticks {delay} of {self._delay_node}: '
                f'd = {self.loop.guard.intrinsic_delay_ticks + delay} ticks')
        self.loop.delay_ticks = delay
        self._recheck()

    def _recheck(self):
        """Answer the states or not, as the guard finds the loop in force; say when it changes."""
        why = self.loop.violation()
        if why == self._blocked:
            return
        log = self.get_logger()
        if why is None:
            log.info(f'guard {self.loop.guard.mode}: delay_ticks {self.loop.delay_ticks} of '
                     f'{self.loop.delay_source} in force, K={self.wall.stiffness} Nm/rad, '
                     f'B={self.wall.damping} Nms/rad inside: commands published')
        elif self.loop.delay_ticks is None:
            log.info(f'{why}: no command until it is')
        else:
            log.error(f'{why}: no command until the loop is inside again')
        self._blocked = why
        if why is None and self._unanswered is not None:
            self._answer(*self._unanswered)
            self._unanswered = None

    def _guard_gains(self, parameters):
        """Refuse a change of the gains that the guard refuses (all of the request at once)."""
        gains = {p.name: p.value for p in parameters if p.name in GAINS}
        if not gains:
            return SetParametersResult(successful=True)
        reason = self.loop.gains_refused(gains.get('stiffness', self.wall.stiffness),
                                         gains.get('damping', self.wall.damping))
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def _declare_interface(self):
        """Declare the ros2_control interop parameters; make the command publisher."""
        joint_name = declare(self, 'joint_name', '',
                             "joint picked from the states by name ('': the first)",
                             read_only=True)
        interface = declare(self, 'command_interface', 'joint_state',
                            'joint_state | float64_multi_array', read_only=True)
        command_joints = declare_list(self, 'command_joints', Parameter.Type.STRING_ARRAY,
                                      [joint_name or 'joint'],
                                      "float64_multi_array: the controller's joints, in order")
        hold_efforts = declare_list(self, 'hold_efforts', Parameter.Type.DOUBLE_ARRAY, [0.0],
                                    'float64_multi_array: efforts of the other joints, Nm '
                                    '(one per command joint, or one for all)')
        reason = check_command_layout(interface, joint_name, command_joints, hold_efforts)
        if reason:
            raise ValueError(reason)
        self._array = interface == 'float64_multi_array'
        self._picker = JointPicker(joint_name, command_joints if self._array else None)
        self._refused_names = self._named_for = None
        if self._array:
            if len(hold_efforts) == 1:
                hold_efforts = hold_efforts * len(command_joints)
            self._command = Float64MultiArray(data=[float(v) for v in hold_efforts])
            command_type = Float64MultiArray
        else:
            self._command = JointState(effort=[0.0])
            command_type = JointState
        self._publisher = self.create_publisher(command_type, 'joint_command', COMMAND_QOS)

    def _parameters_set(self, parameters):
        gains = {p.name: p.value for p in parameters
                 if p.name in ('stiffness', 'damping', 'setpoint')}
        if not gains:
            return
        self.wall.update(**gains)
        self.loop.stiffness, self.loop.damping = self.wall.stiffness, self.wall.damping
        self.get_logger().info(f'K={self.wall.stiffness} Nm/rad, B={self.wall.damping} Nms/rad, '
                               f'setpoint {self.wall.setpoint} rad')
        if self._blocked:
            self._recheck()               # gains inside again (a change was checked)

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

    def _on_excitation(self, msg):
        try:
            self.wall.update(excitation=msg.data)
        except ValueError as error:
            self.get_logger().warning(f'excitation ignored: {error}')
            return
        for line in self.stall.excitation(msg.data):   # the step's stalls, once it is over
            self.get_logger().warning(line)

    def _on_state(self, msg):
        """Answer a delayed state from the topic."""
        if self._picks(msg.name):
            index = self._picker.index
            self._answer(stamp_ns(msg.header.stamp),
                         msg.position[index] if index < len(msg.position) else math.nan)

    def _on_serialized(self, raw):
        """Answer a serialized delayed state (the delay node's, read in place: nodes.cdr)."""
        if self._picks(joint_state_names(raw)):
            stamp, position, _, _ = joint_state_fields(raw, self._picker.index)
            self._answer(stamp, position)

    def _picks(self, names) -> bool:
        """Whether the wall's joint is in ``names`` (else log why, once per name list)."""
        picker = self._picker
        if picker.pick(names):
            return True
        self._refuse(picker.why)
        return False

    def _refuse(self, why):
        """Log why no command is published, once per name list of the states."""
        if self._refused_names is not self._picker.names:
            self._refused_names = self._picker.names
            self.get_logger().error(why)

    def _answer(self, stamp, position):
        """Publish the command answering the state stamped ``stamp`` (ns) at ``position``.

        A state without a finite position of the wall's joint is not answered (a driver
        waiting for the command brakes on its timeout) and leaves the wall as it was.
        """
        if self._blocked:
            self._unanswered = (stamp, position)  # answered once the guard allows
            return  # the guard: the loop in force is outside it (logged when it began)
        picker = self._picker
        if not math.isfinite(position):
            self._refuse(f'joint_states has no finite position for joint '
                         f'{picker.names[picker.index]!r} ({position}): no command published')
            return
        if self.stream.take(stamp) == RESTART:
            self.wall.restart()  # a new driver run: no damper term across it
        stall = self.stall.before_command(stamp)
        if stall:
            time.sleep(stall)
        command = self._command
        torque = self.wall.torque(position)
        if self.wall.dropped:
            self.get_logger().warning(
                f'excitation {self.wall.dropped:g} Nm not re-sent within excitation_timeout '
                f'{self.wall.excitation_timeout:g} s: zeroed (from the state stamped {stamp} ns)')
            self.wall.dropped = 0.0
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
