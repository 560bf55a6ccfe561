"""The theory sub-commands of the ``haptic-settle`` console script, run as a subprocess."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from haptic_settle.theory.stability import stability_region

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
    region = stability_region(2.5, 0.0, 0.02)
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
