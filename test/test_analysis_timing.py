"""The loop timing in the analysis: disturbed trials are found, left out and reported."""

from dataclasses import replace
import json
from pathlib import Path

from haptic_settle.analysis.compare import compare_delay
from haptic_settle.analysis.estimate import estimate_plant
from haptic_settle.analysis.measure import excitation_index, measure_trial, trial_timing
from haptic_settle.analysis.pipeline import analyze_bag
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
import numpy as np
import pytest
from synthetic_bags import MockPlant, Protocol, write_bag

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

BAGS = Path(__file__).resolve().parents[1] / 'bags'
GRID = Protocol(mode='grid', stiffnesses=(3000.0, 4000.0, 5000.0), dampings=(30.0, 40.0))
#: Trial 1 holds one command, trial 4 two (ticks after the onset n0; d = 2).
HELD = ((1, 5), (4, 3), (4, 9))


@pytest.mark.parametrize('bag', ['lwr_d2_small', 'lwr_d2_damped'])
def test_example_bags_of_the_lockstep_mock_are_not_disturbed(bag):
    results = analyze_bag(BAGS / bag, figures=False)
    trials = results['trials']
    assert trials and all(t['disturbed'] is False for t in trials)
    assert all(t['applied_delay_ticks'] == [2, 2] and t['late_ticks'] == 0
               and t['skipped_commands'] == 0 for t in trials)
    assert all(d['disturbed_trials'] == 0 for d in results['delays'])


@pytest.mark.parametrize('bag', ['lwr_d2_small', 'lwr_d2_damped'])
def test_example_bags_without_effort_are_not_disturbed(bag):
    """The momentum-balance fallback (effort blanked) over the recorded lockstep runs."""
    cutter = TrialCutter()
    stream_bag(BAGS / bag, cutter)
    trials = cutter.finish()
    for data in trials:
        blind = replace(data, effort=np.full(data.effort.size, np.nan))
        timing = trial_timing(blind, excitation_index(data.command, 15.0, data.onset), None)
        assert timing.source == 'momentum'
        assert not timing.disturbed and timing.histogram.keys() == {2}
        assert timing.unknown_ticks == 1  # the last tick: no following state


def test_lockstep_synthetic_bag_has_no_disturbed_trial(tmp_path):
    write_bag(tmp_path / 'bag', MockPlant(), GRID)
    results = analyze_bag(tmp_path / 'bag', tmp_path / 'out', figures=False)
    assert [t['disturbed'] for t in results['trials']] == [False] * 6
    assert results['delays'][0]['stable_trials'] == 6
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert '## Loop timing' in report and '| 2 | 0 | 6 | 0 | 0 | 0 | 0 | 2: ' in report


def test_late_ticks_make_disturbed_trials_that_are_left_out(tmp_path):
    write_bag(tmp_path / 'clean', MockPlant(), GRID)
    write_bag(tmp_path / 'late', MockPlant(held_ticks=HELD), GRID)
    clean = analyze_bag(tmp_path / 'clean', figures=False)
    results = analyze_bag(tmp_path / 'late', tmp_path / 'out')
    trials = {t['trial']: t for t in results['trials']}
    assert {n for n, t in trials.items() if t['disturbed']} == {1, 4}
    assert (trials[1]['late_ticks'], trials[1]['skipped_commands']) == (1, 1)
    assert (trials[4]['late_ticks'], trials[4]['skipped_commands']) == (2, 2)
    assert trials[4]['applied_delay_ticks'] == [2, 3]
    # The held commands changed the response: the costs differ from the clean run's.
    before = {t['trial']: t['Cstar'] for t in clean['trials']}
    assert trials[4]['Cstar'] != before[4]
    delay, clean_delay = results['delays'][0], clean['delays'][0]
    assert delay['disturbed_trials'] == 2 and delay['stable_trials'] == 4
    # The clean run's optimum is trial 4; with it disturbed the optimum is the next best.
    assert (clean_delay['K_opt'], clean_delay['B_opt']) == (4000.0, 40.0)
    stable = [t for t in results['trials'] if t['stable'] and not t['disturbed']]
    best = min(stable, key=lambda t: (t['Cstar'], t['K'], t['B']))
    assert (delay['Cstar_opt'], delay['K_opt'], delay['B_opt']) == (
        best['Cstar'], best['K'], best['B'])
    assert delay['matching_trials'] == 4
    saved = json.loads((tmp_path / 'out' / 'results.json').read_text())
    assert saved['trials'][4]['disturbed'] is True
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert '| 2 | 0 | 6 | 2 | 3 | 3 | 0 | 2: ' in report
    assert 'Disturbed trials (2): 1 (K 4000, B 30, applied delay 2..3), 4 (K 4000, B 40' in report
    assert {'fig8', 'fig9_d2'} <= set(results['figures'])


def test_a_trial_the_experiment_could_not_judge_is_left_out_of_the_boundary(tmp_path):
    """A final record ``incomplete`` (no clean attempt) is no unstable point (Fig. 8)."""
    write_bag(tmp_path / 'bag', MockPlant(), GRID)
    cutter = TrialCutter()
    stream_bag(tmp_path / 'bag', cutter)
    measured = [measure_trial(data) for data in cutter.finish()]
    plant = estimate_plant(measured, 1e-3)
    clean = compare_delay(measured, plant, 0.02)
    assert clean.stable_trials == 6
    assert [(r['K_max_stable'], r['K_min_unstable']) for r in clean.boundary] == [
        (5000.0, None)] * 2
    unjudged = [replace(m, verdict='incomplete')
                if (m.stiffness, m.damping) == (5000.0, 30.0) else m for m in measured]
    delay = compare_delay(unjudged, plant, 0.02)
    assert delay.stable_trials == 5 and delay.trials == 6
    # Left out, not read as unstable: no boundary at K = 5000 for B = 30.
    assert [(r['B'], r['K_max_stable'], r['K_min_unstable']) for r in delay.boundary] == [
        (30.0, 4000.0, None), (40.0, 5000.0, None)]
