"""The experiment's parameter changes to the loop nodes: one call per node at a time.

A change is sent again while unanswered (Fast DDS drops a service response to a client
whose response reader the server has not matched yet; a parameter change is idempotent).
A request sent again must never reach a node after a newer one, or the older values win:
the experiment node was seen parking the wall at setpoint 0 while the trial's setpoint
was confirmed, when a computation held its executor past the resend interval with two
changes to the wall outstanding.  So the changes to one node go one at a time: a newer
one waits until the one before is answered or given up.  Each client's requests then
reach its node in the order sent.

Pure logic (no rclpy): :class:`CallQueue` says which request to send when;
:class:`Requests` sends them through the node's service call and takes the answers.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
import time

__all__ = ['CALL_RESEND_S', 'CallQueue', 'Requests']

CALL_RESEND_S = 2.0
"""An unanswered parameter change is asked again this often (s)."""


@dataclass
class _Call:
    since: float
    """When the change was first sent (s)."""
    sent: float
    """When its request was last sent (s)."""


@dataclass
class CallQueue:
    """The outstanding parameter changes per node, one in flight (module docstring).

    Calls are any hashable with a ``node`` attribute (an
    :class:`~haptic_settle.experiment.actions.SetParameters`).
    """

    resend_s: float
    """An unanswered request is sent again after this (s)."""
    timeout_s: float
    """A change unanswered this long since first sent is given up (s)."""
    _flying: dict = field(default_factory=dict)
    """Node -> (call, :class:`_Call`) of the change in flight."""
    _waiting: dict = field(default_factory=dict)
    """Node -> deque of the changes waiting for it."""

    @property
    def pending(self) -> bool:
        """Whether a change is in flight (every waiting change has one in flight before it)."""
        return bool(self._flying)

    def submit(self, call: Hashable, now: float) -> list:
        """Take a new change; return the calls to send now (it, or none while one flies)."""
        if call.node in self._flying:
            self._waiting.setdefault(call.node, deque()).append(call)
            return []
        self._flying[call.node] = (call, _Call(now, now))
        return [call]

    def is_flying(self, call: Hashable) -> bool:
        """Whether ``call`` is the change in flight to its node (an answer to it counts)."""
        flying = self._flying.get(call.node)
        return flying is not None and flying[0] == call

    def answered(self, call: Hashable, now: float) -> list:
        """Take the answer to ``call`` (in flight); return the calls to send now."""
        del self._flying[call.node]
        return self._next(call.node, now)

    def due(self, now: float) -> tuple[list, list]:
        """Return ``(given_up, to_send)``: the changes given up and the requests to send now.

        A change unanswered ``timeout_s`` after it was first sent is given up (its node's
        next change goes in flight); one unanswered ``resend_s`` after its last request is
        sent again.
        """
        given_up, to_send = [], []
        for node, (call, times) in list(self._flying.items()):
            if now - times.since > self.timeout_s:
                given_up.append(call)
                del self._flying[node]
                to_send += self._next(node, now)
            elif now - times.sent > self.resend_s:
                times.sent = now
                to_send.append(call)
        return given_up, to_send

    def _next(self, node, now: float) -> list:
        waiting = self._waiting.get(node)
        if not waiting:
            return []
        call = waiting.popleft()
        self._flying[node] = (call, _Call(now, now))
        return [call]


class Requests:
    """Send the runner's parameter changes (:class:`CallQueue`) and take their answers.

    Parameters
    ----------
    queue : CallQueue
        Which request to send when.
    call : callable
        ``call(action)`` sends the SetParameters request of ``action`` and returns its
        future (``add_done_callback``, ``cancel``, ``cancelled``, ``result().results``
        with ``successful`` and ``reason``, as rclpy's).
    sent : callable
        ``sent(action)`` before each request is sent (again).
    answered : callable
        ``answered(action, ok, reason)``: the first answer to a change, or its give-up
        (``reason`` joins the refusals; ``no answer within ... s``).
    refused : callable
        ``refused(action)``: the node refused the change.
    clock : callable
        Monotonic time, s.
    """

    def __init__(self, queue: CallQueue, call: Callable, sent: Callable, answered: Callable,
                 refused: Callable, clock: Callable[[], float] = time.monotonic):
        self.queue = queue
        self._call, self._sent, self._answered, self._refused = call, sent, answered, refused
        self._clock = clock
        self._futures = {}
        """The change in flight to each node -> the future of its last request."""
        self.closed = False
        """True: answers are dropped (the way out restores the loop)."""

    @property
    def pending(self) -> bool:
        """Whether a change is in flight."""
        return self.queue.pending

    def submit(self, action: Hashable) -> None:
        """Take a new change; send it unless one to its node is in flight."""
        for call in self.queue.submit(action, self._clock()):
            self._send(call)

    def due(self) -> None:
        """Send again the requests unanswered for ``resend_s``; give up those past timeout."""
        given_up, to_send = self.queue.due(self._clock())
        for action in to_send:
            self._send(action)            # an answer lost to discovery: ask again
        for action in given_up:
            self._futures.pop(action).cancel()
            self._answered(action, False, f'no answer within {self.queue.timeout_s} s')

    def _send(self, action: Hashable) -> None:
        """Send (again) the request of the change in flight to a node; the first answer counts."""
        self._sent(action)
        future = self._call(action)
        self._futures[action] = future
        future.add_done_callback(lambda f, a=action: self._done(a, f))

    def _done(self, action: Hashable, future) -> None:
        if self.closed or not self.queue.is_flying(action) or future.cancelled():
            return
        del self._futures[action]
        for call in self.queue.answered(action, self._clock()):
            self._send(call)
        refused = [r.reason for r in future.result().results if not r.successful]
        if refused:
            self._refused(action)
        self._answered(action, not refused, '; '.join(refused))
