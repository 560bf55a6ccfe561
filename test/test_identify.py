"""Identification of the rigid and the flexible model from bags (analysis.identify)."""

import io

from haptic_settle.analysis import pipeline
from haptic_settle.analysis.compare import SettlingRule
from haptic_settle.analysis.identify import FLEXIBLE_FITTED, identify, predictions
from haptic_settle.cli import demo
from haptic_settle.theory.plants import FlexiblePlant
import pytest
from synthetic_bags import MockPlant, Protocol, write_bag
from test_contract import check_fields, documented_fields

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

FLEXIBLE = FlexiblePlant(motor_inertia=0.2, link_inertia=0.12, joint_stiffness=2000.0,
                         joint_damping=1.0, motor_damping=0.5, torque_gain=2.0,
                         torque_damping=0.002, torque_rate=3000.0)
PROTOCOL = Protocol(dampings=(5.0,), added_delays_ticks=(0, 2), max_ticks=1500)
#: The flexible LWR joint 5 of config/lwr_joint5_flexible.yaml (the flexible demo's).
LWR_FLEXIBLE = FlexiblePlant(motor_inertia=0.114, link_inertia=0.152, joint_stiffness=12000.0,
                             joint_damping=4.0, torque_gain=2.0, torque_damping=0.002,
                             torque_rate=3000.0)


def _read(path, model):
    write_bag(path, MockPlant(model=model), PROTOCOL)
    read = pipeline._read_trials(path, None, topics=None, joint=None, progress=None)
    return read, read.cutter.declared_plant()


@pytest.fixture(scope='module')
def flexible_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('flexible') / 'bag'
    read, known = _read(path, FLEXIBLE)
    return read, identify(read.responses, 1e-3, 0.19, 0.0, known)


def test_flexible_bag_recovers_the_plant_and_picks_flexible(flexible_bag):
    read, found = flexible_bag
    assert found.chosen == 'flexible'
    assert found.flexible.bic < found.rigid.bic
    for name in FLEXIBLE_FITTED:
        assert getattr(found.plant, name) == pytest.approx(getattr(FLEXIBLE, name), rel=0.05)
    assert found.flexible.rms < 1e-6 < found.rigid.rms


def test_identified_flexible_plant_predicts_verdicts_and_costs(flexible_bag):
    read, found = flexible_bag
    result = predictions(found, read.responses, 1e-3, [], 0.02,
                         SettlingRule(PROTOCOL.hold_ticks, PROTOCOL.max_ticks))
    trials = result['trials']
    assert any(not t['stable'] for t in trials) and any(t['stable'] for t in trials)
    assert result['verdicts_matching'] == len(trials)
    assert result['Cstar_exact'] == result['settled_trials'] > 0


def test_rigid_bag_picks_rigid(tmp_path):
    read, known = _read(tmp_path / 'bag', None)
    found = identify(read.responses, 1e-3, 0.19, 0.0, known)
    assert found.chosen == 'rigid'
    assert found.rigid.plant.inertia == pytest.approx(0.19, rel=1e-6)
    result = predictions(found, read.responses, 1e-3, [], 0.02,
                         SettlingRule(PROTOCOL.hold_ticks, PROTOCOL.max_ticks))
    assert result['verdicts_matching'] == len(result['trials'])
    assert result['Cstar_exact'] == result['settled_trials'] > 0


def test_no_settled_trial_identifies_nothing(tmp_path):
    read, _ = _read(tmp_path / 'bag', None)
    for response in read.responses.responses:
        object.__setattr__(response, 'stable', False)
    assert identify(read.responses, 1e-3, 0.19, 0.0) is None


@pytest.mark.slow
def test_analyze_compares_with_the_identified_model_and_names_every_model(tmp_path):
    """The flexible demo's joint: the headline is the identified flexible model.

    The rigid model of the estimate is beside it; settled and unstable trials at d = 2, 5.
    """
    write_bag(tmp_path / 'bag', MockPlant(model=LWR_FLEXIBLE),
              Protocol(mode='grid', stiffnesses=(1000.0, 2000.0, 3000.0, 5000.0, 8000.0),
                       dampings=(20.0, 33.0), added_delays_ticks=(0, 3), max_ticks=1500,
                       hold_ticks=50))
    results = pipeline.analyze_bag(tmp_path / 'bag', tmp_path / 'out', identify_plant=True)
    found = results['identification']
    assert found['chosen'] == 'flexible'
    assert results['selected_model'] == {'model': 'flexible', 'source': 'identified'}
    assert [(m['model'], m['source'], m['selected']) for m in results['models']] == [
        ('flexible', 'identified', True), ('rigid', 'estimated', False),
        ('flexible', 'configured', False)]
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert '## Identified plant' in report and 'lower wins: flexible' in report
    assert 'uses the **identified flexible** model' in report
    summary = io.StringIO()
    demo._summary({'protocol': results}, tmp_path, 1.0, summary)
    lines = summary.getvalue().splitlines()
    assert [delay['total_delay_ticks'] for delay in results['delays']] == [2, 5]
    for delay, theory in zip(results['delays'], found['predictions']['theory'], strict=True):
        assert (delay['theory_model'], delay['theory_source']) == ('rigid', 'estimated')
        flexible, rigid = delay['models']
        assert (flexible['model'], flexible['source'], flexible['selected']) == (
            'flexible', 'identified', True)
        assert (rigid['model'], rigid['source'], rigid['selected']) == (
            'rigid', 'estimated', False)
        trials, settled = delay['trials'], flexible['stable_trials']
        assert flexible['judged_trials'] == trials > settled > 0
        assert flexible['verdicts_matching'] == trials                # all trials match
        assert flexible['matching_trials'] == settled
        assert flexible['Cstar_opt'] == theory['Cstar_opt']
        assert rigid['matching_trials'] == delay['matching_trials'] < settled
        for subsection, fields in (('models', results['models'][0]), ('delays', delay),
                                   ('delays.models', flexible), ('identification', found)):
            check_fields(fields, documented_fields('Analysis results', subsection), subsection)
        d = delay['total_delay_ticks']
        assert (f'| {d} | identified flexible (selected) | {trials} | {trials} of {trials} | '
                f'{settled} of {settled} |') in report
        assert f'| {d} | estimated rigid | {trials} |' in report
        line = next(x for x in lines if x.startswith(f'  protocol, d = {d}:'))
        assert (f'{trials} trials, {settled} stable; identified flexible model: {trials} of '
                f'{trials} verdicts, {settled} of {settled} C*') in line
        assert (f'; estimated rigid model: {rigid["verdicts_matching"]} of {trials} verdicts, '
                f'{rigid["matching_trials"]} of {settled} C*') in line
    for trial in results['trials']:
        assert trial['predicted_settled'] == trial['stable'], trial
        if trial['stable']:
            assert trial['predicted_Cstar'] == trial['Cstar'], trial
        # A flexible joint's dampers are not seen from the link: the wall's energy only.
        assert trial['wall_energy_end'] is not None and trial['b_min'] > 0.0
        assert trial['device_dissipation_end'] is None and 'flexible' in trial['energy_why']
    for name in ('fig8_stability.png', 'fig9_d2_costmap.png', 'fig10_optimal_costs.png'):
        assert (tmp_path / 'out' / name).stat().st_size > 0
