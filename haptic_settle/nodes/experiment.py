r"""Step-excitation experiment node: the paper's Sect. VI.A protocol, recorded to an MCAP bag.

Run on the robot or the mock::

    ros2 run haptic_settle experiment --ros-args --params-file config/lwr_joint5.yaml \\
        -p bag:=lwr_d2 -p damping_list:='[10.0, 20.0]'

``mode``: ``protocol`` (the paper's staircase), ``grid`` (a K x B grid) or ``adaptive``
(probe, estimate the plant, let the theory predict the optimum, search around it on
the measured C*: :mod:`haptic_settle.experiment.adaptive`; ``-p mode:=adaptive
-p added_delays_ticks:='[0, 1, 2]'``).

Logic lives in :mod:`haptic_settle.experiment.protocol` (schedules and the trial state machine),
:mod:`haptic_settle.experiment.adaptive` and :mod:`haptic_settle.bag.writer` (crash-safe bag);
this node only moves messages:

- subscribes (``raw=True``, reliable, deep queue, so no sample is lost) ``joint_states``,
  ``joint_command`` (and ``delayed_joint_states`` if ``record_delayed_states``) and
  ``driver_status``; every message goes to the bag unchanged, log time = header stamp;
- sets the wall's ``stiffness``/``damping``/``setpoint``, the delay node's
  ``delay_ticks`` and the driver's ``brake_reset`` through their
  ``rcl_interfaces/srv/SetParameters`` services, and waits for each answer before the
  trial goes on (a refusal is the trial's verdict ``refused``);
- publishes ``excitation`` (std_msgs/Float64, Nm; also recorded) and, per finished
  trial, ``trials`` (JSON; docs/CONTRACT.md, The trials topic), logging progress (trial N of M,
  elapsed, time left, verdict counts); the adaptive schedule's reports (one per delay:
  predicted and measured optimum, trials) go to ``trials`` and the bag as
  ``{"event": "adaptive", ...}``.

The bag (parameter ``bag``) gets a first ``/trials`` record ``{"event": "config", ...}``
with every parameter, then one record per finished trial; it is checkpointed after each
trial, so a SIGINT, SIGTERM or SIGKILL leaves a readable bag with every finished trial,
and ``resume:=true`` continues after the last finished trial of that bag.  The node
exits when the schedule is done (``exit_when_done``).
"""

import json
import math
import struct
import sys
import time
from pathlib import Path

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.srv import SetParameters as SetParametersService
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String

from haptic_settle.analysis.measure import measure_trial
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
from haptic_settle.bag.writer import BagError, BagWriter, read_trials
from haptic_settle.experiment.adaptive import AdaptiveSchedule, SearchSettings
from haptic_settle.experiment.protocol import (
    DELAY,
    DRIVER,
    WALL,
    Excite,
    Finished,
    GridSchedule,
    Report,
    Runner,
    SetParameters,
    StaircaseSchedule,
    TrialSettings,
    park_gains,
    progress_line,
)
from haptic_settle.nodes.common import STATUS_QOS, declare, make_executor

RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""QoS of the recording subscriptions: reliable with a deep queue (nothing is dropped
while a trial ends or a service answer is handled)."""
EXCITATION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
MODES = ('protocol', 'grid', 'adaptive')
NODES = {WALL: 'wall_node', DELAY: 'delay_node', DRIVER: 'driver_node'}
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_F64 = struct.Struct('<d')


def joint_state_fields(raw: bytes) -> tuple[int, float, float, float]:
    """Return (stamp ns, position[0], velocity[0], effort[0]) of a CDR JointState.

    A walk over the CDR layout (little endian; alignment relative to the payload after
    the 4-byte encapsulation header): stamp, frame_id, name[], position[], velocity[],
    effort[].  It takes ~2 us where a full deserialization takes ~40 us (rosbags) to
    ~65 us (rclpy), which matters at several thousand states per second.  A missing
    value (empty array) reads as NaN.
    """
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    offset = 12
    offset += 4 + _U32.unpack_from(raw, offset)[0]          # frame_id
    offset = (offset + 3) & ~3
    names = _U32.unpack_from(raw, offset)[0]
    offset += 4
    for _ in range(names):
        offset += 4 + _U32.unpack_from(raw, offset)[0]
        offset = (offset + 3) & ~3
    values = []
    for _ in range(3):                                      # position, velocity, effort
        offset = (offset + 3) & ~3
        count = _U32.unpack_from(raw, offset)[0]
        offset += 4
        if count:
            offset += (4 - offset) % 8                      # 8-aligned in the payload
            values.append(_F64.unpack_from(raw, offset)[0])
            offset += 8 * count
        else:
            values.append(math.nan)
    return sec * 1_000_000_000 + nanosec, values[0], values[1], values[2]


class Experiment(Node):
    """The experiment node (see the module docstring)."""

    def __init__(self, node_name='experiment', **kwargs):
        """Declare the parameters, open the bag and wait for the loop's services."""
        super().__init__(node_name, **kwargs)
        p = self._declare_parameters()
        self.config = p
        settings = TrialSettings(
            tau0=p['tau0'], threshold=p['threshold'], hold_ticks=p['hold_ticks'],
            hold_fraction=p['hold_fraction'], trial_ticks=p['trial_ticks'],
            divergence=p['divergence'], rest_ticks=p['rest_ticks'],
            rest_tolerance=p['rest_tolerance'], rest_timeout_ticks=p['rest_timeout_ticks'],
            onset_timeout_ticks=p['onset_timeout_ticks'], period=p['period'],
            intrinsic_delay_ticks=None if p['intrinsic_delay_ticks'] < 0
            else p['intrinsic_delay_ticks'])

        def gains(total_delay):
            if p['park_stiffness'] > 0.0 and p['park_damping'] > 0.0:
                return p['park_stiffness'], p['park_damping']
            return park_gains(p['inertia'], p['period'], total_delay, p['plant_damping'],
                              p['plant_stiffness'])

        if p['mode'] == 'protocol':
            schedule = StaircaseSchedule(p['added_delays_ticks'], p['damping_list'],
                                         p['K_coarse_step'], p['refine_fraction'], p['K_max'])
        elif p['mode'] == 'grid':
            schedule = GridSchedule(p['added_delays_ticks'], p['grid_K_list'], p['grid_B_list'])
        elif p['mode'] == 'adaptive':
            intrinsic = settings.intrinsic_delay_ticks
            schedule = AdaptiveSchedule(
                p['added_delays_ticks'],
                gains((intrinsic or 0) + min(p['added_delays_ticks'] or [0])), p['period'],
                p['threshold'],
                SearchSettings(probes=p['adaptive_probes'], safety_margin=p['safety_margin'],
                               patience=p['patience'],
                               max_trials_per_delay=p['max_trials_per_delay'],
                               initial_step=p['search_step'], min_step=p['search_min_step']),
                intrinsic, p['K_max'])
        else:
            raise ValueError(f"mode must be one of {MODES}, got {p['mode']!r}")

        self.runner = Runner(schedule, settings, gains)
        self.bag = self._open_bag(Path(p['bag']), p['resume'])
        self._resume_after_ns = self._last_end_ns
        self._parameter_clients = {target: self.create_client(SetParametersService,
                                                    f"{p[name]}/set_parameters")
                         for target, name in NODES.items()}
        self._calls = {}
        self._excitation = 0.0
        self._last_stamp = 0
        self._started = None
        self._driver_braked = False
        self.finished = Future()
        self._excitation_pub = self.create_publisher(Float64, 'excitation', EXCITATION_QOS)
        self._trials_pub = self.create_publisher(String, 'trials', STATUS_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_state, RECORD_QOS,
                                 raw=True)
        self.create_subscription(JointState, 'joint_command', self._on_command, RECORD_QOS,
                                 raw=True)
        if p['record_delayed_states']:
            self.create_subscription(
                JointState, 'delayed_joint_states',
                lambda raw: self._record('/delayed_joint_states', raw), RECORD_QOS, raw=True)
        self.create_subscription(String, 'driver_status', self._on_driver_status, STATUS_QOS,
                                 raw=True)
        self.create_timer(0.05, self._housekeeping)

    def _declare_parameters(self) -> dict:
        def array(name, default, description):
            kind = (Parameter.Type.INTEGER_ARRAY if isinstance(default[0], int)
                    else Parameter.Type.DOUBLE_ARRAY)
            descriptor = ParameterDescriptor(description=description, type=kind.value)
            return list(self.declare_parameter(name, default, descriptor).value)

        inf = math.inf
        return {
            'mode': declare(self, 'mode', 'protocol',
                            'protocol (Sect. VI.A staircase) | grid | adaptive', read_only=True),
            'added_delays_ticks': array('added_delays_ticks', [0],
                                        'added delays to run, ticks (paper: 0..6)'),
            'damping_list': array('damping_list', [float(b) for b in range(41)],
                                  'protocol: dampings B, Nms/rad (paper: 0..40)'),
            'K_coarse_step': declare(self, 'K_coarse_step', 200.0,
                                     'protocol: coarse stiffness step, Nm/rad', 1e-9, inf),
            'refine_fraction': declare(self, 'refine_fraction', 0.2,
                                       'protocol: refinement step / coarse step', 0.01, 0.99),
            'K_max': declare(self, 'K_max', 1.0e5, 'largest stiffness tested, Nm/rad',
                             1e-9, inf),
            'grid_K_list': array('grid_K_list', [1000.0], 'grid: stiffnesses, Nm/rad'),
            'grid_B_list': array('grid_B_list', [10.0], 'grid: dampings, Nms/rad'),
            'adaptive_probes': declare(self, 'adaptive_probes', 3,
                                       'adaptive: probing trials for the plant estimate',
                                       1, 6),
            'safety_margin': declare(self, 'safety_margin', 0.1,
                                     'adaptive: test gains only if all within this relative '
                                     'deviation are predicted stable', 0.0, 0.99),
            'patience': declare(self, 'patience', 12,
                                'adaptive: end a delay after this many trials without a '
                                'better C*', 1, 10**6),
            'max_trials_per_delay': declare(self, 'max_trials_per_delay', 60,
                                            'adaptive: trials at most per delay', 2, 10**6),
            'search_step': declare(self, 'search_step', 0.01,
                                   'adaptive: first relative step of the pattern search',
                                   1e-6, 0.5),
            'search_min_step': declare(self, 'search_min_step', 0.0025,
                                       'adaptive: smallest relative step', 1e-6, 0.5),
            'tau0': declare(self, 'tau0', 15.0, 'torque step, Nm (paper: 15)', 1e-9, inf),
            'threshold': declare(self, 'threshold', 0.02, 'settling band (2 %)', 1e-6, 0.5),
            'hold_ticks': declare(self, 'hold_ticks', 50,
                                  'samples in the band before settled (at least)', 1, 10**7),
            'hold_fraction': declare(self, 'hold_fraction', 0.25,
                                     'settled only after staying in the band this fraction '
                                     'of its settling time', 0.0, 10.0),
            'trial_ticks': declare(self, 'trial_ticks', 3000,
                                   'trial window: not settled after it = unstable', 2, 10**8),
            'divergence': declare(self, 'divergence', 1.5,
                                  'unstable once |x - final| exceeds this times the step',
                                  1.0, 1e6),
            'rest_ticks': declare(self, 'rest_ticks', 5, 'samples at rest before the step',
                                  1, 10**6),
            'rest_tolerance': declare(self, 'rest_tolerance', 1e-6,
                                      'at rest: spread and |v| T below this fraction of the '
                                      'step tau0/K', 1e-12, 1.0),
            'rest_timeout_ticks': declare(self, 'rest_timeout_ticks', 20000,
                                          'no rest within this: safety_stop', 1, 10**8),
            'onset_timeout_ticks': declare(self, 'onset_timeout_ticks', 2000,
                                           'excitation not seen within this: safety_stop',
                                           1, 10**8),
            'period': declare(self, 'period', 0.001, 'sampling period T, s', 1e-6, 1.0),
            'intrinsic_delay_ticks': declare(self, 'intrinsic_delay_ticks', 2,
                                             "the loop's own delay, ticks (-1: unknown)",
                                             -1, 10**6),
            'inertia': declare(self, 'inertia', 0.19,
                               'model inertia for the parking gains, kg m^2', 1e-12, inf),
            'plant_damping': declare(self, 'plant_damping', 0.0,
                                     'model physical damping b, Nms/rad', 0.0, inf),
            'plant_stiffness': declare(self, 'plant_stiffness', 0.0,
                                       'model physical stiffness k, Nm/rad', 0.0, inf),
            'park_stiffness': declare(self, 'park_stiffness', 0.0,
                                      'parking K, Nm/rad (0: fastest-decay gains of the '
                                      'model)', 0.0, inf),
            'park_damping': declare(self, 'park_damping', 0.0,
                                    'parking B, Nms/rad (0: from the model)', 0.0, inf),
            'bag': declare(self, 'bag', 'experiment_bag', 'bag directory (rosbag2, MCAP)'),
            'resume': declare(self, 'resume', False,
                              'continue the bag after its last finished trial'),
            'record_delayed_states': declare(self, 'record_delayed_states', False,
                                             'also record delayed_joint_states'),
            'wall_node': declare(self, 'wall_node', 'virtual_wall', 'wall node name'),
            'delay_node': declare(self, 'delay_node', 'delay_injection', 'delay node name'),
            'driver_node': declare(self, 'driver_node', 'joint_driver', 'driver node name'),
            'service_timeout': declare(self, 'service_timeout', 30.0,
                                       'answer to a parameter change within, s', 0.01, 3600.0),
            'exit_when_done': declare(self, 'exit_when_done', True,
                                      'end the node after the last trial'),
        }

    # -- bag ----------------------------------------------------------------------------

    def _open_bag(self, path: Path, resume: bool) -> BagWriter:
        self._last_end_ns = -1
        if resume and path.exists():
            bag = BagWriter.resume(path)
            _, trials = read_trials(path)
            replayed = self.runner.resume(trials, self._measurements(path))
            if trials:
                self._last_end_ns = max((t['end_ns'] or 0) for t in trials)
            self.get_logger().info(f'resuming {path}: {replayed} trials done, going on with '
                                   f'trial {replayed}')
            return bag
        bag = BagWriter(path)
        config = {'event': 'config', 'node': self.get_fully_qualified_name(),
                  'started': time.strftime('%Y-%m-%dT%H:%M:%S%z'), **self.config}
        bag.write_json('/trials', 0, config)
        bag.checkpoint()
        self.get_logger().info(f'recording to {path}')
        return bag

    def _measurements(self, path: Path) -> list:
        """Return the bag's trials measured by the analysis (what an adaptive schedule learnt)."""
        if not self.runner.schedule.measures:
            return []
        measurements = []
        cutter = TrialCutter(on_trial=lambda data: measurements.append(measure_trial(data)))
        stream_bag(path, cutter)
        cutter.finish()
        return measurements

    def _record(self, topic, raw) -> int:
        stamp = _STAMP.unpack_from(raw, 4)
        stamp_ns = stamp[0] * 1_000_000_000 + stamp[1]
        if stamp_ns > self._resume_after_ns:
            self.bag.write(topic, stamp_ns, raw)
        return stamp_ns

    # -- messages -----------------------------------------------------------------------

    def _on_state(self, raw):
        stamp_ns, position, velocity, effort = joint_state_fields(raw)
        self._last_stamp = stamp_ns
        if stamp_ns <= self._resume_after_ns:
            if self._started is None:
                self._started = False
                self.get_logger().warning(
                    f'the loop clock ({stamp_ns / 1e9:.3f} s) is behind the end of the bag '
                    f'({self._resume_after_ns / 1e9:.3f} s): waiting until it passes it')
            return
        self.bag.write('/joint_states', stamp_ns, raw)
        if self._started:
            self._execute(self.runner.on_state(stamp_ns, position, velocity, effort))

    def _on_command(self, raw):
        stamp_ns, _, _, effort = joint_state_fields(raw)
        if stamp_ns <= self._resume_after_ns:
            return
        self.bag.write('/joint_command', stamp_ns, raw)
        if self._started:
            self._execute(self.runner.on_command(stamp_ns, effort))

    def _on_driver_status(self, raw):
        self.bag.write('/driver_status', max(self._last_stamp, 0), raw)
        try:
            status = json.loads(deserialize_message(raw, String).data)
        except ValueError:
            return
        self._driver_braked = bool(status.get('braked'))
        if self._driver_braked and status.get('event') == 'brake' and self._started:
            self._execute(self.runner.on_brake(str(status.get('why'))))

    def _housekeeping(self):
        """Start once the services answer; time out unanswered parameter calls."""
        if self._started is not True:
            ready = (all(client.service_is_ready() for client in self._parameter_clients.values())
                     and self._excitation_pub.get_subscription_count() > 0)
            if ready and self._last_stamp > self._resume_after_ns:
                self._started = True
                self._t_start = time.monotonic()
                self.get_logger().info(
                    f'loop found: {self.runner.schedule.mode} schedule, about '
                    f'{self.runner.schedule.estimated_total()} trials')
                self._excite(0.0)
                self.runner.braked = self._driver_braked
                self._execute(self.runner.start())
            return
        now = time.monotonic()
        for action, (future, since) in list(self._calls.items()):
            if now - since > self.config['service_timeout']:
                self._calls.pop(action, None)
                future.cancel()
                self._execute(self.runner.on_parameters(
                    action, False, f'no answer within {self.config["service_timeout"]} s'))

    # -- actions ------------------------------------------------------------------------

    def _execute(self, actions):
        for action in actions:
            if isinstance(action, SetParameters):
                self._set_parameters(action)
            elif isinstance(action, Excite):
                self._excite(action.torque)
            elif isinstance(action, Finished):
                self._finished(action.result)
            elif isinstance(action, Report):
                self._report(action.event)
        self._maybe_done()

    def _maybe_done(self):
        """Close the bag once the schedule is done and the last parameter calls answered."""
        if self.runner.finished and not self._calls and not self.finished.done():
            self.bag.close()
            done = self.runner.schedule.done
            summary = progress_line(done, done, time.monotonic() - self._t_start,
                                    self.runner.counts)
            self.get_logger().info(f'experiment done: {summary}; bag {self.config["bag"]}')
            self.finished.set_result(True)

    def _set_parameters(self, action: SetParameters):
        request = SetParametersService.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg()
            for name, value in action.values.items()])
        future = self._parameter_clients[action.node].call_async(request)
        self._calls[action] = (future, time.monotonic())
        future.add_done_callback(lambda f, a=action: self._answered(a, f))

    def _answered(self, action, future):
        if self._calls.pop(action, None) is None or future.cancelled():
            return
        results = future.result().results
        refused = [r.reason for r in results if not r.successful]
        self._execute(self.runner.on_parameters(action, not refused, '; '.join(refused)))

    def _excite(self, torque: float):
        self._excitation = torque
        message = Float64(data=float(torque))
        self._excitation_pub.publish(message)
        self.bag.write('/excitation', max(self._last_stamp, 0), serialize_message(message))

    def _finished(self, result):
        record = result.record()
        stamp = max(self._last_stamp, record['end_ns'] or 0)
        self.bag.write_json('/trials', stamp, record)
        self.bag.checkpoint()
        self._trials_pub.publish(String(data=json.dumps(record)))
        schedule = self.runner.schedule
        cost = f", C* = {record['Cstar']}" if record['Cstar'] is not None else ''
        reason = f" ({record['reason']})" if record['reason'] else ''
        self.get_logger().info(
            f"trial {record['trial']}: K={record['K']:g} B={record['B']:g} "
            f"d+={record['added_delay_ticks']}: {record['verdict']}{cost}{reason}; "
            + progress_line(schedule.done, schedule.estimated_total(),
                            time.monotonic() - self._t_start, self.runner.counts))

    def _report(self, event: dict):
        self.bag.write_json('/trials', max(self._last_stamp, 0), event)
        self.bag.checkpoint()
        self._trials_pub.publish(String(data=json.dumps(event)))
        predicted, measured = event.get('predicted') or {}, event.get('measured') or {}
        self.get_logger().info(
            f"adaptive, added delay {event['added_delay_ticks']}: predicted C* = "
            f"{predicted.get('Cstar')} at K={predicted.get('K', math.nan):.6g} "
            f"B={predicted.get('B', math.nan):.6g}; measured C* = {measured.get('Cstar')} at "
            f"K={measured.get('K', math.nan):.6g} B={measured.get('B', math.nan):.6g}; "
            f"{event['trials']} trials ({event['stopped']})")

    def close(self):
        """Remove the excitation and close the bag (also after an interruption)."""
        if self._excitation:
            self._excitation_pub.publish(Float64(data=0.0))
        if not self.finished.done():
            self.bag.close()


def main(args=None):
    """Run the experiment (console script ``experiment``); exit code 0 when done."""
    node = None
    executor = None
    code = 0
    try:
        rclpy.init(args=args)
        executor = make_executor()
        node = Experiment()
        executor.add_node(node)
        # spin_until_future_complete() of Jazzy's EventsExecutor never returns without a
        # timeout; wake up regularly instead.
        while rclpy.ok() and not (node.finished.done() and node.config['exit_when_done']):
            executor.spin_until_future_complete(node.finished, timeout_sec=0.5)
        if not node.finished.done():
            code = 130
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except (ValueError, ParameterException, BagError) as error:
        print(f'experiment: error: {error}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
