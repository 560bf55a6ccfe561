"""``haptic-settle demo``: loop, experiment and analysis end to end (a small sweep)."""

import io
import json
from pathlib import Path
import subprocess
import sys

from haptic_settle.bag.writer import read_trials
from haptic_settle.cli import demo
from haptic_settle.cli.demo import LOG_PROGRESS_S, progress_bar, progress_writer
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.stability import is_stable
import pytest
from ros_harness import DomainLease

MOCK_DELAY_TICKS = 2      # config/mock.yaml: joint_driver intrinsic_delay_ticks
MOCK_INERTIA = 0.19       # config/mock.yaml: joint_driver inertia, kg m^2
PERIOD = 1e-3


def test_progress_bar():
    assert progress_bar(5, 10, 10.0, width=10) == (
        '[#####.....] trial 5 of ~10, 10 s elapsed, ~10 s left')
    assert progress_bar(0, 0, 0.0, width=4) == '[....] trial 0 of ~1, 0 s elapsed, ~? left'
    assert progress_bar(1, 2, 5.0, width=2, waiting='waiting 12 s for trial 1, attempt 1: '
                        'rest at the setpoint (900 of 20000 samples)') == (
        '[#.] trial 1 of ~2, 5 s elapsed, ~5 s left; waiting 12 s for trial 1, attempt 1: '
        'rest at the setpoint (900 of 20000 samples)')


class _Stream(io.StringIO):

    def __init__(self, terminal):
        super().__init__()
        self.terminal = terminal

    def isatty(self):
        return self.terminal


@pytest.mark.parametrize('terminal', [True, False])
def test_progress_redraws_on_a_terminal_and_writes_lines_every_few_seconds_elsewhere(terminal):
    now = [0.0]
    stream = _Stream(terminal)
    show = progress_writer(stream, clock=lambda: now[0])
    for step in range(12):           # a call every second for 12 s
        now[0] = float(step)
        show(step, 12)
    text = stream.getvalue()
    if terminal:
        assert text.count('\r') == 12 and '\n' not in text
    else:
        lines = text.splitlines()
        assert '\r' not in text and len(lines) == 1 + int(11 // LOG_PROGRESS_S)
        assert lines[0].startswith('[') and 'trial 0 of ~12' in lines[0]


def test_the_summary_names_the_models_and_says_what_the_identified_plant_predicts(tmp_path):
    theory = [{'total_delay_ticks': 2, 'K_max': 7204.66, 'B_max': 49.651, 'K_opt': 3018.75,
               'B_opt': 33.266, 'Cstar_opt': 14.0},
              {'total_delay_ticks': 9, 'error': 'no settling gains found for delay 9'}]
    found = {'chosen': 'flexible', 'predictions': {
        'trials': [{}] * 30, 'verdicts_matching': 29, 'Cstar_exact': 24, 'settled_trials': 25,
        'theory': theory}}
    model = {'judged_trials': 17, 'verdicts_matching': 17, 'stable_trials': 17,
             'grid_Cstar_opt': 14.0, 'Cstar_opt': 14.0}
    delay = {'total_delay_ticks': 2, 'trials': 17, 'stable_trials': 17, 'Cstar_opt': 14.0,
             'K_opt': 3018.75, 'B_opt': 33.2661, 'models': [
                 {**model, 'model': 'flexible', 'source': 'identified', 'matching_trials': 17},
                 {**model, 'model': 'rigid', 'source': 'estimated', 'matching_trials': 0,
                  'grid_Cstar_opt': 17.0, 'Cstar_opt': 15.0}]}
    report = {'added_delay_ticks': 0, 'trials': 17, 'measured': {'Cstar': 14},
              'predicted': {'total_delay_ticks': 2, 'Cstar': 14.0, 'model': 'flexible'}}
    stream = io.StringIO()
    demo._summary({'protocol': {'identification': found, 'delays': [delay],
                                'adaptive': [report]}}, tmp_path, 10.0, stream)
    text = stream.getvalue()
    assert ('  protocol, d = 2: 17 trials, 17 stable; identified flexible model: 17 of 17 '
            'verdicts, 17 of 17 C*, best 14 over these gains, 14 over all; estimated rigid '
            'model: 17 of 17 verdicts, 0 of 17 C*, best 17 over these gains, 15 over all; '
            'measured best C* = 14 at K = 3018.75, B = 33.2661') in text
    assert ('  protocol, identified flexible model (selected: lowest BIC): predicts 29 of 30 '
            'verdicts and the C* of 24 of 25 settled trials; d = 2: C*_opt 14 at K = 3019, '
            'B = 33.3 (K_max 7205, B_max 49.7); d = 9: no settling gains found for delay 9') \
        in text
    assert "(Fig. 10): d, measured C*_opt / predicted C*_opt (the search's model, trials): " \
        '2: 14 / 14 (identified flexible, 17)' in text


def test_a_run_stopped_before_its_first_trial_passes_its_exit_code_on(tmp_path, monkeypatch):
    # The experiment stopped in its first trial (exit 3, its reason): the bag holds no trial,
    # so the demo analyzes nothing and passes the experiment's exit code and reason on,
    # instead of failing as a bad bag (exit 2).
    why = 'trial 0: incomplete: 9 wall commands of the 95 ticks missing (no clean attempt in 4)'

    def stopped_run(*args):
        return {'exit_code': 3, 'stopped': why, 'unjudged': []}

    def no_analysis(*args, **kwargs):
        raise AssertionError('a bag without trials analyzed')

    class Running:

        def poll(self):
            return None

    monkeypatch.setattr(demo, 'run_experiment', stopped_run)
    monkeypatch.setattr('haptic_settle.analysis.analyze_bag', no_analysis)
    stream = io.StringIO()
    run = demo._one_run('protocol', {}, tmp_path / 'protocol', 0, stream, {}, [], Running())
    results = demo._analysis('protocol', tmp_path / 'protocol', run, stream,
                             identify_plant=False)
    assert demo.exit_code({'protocol': results}) == 3
    demo._summary({'protocol': results}, tmp_path, 1.0, stream)
    text = stream.getvalue()
    assert 'demo: protocol: 0 trials () in 0 s; nothing to analyze' in text
    assert f'did not run cleanly (exit code 3): {why}' in text
    assert 'protocol: not analyzed (no trial recorded; exit code 3)' in text


@pytest.mark.ros
def test_demo_runs_the_experiment_and_the_analysis(tmp_path):
    lease = DomainLease()
    try:
        done = subprocess.run(
            [str(Path(sys.executable).parent / 'haptic-settle'), 'demo', '--out',
             str(tmp_path / 'out'), '--dampings', '30', '--delays', '0,2', '--K-step', '2500',
             '--domain-id', str(lease.domain_id)],
            capture_output=True, text=True, timeout=300)
    finally:
        lease.release()
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / 'out' / 'protocol'
    _, trials = read_trials(out / 'bag')
    assert len(trials) >= 4 and {t['verdict'] for t in trials} == {'settled', 'unstable'}
    assert 'trial' in done.stderr and 'of ~' in done.stderr            # the progress bar
    results = json.loads((out / 'analysis' / 'results.json').read_text())
    assert sum(d['trials'] for d in results['delays']) == len(trials)
    # The plant estimated from the bag is the mock's (config/mock.yaml): intrinsic delay
    # 2 ticks, I = 0.19 kg m^2; each added delay adds to it, trial by trial.
    plant = results['plant']
    assert plant['delay_ticks'] == MOCK_DELAY_TICKS, plant
    assert plant['inertia'] == pytest.approx(MOCK_INERTIA, rel=0.02), plant
    assert [(d['added_delay_ticks'], d['total_delay_ticks']) for d in results['delays']] == [
        (added, MOCK_DELAY_TICKS + added) for added in (0, 2)]
    assert {t['added_delay_ticks'] for t in trials} == {0, 2}
    for trial in results['trials']:
        delay = MOCK_DELAY_TICKS + trial['added_delay_ticks']
        assert trial['delay_stamps'] == delay, trial
        # Unstable gains diverge from the rest residual between the gain change and the
        # step (longer on a loaded machine): such an onset is not told, never told wrong.
        assert trial['delay_onset'] == delay or (trial['delay_onset'] is None
                                                 and trial['verdict'] == 'unstable'), trial
    summary = done.stderr[done.stderr.index('demo: done in '):]
    assert f'protocol: {out / "analysis" / "report.md"}, results.json' in summary
    for delay in results['delays']:           # one line per delay, every settled C* exact
        assert delay['matching_trials'] == delay['stable_trials'] > 0, delay
        (model,) = delay['models']            # no identification: the estimated rigid model
        assert (model['model'], model['source'], model['selected']) == (
            'rigid', 'estimated', True)
        stable = delay['stable_trials']
        assert (f'protocol, d = {delay["total_delay_ticks"]}: {delay["trials"]} trials, '
                f'{stable} stable; estimated rigid model: {delay["trials"]} of '
                f'{delay["trials"]} verdicts, {stable} of {stable} C*') in summary
    assert (out / 'analysis' / 'report.md').is_file()
    assert 'Traceback' not in done.stderr


@pytest.mark.ros
def test_demo_adaptive_finds_the_optimum_and_reports_it(tmp_path):
    lease = DomainLease()
    try:
        done = subprocess.run(
            [str(Path(sys.executable).parent / 'haptic-settle'), 'demo', '--adaptive',
             '--delays', '1', '--out', str(tmp_path / 'out'), '--domain-id',
             str(lease.domain_id)], capture_output=True, text=True, timeout=300)
    finally:
        lease.release()
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / 'out' / 'adaptive' / 'analysis'
    results = json.loads((out / 'results.json').read_text())
    (report,) = results['adaptive']
    assert report['measured']['Cstar'] == report['predicted']['Cstar'] == 20, (   # d = 3
        report, done.stderr[-3000:])
    assert ("adaptive (Fig. 10): d, measured C*_opt / predicted C*_opt (the search's model, "
            'trials): 3: 20 / 20 (estimated rigid, ') in done.stderr, done.stderr[-3000:]
    assert '## Adaptive search' in (out / 'report.md').read_text()
    assert 'Traceback' not in done.stderr


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.timeout(900)
def test_the_demo_under_four_busy_processes_gives_the_theorys_outcomes(tmp_path):
    # The command that stalled at its fifth trial under four busy processes (K = 1000,
    # B = 25 refused as "not on the parking law" at every attempt and recorded as the
    # column's safety_stop): the recorder's two topics skewed by 10 to 40 s behind an
    # unpaced lockstep loop.  Now every trial is the theory's and the run ends with exit 0.
    # K in steps of 1000 (not 400): half the trials, K = 1000 at B = 25 the first of them.
    # The load lasts until the experiment is done: the analysis after it is not the point.
    lease = DomainLease()
    busy = [subprocess.Popen([sys.executable, '-c', 'import time\nend = time.monotonic() + '
                              '800\nwhile time.monotonic() < end:\n    pass\n'])
            for _ in range(4)]
    loaded = demo = None
    try:
        demo = subprocess.Popen(
            [str(Path(sys.executable).parent / 'haptic-settle'), 'demo', '--out',
             str(tmp_path / 'out'), '--dampings', '25,35', '--delays', '0', '--K-step', '1000',
             '--domain-id', str(lease.domain_id)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines = []
        for line in demo.stderr:               # bounded by the test's timeout
            lines.append(line)
            if loaded is None and 'demo: protocol: analyzing' in line:
                loaded = all(process.poll() is None for process in busy)
                for process in busy:
                    process.kill()
        done = subprocess.CompletedProcess(demo.args, demo.wait(60), None, ''.join(lines))
        assert loaded, done.stderr[-3000:]      # loaded throughout the experiment
    finally:
        if demo is not None and demo.poll() is None:
            demo.kill()
            demo.wait()
        for process in busy:
            process.kill()
            process.wait()
        lease.release()
    assert done.returncode == 0, done.stderr[-3000:]
    _, records = read_trials(tmp_path / 'out' / 'protocol' / 'bag')
    finals = [r for r in records if not r.get('repeated')]
    assert len(finals) >= 20 and {r['verdict'] for r in finals} == {'settled', 'unstable'}
    assert (finals[0]['K'], finals[0]['B']) == (1000.0, 25.0)
    for record in finals:
        alpha = record['K'] * PERIOD ** 2 / MOCK_INERTIA
        beta = record['B'] * PERIOD / MOCK_INERTIA
        cost = float(settling_costs(alpha, beta, MOCK_DELAY_TICKS, discrete=True))
        if record['verdict'] == 'settled':
            assert record['Cstar'] == cost, record
        else:   # unstable, or too slow for the trial window: 3000 samples, with the band
            # held for a quarter of the settling time (hold_fraction)
            assert not is_stable(alpha, beta, MOCK_DELAY_TICKS) or (
                'not settled' in record['reason'] and 1.25 * cost > 3000 - 50), record


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_the_flexible_demo_compares_with_the_identified_model_and_labels_the_rigid_one(
        tmp_path):
    """The flexible joint's demo: every trial matches the identified flexible model.

    Its headline names the model the identification selected (the issue was "0 with the
    theory's C*" for the rigid model of the estimated inertia); the rigid comparison is
    beside it, labelled as the estimated rigid model.
    """
    lease = DomainLease()
    config = Path(__file__).resolve().parents[1] / 'config' / 'lwr_joint5_flexible.yaml'
    try:
        done = subprocess.run(
            [str(Path(sys.executable).parent / 'haptic-settle'), 'demo', '--adaptive',
             '--config', str(config), '--delays', '0,3', '--out', str(tmp_path / 'out'),
             '--domain-id', str(lease.domain_id)], capture_output=True, text=True, timeout=1100)
    finally:
        lease.release()
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / 'out' / 'adaptive' / 'analysis'
    results = json.loads((out / 'results.json').read_text())
    assert results['selected_model'] == {'model': 'flexible', 'source': 'identified'}
    summary = done.stderr[done.stderr.index('demo: done in '):]
    total = 0
    for delay in results['delays']:
        identified, rigid = delay['models']
        assert (identified['model'], identified['source']) == ('flexible', 'identified')
        assert (rigid['model'], rigid['source']) == ('rigid', 'estimated')
        trials = delay['trials']
        assert identified['verdicts_matching'] == identified['judged_trials'] == trials
        assert identified['matching_trials'] == delay['stable_trials'] == trials
        total += trials
        d = delay['total_delay_ticks']
        assert (f'adaptive, d = {d}: {trials} trials, {trials} stable; identified flexible '
                f'model: {trials} of {trials} verdicts, {trials} of {trials} C*') in summary
        assert (f'; estimated rigid model: {rigid["verdicts_matching"]} of {trials} verdicts, '
                f'{rigid["matching_trials"]} of {trials} C*') in summary
    assert total == len(results['trials']) >= 20
    assert (f'adaptive, identified flexible model (selected: lowest BIC): predicts {total} of '
            f'{total} verdicts and the C* of {total} of {total} settled trials') in summary
    assert "with the theory's C*" not in summary
    report = (out / 'report.md').read_text()
    assert 'uses the **identified flexible** model' in report
    assert '| 2 | identified flexible (selected) |' in report
    assert '| 2 | estimated rigid |' in report
    assert 'Traceback' not in done.stderr
