"""Theory of a plant file on the command line: ``stability``, ``design`` and ``cost --plant``.

A plant file is a joint-driver parameters YAML (:func:`.theory.plants.read_plant_file`,
rigid, flexible or MuJoCo joint).  ``--plant FILE`` on ``stability`` and ``design``
switches them from the normalized rigid model to the theory of that plant
(:mod:`haptic_settle.theory.general`), in physical units (K in Nm/rad, B in Nms/rad,
costs in samples); ``cost`` gives the exact ``C*`` of one gain pair.  ``--json`` prints
one object with fixed keys: ``K_max``, ``B_max``, ``boundary`` (stability); ``K_opt``,
``B_opt``, ``discrete_settling_samples``, ``K_max``, ``B_max`` (design); ``stable``,
``Cstar`` (cost; null when unstable or not settled).

``plant --from-mujoco MODEL --joint NAME`` prints the rigid plant file of one joint of an
MJCF model with the others braked (:mod:`haptic_settle.theory.mujoco_model`): the inertia
``M_jj + armature`` (``mj_fullM`` in the braked configuration), the damping, the stiffness
and the dry friction (``frictionloss``, as the driver's ``coulomb_friction``); ``--json``:
``inertia``, ``damping``, ``stiffness``, ``coulomb_friction``, ``period``, ``model_file``,
``active_joint``, ``keyframe``.
"""

import argparse
from collections.abc import Callable
from dataclasses import asdict
import math
from pathlib import Path

from haptic_settle.theory.general import (
    delayed_loop,
    discrete_cost,
    loop_is_stable,
    loop_optimum,
    loop_stability_region,
)
from haptic_settle.theory.plants import read_plant_file

from .theory import _boundary_text, _emit, _number, _table, _threshold, THRESHOLD_HELP

__all__ = ['register']

_PLANT_HELP = ('plant file: a joint-driver parameters YAML (plant_model rigid, flexible or '
               'mujoco)')


def _loop(args: argparse.Namespace) -> tuple[dict, object]:
    """Return the plant summary and the delayed loop of ``--plant`` at ``--delay-samples``."""
    if args.delay_samples is None:
        raise ValueError('give --delay-samples D (the loop delay in sampling periods)')
    delay = _number(args.delay_samples, '--delay-samples', minimum=0.0)
    found = read_plant_file(args.plant)
    loop = delayed_loop(found.plant, delay, found.period)
    model = found.plant_model
    summary = {'plant_file': str(args.plant), 'plant_model': model,
               'plant': asdict(found.plant), 'period': found.period,
               'intrinsic_delay_ticks': found.intrinsic_delay_ticks, 'delay_samples': delay,
               'effective_delay': loop.effective_delay,
               'low_frequency_inertia': found.plant.low_frequency_inertia}
    return summary, loop


def _plant_stability(args: argparse.Namespace) -> int:
    summary, loop = _loop(args)
    region = loop_stability_region(loop)
    payload = {**summary, 'K_max': region.K_max, 'B_at_K_max': region.B_at_K_max,
               'B_max': region.B_max, 'bounding_box': list(region.bounding_box),
               'boundary': region.boundary.tolist()}

    def text() -> str:
        rows = [('delay d', loop.delay, 'periods'), ('K_max', region.K_max, 'Nm/rad'),
                ('B at K_max', region.B_at_K_max, 'Nms/rad'), ('B_max', region.B_max, 'Nms/rad')]
        boundary = _boundary_text(region.boundary, ('K Nm/rad', 'B Nms/rad'))
        return f'{summary["plant_model"]} plant from {args.plant}\n{_table(rows)}\n\n{boundary}'

    return _emit(args, payload, text)


def _cost(args: argparse.Namespace) -> int:
    summary, loop = _loop(args)
    stiffness = _number(args.K, '--K')
    damping = _number(args.B, '--B')
    threshold = _threshold(args.threshold)
    stable = bool(loop_is_stable(loop, stiffness, damping))
    cost = discrete_cost(loop, stiffness, damping, threshold) if stable else math.inf
    payload = {**summary, 'K': stiffness, 'B': damping, 'threshold': threshold,
               'stable': stable, 'Cstar': cost if math.isfinite(cost) else None,
               'final_value_per_Nm': float(loop.final_value(stiffness)) if stable else None}

    def text() -> str:
        return _table([('K', stiffness, 'Nm/rad'), ('B', damping, 'Nms/rad'),
                       ('delay d', loop.delay, 'periods'), ('stable', str(stable), ''),
                       ('C*', cost, 'samples')])

    return _emit(args, payload, text)


def _plant_design(args: argparse.Namespace) -> int:
    manual = [name for name in ('mass', 'rate', 'delay_ms', 'from_bag')
              if getattr(args, name) is not None]
    if manual:
        raise ValueError(f'give either --plant or --{manual[0].replace("_", "-")}, not both')
    summary, loop = _loop(args)
    threshold = _threshold(args.threshold)
    region = loop_stability_region(loop)
    best = loop_optimum(loop, threshold)
    payload = {**summary, 'threshold': threshold, 'K_opt': best.K, 'B_opt': best.B,
               'discrete_settling_samples': best.discrete_cost,
               'discrete_settling_time_s': best.discrete_cost * loop.period,
               'K_max': region.K_max, 'B_max': region.B_max}

    def text() -> str:
        units = {'K_opt': 'Nm/rad', 'B_opt': 'Nms/rad', 'K_max': 'Nm/rad', 'B_max': 'Nms/rad',
                 'discrete_settling_samples': 'samples', 'discrete_settling_time_s': 's',
                 'period': 's', 'delay_samples': 'periods', 'effective_delay': 'periods',
                 'low_frequency_inertia': 'kg m^2'}
        return _table([(key, value, units.get(key, '')) for key, value in payload.items()
                       if not isinstance(value, dict | list)])

    return _emit(args, payload, text)


def _from_mujoco(args: argparse.Namespace) -> int:
    """Run ``plant --from-mujoco``: the rigid plant file of one joint of an MJCF model."""
    from haptic_settle.theory.mujoco_model import braked_model  # imports MuJoCo: only here

    model = Path(args.from_mujoco)
    arm = braked_model(model.resolve() if model.is_file() else model, args.joint,
                       args.keyframe)
    period = _number(args.period, '--period', minimum=0.0)
    if not period > 0.0:
        raise ValueError(f'--period must be > 0 s, got {args.period}')
    payload = {'inertia': arm.inertia, 'damping': arm.damping, 'stiffness': arm.stiffness,
               'coulomb_friction': arm.frictionloss, 'period': period,
               'model_file': str(arm.path), 'active_joint': arm.active_joint,
               'keyframe': args.keyframe}
    configuration = f'keyframe {args.keyframe!r}' if args.keyframe else 'qpos0'
    lines = [
        f'# Joint {arm.active_joint} of {arm.path}, every other joint braked in its',
        f'# {configuration}: a rigid inertia (haptic-settle plant --from-mujoco).',
        '/**/joint_driver:', '  ros__parameters:', '    plant_model: rigid',
        f'    inertia: {arm.inertia!r}  # M_jj + armature (mj_fullM), kg m^2',
        f'    damping: {arm.damping!r}  # Nms/rad', f'    stiffness: {arm.stiffness!r}  # Nm/rad',
        f'    coulomb_friction: {arm.frictionloss!r}  # frictionloss of the joint, Nm',
        f'    period: {period!r}  # s', f'    joint_name: {arm.active_joint}']
    return _emit(args, payload, lambda: '\n'.join(lines))


def _with_plant(original: Callable[[argparse.Namespace], int],
                variant: Callable[[argparse.Namespace], int]
                ) -> Callable[[argparse.Namespace], int]:
    """Run ``variant`` when ``--plant`` is given, else ``original``."""

    def run(args: argparse.Namespace) -> int:
        return variant(args) if args.plant is not None else original(args)
    return run


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``cost`` and the ``--plant`` option of ``stability`` and ``design``.

    Runs after :func:`haptic_settle.cli.theory.register` (``--plant`` extends its parsers).
    """
    parser = subparsers.add_parser(
        'cost', help='exact discrete settling cost C* of one gain pair on a plant file',
        description='Stability and the exact discrete settling cost C* (samples) of the '
                    'virtual wall K, B on the plant of a joint-driver parameters YAML.')
    parser.add_argument('--plant', required=True, metavar='FILE', help=_PLANT_HELP)
    parser.add_argument('--delay-samples', required=True, metavar='D',
                        help='loop delay d (sampling periods)')
    parser.add_argument('--K', required=True, metavar='K', help='wall stiffness K (Nm/rad)')
    parser.add_argument('--B', required=True, metavar='B', help='wall damping B (Nms/rad)')
    parser.add_argument('--threshold', default='0.02', metavar='P',
                        help=THRESHOLD_HELP + ' (default 2%%)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.set_defaults(func=_cost)

    parser = subparsers.add_parser(
        'plant', help='the plant file of one joint of a MuJoCo model, the others braked',
        description='Print the rigid plant file (a joint-driver parameters YAML) of one '
                    'joint of an MJCF model with every other joint braked: M_jj + armature '
                    '(mj_fullM in the braked configuration), damping, stiffness, friction.')
    parser.add_argument('--from-mujoco', required=True, metavar='MODEL',
                        help='MJCF file (a name without a folder: the config share, e.g. '
                             'lwr_arm.xml)')
    parser.add_argument('--joint', required=True, metavar='NAME', help='the active joint')
    parser.add_argument('--keyframe', default='braked', metavar='KEY',
                        help="keyframe of the braked configuration (default braked; '': "
                             "the model's qpos0)")
    parser.add_argument('--period', default='0.001', metavar='T',
                        help='sampling period T of the plant file, s (default 0.001)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.set_defaults(func=_from_mujoco)

    stability = subparsers.choices['stability']
    stability.add_argument('--plant', metavar='FILE',
                           help=_PLANT_HELP + '; with --delay-samples instead of --delay')
    stability.add_argument('--delay-samples', metavar='D',
                           help='loop delay d (sampling periods) of --plant')
    for action in stability._actions:  # --delay is not needed with --plant
        if action.dest == 'delay':
            action.required = False
    original = stability.get_default('func')

    def rigid(args: argparse.Namespace) -> int:
        if args.delay is None:
            raise ValueError('give --delay D (or --plant FILE --delay-samples D)')
        return original(args)

    stability.set_defaults(func=_with_plant(rigid, _plant_stability))
    design = subparsers.choices['design']
    design.add_argument('--plant', metavar='FILE',
                        help=_PLANT_HELP + '; with --delay-samples: the discrete optimum')
    design.set_defaults(func=_with_plant(design.get_default('func'), _plant_design))
