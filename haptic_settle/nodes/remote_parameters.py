"""Another node's parameters as this node knows them: read once, then followed by its events.

The guarded loop's nodes in separate processes learn each other's parameters this way
(:mod:`haptic_settle.loop.guard`): the wall the delay node's ``delay_ticks``, the delay
node the wall's guard, plant and gains.  :class:`RemoteParameters`

- reads the names through the other node's ``get_parameters`` service as soon as it is
  ready (sent again every ``RESEND_S`` while unanswered: a response can be lost to
  discovery, as the experiment's are), so this node may start before or after it, and
  again every ``REFRESH_S``;
- knows the other node's instance by the GUIDs of its ``get_parameters`` server (the
  graph's readers of ``rq<node>/get_parametersRequest``): when they change (the node
  left, or a new one came: a restart) every value known is forgotten until a read
  answers.  A restarted node's first parameter events go out before this node has
  matched its publisher and are lost, so its events alone cannot tell;
- follows its parameter events (the node subscribes ``/parameter_events``, the QoS
  ``qos_profile_parameter_events``, and hands every event to :meth:`take_event`):
  ``changed_parameters`` update the values at once; ``new_parameters`` are a (re)start of
  the other node (rclpy publishes each declaration), so every value known before is
  forgotten and the declared ones taken: a restarted node is known again once it has
  declared every name, or once a read answers;
- drops the values of a read answer that an event newer than the request already gave
  (the event is the later value);
- stops reading a node that does not declare every name (another implementation), until
  it declares one.

``on_change(values, changed)`` is called with every value known (name -> Python value)
and the names that changed; ``values`` lacks the names not known (yet).  The other
node's name is fully qualified (:func:`fully_qualified`): events carry that name.
"""

from collections.abc import Callable, Iterable
import time

from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

RESEND_S = 2.0
"""An unanswered read is sent again after this (s)."""
REFRESH_S = 2.0
"""A node whose values are all known is read again this often (s): an event may be lost."""
POLL_S = 0.25
"""How often a read that is due is tried (s: the other node's service may not be up)."""
_NOT_SET = 0  # rcl_interfaces/msg/ParameterType PARAMETER_NOT_SET


def event_values(event, names=None) -> tuple[dict, dict]:
    """Return ``(changed, declared)`` of a ``ParameterEvent``: name -> value (of ``names``)."""
    def values(parameters):
        return {p.name: parameter_value_to_python(p.value) for p in parameters
                if names is None or p.name in names}
    return values(event.changed_parameters), values(event.new_parameters)


def fully_qualified(node, name: str) -> str:
    """Return the node ``name`` resolved in ``node``'s namespace (``/ns/name``); absolute as is."""
    if name.startswith('/'):
        return name
    return f'{node.get_namespace().rstrip("/")}/{name}'


class RemoteParameters:
    """The parameters ``names`` of the node ``target``, read and followed (module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
        This node (its clients, timers and logger).
    target : str
        The other node's fully qualified name.
    names : iterable of str
        The parameters to know.
    on_change : callable
        ``on_change(values, changed)``: ``values`` every known value by name, ``changed``
        the names whose value is new.
    """

    def __init__(self, node, target: str, names: Iterable[str],
                 on_change: Callable[[dict, set], None]):
        self.target = target
        self.names = tuple(names)
        self.values: dict = {}
        self._node, self._on_change = node, on_change
        self._client = node.create_client(GetParameters, f'{target}/get_parameters')
        self._timer = node.create_timer(POLL_S, self._poll)
        self._sent = None
        """(time sent, event count then) of the read in flight; None: none."""
        self._read_at = -REFRESH_S
        """When the last read was answered (s, monotonic)."""
        self._instance = frozenset()
        """The GUIDs of the other node's ``get_parameters`` server (its instance)."""
        self._request_topic = f'rq{target}/get_parametersRequest'
        self._events = 0
        self._evented: dict = {}
        """Name -> event count when an event last gave it."""
        self.lacking = False
        """Whether the node answered a read without every name (read no more till it declares)."""

    @property
    def complete(self) -> bool:
        """Whether every name is known."""
        return len(self.values) == len(self.names)

    def close(self) -> None:
        """Stop reading (the values stay as they are): the node learns them otherwise."""
        self._node.destroy_timer(self._timer)
        self._node.destroy_client(self._client)

    def take_event(self, event) -> None:
        """Take a ``rcl_interfaces/msg/ParameterEvent`` (of any node: others are ignored)."""
        if event.node != self.target:
            return
        changed, declared = event_values(event, self.names)
        if not declared and not changed:
            return
        self._events += 1
        self.lacking = False
        if declared and not self._restarting(declared):
            self.values = {}              # a (re)started node: what it had is gone
            self._sent = None
        for name in (*declared, *changed):
            self._evented[name] = self._events
        self.values.update(declared)
        self.values.update(changed)
        self._on_change(dict(self.values), set(declared) | set(changed))

    def _restarting(self, declared: dict) -> bool:
        """Whether ``declared`` continues a restart already seen (names not known since)."""
        return bool(self.values) and not set(declared) & set(self.values)

    def _poll(self) -> None:
        """Follow the other node's instance; send a read when one is due (module docstring)."""
        instance = frozenset(bytes(endpoint.endpoint_gid) for endpoint in
                             self._node.get_subscriptions_info_by_topic(self._request_topic,
                                                                        no_mangle=True))
        if instance != self._instance:
            self._instance, self.lacking, self._sent = instance, False, None
            if self.values:                # the node left, or a new one came
                self.values = {}
                self._on_change({}, set(self.names))
        if self.lacking or not instance or not self._client.service_is_ready():
            return
        now = time.monotonic()
        if self._sent is not None and now - self._sent[0] < RESEND_S:
            return
        if self._sent is None and self.complete and now - self._read_at < REFRESH_S:
            return
        self._sent = (now, self._events)
        future = self._client.call_async(GetParameters.Request(names=list(self.names)))
        future.add_done_callback(lambda f, sent=self._sent: self._answered(f, sent))

    def _answered(self, future, sent) -> None:
        if future.cancelled() or sent is not self._sent or future.exception() is not None:
            return                        # a newer read, or a restart since: not this one
        self._sent, self._read_at = None, time.monotonic()
        answer = future.result().values
        if len(answer) != len(self.names):
            self.lacking = True           # not every name declared there
            return
        fresh = {name: parameter_value_to_python(value)
                 for name, value in zip(self.names, answer, strict=True)
                 if value.type != _NOT_SET and self._evented.get(name, -1) <= sent[1]}
        changed = {name for name, value in fresh.items() if self.values.get(name) != value
                   or name not in self.values}
        self.values.update(fresh)
        if changed:
            self._on_change(dict(self.values), changed)
