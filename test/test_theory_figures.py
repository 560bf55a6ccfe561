"""Figures 3-7 of the paper: what they draw comes from the theory, and they render to PNG."""

import numpy as np
import pytest
from matplotlib.collections import PolyCollection

from haptic_settle.plots.theory import figure_alpha_max, figure_stability_boundaries
from haptic_settle.theory.stability import stability_region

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
