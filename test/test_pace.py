"""A lockstep loop held within a lead of its pacers (haptic_settle.loop.pace, docs/CONTRACT.md).

The rule without ROS, then the driver with a pacer the test plays: the loop runs up to
``pace_lead_ticks`` past the pacer's report and waits there, goes on with each report, and
runs free once the pacer falls silent or leaves.
"""

from haptic_settle.cli.bringup import loop_parameters, write_params_file
from haptic_settle.loop.pace import Pace, PaceReport
from haptic_settle.nodes.common import PACE_QOS, PACE_SILENCE_S, set_stamp, stamp_ns
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from test_loop_nodes import RECORD_QOS

MS = 1_000_000
LEAD = 100


def test_the_loop_waits_for_the_slowest_pacer():
    pace = Pace(lead_ticks=LEAD, silence_ns=10**9)
    assert not pace.holds(10**6) and pace.slowest() is None     # no pacer: never held
    pace.report('/a', 500, now_ns=0)
    pace.report('/b', 300, now_ns=0)
    assert pace.slowest() == ('/b', 300)
    assert not pace.holds(300 + LEAD) and pace.holds(301 + LEAD)
    pace.report('/b', 200, now_ns=1)                  # an older report moves nothing back
    assert pace.slowest() == ('/b', 300)
    pace.forget('/b')
    assert pace.pacers == ['/a'] and not pace.holds(500 + LEAD) and pace.holds(501 + LEAD)


def test_a_silent_pacer_is_forgotten():
    pace = Pace(lead_ticks=LEAD, silence_ns=10**9)
    pace.report('/a', 0, now_ns=0)
    pace.report('/b', 0, now_ns=5 * 10**8)
    assert pace.silent(now_ns=10**9) == [] and pace.holds(LEAD + 1)
    assert pace.silent(now_ns=10**9 + 1) == ['/a']
    assert pace.silent(now_ns=2 * 10**9) == ['/b'] and not pace.holds(10**6)


@pytest.mark.parametrize('lead, silence', [(0, 1), (1, 0)])
def test_a_pace_needs_a_lead_and_a_silence(lead, silence):
    with pytest.raises(ValueError, match='lead_ticks must be >= 1'):
        Pace(lead, silence)


def test_the_pacers_that_left_or_fell_silent_are_forgotten_with_a_line_each():
    pace = Pace(lead_ticks=LEAD, silence_ns=2 * 10**9)
    pace.report('/a', 300, now_ns=0)
    pace.report('/b', 500, now_ns=10**9)
    assert pace.hold(401) and pace.held
    lines = pace.leave({'/a', '/b'}, now_ns=25 * 10**8, tick=401)
    assert lines == ['pace: /a silent for 2 s (the slowest pacer had taken tick 300, the loop '
                     'is at 401): the loop waits for it no more']
    assert pace.leave(set(), now_ns=25 * 10**8, tick=401) == [
        'pace: /b left (the slowest pacer had taken tick 500, the loop is at 401): the loop '
        'waits for it no more']
    assert not pace.hold(401) and not pace.held and pace.pacers == []


def test_a_pacer_reports_the_older_of_its_newest_state_and_command_once_each():
    report = PaceReport(every=3)
    assert report.due() is None                           # nothing taken yet
    assert [report.state(ns) for ns in (10, 11, 12)] == [False, False, True]
    assert report.due() == 12                             # no command yet: the states
    assert report.due() is None                           # reported already
    report.command(11)
    assert not report.state(13) and report.due() == 11    # the commands lag
    report.command(14)
    assert report.due() == 13


class States:
    """The probe's view of ``joint_states``: the newest tick."""

    def __init__(self, graph):
        self.tick = -1
        graph.probe.create_subscription(JointState, 'joint_states', self._take, RECORD_QOS)

    def _take(self, msg):
        self.tick = max(self.tick, stamp_ns(msg.header.stamp) // MS)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_the_driver_waits_for_a_pacer_and_runs_free_once_it_is_silent(ros_graph, tmp_path):
    params = loop_parameters('mock', {'joint_driver': {'pace_lead_ticks': LEAD}})
    loop_file = write_params_file(params, tmp_path / 'loop.yaml')
    pacer = ros_graph.publisher('pace', Header, PACE_QOS)
    report = Header(frame_id=ros_graph.probe.get_fully_qualified_name())  # took tick 0
    timer = ros_graph.probe.create_timer(0.05, lambda: pacer.publish(report))  # as a pacer
    ros_graph.start('joint_driver', params_file=loop_file)
    ros_graph.spin_for(0.5)
    states = States(ros_graph)
    for name in ('delay_injection', 'virtual_wall'):
        ros_graph.start(name, params_file=loop_file)
    ros_graph.spin_until(lambda: states.tick == LEAD, 30, f'the loop at tick {LEAD}')
    ros_graph.spin_for(0.5 * PACE_SILENCE_S)
    assert states.tick == LEAD                        # held: state LEAD + 1 waits
    for taken in (250, 1000):                         # each report lets it on by as much
        set_stamp(report.stamp, taken * MS)
        ros_graph.spin_until(lambda t=taken: states.tick == t + LEAD, 10, f'tick {taken + LEAD}')
        ros_graph.spin_for(0.5)
        assert states.tick == taken + LEAD
    ros_graph.probe.destroy_timer(timer)
    # Silent: forgotten after PACE_SILENCE_S, with one log line; the loop runs free (past
    # twice the lead: it ran at 85 ticks/s under the full suite's load once, 2000 or more
    # alone).
    ros_graph.spin_until(lambda: states.tick > 1000 + 3 * LEAD, 3 * PACE_SILENCE_S + 10,
                         'the loop free of its silent pacer')
    driver = ros_graph.processes[0]
    assert f'pace: {report.frame_id} silent for 2 s (the slowest pacer had taken tick 1000, ' \
        f'the loop is at {1000 + LEAD + 1})' in driver.output()
