"""Who asked: the refusal log names the caller, also one the graph learns only later.

haptic_settle.nodes.callers, plain pytest: the introspection events of a node's
``set_parameters`` service are handed to the log by hand, with a graph that does not know
the calling node yet (as right after a participant joins, under CPU load) and a clock.
"""

from types import SimpleNamespace

from haptic_settle.nodes import callers
from rcl_interfaces.msg import Parameter, ParameterValue, SetParametersResult
from rcl_interfaces.srv import SetParameters
from service_msgs.msg import ServiceEventInfo

SERVICE = '/virtual_wall/set_parameters'
GID = bytes(range(1, 17))
OTHER = bytes(range(101, 117))


class Graph:
    """The few node methods the log uses, with a graph that is filled in by hand."""

    def __init__(self):
        self.readers, self.publishers, self.lines, self.timer = [], [], [], None

    def create_timer(self, period, callback):
        self.timer = SimpleNamespace(period=period, callback=callback, on=True)
        self.timer.cancel = lambda: setattr(self.timer, 'on', False)
        self.timer.reset = lambda: setattr(self.timer, 'on', True)
        return self.timer

    def get_subscriptions_info_by_topic(self, topic, no_mangle=False):
        return [e for t, e in self.readers if t == topic]

    def get_publishers_info_by_topic(self, topic, no_mangle=False):
        return [e for t, e in self.publishers if t == topic]

    def get_logger(self):
        return SimpleNamespace(warning=self.lines.append)

    def join(self, gid, name, namespace='/intruder'):
        """Let the graph learn the client of ``gid`` and its node."""
        endpoint = SimpleNamespace(endpoint_gid=list(gid) + [0] * 8, node_name=name,
                                   node_namespace=namespace)
        self.readers.append((f'rr{SERVICE}Reply', endpoint))


def events(gid, sequence, **changes):
    """Return the REQUEST_RECEIVED and RESPONSE_SENT events of one refused request."""
    request = SetParameters.Request(parameters=[
        Parameter(name=name, value=ParameterValue(type=3, double_value=value))
        for name, value in changes.items()])
    response = SetParameters.Response(results=[
        SetParametersResult(successful=False, reason=f'guard stable: {name}')
        for name in changes])
    made = []
    for kind in (ServiceEventInfo.REQUEST_RECEIVED, ServiceEventInfo.RESPONSE_SENT):
        event = SetParameters.Event()
        event.info.event_type = kind
        event.info.client_gid = list(gid)
        event.info.sequence_number = sequence
        if kind == ServiceEventInfo.REQUEST_RECEIVED:
            event.request = [request]
        else:
            event.response = [response]
        made.append(event)
    return made


def make_log():
    graph, clock = Graph(), [0.0]
    log = callers._RefusalLog(graph, SERVICE, False, ('stiffness', 'damping'),
                              now=lambda: clock[0])
    return graph, clock, log


def test_a_known_caller_is_logged_at_once():
    graph, _, log = make_log()
    graph.join(GID, 'meddler')
    for event in events(GID, 1, stiffness=50000.0):
        log.take(event)
    assert graph.lines == ['refused a change of stiffness from /intruder/meddler: '
                           'guard stable: stiffness']
    assert graph.timer is None          # no timer made (a thread in a realtime process)


def test_a_caller_the_graph_learns_later_is_named_and_the_order_kept():
    graph, clock, log = make_log()
    for event in events(GID, 1, stiffness=50000.0) + events(GID, 2, damping=95.0):
        log.take(event)
    assert graph.lines == [] and graph.timer.on       # waiting, looked up again
    clock[0] = 1.0
    graph.timer.callback()
    assert graph.lines == [] and graph.timer.on
    graph.join(GID, 'meddler')
    graph.timer.callback()
    assert graph.lines == [
        'refused a change of stiffness from /intruder/meddler: guard stable: stiffness',
        'refused a change of damping from /intruder/meddler: guard stable: damping']
    assert not graph.timer.on


def test_a_caller_never_named_is_logged_by_its_gid_after_the_lookup_time():
    graph, clock, log = make_log()
    for event in events(OTHER, 1, stiffness=50000.0):
        log.take(event)
    graph.join(GID, 'meddler')      # another client
    clock[0] = callers.LOOKUP_S - 0.01
    graph.timer.callback()
    assert graph.lines == []
    clock[0] = callers.LOOKUP_S
    graph.timer.callback()
    assert graph.lines == [f'refused a change of stiffness from an unknown client (gid '
                           f'{OTHER.hex()}): guard stable: stiffness']
    assert not graph.timer.on
