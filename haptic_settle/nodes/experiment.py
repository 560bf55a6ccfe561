"""Step-excitation experiment node: the paper's Sect. VI.A protocol, recorded to an MCAP bag.

``ros2 run haptic_settle experiment --ros-args --params-file config/lwr_joint5.yaml``.
The logic lives in :mod:`haptic_settle.experiment`; this node moves messages: it records
the loop's topics, sets the loop's parameters, applies the steps, paces a lockstep loop and
publishes each trial on ``trials``; a change of the loop it did not make ends the attempt
under way (:mod:`haptic_settle.experiment.watch`). docs/CONTRACT.md gives the topics, the
bag layout and the (read-only) parameters. Exit codes: 0 done, 1 not started, 2 bad input,
3 stopped early (the reason on the last line), 4 done with safety stops, 5 done with trials
never judged, 130 interrupted.
"""

import json
from pathlib import Path
import sys

from haptic_settle.experiment.actions import DELAY, DRIVER, Excite, SetParameters, WALL
from haptic_settle.experiment.calls import CALL_RESEND_S, CallQueue, Requests
from haptic_settle.experiment.parameters import make_runner, PARAMETERS
from haptic_settle.experiment.restore import sidecar_path
from haptic_settle.experiment.resume import open_bag
from haptic_settle.experiment.session import Session
from haptic_settle.experiment.startup import Startup
from haptic_settle.experiment.watch import ParameterWatch
from haptic_settle.experiment.worker import in_worker_thread
from haptic_settle.nodes import cdr
from haptic_settle.nodes.common import (
    declare_parameters,
    EXCITATION_QOS,
    PACE_QOS,
    RECORD_QOS,
    STATUS_QOS,
)
from haptic_settle.nodes.loop_keeper import LoopKeeper, set_request
from haptic_settle.nodes.pacing import PaceSender
from haptic_settle.nodes.remote_parameters import event_values, fully_qualified
from haptic_settle.nodes.runtime import run
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import SetParameters as SetParametersService
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import qos_profile_parameter_events
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header, String

NODES = {WALL: 'wall_node', DELAY: 'delay_node', DRIVER: 'driver_node'}
TOPICS = ('joint_states', 'joint_command', 'trials')
"""The topics of the run (relative names) whose graph names the ``config`` record holds."""
EXCITATION_REFRESH_S = 0.25
"""The excitation in force, if not 0, is re-sent this often (s of wall time)."""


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
        self._requests = Requests(
            CallQueue(CALL_RESEND_S, p['service_timeout']),
            lambda action: self._parameter_clients[action.node].call_async(
                set_request(action.values)),
            self._sent, lambda action, ok, why: self._execute(
                self.runner.on_parameters(action, ok, why)),
            lambda action: self.watch.refused(action.node, action.values))
        self._closing = False
        self._startup = Startup(p['service_timeout'], p['loop_timeout'], log.info)
        self._excitation = 0.0
        self.failure = None
        """Why the run could not start (the loop could not be read or restored)."""
        self.finished = Future()
        self._excitation_pub = self.create_publisher(Float64, 'excitation', EXCITATION_QOS)
        self._trials_pub = self.create_publisher(String, 'trials', STATUS_QOS)
        # Lockstep time waits while the schedule computes (docs/CONTRACT.md, Clocks).
        self._pace = PaceSender(self.create_publisher(Header, 'pace', PACE_QOS),
                                self.get_fully_qualified_name(), lambda: runner.computing)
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
        self._startup.state()
        try:
            fields = self._joint.fields(raw)
        except ValueError as error:  # no joint to run on: end the run, say why
            if not self.finished.done():
                self.finished.set_exception(error)
            return
        self._execute(self.session.state(raw, fields))
        self._pace.state(fields[0])

    def _on_command(self, raw):
        stamp_ns, _, _, effort = cdr.joint_state_fields(raw)
        self._pace.command(stamp_ns)
        self._execute(self.session.command(raw, stamp_ns, effort))

    def _on_parameter_event(self, event):
        """Take a parameter event: a change of the loop's trial parameters by someone else."""
        node = self._watched.get(event.node)
        if node is None or self._closing:
            return
        why = self.watch.event(node, event.node, *event_values(event))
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
        if self.runner.computing:     # the loop is held: its silence meanwhile is ours
            self._startup.state()
        self._pace.send()             # held, or (its computation done) going on
        if self.session.started is not True:
            missing = self._missing_for_start()
            if self.failure is not None:
                return
            if not missing:
                for node, values in self.keeper.guard.found.items():
                    self.watch.found(node, values)
                self._execute(self.session.start())
                self._startup.state()
            else:
                why = self._startup.missing(missing)
                if why:
                    self._fail(why)
            return
        self.session.tell_waiting()
        silent = self._startup.lost()
        if silent is not None and not self.finished.done():
            self.session.lose(round(silent, 1), self.config['bag'])
            self.finished.set_result(True)
            return
        self._requests.due()

    def _missing_for_start(self) -> str:
        """Return what the run still needs to start ('' for nothing), in a few words."""
        missing = self.keeper.missing()
        if missing:
            return missing
        if not self._excitation_pub.get_subscription_count():
            return 'subscriber of excitation (the wall)'
        # the publishers of stamped commands (JointState) on the command topic
        stamped = sum(info.topic_type == 'sensor_msgs/msg/JointState' for info in
                      self.get_publishers_info_by_topic(self._topics['joint_command']))
        if not self.session.ready(stamped):
            return ('wall command (joint_command) yet' if self.session.past_bag else
                    'joint state after the end of the bag (joint_states) yet')
        return ''

    def _execute(self, actions):
        """Execute the runner's actions in order; end the run once it is done."""
        if self._closing:
            return  # the way out: nothing may change the loop after (or during) its restore
        for action in actions:
            if isinstance(action, SetParameters):
                self._requests.submit(action)
            elif isinstance(action, Excite):
                self._excitation = action.torque
                message = Float64(data=float(action.torque))
                self._excitation_pub.publish(message)
                self.session.excitation(serialize_message(message))
            else:
                self._trials_pub.publish(String(data=self.session.write(action)))
        if self.session.finish(self._requests.pending, self.config['bag']) and \
                not self.finished.done():
            self.finished.set_result(True)

    def _refresh_excitation(self):
        if self._excitation:
            self._excitation_pub.publish(Float64(data=float(self._excitation)))

    def close(self):
        """Remove the excitation, restore the loop as found, close the bag (every way out).

        The runner acts no more.  The restore goes out on the clients of the runner's
        changes, after them (one reliable DDS writer each): a change still travelling
        lands before the restore, never after it.
        """
        self._closing = self._requests.closed = True
        for subscription in self._recording:
            self.destroy_subscription(subscription)
        self.destroy_publisher(self._pace.publisher)  # the loop waits for it no more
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
