"""The paper's list of what its theory leaves out, measured one effect at a time (Sect. VI.C).

Run: ``.venv/bin/python bench/ablation.py [--out DIR] [--steps N ..] [--domain-id N]
[--figure PNG]``; about 35 minutes on two loaded cores (each run's time is printed).

The same joint (LWR joint 5: the MuJoCo arm's ``M_55 + armature``, or the flexible mock's
low-frequency inertia) at d = 2 and d = 5 (added delays 0 and 3), one step after the other:

1. the rigid mock (config/mock.yaml at the arm's inertia): the theory's own equation;
2. MuJoCo (config/lwr_arm_mujoco.yaml): the rigid case by another engine;
3. + static friction (the real config's ``coulomb_friction``, 0.4 Nm);
4. + quantization (its ``encoder_resolution``);
5. + saturation (its ``torque_saturation``, 100 Nm: config/lwr_arm_mujoco_real.yaml itself);
6. the flexible mock with its torque loop (config/lwr_joint5_flexible.yaml);
7. all together: the flexible mock with the real config's friction, quantization and
   saturation (MuJoCo has no elastic joint under a torque loop; the flexible mock has the
   three effects, friction on the motor).

Each step is a lockstep loop of the bring-up (:class:`haptic_settle.cli.bringup.Loop`,
one process, reproducible) running the demo's experiment node
(:func:`haptic_settle.cli.demo.run_experiment`) three times: the paper's protocol at d = 2
and at d = 5 (the stability region: dampings from 0 in steps of a tenth of the rigid
theory's ``B_max`` to 1.1 ``B_max``, stiffness steps of a tenth of its ``K_max`` refined
by 20 %), and the adaptive search at both delays (the optimal ``C*`` and the trials it
took).  Each bag is analyzed (:func:`haptic_settle.analysis.analyze_bag`): the region's
width is the largest stable ``K`` of the protocol, its height the largest damping with a
stable trial (settled or stuck: docs/CONTRACT.md, The trials topic), both relative to the
rigid theory of the step's inertia (:func:`haptic_settle.theory.general.loop_stability_region`);
the paper measured a third to a half, with a lower height-to-width ratio.

Printed: a Markdown table (docs/ablation.md), ``DIR/ablation.json`` (every number) and
the figure (``--figure``, default ``DIR/ablation.png``).  A run that fails (its experiment
exits non-zero) is reported and the bench exits 1 at the end.
"""

import argparse
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import shutil
import sys
import time

from haptic_settle.analysis import analyze_bag
from haptic_settle.cli.bringup import Loop, loop_parameters
from haptic_settle.cli.demo import MOCK_PARKING, progress_writer, run_experiment
from haptic_settle.theory.general import delayed_loop, loop_optimum, loop_stability_region
from haptic_settle.theory.mujoco_model import braked_model
from haptic_settle.theory.plants import plant_from_parameters, RigidPlant

PERIOD = 1e-3
INTRINSIC = 2
ADDED = (0, 3)                       # d = 2 and d = 5
REAL = loop_parameters('lwr_arm_mujoco_real.yaml')['joint_driver']
EFFECTS = ('coulomb_friction', 'encoder_resolution', 'torque_saturation')
ARM_INERTIA = braked_model('lwr_arm.xml', 'joint5').inertia
#: Friction and quantization: at rest to 0.1 % of the step (config/lwr_arm_mujoco_real.yaml).
REST_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Step:
    """One row of the ablation: a packaged config with overrides."""

    name: str
    config: str
    overrides: dict = field(default_factory=dict)
    rest_tolerance: float = 1e-6


STEPS = (
    Step('rigid mock', 'mock.yaml', {'joint_driver': {'inertia': ARM_INERTIA}}),
    Step('MuJoCo', 'lwr_arm_mujoco.yaml'),
    Step('+ static friction', 'lwr_arm_mujoco.yaml',
         {'joint_driver': {k: REAL[k] for k in EFFECTS[:1]}}, REST_TOLERANCE),
    Step('+ quantization', 'lwr_arm_mujoco.yaml',
         {'joint_driver': {k: REAL[k] for k in EFFECTS[:2]}}, REST_TOLERANCE),
    Step('+ saturation', 'lwr_arm_mujoco_real.yaml', {}, REST_TOLERANCE),
    Step('flexible mock', 'lwr_joint5_flexible.yaml'),
    Step('all together', 'lwr_joint5_flexible.yaml',
         {'joint_driver': {k: REAL[k] for k in EFFECTS},
          'virtual_wall': {'torque_limit': 150.0}}, REST_TOLERANCE),
)


def theory(inertia: float, added: int) -> dict:
    """Return the rigid theory's region and optimum at the added delay (SI units)."""
    loop = delayed_loop(RigidPlant(inertia), INTRINSIC + added, PERIOD)
    region, best = loop_stability_region(loop), loop_optimum(loop)
    return {'K_max': region.K_max, 'B_max': region.B_max, 'Cstar_opt': best.discrete_cost,
            'K_opt': best.K, 'B_opt': best.B, 'boundary': region.boundary[::8].tolist()}


def protocol(rigid: dict, added: int) -> dict:
    """Return the protocol run that measures the region at one added delay (docstring)."""
    b_step = float(max(1, round(rigid['B_max'] / 10.0)))
    k_step = float(round(rigid['K_max'] / 10.0, -1))
    count = math.floor(1.1 * rigid['B_max'] / b_step) + 1
    return {'mode': 'protocol', 'added_delays_ticks': [added], 'K_coarse_step': k_step,
            'damping_list': [b_step * i for i in range(count)]}


def region(delay: dict) -> dict:
    """Return the measured width (largest stable K) and height (largest stable B)."""
    rows = [row for row in delay['boundary'] if row['K_max_stable'] is not None]
    return {'K_max': max((row['K_max_stable'] for row in rows), default=None),
            'B_max': max((row['B'] for row in rows), default=None),
            'boundary': [[row['K_max_stable'], row['B']] for row in rows]}


def run_step(step: Step, out: Path, domain_id: int, stream) -> dict:
    """Run one step's three experiments on one loop and analyze them."""
    overrides = {node: dict(values) for node, values in step.overrides.items()}
    # the rigid theory's B_max at d = 2 is 103 Nms/rad: above the configs' damping_limit
    overrides.setdefault('virtual_wall', {})['damping_limit'] = 200.0
    nodes = loop_parameters(step.config, overrides)
    driver = nodes['joint_driver']
    inertia = (ARM_INERTIA if driver.get('plant_model') == 'mujoco' else
               plant_from_parameters(driver).low_frequency_inertia)
    rigid = {added: theory(inertia, added) for added in ADDED}
    common = {**MOCK_PARKING, 'rest_tolerance': step.rest_tolerance, 'inertia': inertia}
    if nodes['virtual_wall'].get('joint_name'):
        common['joint_name'] = nodes['virtual_wall']['joint_name']
    runs = {f'protocol_d{INTRINSIC + added}': protocol(rigid[added], added) for added in ADDED}
    runs['adaptive'] = {'mode': 'adaptive', 'added_delays_ticks': list(ADDED)}
    environment = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOG_DIR': str(out / 'ros')}
    found = {'step': step.name, 'config': step.config, 'overrides': step.overrides,
             'inertia': inertia, 'theory': {str(INTRINSIC + a): rigid[a] for a in ADDED},
             'runs': {}}
    with Loop(nodes, layout='single', env={**environment, 'ROS_DOMAIN_ID': str(domain_id)},
              log_dir=out / 'loop_log') as loop:
        for name, parameters in runs.items():
            started = time.monotonic()
            counts = run_experiment({**common, **parameters}, out / name, domain_id,
                                    progress_writer(stream), environment)
            if loop.poll():
                raise OSError(f'{step.name}: the loop ended early {loop.poll()} '
                              f'(see {out / "loop_log"})')
            results = analyze_bag(out / name, figures=False)
            found['runs'][name] = {
                'exit_code': counts.pop('exit_code'), 'stopped': counts.pop('stopped'),
                'unjudged': counts.pop('unjudged'),
                'verdicts': {str(k): v for k, v in counts.items() if v},
                'seconds': time.monotonic() - started, 'plant': results['plant'],
                'delays': [{k: d[k] for k in ('total_delay_ticks', 'trials', 'stable_trials',
                                              'stuck_trials', 'Cstar_opt', 'K_opt', 'B_opt',
                                              'boundary')} for d in results['delays']],
                'adaptive': results['adaptive']}
            print(f'ablation: {step.name}, {name}: {sum(counts.values())} trials '
                  f'({", ".join(f"{n} {v}" for v, n in counts.items() if n)}) in '
                  f'{time.monotonic() - started:.0f} s', file=stream, flush=True)
    return found


def rows(found: dict) -> list[dict]:
    """Return the table's rows of one step: one per delay."""
    table = []
    adaptive = {r['added_delay_ticks']: r for r in found['runs']['adaptive']['adaptive']}
    for added in ADDED:
        d = INTRINSIC + added
        rigid = found['theory'][str(d)]
        run = found['runs'][f'protocol_d{d}']
        (delay,) = run['delays']
        measured = region(delay)
        report = adaptive.get(added, {})
        width = measured['K_max'] / rigid['K_max'] if measured['K_max'] else None
        height = measured['B_max'] / rigid['B_max'] if measured['B_max'] is not None else None
        table.append({
            'step': found['step'], 'd': d, 'width': width, 'height': height,
            'ratio': height / width if width and height is not None else None,
            'K_max': measured['K_max'], 'B_max': measured['B_max'],
            'theory_K_max': rigid['K_max'], 'theory_B_max': rigid['B_max'],
            # every trial of the run: those unstable before the step have no response
            'protocol_trials': sum(run['verdicts'].values()),
            'stuck': run['verdicts'].get('stuck', 0),
            'Cstar_opt': (report.get('measured') or {}).get('Cstar'),
            'theory_Cstar_opt': rigid['Cstar_opt'], 'trials': report.get('trials'),
            'predicted_Cstar': (report.get('predicted') or {}).get('Cstar'),
            'predicted_model': (report.get('predicted') or {}).get('model'),
            'boundary': measured['boundary']})
    return table


def markdown(table: list[dict]) -> str:
    """Return the Markdown table of the ablation."""
    def number(value, form='.2f'):
        return '-' if value is None else format(value, form)
    lines = ['| step | d | width K_max / theory | height B_max / theory | height/width / '
             "theory's | K_max, B_max measured | protocol trials (stuck) | C*_opt measured | "
             "rigid theory's C*_opt | predicted (model) | adaptive trials |",
             '|' + '---|' * 11]
    for row in table:
        lines.append(
            f"| {row['step']} | {row['d']} | {number(row['width'])} | "
            f"{number(row['height'])} | {number(row['ratio'])} | "
            f"{number(row['K_max'], '.0f')}, {number(row['B_max'], '.1f')} | "
            f"{row['protocol_trials']} ({row['stuck']}) | {number(row['Cstar_opt'], 'g')} | "
            f"{number(row['theory_Cstar_opt'], 'g')} | {number(row['predicted_Cstar'], 'g')} "
            f"({row['predicted_model'] or '-'}) | {number(row['trials'], 'g')} |")
    return '\n'.join(lines)


def figure(steps: list[dict], table: list[dict], path: Path) -> Path:
    """Draw the measured boundaries against the rigid theory's, and the relative region."""
    from matplotlib import colormaps
    from matplotlib.figure import Figure
    import numpy as np

    names = [found['step'] for found in steps]
    colors = colormaps['tab10'](np.arange(len(names)))
    markers = 'os^vDPX'
    styles = ['-', '--', '-', '--', ':', '-', '--']
    fig = Figure(figsize=(12, 9))
    axes = fig.subplots(2, 2)
    for column, added in enumerate(ADDED):
        d = INTRINSIC + added
        top = axes[0, column]
        rigid = np.asarray(steps[0]['theory'][str(d)]['boundary'])
        top.plot(rigid[:, 0], rigid[:, 1], 'k-', lw=2, label='rigid theory')
        for number, found in enumerate(steps):
            (row,) = [r for r in table if r['step'] == found['step'] and r['d'] == d]
            points = np.asarray(row['boundary'] or np.zeros((0, 2)))
            if points.size:
                top.plot(points[:, 0], points[:, 1], linestyle=styles[number % 7],
                         marker=markers[number % 7], color=colors[number], ms=4, lw=1,
                         label=f"{found['step']} ({number_label(row)})")
        top.set_xlabel('K (Nm/rad): largest stable stiffness of each damping')
        top.set_ylabel('B (Nms/rad)')
        top.set_title(f'd = {d}: measured stability boundary (protocol)')
        top.legend(fontsize=7, loc='lower right', title='width x height / theory',
                   title_fontsize=7)
        top.grid(alpha=0.3)
        bottom = axes[1, column]
        here = [r for r in table if r['d'] == d]
        x = np.arange(len(here))
        bottom.bar(x - 0.2, [r['width'] or 0.0 for r in here], 0.4, label='width K_max',
                   color='tab:blue')
        bottom.bar(x + 0.2, [r['height'] or 0.0 for r in here], 0.4, label='height B_max',
                   color='tab:orange')
        bottom.axhspan(1 / 3, 1 / 2, color='0.85', label='paper: 1/3 to 1/2', zorder=0)
        for i, r in enumerate(here):
            bottom.text(i, 1.08, f"C* {r['Cstar_opt']}\n({r['theory_Cstar_opt']:g})",
                        ha='center', fontsize=7)
        bottom.set_xticks(x, [r['step'] for r in here], rotation=25, ha='right', fontsize=8)
        bottom.set_ylim(0.0, 1.25)
        bottom.set_ylabel('measured / rigid theory')
        bottom.set_title(f'd = {d}: region relative to the rigid theory; C*_opt measured '
                         '(theory)')
        bottom.legend(fontsize=7, loc='lower left')
        bottom.grid(alpha=0.3, axis='y')
    fig.suptitle("The paper's list (Sect. VI.C), one effect at a time: LWR joint 5")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def number_label(row: dict) -> str:
    """Return ``width x height`` of a row, relative to the rigid theory."""
    return ('-' if row['width'] is None else
            f"{row['width']:.2f} x {row['height']:.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default='ablation_out', help='output directory')
    parser.add_argument('--steps', nargs='+', type=int, default=list(range(1, len(STEPS) + 1)),
                        help='the steps to run (1..7, default all)')
    parser.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('ROS_DOMAIN_ID', 77)))
    parser.add_argument('--figure', help='the PNG (default OUT/ablation.png)')
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    chosen = [STEPS[number - 1] for number in args.steps]
    steps, failed, started = [], [], time.monotonic()
    for number, step in enumerate(chosen, 1):
        where = out / f'step{STEPS.index(step) + 1}'
        shutil.rmtree(where, ignore_errors=True)
        elapsed = time.monotonic() - started
        left = f', about {elapsed / (number - 1) * (len(chosen) - number + 1) / 60:.0f} min ' \
               'left' if number > 1 else ''
        print(f'ablation: step {number} of {len(chosen)}, {step.name} ({step.config}); '
              f'{elapsed / 60:.0f} min elapsed{left}', file=sys.stderr, flush=True)
        found = run_step(step, where, args.domain_id, sys.stderr)
        failed += [f'{step.name}, {name}: exit code {run["exit_code"]} ({run["stopped"]})'
                   for name, run in found['runs'].items() if run['exit_code']]
        steps.append(found)
        (out / 'ablation.json').write_text(json.dumps(steps, indent=1))
    table = [row for found in steps for row in rows(found)]
    print(markdown(table))
    path = figure(steps, table, Path(args.figure or out / 'ablation.png'))
    print(f'\n{len(steps)} steps in {(time.monotonic() - started) / 60:.1f} min; figure {path}; '
          f'numbers {out / "ablation.json"}')
    for line in failed:
        print(f'failed: {line}', file=sys.stderr)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
