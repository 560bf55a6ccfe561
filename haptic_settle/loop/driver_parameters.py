"""The mock joint driver's parameters and the joint they describe (free of rclpy).

:data:`DRIVER_PARAMETERS` is the table ``haptic_settle.nodes.joint_driver`` declares (with
the process's real-time settings, ``haptic_settle.nodes.hygiene``); :data:`LIVE` are the
ones it applies at once when set (docs/CONTRACT.md, Parameters); :func:`build_joint` turns
their values into the simulated joint, rigid, flexible (:mod:`haptic_settle.theory.plants`)
or a MuJoCo arm's (:mod:`haptic_settle.loop.mujoco_joint`), and :func:`declared_plant` into
the plant the driver declares in its start status.
"""

from dataclasses import asdict, replace
import math

from haptic_settle.loop.flexible_joint import make_joint
from haptic_settle.loop.mock_joint import MockJoint, Realism, SafetyLimits
from haptic_settle.records.choices import Clock, PlantKind
from haptic_settle.records.parameters import ParameterSpec
from haptic_settle.theory.plants import (
    check_plant,
    plant_from_parameters,
    PLANT_PARAMETERS,
    plant_parameters,
)

INF = math.inf
_P = ParameterSpec
#: The driver's parameters: the plant's (:data:`~haptic_settle.theory.plants.PLANT_PARAMETERS`),
#: then the joint's, the clock's and the interface's.
DRIVER_PARAMETERS = (
    *PLANT_PARAMETERS,
    _P('period', 0.001, 'sampling period T, s', 1e-6, 1.0),
    _P('intrinsic_delay_ticks', 0, "the robot's own loop delay, ticks", 0, 1000),
    _P('initial_position', 0.0, 'start (and reset) angle, rad'),
    _P('clock', Clock.LOCKSTEP.value, 'lockstep | realtime'),
    _P('position_limit', 3.0, 'brake beyond |theta|, rad', 1e-9, INF),
    _P('velocity_limit', 20.0, 'brake beyond |theta_dot|, rad/s', 1e-9, INF),
    _P('torque_limit', 200.0, 'brake beyond |tau|, Nm', 1e-9, INF),
    _P('command_timeout', 0.5,
       'brake if no command for this long (wall time, s; armed once a wall is matched)',
       1e-3, 3600.0),
    _P('brake_reset', False, 'set true to release the brake (flips back)'),
    _P('position_noise', 0.0, 'std dev of measured-position noise, rad', 0.0, 1.0),
    _P('encoder_resolution', 0.0, 'position quantization, rad (0: off)', 0.0, 1.0),
    _P('coulomb_friction', 0.0, 'Coulomb friction torque, Nm (0: off)', 0.0, 1e4),
    _P('torque_saturation', INF, 'the actuator clips the torque at +- this, Nm (inf: off)',
       1e-9, INF),
    _P('noise_seed', 0, 'seed of the position noise', 0, 2**31 - 1),
    _P('stats_interval', 1.0, 'tick statistics report interval, s', 0.01, 3600.0),
    _P('pace_lead_ticks', 100, 'lockstep: state j waits until every pacer (the experiment) '
       'has taken state j - this, ticks (0: never waits)', 0, 100000),
    _P('joint_name', 'joint', 'name in joint_states'),
    _P('active_joint', '', "the simulated joint of joint_names ('': the first)"),
    _P('command_interface', 'joint_state', 'joint_state | float64_multi_array'),
)
LAYOUT_PARAMETERS = (
    _P('joint_names', ['joint'], 'joints in joint_states (default: the joints of a MuJoCo model, '
       'else [joint_name])'),
)
"""Declared once the joint is built (its default is the joint's names)."""
LIMITS = ('position_limit', 'velocity_limit', 'torque_limit')
LIVE = (*LIMITS, 'command_timeout', 'brake_reset')
"""The parameters applied at once when set (see the module docstring)."""


def apply_live(joint: MockJoint, clock, name: str, value) -> bool:
    """Apply the live parameter ``name`` set to ``value`` (checked by the node's callbacks).

    A limit goes to ``joint.limits``, ``command_timeout`` to the
    :class:`~haptic_settle.loop.driver_clock.DriverClock` ``clock``; return whether it
    asks for the brake to be released (``brake_reset`` set true).
    """
    if name in LIMITS:
        joint.limits = replace(joint.limits, **{name: value})
    elif name == 'command_timeout':
        clock.command_timeout_s = value
    return name == 'brake_reset' and bool(value)


def build_joint(p: dict) -> MockJoint:
    """Return the joint of the declared parameters ``p`` (:data:`DRIVER_PARAMETERS`).

    ``plant_model`` picks the rigid, the flexible or the MuJoCo joint; raises ValueError
    (one line) on a bad plant (e.g. ``torque_rate * period`` not an integer, an MJCF
    file MuJoCo refuses, an ``active_joint`` the model does not have).
    """
    realism = Realism(position_noise=p['position_noise'],
                      encoder_resolution=p['encoder_resolution'],
                      coulomb_friction=p['coulomb_friction'],
                      torque_saturation=p['torque_saturation'], seed=p['noise_seed'])
    limits = SafetyLimits(**{k: p[k] for k in LIMITS})
    if p['plant_model'] == PlantKind.MUJOCO:
        from haptic_settle.loop.mujoco_joint import MujocoJoint  # imports MuJoCo: only here
        from haptic_settle.theory.mujoco_model import braked_model, mujoco_parameters
        values = mujoco_parameters(p)
        arm = braked_model(values['model_file'], values['active_joint'], values['keyframe'])
        return MujocoJoint(arm, p['period'], p['initial_position'], limits, realism,
                           values['integrator'], values['physics_steps'],
                           values['gravity_compensation'])
    plant = plant_from_parameters(p)
    reason = check_plant(plant, p['period'])
    if reason:
        raise ValueError(reason)
    return make_joint(plant, p['period'], p['initial_position'], limits, realism)


def declared_plant(p: dict, joint: MockJoint) -> dict:
    """Return the plant the driver declares in its start status (docs/CONTRACT.md).

    Its parameters (:func:`~haptic_settle.theory.plants.plant_parameters`); for a MuJoCo
    joint its ``mujoco`` parameters with the active joint and the fields of the theory's
    rigid plant of that joint (``inertia`` = ``M_jj + armature``, ``damping``,
    ``stiffness``).
    """
    if p['plant_model'] != PlantKind.MUJOCO:
        return plant_parameters(plant_from_parameters(p))
    names = [spec.name for spec in PLANT_PARAMETERS if spec.model == PlantKind.MUJOCO]
    return {'plant_model': PlantKind.MUJOCO.value, **{name: p[name] for name in names},
            'active_joint': joint.arm.active_joint, **asdict(joint.plant)}
