"""The offline analysis end to end: ``analyze_bag`` and ``haptic-settle analyze`` (Sect. VI).

LWR configuration (I = 0.19 kg m^2, intrinsic delay 2 ms, T = 1 ms) at d = 2 on a grid
of the paper's resolution (K steps of 200 Nm/rad, B steps of 1 Nms/rad) around the
optimum: the theory's best over all gains is 15 (Sect. VI.D); on the undamped mock the
grid does not contain it and its best trial is what the theory predicts for the pairs
tested; with the mock's damping at 3.8 Nms/rad (delta = 0.02) the grid reaches 15.
"""

import json
from pathlib import Path
import shutil
import subprocess
import sys

from haptic_settle.analysis import analyze_bag, BagError
from haptic_settle.theory.stability import is_stable
import numpy as np
import pytest
from synthetic_bags import MockPlant, Protocol, write_bag

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

LWR = MockPlant(inertia=0.19, damping=0.0, period=1e-3, intrinsic_delay_ticks=2)
NEAR_OPTIMUM = Protocol(mode='grid', stiffnesses=tuple(np.arange(3000.0, 4801.0, 200.0)),
                        dampings=(36.0, 37.0, 38.0, 39.0, 40.0), max_ticks=600)
CLI = str(Path(sys.executable).parent / 'haptic-settle')


@pytest.fixture(scope='module')
def lwr_bags(tmp_path_factory):
    """Write the grid on the undamped and on the damped (b = 3.8 Nms/rad) LWR mock."""
    root = tmp_path_factory.mktemp('lwr')
    write_bag(root / 'undamped', LWR, NEAR_OPTIMUM)
    write_bag(root / 'damped', MockPlant(inertia=0.19, damping=3.8), NEAR_OPTIMUM)
    write_bag(root / 'record', LWR, NEAR_OPTIMUM, storage='sqlite3', style='record')
    return root


@pytest.fixture(scope='module')
def undamped(lwr_bags):
    return analyze_bag(lwr_bags / 'undamped')


def test_lwr_undamped_finds_what_theory_predicts_for_the_pairs_tested(undamped):
    assert undamped['problems'] == []
    plant = undamped['plant']
    assert plant['delay_ticks'] == 2
    assert plant['inertia'] == pytest.approx(0.19, rel=0.02)
    assert abs(plant['damping']) < 1e-6
    (d2,) = undamped['delays']
    assert d2['total_delay_ticks'] == 2 and d2['trials'] == 50
    assert d2['theory_Cstar_opt'] == 15 and d2['theory_Cstar_opt_undamped'] == 15
    assert d2['Cstar_opt'] == d2['theory_grid_Cstar_opt'] > 15
    assert (d2['K_opt'], d2['B_opt']) == (d2['theory_grid_K_opt'], d2['theory_grid_B_opt'])
    assert d2['matching_trials'] == d2['stable_trials'] > 0
    assert d2['rule_of_thumb'] == pytest.approx(3 * 4.896, rel=1e-3)


def test_lwr_damped_reaches_the_optimum_15(lwr_bags):
    results = analyze_bag(lwr_bags / 'damped')
    plant = results['plant']
    assert plant['damping'] == pytest.approx(3.8, rel=1e-6)
    assert plant['delta'] == pytest.approx(0.02, rel=1e-6)
    (d2,) = results['delays']
    assert d2['Cstar_opt'] == d2['theory_grid_Cstar_opt'] == 15
    assert d2['theory_Cstar_opt'] <= 15 and d2['theory_Cstar_opt_undamped'] == 15


def test_record_style_sqlite3_bag_analyzes_the_same(lwr_bags, undamped):
    results = analyze_bag(lwr_bags / 'record')
    assert results['storage'] == 'sqlite3'
    assert results['plant'] == undamped['plant']
    assert results['delays'] == undamped['delays']
    assert results['trials'] == undamped['trials']


def test_protocol_over_delays_gives_one_entry_per_total_delay(tmp_path):
    protocol = Protocol(dampings=(20.0, 30.0), added_delays_ticks=(0, 1, 3), k_step=1000.0,
                        max_ticks=800)
    write_bag(tmp_path / 'bag', LWR, protocol)
    results = analyze_bag(tmp_path / 'bag')
    assert [d['total_delay_ticks'] for d in results['delays']] == [2, 3, 5]
    assert [d['added_delay_ticks'] for d in results['delays']] == [0, 1, 3]
    for d in results['delays']:
        assert d['stable_trials'] > 0 and d['matching_trials'] == d['stable_trials']
        assert d['theory_Cstar_opt'] <= d['theory_grid_Cstar_opt'] <= d['Cstar_opt']
        for row in d['boundary']:
            k = row['K_max_stable']
            alpha, beta = k * 1e-6 / 0.19, row['B'] * 1e-3 / 0.19
            assert is_stable(alpha, beta, d['total_delay_ticks'])
    assert len(results['trials']) == results['trials_analyzed']


def run_cli(*args):
    return subprocess.run([CLI, 'analyze', *map(str, args)], capture_output=True, text=True,
                          timeout=240)


def test_cli_writes_report_results_and_figures(lwr_bags, undamped, tmp_path):
    out = tmp_path / 'out'
    done = run_cli(lwr_bags / 'undamped', '--out', out)
    assert done.returncode == 0, done.stderr
    assert 'Traceback' not in done.stderr
    assert ' 2 ' in done.stdout and 'inertia' in done.stdout
    results = json.loads((out / 'results.json').read_text())
    assert results['delays'] == undamped['delays']
    assert set(results['figures']) == {'fig8', 'fig9_d2', 'fig10', 'energy'}   # b = 0: active
    for name in results['figures'].values():
        assert (out / name).stat().st_size > 10_000
    report = (out / 'report.md').read_text()
    assert '| total delay d |' in report and '![' in report
    assert all(f'({name})' in report for name in results['figures'].values())


def test_cli_json_and_threshold(lwr_bags):
    done = run_cli(lwr_bags / 'undamped', '--json', '--threshold', '0.05')
    assert done.returncode == 0, done.stderr
    results = json.loads(done.stdout)
    assert results['threshold'] == 0.05
    assert results['delays'][0]['Cstar_opt'] < 17


def test_cli_missing_bag_is_one_line_and_fails(tmp_path):
    done = run_cli(tmp_path / 'nowhere')
    assert done.returncode != 0
    assert done.stderr.count('\n') == 1 and 'no such bag' in done.stderr
    assert 'Traceback' not in done.stderr


def test_cli_truncated_bag_warns_and_analyzes_the_complete_trials(lwr_bags, tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(lwr_bags / 'undamped', bag)
    mcap = bag / 'undamped.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) * 3 // 4])  # past the first 1 MiB chunk
    done = run_cli(bag, '--json')
    assert done.returncode == 0, done.stderr
    (warning,) = [line for line in done.stderr.splitlines() if 'warning' in line]
    results = json.loads(done.stdout)
    assert 'truncated' in warning and f'analyzed the {results["trials_analyzed"]}' in warning
    assert 0 < results['trials_analyzed'] < 50


def test_nothing_to_analyze_raises(tmp_path):
    write_bag(tmp_path / 'bag', LWR, Protocol(mode='grid', stiffnesses=(2000.0,),
                                              dampings=(10.0,)))
    mcap = tmp_path / 'bag' / 'bag.mcap'
    mcap.write_bytes(mcap.read_bytes()[:2000])
    with pytest.raises(BagError, match='no joint_states or trials topic|no complete trial'):
        analyze_bag(tmp_path / 'bag')
    with pytest.raises(ValueError, match='threshold'):
        analyze_bag(tmp_path / 'bag', threshold=1.5)
