"""``--help`` of the node executables: the usage and every parameter, read off the node.

The parameters are the ones the node's constructor declares, with the descriptors it
declares them with (default, description, range, live or read-only), so the help can
never drift from the node.  They are read without rclpy: the constructor runs on
:class:`_Recorder`, a stand-in for ``rclpy.node.Node`` that records each
``declare_parameter`` (answering with the default) and stops the constructor at its
first other call into rclpy (a publisher, a subscription, a logger, ...).  So ``--help``
initializes no context, creates no DDS participant, opens no bag and starts nothing.

A node's constructor therefore declares all of its parameters before it creates
anything (the rule every node of this package follows).

Used through :class:`ParametersHelp`, an ``argparse`` action (``-h``/``--help``) that
prints the parser's help, then the parameters of the given nodes, and exits 0.
"""

import argparse
from dataclasses import dataclass
import importlib
import inspect
import math
import sys

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

_TYPE_NAMES = {
    ParameterType.PARAMETER_BOOL: 'bool', ParameterType.PARAMETER_INTEGER: 'integer',
    ParameterType.PARAMETER_DOUBLE: 'double', ParameterType.PARAMETER_STRING: 'string',
    ParameterType.PARAMETER_BOOL_ARRAY: 'bool[]',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer[]',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double[]',
    ParameterType.PARAMETER_STRING_ARRAY: 'string[]',
}
#: What a recorded constructor may call on itself: the parameter API.
_RECORDED = frozenset({
    'declare_parameter', 'has_parameter', 'describe_parameter',
    'add_pre_set_parameters_callback', 'add_on_set_parameters_callback',
    'add_post_set_parameters_callback'})
_NODE_API = frozenset(name for name in dir(Node) if not name.startswith('__')) - _RECORDED


@dataclass(frozen=True)
class ParameterRow:
    """One declared parameter, as ``--help`` shows it."""

    name: str
    type: str  # noqa: A003 (the column names of --help)
    default: str
    range: str  # noqa: A003
    status: str
    """``live`` or ``read-only`` (docs/CONTRACT.md, Parameters)."""
    description: str


class _BeyondParametersError(Exception):
    """The recorded constructor called rclpy beyond declaring parameters: all are in."""


class _Recorder(Node):
    """Takes the place of ``rclpy.node.Node`` under a node class (see the module docstring)."""

    def __init__(self, *args, **kwargs):  # rclpy's Node.__init__ is never run
        self._declared = {}

    def __getattribute__(self, name):
        if name in _NODE_API:
            raise _BeyondParametersError(name)
        return object.__getattribute__(self, name)

    def declare_parameter(self, name, value=None, descriptor=None, ignore_override=False):
        descriptor = descriptor or ParameterDescriptor()
        self._declared[name] = (value, descriptor)
        if isinstance(value, Parameter.Type):
            return Parameter(name)
        return Parameter(name, value=value)

    def has_parameter(self, name):
        return name in self._declared

    def describe_parameter(self, name):
        return self._declared[name][1]

    def add_pre_set_parameters_callback(self, callback):
        return callback

    add_on_set_parameters_callback = add_post_set_parameters_callback = \
        add_pre_set_parameters_callback


def _number(value) -> str:
    return repr(value) if not (isinstance(value, float) and math.isinf(value)) else (
        'inf' if value > 0 else '-inf')


def _row(name, value, descriptor) -> ParameterRow:
    ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
    span = '-' if not ranges else f'{_number(ranges[0].from_value)}..' \
                                  f'{_number(ranges[0].to_value)}'
    default = '[] (unset)' if isinstance(value, Parameter.Type) else repr(value)
    return ParameterRow(name, _TYPE_NAMES.get(descriptor.type, 'any'), default, span,
                        'read-only' if descriptor.read_only else 'live',
                        descriptor.description)


def parameter_rows(node_class) -> list[ParameterRow]:
    """Return the parameters ``node_class``'s constructor declares, in declaration order.

    Raises
    ------
    ValueError
        If the constructor declared none before its first other rclpy call.
    """
    recorder = type(f'{node_class.__name__}Parameters', (node_class, _Recorder), {})
    instance = recorder.__new__(recorder)
    try:
        instance.__init__()
    except _BeyondParametersError:
        pass
    declared = object.__getattribute__(instance, '_declared')
    if not declared:
        raise ValueError(f'{node_class.__name__} declares no parameter before using rclpy')
    return [_row(name, value, descriptor) for name, (value, descriptor) in declared.items()]


def format_parameters(node_class) -> str:
    """Return the parameter section of ``node_class``'s help (its declarations)."""
    default_name = inspect.signature(node_class.__init__).parameters.get('node_name')
    node_name = node_class.__name__ if default_name is None else default_name.default
    lines = [f'parameters of {node_name} (--ros-args -p NAME:=VALUE or --params-file FILE; '
             f'live: ros2 param set applies it at once, read-only: set at start):']
    for row in parameter_rows(node_class):
        lines.append(f'  {row.name} ({row.type}, default {row.default}, range {row.range}, '
                     f'{row.status})')
        lines.append(f'      {row.description}')
    return '\n'.join(lines)


def resolve(spec):
    """Return the node class of ``spec``: a class, or ``'module:Class'``."""
    if not isinstance(spec, str):
        return spec
    module, _, name = spec.partition(':')
    return getattr(importlib.import_module(module), name)


class ParametersHelp(argparse.Action):
    """``-h``/``--help``: print the parser's help and the parameters of ``nodes``; exit 0.

    Parameters
    ----------
    nodes : sequence of class or str
        The node classes (or ``'module:Class'``, imported only when help is asked for)
        whose parameters to list, under the node name their constructor defaults to.
    """

    def __init__(self, option_strings, dest, nodes=(), **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help='show this help (usage and parameters) and exit', **kwargs)
        self.nodes = nodes

    def __call__(self, parser, namespace, values, option_string=None):
        """Print the help and the parameters, exit 0."""
        sections = [parser.format_help().rstrip()]
        sections += [format_parameters(resolve(node_class)) for node_class in self.nodes]
        print('\n\n'.join(sections))
        sys.stdout.flush()
        parser.exit(0)
