"""The experiment node's ROS side of leaving the loop as found (docs/CONTRACT.md).

:class:`LoopKeeper` runs a :class:`~haptic_settle.experiment.restore.LoopGuard` over the
loop nodes' parameter services: before the first trial it reads the values found
(GetParameters) or restores those an earlier run left in the sidecar (SetParameters);
on the way out it restores them, spinning the node's executor until both nodes answered
or ``EXIT_TIMEOUT_S`` passed.  A request unanswered for ``resend`` s is sent again, at
start and on the way out: an answer lost on the way must not stall the start or leave
the loop unrestored.
"""

import time

from haptic_settle.experiment.calls import CallQueue
from haptic_settle.experiment.restore import describe, FOUND, LoopGuard
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.task import Future

EXIT_TIMEOUT_S = 5.0
"""On the way out, the loop nodes have this long (at most) to confirm the restore (s)."""


def set_request(values):
    """Return the SetParameters request of ``{name: value}``."""
    return SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()
                                             for name, value in values.items()])


class LoopKeeper:
    """Read or restore the loop before the first trial; restore it on the way out.

    Parameters
    ----------
    node : rclpy.node.Node
        The experiment node (its logger, clients and executor).
    set_clients : dict
        SetParameters clients by loop node (:data:`~haptic_settle.experiment.actions.WALL`,
        ...), shared with the trials.
    names : dict
        The loop nodes' ROS names by loop node.
    sidecar : Path
        :func:`~haptic_settle.experiment.restore.sidecar_path` of the bag.
    timeout : float
        Seconds the loop nodes have to answer at start.
    fail : callable
        ``fail(why)``: the run cannot start.
    resend : float
        A request unanswered for this long is sent again (s): an answer lost (a service
        reply is a message like any other) must not stall the start nor the restore.
    sent : callable, optional
        ``sent(action)`` before each restoring request is sent (the experiment's own
        parameter events, :mod:`haptic_settle.experiment.watch`).
    """

    def __init__(self, node, set_clients, names, sidecar, timeout, fail, resend, sent=None):
        self.guard = LoopGuard(sidecar)
        self._node, self._set, self._timeout, self._fail = node, set_clients, timeout, fail
        self._sent_hook = sent
        self._get = {target: node.create_client(GetParameters, f'{names[target]}/get_parameters')
                     for target in FOUND}
        self._names = names
        self._since = self._sent = None
        self._resend = resend

    @property
    def services_ready(self) -> bool:
        """Whether the loop nodes' GetParameters services answer."""
        return all(client.service_is_ready() for client in self._get.values())

    def missing(self) -> str:
        """Return what the loop still misses for the first trial ('': nothing), in a few words.

        The parameter services of every loop node, then the values read (or restored):
        :meth:`prepare` runs once the services answer.
        """
        waiting = [target for target, client in self._set.items()
                   if not client.service_is_ready()]
        if waiting or not self.services_ready:
            nodes = ', '.join(self._names[target] for target in waiting or self._names)
            return f'parameter services of the loop ({nodes})'
        if not self.prepare():
            return 'answer to reading (or restoring) the loop values'
        return ''

    def prepare(self) -> bool:
        """Call periodically until the trials may start; return whether they may."""
        guard, log = self.guard, self._node.get_logger()
        if guard.ready:
            return True
        now = time.monotonic()
        if self._since is None:
            self._since = now
            if not isinstance(guard.begin(), dict):
                log.warning(f'{guard.sidecar} says an earlier experiment did not restore the '
                            f'loop: restoring {describe(guard.found)} first')
        elif now - self._since > self._timeout:
            self._fail(f'the loop nodes did not answer within {self._timeout} s')
            return False
        if self._sent is None or now - self._sent > self._resend:
            self._sent = now                  # first sent, or sent again: one answer counts
            for target, names in guard.unread.items() if guard.found is None else ():
                future = self._get[target].call_async(GetParameters.Request(names=names))
                future.add_done_callback(lambda f, t=target, k=names: self._read(t, k, f))
            for action in guard.pending:
                self._restore(action, self._restored_at_start)
        return False

    def _read(self, target, names, future):
        values = [parameter_value_to_python(v) for v in future.result().values]
        try:
            self.guard.read(target, dict(zip(names, values, strict=True)))
        except (ValueError, OSError) as error:
            self._fail(f'cannot keep the loop values found: {error}')
            return
        if self.guard.ready:
            self._node.get_logger().info(
                f'loop values found: {describe(self.guard.found)} (restored on every way '
                f'out; kept in {self.guard.sidecar})')

    def _restored_at_start(self, action, all_answered):
        if all_answered and self.guard.refusals:
            self._fail('; '.join(self.guard.refusals))

    def _restore(self, action, then):
        """Send a restoring request; ``then(action, all_answered)`` after the guard took it."""
        def answered(future):
            refused = [r.reason for r in future.result().results if not r.successful]
            then(action, self.guard.answered(action, not refused, '; '.join(refused)))
        if self._sent_hook is not None:
            self._sent_hook(action)
        self._set[action.node].call_async(set_request(action.values)).add_done_callback(
            answered)

    def restore(self) -> None:
        """Set the loop back as found, waiting for the answers (the way out; logged).

        Each request unanswered for ``resend`` s is sent again (one per node in flight,
        :class:`~haptic_settle.experiment.calls.CallQueue`), until ``EXIT_TIMEOUT_S``.
        """
        calls = CallQueue(self._resend, min(EXIT_TIMEOUT_S, self._timeout))
        done = Future()

        def answered(action, all_answered):
            if calls.is_flying(action):
                calls.answered(action, time.monotonic())
            if all_answered and not done.done():
                done.set_result(True)

        actions = self.guard.exit_actions()
        for action in actions:
            for call in calls.submit(action, time.monotonic()):
                self._restore(call, answered)
        while calls.pending and not done.done():
            self._node.executor.spin_until_future_complete(done, timeout_sec=0.1)
            for call in calls.due(time.monotonic())[1]:
                self._restore(call, answered)      # an answer lost: ask again
        log = self._node.get_logger()
        if self.guard.restored:
            log.info(f'loop restored as found: {describe(self.guard.found)}')
        elif actions:
            log.error(f'loop NOT restored ({"; ".join(self.guard.refusals) or "no answer"}): '
                      f'the next start restores {self.guard.sidecar}')
