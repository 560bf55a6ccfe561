"""The theory sub-commands of the ``haptic-settle`` console script, run as a subprocess."""

import json
import math
from pathlib import Path
import subprocess
import sys

from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.design import design
from haptic_settle.theory.optimum import continuous_optimum, discrete_optimum
from haptic_settle.theory.rule import optimal_cost, slope
from haptic_settle.theory.stability import stability_region
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

SCRIPT = Path(sys.executable).with_name('haptic-settle')


def run(*args, timeout=120):
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


def run_json(*args, timeout=120):
    result = run(*args, '--json', timeout=timeout)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_stability_json_matches_the_library():
    payload = run_json('stability', '--delay', '2.5', '--delta', '0.02')
    assert {'alpha_max', 'beta_at_alpha_max', 'bounding_box', 'boundary'} <= payload.keys()
    region = stability_region(2.5, gamma=0.0, delta=0.02)
    assert payload['alpha_max'] == pytest.approx(region.alpha_max, rel=1e-12)
    assert payload['beta_at_alpha_max'] == pytest.approx(region.beta_at_alpha_max, rel=1e-12)
    np.testing.assert_allclose(payload['bounding_box'], region.bounding_box, rtol=1e-12)
    boundary = np.array(payload['boundary'])
    assert boundary.shape == region.boundary.shape
    np.testing.assert_array_equal(boundary[0], boundary[-1])


def test_stability_table_lists_the_figures():
    result = run('stability', '--delay', '0')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    row = next(line for line in lines if line.startswith('alpha_max'))
    assert float(row.split()[-1]) == pytest.approx(12 - 8 * np.sqrt(2), rel=1e-5)
    assert any(line.startswith('boundary:') for line in lines)


@pytest.mark.parametrize('args', [
    ('stability', '--delay', '-1'),
    ('stability', '--delay', 'abc'),
    ('stability', '--delay', '1', '--gamma', 'nan'),
    ('stability', '--delay', '1', '--delta', '-0.1'),
])
def test_invalid_input_is_one_line_and_exit_code_2(args):
    result = run(*args)
    assert result.returncode == 2
    assert result.stdout == ''
    assert len(result.stderr.strip().splitlines()) == 1
    assert 'error' in result.stderr and 'Traceback' not in result.stderr


def test_optimum_json_is_table_ii_for_2_percent():
    payload = run_json('optimum', '--delay', '0', '--threshold', '0.02')
    assert {'alpha', 'beta', 'cost', 'discrete_cost', 'chi_inf'} <= payload.keys()
    assert round(payload['alpha'], 4) == 0.1771
    assert round(payload['beta'], 4) == 0.5686
    assert round(payload['cost'], 3) == 5.139
    assert payload['chi_inf'] == pytest.approx(1.0 / payload['alpha'])
    assert payload['discrete_cost'] == int(payload['discrete_cost']) <= math.ceil(payload['cost'])


def test_threshold_as_percentage_means_the_same_fraction():
    assert run_json('optimum', '--delay', '1', '--threshold', '5%') == run_json(
        'optimum', '--delay', '1', '--threshold', '0.05')


def test_rule_json_and_progress_on_stderr():
    result = run('rule', '--threshold', '5%', '--json', timeout=300)
    assert result.returncode == 0, result.stderr
    payload = json.loads(result.stdout)
    assert payload['C0'] == pytest.approx(3.772, rel=2e-4)
    assert len(payload['costs']) == len(payload['rho']) == 9
    for d, (cost, rho) in enumerate(zip(payload['costs'], payload['rho'], strict=True)):
        assert rho == pytest.approx((cost - payload['C0'] * (d + 1)) / cost)
    assert np.all(np.diff(payload['rho']) < 0)  # Fig. 7b: the error shrinks with delay
    progress = result.stderr.strip().splitlines()
    assert len(progress) == 10
    assert progress[-1].startswith('rule: step 10 of 10') and 's left' in progress[0]


def test_design_converts_the_optimum_with_eq_5():
    payload = run_json('design', '--mass', '0.19', '--rate', '1000', '--delay-samples', '2')
    assert {'K_opt', 'B_opt', 'settling_time_s', 'settling_samples', 'K_max'} <= payload.keys()
    alpha, beta, cost = continuous_optimum(2.0, threshold=0.02)
    period = 1e-3
    assert payload['K_opt'] == pytest.approx(alpha * 0.19 / period ** 2, rel=1e-9)
    assert payload['B_opt'] == pytest.approx(beta * 0.19 / period, rel=1e-9)
    assert payload['settling_samples'] == pytest.approx(cost, rel=1e-9)
    assert payload['settling_time_s'] == pytest.approx(cost * period, rel=1e-9)
    assert payload['K_max'] == pytest.approx(stability_region(2).alpha_max * 0.19 / period ** 2)
    in_ms = run_json('design', '--mass', '0.19', '--rate', '1000', '--delay-ms', '2')
    assert in_ms['K_opt'] == pytest.approx(payload['K_opt'], rel=1e-9)
    # The device's b and k are named physical_*: stiffness, damping are the wall's K, B.
    damped = run_json('design', '--mass', '0.19', '--rate', '1000', '--delay-samples', '2',
                      '--damping', '3.8', '--stiffness', '5')
    assert (damped['physical_damping'], damped['physical_stiffness']) == (3.8, 5.0)
    assert not {'damping', 'stiffness'} & damped.keys()


def test_tables_without_json_are_aligned():
    result = run('optimum', '--delay', '0', '--threshold', '0.05')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert [line.split()[0] for line in lines][:2] == ['delay', 'threshold']
    assert len({len(line) for line in lines}) == 1  # labels left, numbers right-aligned
    value = float(next(line for line in lines if line.startswith('C_opt')).split()[-1])
    assert round(value, 3) == 3.876  # Table II, 5 %


@pytest.mark.parametrize('args', [
    ('optimum', '--delay', '0', '--threshold', '2'),
    ('optimum', '--delay', '0', '--threshold', '150%'),
    ('optimum', '--delay', '0', '--threshold', 'two'),
    ('design', '--mass', '-1', '--rate', '1000', '--delay-samples', '1'),
    ('design', '--mass', '1', '--rate', '0', '--delay-samples', '1'),
    ('design', '--mass', '1', '--rate', '1000', '--delay-ms', '-2'),
])
def test_invalid_theory_input_is_one_line_and_exit_code_2(args):
    result = run(*args)
    assert result.returncode == 2
    assert result.stdout == ''
    assert len(result.stderr.strip().splitlines()) == 1
    assert 'Traceback' not in result.stderr


def test_design_needs_exactly_one_delay():
    for args in ((), ('--delay-ms', '1', '--delay-samples', '1')):
        result = run('design', '--mass', '1', '--rate', '1000', *args)
        assert result.returncode == 2
        assert 'delay' in result.stderr


def test_figures_writes_the_eight_pngs_with_progress(tmp_path):
    out = tmp_path / 'figures'
    result = run('figures', '--out', str(out), '--max-delay', '1', timeout=900)
    assert result.returncode == 0, result.stderr
    names = sorted(path.name for path in out.iterdir())
    assert names == ['fig3_stability_boundaries.png', 'fig4_alpha_max.png',
                     'fig5_cost_map.png', 'fig6_optimal_response.png',
                     'fig7a_optimal_costs.png', 'fig7b_relative_error.png',
                     'passivity_price.png', 'passivity_regions.png']
    for path in out.iterdir():
        assert path.read_bytes().startswith(b'\x89PNG') and path.stat().st_size > 20000
    assert sorted(result.stdout.split()) == sorted(str(out / name) for name in names)
    progress = result.stderr.strip().splitlines()
    total = int(progress[0].split(' of ')[1].split()[0])
    assert len(progress) == total and 'about' in progress[-1]


BAGS = Path(__file__).resolve().parents[1] / 'bags'


@pytest.mark.parametrize(('bag', 'damping'), [('lwr_d2_small', 0.0), ('lwr_d2_damped', 3.8)])
def test_design_from_bag_learns_the_measured_plant(bag, damping):
    payload = run_json('design', '--from-bag', str(BAGS / bag), timeout=300)
    plant = payload['plant']
    assert plant['delay_ticks'] == 2 and plant['period'] == 1e-3
    assert plant['inertia'] == pytest.approx(0.19, rel=0.02)
    assert plant['damping'] == pytest.approx(damping, abs=0.05 * 3.8)
    # The design is the library's for the measured plant and its measured delay.
    expected = design(rate_hz=1000.0, mass=plant['inertia'], delay_samples=2,
                      physical_damping=plant['damping'])
    assert payload['K_opt'] == pytest.approx(expected.K_opt, rel=1e-9)
    assert payload['B_opt'] == pytest.approx(expected.B_opt, rel=1e-9)
    assert payload['settling_samples'] == pytest.approx(expected.settling_samples, rel=1e-9)
    # Recommended: the centre of the optimal C* island, which holds within its margin.
    recommended = payload['recommended']
    delta = plant['damping'] * 1e-3 / plant['inertia']
    best = discrete_optimum(2.0, delta=delta).discrete_cost
    assert recommended['discrete_settling_samples'] == best
    for scale in (1.0, 1.0 - 0.8 * recommended['margin'], 1.0 + 0.8 * recommended['margin']):
        alpha = recommended['K'] * scale * 1e-6 / plant['inertia']
        beta = recommended['B'] * scale * 1e-3 / plant['inertia']
        assert settling_costs(alpha, beta, 2.0, delta=delta, discrete=True) == best
    # Budgets for 1.25, 1.5, 2 x the optimal settling time: C_opt(2 + budget) = target.
    budgets = payload['budgets']
    assert [b['target_time_s'] for b in budgets] == pytest.approx(
        [f * payload['settling_time_s'] for f in (1.25, 1.5, 2.0)])
    for budget in budgets:
        d = 2.0 + budget['budget_ms']
        assert optimal_cost(d, delta=delta, threshold=0.02) == pytest.approx(
            budget['target_samples'], abs=1e-3)
        rule = budget['target_samples'] / slope(threshold=0.02) - 1.0 - 2.0
        assert budget['budget_ms_rule'] == pytest.approx(rule)
        assert budget['budget_ms'] > 0.0


def test_design_budget_for_a_target_and_from_bag_errors(tmp_path):
    payload = run_json('design', '--mass', '0.19', '--rate', '1000', '--delay-ms', '2',
                       '--target-ms', '10')
    (budget,) = payload['budgets']
    assert budget['target_samples'] == pytest.approx(10.0)
    assert budget['budget_ms'] < 0.0 < budget['max_delay_samples']    # missed already
    for args, message in [
            (('--from-bag', str(BAGS / 'lwr_d2_small'), '--mass', '1'), 'not both'),
            (('--from-bag', str(tmp_path / 'missing')), 'no such bag'),
            (('--mass', '0.19'), 'give --mass, --rate and'),
            (('--mass', '0.19', '--rate', '1000', '--delay-ms', '2', '--target-ms', '1'),
             'not reachable even without delay')]:
        result = run('design', *args)
        assert result.returncode == 2 and message in result.stderr, result.stderr
        assert result.stderr.count('\n') == 1 and 'Traceback' not in result.stderr


def test_a_fractional_delay_may_be_written_as_a_fraction():
    as_fraction = run_json('stability', '--delay', '1/3')
    assert as_fraction['delay'] == 1 / 3
    assert as_fraction['alpha_max'] == run_json('stability', '--delay', str(1 / 3))['alpha_max']
    refused = run('stability', '--delay', '1/0')
    assert refused.returncode == 2 and 'must be a number' in refused.stderr
