"""``haptic-settle passivity`` and the passivity keys of ``design``, run as a subprocess."""

import json
import math

from haptic_settle.theory.design import design
from haptic_settle.theory.optimum import continuous_optimum, discrete_optimum
from haptic_settle.theory.passivity import b_min, is_passive, passive_limit, passivity_bound
import pytest
from test_theory_cli import run, run_json

pytestmark = pytest.mark.slow  # seconds to a minute each: left out of make test-fast

LWR = ('--mass', '0.19', '--rate', '1000')


def test_passivity_gives_the_stiffest_passive_wall():
    payload = run_json('passivity', *LWR, '--delay-samples', '2', '--damping', '3.8')
    limit = passive_limit(period=1e-3, delay_samples=2, physical_damping=3.8)
    assert payload['K_max_passive'] == pytest.approx(limit.K_max_passive, rel=1e-12)
    assert payload['K_max_passive'] == pytest.approx(2 * 3.8e3 * math.tan(math.pi / 12))
    assert payload['B_at_K_max_passive'] == pytest.approx(limit.B_at_K_max_passive, rel=1e-12)
    assert payload['delta'] == pytest.approx(0.02)
    assert payload['alpha_max_passive'] == pytest.approx(limit.K_max_passive * 1e-6 / 0.19)
    assert payload['theta_at_K_max_passive'] == pytest.approx(math.pi / 6)
    assert 'b_min' not in payload and 'passive' not in payload


def test_passivity_checks_given_gains():
    """The paper's optimum at d = 2 needs 41.4 Nms/rad; the LWR joint has 3.8."""
    payload = run_json('passivity', *LWR, '--delay-samples', '2', '--damping', '3.8',
                       '--K', '3798.47', '--B', '39.3447')
    assert payload['b_min'] == pytest.approx(
        b_min(period=1e-3, delay_samples=2, stiffness=3798.47, damping=39.3447), rel=1e-12)
    assert payload['passive'] is False
    bound = passivity_bound(3.79847, 39.3447, 2)
    assert payload['theta_star'] == pytest.approx(bound.theta_star, rel=1e-12)
    assert payload['frequency_star_hz'] == pytest.approx(bound.theta_star / (2 * math.pi) * 1e3)
    assert payload['delta_min'] == pytest.approx(payload['b_min'] * 1e-3 / 0.19)
    enough = run_json('passivity', *LWR, '--delay-samples', '2', '--damping', '41.4',
                      '--K', '3798.47', '--B', '39.3447')
    assert enough['passive'] is True


def test_passivity_table_has_units():
    result = run('passivity', *LWR, '--delay-samples', '0', '--damping', '1', '--K', '100',
                 '--B', '0.5')
    assert result.returncode == 0, result.stderr
    rows = {line.split()[0]: line.split()[1:] for line in result.stdout.splitlines()}
    assert float(rows['K_max_passive'][0]) == pytest.approx(2000.0)  # 2 b / T
    assert float(rows['b_min'][0]) == pytest.approx(100 * 1e-3 / 2 + 0.5)  # K T / 2 + |B|
    assert rows['passive'] == ['True'] and 'Nms/rad' in ' '.join(rows['b_min'])


@pytest.mark.parametrize(('args', 'message'), [
    (('--delay-samples', '1.5', '--damping', '1'), 'whole delays only'),
    (('--delay-samples', '1', '--damping', '-1'), '--damping must be >= 0'),
    (('--delay-samples', '1', '--damping', '1', '--K', '100'), '--K and --B together'),
    (('--delay-samples', '1', '--damping', '1', '--K', '-1', '--B', '0'), '--K must be >= 0'),
    (('--delay-samples', '1', '--damping', 'x'), '--damping must be a number'),
])
def test_passivity_refuses_bad_input_in_one_line(args, message):
    result = run('passivity', *LWR, *args)
    assert result.returncode == 2 and result.stdout == ''
    assert message in result.stderr and result.stderr.count('\n') == 1, result.stderr


def test_design_json_says_whether_its_optimum_is_passive():
    payload = run_json('design', *LWR, '--delay-samples', '2', '--damping', '3.8')
    expected = design(rate_hz=1000.0, mass=0.19, delay_samples=2, physical_damping=3.8)
    assert payload['b_min'] == pytest.approx(b_min(
        period=1e-3, delay_samples=2, stiffness=expected.K_opt, damping=expected.B_opt),
        rel=1e-9)
    assert payload['passive'] is False and 'passive_optimum' not in payload
    fractional = run_json('design', *LWR, '--delay-ms', '2.5')
    assert fractional['b_min'] is None and fractional['passive'] is None


def test_design_passive_gives_the_fastest_passive_gains_and_their_price():
    result = run('design', *LWR, '--delay-samples', '2', '--damping', '3.8', '--passive',
                 '--json', timeout=300)
    assert result.returncode == 0, result.stderr
    assert 'design: passive optimum: step 1 of 1' in result.stderr
    payload = json.loads(result.stdout)
    best = payload['passive_optimum']
    delta = 3.8e-3 / 0.19
    alpha, beta, cost = continuous_optimum(2, delta=delta, passive=True)
    assert best['K_opt'] == pytest.approx(alpha * 0.19 / 1e-6, rel=1e-9)
    assert best['B_opt'] == pytest.approx(beta * 0.19 / 1e-3, rel=1e-9)
    assert best['settling_samples'] == pytest.approx(cost, rel=1e-9)
    assert best['b_min'] <= 3.8 and is_passive(alpha, beta, 2, delta=delta)
    discrete = discrete_optimum(2, delta=delta, seed=(alpha, beta), passive=True)
    assert best['discrete_settling_samples'] == discrete.discrete_cost <= math.ceil(cost)
    assert is_passive(best['K_discrete'] * 1e-6 / 0.19, best['B_discrete'] * 1e-3 / 0.19, 2,
                      delta=delta)
    # The price against the stable optimum of the same plant (design's own optimum).
    assert best['settling_samples_stable'] == pytest.approx(payload['settling_samples'],
                                                            rel=1e-12)
    assert best['price_samples'] == pytest.approx(cost - payload['settling_samples'])
    assert best['price_ratio'] == pytest.approx(cost / payload['settling_samples'])
    assert best['price_samples'] > 100.0          # 139 periods against 14 at delta = 0.02
    assert best['discrete_price_samples'] == (best['discrete_settling_samples']
                                              - best['discrete_settling_samples_stable'])
    text = run('design', *LWR, '--delay-samples', '2', '--damping', '3.8', '--passive',
               timeout=300)
    assert text.returncode == 0 and 'price of passivity' in text.stdout


def test_design_passive_needs_device_damping_and_a_whole_delay():
    for args, message in [(('--delay-samples', '2'), 'no passive gains without physical '
                                                     'damping'),
                          (('--delay-ms', '2.5', '--damping', '1'), 'whole delays only')]:
        result = run('design', *LWR, *args, '--passive', timeout=300)
        assert result.returncode == 2 and message in result.stderr, result.stderr
        assert result.stderr.count('\n') == 1 and 'Traceback' not in result.stderr
