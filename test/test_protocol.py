"""The experiment's pure logic: schedules, resume bookkeeping and the trial state machine.

The state machine is driven by an in-process copy of the loop (``sim_loop.SimLoop``), so
verdicts and C* can be checked against the theory engine quickly.
"""

import math

from haptic_settle.experiment.parking import park_gains
from haptic_settle.experiment.progress import progress_line
from haptic_settle.experiment.runner import Runner, TrialSettings
from haptic_settle.experiment.schedules import GridSchedule, StaircaseSchedule
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.stability import is_stable
import numpy as np
import pytest
from sim_loop import INERTIA, PERIOD, SimLoop


def run_schedule(schedule, stable):
    """Run a schedule against an oracle ``stable(K, B, d) -> verdict``; return the trials."""
    trials = []
    while (spec := schedule.next_trial()) is not None:
        verdict = stable(spec.K, spec.B, spec.added_delay_ticks)
        trials.append((spec.K, spec.B, spec.added_delay_ticks, verdict))
        schedule.record(verdict)
    return trials


def below(limit):
    return lambda k, b, d: 'settled' if k <= limit else 'unstable'


def test_staircase_coarse_until_unstable_then_refines_by_twenty_percent():
    trials = run_schedule(StaircaseSchedule([0], [5.0], 200.0), below(1300.0))
    assert [t[0] for t in trials] == [200, 400, 600, 800, 1000, 1200, 1400,
                                      1240, 1280, 1320]
    assert [t[3] for t in trials][-4:] == ['unstable', 'settled', 'settled', 'unstable']


def test_staircase_refines_up_to_the_unstable_coarse_step_and_from_zero():
    trials = run_schedule(StaircaseSchedule([0], [1.0], 200.0), below(1390.0))
    assert [t[0] for t in trials][-4:] == [1240, 1280, 1320, 1360]
    trials = run_schedule(StaircaseSchedule([0], [1.0], 200.0), below(50.0))
    assert [t[0] for t in trials] == [200, 40, 80]


def test_staircase_loops_delays_outside_dampings_and_stops_at_k_max():
    trials = run_schedule(StaircaseSchedule([0, 3], [0.0, 2.0], 500.0, stiffness_max=1000.0),
                          lambda k, b, d: 'settled' if k <= 2000 - 500 * d else 'unstable')
    assert [(t[1], t[2]) for t in trials] == [(0.0, 0), (0.0, 0), (2.0, 0), (2.0, 0),
                                              (0.0, 3), (0.0, 3), (0.0, 3),
                                              (2.0, 3), (2.0, 3), (2.0, 3)]
    assert [t[0] for t in trials[:2]] == [500, 1000]          # never above K_max
    assert [t[0] for t in trials[4:7]] == [500, 1000, 600]


def test_refused_and_safety_stop_end_the_coarse_phase_like_unstable():
    verdicts = iter(['settled', 'refused', 'settled', 'safety_stop'])
    trials = run_schedule(StaircaseSchedule([0], [0.0], 100.0),
                          lambda k, b, d: next(verdicts))
    assert [t[0] for t in trials] == [100, 200, 120, 140]


def test_an_unjudged_trial_says_nothing_of_the_boundary_the_column_goes_on():
    verdicts = iter(['settled', 'disturbed', 'settled', 'unstable',
                     'incomplete', 'settled', 'unstable'])
    trials = run_schedule(StaircaseSchedule([0], [0.0], 100.0),
                          lambda k, b, d: next(verdicts))
    # 200 unjudged: on to 300; refined from the last stable 300, past the unjudged 320.
    assert [t[0] for t in trials] == [100, 200, 300, 400, 320, 340, 360]
    verdicts = iter(['disturbed', 'settled', 'unstable'])
    grid = GridSchedule([0], [100.0, 200.0, 300.0, 400.0], [1.0])
    trials = run_schedule(grid, lambda k, b, d: next(verdicts))
    assert [t[0] for t in trials] == [100, 200, 300]
    assert grid.estimated_total() == 3


def test_staircase_estimate_uses_finished_columns():
    schedule = StaircaseSchedule([0], [1.0, 2.0, 3.0], 200.0)
    run = iter(['settled'] * 3 + ['unstable'] + ['unstable'])   # column 1: 5 trials
    for verdict in run:
        schedule.record(verdict)
    assert schedule.done == 5
    assert schedule.estimated_total() == 5 + 5 + 5


def test_grid_ascends_k_per_column_and_skips_beyond_the_first_unstable():
    schedule = GridSchedule([1], [300.0, 100.0, 200.0], [4.0, 8.0])
    assert schedule.estimated_total() == 6
    trials = run_schedule(schedule, lambda k, b, d: 'unstable' if k >= 200 and b == 4.0
                          else 'settled')
    assert [(t[0], t[1]) for t in trials] == [(100, 4.0), (200, 4.0), (100, 8.0),
                                              (200, 8.0), (300, 8.0)]
    assert schedule.estimated_total() == 5


@pytest.mark.parametrize('bad', [
    {'added_delays_ticks': [], 'dampings': [1.0], 'coarse_step': 200.0},
    {'added_delays_ticks': [0], 'dampings': [-1.0], 'coarse_step': 200.0},
    {'added_delays_ticks': [0], 'dampings': [math.nan], 'coarse_step': 200.0},
    {'added_delays_ticks': [0], 'dampings': [1.0], 'coarse_step': 0.0},
    {'added_delays_ticks': [0], 'dampings': [1.0], 'coarse_step': 200.0, 'refine_fraction': 1.0},
])
def test_staircase_refuses_bad_parameters(bad):
    with pytest.raises(ValueError):
        StaircaseSchedule(**bad)


def test_grid_refuses_zero_stiffness_and_unknown_verdicts():
    with pytest.raises(ValueError, match='> 0'):
        GridSchedule([0], [0.0, 100.0], [1.0])
    schedule = GridSchedule([0], [100.0], [1.0])
    with pytest.raises(ValueError, match='unknown verdict'):
        schedule.record('fine')
    schedule.record('settled')
    with pytest.raises(ValueError, match='finished'):
        schedule.record('settled')


def test_replay_resumes_after_the_last_recorded_trial():
    oracle = below(700.0)
    full = run_schedule(StaircaseSchedule([0, 1], [3.0, 6.0], 200.0), oracle)
    records = [{'trial': i, 'K': K, 'B': B, 'added_delay_ticks': d, 'verdict': v}
               for i, (K, B, d, v) in enumerate(full)]
    resumed = StaircaseSchedule([0, 1], [3.0, 6.0], 200.0)
    assert resumed.replay(records[:9]) == 9
    rest = run_schedule(resumed, oracle)
    assert [r[:3] for r in rest] == [f[:3] for f in full[9:]]
    assert resumed.next_trial() is None


def test_replay_refuses_a_bag_of_another_schedule():
    records = [{'trial': 0, 'K': 200.0, 'B': 3.0, 'added_delay_ticks': 0,
                'verdict': 'settled'}]
    with pytest.raises(ValueError, match='cannot resume'):
        StaircaseSchedule([0], [4.0], 200.0).replay(records)


def test_park_gains_are_stable_and_decay_fast():
    for delay in (2, 5, 8):
        stiffness, damping = park_gains(INERTIA, PERIOD, delay)
        alpha, beta = stiffness * PERIOD ** 2 / INERTIA, damping * PERIOD / INERTIA
        assert is_stable(alpha, beta, delay)
        # the fastest-decay gains settle far faster than a 2 % optimum needs
        assert settling_costs(alpha, beta, delay, threshold=1e-4, discrete=True) < 40 * (delay + 1)


def test_progress_line():
    line = progress_line(10, 40, 30.0, {'settled': 8, 'unstable': 2})
    assert line == ('trial 10 of ~40, elapsed 0:30, about 1:30 left '
                    '(8 settled, 2 unstable)')
    assert 'about ? left (none yet)' in progress_line(0, 5, 0.0, {})


def theory_cost(result, delta=0.0):
    d = 2 + result.added_delay_ticks
    return float(settling_costs(result.K * PERIOD ** 2 / INERTIA, result.B * PERIOD / INERTIA,
                                d, delta=delta, discrete=True))


def make_runner(schedule, damping=0.0, **settings):
    settings = TrialSettings(period=PERIOD, intrinsic_delay_ticks=2, **settings)
    return Runner(schedule, settings, lambda d: park_gains(INERTIA, PERIOD, d, damping))


def test_runner_costs_and_boundary_equal_the_theory():
    dampings = [15.0, 30.0]
    schedule = StaircaseSchedule([0, 2], dampings, 1000.0)
    results = SimLoop(make_runner(schedule, trial_ticks=20000)).run()
    assert [r.trial for r in results] == list(range(len(results)))
    for r in results:
        assert r.missing_samples == 0
        d = 2 + r.added_delay_ticks
        stable = bool(is_stable(r.K * PERIOD ** 2 / INERTIA, r.B * PERIOD / INERTIA, d))
        assert (r.verdict == 'settled') == stable, r
        if stable:
            assert r.Cstar == theory_cost(r), r
            assert r.start_ns == r.onset_ns and r.end_ns > r.start_ns
            assert r.setpoint == pytest.approx(-15.0 / r.K)
        else:
            assert r.Cstar is None
    for added in (0, 2):
        for damping in dampings:
            column = [r for r in results if r.B == damping and r.added_delay_ticks == added]
            last_stable = max(r.K for r in column if r.verdict == 'settled')
            # the theory's largest stable K at this B, on a fine grid
            stiffness = np.linspace(last_stable - 200.0, last_stable + 400.0, 601)
            stable = is_stable(stiffness * PERIOD ** 2 / INERTIA, damping * PERIOD / INERTIA,
                               2 + added)
            largest = stiffness[stable].max()
            assert last_stable <= largest < last_stable + 200.0


def test_runner_onset_and_response_exact_when_the_commands_lag_the_states():
    # Commands reaching the runner 600 ticks after the states (a loaded recorder): the
    # parking transient's commands arrive while the next step is waiting for its onset,
    # and the onset command long after the response began; same trials, same C*.
    schedule = StaircaseSchedule([0, 2], [30.0], 2500.0)
    results = SimLoop(make_runner(schedule, trial_ticks=20000), command_lag=600).run()
    expected = SimLoop(make_runner(StaircaseSchedule([0, 2], [30.0], 2500.0),
                                   trial_ticks=20000)).run()
    assert len(results) == len(expected) >= 8
    for r, e in zip(results, expected, strict=True):
        assert (r.K, r.B, r.added_delay_ticks, r.verdict) == (e.K, e.B, e.added_delay_ticks,
                                                              e.verdict), r
        assert r.missing_samples == 0 and r.samples == e.samples, r
        if r.verdict == 'settled':
            assert r.Cstar == theory_cost(r), r


def test_runner_grid_best_is_the_theory_best_of_the_pairs_tested():
    # The paper's resolution (K steps of 200, B steps of 1) around the d = 2 optimum: on the
    # exact undamped mock its best pair needs 17 samples, not the theory's 15 (any gains).
    stiffnesses, dampings = [3200.0, 3400.0, 3600.0], [36.0, 37.0, 38.0, 39.0]
    results = SimLoop(make_runner(GridSchedule([0], stiffnesses, dampings))).run()
    measured = {(r.K, r.B): r.Cstar for r in results}
    k, b = np.meshgrid(stiffnesses, dampings)
    theory = settling_costs(k * PERIOD ** 2 / INERTIA, b * PERIOD / INERTIA, 2, discrete=True)
    assert measured == {(kk, bb): int(c)
                        for kk, bb, c in zip(k.ravel(), b.ravel(), theory.ravel(), strict=True)}
    assert min(measured.values()) == theory.min() == 17


def test_runner_reports_a_refused_gain_and_goes_on():
    schedule = StaircaseSchedule([0], [20.0, 30.0], 2000.0)
    results = SimLoop(make_runner(schedule), stiffness_limit=5000.0).run()
    verdicts = [(r.K, r.B, r.verdict) for r in results]
    assert verdicts[:3] == [(2000.0, 20.0, 'settled'), (4000.0, 20.0, 'settled'),
                            (6000.0, 20.0, 'refused')]
    refused = results[2]
    assert 'exceeds stiffness_limit' in refused.reason and refused.start_ns is None
    assert (2000.0, 30.0, 'settled') in verdicts                # the next column ran


def test_runner_safety_stop_resets_the_brake_and_continues():
    schedule = StaircaseSchedule([0], [20.0], 4000.0)
    sim = SimLoop(make_runner(schedule, divergence=100.0), position_limit=0.01)
    results = sim.run()
    assert [(r.K, r.verdict) for r in results][:3] == [
        (4000.0, 'settled'), (8000.0, 'safety_stop'), (4800.0, 'settled')]
    assert 'position_limit' in results[1].reason
    assert not sim.joint.braked


def test_runner_resume_skips_the_finished_trials():
    full = SimLoop(make_runner(StaircaseSchedule([0], [20.0], 2000.0))).run()
    runner = make_runner(StaircaseSchedule([0], [20.0], 2000.0))
    assert runner.resume([r.record() for r in full[:3]]) == 3
    rest = SimLoop(runner).run()
    assert [r.trial for r in rest] == list(range(3, len(full)))
    assert [(r.K, r.Cstar) for r in rest] == [(r.K, r.Cstar) for r in full[3:]]
    assert runner.counts['settled'] == sum(r.verdict == 'settled' for r in full)


def test_settings_are_checked():
    with pytest.raises(ValueError, match='threshold'):
        TrialSettings(threshold=1.5).check()
    with pytest.raises(ValueError, match='hold_ticks'):
        TrialSettings(hold_ticks=5000, trial_ticks=100).check()


def test_a_parking_move_that_trips_a_limit_ends_the_trial_instead_of_looping():
    # K = 40 parks 0.375 rad away: the fastest-decay parking gains saturate the wall and
    # trip the 10 rad/s velocity limit, and every brake reset repeats the move.
    loop = SimLoop(make_runner(GridSchedule([0], [40.0], [30.0, 35.0])))
    results = loop.run(max_ticks=200_000)
    assert [r.verdict for r in results] == ['safety_stop', 'safety_stop']
    assert all('3 times while parking' in r.reason and r.Cstar is None for r in results)
