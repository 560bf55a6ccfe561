"""Mock joint driver: the stand-in for the LWR fieldbus (one torque-controlled joint).

Publishes ``joint_states`` (sensor_msgs/JointState) once per tick ``j``: stamp
``t0 + j * period``, ``position=[theta_j]``, ``velocity=[theta_dot_j]``,
``effort=[torque applied over [j, j+1)]``; subscribes ``joint_command`` (JointState,
``effort[0]`` = torque in Nm, stamp = stamp of the state it answers).  The physics is
:class:`haptic_settle.loop.mock_joint.MockJoint` (exact ZOH of ``I theta'' + b theta' + k theta
= tau``).  The command stamped ``s`` is applied over ``[s + d, s + d + 1)``,
``d = intrinsic_delay_ticks + delay_ticks`` (docs/CONTRACT.md, Stamps), with an internal FIFO
for the intrinsic part.

Clocks (parameter ``clock``, read-only):

- ``lockstep``: publish state ``j`` (and ``/clock`` = ``j * period``, sim time from 0),
  wait for exactly one new command, step, repeat -- as fast as the loop answers,
  bit-for-bit reproducible.  While waiting it re-sends state ``j`` every 50 ms (the
  delay node ignores re-sends), so start-up order and node restarts do not matter.
  With ``intrinsic_delay_ticks = 0`` the torque over ``[j, j+1)`` is the answer to
  state ``j`` itself, unknown when that state goes out: its ``effort`` is NaN then.
- ``realtime``: a 1/period wall-clock timer applies the newest command each tick
  (``t0`` = start time).  The transport takes one tick (the answer to state ``j`` can
  be applied at ``j + 1`` at the earliest), so the FIFO holds
  ``intrinsic_delay_ticks - 1`` commands and ``intrinsic_delay_ticks >= 1`` is required.

Safety: ``|theta| > position_limit``, ``|theta_dot| > velocity_limit``,
``|tau| > torque_limit`` or a command timeout (lockstep: the answer to a state takes
longer than ``command_timeout`` s of wall time; realtime: no fresh command for
``command_timeout`` s; armed by the first command) brake the joint: zero torque, held
still.  The driver logs why and publishes it on ``driver_status`` (std_msgs/String,
JSON ``{"event": "brake", "braked": true, "why": ..., "tick": j, ...}``; also
``"start"`` and ``"reset"`` events).  It stays braked until reset by either

- the service ``~/reset_brake`` (std_srvs/Trigger), or
- setting the parameter ``brake_reset`` to true (it flips back to false).

A reset releases the brake, puts the joint at rest at ``initial_position``, clears the
intrinsic FIFO and re-arms the command timeout; commands answering states from before
the reset are not applied (zero torque), so the wall takes over without a kick from
stale states (the first clean command arrives ``d + 1`` ticks after the reset).  In
lockstep the loop keeps its one-command-per-state rhythm while braked.

ros2_control-like mode (read-only parameters, defaults = one joint):

- ``joint_names`` (default ``[joint_name]``): the joints ``joint_states`` lists (as
  ``joint_state_broadcaster`` publishes them); ``active_joint`` (default ``''``: the
  first) is the simulated one, every other joint is held still at 0 rad, 0 Nm.
- ``command_interface``: ``joint_state`` (default; the command's effort is taken by
  the active joint's name, or ``effort[0]`` of an unnamed one) or
  ``float64_multi_array``: ``joint_command`` is a ``std_msgs/Float64MultiArray`` with
  one effort per ``joint_names`` entry (a ``forward_command_controller`` of those
  joints), the active joint's value is applied, the others are ignored (held still);
  another length brakes with the reason.  Lockstep only (the realtime statistics need
  stamps).  Such a command has no stamp: the driver *counts* answers -- the one command
  that arrives while it waits is the answer to the outstanding state (the wall sends
  one command per state).  The physics and so the response are the same as with
  stamped commands; what is lost is what needs the stamp: the measured loop delay
  (``loop_delay_ticks`` is null) and the reset filter (after a reset, answers to
  pre-reset states still inside the delay line are applied).

Tick statistics (``tick_stats``, std_msgs/String JSON, and the log, every
``stats_interval`` s): ticks, achieved rate, measured loop delay ``d`` (ticks, from the
stamps), and in realtime the share of ticks that had a fresh, in-sequence command
(one that arrived within one tick), late ticks and the loop latency (state published
-> its command received) percentiles.
"""

import json
import math
import time
from collections import deque
from dataclasses import replace

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from haptic_settle.loop.mock_joint import MockJoint, Realism, SafetyLimits
from haptic_settle.nodes.common import (
    LATCHED_QOS,
    NS_PER_S,
    RESEND_S,
    STATE_QOS,
    STATS_QOS,
    STATUS_QOS,
    declare,
    declare_list,
    integers_as_doubles,
    period_ns,
    run_nodes,
    set_stamp,
    stamp_ns,
    validating_callback,
)

CLOCKS = ('lockstep', 'realtime')
COMMAND_INTERFACES = ('joint_state', 'float64_multi_array')
LATENCY_BIN_NS = 10_000
"""Resolution of the latency histogram (10 us)."""


class TickStatistics:
    """Counters and histograms of the driver's ticks; O(1) per tick, no allocation."""

    def __init__(self, max_latency_s=1.0, max_delay_ticks=4096):
        """Preallocate the histograms (latencies above ``max_latency_s`` land in the last bin)."""
        self.latency_counts = np.zeros(int(max_latency_s * NS_PER_S) // LATENCY_BIN_NS + 1,
                                       dtype=np.int64)
        self.delay_counts = np.zeros(max_delay_ticks + 1, dtype=np.int64)
        self.ticks = 0
        self.answered_ticks = 0
        self.in_sequence_ticks = 0
        self.last_delay = None
        self.started_ns = time.monotonic_ns()

    def latency(self, ns: int) -> None:
        """Record one command's loop latency in ns."""
        counts = self.latency_counts
        counts[min(ns // LATENCY_BIN_NS, len(counts) - 1)] += 1

    def delay(self, ticks: int) -> None:
        """Record the loop delay of the command applied this tick, in ticks."""
        self.last_delay = ticks
        counts = self.delay_counts
        counts[min(max(ticks, 0), len(counts) - 1)] += 1

    def report(self) -> dict:
        """Return the figures since the start (JSON-ready)."""
        elapsed = (time.monotonic_ns() - self.started_ns) / NS_PER_S
        report = {'ticks': self.ticks, 'elapsed_s': round(elapsed, 3),
                  'rate_hz': round(self.ticks / elapsed, 1) if elapsed > 0 else None,
                  'loop_delay_ticks': self.last_delay,
                  'loop_delay_histogram': {int(d): int(n) for d, n in
                                           enumerate(self.delay_counts) if n}}
        received = int(self.latency_counts.sum())
        if received:
            cumulative = np.cumsum(self.latency_counts) / received
            report['latency_ms'] = {
                name: round(float(np.searchsorted(cumulative, q) + 1) * LATENCY_BIN_NS / 1e6, 3)
                for name, q in (('p50', 0.5), ('p99', 0.99), ('max', 1.0))}
            report['commands'] = received
        if self.answered_ticks:
            report['answered_ticks'] = self.answered_ticks
            report['late_ticks'] = self.answered_ticks - self.in_sequence_ticks
            report['within_one_tick'] = round(self.in_sequence_ticks / self.answered_ticks, 5)
        return report


class JointDriver(Node):
    """The mock joint driver node (see the module docstring)."""

    def __init__(self, node_name='joint_driver', **kwargs):
        """Declare the parameters, build the joint, and start publishing."""
        super().__init__(node_name, **kwargs)
        self.inertia = declare(self, 'inertia', 0.19, 'joint inertia I, kg m^2', 1e-9, 1e6,
                               read_only=True)
        damping = declare(self, 'damping', 0.0, 'physical damping b, Nms/rad', 0.0, 1e6,
                          read_only=True)
        stiffness = declare(self, 'stiffness', 0.0, 'physical stiffness k, Nm/rad', 0.0, 1e9,
                            read_only=True)
        self.period = declare(self, 'period', 0.001, 'sampling period T, s', 1e-6, 1.0,
                              read_only=True)
        self.intrinsic = declare(self, 'intrinsic_delay_ticks', 0,
                                 "the robot's own loop delay, ticks", 0, 1000, read_only=True)
        initial = declare(self, 'initial_position', 0.0, 'start (and reset) angle, rad',
                          read_only=True)
        self.clock_mode = declare(self, 'clock', 'lockstep', 'lockstep | realtime',
                                  read_only=True)
        self.joint_name = declare(self, 'joint_name', 'joint', 'name in joint_states',
                                  read_only=True)
        limits = SafetyLimits(
            position_limit=declare(self, 'position_limit', 3.0, 'brake beyond |theta|, rad',
                                   1e-9, math.inf),
            velocity_limit=declare(self, 'velocity_limit', 20.0,
                                   'brake beyond |theta_dot|, rad/s', 1e-9, math.inf),
            torque_limit=declare(self, 'torque_limit', 200.0, 'brake beyond |tau|, Nm',
                                 1e-9, math.inf))
        self.command_timeout = declare(
            self, 'command_timeout', 0.5,
            'brake if no command for this long (wall time, s; armed by the first command)',
            1e-3, 3600.0)
        declare(self, 'brake_reset', False, 'set true to release the brake (flips back)')
        realism = Realism(
            position_noise=declare(self, 'position_noise', 0.0,
                                   'std dev of measured-position noise, rad', 0.0, 1.0,
                                   read_only=True),
            encoder_resolution=declare(self, 'encoder_resolution', 0.0,
                                       'position quantization, rad (0: off)', 0.0, 1.0,
                                       read_only=True),
            coulomb_friction=declare(self, 'coulomb_friction', 0.0,
                                     'Coulomb friction torque, Nm (0: off)', 0.0, 1e4,
                                     read_only=True),
            seed=declare(self, 'noise_seed', 0, 'seed of the position noise', 0, 2**31 - 1,
                         read_only=True))
        self.stats_interval = declare(self, 'stats_interval', 1.0,
                                      'tick statistics report interval, s', 0.01, 3600.0,
                                      read_only=True)
        joint_names = declare_list(self, 'joint_names', Parameter.Type.STRING_ARRAY,
                                   'joints in joint_states (default: [joint_name])')
        self.joint_names = joint_names or [self.joint_name]
        active = declare(self, 'active_joint', '',
                         "the simulated joint of joint_names ('': the first)", read_only=True)
        self.active_joint = active or self.joint_names[0]
        self.command_interface = declare(self, 'command_interface', 'joint_state',
                                         'joint_state | float64_multi_array', read_only=True)
        if len(set(self.joint_names)) != len(self.joint_names):
            raise ValueError(f'joint_names has repeated names: {self.joint_names}')
        if self.active_joint not in self.joint_names:
            raise ValueError(f'active_joint {self.active_joint!r} is not in joint_names '
                             f'{self.joint_names}')
        self._active = self.joint_names.index(self.active_joint)
        if self.command_interface not in COMMAND_INTERFACES:
            raise ValueError(f'command_interface must be one of {COMMAND_INTERFACES}, '
                             f'got {self.command_interface!r}')
        self._counted = self.command_interface == 'float64_multi_array'
        if self._counted and self.clock_mode != 'lockstep':
            raise ValueError("command_interface 'float64_multi_array' needs clock lockstep "
                             '(the realtime statistics need stamped commands)')
        if self.clock_mode not in CLOCKS:
            raise ValueError(f'clock must be one of {CLOCKS}, got {self.clock_mode!r}')
        if self.clock_mode == 'realtime' and self.intrinsic < 1:
            raise ValueError('realtime needs intrinsic_delay_ticks >= 1 (the transport '
                             'itself takes one tick)')
        self.joint = MockJoint(self.inertia, damping, stiffness, self.period, initial,
                               limits, realism)
        self.add_pre_set_parameters_callback(integers_as_doubles(self))
        self.add_on_set_parameters_callback(validating_callback(lambda name, value: None))
        self.add_post_set_parameters_callback(self._parameters_set)

        self._period_ns = period_ns(self.period)
        self._fifo_length = self.intrinsic if self.clock_mode == 'lockstep' else self.intrinsic - 1
        self._fifo = deque()
        self._clear_fifo()
        self.tick = 0
        self._reset_tick = -1
        self.stats = TickStatistics()
        self._armed = False
        self._reported_braked = False

        count = len(self.joint_names)
        self._state = JointState(name=list(self.joint_names), position=[0.0] * count,
                                 velocity=[0.0] * count, effort=[0.0] * count)
        self._state.position[self._active] = initial
        self._command_names = None
        self._command_index = 0
        self._state_pub = self.create_publisher(JointState, 'joint_states', STATE_QOS)
        self._status_pub = self.create_publisher(String, 'driver_status', STATUS_QOS)
        self._stats_pub = self.create_publisher(String, 'tick_stats', STATS_QOS)
        self.create_service(Trigger, '~/reset_brake', self._reset_service)
        self.create_timer(self.stats_interval, self._report_stats)
        if self.clock_mode == 'lockstep':
            self._clock_msg = Clock()
            self._clock_pub = self.create_publisher(Clock, '/clock', LATCHED_QOS)
            self._t0_ns = 0
            self._waiting_since = None
            self._resent_at = None
            if self._counted:
                self.create_subscription(Float64MultiArray, 'joint_command',
                                         self._on_array_lockstep, LATCHED_QOS)
            else:
                self.create_subscription(JointState, 'joint_command',
                                         self._on_command_lockstep, LATCHED_QOS)
            self.create_timer(min(max(self.command_timeout / 4, 1e-3), RESEND_S), self._watchdog)
        else:
            self._t0_ns = time.time_ns()
            self._published_ns = [0] * 4096
            self._newest = None
            self._newest_arrival = None
            self._previous_stamp_tick = None
            self.create_subscription(JointState, 'joint_command', self._on_command_realtime,
                                     LATCHED_QOS)
            self.create_timer(self.period, self._tick_realtime)
        self._publish_status('start')
        self.get_logger().info(
            f'{self.clock_mode} joint driver: I={self.inertia} kg m^2, b={damping}, '
            f'k={stiffness}, T={self.period} s, intrinsic delay {self.intrinsic} ticks')
        if self.clock_mode == 'lockstep':
            self._publish_state_lockstep()

    # -- shared -------------------------------------------------------------------------

    def _clear_fifo(self):
        self._fifo.clear()
        self._fifo.extend([(0.0, None)] * self._fifo_length)

    def _apply(self, torque, stamp_tick):
        """Return the torque applied over [tick, tick + 1) for a command; record its delay.

        Commands answering states up to the first one after the last reset (their damper
        term spans the reset's jump) are not applied: zero torque.
        """
        if stamp_tick is None:
            return self.joint.check_torque(0.0)
        if not self._counted:
            self.stats.delay(self.tick - stamp_tick)
        if stamp_tick <= self._reset_tick:
            torque = 0.0
        return self.joint.check_torque(torque)

    def _stamp_tick(self, stamp):
        return (stamp_ns(stamp) - self._t0_ns + self._period_ns // 2) // self._period_ns

    def _fill_state(self, effort):
        state = self._state
        active = self._active
        set_stamp(state.header.stamp, self._t0_ns + self.tick * self._period_ns)
        state.position[active] = self.joint.measured_position()
        state.velocity[active] = self.joint.velocity
        state.effort[active] = effort

    def _command_effort(self, msg):
        """Return the active joint's effort of a JointState command (by name, else [0])."""
        if msg.name != self._command_names:
            self._command_names = list(msg.name)
            self._command_index = (msg.name.index(self.active_joint)
                                   if self.active_joint in msg.name else 0)
        return msg.effort[self._command_index]

    def _check_braked(self):
        if self.joint.braked and not self._reported_braked:
            self._reported_braked = True
            self.get_logger().error(f'BRAKE at tick {self.tick}: {self.joint.why}')
            self._publish_status('brake')

    def _publish_status(self, event, **extra):
        joint = self.joint
        status = {'event': event, 'braked': joint.braked, 'why': joint.why, 'tick': self.tick,
                  'stamp': (self._t0_ns + self.tick * self._period_ns) / NS_PER_S,
                  'position': joint.position, 'velocity': joint.velocity,
                  'clock': self.clock_mode, **extra}
        self._status_pub.publish(String(data=json.dumps(status)))

    def reset_brake(self) -> str:
        """Release the brake; return what happened (one line)."""
        if not self.joint.braked:
            return 'not braked'
        why = self.joint.why
        self.joint.reset()
        self._clear_fifo()
        if self.clock_mode == 'lockstep' and self._waiting_since is not None and self._fifo_length:
            # The outstanding state took its entry when it was published: one less, or the
            # loop delay stays one tick longer for the rest of the run.
            self._fifo.popleft()
        # The first state after the reset: tick + 1 in lockstep (state `tick` is out already).
        self._reset_tick = self.tick + (self.clock_mode == 'lockstep')
        self._reported_braked = False
        if self.clock_mode == 'lockstep' and self._waiting_since is not None:
            self._waiting_since = time.monotonic()
        elif self.clock_mode == 'realtime':
            self._armed = False
        message = (f'brake released (was: {why}); joint at rest at '
                   f'{self.joint.initial_position} rad')
        self.get_logger().info(message)
        self._publish_status('reset', previous_why=why)
        return message

    def _reset_service(self, request, response):
        response.message = self.reset_brake()
        response.success = True
        return response

    def _parameters_set(self, parameters):
        for parameter in parameters:
            name, value = parameter.name, parameter.value
            if name in ('position_limit', 'velocity_limit', 'torque_limit'):
                self.joint.limits = replace(self.joint.limits, **{name: value})
            elif name == 'command_timeout':
                self.command_timeout = value
            elif name == 'brake_reset' and value:
                self.reset_brake()
                self.set_parameters([Parameter('brake_reset', value=False)])

    def _report_stats(self):
        report = {'clock': self.clock_mode, 'braked': self.joint.braked,
                  'intrinsic_delay_ticks': self.intrinsic, **self.stats.report()}
        self._stats_pub.publish(String(data=json.dumps(report)))
        summary = (f"tick stats: {report['ticks']} ticks, {report['rate_hz']} ticks/s, "
                   f"loop delay {report['loop_delay_ticks']} ticks")
        if 'within_one_tick' in report:
            latency = report.get('latency_ms', {})
            summary += (f", {100 * report['within_one_tick']:.2f} % within one tick, "
                        f"{report['late_ticks']} late, latency p50/p99/max "
                        f"{latency.get('p50')}/{latency.get('p99')}/{latency.get('max')} ms")
        self.get_logger().info(summary)

    # -- lockstep -----------------------------------------------------------------------

    def _publish_state_lockstep(self):
        if self._fifo_length:
            torque, stamp_tick = self._fifo.popleft()
            self._torque = self._apply(torque, stamp_tick)
            self._check_braked()
            effort = self._torque
        else:
            effort = math.nan
        self._fill_state(effort)
        set_stamp(self._clock_msg.clock, self.tick * self._period_ns)
        self._clock_pub.publish(self._clock_msg)
        self._state_pub.publish(self._state)
        self._waiting_since = time.monotonic()

    def _on_command_lockstep(self, msg):
        stamp_tick = self._stamp_tick(msg.header.stamp)
        if self._waiting_since is None or stamp_tick > self.tick:
            return  # answers no outstanding state (an extra, or one from another run)
        self._step_lockstep(self._command_effort(msg), stamp_tick)

    def _on_array_lockstep(self, msg):
        if self._waiting_since is None:
            return  # answers no outstanding state (an extra)
        if len(msg.data) != len(self.joint_names):
            self.joint.brake(f'command has {len(msg.data)} efforts, expected one per '
                             f'joint_names entry ({len(self.joint_names)})')
            torque = 0.0
        else:
            torque = msg.data[self._active]
        # Counted, not stamped: this is the answer to the outstanding state `tick`.
        self._step_lockstep(torque, self.tick)

    def _step_lockstep(self, torque, stamp_tick):
        """Take the answer to the outstanding state, step the joint, publish the next state."""
        self._waiting_since = None
        self._resent_at = None
        self._armed = True
        self._fifo.append((torque, stamp_tick))
        if not self._fifo_length:
            self._torque = self._apply(*self._fifo.popleft())
        self.joint.step(self._torque)
        self.tick += 1
        self.stats.ticks += 1
        self._check_braked()
        self._publish_state_lockstep()

    def _watchdog(self):
        since = self._waiting_since
        if since is None:
            return
        now = time.monotonic()
        if now - (self._resent_at or since) > RESEND_S:
            self._state_pub.publish(self._state)  # harmless: the delay node drops re-sends
            self._resent_at = now
        if (self._armed and not self.joint.braked and now - since > self.command_timeout):
            self.joint.brake(f'no command within command_timeout {self.command_timeout:g} s '
                             f'(lockstep, waiting for the answer to tick {self.tick})')
            self._check_braked()

    # -- realtime -----------------------------------------------------------------------

    def _on_command_realtime(self, msg):
        now = time.time_ns()
        stamp_tick = self._stamp_tick(msg.header.stamp)
        self._newest = (self._command_effort(msg), stamp_tick)
        self._newest_arrival = now
        if 0 <= self.tick - stamp_tick < len(self._published_ns):
            self.stats.latency(now - self._published_ns[stamp_tick % len(self._published_ns)])

    def _tick_realtime(self):
        stats = self.stats
        newest = self._newest
        if newest is None:
            command = (0.0, None)
        else:
            command = newest
            stamp_tick = newest[1]
            stats.answered_ticks += 1
            previous = self._previous_stamp_tick
            if stamp_tick != previous:
                if previous is None or stamp_tick == previous + 1:
                    stats.in_sequence_ticks += 1
                self._previous_stamp_tick = stamp_tick
                self._armed = True
            elif (self._armed and not self.joint.braked and
                  time.time_ns() - self._newest_arrival > self.command_timeout * NS_PER_S):
                self.joint.brake(f'no fresh command within command_timeout '
                                 f'{self.command_timeout:g} s (realtime)')
        self._fifo.append(command)
        torque = self._apply(*self._fifo.popleft())
        self._fill_state(torque)
        self._state_pub.publish(self._state)
        self._published_ns[self.tick % len(self._published_ns)] = time.time_ns()
        self.joint.step(torque)
        self.tick += 1
        stats.ticks += 1
        self._check_braked()


def main(args=None):
    """Run the joint driver (console script ``joint_driver``)."""
    return run_nodes([JointDriver], args, prog='joint_driver')


if __name__ == '__main__':
    raise SystemExit(main())
