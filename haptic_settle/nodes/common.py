"""What the nodes share: executor choice, QoS profiles, stamps, parameter declaration.

Spinning and shutdown live in :mod:`haptic_settle.nodes.runtime`.

Executor: ``rclpy.experimental.EventsExecutor`` where it exists (Jazzy's rclpy 7.1.x),
else ``SingleThreadedExecutor``; ``--executor events|single`` on a node's command line
(before ``--ros-args``) forces one (the benchmark compares them).

QoS of the 1 kHz loop topics (all reliable; see bench/loop.py and docs/CONTRACT.md, Topics):

- ``joint_states``: published volatile, keep last 1000 (``STATE_QOS``); the delay node
  reads it keep last 1 (``INPUT_QOS``).  Not deeper: a reliable writer keeps every sample a
  reader has not acknowledged, and a reader that vanished without leaving (a SIGKILLed
  experiment) is one until its participant's lease expires (Fast DDS: 20 s); with 100000
  samples a reader joining meanwhile (the resumed experiment) got no state for up to 30 s
  (docs/benchmarks.md, Never stalls).  A lockstep loop is held within ``pace_lead_ticks``
  of its recorders (:mod:`haptic_settle.loop.pace`), far inside that history, so they
  lose nothing; a realtime recorder must keep within 1 s, and a trial it misses a sample
  of is run again.
  A lockstep driver that waits for an answer re-sends the outstanding state every
  ``RESEND_S``; the delay node ignores a state with the stamp of the last one it took, so
  re-sends are harmless, start-up order does not matter, and a restarted delay node picks
  the loop up again (a restarted driver: docs/CONTRACT.md, Stamps).
- ``delayed_joint_states``: transient local, keep last 1 (``LATCHED_QOS``): a wall
  that joins late (or is restarted) gets the last state and answers it.
- ``joint_command``: published transient local, keep last 1000 (``COMMAND_QOS``); the
  driver reads it ``LATCHED_QOS``, so the answer to the first state is never lost to
  discovery.  Not deeper: Fast DDS sends a transient-local writer's history to every
  reader that matches it later, and with 100000 samples a reader that joined a running
  loop (an experiment, a restarted driver) got no sample for up to minutes while the
  wall's ``publish`` slowed the loop to a crawl (``bench/qos.py``).  As for
  ``joint_states``, the recorders are paced in lockstep and keep within 1 s in realtime.

``driver_status``: reliable, transient local, depth 100 (docs/CONTRACT.md, Topics). ``excitation``
is subscribed reliable, volatile, depth 10 (the ROS default): publish it reliably.
"""

import math
import re

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

try:
    from rclpy.experimental import EventsExecutor
except ImportError:  # rclpy before Jazzy
    EventsExecutor = None


def _reliable(depth, durability=DurabilityPolicy.VOLATILE):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


STATE_QOS = _reliable(1000)
"""The driver's ``joint_states`` publisher."""
INPUT_QOS = _reliable(1)
"""The delay node's ``joint_states`` subscription."""
LATCHED_QOS = _reliable(1, DurabilityPolicy.TRANSIENT_LOCAL)
"""``delayed_joint_states`` (both ends), the driver's ``joint_command`` reader, ``clock``."""
COMMAND_QOS = _reliable(1000, DurabilityPolicy.TRANSIENT_LOCAL)
"""The wall's ``joint_command`` publisher (not deeper: see the module docstring)."""
RESEND_S = 0.05
"""A lockstep driver re-sends the state it waits an answer for this often (s)."""
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""QoS of ``driver_status`` (and ``trials``/``trial_results``; docs/CONTRACT.md, Topics)."""
EVENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""QoS the wall subscribes ``excitation`` with: the ROS default (reliable, depth 10).

A best-effort subscription could miss a step published right after discovery; publish
``excitation`` reliably (e.g. ``create_publisher(Float64, 'excitation', 10)``)."""
PACE_QOS = _reliable(10)
"""QoS of the ``pace`` reports (haptic_settle.loop.pace): the ROS default, reliable depth 10."""
PACE_SILENCE_S = 2.0
"""A pacer that has not reported for this long is waited for no more (s of wall time)."""
PACE_EVERY = 25
"""A pacer reports after this many states it took (and every housekeeping period)."""
STATS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""QoS of the driver's ``tick_stats`` reports."""
RECORD_QOS = _reliable(100000)
"""QoS of the experiment's recording subscriptions: reliable with a deep queue (nothing is
dropped while a trial ends or a service answer is handled)."""
EXCITATION_QOS = _reliable(10, DurabilityPolicy.TRANSIENT_LOCAL)
"""The experiment's ``excitation`` publisher."""

NS_PER_S = 1_000_000_000
EXECUTORS = ('events', 'single')


def executor_names():
    """Return the executor names usable here, the default first."""
    return EXECUTORS if EventsExecutor is not None else EXECUTORS[1:]


def make_executor(kind=None):
    """Return an executor: ``'events'`` (EventsExecutor), ``'single'`` or None (best there is).

    Raises
    ------
    ValueError
        If the requested executor does not exist in this rclpy.
    """
    kind = kind or executor_names()[0]
    if kind not in executor_names():
        raise ValueError(f'executor {kind!r} is not available (choose from {executor_names()})')
    return EventsExecutor() if kind == 'events' else SingleThreadedExecutor()


def stamp_ns(stamp) -> int:
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def set_stamp(stamp, ns: int) -> None:
    """Write integer nanoseconds into a ``builtin_interfaces/Time`` in place."""
    stamp.sec, stamp.nanosec = divmod(ns, NS_PER_S)


def period_ns(period: float) -> int:
    """Return a sampling period in s as integer nanoseconds (stamps are exact multiples)."""
    return round(period * NS_PER_S)


_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}
_ARRAYS = {float: Parameter.Type.DOUBLE_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
           str: Parameter.Type.STRING_ARRAY}


def declare_parameters(node, table, live=(), defaults=None) -> dict:
    """Declare the parameters of ``table`` with descriptors; return their values by name.

    The one way every node declares its parameters (docs/CONTRACT.md, Parameters).

    Parameters
    ----------
    node : rclpy.node.Node
        The node.
    table : iterable of ParameterSpec
        The parameters (:class:`~haptic_settle.records.parameters.ParameterSpec`), in
        the order they are declared.  A range bound that is a string is the value of
        that parameter, declared before.
    live : collection of str
        The names that stay writable (the node applies them at once); every other one
        is declared read-only.
    defaults : mapping, optional
        Defaults that depend on the node (name -> value), in place of the table's.

    Returns
    -------
    dict
        ``{name: value}``.

    Raises
    ------
    ValueError
        If an override is out of range: one sentence naming the parameter, the value, the
        range and the description (with its unit); or an array parameter without a
        default.
    rclpy.exceptions.ParameterException
        If the override is of the wrong type (the message names it).
    """
    values = {}
    for spec in table:
        default = (defaults or {}).get(spec.name, spec.default)
        low, high = (values[b] if isinstance(b, str) else b for b in (spec.low, spec.high))
        values[spec.name] = _declare(node, spec.name, default, spec.text, low, high,
                                     read_only=spec.name not in live)
    return values


def _declare(node, name, default, description, low, high, read_only):
    """Declare one parameter (see :func:`declare_parameters`); return its value.

    An array parameter (a list default) needs a non-empty default: a parameter declared
    with a type but no value is *not set*, and rclpy then answers a whole
    ``get_parameters`` request (``ros2 param dump``, ``ros2 param get``) with nothing; an
    empty list has no type (rclpy takes it as a byte array, and ``ros2 param dump``
    writes ``[]``, which no parameters file can type back).
    """
    if isinstance(default, list):
        if not default:
            raise ValueError(f'{name}: an array parameter needs a non-empty default')
        kind = _ARRAYS[type(default[0])]
        descriptor = ParameterDescriptor(description=description, read_only=read_only,
                                         type=kind.value)
        return list(node.declare_parameter(name, Parameter(name, kind, list(default)).value,
                                           descriptor).value)
    kind = type(default)
    descriptor = ParameterDescriptor(description=description, read_only=read_only,
                                     type=_TYPES[kind])
    if low is not None or high is not None:
        if kind is float:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=-math.inf if low is None else float(low),
                to_value=math.inf if high is None else float(high), step=0.0)]
        else:
            descriptor.integer_range = [IntegerRange(
                from_value=low, to_value=high, step=1)]
    try:
        return node.declare_parameter(name, default, descriptor).value
    except InvalidParameterValueException as error:
        value = re.match(r'Invalid parameter value \((.*)\) for parameter', str(error))
        given = value.group(1) if value else 'the value given'
        span = ' to '.join('no limit' if math.isinf(v) else f'{v:g}'
                           for v in (-math.inf if low is None else low,
                                     math.inf if high is None else high))
        raise ValueError(f'{name} must be from {span} ({description}), not {given}') from None


def integers_as_doubles(node):
    """Let ``ros2 param set node x 100`` set a double parameter (100 -> 100.0).

    Returns a pre-set callback for ``add_pre_set_parameters_callback``.  Other types
    (strings, bools, ...) still reach rclpy's type check and are refused with a reason.
    """
    def convert(parameters):
        converted = []
        for parameter in parameters:
            if (parameter.type_ == Parameter.Type.INTEGER and node.has_parameter(parameter.name)
                    and node.describe_parameter(parameter.name).type
                    == ParameterType.PARAMETER_DOUBLE):
                parameter = Parameter(parameter.name, Parameter.Type.DOUBLE,
                                      float(parameter.value))
            converted.append(parameter)
        return converted
    return convert


def validating_callback(check):
    """Return an on-set-parameters callback refusing the first value ``check`` objects to.

    ``check(name, value)`` returns a reason (str) or None.  rclpy has already refused
    wrong types, read-only parameters and values outside the descriptor range; a
    refusal leaves every parameter of the request at its old value.
    """
    def callback(parameters):
        for parameter in parameters:
            value = parameter.value
            if isinstance(value, float) and not math.isfinite(value):
                return SetParametersResult(successful=False,
                                           reason=f'{parameter.name} must be finite, got {value}')
            reason = check(parameter.name, value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)
    return callback
