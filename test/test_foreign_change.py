"""A change of the loop the experiment did not make: the attempt is flagged and run again.

docs/CONTRACT.md, The trials topic.  Plain pytest: the experiment's watch of the parameter
events (haptic_settle.experiment.watch) and the runner on the in-process lockstep loop
(``sim_loop.SimLoop``), into which another participant's changes of the wall's gains or
the delay node's delay are injected.  The attempt under way is recorded ``disturbed`` and
repeated; the final attempt is the clean one, with the theory's C*; a trial meddled with
at every attempt stops the run.
"""

from haptic_settle.experiment.actions import DELAY, WALL
from haptic_settle.experiment.runner import FOREIGN_CHANGE
from haptic_settle.experiment.watch import ParameterWatch
from haptic_settle.records.verdict import Verdict
import pytest
from sim_loop import SimLoop
from test_trial_integrity import assert_same_outcomes, clean_run, finals, make_runner

pytestmark = pytest.mark.slow  # seconds each: left out of make test-fast


def test_the_watch_tells_the_experiments_changes_from_anothers():
    watch = ParameterWatch()
    watch.found(WALL, {'stiffness': 300.0, 'damping': 15.0, 'setpoint': 0.0})
    watch.sent(WALL, {'stiffness': 2000.0, 'damping': 20.0})
    assert watch.event(WALL, '/virtual_wall', {'stiffness': 2000.0}) == ''
    assert watch.event(WALL, '/virtual_wall', {'stiffness': 2000.0}) == ''   # sent again
    assert watch.event(WALL, '/virtual_wall', {'damping': 20.0}) == ''
    why = watch.event(WALL, '/virtual_wall', {'stiffness': 5000.0})
    assert why == ('/virtual_wall: stiffness set to 5000.0, not by the experiment (another '
                   'participant changed the loop)')
    # Back to a value the experiment once used, but not now asked for: still foreign.
    assert watch.event(WALL, '/virtual_wall', {'stiffness': 2000.0}) != ''
    watch.sent(DELAY, {'delay_ticks': 3})
    watch.refused(DELAY, {'delay_ticks': 3})       # refused: no event will show it
    assert 'delay_ticks set to 3' in watch.event(DELAY, '/delay_injection',
                                                 {'delay_ticks': 3})
    assert watch.event(DELAY, '/delay_injection', {'max_delay_ticks': 9}) == ''  # not watched
    restarted = watch.event(WALL, '/virtual_wall', {}, {'stiffness': 2000.0, 'period': 1e-3})
    assert restarted.startswith('/virtual_wall (restarted): stiffness declared anew as 2000.0')
    # Only a watched name declared anew is a restart; the others are ignored.
    assert watch.event(WALL, '/virtual_wall', {'setpoint': 0.5}, {'period': 1e-3}).startswith(
        '/virtual_wall: setpoint set to 0.5')


def test_events_that_come_late_by_many_changes_are_still_the_experiments():
    watch = ParameterWatch()
    watch.found(WALL, {'stiffness': 50.0})
    sent = []
    for trial in range(40):              # a parking and a trial stiffness each
        for stiffness in (300.0, 1000.0 * (trial + 1)):
            watch.sent(WALL, {'stiffness': stiffness})
            sent.append(stiffness)
    # None of their events has come yet; then all of them, in order (a lost sample repaired).
    assert [watch.event(WALL, '/virtual_wall', {'stiffness': k}) for k in sent] == [''] * 80
    assert watch.event(WALL, '/virtual_wall', {'stiffness': 1000.0}) != ''   # once sent


def test_a_nodes_start_whose_events_come_after_the_read_is_not_a_restart():
    watch = ParameterWatch()
    watch.found(WALL, {'stiffness': 2000.0, 'damping': 20.0, 'setpoint': 0.0})
    watch.sent(WALL, {'stiffness': 300.0, 'damping': 15.0})
    # The wall's declarations at its start, after the read's answer: the values read.
    assert watch.event(WALL, '/virtual_wall', {}, {'stiffness': 2000.0, 'damping': 20.0}) == ''
    assert watch.event(WALL, '/virtual_wall', {}, {'setpoint': 0.0}) == ''
    # Another value declared before any change: not the node the experiment read.
    assert watch.event(DELAY, '/delay_injection', {}, {'delay_ticks': 4}) != ''
    assert watch.event(WALL, '/virtual_wall', {'stiffness': 300.0, 'damping': 15.0}) == ''
    # After a change of it, a declaration is a restart, whatever its values.
    restarted = watch.event(WALL, '/virtual_wall', {}, {'stiffness': 2000.0})
    assert restarted.startswith('/virtual_wall (restarted): stiffness declared anew as 2000.0')


def onset_tick(result):
    return result.onset_ns // 1_000_000


@pytest.mark.parametrize('when, change', [
    ('step', (WALL, {'stiffness': 1800.0})),       # during the response: a gain
    ('step', (DELAY, {'delay_ticks': 1})),         # ... the delay
    ('rest', (WALL, {'setpoint': 0.001})),         # while parked for the step
])
def test_a_foreign_change_repeats_the_attempt_and_the_repeat_is_the_theorys(when, change):
    clean, _ = clean_run()
    tick = onset_tick(clean[0]) + 20 if when == 'step' else 20   # rest: parked at tick 0
    loop = SimLoop(make_runner(), foreign={tick: change}, foreign_lag=5)
    results = loop.run()
    flagged = [r for r in results if r.repeated]
    assert len(flagged) == 1 and flagged[0].trial == 0 and flagged[0].attempt == 0
    assert flagged[0].verdict == Verdict.DISTURBED and flagged[0].Cstar is None
    assert 'not by the experiment' in flagged[0].reason
    assert flagged[0].reason.endswith('; run again')
    assert finals(results)[0].attempt == 1
    assert_same_outcomes(results, clean)           # the repeat: the theory's C*
    assert not loop.runner.stopped


def test_a_trial_meddled_with_at_every_attempt_stops_the_run():
    foreign = {tick: (WALL, {'stiffness': 1600.0 + tick % 7}) for tick in range(20, 40000, 60)}
    loop = SimLoop(make_runner(retries=2), foreign=foreign, foreign_lag=3)
    results = loop.run()
    assert [r.attempt for r in results] == [0, 1, 2]
    assert all(r.repeated and r.verdict == Verdict.DISTURBED for r in results)
    assert loop.runner.stopped.startswith('trial 0: disturbed: ')
    assert f'3 {FOREIGN_CHANGE}' in loop.runner.stopped
    assert results[-1].reason.endswith('; the run stops')
