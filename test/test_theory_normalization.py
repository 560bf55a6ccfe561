"""Table I both ways, eqs. (2)-(3) constants, refusal of impossible input."""

import math

from haptic_settle.theory.normalization import (
    chi_to_position,
    DELTA_MAX,
    denormalize,
    GAMMA_MAX,
    normalize,
    position_to_chi,
    validate_threshold,
)
from hypothesis import given
from hypothesis import strategies as st
import pytest

positive = st.floats(min_value=1e-4, max_value=1e4)
nonneg = st.floats(min_value=0.0, max_value=1e5)


def test_eq3_follows_from_eq2_at_1khz():
    assert GAMMA_MAX == pytest.approx(0.001)
    assert DELTA_MAX == pytest.approx(0.02)


def test_lwr_joint_example():
    # Sect. VI.E: delta = 0.02 for I = 0.19 kg m^2 at 1 kHz is b_rot = 3.8 Nms/rad.
    p = normalize(mass=0.19, period=1e-3, physical_damping=3.8, delay_s=2e-3)
    assert p.delta == pytest.approx(0.02)
    assert p.delay == pytest.approx(2.0)
    assert p.alpha == 0.0 and p.gamma == 0.0


@given(mass=positive, period=st.floats(min_value=1e-5, max_value=1.0), k_wall=nonneg,
       b_wall=nonneg, k=nonneg, b=nonneg, td=st.floats(min_value=0.0, max_value=1.0))
def test_round_trip(mass, period, k_wall, b_wall, k, b, td):
    n = normalize(period=period, mass=mass, delay_s=td, stiffness=k_wall, damping=b_wall,
                  physical_stiffness=k, physical_damping=b)
    phys = denormalize(n.alpha, n.beta, period=period, mass=mass, delay=n.delay, gamma=n.gamma,
                       delta=n.delta)
    for got, want in ((phys.stiffness, k_wall), (phys.damping, b_wall),
                      (phys.physical_stiffness, k), (phys.physical_damping, b),
                      (phys.delay_s, td)):
        assert math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-300)


@given(x=st.floats(min_value=-10, max_value=10), mass=positive,
       period=st.floats(min_value=1e-5, max_value=1.0))
def test_chi_round_trip(x, mass, period):
    chi = position_to_chi(x, mass=mass, period=period)
    assert math.isclose(float(chi_to_position(chi, mass=mass, period=period)), x, rel_tol=1e-12,
                        abs_tol=1e-300)


@pytest.mark.parametrize('kwargs', [
    {'mass': -1.0, 'period': 1e-3}, {'mass': 0.0, 'period': 1e-3},
    {'mass': 1.0, 'period': -1e-3}, {'mass': 1.0, 'period': 0.0},
    {'mass': float('nan'), 'period': 1e-3}, {'mass': 1.0, 'period': 1e-3, 'stiffness': -5.0},
    {'mass': 1.0, 'period': 1e-3, 'damping': float('nan')},
    {'mass': 1.0, 'period': 1e-3, 'delay_s': -1e-3}, {'mass': 'heavy', 'period': 1e-3},
])
def test_normalize_refuses_impossible_input(kwargs):
    with pytest.raises(ValueError):
        normalize(**kwargs)


def test_denormalize_refuses_impossible_input():
    with pytest.raises(ValueError, match='alpha'):
        denormalize(-0.1, 0.5, mass=1.0, period=1e-3)
    with pytest.raises(ValueError, match='period'):
        denormalize(0.1, 0.5, mass=1.0, period=float('nan'))


@pytest.mark.parametrize('bad', [0.0, 1.0, -0.02, 1.5, float('nan'), float('inf')])
def test_threshold_outside_unit_interval(bad):
    with pytest.raises(ValueError, match='threshold'):
        validate_threshold(bad)


def test_threshold_ok():
    assert validate_threshold(0.02) == 0.02
