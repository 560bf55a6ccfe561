"""MuJoCo's integration error on the braked LWR joint 5 against the rigid theory, as a table.

Run: ``.venv/bin/python bench/mujoco_plant.py [--integrators RK4 Euler] [--steps 1 2 10]``.
The joint of config/lwr_arm_mujoco.yaml (:class:`haptic_settle.loop.mujoco_joint.MujocoJoint`,
every other joint braked, gravity compensated, no friction) closes the loop of the nodes
in this process (joint -> delay line -> wall -> joint, as the lockstep driver runs it)
for a set of trials: the theory's discrete optimum at each d = 2..8 and a protocol-like
grid at d = 2 (B = 0, 10, .., 40 Nms/rad; K = 1000, 2000, .. Nm/rad while stable), a
15 Nm step each, 1500 ticks.  Each response is compared with the exact sampled response
of the rigid theory for ``M_55 + armature``
(:func:`haptic_settle.theory.general.sampled_response`).

Printed per integrator and MuJoCo steps per period: the largest position error relative
to the step ``tau0 / K`` (the 2 % settling band is 0.02 of it), over all trials and over
the optimum trials; how many trials' ``C*`` differ from the theory's, by how many samples
at most, and in how many one of the two never settles; the CPU time per tick of this
process and its ratio to the rigid mock's (:class:`haptic_settle.loop.mock_joint.MockJoint`,
the same loop, measured in the same run).
"""

import argparse
import time

from haptic_settle.loop.delay_line import DelayLine
from haptic_settle.loop.mock_joint import MockJoint
from haptic_settle.loop.mujoco_joint import MujocoJoint
from haptic_settle.loop.wall import WallLaw
from haptic_settle.theory.general import (
    delayed_loop,
    loop_is_stable,
    loop_optimum,
    sampled_response,
)
from haptic_settle.theory.mujoco_model import braked_model, INTEGRATORS
from haptic_settle.theory.settling import discrete_settling_cost
import numpy as np

PERIOD = 1e-3
TAU0 = 15.0
TICKS = 1500
THRESHOLD = 0.02


def trials(plant):
    """Return the compared trials as ``(d, K, B, optimum)`` tuples (module docstring)."""
    found = [(d, best.K, best.B, True) for d in range(2, 9)
             for best in [loop_optimum(delayed_loop(plant, d, PERIOD), THRESHOLD)]]
    loop = delayed_loop(plant, 2, PERIOD)
    for damping in (0.0, 10.0, 20.0, 30.0, 40.0):
        for stiffness in range(1000, 100001, 1000):
            if not loop_is_stable(loop, stiffness, damping):
                break
            found.append((2, float(stiffness), damping, False))
    return found


def response(joint, stiffness, damping, delay):
    """Return the positions of a ``TAU0`` step from rest through the loop of the nodes."""
    wall = WallLaw(stiffness, damping, period=PERIOD)
    wall.update(excitation=TAU0)
    line = DelayLine(delay, delay)
    positions = np.empty(TICKS)
    for k in range(TICKS):
        positions[k] = joint.measured_position()
        joint.step(joint.check_torque(wall.torque(line.push(positions[k]))))
    return positions


def cost(positions, stiffness):
    """Return the discrete 2 % settling cost ``C*`` of a step response."""
    return discrete_settling_cost(positions, 0.0, TAU0 / stiffness, threshold=THRESHOLD)


def measure(make_joint, cases, theory):
    """Return the figures of one configuration (module docstring)."""
    errors, optimum_errors, differences = [], [], []
    cpu = time.process_time()
    for (delay, stiffness, damping, optimum), (expected, expected_cost) in zip(
            cases, theory, strict=True):
        positions = response(make_joint(), stiffness, damping, delay)
        error = np.abs(positions - expected).max() / (TAU0 / stiffness)
        errors.append(error)
        if optimum:
            optimum_errors.append(error)
        measured_cost = cost(positions, stiffness)
        if measured_cost != expected_cost:
            differences.append(abs(measured_cost - expected_cost))
    finite = [d for d in differences if np.isfinite(d)]
    return {'error': max(errors), 'optimum_error': max(optimum_errors),
            'differ': len(differences), 'most': max(finite, default=0.0),
            'never': len(differences) - len(finite),
            'us_per_tick': (time.process_time() - cpu) / (len(cases) * TICKS) * 1e6}


def main():
    """Print the table (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--integrators', nargs='+', choices=INTEGRATORS, default=INTEGRATORS)
    parser.add_argument('--steps', nargs='+', type=int, default=[1, 2, 10],
                        help='MuJoCo steps per period (default 1 2 10)')
    args = parser.parse_args()
    arm = braked_model('lwr_arm.xml', 'joint5')
    plant = arm.plant
    cases = trials(plant)
    theory = []
    for delay, stiffness, damping, _ in cases:
        expected = sampled_response(delayed_loop(plant, delay, PERIOD), stiffness, damping,
                                    TICKS, TAU0)
        theory.append((expected, cost(expected, stiffness)))
    print(f'joint5 of {arm.path.name}: I = M_55 + armature = {plant.inertia:.6f} kg m^2; '
          f'{len(cases)} trials of {TICKS} ticks ({sum(c[3] for c in cases)} at the optimum)',
          flush=True)
    baseline = measure(lambda: MockJoint(plant.inertia, period=PERIOD), cases, theory)
    runs = [(integrator, steps) for integrator in args.integrators for steps in args.steps]
    rows, started = [], time.monotonic()
    for number, (integrator, steps) in enumerate(runs, 1):
        rows.append(measure(lambda i=integrator, n=steps: MujocoJoint(
            arm, PERIOD, integrator=i, physics_steps=n), cases, theory))
        left = (time.monotonic() - started) / number * (len(runs) - number)
        print(f'configuration {number} of {len(runs)}: {integrator} x {steps} '
              f'(about {left:.0f} s left)', flush=True)
    print(f'\n{"integrator":12s} {"steps":>5s}  {"max error":>10s}  {"at optimum":>10s}  '
          f'{"C* differs":>10s}  {"by up to":>8s}  {"never":>5s}  {"us/tick":>7s}  '
          f'{"x mock":>6s}')
    for label, row in [(('(rigid mock)', ''), baseline), *zip(runs, rows, strict=True)]:
        print(f'{label[0]:12s} {label[1]:>5}  {row["error"]:10.2e}  '
              f'{row["optimum_error"]:10.2e}  {row["differ"]:10d}  {row["most"]:8.0f}  '
              f'{row["never"]:5d}  {row["us_per_tick"]:7.1f}  '
              f'{row["us_per_tick"] / baseline["us_per_tick"]:6.2f}')
    print(f'\nerrors relative to the step tau0 / K (the {100 * THRESHOLD:g} % band is '
          f'{THRESHOLD:g} of it); never: trials one of the two never settles within '
          f'{TICKS} ticks')


if __name__ == '__main__':
    main()
