"""The joint driver's plant parameters: plant_model rigid | flexible, refused bad values."""

import json
import re

from haptic_settle.loop.flexible_joint import FlexibleMockJoint
from haptic_settle.loop.mock_joint import MockJoint
from haptic_settle.nodes.common import STATUS_QOS
from haptic_settle.nodes.joint_driver import build_joint, PARAMETERS
from haptic_settle.theory.plants import (
    FlexiblePlant,
    plant_from_parameters,
    PLANT_PARAMETERS,
    plant_parameters,
)
import pytest
from ros_harness import RosGraph
from std_msgs.msg import String

DEFAULTS = {spec.name: spec.default for spec in PARAMETERS}


def test_every_plant_parameter_is_declared_with_its_range():
    declared = {spec.name: (spec.low, spec.high) for spec in PARAMETERS}
    for spec in PLANT_PARAMETERS:
        assert declared[spec.name] == (spec.low, spec.high)


def test_build_joint_picks_the_model():
    assert type(build_joint(DEFAULTS)) is MockJoint
    joint = build_joint({**DEFAULTS, 'plant_model': 'flexible'})
    assert isinstance(joint, FlexibleMockJoint) and joint.plant.torque_rate == 3000.0


@pytest.mark.parametrize('change, reason', [
    ({'plant_model': 'elastic'}, 'plant_model must be one of rigid, flexible'),
    ({'plant_model': 'flexible', 'torque_rate': 2500.0}, 'torque_rate * period must be'),
])
def test_build_joint_refuses_a_bad_plant_with_the_reason(change, reason):
    with pytest.raises(ValueError, match=re.escape(reason)):
        build_joint({**DEFAULTS, **change})


@pytest.mark.ros
def test_driver_refuses_a_bad_plant_at_start_with_one_line(tmp_path):
    graph = RosGraph(tmp_path)  # not the fixture: this exit code 2 is the expected outcome
    try:
        process = graph.start('joint_driver', node=None, expect_exit=True,
                              params={'plant_model': 'flexible', 'torque_rate': 2500.0})
        assert process.wait(60) == 2
        output = process.output()
    finally:
        graph.close()
    assert 'Traceback' not in output
    errors = [line for line in output.splitlines() if 'error' in line.lower()]
    assert len(errors) == 1 and 'torque_rate * period must be an integer' in errors[0]


def test_plant_parameters_invert_plant_from_parameters():
    for model in ('rigid', 'flexible'):
        plant = plant_from_parameters({'plant_model': model, 'torque_gain': 2.5})
        assert plant_from_parameters(plant_parameters(plant)) == plant
        assert plant_parameters(plant)['plant_model'] == model


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_the_start_status_declares_the_plant_the_driver_runs(ros_graph):
    # The experiment records it (a ``driver`` event): the identification takes the torque
    # loop's settings from it.
    params = {'plant_model': 'flexible', 'torque_gain': 2.5, 'torque_rate': 4000.0,
              'link_damping': 0.25}
    status = ros_graph.subscribe('driver_status', String, STATUS_QOS)
    ros_graph.start('joint_driver', params=params)
    ros_graph.spin_until(lambda: status, 20, 'the start status')
    start = json.loads(status[0].data)
    assert start['event'] == 'start'
    assert start['plant'] == plant_parameters(plant_from_parameters(params))
    assert start['plant'] | params == start['plant']        # the values it was given
    assert isinstance(plant_from_parameters(start['plant']), FlexiblePlant)
