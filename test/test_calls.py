"""The experiment's parameter changes: one call per node in flight, sent again in order."""

from haptic_settle.experiment.actions import DELAY, SetParameters, WALL
from haptic_settle.experiment.calls import CallQueue

PARK = SetParameters(WALL, {'stiffness': 300.0, 'damping': 15.0, 'setpoint': 0.0})
TRIAL = SetParameters(WALL, {'stiffness': 300.0, 'damping': 15.0, 'setpoint': -0.05})
DELAY_2 = SetParameters(DELAY, {'delay_ticks': 2})


def arrivals(sent):
    """Return the wall's setpoint after the requests arrive in the order sent."""
    setpoint = None
    for call in sent:
        if call.node == WALL:
            setpoint = call.values['setpoint']
    return setpoint


def test_a_newer_change_waits_so_a_resent_older_one_cannot_override_it():
    # The executor held 2.5 s (a computation between trials): the park change is still
    # unanswered when the trial's change comes, and is due for sending again.
    calls = CallQueue(resend_s=2.0, timeout_s=10.0)
    sent = calls.submit(PARK, 0.0)
    sent += calls.submit(TRIAL, 1.5)
    sent += calls.submit(DELAY_2, 1.5)        # another node: not held back
    assert sent == [PARK, DELAY_2]
    _, again = calls.due(2.5)
    sent += again
    assert again == [PARK]                    # DELAY_2 was sent 1 s ago
    assert calls.is_flying(PARK) and not calls.is_flying(TRIAL)
    sent += calls.answered(PARK, 2.6)
    assert sent[-1] == TRIAL and arrivals(sent) == -0.05       # the newest wins
    sent += calls.answered(DELAY_2, 2.6)
    assert calls.pending
    sent += calls.answered(TRIAL, 2.7)
    assert not calls.pending and arrivals(sent) == -0.05


def test_a_change_unanswered_until_the_timeout_is_given_up_and_the_next_goes():
    calls = CallQueue(resend_s=2.0, timeout_s=5.0)
    calls.submit(PARK, 0.0)
    assert calls.submit(TRIAL, 1.0) == []
    assert calls.due(2.1) == ([], [PARK])
    assert calls.due(3.0) == ([], [])         # sent again 0.9 s ago
    assert calls.due(5.1) == ([PARK], [TRIAL])
    assert calls.is_flying(TRIAL) and not calls.is_flying(PARK)
    assert calls.due(7.0) == ([], [])         # TRIAL's own clock: sent at 5.1
    assert calls.due(7.2) == ([], [TRIAL])
