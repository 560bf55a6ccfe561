"""A watcher on the robot PC of the two-host tests: what the joint and the wall do there.

Run inside the robot's namespaces (test/two_hosts.py); it writes one JSON object per line
on stdout, each with ``t``, the monotonic time (s; one clock for every namespace of the
machine, so comparable with the test's ``time.monotonic()``):

- ``{"kind": "excitation", "value": Nm}``: an ``excitation`` message of another value than
  the one before (the experiment's, from the workstation);
- ``{"kind": "trial", "trial": n, "attempt": a, "repeated": bool, "verdict": str}``: a trial
  record on ``trials``;
- ``{"kind": "status", "event": str, "braked": bool, "why": str}``: a ``driver_status``;
- ``{"kind": "graph", "nodes": [...], "state_readers": n}`` every second: the nodes seen
  (both hosts) and the subscriptions of ``joint_states`` (this watcher's included);
- ``{"kind": "joint", "stamp": ns, "position": rad, "velocity": rad/s, "effort": Nm,
  "command": Nm, "states": n}`` every ``--every`` s: the newest joint state, the newest wall
  command's torque, and the states received so far.

Usage: ``python test/robot_monitor.py [--ros-args -p every:=0.05]``; ends on SIGINT, as the
package's nodes do (:func:`haptic_settle.nodes.runtime.run_nodes`).
"""

import json
import sys
import time

from haptic_settle.nodes import cdr
from haptic_settle.nodes.common import declare_parameters, STATUS_QOS
from haptic_settle.nodes.runtime import run_nodes
from haptic_settle.records.parameters import ParameterSpec
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def emit(kind, **fields):
    """Write one line: ``kind``, the monotonic time and ``fields``."""
    print(json.dumps({'kind': kind, 't': time.monotonic(), **fields}), flush=True)


EVERY = ParameterSpec('every', 0.05, 'a joint line every, s', 0.001, 10.0)


class RobotMonitor(Node):
    """Subscribe to the loop's topics on the robot; write what happens (module docstring)."""

    def __init__(self):
        super().__init__('robot_monitor')
        every = declare_parameters(self, (EVERY,))['every']
        self._state = None
        self._command = None
        self._states = 0
        self._excitation = 0.0
        self.create_subscription(JointState, 'joint_states', self._on_state, RELIABLE, raw=True)
        self.create_subscription(JointState, 'joint_command', self._on_command, RELIABLE,
                                 raw=True)
        self.create_subscription(Float64, 'excitation', self._on_excitation, RELIABLE)
        self.create_subscription(String, 'trials', self._on_trial, STATUS_QOS)
        self.create_subscription(String, 'driver_status', self._on_status, STATUS_QOS)
        self.create_timer(every, self._report)
        self.create_timer(1.0, self._report_graph)
        emit('start')

    def _on_state(self, raw):
        self._state = cdr.joint_state_fields(raw)
        self._states += 1

    def _on_command(self, raw):
        self._command = cdr.joint_state_fields(raw)[3]

    def _on_excitation(self, msg):
        if msg.data != self._excitation:
            self._excitation = msg.data
            emit('excitation', value=msg.data)

    def _on_trial(self, msg):
        record = json.loads(msg.data)
        if 'event' not in record:
            emit('trial', **{key: record.get(key) for key in
                             ('trial', 'attempt', 'repeated', 'verdict', 'K', 'B')})

    def _on_status(self, msg):
        status = json.loads(msg.data)
        emit('status', event=status.get('event'), braked=status.get('braked'),
             why=status.get('why'))

    def _report_graph(self):
        emit('graph', nodes=sorted(self.get_node_names()),
             state_readers=self.count_subscribers('joint_states'))

    def _report(self):
        if self._state is not None:
            stamp, position, velocity, effort = self._state
            emit('joint', stamp=stamp, position=position, velocity=velocity,
                 effort=effort if effort == effort else None, command=self._command,
                 states=self._states)


def main(args=None):
    """Run the monitor until SIGINT."""
    return run_nodes([RobotMonitor], args, prog='robot_monitor')


if __name__ == '__main__':
    sys.exit(main())
