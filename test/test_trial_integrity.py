"""Every judged trial is complete and is the loop the joint ran.

docs/CONTRACT.md, The trials topic.  The in-process lockstep loop (``sim_loop.SimLoop``)
with injected faults: a joint state that never reaches the recorder (a gap), a tick at
which the driver holds the previous torque (a late command), a wall that ignores the
parking setpoint (a degenerate step).  Each faulty attempt is recorded ``repeated`` with
the fault's verdict and run again; the last attempt is the clean one, with the theory's
C*.  Out of retries, the verdict says so and the run goes on; unjudged trials in a row
stop it.
"""

from itertools import pairwise
import json

from haptic_settle.experiment.actions import TIMING_FIELDS
from haptic_settle.experiment.parking import park_gains
from haptic_settle.experiment.runner import RETRY_PAUSE_TICKS, Runner, TrialSettings
from haptic_settle.experiment.schedules import GridSchedule
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.general import delayed_loop, discrete_cost
from haptic_settle.theory.plants import RigidPlant
import pytest
from sim_loop import INERTIA, PERIOD, SimLoop

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

INTRINSIC = 2
GRID = ([0], [1500.0, 3000.0], [25.0])


def make_runner(retries=3, park=None, **settings):
    settings = TrialSettings(period=PERIOD, intrinsic_delay_ticks=INTRINSIC,
                             trial_ticks=20000, disturbed_retries=retries, **settings)
    gains = (lambda d: park) if park else (lambda d: park_gains(INERTIA, PERIOD, d))
    return Runner(GridSchedule(*GRID), settings, gains)


def theory_cost(result):
    alpha, beta = result.K * PERIOD ** 2 / INERTIA, result.B * PERIOD / INERTIA
    return float(settling_costs(alpha, beta, INTRINSIC + result.added_delay_ticks,
                                discrete=True))


def clean_run():
    loop = SimLoop(make_runner())
    return loop.run(), loop.tick


def finals(results):
    return [r for r in results if not r.repeated]


def assert_same_outcomes(results, clean):
    got = finals(results)
    assert [(r.trial, r.K, r.verdict, r.Cstar) for r in got] == [
        (r.trial, r.K, r.verdict, r.Cstar) for r in clean]
    for result in got:
        assert result.verdict == Verdict.SETTLED and result.Cstar == theory_cost(result)
        assert not result.repeated and result.missing_samples == result.missing_commands == 0
        assert result.timing['disturbed'] is False and result.timing['late_ticks'] == 0


def test_a_clean_lockstep_run_is_audited_and_never_repeated():
    results, _ = clean_run()
    assert len(results) == 2 and all(r.attempt == 0 and not r.repeated for r in results)
    assert_same_outcomes(results, results)
    record = results[0].record()
    assert set(TIMING_FIELDS) <= record.keys() and 'timing' not in record
    assert record['applied_delay_ticks'] == [INTRINSIC, INTRINSIC]
    assert record['timing_source'] == 'effort'
    assert record['audited_ticks'] == record['samples'] + INTRINSIC  # from s_e = n0 - d
    json.dumps(record)                                    # JSON-ready
    # The theory engine for any ZOH plant agrees with the cost map for the rigid joint.
    loop = delayed_loop(RigidPlant(INERTIA), INTRINSIC, PERIOD)
    assert discrete_cost(loop, results[0].K, results[0].B) == results[0].Cstar


def test_a_gap_in_the_record_repeats_the_trial_then_it_is_judged():
    clean, _ = clean_run()
    gap = clean[0].onset_ns // 1_000_000 + 40             # inside the first response
    loop = SimLoop(make_runner(), drop_states={gap})
    results = loop.run()
    first = results[0]
    assert first.repeated and first.attempt == 0 and first.verdict == Verdict.INCOMPLETE
    assert first.missing_samples == 1 and first.Cstar is None
    assert 'joint states' in first.reason and first.reason.endswith('run again')
    assert results[1].attempt == 1 and not results[1].repeated
    assert_same_outcomes(results, clean)
    assert loop.runner.repeats == 1 and loop.runner.counts[Verdict.INCOMPLETE] == 0


def test_a_late_tick_makes_the_attempt_disturbed_then_the_repeat_is_judged():
    clean, _ = clean_run()
    late = clean[0].onset_ns // 1_000_000 + 5             # the driver holds the old torque
    results = SimLoop(make_runner(), hold_commands={late}).run()
    first = results[0]
    assert first.repeated and first.verdict == Verdict.DISTURBED
    assert first.timing['disturbed'] is True and first.timing['late_ticks'] >= 1
    assert first.timing['applied_delay_ticks'][1] > INTRINSIC
    assert 'late' in first.reason
    assert_same_outcomes(results, clean)


def test_an_excitation_the_wall_dropped_mid_response_is_disturbed_then_run_again():
    # The wall zeroes an excitation not re-sent within its excitation_timeout (a network
    # link down between the experiment and the wall): the rest of the response is the
    # free decay back to the setpoint, which would be judged 'unstable' (never settled)
    # as if the gains were.  Every command and tick is there and on time.
    clean, _ = clean_run()
    drop = (clean[0].end_ns - clean[0].onset_ns) // 1_000_000 // 2      # mid-response
    for hold in (0, 3000):                   # settled before the drop shows, or not
        runner = make_runner(hold_ticks=50 + hold)
        results = SimLoop(runner, excitation_drops={1: INTRINSIC + drop}).run()
        first = results[0]
        assert first.repeated and first.verdict == Verdict.DISTURBED and first.Cstar is None
        assert first.missing_samples == first.missing_commands == 0
        assert 'lack the step' in first.reason and 'excitation_timeout' in first.reason
        assert first.timing == {}                         # not audited: already faulty
        assert results[1].attempt == 1 and not results[1].repeated
        assert finals(results)[0].Cstar == clean[0].Cstar
        assert [r.verdict for r in finals(results)] == [Verdict.SETTLED] * 2
    # A drop after the response has ended changes nothing.
    late = (clean[0].end_ns - clean[0].onset_ns) // 1_000_000 + INTRINSIC + 1
    assert_same_outcomes(SimLoop(make_runner(), excitation_drops={1: late}).run(), clean)


def test_a_driver_not_applying_the_commands_yet_gives_no_false_onset():
    # At start-up the realtime driver may apply no command yet (it has not matched the
    # wall's publisher) while the experiment, 100 ticks behind on both topics, runs its
    # first trial: the joint stays at 0, one step from the setpoint, and the wall's law
    # alone gives tau0 there, which the onset search took for the step (seen across a
    # network link).  That attempt is run again, not judged.
    clean, _ = clean_run()
    results = SimLoop(make_runner(park=(300.0, 15.0)), hold_commands=set(range(300)),
                      state_lag=100, command_lag=100).run()
    first = results[0]
    assert first.repeated and first.verdict == Verdict.DISTURBED and first.Cstar is None
    assert "the command taken for the step's onset is the wall's law alone" in first.reason
    assert '1 tau0/K from the setpoint' in first.reason
    assert_same_outcomes(results, clean)


def test_a_wall_that_ignored_the_setpoint_is_seen_before_the_step_the_trial_is_run_again():
    # Soft parking gains (tau0/K_park > 2 tau0/K): a joint parked at 0 instead of at the
    # setpoint looks at rest at the setpoint, and its step from 0 would be ~0; the wall's
    # commands (at setpoint 0) are not its law at the trial's setpoint.
    clean, _ = clean_run()
    results = SimLoop(make_runner(park=(300.0, 15.0)), ignore_setpoints=1).run()
    first = results[0]
    assert first.repeated and first.verdict == Verdict.SAFETY_STOP and first.Cstar is None
    assert first.onset_ns is None                          # no step was taken
    assert "the wall's commands do not follow its law" in first.reason
    assert_same_outcomes(results, clean)


def test_a_degenerate_step_is_never_judged_the_trial_is_run_again():
    # Without stamped commands (the torque read from the states, as on ros2_control) the
    # law cannot be checked: the step from 0 is caught as degenerate.
    clean, _ = clean_run()
    results = SimLoop(make_runner(park=(300.0, 15.0)), ignore_setpoints=1,
                      stamped_commands=False).run()
    first = results[0]
    assert first.repeated and first.verdict == Verdict.REFUSED and first.Cstar is None
    assert first.reason.startswith('degenerate response: its step')
    assert_same_outcomes(results, clean)


def test_a_runner_behind_the_loop_waits_for_the_parking_law_before_the_step():
    # The runner gets a setpoint confirmed while the states it reads are 300 ticks older
    # than the change (its queues behind a fast loop): the rest it sees first is at the
    # last trial's setpoint, answered by the old law's commands; the soft parking gains of
    # the demo's mock let that rest pass for one at the new setpoint.
    clean, _ = clean_run()
    results = SimLoop(make_runner(park=(300.0, 15.0)), setpoint_lag=300).run()
    assert [r.verdict for r in results] == [r.verdict for r in clean]
    assert_same_outcomes(results, clean)


def test_a_runner_whose_states_lag_the_commands_checks_the_law_when_the_states_come():
    # The states reach the runner 2000 ticks after the wall's commands (the demo under four
    # busy processes: the joint_states queue behind the joint_command queue): every command
    # of a parking arrives before the state it answers, and must still be checked against
    # the parking law (before, none was: every rest was refused until rest_timeout, and the
    # trial ended as a false safety_stop at the column's boundary).
    clean, _ = clean_run()
    results = SimLoop(make_runner(park=(300.0, 15.0)), state_lag=2000,
                      setpoint_lag=300).run()
    assert [r.verdict for r in results] == [r.verdict for r in clean]
    assert not any(r.repeated for r in results)
    assert_same_outcomes(results, clean)


@pytest.mark.parametrize('lag', [100, 150])
def test_every_step_starts_from_rest_at_its_setpoint_with_the_states_behind_the_commands(lag):
    # The states reach the runner ``lag`` ticks after the commands (a lockstep loop runs up
    # to pace_lead_ticks = 100 ahead of its recorder; found across a network link): the
    # commands of a parking's first states arrive before the parking begins and are never
    # checked, and its first states are the old rest.  Before, that rest passed for one
    # under the parking law: the step came while the joint was still moving to the
    # setpoint (2 % of the step away), with C* = the theory's all the same.
    loop = SimLoop(make_runner(park=(300.0, 15.0)), state_lag=lag)
    seen = {}
    take = loop.state

    def recording(fields):
        seen[fields[0]] = fields
        take(fields)
    loop.state = recording
    results = loop.run()
    assert len(results) == 2 and not any(r.repeated for r in results)
    for result in results:
        excitation_ns = result.onset_ns - (INTRINSIC + result.added_delay_ticks) * 1_000_000
        _, position, velocity, _ = seen[excitation_ns]        # the state the step answers
        step = result.tau0 / result.K
        assert abs(position - result.setpoint) <= 1e-5 * step, (result, position)
        assert abs(velocity) * PERIOD <= 1e-5 * step, (result, velocity)
        assert result.Cstar == theory_cost(result)


def drop_while_excited(loop, trials, every=50):
    """Lose every ``every``-th joint state of the step responses of ``trials`` (a gap)."""
    state = loop.state

    def dropping(fields):
        trial = loop.runner.trial
        if (trial is not None and trial.spec.trial in trials and trial.phase.excited
                and fields[0] // 1_000_000 % every == 0):
            return
        state(fields)
    loop.state = dropping


def four_trials(retries=1):
    settings = TrialSettings(period=PERIOD, intrinsic_delay_ticks=INTRINSIC,
                             trial_ticks=20000, disturbed_retries=retries)
    return Runner(GridSchedule([0], [1500.0, 2000.0, 2500.0, 3000.0], [25.0]), settings,
                  lambda d: park_gains(INERTIA, PERIOD, d))


def mixed_faults(loop, trials):
    """Attempt 0 of each of ``trials`` incomplete (a recording gap), attempt 1 disturbed."""
    state = loop.state

    def faulty(fields):
        trial = loop.runner.trial
        if trial is not None and trial.spec.trial in trials and trial.phase.excited:
            if trial.attempt == 0 and fields[0] // 1_000_000 % 50 == 0:
                return                                   # a state lost: incomplete
            if trial.attempt == 1 and len(trial.samples) == 5:
                loop.hold_commands.add(loop.tick + 1)    # a late tick: disturbed
        state(fields)
    loop.state = faulty


def test_out_of_retries_for_one_reason_the_run_stops_and_says_why():
    clean = SimLoop(four_trials()).run()
    loop = SimLoop(four_trials())
    drop_while_excited(loop, {1})
    results = loop.run()
    runner = loop.runner
    # Both attempts of trial 1 incomplete: the loop cannot record it; nothing is judged
    # from it, the run ends there (the last attempt is one to run again on a resume).
    assert [(r.trial, r.attempt, r.repeated, r.verdict) for r in results if r.trial == 1] == [
        (1, 0, True, Verdict.INCOMPLETE), (1, 1, True, Verdict.INCOMPLETE)]
    assert results[-1].reason.endswith('(no clean attempt in 2: 2 incomplete); the run stops')
    assert runner.stopped.startswith('trial 1: incomplete: ') and runner.finished
    assert runner.unjudged == [] and runner.schedule.done == 1 and runner.trial is None
    assert_same_outcomes(finals(results), clean[:1])
    # Each faulty attempt in a row makes the next one rest longer before its step.
    gaps = [(b.onset_ns - a.end_ns) // 1_000_000 for a, b in pairwise(results)]
    clean_gaps = [(b.onset_ns - a.end_ns) // 1_000_000 for a, b in pairwise(clean)]
    assert max(clean_gaps) < RETRY_PAUSE_TICKS <= gaps[1]
    resumed = four_trials()                       # a resume runs trial 1 again
    assert resumed.resume([r.record() for r in results]) == 1
    assert resumed.schedule.next_trial().trial == 1 and not resumed.stopped


def test_out_of_retries_for_a_loop_fault_the_run_stops_never_a_false_verdict():
    # The wall never follows the parking law (its setpoint changes lost): every attempt
    # ends unable to rest; before, the last one was a safety_stop taken as the boundary.
    loop = SimLoop(make_runner(park=(300.0, 15.0), rest_timeout_ticks=3000),
                   ignore_setpoints=10**6)
    results = loop.run()
    runner = loop.runner
    assert len(results) == 4 and all(r.repeated for r in results)
    assert all('follow its law' in r.reason for r in results)
    assert runner.stopped.startswith('trial 0: safety_stop: at rest, but the wall')
    assert '(no clean attempt in 4: 4 parking law)' in runner.stopped
    assert runner.counts[Verdict.SAFETY_STOP] == 0 and runner.schedule.done == 0


def test_out_of_retries_for_disturbed_and_incomplete_attempts_the_trial_is_unjudged():
    clean = SimLoop(four_trials()).run()
    loop = SimLoop(four_trials())
    mixed_faults(loop, {1})
    results = loop.run()
    assert [(r.trial, r.attempt, r.repeated, r.verdict) for r in results if r.trial == 1] == [
        (1, 0, True, Verdict.INCOMPLETE), (1, 1, False, Verdict.DISTURBED)]
    unjudged = finals(results)[1]
    assert 'no clean attempt in 2: 1 incomplete, 1 disturbed' in unjudged.reason
    assert unjudged.Cstar is None
    assert loop.runner.unjudged == [1] and not loop.runner.stopped and loop.runner.finished
    # The column goes on past it (it says nothing of the boundary); the rest is the clean run's.
    others = [r for r in finals(results) if r.trial != 1]
    assert_same_outcomes(others, [r for r in clean if r.trial != 1])
    resumed = four_trials()                       # a resume of its bag knows it too
    assert resumed.resume([r.record() for r in results[:3]]) == 2
    assert resumed.unjudged == [1] and not resumed.stopped


def test_unjudged_trials_in_a_row_stop_the_run():
    loop = SimLoop(four_trials())
    mixed_faults(loop, {0, 1, 2, 3})
    results = loop.run()
    runner = loop.runner
    assert [(r.trial, r.verdict) for r in finals(results)] == [
        (0, Verdict.DISTURBED), (1, Verdict.DISTURBED), (2, Verdict.DISTURBED)]
    assert runner.unjudged == [0, 1, 2] and runner.finished
    assert runner.stopped.startswith('trial 2: disturbed: ')
    assert runner.stopped.endswith('; 3 trials in a row without a clean attempt')
    assert runner.schedule.done == 3 and runner.trial is None    # never goes on to trial 3


def test_a_judged_trial_between_unjudged_ones_keeps_the_run_going():
    loop = SimLoop(four_trials())
    mixed_faults(loop, {0, 1, 3})
    results = loop.run()
    assert [r.verdict for r in finals(results)] == [
        Verdict.DISTURBED, Verdict.DISTURBED, Verdict.SETTLED, Verdict.DISTURBED]
    assert loop.runner.unjudged == [0, 1, 3] and not loop.runner.stopped


def test_a_command_timeout_brake_during_the_step_is_retried_not_read_as_instability():
    clean, _ = clean_run()
    tick = clean[0].onset_ns // 1_000_000 + 10
    why = 'no command within command_timeout 0.5 s (lockstep, waiting for the answer)'
    results = SimLoop(make_runner(), brakes={tick: why}).run()
    first = results[0]
    assert first.repeated and first.verdict == Verdict.SAFETY_STOP
    assert first.reason == f'driver braked: {why}; run again'
    assert_same_outcomes(results, clean)
    # A brake of a safety limit is the plant's: the trial ends safety_stop at once.
    results = SimLoop(make_runner(), brakes={tick: 'velocity exceeds velocity_limit'}).run()
    assert not results[0].repeated and results[0].verdict == Verdict.SAFETY_STOP
