"""Tests of haptic_settle.loop.flexible_joint: exact substeps, lockstep = theory, realism."""

import math

from example_plants import FLEXIBLE
from haptic_settle.loop.delay_line import DelayLine
from haptic_settle.loop.flexible_joint import FlexibleMockJoint, make_joint
from haptic_settle.loop.mock_joint import MockJoint, Realism, SafetyLimits
from haptic_settle.loop.wall import WallLaw
from haptic_settle.theory.general import delayed_loop, loop_is_stable, sampled_response
from haptic_settle.theory.plants import FlexiblePlant, RigidPlant
import numpy as np
import pytest

PERIOD = 1e-3


def run_lockstep(joint, stiffness, damping, delay, tau0, ticks):
    """Run the loop of the nodes in one process: joint -> delay line -> wall -> joint."""
    wall = WallLaw(stiffness, damping, period=PERIOD)
    wall.update(excitation=tau0)
    line = DelayLine(delay, delay)
    measured = []
    for _ in range(ticks):
        measured.append(joint.measured_position())
        joint.step(joint.check_torque(wall.torque(line.push(measured[-1]))))
    return np.array(measured)


@pytest.mark.parametrize('changes', [{}, {'torque_gain': 0.0, 'torque_damping': 0.0},
                                     {'torque_rate': 8000.0, 'torque_gain': 4.0}])
@pytest.mark.parametrize('delay', [0, 2, 5])
def test_lockstep_equals_the_theory(changes, delay):
    plant = FlexiblePlant(**{**FLEXIBLE, **changes})
    stiffness, damping, tau0 = 800.0, 8.0, 15.0
    loop = delayed_loop(plant, delay, PERIOD)
    assert loop_is_stable(loop, stiffness, damping)  # the wall's saturation stays out of it
    theory = sampled_response(loop, stiffness, damping, 1500, tau0)
    measured = run_lockstep(make_joint(plant, PERIOD), stiffness, damping, delay, tau0, 1500)
    assert np.abs(measured - theory).max() <= 1e-9 * np.abs(theory).max()
    assert np.abs(theory).max() > 1e-3  # a real response, not two zeros


def test_rigid_lockstep_equals_the_theory_too():
    plant = RigidPlant(0.19, 0.05, 3.0)
    theory = sampled_response(delayed_loop(plant, 2, PERIOD), 2000.0, 20.0, 800, 15.0)
    joint = make_joint(plant, PERIOD)
    assert type(joint) is MockJoint
    measured = run_lockstep(joint, 2000.0, 20.0, 2, 15.0, 800)
    assert np.abs(measured - theory).max() <= 1e-9 * np.abs(theory).max()


def test_constant_command_settles_the_spring_at_the_commanded_torque():
    plant = FlexiblePlant(**{**FLEXIBLE, 'link_damping': 0.0, 'motor_damping': 0.0})
    joint = FlexibleMockJoint(plant, PERIOD)
    for _ in range(3000):
        joint.step(joint.check_torque(1.0))
    # the joint accelerates both bodies together: a / (I_l + I_m / (1 + K_T)) over 3 s
    assert joint.velocity == pytest.approx(3.0 / plant.low_frequency_inertia, rel=1e-3)
    assert joint.motor_velocity == pytest.approx(joint.velocity, rel=1e-3)


def test_saturation_clips_the_motor_torque():
    plant = FlexiblePlant(**{**FLEXIBLE, 'torque_gain': 0.0, 'torque_damping': 0.0})
    clipped = FlexibleMockJoint(plant, PERIOD, realism=Realism(torque_saturation=2.0))
    exact = FlexibleMockJoint(plant, PERIOD)
    for _ in range(50):
        clipped.step(clipped.check_torque(50.0))
        exact.step(exact.check_torque(2.0))
    assert clipped.position == exact.position and clipped.velocity == exact.velocity
    rigid = MockJoint(0.19, realism=Realism(torque_saturation=2.0))
    reference = MockJoint(0.19)
    rigid.step(rigid.check_torque(-9.0))
    reference.step(reference.check_torque(-2.0))
    assert rigid.position == reference.position


@pytest.mark.parametrize('make', [
    lambda realism: FlexibleMockJoint(FlexiblePlant(**FLEXIBLE), PERIOD, realism=realism),
    lambda realism: MockJoint(0.19, realism=realism),
])
def test_static_friction_holds_below_breakaway(make):
    joint = make(Realism(coulomb_friction=0.5, static_friction=2.0))
    for _ in range(20):  # u = 0.5 (1 + K_T) = 1.25 Nm < 2 Nm on the motor
        joint.step(joint.check_torque(0.5))
    assert joint.position == 0.0 and joint.velocity == 0.0
    for _ in range(20):
        joint.step(joint.check_torque(4.0))
    assert joint.position > 0.0 and joint.velocity > 0.0
    free = make(Realism())
    for _ in range(40):
        free.step(free.check_torque(4.0))
    assert free.position > joint.position  # friction took some torque


def test_noise_and_quantization_act_on_the_measurement_only():
    plant = FlexiblePlant(**FLEXIBLE)
    joint = FlexibleMockJoint(plant, PERIOD, realism=Realism(position_noise=1e-4,
                                                             encoder_resolution=1e-3, seed=3))
    exact = FlexibleMockJoint(plant, PERIOD)
    for _ in range(100):
        joint.step(joint.check_torque(5.0))
        exact.step(exact.check_torque(5.0))
    assert joint.position == exact.position
    measured = joint.measured_position()
    assert measured / 1e-3 == pytest.approx(round(measured / 1e-3), abs=1e-9)


def test_brake_holds_both_bodies_and_reset_restores():
    joint = FlexibleMockJoint(FlexiblePlant(**FLEXIBLE), PERIOD, initial_position=0.2,
                              limits=SafetyLimits(velocity_limit=0.05))
    for _ in range(200):
        joint.step(joint.check_torque(20.0))
    assert joint.braked and 'velocity_limit' in joint.why
    held = (joint.position, joint.motor_position)
    assert joint.velocity == 0.0 and joint.motor_velocity == 0.0
    joint.step(joint.check_torque(20.0))
    assert (joint.position, joint.motor_position) == held
    joint.reset()
    assert not joint.braked and joint.position == joint.motor_position == 0.2


def test_unusable_values_are_refused():
    with pytest.raises(ValueError, match='must be an integer'):
        FlexibleMockJoint(FlexiblePlant(**{**FLEXIBLE, 'torque_rate': 2500.0}), PERIOD)
    with pytest.raises(ValueError, match='torque_saturation'):
        FlexibleMockJoint(FlexiblePlant(**FLEXIBLE), PERIOD,
                          realism=Realism(torque_saturation=math.nan))
    with pytest.raises(ValueError, match='static_friction'):
        MockJoint(0.19, realism=Realism(static_friction=-1.0))
