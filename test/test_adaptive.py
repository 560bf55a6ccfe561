"""The adaptive schedule: on the in-process lockstep loop, and against a mis-estimated plant.

On the exact mock the probes give the plant back (delay 2, inertia 0.19), so the first
searched trial of every delay is at the centre of the theory's optimal island; with the
inertia estimate 10 % off, or a damping the probes did not see, the calibration on the
measured ``C*`` must find it anyway.
"""


from haptic_settle.experiment.adaptive import AdaptiveSchedule, dry_run, SearchSettings
from haptic_settle.experiment.runner import Runner, TrialSettings
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.optimum import discrete_optimum
import pytest
from sim_loop import INERTIA, PERIOD, SimLoop

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

PARK = (300.0, 15.0)


def run_adaptive(added, damping=0.0, **settings):
    schedule = AdaptiveSchedule(added, PARK, PERIOD, 0.02, SearchSettings(**settings))
    runner = Runner(schedule, TrialSettings(period=PERIOD, intrinsic_delay_ticks=2,
                                            trial_ticks=20000), lambda d: PARK)
    loop = SimLoop(runner, damping=damping)
    return schedule, loop.run(), loop.reports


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
    measurements = list(schedule.measurements.values())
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
    ({'min_step': 0.1}, 'min_step')])
def test_bad_settings_are_refused(settings, match):
    with pytest.raises(ValueError, match=match):
        AdaptiveSchedule([0], PARK, PERIOD, 0.02, SearchSettings(**settings))
