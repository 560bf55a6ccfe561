"""The linear rule (eqs. (6)-(8)): C0 from d = 32, rho(d), t_total, the inverse question."""

import math

from haptic_settle.theory.rule import linear_rule, max_delay, optimal_cost, slope, t_total
import pytest

C0_TABLE_II = {0.01: 5.812, 0.02: 4.896, 0.05: 3.772}


@pytest.mark.parametrize('threshold', sorted(C0_TABLE_II))
def test_slope_from_d32(threshold):
    assert slope(threshold=threshold) == pytest.approx(C0_TABLE_II[threshold], rel=2e-4)


def test_slope_2_percent_to_four_decimals():
    assert round(slope(threshold=0.02), 4) == 4.8965


def test_relative_error_eq7():
    rule = linear_rule(threshold=0.01, delays=(0, 1))
    assert 0.056 <= rule.rho[0] <= 0.057  # paper: 5.7 %; its own Table II: 5.63 %
    for threshold in C0_TABLE_II:
        rho1 = linear_rule(threshold=threshold, delays=(1,)).rho[0]
        assert abs(rho1) <= 0.015
    assert rule.costs[0] == optimal_cost(0.0, threshold=0.01)
    assert rule.to_dict()['C0'] == rule.C0


def test_costs_grow_almost_linearly():
    rule = linear_rule(threshold=0.02, delays=(0, 1, 2, 3))
    steps = [b - a for a, b in zip(rule.costs, rule.costs[1:], strict=False)]
    assert all(4.7 < s < 4.9 for s in steps)  # ~ five periods per period of delay
    assert all(r > 0 for r in rule.rho)


def test_t_total_eq8():
    assert t_total(delay_s=2e-3, period=1e-3) == pytest.approx(3e-3)
    with pytest.raises(ValueError):
        t_total(delay_s=-1e-3, period=1e-3)
    with pytest.raises(ValueError):
        t_total(delay_s=1e-3, period=0.0)


def test_max_delay_inverts_the_optimal_cost():
    target = optimal_cost(1.0, threshold=0.05)
    assert max_delay(target, threshold=0.05) == pytest.approx(1.0, abs=2e-3)
    with pytest.raises(ValueError, match='not reachable'):
        max_delay(2.0, threshold=0.05)
    with pytest.raises(ValueError):
        max_delay(math.nan)
