"""The experiment node's parameters, and what is made of them (free of rclpy).

:data:`PARAMETERS` is the one table of the node's parameters (name, default,
description, range; the trial's own, :data:`~haptic_settle.experiment.runner.TRIAL_PARAMETERS`,
and the adaptive search's, :data:`~haptic_settle.experiment.adaptive.SEARCH_PARAMETERS`,
among them), in the order of the bag's ``config`` record; the node declares
them all read-only (see ``haptic_settle.nodes.experiment``).  :func:`make_runner` turns
their values into the trial :class:`~haptic_settle.experiment.runner.Runner`: its
:class:`~haptic_settle.experiment.runner.TrialSettings`, the parking gains and the
schedule of ``mode``.
"""

from collections.abc import Callable, Mapping
import math

from haptic_settle.experiment.adaptive import (
    AdaptiveSchedule,
    SEARCH_PARAMETERS,
    SearchSettings,
)
from haptic_settle.experiment.parking import park_gains
from haptic_settle.experiment.runner import Runner, TRIAL_PARAMETERS, TrialSettings
from haptic_settle.experiment.schedules import GridSchedule, Schedule, StaircaseSchedule
from haptic_settle.records.choices import Mode
from haptic_settle.records.parameters import ParameterSpec

_INF = math.inf
_P = ParameterSpec
#: The experiment node's parameters (units in the descriptions; the paper's values
#: where it gives them).
PARAMETERS = (
    _P('mode', Mode.PROTOCOL.value, 'protocol (Sect. VI.A staircase) | grid | adaptive'),
    _P('added_delays_ticks', [0], 'added delays to run, ticks (paper: 0..6)'),
    _P('damping_list', [float(b) for b in range(41)],
       'protocol: dampings B, Nms/rad (paper: 0..40)'),
    _P('K_coarse_step', 200.0, 'protocol: coarse stiffness step, Nm/rad', 1e-9, _INF),
    _P('refine_fraction', 0.2, 'protocol: refinement step / coarse step', 0.01, 0.99),
    _P('K_max', 1.0e5, 'largest stiffness tested, Nm/rad', 1e-9, _INF),
    _P('grid_K_list', [1000.0], 'grid: stiffnesses, Nm/rad'),
    _P('grid_B_list', [10.0], 'grid: dampings, Nms/rad'),
    *SEARCH_PARAMETERS,
    *TRIAL_PARAMETERS,
    _P('inertia', 0.19, 'model inertia for the parking gains, kg m^2', 1e-12, _INF),
    _P('plant_damping', 0.0, 'model physical damping b, Nms/rad', 0.0, _INF),
    _P('plant_stiffness', 0.0, 'model physical stiffness k, Nm/rad', 0.0, _INF),
    _P('park_stiffness', 0.0, 'parking K, Nm/rad (0: fastest-decay gains of the model)',
       0.0, _INF),
    _P('park_damping', 0.0, 'parking B, Nms/rad (0: from the model)', 0.0, _INF),
    _P('joint_name', '', "joint of joint_states the wall renders on ('': the only one)"),
    _P('bag', 'experiment_bag', 'bag directory (rosbag2, MCAP)'),
    _P('resume', False, 'continue the bag after its last finished trial'),
    _P('record_delayed_states', False, 'also record delayed_joint_states'),
    _P('wall_node', 'virtual_wall', 'wall node name'),
    _P('delay_node', 'delay_injection', 'delay node name'),
    _P('driver_node', 'joint_driver', 'driver node name'),
    _P('service_timeout', 30.0, 'answer to a parameter change within this, and the run '
       'starts within this (the loop found, its first command in), s', 0.01, 3600.0),
    _P('loop_timeout', 30.0, 'no joint state for this long once started: the loop is lost, '
       'the run stops, s', 0.1, 3600.0),
    _P('exit_when_done', True, 'end the node after the last trial'),
)


def trial_settings(config: Mapping) -> TrialSettings:
    """Return the :class:`TrialSettings` of the parameter values ``config``."""
    values = {spec.name: config[spec.name] for spec in TRIAL_PARAMETERS}
    intrinsic = values['intrinsic_delay_ticks']
    values['intrinsic_delay_ticks'] = None if intrinsic < 0 else intrinsic
    return TrialSettings(**values)


def search_settings(config: Mapping) -> SearchSettings:
    """Return the :class:`SearchSettings` of the parameter values ``config``."""
    values = {spec.name: config[spec.name] for spec in SEARCH_PARAMETERS}
    values['probes'] = values.pop('adaptive_probes')
    return SearchSettings(**values)


def parking(config: Mapping) -> Callable[[int], tuple[float, float]]:
    """Return ``gains(total_delay_ticks) -> (K, B)``: the parking gains of ``config``.

    ``park_stiffness`` and ``park_damping`` if both are set (> 0), else the model's
    fastest-decay gains (:func:`~haptic_settle.experiment.parking.park_gains`).
    """
    if config['park_stiffness'] > 0.0 and config['park_damping'] > 0.0:
        fixed = (config['park_stiffness'], config['park_damping'])
        return lambda total_delay: fixed
    return lambda total_delay: park_gains(config['inertia'], config['period'], total_delay,
                                          config['plant_damping'], config['plant_stiffness'])


def make_schedule(config: Mapping, gains: Callable[[int], tuple[float, float]]) -> Schedule:
    """Return the schedule of ``config['mode']`` (``gains``: the parking gains).

    Raises
    ------
    ValueError
        An unknown mode, or parameters the schedule cannot use (the message names them).
    """
    mode, delays = config['mode'], config['added_delays_ticks']
    if mode == Mode.PROTOCOL:
        return StaircaseSchedule(delays, config['damping_list'], config['K_coarse_step'],
                                 config['refine_fraction'], config['K_max'])
    if mode == Mode.GRID:
        return GridSchedule(delays, config['grid_K_list'], config['grid_B_list'])
    if mode == Mode.ADAPTIVE:
        intrinsic = trial_settings(config).intrinsic_delay_ticks
        return AdaptiveSchedule(delays, gains((intrinsic or 0) + min(delays or [0])),
                                config['period'], config['threshold'], search_settings(config),
                                intrinsic, config['K_max'])
    raise ValueError(f'mode must be one of {Mode.values()}, got {mode!r}')


def make_runner(config: Mapping, compute=None) -> Runner:
    """Return the trial runner of the parameter values ``config`` (see :data:`PARAMETERS`).

    ``compute``: where the schedule computes (:class:`~haptic_settle.experiment.runner.Runner`).

    Raises
    ------
    ValueError
        Parameters that cannot be run (the message names the first).
    """
    gains = parking(config)
    return Runner(make_schedule(config, gains), trial_settings(config), gains,
                  compute=compute)


def defaults() -> dict:
    """Return the default parameter values (name -> value, :data:`PARAMETERS` order)."""
    return {spec.name: spec.default for spec in PARAMETERS}
