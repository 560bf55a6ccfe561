"""The joint driver's reports without ROS: the brake once, its release, the tick stats."""

import json

from haptic_settle.loop.driver_clock import DriverClock
from haptic_settle.loop.driver_parameters import apply_live
from haptic_settle.loop.driver_status import DriverReports
from haptic_settle.loop.mock_joint import MockJoint, SafetyLimits

PERIOD_NS = 1_000_000


def reports():
    clock = DriverClock(MockJoint(0.19, period=1e-3, limits=SafetyLimits(torque_limit=100.0)),
                        PERIOD_NS, 1)
    out = {'status': [], 'stats': [], 'info': [], 'error': []}
    made = DriverReports(clock, 1, '/ns/joint_driver',
                         *(lambda line, kind=kind: out[kind].append(line)
                           for kind in ('status', 'stats', 'info', 'error')))
    return made, clock, out


def test_the_brake_is_reported_once_with_how_to_release_it():
    made, clock, out = reports()
    made.check_braked()
    assert out['status'] == [] and out['error'] == []
    clock.joint.brake('torque 150 Nm beyond torque_limit')
    made.check_braked()
    made.check_braked()
    assert len(out['error']) == 1 and out['error'][0].startswith(
        'BRAKE at tick 0: torque 150 Nm beyond torque_limit; the joint stays braked until '
        'reset: ros2 service call /ns/joint_driver/reset_brake std_srvs/srv/Trigger')
    assert [json.loads(text)['event'] for text in out['status']] == ['brake']


def test_a_reset_releases_the_brake_and_a_new_brake_is_reported_again():
    made, clock, out = reports()
    assert made.reset_brake(0) == 'not braked' and out['status'] == []
    clock.joint.brake('position limit')
    made.check_braked()
    message = made.reset_brake(0)
    assert message == 'brake released (was: position limit); joint at rest at 0.0 rad'
    assert out['info'] == [message] and not clock.joint.braked
    reset = json.loads(out['status'][-1])
    assert reset['event'] == 'reset' and reset['previous_why'] == 'position limit'
    clock.joint.brake('velocity limit')
    made.check_braked()
    assert len(out['error']) == 2


def test_the_tick_stats_name_the_brake_while_it_is_on():
    made, clock, out = reports()
    made.stats()
    report = json.loads(out['stats'][0])
    assert report['clock'] == clock.clock and report['intrinsic_delay_ticks'] == 1
    assert not report['braked'] and 'BRAKED' not in out['info'][0]
    clock.joint.brake('command timeout')
    made.stats()
    assert json.loads(out['stats'][1])['braked']
    assert out['info'][1].startswith('tick stats: ') and (
        '; BRAKED since: command timeout; the joint stays braked until reset' in out['info'][1])


def test_live_parameters_reach_the_joint_and_the_clock():
    _, clock, _ = reports()
    assert not apply_live(clock.joint, clock, 'torque_limit', 50.0)
    assert clock.joint.limits.torque_limit == 50.0
    assert not apply_live(clock.joint, clock, 'command_timeout', 2.0)
    assert clock.command_timeout_s == 2.0
    assert apply_live(clock.joint, clock, 'brake_reset', True)
    assert not apply_live(clock.joint, clock, 'brake_reset', False)
