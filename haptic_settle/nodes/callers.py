"""Who asked: a refused change of a live parameter is logged with the caller's node name.

An rclpy parameter callback gets the parameters only, not who sent them: the parameter
services (``rclpy.parameter_service.ParameterService``) call
``Node.set_parameters`` with the request's parameters, and the executor hands a
service callback ``(request, response)`` without the request header.  The header
(``rmw_request_id_t``: the client's GUID and a sequence number) reaches the service's
*introspection* events, though (rclpy 7, ``Service.configure_introspection``): with
``CONTENTS`` the node publishes on ``<service>/_service_event`` a
``REQUEST_RECEIVED`` event with the request and a ``RESPONSE_SENT`` event with the
response, each with ``info.client_gid`` and ``info.sequence_number``.  With Fast DDS the
``client_gid`` is the GUID of the client's response reader, the endpoint
``rr<service>Reply`` that the graph lists with its node
(``get_subscriptions_info_by_topic(..., no_mangle=True)``; also tried: the request
writer ``rq<service>Request``).  :func:`log_refused_changes` turns those events into
one warning line per refused request, ``refused a change of stiffness from
/intruder/meddler: <reason>``.

The caller is looked up when the request's event arrives.  A client destroyed at once
after its answer (``ros2 param set``, a test's probe) may be gone from the graph by then;
its participant usually is not, and the first 12 bytes of a GUID are its participant's:
the nodes of that participant are found among the publishers of ``/parameter_events``
and ``/rosout``, which every rclpy node has.  A participant that has just joined may not
be named yet either (the graph learns an endpoint before its node, and under CPU load
its first request can be answered first): its refusal's line waits, looked up again
every ``LOOKUP_RETRY_S``, and lines keep the order of their requests.  A caller still
found by neither after ``LOOKUP_S`` is named by its GUID.  What this tells is the name
the calling participant gave its node: nothing stops a participant from naming itself
``/experiment`` (docs/threat_model.md).
"""

from collections import deque, OrderedDict
import time

from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.service_introspection import ServiceIntrospectionState
from service_msgs.msg import ServiceEventInfo

INTROSPECTION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)
"""QoS of the parameter services' introspection events (published and taken here)."""
_PARTICIPANT_PREFIX = 12
"""Bytes of a GUID that name its participant (the RTPS GUID prefix)."""
_UNKNOWN = '_NODE_NAME_UNKNOWN_'
"""The node name rmw gives an endpoint whose node it has not learned yet."""
_KEPT_REQUESTS = 100
"""Requests whose response has not been seen yet, kept at most (names and caller)."""
LOOKUP_S = 5.0
"""How long a refusal's line waits for the graph to name its caller (s)."""
LOOKUP_RETRY_S = 0.1
"""How often a waiting line looks its caller up again (s)."""
_SERVICES = {'set_parameters': SetParameters,
             'set_parameters_atomically': SetParametersAtomically}


def _name(endpoint) -> str | None:
    """Return the node of an endpoint, None while the graph does not know it yet."""
    if endpoint.node_name == _UNKNOWN:
        return None
    return f'{endpoint.node_namespace.rstrip("/")}/{endpoint.node_name}'


def client_node(node, service: str, gid: bytes) -> str | None:
    """Return the fully qualified name of the node whose client of ``service`` has ``gid``.

    Its response reader (Fast DDS) or request writer, from the graph; None if neither is
    (or its node is not known yet: the graph learns an endpoint before its node).
    """
    endpoints = (node.get_subscriptions_info_by_topic(f'rr{service}Reply', no_mangle=True)
                 + node.get_publishers_info_by_topic(f'rq{service}Request', no_mangle=True))
    for endpoint in endpoints:
        if bytes(endpoint.endpoint_gid)[:len(gid)] == gid:
            return _name(endpoint)
    return None


def caller_name(node, service: str, gid: bytes) -> str | None:
    """Return the caller of ``service`` with client ``gid``: its node, or its participant's.

    :func:`client_node`; else the nodes of its participant (module docstring); else None.
    """
    found = client_node(node, service, gid)
    if found:
        return found
    prefix = gid[:_PARTICIPANT_PREFIX]
    names = sorted({_name(endpoint) for topic in ('/parameter_events', '/rosout')
                    for endpoint in node.get_publishers_info_by_topic(topic)
                    if bytes(endpoint.endpoint_gid)[:_PARTICIPANT_PREFIX] == prefix} - {None})
    if len(names) == 1:
        return names[0]
    if names:
        return f'one of {", ".join(names)} (one participant)'
    return None


class _RefusalLog:
    """The introspection events of one parameter service of ``node``, and their log lines.

    ``now``: the clock of ``LOOKUP_S`` (s).
    """

    def __init__(self, node, service: str, atomic: bool, live, now=time.monotonic):
        self.node, self.service, self.atomic, self.live = node, service, atomic, set(live)
        self.now = now
        self.requests: OrderedDict = OrderedDict()
        self.waiting: deque = deque()  # (deadline, client gid, caller or None, names, reasons)
        # Made when first needed: with the EventsExecutor a node's first timer starts a
        # thread (a realtime process runs its threads under SCHED_FIFO, nodes/hygiene.py).
        self._retry = None

    def take(self, event) -> None:
        """Take a service event: keep a request's names, log its response's refusals."""
        info = event.info
        key = (bytes(info.client_gid), info.sequence_number)
        if info.event_type == ServiceEventInfo.REQUEST_RECEIVED and event.request:
            names = [p.name for p in event.request[0].parameters]
            # Looked up at once: a client may go right after its answer.
            caller = client_node(self.node, self.service, key[0]) \
                if self.live & set(names) else None
            self.requests[key] = (names, caller)
            while len(self.requests) > _KEPT_REQUESTS:
                self.requests.popitem(last=False)
            return
        request = self.requests.pop(key, None)
        if info.event_type != ServiceEventInfo.RESPONSE_SENT or not event.response \
                or request is None:
            return
        names, caller = request
        response = event.response[0]
        if self.atomic:
            results = [(name, response.result) for name in names]
        else:
            results = list(zip(names, response.results, strict=False))
        refused = {name: result.reason for name, result in results
                   if not result.successful and name in self.live}
        if not refused:
            return
        reasons = '; '.join(dict.fromkeys(refused.values()))
        self.waiting.append((self.now() + LOOKUP_S, key[0], caller, ', '.join(refused), reasons))
        self.look_again()

    def look_again(self) -> None:
        """Log the waiting lines, in order, up to the first whose caller is still unknown."""
        while self.waiting:
            deadline, gid, caller, names, reasons = self.waiting[0]
            caller = caller or caller_name(self.node, self.service, gid)
            if caller is None and self.now() < deadline:
                if self._retry is None:
                    self._retry = self.node.create_timer(LOOKUP_RETRY_S, self.look_again)
                self._retry.reset()
                return
            self.waiting.popleft()
            caller = caller or f'an unknown client (gid {gid.hex()})'
            self.node.get_logger().warning(
                f'refused a change of {names} from {caller}: {reasons}')
        if self._retry is not None:
            self._retry.cancel()


def log_refused_changes(node, live) -> None:
    """Log each refused change of a ``live`` parameter of ``node`` with its caller (module doc).

    Turns on the introspection (``CONTENTS``) of the node's ``set_parameters`` and
    ``set_parameters_atomically`` services and takes their events.
    """
    for service in node.services:
        kind = _SERVICES.get(service.service_name.rsplit('/', 1)[-1])
        if kind is None:
            continue
        service.configure_introspection(node.get_clock(), INTROSPECTION_QOS,
                                        ServiceIntrospectionState.CONTENTS)
        log = _RefusalLog(node, service.service_name, kind is SetParametersAtomically, live)
        node.create_subscription(kind.Event, f'{service.service_name}/_service_event',
                                 log.take, INTROSPECTION_QOS)
