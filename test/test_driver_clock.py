"""The joint driver's clock without ROS: delays, timeouts, resets, statistics."""

import math

from haptic_settle.loop.driver_clock import (
    check_driver_options,
    DriverClock,
    JointLayout,
    summary,
)
from haptic_settle.loop.mock_joint import MockJoint, SafetyLimits
import pytest

PERIOD_NS = 1_000_000
MS = 1_000_000


def joint():
    return MockJoint(0.19, period=1e-3, limits=SafetyLimits(torque_limit=100.0))


def lockstep_run(intrinsic, torques):
    """Answer state j with torques[j]; return (clock, efforts published with each state)."""
    clock = DriverClock(joint(), PERIOD_NS, intrinsic)
    efforts = [clock.publish(0)]
    for tick, torque in enumerate(torques):
        assert clock.answer(torque, tick)
        efforts.append(clock.publish(0))
    return clock, efforts


@pytest.mark.parametrize('intrinsic', [0, 1, 3])
def test_lockstep_applies_the_answer_to_state_j_at_j_plus_intrinsic(intrinsic):
    torques = [1.0, 2.0, -3.0, 4.0, 0.5, 6.0]
    clock, efforts = lockstep_run(intrinsic, torques)
    applied = [0.0] * intrinsic + torques[:len(torques) - intrinsic]
    reference = joint()
    for torque in applied:
        reference.step(torque)
    assert (clock.joint.position, clock.joint.velocity) == (
        reference.position, reference.velocity)
    assert clock.tick == clock.stats.ticks == len(torques)
    if intrinsic:
        assert efforts[:len(applied)] == applied       # the effort of state j is known
        assert clock.stats.last_delay == intrinsic
    else:
        assert all(math.isnan(e) for e in efforts)    # the answer to this very state


def test_lockstep_ignores_extras_and_commands_from_the_future():
    clock = DriverClock(joint(), PERIOD_NS, 1)
    assert not clock.answer(1.0, 0)                    # nothing published yet
    clock.publish(0)
    assert not clock.answer(1.0, 5)                    # answers a state not sent
    assert clock.answer(1.0, 0) and clock.tick == 1
    assert not clock.answer(1.0, 0)                    # a second answer to state 0


def test_counted_commands_answer_the_outstanding_state_without_a_delay_measurement():
    clock = DriverClock(joint(), PERIOD_NS, 1, counted=True)
    clock.publish(0)
    assert clock.answer(2.0) and clock.tick == 1
    clock.publish(0)
    assert clock.stats.last_delay is None


def test_watchdog_resends_and_brakes_only_once_armed():
    clock = DriverClock(joint(), PERIOD_NS, 1, command_timeout_s=0.5, resend_ns=50 * MS)
    clock.publish(0)
    assert not clock.watchdog(10 * MS)
    assert clock.watchdog(60 * MS) and not clock.watchdog(100 * MS)  # every 50 ms
    assert clock.watchdog(2000 * MS) and not clock.joint.braked      # not armed yet
    clock.answer(0.0, 0)
    clock.publish(3000 * MS)
    clock.watchdog(3400 * MS)
    assert not clock.joint.braked
    clock.watchdog(3600 * MS)
    assert clock.joint.braked and 'command_timeout 0.5 s' in clock.joint.why
    assert not DriverClock(joint(), PERIOD_NS, 1).watchdog(10**12)   # not waiting


def test_reset_drops_answers_to_pre_reset_states():
    clock = DriverClock(joint(), PERIOD_NS, 2)
    clock.publish(0)
    assert clock.reset(0) is None                      # not braked
    for tick in range(3):
        clock.answer(5.0, tick)
        clock.publish(0)
    clock.joint.brake('test')
    assert clock.reset(7) == 'test' and not clock.joint.braked
    assert clock.waiting_since == 7 and clock.reset_tick == clock.tick + 1
    assert clock.joint.position == clock.joint.initial_position
    # Zero: the FIFO entry, the answer to the outstanding state 3 and to state 4, the
    # first after the reset (its damper term spans the reset's jump); then the answers.
    torques = []
    for tick in range(clock.tick, clock.tick + 5):
        clock.answer(5.0, tick)
        torques.append(clock.publish(0))
    assert torques == [0.0, 0.0, 0.0, 5.0, 5.0]
    assert clock.stats.last_delay == 2                 # the loop delay is kept


def test_realtime_counts_in_sequence_commands_and_brakes_on_stale_ones():
    clock = DriverClock(joint(), PERIOD_NS, 1, 'realtime', command_timeout_s=0.01, t0_ns=0)
    assert clock.realtime_torque(0) == 0.0             # no command yet
    clock.published(0.0, 0)
    for tick in range(1, 4):
        clock.receive(float(tick), tick - 1, tick * MS - MS // 2)
        assert clock.realtime_torque(tick * MS) == float(tick)
        clock.published(float(tick), tick * MS)
    clock.receive(9.0, 5, 4 * MS)                      # skipped stamp 3, 4: late
    clock.realtime_torque(4 * MS)
    clock.published(9.0, 4 * MS)
    report = clock.stats.report()
    assert report['answered_ticks'] == 4 and report['late_ticks'] == 1
    assert report['latency_ms']['max'] == pytest.approx(0.5, abs=0.02)  # arrival - publish
    assert not clock.joint.braked
    clock.realtime_torque(20 * MS)                     # the same command for 16 ms
    assert clock.joint.braked and 'realtime' in clock.joint.why
    clock.reset(0)
    assert not clock.armed


def test_realtime_gives_the_loop_half_a_period_to_answer_each_state():
    clock = DriverClock(joint(), PERIOD_NS, 2, 'realtime', t0_ns=0)

    def tick(now):                  # a timer call: the tick if due; whether it was
        if not clock.realtime_due(now):
            return False
        clock.published(clock.realtime_torque(now), now)
        return True

    assert tick(0) and tick(MS)                       # states 0 and 1 out, neither answered
    late = 2 * MS + MS // 2                           # 0.5 ms late: 1.5 ms after the last
    assert tick(late)                                 # state 2
    assert not tick(late + 150_000)                   # queued expiry, state 2 unanswered
    assert not tick(late + MS // 2 - 1)               # still under half a period
    assert tick(late + MS // 2)                       # half a period: the loop had its time
    clock.receive(1.0, 3, late + MS // 2 + 50_000)    # state 3 answered at once
    assert tick(late + MS // 2 + 100_000)             # so an early call is a tick
    assert clock.tick == 5
    assert clock.stats.report()['early_calls'] == 2


def test_statistics_report_percentiles_and_histograms_from_occupied_bins():
    clock = DriverClock(joint(), PERIOD_NS, 2, 'realtime', t0_ns=0)
    stats = clock.stats
    for ns in [15_000] * 50 + [35_000] * 49 + [2_000_000, 5 * 10**9]:  # the last: clipped
        stats.latency(ns)
    for ticks in [2] * 10 + [3, -1, 10**6]:
        stats.delay(ticks)
    report = stats.report()
    assert report['commands'] == 101
    # Upper bin edges (10 us bins): 50 of 101 at or below 20 us, 99 at or below 40 us.
    assert report['latency_ms'] == {'p50': 0.04, 'p99': 2.01, 'max': 1000.01}
    assert report['loop_delay_histogram'] == {0: 1, 2: 10, 3: 1, 4096: 1}


@pytest.mark.parametrize('options, words', [
    (('lockstep', 0, 'joint_state'), None),
    (('realtime', 0, 'joint_state'), 'intrinsic_delay_ticks >= 1'),
    (('realtime', 1, 'float64_multi_array'), 'needs clock lockstep'),
    (('fast', 1, 'joint_state'), 'clock must be one of'),
    (('lockstep', 1, 'effort'), 'command_interface must be one of'),
])
def test_driver_options(options, words):
    reason = check_driver_options(*options)
    assert reason is None if words is None else words in reason


def test_joint_layout_picks_the_active_joint():
    layout = JointLayout(['a', 'b', 'c'], 'b')
    assert layout.index == 1
    assert layout.command_index(['c', 'b']) == 1
    assert layout.command_index([]) == 0                # unnamed: the first
    assert layout.array_effort([1.0, 2.0, 3.0]) == (2.0, None)
    torque, why = layout.array_effort([1.0])
    assert torque == 0.0 and 'command has 1 efforts' in why
    assert JointLayout(['a', 'b']).active_joint == 'a'
    with pytest.raises(ValueError, match='repeated'):
        JointLayout(['a', 'a'])
    with pytest.raises(ValueError, match='not in joint_names'):
        JointLayout(['a'], 'z')


def test_status_and_summary():
    clock, _ = lockstep_run(1, [1.0, 1.0])
    status = clock.status('start', extra=1)
    assert status['tick'] == 2 and status['stamp'] == 0.002 and status['extra'] == 1
    line = summary({'ticks': 5, 'rate_hz': 10.0, 'loop_delay_ticks': 2,
                    'within_one_tick': 0.5, 'late_ticks': 1,
                    'latency_ms': {'p50': 0.1, 'p99': 0.2, 'max': 0.3}})
    assert line == ('tick stats: 5 ticks, 10.0 ticks/s, loop delay 2 ticks, 50.00 % within '
                    'one tick, 1 late, latency p50/p99/max 0.1/0.2/0.3 ms')
    line = summary({'ticks': 5, 'rate_hz': 10.0, 'loop_delay_ticks': 2, 'early_calls': 3,
                    'within_one_tick': 0.5, 'late_ticks': 1, 'latency_ms': {}})
    assert line.endswith('latency p50/p99/max None/None/None ms, 3 early timer calls skipped')
