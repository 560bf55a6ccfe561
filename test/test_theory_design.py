"""Design calculator (eq. (5)): physical gains, settling time, K_max."""

import json

from haptic_settle.theory.design import design
from haptic_settle.theory.optimum import continuous_optimum
from haptic_settle.theory.stability import stability_region
import pytest


def test_lwr_joint_design():
    # Sect. VI: I = 0.19 kg m^2, 1 kHz, intrinsic delay 2 ms.
    result = design(mass=0.19, rate_hz=1000.0, delay_s=2e-3)
    alpha, beta, cost = continuous_optimum(2.0)
    assert result.delay_samples == pytest.approx(2.0)
    assert result.K_opt == pytest.approx(alpha * 0.19 / 1e-6)
    assert result.B_opt == pytest.approx(beta * 0.19 / 1e-3)
    assert result.settling_samples == pytest.approx(cost)
    assert result.settling_time_s == pytest.approx(cost * 1e-3)
    assert result.discrete_settling_samples in (15.0, 16.0)
    assert result.K_max == pytest.approx(stability_region(2.0).alpha_max * 0.19 / 1e-6)
    assert result.K_opt < result.K_max
    assert json.loads(json.dumps(result.to_dict()))['K_opt'] == result.K_opt


def test_delay_in_samples_equals_seconds():
    a = design(mass=2.0, rate_hz=500.0, delay_samples=1)
    b = design(mass=2.0, rate_hz=500.0, delay_s=2e-3)
    assert a.K_opt == pytest.approx(b.K_opt) and a.B_opt == pytest.approx(b.B_opt)


def test_physical_damping_is_normalized():
    # delta = 0.02
    result = design(mass=0.19, rate_hz=1000.0, delay_samples=0, physical_damping=3.8)
    plain = design(mass=0.19, rate_hz=1000.0, delay_samples=0)
    assert result.settling_samples < plain.settling_samples
    assert (result.physical_damping, result.physical_stiffness) == (3.8, 0.0)


@pytest.mark.parametrize('kwargs', [
    {'mass': 1.0, 'rate_hz': 1000.0},
    {'mass': 1.0, 'rate_hz': 1000.0, 'delay_s': 1e-3, 'delay_samples': 1},
    {'mass': -1.0, 'rate_hz': 1000.0, 'delay_samples': 1},
    {'mass': 1.0, 'rate_hz': 0.0, 'delay_samples': 1},
    {'mass': 1.0, 'rate_hz': float('nan'), 'delay_samples': 1},
    {'mass': 1.0, 'rate_hz': 1000.0, 'delay_samples': -1},
    {'mass': 1.0, 'rate_hz': 1000.0, 'delay_samples': 1, 'threshold': 2.0},
    {'mass': 1.0, 'rate_hz': 1000.0, 'delay_samples': 1, 'physical_damping': -1.0},
])
def test_bad_input(kwargs):
    with pytest.raises(ValueError):
        design(**kwargs)
