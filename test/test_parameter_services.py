"""Dump, get and load of every parameter of every node, through the parameter services.

As ros2cli does it: ``ros2 param dump`` is ListParameters then GetParameters of all the
names, written as ``{fqn: {ros__parameters: ...}}`` YAML; ``ros2 param get`` is
GetParameters of one name; ``ros2 param load`` is SetParameters of a file's values (the
read-only ones are refused with the reason, the live ones set); and the dump used as a
``--params-file`` starts a node with the same values.
"""

from haptic_settle.cli.bringup import loop_parameters, write_params_file
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
import yaml

NODES = ('joint_driver', 'delay_injection', 'virtual_wall', 'analysis', 'experiment')


def dump(graph, node):
    """Return what ``ros2 param dump /node`` writes, parsed: ``{name: value}``."""
    names = graph.call(ListParameters, f'/{node}/list_parameters',
                       ListParameters.Request()).result.names
    assert names, node
    response = graph.call(GetParameters, f'/{node}/get_parameters',
                          GetParameters.Request(names=list(names)))
    assert len(response.values) == len(names), (
        f'{node}: get_parameters answered {len(response.values)} of {len(names)} names')
    not_set = [n for n, v in zip(names, response.values, strict=True)
               if v.type == ParameterType.PARAMETER_NOT_SET]
    assert not not_set, f'{node}: not set: {not_set}'
    values = {n: parameter_value_to_python(v)
              for n, v in zip(names, response.values, strict=True)}
    text = yaml.dump({f'/{node}': {'ros__parameters': values}}, sort_keys=False)
    return text, yaml.safe_load(text)[f'/{node}']['ros__parameters']


def get_each(graph, node, names):
    """``ros2 param get /node name`` for every name: each answers with one set value."""
    for name in names:
        response = graph.call(GetParameters, f'/{node}/get_parameters',
                              GetParameters.Request(names=[name]))
        assert len(response.values) == 1, (node, name)
        assert response.values[0].type != ParameterType.PARAMETER_NOT_SET, (node, name)


def load(graph, node, values):
    """``ros2 param load /node file``: SetParameters of every value; return the results."""
    request = SetParameters.Request(parameters=[
        Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
    results = graph.call(SetParameters, f'/{node}/set_parameters', request).results
    return dict(zip(values, results, strict=True))


@pytest.mark.ros
@pytest.mark.timeout(240)
def test_dump_get_load_of_every_parameter_of_every_node(ros_graph, tmp_path):
    parameters = loop_parameters('ros2_control_example')    # every array parameter set
    params_file = write_params_file(parameters, tmp_path / 'loop.yaml')
    remap = {'joint_command': '/effort_controller/commands'}
    for name in ('joint_driver', 'delay_injection', 'virtual_wall'):
        ros_graph.start(name, params_file=params_file, remap=remap)
    ros_graph.start('analysis')
    # The experiment idles (it waits for a wall that never comes), so no trial changes the
    # wall's gains between the dump and the load.
    ros_graph.start('experiment', params={'bag': str(tmp_path / 'bag'), 'joint_name': 'joint5',
                                          'wall_node': 'absent_wall'}, expect_exit=True)
    dumps = {}
    for node in NODES:
        text, values = dump(ros_graph, node)
        dumps[node] = values
        get_each(ros_graph, node, values)
        (tmp_path / f'{node}.yaml').write_text(text)
        results = load(ros_graph, node, values)
        for name, result in results.items():
            assert result.successful or 'read-only' in result.reason, (node, name, result)
        assert dump(ros_graph, node)[1] == values, f'{node}: load changed a value'
    assert dumps['virtual_wall']['command_joints'] == ['shoulder', 'joint5', 'wrist']
    assert dumps['virtual_wall']['hold_efforts'] == [0.0, 0.0, 0.0]
    assert dumps['joint_driver']['joint_names'] == ['shoulder', 'joint5', 'wrist']
    # the dump as a parameters file starts the node with the same values
    for node in ('joint_driver', 'virtual_wall', 'delay_injection'):
        process = [p for p in ros_graph.processes if p.label.endswith(node)][0]
        ros_graph.stop(process)
        ros_graph.start(node, params_file=tmp_path / f'{node}.yaml', remap=remap)
        assert dump(ros_graph, node)[1] == dumps[node], node


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_defaults_dump_and_load(ros_graph, tmp_path):
    """Nodes on their defaults (no parameters file): the array defaults dump too."""
    for name in ('joint_driver', 'virtual_wall'):
        ros_graph.start(name)
    driver = dump(ros_graph, 'joint_driver')[1]
    wall = dump(ros_graph, 'virtual_wall')[1]
    assert driver['joint_names'] == [driver['joint_name']] == ['joint']
    assert wall['command_joints'] == ['joint'] and wall['hold_efforts'] == [0.0]
    results = load(ros_graph, 'virtual_wall', {'stiffness': 10.0, 'command_joints': ['a']})
    assert results['stiffness'].successful
    assert not results['command_joints'].successful
    assert 'read-only' in results['command_joints'].reason
