"""Benchmark of the general-plant theory against the rigid engine, printing a table.

Run: ``.venv/bin/python bench/flexible.py``.  Measures, in one run, at d = 2 and d = 7:

- a 251 x 251 discrete ``C*`` map over the stable region's bounding box (paper
  footnote 1) with the rigid engine (:func:`haptic_settle.theory.costmap.cost_map`,
  ``discrete=True``) and with :func:`haptic_settle.theory.general.loop_cost_map` for the
  rigid plant (the same numbers, checked) and for a flexible joint with a torque loop;
- the stability region (D-decomposition) of each;
- the discrete optimum: :func:`haptic_settle.theory.optimum.discrete_optimum` (rigid
  engine, seeded by its continuous optimum) against
  :func:`haptic_settle.theory.general.loop_optimum` (rigid and flexible).

Ratios are against the rigid engine in the same run.  Times are wall and CPU time of
this process: on a shared machine the wall time includes waiting for a core.
"""

import os
import time

from haptic_settle.theory import stored
from haptic_settle.theory.costmap import cost_map as rigid_cost_map
from haptic_settle.theory.general import delayed_loop, loop_cost_map, loop_optimum
from haptic_settle.theory.general import loop_stability_region as general_region
from haptic_settle.theory.optimum import discrete_optimum as rigid_discrete_optimum
from haptic_settle.theory.plants import FlexiblePlant, RigidPlant
from haptic_settle.theory.stability import stability_region
import numpy as np

os.environ[stored.ENVIRONMENT] = stored.OFF  # time the computation, not a stored result
PERIOD = 1e-3
INERTIA = 0.19
FLEXIBLE = FlexiblePlant(motor_inertia=0.1, link_inertia=0.09, joint_stiffness=1e4,
                         joint_damping=2.0, motor_damping=0.3, link_damping=0.1,
                         torque_gain=1.5, torque_damping=0.002, torque_rate=3000.0)


def timed(function, *args, **kwargs):
    """Return ``(result, wall seconds, CPU seconds of this process)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def row(what: str, wall: float, cpu: float, baseline: tuple[float, float],
        extra: str = '') -> None:
    print(f'  {what:<34} {wall:7.3f} s {cpu:7.3f} s CPU {wall / baseline[0]:6.2f}x '
          f'{cpu / baseline[1]:6.2f}x CPU  {extra}', flush=True)


def main() -> None:
    print("time per task; ratios = wall and CPU time / the rigid engine's in this run")
    for delay in (2, 7):
        print(f'd = {delay}')
        rigid_loop = delayed_loop(RigidPlant(INERTIA), delay, PERIOD)
        flexible_loop = delayed_loop(FLEXIBLE, delay, PERIOD)
        _, wall, cpu = timed(stability_region, delay)
        row('region, rigid engine', wall, cpu, (wall, cpu))
        base = wall, cpu
        for name, loop in (('rigid', rigid_loop), ('flexible', flexible_loop)):
            region, wall, cpu = timed(general_region, loop)
            row(f'region, general, {name}', wall, cpu, base,
                f'K_max {region.K_max:.1f} Nm/rad, B_max {region.B_max:.2f} Nms/rad')
        reference, wall, cpu = timed(rigid_cost_map, delay, discrete=True)
        row('C* map 251^2, rigid engine', wall, cpu, (wall, cpu))
        base = wall, cpu
        (_, _, costs), wall, cpu = timed(loop_cost_map, rigid_loop)
        same = np.array_equal(costs, reference.costs)
        row('C* map 251^2, general, rigid', wall, cpu, base, f'equal to the rigid map: {same}')
        (_, _, costs), wall, cpu = timed(loop_cost_map, flexible_loop)
        row('C* map 251^2, general, flexible', wall, cpu, base,
            f'{np.isfinite(costs).mean():.0%} stable')
        found, wall, cpu = timed(rigid_discrete_optimum, delay)
        row('discrete optimum, rigid engine', wall, cpu, (wall, cpu),
            f'C* {found.discrete_cost:g}')
        base = wall, cpu
        for name, loop in (('rigid', rigid_loop), ('flexible', flexible_loop)):
            found, wall, cpu = timed(loop_optimum, loop)
            row(f'discrete optimum, general, {name}', wall, cpu, base,
                f'C* {found.discrete_cost:g} at K {found.K:.1f}, B {found.B:.2f}')


if __name__ == '__main__':
    main()
