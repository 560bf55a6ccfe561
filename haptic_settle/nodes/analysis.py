"""Analysis node: the discrete settling cost of every trial as it ends, or a bag offline.

Online (default): subscribes ``joint_states`` and ``joint_command`` (JointState) and
``trials`` (JSON; docs/CONTRACT.md, The trials topic); when a trial's event has arrived and its
samples are in, it computes the trial's ``C*`` and its loop delay
(:mod:`haptic_settle.analysis.measure`), publishes one JSON object on
``trial_results`` (std_msgs/String; reliable, transient local, depth 100) and logs one
line.  A trial some of whose response samples never arrived (e.g. the node started
after the experiment, and the latched ``trials`` topic brings it trials it saw no samples
of) is reported ``incomplete`` with the count, never judged.  The segmentation is the
offline one (:class:`~haptic_settle.analysis.trials.
TrialCutter`), fed from the subscriptions.

Offline: with the ``bag`` parameter set it runs ``haptic-settle analyze`` on that bag
(:func:`haptic_settle.analysis.analyze_bag`, output in ``out_dir`` if set), logs the
summary and exits (exit code 2 when nothing could be analyzed).

Parameters (the rule of every haptic_settle node): a parameter is *live* when changing
it mid-run has a defined effect the node applies at once; every other one is read-only
(``ros2 param set`` is refused with a reason).  None is live here: all are read-only,
``bag`` (str, '' = online), ``out_dir`` (str), ``threshold`` (settling band in (0, 1);
0 = each trial's own, else 2 %), ``joint`` (joint name in a multi-joint JointState; '' = the
first).
"""

import json
import math
import sys
import time

from haptic_settle.analysis import analyze_bag
from haptic_settle.analysis.measure import measure_trial
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import BagError
from haptic_settle.nodes.common import declare_parameters, stamp_ns, STATUS_QOS
from haptic_settle.nodes.runtime import run
from haptic_settle.records.parameters import ParameterSpec
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

#: Subscriber QoS of the 1 kHz topics: reliable with a deep queue, so that a busy
#: analysis does not lose samples (compatible with the loop's publishers).
SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                        reliability=ReliabilityPolicy.RELIABLE)
#: Seconds without new samples after which pending trials are cut with what there is.
IDLE_FLUSH = 1.0
#: Default executor of the online node.  rclpy 7.1.6's EventsExecutor, spun with
#: ``spin()``, delivered none of this node's messages in our tests (``spin_once`` did), so
#: the analysis, which needs no 1 kHz latency, uses the SingleThreadedExecutor.
EXECUTOR = 'single'
#: The ``verdict`` of a trial some of whose response samples did not arrive (the node
#: started late, or lost them): reported with their count, never judged.
INCOMPLETE = 'incomplete'

_P = ParameterSpec
#: The analysis node's parameters, all read-only.
PARAMETERS = (
    _P('bag', '', 'bag to analyze offline, then exit ("" = online)'),
    _P('out_dir', '', 'output directory of the offline analysis'),
    _P('threshold', 0.0, "settling band in (0, 1); 0 = the trials' own", 0.0, 0.999),
    _P('joint', '', 'joint name ("" = the first)'),
)


class Analysis(Node):
    """The analysis node (see the module docstring)."""

    def __init__(self, node_name='analysis', **kwargs):
        """Declare the parameters; subscribe unless a bag is to be analyzed."""
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS)
        self.bag, self.out_dir = p['bag'], p['out_dir']
        self.threshold = p['threshold'] or None
        self.joint = p['joint'] or None
        self._index = None
        self._last_sample = time.monotonic()
        if self.bag:
            return
        self.cutter = TrialCutter(on_trial=self._on_trial)
        self.results = self.create_publisher(String, 'trial_results', STATUS_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_state, SAMPLE_QOS)
        self.create_subscription(JointState, 'joint_command', self._on_command, SAMPLE_QOS)
        self.create_subscription(String, 'trials', self._on_event, STATUS_QOS)
        self.create_timer(IDLE_FLUSH / 2, self._on_idle)

    def _joint_index(self, names) -> int:
        if self._index is None:
            self._index = list(names).index(self.joint) if self.joint in names else 0
        return self._index

    def _on_state(self, msg: JointState) -> None:
        i = self._joint_index(msg.name)
        self._last_sample = time.monotonic()
        self.cutter.state(stamp_ns(msg.header.stamp), msg.position[i],
                          msg.velocity[i] if len(msg.velocity) > i else math.nan,
                          msg.effort[i] if len(msg.effort) > i else math.nan)

    def _on_command(self, msg: JointState) -> None:
        if len(msg.effort):
            self.cutter.command(stamp_ns(msg.header.stamp), msg.effort[self._index or 0])

    def _on_event(self, msg: String) -> None:
        self.cutter.event(msg.data)

    def _on_idle(self) -> None:
        if self.cutter.pending and time.monotonic() - self._last_sample > IDLE_FLUSH:
            self.cutter.finish()

    def _on_trial(self, data) -> None:
        m = measure_trial(data, self.threshold)
        judged = not m.missing      # a trial is judged only on all of its samples
        result = {
            'trial': m.trial, 'K': m.stiffness, 'B': m.damping,
            'added_delay_ticks': m.added_delay_ticks, 'delay_ticks': m.delay_ticks,
            'verdict': m.verdict if judged else INCOMPLETE, 'verdict_recorded': m.verdict,
            'stable': m.stable if judged else None,
            'Cstar': m.Cstar if judged and math.isfinite(m.Cstar) else None,
            'Cstar_recorded': m.Cstar_recorded, 'threshold': m.threshold,
            'missing': m.missing,
        }
        if not judged:
            cost = f'{INCOMPLETE}: {m.missing} response samples not received, not judged'
        else:
            cost = 'not settled' if result['Cstar'] is None else f'C* = {m.Cstar:g}'
        self.get_logger().info(
            f'trial {m.trial}: K = {m.stiffness:g} Nm/rad, B = {m.damping:g} Nms/rad, '
            f'd = {m.delay_ticks} ticks, {cost} (experiment: {m.Cstar_recorded}, '
            f'{m.verdict})')
        self.results.publish(String(data=json.dumps(result)))

    def run_offline(self) -> int:
        """Analyze the ``bag`` parameter's bag; return the exit code."""
        def progress(line: str) -> None:
            self.get_logger().info(line)

        try:
            results = analyze_bag(self.bag, self.out_dir or None, self.threshold,
                                  progress=progress)
        except (BagError, OSError, ValueError) as error:
            self.get_logger().error(str(error))
            return 2
        if results['problems']:
            self.get_logger().warning('; '.join(results['problems']))
        plant = results['plant']
        self.get_logger().info(
            f'{results["trials_analyzed"]} trials: delay {plant["delay_ticks"]} ticks, '
            f'inertia {plant["inertia"]} kg m^2, damping {plant["damping"]} Nms/rad')
        from haptic_settle.analysis.models import model_label  # the theory stack: offline only

        for d in results['delays']:
            models = '; '.join(
                f'{model_label(m)} model: {m["matching_trials"]} of {m["stable_trials"]} C*, '
                f'{m["grid_Cstar_opt"]} on these pairs, {m["Cstar_opt"]} at best'
                for m in d['models']) or 'no model'
            self.get_logger().info(
                f'd = {d["total_delay_ticks"]}: {d["stable_trials"]} of {d["trials"]} stable, '
                f'C*_opt = {d["Cstar_opt"]} at K = {d["K_opt"]}, B = {d["B_opt"]} ({models})')
        if self.out_dir:
            self.get_logger().info(f'report: {self.out_dir}/report.md')
        return 0


def main(args=None) -> int:
    """Run the node: online until shut down, or the offline analysis of ``bag``."""
    def analysis(runtime):
        node = runtime.add(Analysis)
        return node.run_offline() if node.bag else runtime.spin()
    return run(analysis, args, prog='analysis', executor=EXECUTOR, nodes=[Analysis])


if __name__ == '__main__':
    sys.exit(main())
