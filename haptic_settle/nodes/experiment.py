r"""Step-excitation experiment node: the paper's Sect. VI.A protocol, recorded to an MCAP bag.

Run on the robot or the mock::

    ros2 run haptic_settle experiment --ros-args --params-file config/lwr_joint5.yaml \\
        -p bag:=lwr_d2 -p damping_list:='[10.0, 20.0]'

The logic lives in :mod:`haptic_settle.experiment`; this node moves messages: it records
the loop's topics to the bag, sets the loop's parameters through their services, applies
the step on ``excitation``, paces a lockstep loop and publishes each trial on ``trials``
(docs/CONTRACT.md, The trials topic, Bag layout, Leaving the loop as found). A change of
the loop it did not make ends the attempt under way (:mod:`haptic_settle.experiment.watch`).
Every parameter is read-only (docs/CONTRACT.md, Parameters). Exit codes: 0 done, 1 not
started, 2 bad input, 3 stopped early (the reason on the last line), 4 done with safety
stops, 5 done with trials never judged, 130 interrupted.
"""

import json
import math
from pathlib import Path
import sys
import time

from haptic_settle.experiment.actions import DELAY, DRIVER, Excite, SetParameters, WALL
from haptic_settle.experiment.calls import CallQueue
from haptic_settle.experiment.parameters import make_runner, PARAMETERS
from haptic_settle.experiment.restore import sidecar_path
from haptic_settle.experiment.resume import open_bag
from haptic_settle.experiment.session import Session, WAIT_NOTICE_S
from haptic_settle.experiment.watch import ParameterWatch
from haptic_settle.experiment.worker import in_worker_thread
from haptic_settle.nodes import cdr
from haptic_settle.nodes.common import (
    declare_parameters,
    PACE_EVERY,
    PACE_QOS,
    set_stamp,
    STATUS_QOS,
)
from haptic_settle.nodes.loop_keeper import LoopKeeper, set_request
from haptic_settle.nodes.remote_parameters import fully_qualified
from haptic_settle.nodes.runtime import run
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import SetParameters as SetParametersService
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    qos_profile_parameter_events,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header, String

RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""QoS of the recording subscriptions: reliable with a deep queue (nothing is dropped
while a trial ends or a service answer is handled)."""
EXCITATION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
NODES = {WALL: 'wall_node', DELAY: 'delay_node', DRIVER: 'driver_node'}
TOPICS = ('joint_states', 'joint_command', 'trials')
"""The topics of the run (relative names) whose graph names the ``config`` record holds."""
EXCITATION_REFRESH_S = 0.25
"""The excitation in force, if not 0, is re-sent this often (s of wall time)."""
CALL_RESEND_S = 2.0
"""An unanswered parameter change is asked again this often (s; haptic_settle.experiment.calls)."""


class Experiment(Node):
    """The experiment node (see the module docstring)."""

    def __init__(self, node_name='experiment', **kwargs):
        """Declare the parameters, open the bag and wait for the loop's services."""
        super().__init__(node_name, **kwargs)
        self.config = p = declare_parameters(self, PARAMETERS)
        self.runner = runner = make_runner(p, compute=in_worker_thread)
        self._parameter_clients = {
            target: self.create_client(SetParametersService, f'{p[name]}/set_parameters')
            for target, name in NODES.items()}
        path = Path(p['bag'])
        self.watch = ParameterWatch()
        """Which changes of the wall's and delay node's trial parameters are this run's."""
        self._watched = {fully_qualified(self, p[NODES[target]]): target
                         for target in self.watch.names}
        self.keeper = LoopKeeper(self, self._parameter_clients,
                                 {target: p[name] for target, name in NODES.items()},
                                 sidecar_path(path), p['service_timeout'], self._fail,
                                 CALL_RESEND_S, sent=self._sent)
        topics = self._topics = {name: self.resolve_topic_name(name) for name in TOPICS}
        opened = open_bag(path, p['resume'], runner, self.get_fully_qualified_name(), p, topics)
        log = self.get_logger()
        log.info(f'recording to {path}' if opened.replayed is None else
                 f'resuming {path}: {opened.replayed} trials done, going on with trial '
                 f'{opened.replayed}')
        self.session = Session(runner, opened, log.info, log.warning)
        self._calls = CallQueue(CALL_RESEND_S, p['service_timeout'])
        self._futures = {}
        self._closing = False
        """The parameter change in flight to each node -> the future of its last request."""
        self._state_seen = self._created = time.monotonic()
        self._said_missing = -math.inf
        self._excitation = 0.0
        self.failure = None
        """Why the run could not start (the loop could not be read or restored)."""
        self.finished = Future()
        self._excitation_pub = self.create_publisher(Float64, 'excitation', EXCITATION_QOS)
        self._trials_pub = self.create_publisher(String, 'trials', STATUS_QOS)
        self._pace_pub = self.create_publisher(Header, 'pace', PACE_QOS)
        self._pace = Header(frame_id=self.get_fully_qualified_name())
        self._taken = [-1, -1, 0]
        """Newest state and command stamps taken (ns), states since the last pace report."""
        self._paced_ns = -1
        if opened.config is not None:  # latched: a recorder of the topics gets it too
            self._trials_pub.publish(String(data=json.dumps(opened.config)))
        self._joint = cdr.NamedJoint(p['joint_name'])
        subscriptions = [(JointState, 'joint_states', self._on_state, RECORD_QOS),
                         (JointState, 'joint_command', self._on_command, RECORD_QOS),
                         (String, 'driver_status', self._on_driver_status, STATUS_QOS)]
        if p['record_delayed_states']:
            subscriptions.append((JointState, 'delayed_joint_states', self._on_delayed,
                                  RECORD_QOS))
        self._recording = [  # none is taken once the bag is closed
            self.create_subscription(kind, topic, lambda raw, take=callback: None
                                     if self.session.closed else take(raw), qos, raw=True)
            for kind, topic, callback, qos in subscriptions]
        self.create_subscription(ParameterEvent, '/parameter_events', self._on_parameter_event,
                                 qos_profile_parameter_events)
        self.create_timer(0.05, self._housekeeping)
        self.create_timer(EXCITATION_REFRESH_S, self._refresh_excitation)

    def _on_state(self, raw):
        self._state_seen = time.monotonic()
        try:
            fields = self._joint.fields(raw)
        except ValueError as error:  # no joint to run on: end the run, say why
            if not self.finished.done():
                self.finished.set_exception(error)
            return
        self._execute(self.session.state(raw, fields))
        taken = self._taken
        taken[0] = fields[0]
        taken[2] += 1
        if taken[2] >= PACE_EVERY:
            self._report_pace()

    def _on_command(self, raw):
        stamp_ns, _, _, effort = cdr.joint_state_fields(raw)
        self._taken[1] = stamp_ns
        self._execute(self.session.command(raw, stamp_ns, effort))

    def _report_pace(self):
        """Tell a lockstep driver how far the recording has got (haptic_settle.loop.pace).

        The newest state taken, or the newest wall command if that is older (the two topics
        may lag each other); only states once no stamped command has come.
        """
        state_ns, command_ns, _ = self._taken
        self._taken[2] = 0
        paced = state_ns if command_ns < 0 else min(state_ns, command_ns)
        if paced < 0 or paced == self._paced_ns:
            return
        self._paced_ns = paced
        set_stamp(self._pace.stamp, paced)
        self._pace_pub.publish(self._pace)

    def _on_parameter_event(self, event):
        """Take a parameter event: a change of the loop's trial parameters by someone else."""
        node = self._watched.get(event.node)
        if node is None or self._closing:
            return
        names = self.watch.names[node]
        declared = {p.name: parameter_value_to_python(p.value) for p in event.new_parameters
                    if p.name in names}
        changed = {p.name: parameter_value_to_python(p.value)
                   for p in event.changed_parameters if p.name in names}
        why = self.watch.event(node, event.node, changed, declared)
        if why and self.session.started:   # before: the loop starting up, read at the start
            self.get_logger().warning(why)
            self._execute(self.runner.on_foreign(why))

    def _sent(self, action):
        """Note a request of this run to a loop node (its parameter events are its own)."""
        self.watch.sent(action.node, action.values)

    def _on_delayed(self, raw):
        self.session.delayed_state(raw, cdr.joint_state_fields(raw)[0])

    def _on_driver_status(self, raw):
        self._execute(self.session.driver_status(raw, deserialize_message(raw, String).data))

    def _housekeeping(self):
        """Start once the services answer; time out unanswered parameter calls; pace."""
        if self._closing:
            return
        self._report_pace()
        if self.session.started is not True:
            missing = self._missing_for_start()
            if self.failure is not None:
                return
            if not missing:
                for node, values in self.keeper.guard.found.items():
                    self.watch.found(node, values)
                self._execute(self.session.start())
                self._state_seen = time.monotonic()
            elif time.monotonic() - self._created > self.config['service_timeout']:
                self._fail('the run did not start within service_timeout '
                           f"{self.config['service_timeout']:g} s: no {missing}")
            elif time.monotonic() - self._said_missing >= WAIT_NOTICE_S:
                self._said_missing = time.monotonic()
                self.get_logger().info(f'waiting for {missing} before the first trial')
            return
        self.session.tell_waiting()
        silent = time.monotonic() - self._state_seen
        if silent > self.config['loop_timeout'] and not self.finished.done():
            self.session.lose(round(silent, 1), self.config['bag'])
            self.finished.set_result(True)
            return
        given_up, to_send = self._calls.due(time.monotonic())
        for action in to_send:
            self._send(action)            # an answer lost to discovery: ask again
        for action in given_up:
            self._futures.pop(action).cancel()
            self._execute(self.runner.on_parameters(
                action, False, f'no answer within {self.config["service_timeout"]} s'))

    def _missing_for_start(self) -> str:
        """Return what the run still needs to start ('' for nothing), in a few words."""
        waiting = [name for target, name in NODES.items()
                   if not self._parameter_clients[target].service_is_ready()]
        if waiting or not self.keeper.services_ready:
            nodes = ', '.join(self.config[name] for name in waiting or NODES.values())
            return f'parameter services of the loop ({nodes})'
        if not self.keeper.prepare():
            return 'answer to reading (or restoring) the loop values'
        if not self._excitation_pub.get_subscription_count():
            return 'subscriber of excitation (the wall)'
        if not self.session.ready(self._command_publishers()):
            return ('wall command (joint_command) yet' if self.session.past_bag else
                    'joint state after the end of the bag (joint_states) yet')
        return ''

    def _command_publishers(self) -> int:
        """Count the publishers of stamped commands (``JointState``) on the command topic."""
        return sum(info.topic_type == 'sensor_msgs/msg/JointState' for info in
                   self.get_publishers_info_by_topic(self._topics['joint_command']))

    def _execute(self, actions):
        """Execute the runner's actions in order; end the run once it is done."""
        if self._closing:
            return  # the way out: nothing may change the loop after (or during) its restore
        for action in actions:
            if isinstance(action, SetParameters):
                self._set_parameters(action)
            elif isinstance(action, Excite):
                self._excitation = action.torque
                message = Float64(data=float(action.torque))
                self._excitation_pub.publish(message)
                self.session.excitation(serialize_message(message))
            else:
                self._trials_pub.publish(String(data=self.session.write(action)))
        if self.session.finish(self._calls.pending, self.config['bag']) and \
                not self.finished.done():
            self.finished.set_result(True)

    def _set_parameters(self, action):
        for call in self._calls.submit(action, time.monotonic()):
            self._send(call)

    def _send(self, action):
        """Send (again) the request of the change in flight to a node; the first answer counts."""
        self._sent(action)
        future = self._parameter_clients[action.node].call_async(set_request(action.values))
        self._futures[action] = future
        future.add_done_callback(lambda f, a=action: self._answered(a, f))

    def _answered(self, action, future):
        if self._closing or not self._calls.is_flying(action) or future.cancelled():
            return
        del self._futures[action]
        for call in self._calls.answered(action, time.monotonic()):
            self._send(call)
        refused = [r.reason for r in future.result().results if not r.successful]
        if refused:
            self.watch.refused(action.node, action.values)
        self._execute(self.runner.on_parameters(action, not refused, '; '.join(refused)))

    def _refresh_excitation(self):
        if self._excitation:
            self._excitation_pub.publish(Float64(data=float(self._excitation)))

    def close(self):
        """Remove the excitation, restore the loop as found, close the bag (every way out).

        The runner acts no more from here on (its answers and actions are dropped).  The
        restore goes out on the clients of the runner's changes, after them: each client's
        requests reach its node in the order sent (one DDS writer, reliable), so a change
        still travelling (or re-sent) lands before the restore, never after it.
        """
        self._closing = True
        for subscription in self._recording:
            self.destroy_subscription(subscription)
        self.destroy_publisher(self._pace_pub)  # the loop waits for this recording no more
        self._excitation = 0.0
        self._excitation_pub.publish(Float64(data=0.0))
        self.keeper.restore()
        self._excitation_pub.wait_for_all_acked(Duration(seconds=1.0))
        self.session.close()

    def _fail(self, why):
        self.failure = why
        self.get_logger().error(f'not started: {why}')
        if not self.finished.done():
            self.finished.set_result(False)


def main(args=None):
    """Run the experiment (console script ``experiment``); the exit codes: module docstring."""
    def experiment(runtime):
        node = runtime.add(Experiment, on_exit=Experiment.close)
        code = runtime.spin(node.finished, stay=not node.config['exit_when_done'])
        if node.failure:
            return 1
        if node.finished.done():
            node.finished.result()  # raises why the run could not go on (one line, exit 2)
        return code or node.session.exit_code
    return run(experiment, args, prog='experiment', nodes=[Experiment])


if __name__ == '__main__':
    sys.exit(main())
