"""The adaptive schedule: on the in-process lockstep loop, and against a mis-estimated plant.

On the exact mock the probes give the plant back (delay 2, inertia 0.19), so the first
searched trial of every delay is at the centre of the theory's optimal island; with the
inertia estimate 10 % off, or a damping the probes did not see, the calibration on the
measured ``C*`` must find it anyway.
"""

import threading
import time

from haptic_settle.experiment.adaptive import AdaptiveSchedule, dry_run, SearchSettings
from haptic_settle.experiment.resume import open_bag
from haptic_settle.experiment.runner import Runner, TrialSettings
from haptic_settle.experiment.session import Session
from haptic_settle.experiment.worker import in_worker_thread
from haptic_settle.theory import general
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.optimum import discrete_optimum
from haptic_settle.theory.plants import FlexiblePlant, plant_from_parameters
import pytest
from sim_loop import INERTIA, PERIOD, SimLoop

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

PARK = (300.0, 15.0)


#: config/lwr_joint5_flexible.yaml: low-frequency inertia 0.19, optimum 20 % off the rigid one's.
FLEXIBLE = FlexiblePlant(motor_inertia=0.114, link_inertia=0.152, joint_stiffness=12000.0,
                         joint_damping=4.0, torque_gain=2.0, torque_damping=0.002,
                         torque_rate=3000.0)


def adaptive_runner(added, **settings):
    schedule = AdaptiveSchedule(added, PARK, PERIOD, 0.02, SearchSettings(**settings))
    return Runner(schedule, TrialSettings(period=PERIOD, intrinsic_delay_ticks=2,
                                          trial_ticks=20000), lambda d: PARK)


def run_adaptive(added, damping=0.0, plant=None, **settings):
    runner = adaptive_runner(added, **settings)
    loop = SimLoop(runner, damping=damping, plant=plant)
    return runner.schedule, loop.run(), loop.reports


@pytest.mark.parametrize('damping', [0.0, 3.8])
def test_adaptive_finds_the_discrete_optimum_at_two_delays(damping):
    schedule, results, reports = run_adaptive([0, 3], damping)
    delta = damping * PERIOD / INERTIA
    assert schedule.plant.delay_ticks == 2
    assert schedule.plant.inertia == pytest.approx(INERTIA, rel=1e-9)
    assert schedule.plant.damping == pytest.approx(damping, abs=1e-9)
    assert [r['added_delay_ticks'] for r in reports] == [0, 3]
    assert all(r.verdict == 'settled' for r in results)     # never a safety stop
    for result in results:                                  # every C* is the theory's
        alpha, beta = result.K * PERIOD ** 2 / INERTIA, result.B * PERIOD / INERTIA
        d = 2 + result.added_delay_ticks
        assert result.Cstar == settling_costs(alpha, beta, d, delta=delta, discrete=True)
    for report in reports:
        d = 2 + report['added_delay_ticks']
        best = discrete_optimum(d, delta=delta).discrete_cost
        assert report['measured']['Cstar'] == report['predicted']['Cstar'] == best
        assert report['found_predicted'] and report['trials'] <= 60
        assert report['stopped'] == 'no better C* in 12 trials'
        assert results[report['measured']['trial']].Cstar == best
    assert sum(r['trials'] for r in reports) == len(results)


@pytest.mark.parametrize('error', [-0.1, 0.1])
def test_a_mis_estimated_inertia_is_calibrated_on_the_measured_costs(error):
    schedule = AdaptiveSchedule([0, 4], PARK, PERIOD, 0.02)
    dry_run(schedule, INERTIA, 2, estimate=(INERTIA * (1.0 + error), 0.0))
    for report in schedule.reports:
        d = 2 + report['added_delay_ticks']
        assert report['measured']['Cstar'] == discrete_optimum(d).discrete_cost
        assert report['trials'] <= 60
    # The first delay learned the scale: the second starts on the island.
    second = schedule.reports[1]
    assert second['trials'] == 13 and second['measured']['trial'] == \
        schedule.done - second['trials']


def test_an_unmodelled_damping_is_calibrated_too():
    # The probes say b = 0 and I 20 % high; the plant has delta = 0.013 (b = 2.5 Nms/rad),
    # off the hypotheses' first damping grid.
    schedule = AdaptiveSchedule([1, 5], PARK, PERIOD, 0.02)
    dry_run(schedule, INERTIA, 2, damping=0.013 * INERTIA / PERIOD,
            estimate=(INERTIA * 1.2, 0.0))
    for report in schedule.reports:
        d = 2 + report['added_delay_ticks']
        assert report['predicted']['Cstar'] > discrete_optimum(d, delta=0.013).discrete_cost
        assert report['measured']['Cstar'] == discrete_optimum(d, delta=0.013).discrete_cost
        assert report['trials'] <= 60


def test_replay_with_the_measurements_continues_where_the_run_stopped():
    schedule, results, _ = run_adaptive([0, 1])
    records = [r.record() for r in results]
    measurements = [(m, None) for m in schedule.measurements.values()]  # rigid: no response
    resumed = AdaptiveSchedule([0, 1], PARK, PERIOD, 0.02)
    assert resumed.replay(records[:20], measurements) == 20
    assert resumed.waiting and resumed.ready   # the runner parks, then resumes
    resumed.resume()
    spec = resumed.next_trial()
    assert (spec.trial, spec.K, spec.B, spec.added_delay_ticks) == tuple(
        records[20][k] for k in ('trial', 'K', 'B', 'added_delay_ticks'))
    assert resumed.pop_events() == []          # the replayed reports are not repeated


def test_no_settled_probe_is_reported_and_ends_the_schedule():
    schedule = AdaptiveSchedule([0], PARK, PERIOD, 0.02)
    for _ in range(3):
        assert schedule.next_trial() is not None
        schedule.record('unstable')
    assert schedule.next_trial() is None and schedule.waiting and schedule.ready
    schedule.resume()
    assert schedule.next_trial() is None and not schedule.waiting
    (report,) = schedule.pop_events()
    assert 'no probing trial settled' in report['stopped']


@pytest.mark.parametrize(('settings', 'match'), [
    ({'probes': 0}, 'adaptive_probes'), ({'safety_margin': 1.0}, 'safety_margin'),
    ({'patience': 0}, 'patience'), ({'max_trials_per_delay': 3}, 'max_trials_per_delay'),
    ({'search_min_step': 0.1}, 'search_min_step')])
def test_bad_settings_are_refused(settings, match):
    with pytest.raises(ValueError, match=match):
        AdaptiveSchedule([0], PARK, PERIOD, 0.02, SearchSettings(**settings))


def test_on_a_flexible_joint_the_identified_plant_predicts_and_the_search_finds_its_optimum():
    # The rigid theory's optimum at d = 2 (C* 15 at K 3748, B 39.1) is 20 % off the plant's
    # (C* 14 at K 3019, B 33.3); a search from it found C* 50 before the probes' step
    # responses identified the plant.
    schedule, results, reports = run_adaptive([0, 3], plant=FLEXIBLE)
    found = reports[0]['identified']
    assert found['chosen'] == 'flexible'
    identified = plant_from_parameters(found['plant'])
    for name in ('link_inertia', 'motor_inertia', 'joint_stiffness', 'joint_damping'):
        assert getattr(identified, name) == pytest.approx(getattr(FLEXIBLE, name), rel=1e-3)
    assert all(r.verdict == 'settled' for r in results)      # never a safety stop
    for report in reports:
        loop = general.delayed_loop(FLEXIBLE, 2 + report['added_delay_ticks'], PERIOD)
        best = general.loop_optimum(loop).discrete_cost
        assert report['predicted']['model'] == 'flexible'
        assert report['measured']['Cstar'] == report['predicted']['Cstar'] == best
        assert report['trials'] <= 60
        measured = results[report['measured']['trial']]
        assert general.discrete_cost(loop, measured.K, measured.B) == best    # the plant's
    assert [report['measured']['Cstar'] for report in reports] == [14, 30]


def test_a_rigid_joint_is_identified_rigid_and_predicted_as_before():
    _, _, reports = run_adaptive([0], plant=None, patience=1)
    assert reports[0]['identified']['chosen'] == 'rigid'
    assert reports[0]['predicted']['model'] == 'rigid'
    assert reports[0]['predicted']['radius'] > 0.0


def test_a_resumed_flexible_run_replays_its_identification_from_the_bag(tmp_path):
    config = {'mode': 'adaptive'}

    def run(resume, trials=None):
        runner = adaptive_runner([0, 1])
        opened = open_bag(tmp_path / 'bag', resume, runner, '/experiment', config)
        session = Session(runner, opened, print, print)
        loop = SimLoop(runner, session=session, plant=FLEXIBLE)
        loop.run(trials=trials)
        session.close()
        return runner, loop

    run(False, trials=6)                     # the probes and 3 trials of the search
    runner, loop = run(True)
    uninterrupted = run_adaptive([0, 1], plant=FLEXIBLE)[2]
    assert [r['measured'] for r in loop.reports] == [r['measured'] for r in uninterrupted]
    assert runner.schedule.identification.chosen == 'flexible'


def test_the_schedule_computes_in_a_worker_while_the_runner_takes_states():
    """With ``compute`` the states keep coming while the schedule computes; same trials."""
    busy = threading.Event()
    states_while_busy = []

    def slow_worker(function):
        def work():
            busy.set()
            time.sleep(0.05)          # the loop must tick meanwhile
            try:
                return function()
            finally:
                busy.clear()
        return in_worker_thread(work)

    def reference():
        runner = adaptive_runner([0, 3])
        return SimLoop(runner).run(), runner.schedule.reports

    runner = adaptive_runner([0, 3])
    runner._compute = slow_worker
    schedule = runner.schedule
    for name in ('observe', 'declare'):           # never while it computes
        method = getattr(schedule, name)

        def guarded(*args, method=method, name=name):
            assert not busy.is_set(), f'{name} while computing'
            return method(*args)
        setattr(schedule, name, guarded)
    on_state = runner.on_state

    def counting(*args):
        if busy.is_set():                          # paced like a 1 kHz loop meanwhile
            states_while_busy.append(args[0])
            time.sleep(PERIOD)
        return on_state(*args)
    runner.on_state = counting
    results = SimLoop(runner).run()
    expected, expected_reports = reference()
    assert [(r.K, r.B, r.verdict, r.Cstar) for r in results] == \
        [(r.K, r.B, r.verdict, r.Cstar) for r in expected]
    assert [r['measured'] for r in schedule.reports] == \
        [r['measured'] for r in expected_reports]
    assert len(states_while_busy) > 100            # the loop was not held up


def test_an_error_of_the_computation_reaches_the_caller():
    runner = adaptive_runner([0])

    def failing(function):
        return in_worker_thread(lambda: 1 / 0)
    runner._compute = failing
    with pytest.raises(ZeroDivisionError):
        SimLoop(runner).run(max_ticks=200_000)


def test_an_unjudged_search_trial_is_no_evidence_and_its_pair_is_tried_again():
    schedule = AdaptiveSchedule([0], PARK, PERIOD, 0.02)
    record = schedule.record
    probes = schedule.settings.probes

    def record_first_search_trial_unjudged(verdict, cost=None):
        if schedule.done == probes:                 # the first trial of the search
            return record('disturbed')
        return record(verdict, cost)
    schedule.record = record_first_search_trial_unjudged
    trials = dry_run(schedule, INERTIA, 2)
    first = trials[probes]
    assert any((t.K, t.B) == (first.K, first.B) for t in trials[probes + 1:])
    report, = schedule.reports
    assert report['measured']['Cstar'] == discrete_optimum(2).discrete_cost
