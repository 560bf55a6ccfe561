"""Benchmark of the theory engine against python-control, printing a table (no assertions).

Run: ``.venv/bin/python bench/theory.py``.  Measures, in one run:

- a 251 x 251 continuous 2 % cost map at d = 0 over the stable region's bounding box
  (paper footnote 1; goal <= 0.3 s),
- Table II, the refined optima for 1 / 2 / 5 % at d = 0 (goal <= 3 s),
- the whole linear rule, d = 0..8 and 32 for the three thresholds (goal <= 60 s),
- the baseline: python-control (``sample_system`` + ``feedback`` + ``step_response`` +
  ``step_info`` with ``SettlingTimeThreshold``) on a 25 x 25 sub-grid of the same map,
  its time per grid point against ours (goal >= 1000x), and how far its sample-based
  settling time is from the exact continuous cost ``C``: within its horizon it equals
  our discrete ``C*``, which differs from ``C`` by up to a period where the samples
  see the last exit, and by more where the response leaves the band between samples.

Times are given as wall and CPU time of this process: on a shared machine the wall
time includes waiting for a core.
"""

import os
import time

import control
from haptic_settle.theory import stored
from haptic_settle.theory.costmap import RESOLUTION, settling_costs
from haptic_settle.theory.optimum import continuous_optimum
from haptic_settle.theory.rule import linear_rule
from haptic_settle.theory.stability import stability_region
import numpy as np

os.environ[stored.ENVIRONMENT] = stored.OFF  # time the computation, not a stored result
THRESHOLDS = (0.01, 0.02, 0.05)
#: Samples simulated by the baseline (the costs on the map stay far below).
BASELINE_HORIZON = 400


def timed(function, *args):
    """Return ``(result, wall seconds, CPU seconds of this process)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = function(*args)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def seconds(wall: float, cpu: float) -> str:
    return f'{wall:.3g} s ({cpu:.3g} s CPU)'


def baseline_costs(alpha, beta, threshold):
    """Sample-based settling time (periods) of python-control for each gain pair, d = 0."""
    plant = control.sample_system(control.tf([1.0], [1.0, 0.0, 0.0]), 1.0, method='zoh')
    times = np.arange(BASELINE_HORIZON, dtype=float)
    costs = np.empty(alpha.shape)
    for index in np.ndindex(alpha.shape):
        a, b = alpha[index], beta[index]
        wall = control.tf([a + b, -b], [1.0, 0.0], 1.0)  # alpha + beta (1 - z^-1)
        response = control.step_response(control.feedback(plant, wall), T=times)
        info = control.step_info(response.outputs, T=response.time, yfinal=1.0 / a,
                                 SettlingTimeThreshold=threshold)
        costs[index] = info['SettlingTime']
    return costs


def main() -> None:
    rows = []
    alpha_min, alpha_max, beta_min, beta_max = stability_region(0.0).bounding_box
    alpha, beta = np.meshgrid(np.linspace(alpha_min, alpha_max, RESOLUTION),
                              np.linspace(beta_min, beta_max, RESOLUTION))
    settling_costs(alpha[:5, :5], beta[:5, :5], 0.0, threshold=0.02)  # warm-up (imports, caches)
    costs, map_wall, map_cpu = timed(lambda: settling_costs(alpha, beta, 0.0, threshold=0.02))
    rows.append((f'{RESOLUTION} x {RESOLUTION} continuous 2 % map, d = 0',
                 seconds(map_wall, map_cpu), '<= 0.3 s'))
    table, *table_time = timed(lambda: [continuous_optimum(0.0, threshold=p) for p in THRESHOLDS])
    rows.append(('Table II: 3 refined optima, d = 0', seconds(*table_time), '<= 3 s'))
    rules, *rule_time = timed(lambda: [linear_rule(threshold=p) for p in THRESHOLDS])
    rows.append(('rule: d = 0..8 and 32, 3 thresholds', seconds(*rule_time), '<= 60 s'))

    # Baseline on a 25 x 25 sub-grid: every 10th point of the map, edges left out.
    sub = (slice(5, RESOLUTION, 10), slice(5, RESOLUTION, 10))
    exact = costs[sub]
    stars = settling_costs(alpha[sub], beta[sub], 0.0, threshold=0.02, discrete=True)
    theirs, base_wall, base_cpu = timed(baseline_costs, alpha[sub], beta[sub], 0.02)
    rows.append((f'baseline python-control, {theirs.shape[0]} x {theirs.shape[1]} points',
                 seconds(base_wall, base_cpu), ''))
    rows.append(('time per grid point: ours / baseline (CPU)',
                 f'{map_cpu / costs.size * 1e6:.1f} us / '
                 f'{base_cpu / theirs.size * 1e3:.2f} ms', ''))
    for clock, ours, baseline in (('wall', map_wall, base_wall), ('CPU', map_cpu, base_cpu)):
        rows.append((f'speed-up per grid point ({clock} time)',
                     f'{(baseline / theirs.size) / (ours / costs.size):.0f}x', '>= 1000x'))
    settled = np.isfinite(exact) & np.isfinite(theirs)
    in_horizon = settled & (stars < BASELINE_HORIZON - 1)
    rows.append(('points settled (ours) / within the baseline horizon',
                 f'{np.isfinite(exact).sum()} / {in_horizon.sum()} of {exact.size}', ''))
    rows.append(('baseline == our discrete C* within its horizon',
                 f'{np.sum(theirs[in_horizon] == stars[in_horizon])} of {in_horizon.sum()}',
                 ''))
    truncated = settled & ~in_horizon
    shortfall = np.max(exact[truncated] - theirs[truncated], initial=0.0)
    rows.append((f'baseline cut by its {BASELINE_HORIZON}-sample horizon',
                 f'{truncated.sum()} points, up to {shortfall:.0f} periods short', ''))
    error = theirs[in_horizon] - exact[in_horizon]
    rows.append(('baseline - exact C within horizon: min / max',
                 f'{error.min():+.3f} / {error.max():+.3f} periods', ''))
    rows.append(('  of which |error| <= 1 period', f'{np.sum(np.abs(error) <= 1)} of '
                 f'{error.size}', ''))
    rows.append(('  mean |error|', f'{np.abs(error).mean():.3f} periods', ''))

    width = max(len(row[0]) for row in rows)
    value_width = max(len(row[1]) for row in rows)
    print(f'{"figure":<{width}}  {"measured":>{value_width}}  goal')
    for name, value, goal in rows:
        print(f'{name:<{width}}  {value:>{value_width}}  {goal}')
    print()
    print('Table II  threshold  alpha_opt  beta_opt   C_opt   C~(0)')
    for p, (a, b, c), rule in zip(THRESHOLDS, table, rules, strict=True):
        print(f'          {p:>9.0%}  {a:9.4f}  {b:8.4f}  {c:6.3f}  {rule.C0:6.4f}')


if __name__ == '__main__':
    main()
