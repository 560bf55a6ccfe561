"""Tests of haptic_settle.loop.mock_joint: exact ZOH stepping, safety brake, optional realism."""

import math

from haptic_settle.loop.mock_joint import MockJoint, Realism, SafetyLimits
from haptic_settle.theory.plant import zoh
import numpy as np
import pytest


def test_free_mass_under_constant_torque_is_exact():
    joint = MockJoint(inertia=0.19, period=1e-3)
    for _ in range(100):
        joint.step(joint.check_torque(15.0))
    t = 0.1
    assert joint.position == pytest.approx(0.5 * 15.0 / 0.19 * t * t, rel=1e-12)
    assert joint.velocity == pytest.approx(15.0 / 0.19 * t, rel=1e-12)


def test_steps_with_the_theory_plant():
    joint = MockJoint(inertia=0.5, damping=0.3, stiffness=20.0, period=2e-3,
                      initial_position=0.1)
    phi, gamma = zoh(dt=2e-3, mass=0.5, stiffness=20.0, damping=0.3)
    x = np.array([0.1, 0.0])
    for k in range(50):
        torque = math.sin(k / 7.0)
        joint.step(joint.check_torque(torque))
        x = phi @ x + gamma * torque
        assert joint.position == pytest.approx(x[0], rel=1e-12, abs=1e-15)
        assert joint.velocity == pytest.approx(x[1], rel=1e-12, abs=1e-15)


@pytest.mark.parametrize('limits, torque, words', [
    (SafetyLimits(torque_limit=10.0), 11.0, 'torque_limit'),
    (SafetyLimits(torque_limit=10.0), math.nan, 'torque_limit'),
    (SafetyLimits(position_limit=1e-3), 15.0, 'position_limit'),
    (SafetyLimits(velocity_limit=0.1), 15.0, 'velocity_limit'),
])
def test_violations_brake_and_hold(limits, torque, words):
    joint = MockJoint(inertia=0.19, limits=limits)
    for _ in range(50):
        joint.step(joint.check_torque(torque))
        if joint.braked:
            break
    assert joint.braked and words in joint.why
    held = joint.position
    for _ in range(10):
        assert joint.check_torque(5.0) == 0.0
        joint.step(0.0)
    assert (joint.position, joint.velocity) == (held, 0.0)
    joint.reset()
    assert not joint.braked and joint.why is None
    assert (joint.position, joint.velocity) == (joint.initial_position, 0.0)


def test_first_reason_is_kept():
    joint = MockJoint(inertia=1.0)
    joint.brake('command timeout')
    joint.brake('something else')
    assert joint.why == 'command timeout'


def test_coulomb_friction_sticks_below_and_slides_above():
    stuck = MockJoint(inertia=0.19, realism=Realism(coulomb_friction=2.0))
    for _ in range(20):
        stuck.step(stuck.check_torque(1.5))
    assert stuck.position == 0.0
    sliding = MockJoint(inertia=0.19, realism=Realism(coulomb_friction=2.0))
    for _ in range(100):
        sliding.step(sliding.check_torque(5.0))
    assert sliding.position == pytest.approx(0.5 * 3.0 / 0.19 * 0.1 ** 2, rel=1e-9)
    for _ in range(2000):  # released: friction stops it, it never moves backwards
        before = sliding.position
        sliding.step(0.0)
        assert sliding.position >= before
    assert sliding.velocity == 0.0


def test_noise_and_quantization_only_touch_the_measurement():
    realism = Realism(position_noise=1e-4, encoder_resolution=1e-3, seed=3)
    joint = MockJoint(inertia=1.0, initial_position=0.01234, realism=realism)
    measured = [joint.measured_position() for _ in range(200)]
    assert joint.position == 0.01234
    assert np.allclose(np.round(np.array(measured) / 1e-3) * 1e-3, measured)
    assert abs(np.mean(measured) - 0.01234) < 1e-3
    again = MockJoint(inertia=1.0, initial_position=0.01234, realism=realism)
    assert [again.measured_position() for _ in range(200)] == measured


@pytest.mark.parametrize('kwargs', [
    {'inertia': 0.0}, {'inertia': math.nan}, {'inertia': 1.0, 'damping': -1.0},
    {'inertia': 1.0, 'period': 0.0}, {'inertia': 1.0, 'limits': SafetyLimits(torque_limit=0.0)},
    {'inertia': 1.0, 'initial_position': math.inf},
])
def test_bad_values_refused(kwargs):
    with pytest.raises(ValueError):
        MockJoint(**kwargs)
