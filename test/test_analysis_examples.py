"""The analysis of the example bags the experiment recorded from the mock (bags/README.md).

The mock's plant is known (config/mock.yaml: I = 0.19 kg m^2, T = 1 ms, intrinsic delay
2 ticks; ``lwr_d2_damped`` with b = 3.8 Nms/rad): the analysis must give it back (delay
exactly, inertia within 2 %) and find what the theory predicts for the pairs tested.
"""

from pathlib import Path

from haptic_settle.analysis import analyze_bag
import pytest

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

BAGS = Path(__file__).resolve().parent.parent / 'bags'


@pytest.fixture(scope='module')
def small():
    return analyze_bag(BAGS / 'lwr_d2_small')


@pytest.fixture(scope='module')
def damped():
    return analyze_bag(BAGS / 'lwr_d2_damped')


@pytest.mark.parametrize('name', ['small', 'damped'])
def test_mock_plant_is_given_back(request, name):
    results = request.getfixturevalue(name)
    assert results['problems'] == []
    plant = results['plant']
    assert plant['delay_ticks'] == 2
    assert plant['delay_stamps']['std'] == 0.0 and plant['delay_onset']['value'] == 2
    assert plant['inertia'] == pytest.approx(0.19, rel=0.02)
    assert plant['damping'] == pytest.approx(3.8 if name == 'damped' else 0.0, abs=1e-6)


def test_small_protocol_boundary_and_costs_match_theory(small):
    (d2,) = small['delays']
    assert d2['total_delay_ticks'] == 2 and d2['trials'] == 23 and d2['stable_trials'] == 19
    assert d2['matching_trials'] == d2['stable_trials']
    assert d2['Cstar_opt'] == d2['theory_grid_Cstar_opt'] and d2['theory_Cstar_opt'] == 15
    boundary = {row['B']: row['K_max_stable'] for row in d2['boundary']}
    assert boundary == {20.0: 6400.0, 37.0: 10200.0}


def test_damped_grid_reaches_the_papers_optimum(damped):
    (d2,) = damped['delays']
    assert d2['trials'] == d2['stable_trials'] == 15
    assert d2['Cstar_opt'] == d2['theory_grid_Cstar_opt'] == 15
    assert (d2['K_opt'], d2['B_opt']) == (4200.0, 39.0)
    assert damped['plant']['delta'] == pytest.approx(0.02, rel=1e-6)
