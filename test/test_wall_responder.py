"""Tests of haptic_settle.loop.wall_responder: what the wall answers, free of rclpy."""

import math

from haptic_settle.loop.delay_line import StateStream
from haptic_settle.loop.guard import GuardedLoop
from haptic_settle.loop.stall import StallPlan
from haptic_settle.loop.wall import JointPicker, WallLaw
from haptic_settle.loop.wall_responder import WallResponder
import pytest

PERIOD_NS = 1_000_000


class StiffnessGuard:
    """A guard whose region is ``K <= limit`` at every delay (the guard's interface)."""

    mode = 'stable'
    intrinsic_delay_ticks = 1

    def __init__(self, limit):
        self.limit = limit

    def reason(self, stiffness, damping, delay_ticks):
        return (f'K={stiffness} outside at d={delay_ticks}' if stiffness > self.limit
                else None)


def responder(stiffness=100.0, guard=None, delay_ticks=0, clock=None, timeout=0.0,
              joint_name=''):
    wall = WallLaw(stiffness, 0.0, excitation_timeout=timeout,
                   **({'clock': clock} if clock else {}))
    loop = GuardedLoop(guard, wall.stiffness, wall.damping, delay_ticks, '/delay')
    log = []
    sent = []
    answers = WallResponder(wall, JointPicker(joint_name), loop,
                            StateStream(gap_ns=100 * PERIOD_NS), StallPlan(),
                            lambda stamp, torque: sent.append((stamp, torque)),
                            *(lambda line, level=level: log.append((level, line))
                              for level in ('info', 'warning', 'error')))
    return answers, sent, log


def test_a_state_is_answered_with_the_wall_torque():
    answers, sent, _ = responder()
    assert answers.picks(['joint5'])
    answers.answer(0, 0.01)
    assert sent == [(0, pytest.approx(-1.0))]


def test_a_joint_missing_or_without_a_finite_position_is_refused_once_per_name_list():
    answers, sent, log = responder(joint_name='joint5')
    names = ['joint1']
    assert not answers.picks(names) and not answers.picks(names)
    assert [level for level, _ in log] == ['error']
    assert 'joint5' in log[0][1]
    assert answers.picks(['joint5'])
    answers.answer(0, math.nan)
    answers.answer(PERIOD_NS, math.nan)
    assert sent == [] and len(log) == 2 and 'no finite position' in log[1][1]
    answers.answer(2 * PERIOD_NS, 0.0)
    assert sent == [(2 * PERIOD_NS, 0.0)]


def test_the_guard_holds_the_answers_back_and_answers_the_last_state_once_inside():
    answers, sent, log = responder(stiffness=50.0, guard=StiffnessGuard(100.0),
                                   delay_ticks=None)
    answers.recheck()
    assert answers.blocked and 'delay is not known' in log[-1][1] and log[-1][0] == 'info'
    answers.answer(0, 0.01)
    answers.answer(PERIOD_NS, 0.02)
    assert sent == [] and answers.unanswered == (PERIOD_NS, 0.02)
    answers.delay_known(3, '/delay')
    assert 'd = 4 ticks' in log[-2][1] and 'commands published' in log[-1][1]
    assert sent == [(PERIOD_NS, pytest.approx(-1.0))] and answers.unanswered is None


def test_gains_outside_the_guard_are_refused_and_a_loop_outside_blocks_the_commands():
    answers, sent, log = responder(stiffness=50.0, guard=StiffnessGuard(100.0))
    assert answers.gains_refused({}) is None
    assert answers.gains_refused({'damping': 1.0}) is None
    assert 'K=200.0 outside' in answers.gains_refused({'stiffness': 200.0})
    answers.loop.delay_ticks = None
    assert 'not known' in answers.gains_refused({'stiffness': 60.0})
    answers.loop.delay_ticks = 0
    answers.loop.guard.limit = 10.0   # the guard now refuses K=50
    answers.recheck()
    assert log[-1][0] == 'error' and 'until the loop is inside again' in log[-1][1]
    answers.set_live({'stiffness': 5.0, 'unrelated': 1})
    assert answers.loop.stiffness == 5.0 and answers.blocked is None
    answers.answer(0, 0.1)
    assert sent == [(0, pytest.approx(-0.5))]


def test_a_stale_excitation_is_zeroed_with_a_warning_and_a_refused_one_ignored():
    now = [0.0]
    answers, sent, log = responder(stiffness=0.0, clock=lambda: now[0], timeout=2.0)
    answers.excite(3.0)
    answers.answer(0, 0.0)
    now[0] = 5.0
    answers.answer(PERIOD_NS, 0.0)
    assert [torque for _, torque in sent] == [3.0, 0.0]
    assert log[-1][0] == 'warning' and 'excitation 3 Nm not re-sent' in log[-1][1]
    answers.excite(math.inf)
    assert 'excitation ignored' in log[-1][1] and answers.wall.excitation == 0.0


def test_a_new_driver_run_restarts_the_damper_term():
    answers, sent, _ = responder(stiffness=0.0)
    answers.wall.update(damping=1.0)
    answers.answer(5 * PERIOD_NS, 0.0)
    answers.answer(6 * PERIOD_NS, 0.001)
    answers.answer(0, 0.002)           # stamps back to 0: a restarted lockstep driver
    assert [torque for _, torque in sent] == [0.0, pytest.approx(-1.0), 0.0]
