"""Tests of haptic_settle.loop.wall: the spring-damper law and its parameter checks."""

import math

from haptic_settle.loop.wall import (
    check_command_layout,
    check_wall_parameter,
    JointPicker,
    WallLaw,
    WallLimits,
)
import pytest


def test_spring_damper_law():
    wall = WallLaw(stiffness=100.0, damping=2.0, setpoint=0.1, period=1e-3)
    assert wall.torque(0.3) == pytest.approx(-100.0 * 0.2)  # first sample: no damper term
    tau = wall.torque(0.31)
    assert tau == pytest.approx(-100.0 * 0.21 - 2.0 * 0.01 / 1e-3)
    wall.update(excitation=15.0)
    assert wall.torque(0.31) == pytest.approx(-100.0 * 0.21 + 15.0)


def test_torque_is_saturated():
    wall = WallLaw(1000.0, 0.0, limits=WallLimits(torque_limit=50.0))
    assert wall.torque(1.0) == -50.0
    assert wall.torque(-1.0) == 50.0


@pytest.mark.parametrize('name, value, words', [
    ('stiffness', math.nan, 'finite'),
    ('stiffness', -1.0, '>= 0'),
    ('damping', -0.5, '>= 0'),
    ('stiffness', 2.0e5, 'exceeds stiffness_limit'),
    ('damping', 1.0e4, 'exceeds damping_limit'),
    ('setpoint', math.inf, 'finite'),
    ('period', 0.0, '> 0'),
    ('stiffness', '100', 'must be a number'),
    ('damping', True, 'must be a number'),
])
def test_refusals_have_reasons_and_keep_old_values(name, value, words):
    limits = WallLimits()
    assert words in check_wall_parameter(name, value, limits)
    wall = WallLaw(100.0, 2.0, 0.0, 1e-3, limits)
    with pytest.raises(ValueError, match=words):
        wall.update(**{'stiffness': 50.0, name: value})
    assert (wall.stiffness, wall.damping, wall.setpoint, wall.period) == (100.0, 2.0, 0.0, 1e-3)


def test_accepts_limits_and_integers():
    limits = WallLimits(stiffness_limit=500.0, damping_limit=5.0)
    assert check_wall_parameter('stiffness', 500.0, limits) is None
    assert check_wall_parameter('damping', 0, limits) is None


def test_bad_limits_refused():
    with pytest.raises(ValueError, match='torque_limit'):
        WallLaw(1.0, 0.0, limits=WallLimits(torque_limit=-1.0))


def test_joint_picker_finds_the_joint_by_name_and_its_command_slot():
    picker = JointPicker('joint5', ['joint5', 'shoulder'])
    assert picker.pick(['shoulder', 'joint5', 'wrist'])
    assert (picker.index, picker.slot) == (1, 0)
    names = picker.names
    assert picker.pick(['shoulder', 'joint5', 'wrist']) and picker.names is names  # cached
    first = JointPicker()
    assert first.pick(['a', 'b']) and (first.index, first.slot) == (0, None)


@pytest.mark.parametrize('joint_name, command_joints, names, words', [
    ('elbow', None, ['shoulder', 'joint5'], "joint_name 'elbow' is not in the joint states"),
    ('', ['joint5'], ['shoulder', 'joint5'], "joint 'shoulder' is not in command_joints"),
    ('', None, [], 'is not in the joint states'),
])
def test_joint_picker_refuses_with_a_reason(joint_name, command_joints, names, words):
    picker = JointPicker(joint_name, command_joints)
    assert not picker.pick(names)
    assert words in picker.why and 'no command published' in picker.why
    assert picker.index is None


@pytest.mark.parametrize('interface, joint_name, command_joints, hold, words', [
    ('effort', 'j', [], [], 'command_interface must be one of'),
    ('float64_multi_array', 'j', [], [], 'needs command_joints'),
    ('float64_multi_array', 'j', ['a', 'a', 'j'], [], 'repeated'),
    ('float64_multi_array', 'j', ['a', 'b'], [], "joint_name 'j' is not in command_joints"),
    ('float64_multi_array', 'j', ['a', 'j'], [1.0, 0.0, 2.0], 'one value per command joint'),
    ('float64_multi_array', 'j', ['a', 'j'], [math.nan, 0.0], 'finite'),
])
def test_command_layout_refusals(interface, joint_name, command_joints, hold, words):
    assert words in check_command_layout(interface, joint_name, command_joints, hold)


def test_command_layout_accepted():
    assert check_command_layout('joint_state', '', [], []) is None
    assert check_command_layout('float64_multi_array', 'j', ['a', 'j'], [2.0, 0.0]) is None
    assert check_command_layout('float64_multi_array', '', ['a', 'j'], []) is None
    assert check_command_layout('float64_multi_array', '', ['a', 'j'], [1.5]) is None
