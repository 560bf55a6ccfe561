"""The virtual wall: the paper's discrete-time spring-damper (a discrete PD controller).

On every (delayed) joint state ``theta_k`` the wall answers with the torque
(paper Sect. II, Fig. 2: ``F_k = -(alpha chi_k + beta (chi_k - chi_{k-1}))`` in
physical units, plus the excitation torque of the experiment)::

    tau_k = -K (theta_k - setpoint) - B (theta_k - theta_{k-1}) / T + excitation

``K`` in Nm/rad, ``B`` in Nms/rad, ``T`` the sampling period in s, torques in Nm.  The
result is saturated to ``+-torque_limit``.  The first sample has no predecessor; its
damper term is zero (the joint is taken to be at rest).

A stale excitation is zeroed: one not set again within ``excitation_timeout`` seconds
(wall time, the ``clock`` given) is dropped at the next torque computed, so a killed
experiment leaves no torque step in force (the experiment re-sends the one in force,
docs/CONTRACT.md, Leaving the loop as found).  Pure Python, no rclpy.
"""

from dataclasses import dataclass
import math
import time

from haptic_settle.records.parameters import ParameterSpec

GAINS = ('stiffness', 'damping')
_P = ParameterSpec
#: The wall node's parameters; the guard's (:data:`.guard.GUARD_PARAMETERS`) and the
#: ros2_control interop ones (:data:`INTERFACE_PARAMETERS`) follow, in this order.
WALL_PARAMETERS = (
    _P('stiffness_limit', 1.0e5, 'largest accepted stiffness, Nm/rad', 1e-9, 1e12),
    _P('damping_limit', 1.0e3, 'largest accepted damping, Nms/rad', 1e-9, 1e9),
    _P('torque_limit', 100.0, 'commanded torque saturated to +- this, Nm', 1e-9, 1e9),
    _P('stiffness', 0.0, 'virtual stiffness K, Nm/rad', 0.0, 'stiffness_limit'),
    _P('damping', 0.0, 'virtual damping B, Nms/rad', 0.0, 'damping_limit'),
    _P('setpoint', 0.0, 'wall equilibrium, rad'),
    _P('period', 0.001, 'sampling period T, s', 1e-6, 1.0),
    _P('excitation_timeout', 2.0, 'an excitation not re-sent within this is zeroed, s of '
       'wall time (0: kept)', 0.0, 3600.0),
)
INTERFACE_PARAMETERS = (
    _P('joint_name', '', "joint picked from the states by name ('': the first)"),
    _P('command_interface', 'joint_state', 'joint_state | float64_multi_array'),
    _P('command_joints', ['joint'], "float64_multi_array: the controller's joints, in order"),
    _P('hold_efforts', [0.0], 'float64_multi_array: efforts of the other joints, Nm (one per '
       'command joint, or one for all)'),
)
LIVE = ('stiffness', 'damping', 'setpoint')
"""The parameters applied at once when set; every other one is read-only."""


@dataclass(frozen=True)
class WallLimits:
    """Bounds the wall's parameters must respect (set at start, fixed at run time)."""

    stiffness_limit: float = 1.0e5
    """Largest accepted stiffness K in Nm/rad."""
    damping_limit: float = 1.0e3
    """Largest accepted damping B in Nms/rad."""
    torque_limit: float = 1.0e3
    """The commanded torque is saturated to +- this, in Nm."""


def check_wall_parameter(name: str, value, limits: WallLimits):
    """Return why ``value`` is refused for wall parameter ``name``, or ``None`` if accepted.

    ``stiffness`` must lie in ``[0, stiffness_limit]``, ``damping`` in ``[0, damping_limit]``,
    ``period`` must be positive, ``setpoint`` and ``excitation`` finite.  Every value must be
    a real number (``bool`` is not), and never NaN or infinite.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f'{name} must be a number, got {type(value).__name__} {value!r}'
    if not math.isfinite(value):
        return f'{name} must be finite, got {value}'
    bounds = {
        'stiffness': (0.0, limits.stiffness_limit, 'stiffness_limit'),
        'damping': (0.0, limits.damping_limit, 'damping_limit'),
    }
    if name in bounds:
        low, high, limit_name = bounds[name]
        if value < low:
            return f'{name} must be >= 0, got {value}'
        if value > high:
            return f'{name} {value} exceeds {limit_name} {high}'
    if name == 'period' and value <= 0.0:
        return f'period must be > 0 s, got {value}'
    return None


def check_wall_limits(limits: WallLimits):
    """Return why the limits are unusable (each must be finite and > 0), or ``None``."""
    for name in ('stiffness_limit', 'damping_limit', 'torque_limit'):
        value = getattr(limits, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            return f'{name} must be a finite number > 0, got {value!r}'
    return None


class WallLaw:
    """Spring-damper law with validated, run-time changeable gains.

    :param stiffness: K in Nm/rad.
    :param damping: B in Nms/rad.
    :param setpoint: wall equilibrium in rad.
    :param period: sampling period T in s (the damper's difference quotient).
    :param limits: :class:`WallLimits`.
    :param excitation_timeout: an excitation not set again within this many seconds of
        ``clock`` is zeroed (0: kept until the next one).
    :param clock: monotonic time in s.
    :raises ValueError: with the reason, if any value is refused.
    """

    def __init__(self, stiffness: float, damping: float, setpoint: float = 0.0,
                 period: float = 1e-3, limits: WallLimits = WallLimits(),
                 excitation_timeout: float = 0.0, clock=time.monotonic):
        reason = check_wall_limits(limits)
        if reason:
            raise ValueError(reason)
        if not (math.isfinite(excitation_timeout) and excitation_timeout >= 0.0):
            raise ValueError(f'excitation_timeout must be finite and >= 0 s, '
                             f'got {excitation_timeout}')
        self.limits = limits
        self.excitation_timeout = excitation_timeout
        self._clock = clock
        self._excited_at = clock()
        self.stiffness = self.damping = self.setpoint = 0.0
        self.period = 1.0
        self.excitation = 0.0
        self.dropped = 0.0
        """The stale excitation last zeroed, Nm (the caller reports it and sets this to 0)."""
        self.update(stiffness=stiffness, damping=damping, setpoint=setpoint, period=period)
        self._previous = None

    def update(self, **values) -> None:
        """Set several parameters at once, all or nothing.

        :raises ValueError: naming the first refused value; then nothing changes.
        """
        for name, value in values.items():
            if name not in ('stiffness', 'damping', 'setpoint', 'period', 'excitation'):
                raise ValueError(f'unknown wall parameter {name!r}')
            reason = check_wall_parameter(name, value, self.limits)
            if reason:
                raise ValueError(reason)
        for name, value in values.items():
            setattr(self, name, float(value))
        if 'excitation' in values:
            self._excited_at = self._clock()
        self._gain_damper = self.damping / self.period

    def _stale(self) -> bool:
        """Whether the excitation in force was set longer than ``excitation_timeout`` ago."""
        return (self.excitation_timeout > 0.0
                and self._clock() - self._excited_at > self.excitation_timeout)

    def restart(self) -> None:
        """Forget the previous sample (a new driver run): the next damper term is 0."""
        self._previous = None

    def torque(self, theta: float) -> float:
        """Return the wall torque in Nm for the joint angle ``theta`` (rad) of the next tick."""
        previous = self._previous
        self._previous = theta
        velocity_term = 0.0 if previous is None else self._gain_damper * (theta - previous)
        if self.excitation and self._stale():
            self.dropped, self.excitation = self.excitation, 0.0
        tau = -self.stiffness * (theta - self.setpoint) - velocity_term + self.excitation
        limit = self.limits.torque_limit
        return limit if tau > limit else -limit if tau < -limit else tau


COMMAND_INTERFACES = ('joint_state', 'float64_multi_array')
"""How the wall publishes its command: a ``sensor_msgs/JointState`` (``effort[0]``, stamped
with the state it answers) or a ``std_msgs/Float64MultiArray`` for a ros2_control
``forward_command_controller`` with the effort interface (one value per controller joint)."""


def check_command_layout(interface: str, joint_name: str, command_joints, hold_efforts):
    """Return why the wall's command settings are unusable, or ``None``.

    ``float64_multi_array`` needs ``command_joints`` (the controller's joints, in its
    order, no repeats) containing ``joint_name`` (unless that is ``''``: the first joint
    of the states, checked when they arrive), and ``hold_efforts`` one finite value per
    command joint, or one for all, or none (zeros).
    """
    if interface not in COMMAND_INTERFACES:
        return f'command_interface must be one of {COMMAND_INTERFACES}, got {interface!r}'
    if interface == 'joint_state':
        return None
    if not command_joints:
        return ("command_interface 'float64_multi_array' needs command_joints (the joints "
                'of the effort controller, in its order)')
    if len(set(command_joints)) != len(command_joints):
        return f'command_joints has repeated names: {list(command_joints)}'
    if joint_name and joint_name not in command_joints:
        return f'joint_name {joint_name!r} is not in command_joints {list(command_joints)}'
    if len(hold_efforts) not in (0, 1, len(command_joints)):
        return (f'hold_efforts needs one value per command joint ({len(command_joints)}) '
                f'or one for all, got {len(hold_efforts)}')
    if not all(math.isfinite(value) for value in hold_efforts):
        return f'hold_efforts must be finite, got {list(hold_efforts)}'
    return None


class JointPicker:
    """Finds the wall's joint in multi-joint states (as ``joint_state_broadcaster`` sends).

    :param joint_name: the joint to pick; ``''`` picks the first (or only) one.
    :param command_joints: for a Float64MultiArray command, the controller's joints in
        order (the picked joint's slot is its index there); ``None`` for JointState.

    :meth:`pick` is called with every state's ``name`` list; the lookup is cached while
    the list stays the same.
    """

    def __init__(self, joint_name: str = '', command_joints=None):
        self.joint_name = joint_name
        self.command_joints = None if command_joints is None else list(command_joints)
        self.names = None
        self.index = self.slot = None
        self.why = None

    def pick(self, names) -> bool:
        """Resolve ``index`` (in ``names``) and ``slot`` (in the command); False: refused.

        A refusal leaves the reason in ``why``; it is re-evaluated only when ``names``
        changes (``names`` is then a new list: compare it by identity to log once).
        """
        if names == self.names:
            return self.index is not None
        self.names = list(names)
        self.index = self.slot = None
        name = self.joint_name or (names[0] if names else None)
        if name is None or name not in names:
            self.why = (f'joint_name {self.joint_name!r} is not in the joint states '
                        f'{list(names)}: no command published')
            return False
        if self.command_joints is not None and name not in self.command_joints:
            self.why = (f'joint {name!r} is not in command_joints {self.command_joints}: '
                        f'no command published')
            return False
        self.why = None
        self.index = list(names).index(name)
        self.slot = None if self.command_joints is None else self.command_joints.index(name)
        return True
