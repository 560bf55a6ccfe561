"""The energy observer in the analysis: every trial of a bag, its plant, the report, the figure.

Bags of the in-process loop (``sim_loop.record``: the experiment's session and bag writer on
the lockstep mock with b = 3.8 Nms/rad, the joint parked to the experiment's rest tolerance)
and of the synthetic writer (an exact rest; a bag without the driver's declaration; efforts
NaN as in lockstep with intrinsic delay 0).  Each trial's fields are checked against the
observer computed by hand from the bag's samples.
"""

from haptic_settle.analysis import analyze_bag
from haptic_settle.analysis.energy import observe_trial
from haptic_settle.analysis.observer import FIELDS, rest_torque
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
from haptic_settle.experiment.parameters import defaults
from haptic_settle.theory.passivity import b_min
import numpy as np
import pytest
from sim_loop import INERTIA, PERIOD, record
from synthetic_bags import MockPlant, Protocol, write_bag

pytestmark = pytest.mark.slow  # seconds each: left out of make test-fast

DAMPING = 3.8
#: Passive with b = 3.8 at d = 2 (b_min 1.26 and 2.82 Nms/rad), active (b_min 8.5, 39.2, ...).
GRID = {'mode': 'grid', 'grid_K_list': [400.0, 1500.0, 3800.0], 'grid_B_list': [1.0, 39.0],
        'park_stiffness': 300.0, 'park_damping': 15.0}


@pytest.fixture(scope='module')
def loop_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('observer') / 'bag'
    record(path, GRID, damping=DAMPING)
    return path, analyze_bag(path, path.parent / 'analysis')


def _cut(path):
    trials = {}
    cutter = TrialCutter(on_trial=lambda data: trials.setdefault(data.event['trial'], data))
    stream_bag(path, cutter)
    cutter.finish()
    return trials


def test_every_trial_has_the_observer_of_its_samples_with_the_declared_plant(loop_bag):
    path, results = loop_bag
    cut = _cut(path)
    assert len(results['trials']) == len(cut) == 6
    tolerance = defaults()['rest_tolerance']
    for trial in results['trials']:
        data = cut[trial['trial']]
        by_hand = observe_trial(data, inertia=INERTIA, damping=DAMPING,
                                rest_torque=rest_torque(data.event, tolerance))
        assert (trial['energy_model'], trial['energy_source']) == ('rigid', 'configured')
        assert trial['energy_why'] is None
        for name in ('wall_energy_min', 'wall_energy_end', 'device_dissipation_end',
                     'coupled_energy_min', 'coupled_energy_end', 'energy_tolerance'):
            assert trial[name] == pytest.approx(getattr(by_hand, name), rel=1e-12, abs=1e-15)
        assert trial['energy_generated'] == by_hand.energy_generated
        window = data.position[data.onset:]
        wall = -np.sum((data.effort[data.onset:-1] - data.event['tau0']) * np.diff(window))
        assert trial['wall_energy_end'] == pytest.approx(wall, rel=1e-12)
        needed = b_min(period=PERIOD, delay_samples=2, stiffness=trial['K'], damping=trial['B'])
        assert trial['delay_ticks'] == 2 and trial['b_min'] == pytest.approx(needed, rel=1e-12)
        assert trial['passive'] == (DAMPING >= needed)


def test_passive_pairs_generate_no_energy_and_the_unstable_active_one_does(loop_bag):
    _, results = loop_bag
    by_pair = {(t['K'], t['B']): t for t in results['trials']}
    passive = [t for t in results['trials'] if t['passive']]
    assert {(t['K'], t['B']) for t in passive} == {(400.0, 1.0), (1500.0, 1.0)}
    assert all(t['energy_generated'] is False and t['coupled_energy_min'] == 0.0
               for t in passive)
    # At K = 1500 the wall alone gives energy out; the joint's damper covers it.
    assert by_pair[1500.0, 1.0]['wall_energy_min'] < -0.1
    active = by_pair[3800.0, 1.0]
    assert active['verdict'] == 'unstable' and active['passive'] is False
    assert active['energy_generated'] and active['coupled_energy_min'] < -0.01
    # The rest before the step leaves a residual wall torque: its sub-nJ energy is no output.
    assert all(t['energy_generated'] is False for t in results['trials'] if t['stable'])


def test_the_report_has_the_passivity_section_and_the_observer_figure(loop_bag):
    path, results = loop_bag
    out = path.parent / 'analysis'
    assert results['figures']['energy'] == 'energy_observer.png'
    assert (out / 'energy_observer.png').stat().st_size > 10_000
    report = (out / 'report.md').read_text()
    assert '## Passivity (energy observer)' in report
    assert 'Device terms with the configured rigid plant, b = 3.8 Nms/rad.' in report
    # d = 2: 6 trials, the wall gave out energy in 2 (K = 1500, 3800 at B = 1), 2 passive,
    # 1 generated energy, no passive pair generated any.
    assert '| 2 | 6 | 2 | 6 | 2 | 1 | 0 | 1.26 .. 41 |' in report
    assert ('Passive by the theory and by the observer (no energy generated) (2): 0 (K 400, '
            'B 1, d 2: b_min 1.26, E + D down to 0 J), 1 (K 1500, B 1, d 2: b_min 2.82') in report
    assert ('Active by the theory (b < b_min), and the coupled port generated energy (1): 2 '
            '(K 3800, B 1, d 2: b_min 8.5, E + D down to -0.0487 J).') in report
    assert 'Passive by the theory, yet' not in report
    assert 'Active by the theory, no energy generated under the step (3): ' in report


def test_without_a_declared_plant_the_estimate_gives_the_device_terms(tmp_path):
    """A bag without the driver's declaration: a second pass with the momentum balance."""
    protocol = Protocol(mode='grid', stiffnesses=(400.0, 3800.0), dampings=(1.0,),
                        max_ticks=1500)
    write_bag(tmp_path / 'declared', MockPlant(damping=DAMPING), protocol)
    write_bag(tmp_path / 'bare', MockPlant(damping=DAMPING, declared=False), protocol)
    declared = analyze_bag(tmp_path / 'declared')
    bare = analyze_bag(tmp_path / 'bare', progress=lambda line: None)
    assert bare['plant']['damping'] == pytest.approx(DAMPING, rel=1e-6)
    assert [(m['model'], m['source']) for m in bare['models']] == [('rigid', 'estimated')]
    for mine, theirs in zip(bare['trials'], declared['trials'], strict=True):
        assert (mine['energy_model'], mine['energy_source']) == ('rigid', 'estimated')
        assert theirs['energy_source'] == 'configured'
        for name in ('device_dissipation_end', 'coupled_energy_min', 'coupled_energy_end'):
            assert mine[name] == pytest.approx(theirs[name], rel=1e-5, abs=1e-12)
        assert mine['energy_generated'] == theirs['energy_generated']
        assert mine['passive'] == theirs['passive']


def test_trials_without_the_applied_torque_get_null_fields_and_why(tmp_path):
    """Lockstep with intrinsic delay 0: the driver reports NaN efforts (docs/CONTRACT.md)."""
    write_bag(tmp_path / 'bag', MockPlant(damping=DAMPING, intrinsic_delay_ticks=0,
                                          effort_reported=False),
              Protocol(mode='grid', stiffnesses=(400.0,), dampings=(1.0,), max_ticks=1500))
    results = analyze_bag(tmp_path / 'bag', tmp_path / 'out')
    (trial,) = results['trials']
    assert 'no applied torque' in trial['energy_why']
    assert all(trial[name] is None for name in FIELDS if name not in ('energy_why', 'b_min'))
    assert trial['b_min'] == pytest.approx(b_min(period=PERIOD, delay_samples=0,
                                                 stiffness=400.0, damping=1.0))
    assert 'energy' not in results['figures']
    assert 'no applied torque' in (tmp_path / 'out' / 'report.md').read_text()
