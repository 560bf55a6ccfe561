"""Figures 3-7 of the paper: what they draw comes from the theory, and they render to PNG."""

from haptic_settle.plots.theory import (
    figure_alpha_max,
    figure_cost_map,
    figure_optimal_costs,
    figure_optimal_response,
    figure_relative_error,
    figure_stability_boundaries,
    rule_curves,
    RuleCurves,
)
from haptic_settle.theory import rule as rule_module
from haptic_settle.theory.costmap import cost_map
from haptic_settle.theory.optimum import continuous_optimum
from haptic_settle.theory.rule import optimal_cost, Rule
from haptic_settle.theory.stability import stability_region
from matplotlib.collections import PolyCollection
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def render(figure, path):
    figure.savefig(path, dpi=60)
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    return data


def test_fig3_draws_each_boundary_and_the_course_of_alpha_max(tmp_path):
    figure = figure_stability_boundaries((0.0, 1.0, 4.0))
    axes = figure.axes[0]
    lines = axes.get_lines()
    for line, delay in zip(lines, (0.0, 1.0, 4.0), strict=False):
        np.testing.assert_allclose(line.get_xydata(), stability_region(delay).boundary)
    course = lines[-1].get_xydata()
    assert course[0] == pytest.approx([12 - 8 * np.sqrt(2), 2 * np.sqrt(2) - 2], rel=1e-6)
    assert np.all(np.diff(course[:, 0]) < 0) and np.all(np.diff(course[:, 1]) < 0)
    assert [text.get_text() for text in axes.texts] == ['d = 0', 'd = 1', 'd = 4']
    render(figure, tmp_path / 'fig3.png')


def test_fig4_band_is_bounded_by_the_physical_parameter_limits(tmp_path):
    figure = figure_alpha_max(max_delay=2)
    axes = figure.axes[0]
    nominal = axes.get_lines()[0].get_xydata()
    np.testing.assert_allclose(nominal[[0, 10, 20], 1],
                               [stability_region(d).alpha_max for d in (0, 1, 2)])
    band = next(c for c in axes.collections if isinstance(c, PolyCollection))
    vertices = band.get_paths()[0].vertices
    at_one = vertices[np.isclose(vertices[:, 0], 1.0), 1]
    np.testing.assert_allclose(sorted(set(np.round(at_one, 12))),
                               [stability_region(1, gamma=0.001).alpha_max,
                                stability_region(1, delta=0.02).alpha_max], rtol=1e-9)
    labels = [text.get_text() for text in axes.texts]
    assert labels[1] == '0.1440\u20130.1548'
    render(figure, tmp_path / 'fig4.png')


def test_fig5_marks_the_optimum_on_the_optimal_curves(tmp_path):
    figure = figure_cost_map()
    top, front = figure.axes
    alpha, beta, cost = continuous_optimum(0.0, threshold=0.02)
    curves = cost_map(0.0, threshold=0.02).optimal_curves()
    marker = next(line for line in top.get_lines() if line.get_marker() == '+')
    assert marker.get_xydata()[0] == pytest.approx([alpha, beta])
    solid, dashed = [line for line in top.get_lines() if line.get_color() == 'black']
    np.testing.assert_array_equal(solid.get_ydata(), curves.beta_of_alpha)
    np.testing.assert_array_equal(dashed.get_xdata(), curves.alpha_of_beta)
    np.testing.assert_array_equal(front.get_lines()[0].get_ydata(), curves.cost_of_alpha)
    # The refined optimum is at least as good as the best grid point of the front view.
    assert cost <= np.nanmin(curves.cost_of_alpha)
    levels = top.collections[0].levels
    assert levels[0] == 5.0 and len(levels) > 5 and np.all(np.diff(levels) == 5.0)
    render(figure, tmp_path / 'fig5.png')


def test_fig6_touching_points_lie_on_the_band_edges(tmp_path):
    figure = figure_optimal_response()
    close_up = figure.axes[0].child_axes[0]
    alpha, _, cost = continuous_optimum(0.0, threshold=0.02)
    circle = next(line for line in close_up.get_lines() if line.get_marker() == 'o')
    star = next(line for line in close_up.get_lines() if line.get_marker() == '*')
    upper, lower = 1.02 / alpha, 0.98 / alpha  # chi_inf = 1 / alpha
    assert circle.get_ydata()[0] == pytest.approx(upper, rel=1e-5)
    assert star.get_ydata()[0] == pytest.approx(lower, rel=1e-5)
    assert cost < circle.get_xdata()[0] < star.get_xdata()[0]
    render(figure, tmp_path / 'fig6.png')


def test_fig7_draws_the_rule_data(tmp_path):
    rule = Rule(threshold=0.02, C0=4.9, delays=(0, 1, 2), costs=(5.2, 9.9, 14.8),
                rho=(0.3 / 5.2, 0.1 / 9.9, 0.1 / 14.8))
    curves = RuleCurves(rules=(rule,), gamma=0.001, delta=0.02,
                        physical_costs=((5.1, 9.5, 14.0),))
    costs = figure_optimal_costs(curves).axes[0]
    solid, dashed, small = costs.get_lines()[:3]
    np.testing.assert_array_equal(solid.get_ydata(), rule.costs)
    np.testing.assert_allclose(dashed.get_xydata(), [[-1, 0], [0, 4.9], [1, 9.8], [2, 14.7]])
    np.testing.assert_array_equal(small.get_ydata(), (5.1, 9.5, 14.0))
    render(figure_optimal_costs(curves), tmp_path / 'fig7a.png')
    error = figure_relative_error(curves)
    np.testing.assert_allclose(error.axes[0].get_lines()[0].get_ydata(),
                               100 * np.array(rule.rho))
    render(error, tmp_path / 'fig7b.png')


def test_rule_curves_reports_progress_and_computes_each_optimum_once(monkeypatch):
    computed = []

    def counting(*args, **kwargs):
        computed.append((args, tuple(sorted(kwargs.items()))))
        return continuous_optimum(*args, **kwargs)

    rule_module._optimal_cost.cache_clear()
    monkeypatch.setattr(rule_module, 'continuous_optimum', counting)
    calls = []
    curves = rule_curves(thresholds=(0.05,), delays=(0, 1),
                         progress=lambda *step: calls.append(step))
    assert [call[:2] for call in calls] == [(1, 5), (2, 5), (3, 5), (4, 5), (5, 5)]
    assert len(computed) == len(set(computed)) == 5
    (rule,), (physical,) = curves.rules, curves.physical_costs
    assert rule.costs == (optimal_cost(0.0, threshold=0.05), optimal_cost(1.0, threshold=0.05))
    assert rule.C0 == pytest.approx(3.772, rel=2e-4)
    assert all(p < c for p, c in zip(physical, rule.costs, strict=True))
