"""The experiment's parameter changes: one call per node in flight, sent again in order."""

from types import SimpleNamespace

from haptic_settle.experiment.actions import DELAY, SetParameters, WALL
from haptic_settle.experiment.calls import CallQueue, Requests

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


class Future:
    """A service call's future, as Requests uses rclpy's: answered by the test."""

    def __init__(self):
        self.callbacks, self.answer, self.is_cancelled = [], None, False

    def add_done_callback(self, callback):
        self.callbacks.append(callback)

    def cancel(self):
        self.is_cancelled = True

    def cancelled(self):
        return self.is_cancelled

    def result(self):
        return self.answer

    def reply(self, *refusals):
        results = [SimpleNamespace(successful=not why, reason=why) for why in refusals or ('',)]
        self.answer = SimpleNamespace(results=results)
        for callback in self.callbacks:
            callback(self)


def requests(timeout_s=5.0):
    now, futures, log = [0.0], [], []

    def call(action):
        futures.append((action, Future()))
        return futures[-1][1]
    sent = Requests(CallQueue(resend_s=2.0, timeout_s=timeout_s), call,
                    lambda action: log.append(('sent', action)),
                    lambda action, ok, why: log.append(('answered', action, ok, why)),
                    lambda action: log.append(('refused', action)), clock=lambda: now[0])
    return sent, now, futures, log


def test_requests_send_one_change_per_node_and_take_the_first_answer():
    sent, now, futures, log = requests()
    sent.submit(PARK)
    sent.submit(TRIAL)                       # waits for PARK's answer
    assert [action for action, _ in futures] == [PARK] and sent.pending
    now[0] = 2.5
    sent.due()                               # unanswered: asked again
    assert [action for action, _ in futures] == [PARK, PARK]
    futures[0][1].reply()                    # the first answer counts ...
    futures[1][1].reply()                    # ... the second to the same change not
    assert log.count(('answered', PARK, True, '')) == 1
    assert futures[-1][0] == TRIAL
    futures[-1][1].reply('stiffness too high', 'damping too')
    assert log[-2:] == [('refused', TRIAL),
                        ('answered', TRIAL, False, 'stiffness too high; damping too')]
    assert not sent.pending
    assert [entry[1] for entry in log if entry[0] == 'sent'] == [PARK, PARK, TRIAL]


def test_requests_give_up_a_change_unanswered_until_the_timeout_and_drop_answers_once_closed():
    sent, now, futures, log = requests(timeout_s=5.0)
    sent.submit(PARK)
    now[0] = 5.1
    sent.due()
    assert futures[0][1].cancelled()
    assert log[-1] == ('answered', PARK, False, 'no answer within 5.0 s')
    sent.submit(DELAY_2)
    sent.closed = True
    futures[-1][1].reply()
    assert log[-1][0] == 'sent' and sent.pending     # the way out: the answer is dropped
