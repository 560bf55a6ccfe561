"""The experiment run without ROS: verdicts, phases, parameters, the session and resuming.

The session is driven by the in-process loop (``sim_loop.SimLoop``) with CDR messages,
as the experiment node drives it, and records to a real bag.
"""

import json
import math
import re

from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
from haptic_settle.bag.writer import read_trials
from haptic_settle.experiment.actions import DELAY, Excite, WALL
from haptic_settle.experiment.adaptive import AdaptiveSchedule, SearchSettings
from haptic_settle.experiment.parameters import (
    defaults,
    make_runner,
    PARAMETERS,
    parking,
    search_settings,
    trial_settings,
)
from haptic_settle.experiment.parking import park_gains
from haptic_settle.experiment.progress import adaptive_line, trial_line
from haptic_settle.experiment.resume import open_bag
from haptic_settle.experiment.runner import (
    ARMED_WINDOWS,
    Event,
    EXTRA_LAG_TICKS,
    Phase,
    Runner,
    TRANSITIONS,
    TrialSettings,
)
from haptic_settle.experiment.schedules import GridSchedule, StaircaseSchedule
from haptic_settle.experiment.session import Session, WAIT_NOTICE_S
from haptic_settle.records.choices import Mode
from haptic_settle.records.verdict import Verdict
import pytest
from rosbags.highlevel import AnyReader
from sim_loop import INERTIA, PERIOD, SimLoop
import yaml


def test_verdicts_serialize_as_their_strings_and_say_what_they_mean():
    assert json.dumps({'verdict': Verdict.SAFETY_STOP}) == '{"verdict": "safety_stop"}'
    assert f'{Verdict.SETTLED}' == 'settled' and Verdict('refused') is Verdict.REFUSED
    assert [v for v in Verdict if v.stable] == [Verdict.SETTLED, Verdict.STUCK]
    assert [v for v in Verdict if not v.is_evidence] == [Verdict.REFUSED, Verdict.DISTURBED,
                                                         Verdict.INCOMPLETE]
    assert {'settled': 1}[Verdict.SETTLED] == 1          # counts keyed either way
    with pytest.raises(ValueError, match="unknown verdict 'settle'"):
        Verdict.parse('settle')


def test_a_trial_goes_through_the_phases_of_the_table():
    settings = TrialSettings(intrinsic_delay_ticks=2, rest_ticks=5)
    runner = Runner(StaircaseSchedule([1], [20.0], 2000.0), settings,
                    lambda d: park_gains(INERTIA, PERIOD, d))
    actions = runner.start()
    assert [a.node for a in actions] == [DELAY, WALL] and runner.trial.phase is Phase.PREPARE
    for action in actions:
        runner.on_parameters(action, True)
    assert runner.trial.phase is TRANSITIONS[(Phase.PREPARE, Event.CONFIRMED)] is Phase.REST
    setpoint = runner.trial.setpoint
    assert setpoint == pytest.approx(-15.0 / 2000.0)
    armed = []
    for tick in range(20):                               # at rest at the setpoint
        armed += runner.on_state(tick * 1_000_000, setpoint, 0.0)
    assert runner.trial.phase is Phase.ARM
    assert [(a.node, a.values) for a in armed] == [(WALL, {'stiffness': 2000.0,
                                                           'damping': 20.0})]
    assert runner.on_parameters(armed[0], True) == []
    assert runner.trial.phase is TRANSITIONS[(Phase.ARM, Event.CONFIRMED)] is Phase.ARMED
    waited = [runner.on_state(tick * 1_000_000, setpoint, 0.0) for tick in range(20, 60)]
    assert waited.index([Excite(15.0)]) == ARMED_WINDOWS * (3 + EXTRA_LAG_TICKS + 2) - 1
    assert runner.trial.phase is Phase.STEP and Phase.STEP.excited
    assert not any(phase.excited for phase in (Phase.PREPARE, Phase.REST, Phase.ARM,
                                               Phase.ARMED))


def test_parameters_defaults_make_the_papers_protocol():
    names = [spec.name for spec in PARAMETERS]
    assert len(names) == len(set(names)) == 42
    for spec in PARAMETERS:
        if spec.low is not None:
            assert spec.low <= spec.default <= spec.high, spec
    runner = make_runner(defaults())
    schedule = runner.schedule
    assert isinstance(schedule, StaircaseSchedule) and schedule.step == 200.0
    assert schedule.dampings == [float(b) for b in range(41)] and schedule.delays == [0]
    assert runner.settings.tau0 == 15.0 and runner.settings.intrinsic_delay_ticks == 2


def test_parameters_make_each_mode_and_refuse_an_unknown_one():
    config = {**defaults(), 'mode': 'grid', 'grid_K_list': [500.0, 1000.0],
              'grid_B_list': [5.0], 'intrinsic_delay_ticks': -1}
    runner = make_runner(config)
    assert isinstance(runner.schedule, GridSchedule) and runner.schedule.estimated_total() == 2
    assert runner.settings.intrinsic_delay_ticks is None
    config = {**defaults(), 'mode': 'adaptive', 'park_stiffness': 300.0, 'park_damping': 15.0}
    schedule = make_runner(config).schedule
    assert isinstance(schedule, AdaptiveSchedule) and schedule.probe_gains == (300.0, 15.0)
    with pytest.raises(ValueError, match=re.escape(f'mode must be one of {Mode.values()}, got')):
        make_runner({**defaults(), 'mode': 'staircase'})
    with pytest.raises(ValueError, match='K_max'):
        make_runner({**defaults(), 'K_max': 100.0})


def test_the_settings_take_their_defaults_and_values_from_the_parameter_table():
    assert search_settings(defaults()) == SearchSettings()
    assert trial_settings(defaults()) == TrialSettings(intrinsic_delay_ticks=2)
    config = {**defaults(), 'mode': 'adaptive', 'adaptive_probes': 2, 'patience': 5,
              'search_step': 0.02}
    search = make_runner(config).schedule.settings
    assert (search.probes, search.patience, search.search_step) == (2, 5, 0.02)


def test_parking_gains_fixed_or_from_the_model():
    assert parking({**defaults(), 'park_stiffness': 300.0, 'park_damping': 15.0})(5) == (
        300.0, 15.0)
    model = parking({**defaults(), 'park_stiffness': 300.0})       # damping 0: the model
    assert model(3) == park_gains(INERTIA, PERIOD, 3)


def test_log_lines_of_a_trial_and_of_a_report():
    record = {'trial': 4, 'K': 2000.0, 'B': 20.0, 'added_delay_ticks': 1,
              'verdict': Verdict.UNSTABLE, 'Cstar': None, 'reason': 'diverged'}
    assert trial_line(record, 'P') == 'trial 4: K=2000 B=20 d+=1: unstable (diverged); P'
    line = trial_line({**record, 'verdict': Verdict.SETTLED, 'Cstar': 31, 'reason': ''}, 'P')
    assert line == 'trial 4: K=2000 B=20 d+=1: settled, C* = 31; P'
    event = {'added_delay_ticks': 3, 'trials': 17, 'stopped': 'patience',
             'predicted': {'Cstar': 30.0, 'K': 1234.5, 'B': 20.25}, 'measured': None}
    assert adaptive_line(event) == ('adaptive, added delay 3: predicted C* = 30.0 at K=1234.5 '
                                    'B=20.25; measured C* = None at K=nan B=nan; 17 trials '
                                    '(patience)')


CONFIG = {**defaults(), 'damping_list': [20.0, 30.0], 'K_coarse_step': 2000.0,
          'trial_ticks': 20000}


def run_session(path, resume=False, trials=None, start_tick=0):
    """Run (or resume) the experiment of CONFIG recorded to ``path``; return what it logged."""
    logged = []
    runner = make_runner(CONFIG)
    opened = open_bag(path, resume, runner, '/experiment', CONFIG)
    session = Session(runner, opened, logged.append, lambda line: logged.append('W ' + line))
    SimLoop(runner, session=session, start_tick=start_tick).run(trials=trials)
    finished = session.finish(False, str(path))
    session.close()
    return opened, logged, finished


def columns(trials):
    return [(t['trial'], t['K'], t['B'], t['verdict'], t['Cstar']) for t in trials]


def test_session_records_every_trial_and_resume_continues_without_repeating(tmp_path):
    whole = tmp_path / 'whole'
    _, logged, finished = run_session(whole)
    config, trials = read_trials(whole)
    assert finished and logged[-1].startswith('experiment done: trial ')
    assert config['event'] == 'config' and config['damping_list'] == [20.0, 30.0]
    assert len(trials) >= 6 and {t['verdict'] for t in trials} == {'settled', 'unstable'}
    assert all(t['missing_samples'] == 0 for t in trials)
    assert sum(line.startswith('trial ') for line in logged) == len(trials)

    cut = tmp_path / 'cut'
    _, _, finished = run_session(cut, trials=3)          # interrupted after 3 trials
    _, kept = read_trials(cut)
    assert not finished and columns(kept) == columns(trials)[:3]
    # Resumed with the loop clock restarted at 0: it waits until the clock passes the bag.
    opened, logged, finished = run_session(cut, resume=True)
    assert opened.replayed == 3 and opened.after_ns == kept[-1]['end_ns']
    assert [line for line in logged if line.startswith('W ')] == [
        f'W the loop clock (0.000 s) is behind the end of the bag '
        f'({kept[-1]["end_ns"] / 1e9:.3f} s): waiting until it passes it']
    _, resumed = read_trials(cut)
    assert finished and columns(resumed) == columns(trials)
    assert resumed[:3] == kept and resumed[3]['start_ns'] > kept[-1]['end_ns']


def test_resume_refuses_a_bag_of_other_parameters(tmp_path):
    bag = tmp_path / 'bag'
    run_session(bag, trials=2)
    other = {**CONFIG, 'K_coarse_step': 1000.0}
    with pytest.raises(ValueError, match='cannot resume: the bag has trial 0 K=2000'):
        open_bag(bag, True, make_runner(other), '/experiment', other)


def test_a_new_bag_replaces_nothing_it_is_not_asked_to_resume(tmp_path):
    bag = tmp_path / 'bag'
    opened = open_bag(bag, True, make_runner(CONFIG), '/experiment', CONFIG)  # none yet
    Session(make_runner(CONFIG), opened, print, print).close()    # no state ever came
    assert opened.replayed is None and opened.after_ns == -1
    config, trials = read_trials(bag)
    assert trials == [] and config['node'] == '/experiment'
    assert not math.isnan(config['tau0'])


def test_the_bag_starts_at_its_first_state_not_at_the_loop_clocks_zero(tmp_path):
    bag = tmp_path / 'bag'
    run_session(bag, trials=1, start_tick=5000)          # the loop ran 5 s before
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    first_ns = 5000 * 1_000_000
    assert metadata['starting_time']['nanoseconds_since_epoch'] == first_ns
    _, trials = read_trials(bag)
    assert first_ns + metadata['duration']['nanoseconds'] >= trials[0]['end_ns']
    assert metadata['duration']['nanoseconds'] < trials[0]['end_ns'] - first_ns + 10**9
    with AnyReader([bag]) as reader:                      # the config event comes first
        (connection,) = [c for c in reader.connections if c.topic == '/trials']
        _, log_ns, raw = next(reader.messages(connections=[connection]))
        first = json.loads(reader.deserialize(raw, connection.msgtype).data)
    assert log_ns == first_ns and first['event'] == 'config'


def test_a_session_with_a_command_publisher_waits_for_its_first_command(tmp_path):
    logged = []
    opened = open_bag(tmp_path / 'bag', False, make_runner(CONFIG), '/experiment', CONFIG)
    session = Session(make_runner(CONFIG), opened, logged.append, logged.append)
    session.state(b'', (1_000_000, 0.0, 0.0, 0.0))
    assert session.ready(command_publishers=0)       # an unstamped loop: the states suffice
    assert not session.ready(command_publishers=1) and not session.ready(command_publishers=1)
    assert logged == ['joint_command has 1 publisher(s) and no command has arrived yet: '
                      'waiting for it before the first trial']           # said once
    session.command(b'', 1_000_000, 0.0)
    assert session.ready(command_publishers=1) and session.started is None
    session.close()


def test_a_driver_start_status_is_recorded_as_the_bags_declared_plant(tmp_path):
    plant = {'plant_model': 'flexible', 'torque_gain': 2.0, 'torque_rate': 3000.0}
    bag = tmp_path / 'bag'
    runner = make_runner(CONFIG)
    opened = open_bag(bag, False, runner, '/experiment', CONFIG)
    session = Session(runner, opened, print, print)
    start = json.dumps({'event': 'start', 'braked': False, 'session': 7, 'plant': plant})
    session.driver_status(b'', start)                   # before the first state
    session.driver_status(b'', json.dumps({'event': 'brake', 'braked': True}))
    SimLoop(runner, session=session, start_tick=3000).run(trials=1)
    restarted = json.dumps({'event': 'start', 'session': 8,
                            'plant': {**plant, 'torque_gain': 3.0}})
    session.driver_status(b'', restarted)
    session.close()
    with AnyReader([bag]) as reader:
        (connection,) = [c for c in reader.connections if c.topic == '/trials']
        events = [(log_ns, json.loads(reader.deserialize(raw, connection.msgtype).data))
                  for _, log_ns, raw in reader.messages(connections=[connection])]
    drivers = [(log_ns, e) for log_ns, e in events if e.get('event') == 'driver']
    assert [e['session'] for _, e in drivers] == [7, None, 8]     # None: SimLoop's own start
    assert drivers[0][0] == 3000 * 1_000_000            # logged at the first state's stamp
    cutter = TrialCutter()
    stream_bag(bag, cutter)
    assert cutter.declared_plant() == {**plant, 'torque_gain': 3.0}     # the latest
    _, trials = read_trials(bag)
    assert len(trials) == 1                             # no trial of its own


def test_a_session_says_what_it_waits_for_once_no_trial_came_for_a_while(tmp_path):
    logged, now = [], [0.0]
    runner = make_runner(CONFIG)
    opened = open_bag(tmp_path / 'bag', False, runner, '/experiment', CONFIG)
    session = Session(runner, opened, logged.append, logged.append, clock=lambda: now[0])
    assert session.waiting() == ''                              # not for long yet
    now[0] = WAIT_NOTICE_S + 2
    assert session.waiting() == 'waiting 12 s for the loop to start the run'
    session.state(b'', (1_000_000, 0.0, 0.0, 0.0))
    session.start()                                           # parked, confirmations due
    assert session.waiting() == ('waiting 12 s for trial 0, attempt 1: the loop to confirm '
                                 'the parking gains')
    for action in list(runner.trial.pending):
        runner.on_parameters(action, True)
    for tick in range(2, 40):                                 # parked, not at rest yet
        session.state(b'', (tick * 1_000_000, 0.01 * tick, 1.0, 0.0))
    assert session.waiting() == ('waiting 12 s for trial 0, attempt 1: rest at the setpoint '
                                 f'(38 of {CONFIG["rest_timeout_ticks"]} samples)')
    session.tell_waiting()
    session.tell_waiting()                                    # once per WAIT_NOTICE_S
    assert [line for line in logged if line.startswith('waiting')] == [
        'waiting 12 s for trial 0, attempt 1: rest at the setpoint (38 of 20000 samples); '
        'trial 0 of ~10, elapsed 0:00, about ? left (none yet)']
    session.close()
