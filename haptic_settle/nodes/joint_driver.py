"""Mock joint driver: the stand-in for the LWR fieldbus (one torque-controlled joint).

Publishes ``joint_states`` once per tick (and ``clock`` in lockstep), applies the
``joint_command`` torque over the next tick (docs/CONTRACT.md, Topics, Stamps, Clocks).
The joint is rigid (:class:`haptic_settle.loop.mock_joint.MockJoint`, exact ZOH),
flexible, or one joint of a MuJoCo arm (:mod:`haptic_settle.loop.mujoco_joint`); the
clocks, command timeout and reset are :class:`haptic_settle.loop.driver_clock.DriverClock`.
A position, velocity or torque limit or a command timeout brakes the joint until
``~/reset_brake`` or ``brake_reset`` (docs/CONTRACT.md, driver_status); ``tick_stats``
reports the loop's timing. A lockstep driver waits for its pacers
(:mod:`haptic_settle.loop.pace`). Every parameter: docs/CONTRACT.md, Parameters.
"""

import time

from haptic_settle.loop.driver_clock import (
    check_driver_options,
    DriverClock,
    FIRST_ANSWER_GRACE_S,
    JointLayout,
)
from haptic_settle.loop.driver_parameters import (
    apply_live,
    build_joint,
    declared_plant,
    DRIVER_PARAMETERS,
    LAYOUT_PARAMETERS,
    LIVE,
)
from haptic_settle.loop.driver_status import DriverReports
from haptic_settle.nodes.cdr import float64_array, joint_state_picked
from haptic_settle.nodes.common import (
    declare_parameters,
    EVENT_QOS,
    integers_as_doubles,
    LATCHED_QOS,
    NS_PER_S,
    PACE_QOS,
    period_ns,
    RESEND_S,
    set_stamp,
    STATE_QOS,
    STATS_QOS,
    STATUS_QOS,
    validating_callback,
)
from haptic_settle.nodes.hygiene import Hygiene, HYGIENE_PARAMETERS
from haptic_settle.nodes.pacing import PaceListener
from haptic_settle.nodes.runtime import run_nodes
from haptic_settle.records import choices
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, Header, String
from std_srvs.srv import Trigger

PARAMETERS = (*DRIVER_PARAMETERS, *HYGIENE_PARAMETERS)
"""Every parameter but ``joint_names`` (:data:`.loop.driver_parameters.LAYOUT_PARAMETERS`)."""


class JointDriver(Node):
    """The mock joint driver node (see the module docstring)."""

    def __init__(self, node_name='joint_driver', **kwargs):
        """Declare the parameters, build the joint and its clock, and start publishing."""
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS, LIVE)
        self.joint = joint = build_joint(p)
        self.intrinsic, self.clock_mode = p['intrinsic_delay_ticks'], p['clock']
        self._declare_layout(p)
        lockstep = self.clock_mode == choices.Clock.LOCKSTEP
        self.session = time.time_ns()
        self.clock = DriverClock(joint, period_ns(joint.period), self.intrinsic, self.clock_mode,
                                 p['command_timeout'], self._counted,
                                 0 if lockstep else self.session, period_ns(RESEND_S),
                                 self.session)
        # Registered after every declaration: rclpy runs the callbacks on each one.
        self.add_pre_set_parameters_callback(integers_as_doubles(self))
        self.add_on_set_parameters_callback(validating_callback(lambda name, value: None))
        self.add_post_set_parameters_callback(self._parameters_set)
        self._state_pub = self.create_publisher(JointState, 'joint_states', STATE_QOS)
        status_pub = self.create_publisher(String, 'driver_status', STATUS_QOS)
        stats_pub = self.create_publisher(String, 'tick_stats', STATS_QOS)
        log = self.get_logger()
        self.reports = DriverReports(
            self.clock, self.intrinsic, self.get_fully_qualified_name(),
            lambda text: status_pub.publish(String(data=text)),
            lambda text: stats_pub.publish(String(data=text)), log.info, log.error)
        self.create_service(Trigger, '~/reset_brake', self._reset_service)
        self.create_timer(p['stats_interval'], self.reports.stats)
        self._lead_ticks = p['pace_lead_ticks']
        self._connect(lockstep, p['command_timeout'])
        self.hygiene = Hygiene(self, p)  # nodes.hygiene: affinity, priority, idle GC
        self.create_subscription(Float64, 'excitation', self.hygiene.on_excitation, EVENT_QOS)
        plant = declared_plant(p, joint)
        self.reports.status('start', plant=plant)
        self.get_logger().info(
            f'{self.clock_mode} joint driver: {p["plant_model"]} plant {plant}, '
            f'T={joint.period} s, intrinsic delay {self.intrinsic} ticks')
        if lockstep:
            self._publish_lockstep()

    def destroy_node(self):
        """Give up the wake-up latency limit, then destroy the node."""
        self.hygiene.close()
        return super().destroy_node()

    def _declare_layout(self, p):
        """Take the joint layout and command interface; check them."""
        joint_name = p['joint_name']
        names = declare_parameters(self, LAYOUT_PARAMETERS, defaults={
            'joint_names': list(self.joint.joint_names) or [joint_name]})['joint_names']
        self.layout = JointLayout(names, self.joint.active_joint or p['active_joint'])
        reason = check_driver_options(self.clock_mode, self.intrinsic, p['command_interface'])
        if reason:
            raise ValueError(reason)
        self._counted = p['command_interface'] == 'float64_multi_array'
        count = len(self.layout.names)
        self._state = JointState(
            name=list(self.layout.names),
            position=[self.joint.held_position(name) for name in self.layout.names],
            velocity=[0.0] * count, effort=[0.0] * count)
        self._state.position[self.layout.index] = self.joint.position

    def _connect(self, lockstep, timeout):
        """Subscribe ``joint_command`` and start the clock's timers."""
        watchdog_s = min(max(timeout / 4, 1e-3), RESEND_S)
        if not lockstep:
            self._command_sub = self.create_subscription(
                JointState, 'joint_command', self._on_command_realtime, LATCHED_QOS,
                raw=True)
            self.create_timer(self.joint.period, self._tick_realtime)
            self.create_timer(watchdog_s, self._arm)
            return
        self._clock_msg = Clock()
        self._clock_pub = self.create_publisher(Clock, 'clock', LATCHED_QOS)
        self._pacers = None
        if self._lead_ticks:
            self._pacers = PaceListener(self, self._lead_ticks, self.clock.stamp_tick,
                                        self._next_state)
            self.create_subscription(Header, 'pace', self._pacers.on_pace, PACE_QOS)
        if self._counted:
            self._command_sub = self.create_subscription(
                Float64MultiArray, 'joint_command', self._on_array, LATCHED_QOS, raw=True)
        else:
            self._command_sub = self.create_subscription(
                JointState, 'joint_command', self._on_command_lockstep, LATCHED_QOS,
                raw=True)
        self.create_timer(watchdog_s, self._watchdog)

    def _arm(self):
        """Arm the command timeout once a command publisher (a wall) is matched."""
        if not self.clock.armed and self.count_publishers(self._command_sub.topic_name):
            now = time.monotonic_ns() if self.clock.lockstep else time.time_ns()
            self.clock.arm(now, round(FIRST_ANSWER_GRACE_S * NS_PER_S))

    # -- shared -------------------------------------------------------------------------

    def _fill_state(self, effort):
        state, active = self._state, self.layout.index
        set_stamp(state.header.stamp, self.clock.stamp_ns())
        state.position[active] = self.joint.measured_position()
        state.velocity[active] = self.joint.velocity
        state.effort[active] = effort

    def _reset_service(self, request, response):
        response.message = self.reports.reset_brake(time.monotonic_ns())
        response.success = True
        return response

    def _parameters_set(self, parameters):
        for parameter in parameters:
            if apply_live(self.joint, self.clock, parameter.name, parameter.value):
                self.reports.reset_brake(time.monotonic_ns())
                self.set_parameters([Parameter('brake_reset', value=False)])

    # -- lockstep -----------------------------------------------------------------------

    def _publish_lockstep(self):
        effort = self.clock.publish(time.monotonic_ns())
        self.reports.check_braked()
        self._fill_state(effort)
        set_stamp(self._clock_msg.clock, self.clock.stamp_ns() - self.clock.t0_ns)
        self._clock_pub.publish(self._clock_msg)
        self._state_pub.publish(self._state)

    def _answered(self, torque, stamp_tick=None):
        if self.clock.answer(torque, stamp_tick):
            self.reports.check_braked()
            self._next_state()

    def _next_state(self):
        """Publish the next state, unless a pacer is too far behind (loop.pace)."""
        if self._pacers is None or not self._pacers.hold(self.clock.tick):
            self._publish_lockstep()

    def _on_command_lockstep(self, raw):
        self._answered(*self._command(raw))

    def _command(self, raw) -> tuple[float, int]:
        """Return the active joint's effort (Nm) and the stamp's tick of a serialized command.

        Read in place (:mod:`haptic_settle.nodes.cdr`: a few us, against tens for a
        deserialization in the loop); an effort array without the joint reads NaN, which
        the joint refuses with a brake.
        """
        stamp, _, _, effort = joint_state_picked(raw, self._command_index)
        return effort, self.clock.stamp_tick(stamp)

    def _command_index(self, names) -> int:
        """Return where a command's raw ``names`` have the active joint's effort."""
        return self.layout.command_index([name.decode('utf-8', 'replace') for name in names])

    def _on_array(self, raw):
        if self.clock.waiting_since is None:
            return  # answers no outstanding state (an extra)
        torque, why = self.layout.array_effort(float64_array(raw))  # read in place
        if why:
            self.joint.brake(why)
        self._answered(torque)

    def _watchdog(self):
        self._arm()
        if self._pacers is not None:
            self._pacers.check(self.clock.tick)
        if self.clock.watchdog(time.monotonic_ns()):
            self._state_pub.publish(self._state)  # harmless: the delay node drops re-sends
        self.reports.check_braked()

    # -- realtime -----------------------------------------------------------------------

    def _on_command_realtime(self, raw):
        self.clock.receive(*self._command(raw), time.time_ns())

    def _tick_realtime(self):
        now = time.time_ns()
        if not self.clock.realtime_due(now):
            return
        torque = self.clock.realtime_torque(now)
        self._fill_state(torque)
        self._state_pub.publish(self._state)
        self.clock.published(torque, time.time_ns())
        self.reports.check_braked()


def main(args=None):
    """Run the joint driver (console script ``joint_driver``)."""
    return run_nodes([JointDriver], args, prog='joint_driver')


if __name__ == '__main__':
    raise SystemExit(main())
