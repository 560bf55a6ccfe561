"""The experiment's loop keeping (haptic_settle.nodes.loop_keeper): a lost answer is not a stall.

A service answer is a message like any other: across a network link that drops, or to a
client the server has not matched yet, it can be lost.  Every request of the loop keeper
(reading the loop at start, restoring a sidecar at start, restoring on the way out) is
sent again while unanswered.  The node, its clients and its executor are fakes here
whose answers the test loses on purpose; the requests and the guard's bookkeeping are
the real ones.
"""

import time

from haptic_settle.experiment.actions import DELAY, DRIVER, WALL
from haptic_settle.experiment.restore import load, save, sidecar_path
from haptic_settle.nodes import loop_keeper
from haptic_settle.nodes.loop_keeper import LoopKeeper
import pytest
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.task import Future

pytestmark = pytest.mark.foreground  # the fake executor sleeps; the restores are timed

FOUND = {WALL: {'stiffness': 50.0, 'damping': 3.0, 'setpoint': 0.01},
         DELAY: {'delay_ticks': 1}}
RESEND_S = 0.1


class FakeClient:
    """A service client whose first ``lose`` answers never come."""

    def __init__(self, service, server, lose):
        self.service, self.server, self.lose = service, server, lose
        self.requests = []

    def service_is_ready(self):
        return True

    def call_async(self, request):
        self.requests.append(request)
        future = Future()
        if len(self.requests) > self.lose:
            self.server.pending.append((future, self.server.answer(self.service, request)))
        return future


class FakeServers:
    """The loop nodes' parameter services: their values, their answers (at the next spin)."""

    def __init__(self):
        self.values = {node: dict(values) for node, values in FOUND.items()}
        self.pending = []

    def answer(self, service, request):
        node = service.split('/')[0]
        if isinstance(request, GetParameters.Request):
            return GetParameters.Response(values=[
                Parameter(name, value=self.values[node][name]).to_parameter_msg().value
                for name in request.names])
        for parameter in request.parameters:
            self.values[node][parameter.name] = parameter_value_to_python(parameter.value)
        return SetParameters.Response(results=[SetParametersResult(successful=True)
                                               for _ in request.parameters])

    def deliver(self):
        pending, self.pending = self.pending, []
        for future, response in pending:
            future.set_result(response)


class FakeLogger:
    """The node's logger: the lines it was given."""

    def __init__(self):
        self.lines = []

    def info(self, line):
        self.lines.append(line)

    warning = error = info


class FakeExecutor:
    """The node's executor: a spin delivers the answers due."""

    def __init__(self, servers):
        self.servers = servers

    def spin_until_future_complete(self, future, timeout_sec):
        time.sleep(timeout_sec / 5)
        self.servers.deliver()


class FakeNode:
    """What the loop keeper uses of the experiment node."""

    def __init__(self, lose):
        self.servers = FakeServers()
        self.lose = lose
        self.clients = {}
        self.logger = FakeLogger()
        self.executor = FakeExecutor(self.servers)

    def create_client(self, srv_type, service):
        client = FakeClient(service, self.servers, self.lose.get(service, 0))
        self.clients[service] = client
        return client

    def get_logger(self):
        return self.logger


def keeper(tmp_path, lose, timeout=10.0):
    """Return the node and a LoopKeeper on it; ``lose``: service -> answers lost first."""
    node = FakeNode(lose)
    set_clients = {target: node.create_client(SetParameters, f'{target}/set_parameters')
                   for target in (WALL, DELAY, DRIVER)}
    failures = []
    kept = LoopKeeper(node, set_clients, {t: t for t in (WALL, DELAY, DRIVER)},
                      sidecar_path(tmp_path / 'bag'), timeout, failures.append, RESEND_S)
    return node, kept, failures


def prepare(node, kept, seconds=5.0):
    """Call ``prepare`` as the node's housekeeping does until it says ready (or time)."""
    deadline = time.monotonic() + seconds
    while not kept.prepare():
        assert time.monotonic() < deadline, node.logger.lines
        time.sleep(0.01)
        node.servers.deliver()


def requests(node, service):
    return node.clients[service].requests


def test_a_lost_read_at_start_is_asked_again(tmp_path):
    node, kept, failures = keeper(tmp_path, {f'{WALL}/get_parameters': 1,
                                             f'{DELAY}/get_parameters': 2})
    prepare(node, kept)
    assert failures == [] and kept.guard.found == FOUND
    assert len(requests(node, f'{WALL}/get_parameters')) >= 2
    assert len(requests(node, f'{DELAY}/get_parameters')) >= 3
    assert load(kept.guard.sidecar) == FOUND


def test_a_lost_restore_at_start_is_sent_again(tmp_path):
    save(sidecar_path(tmp_path / 'bag'), FOUND)            # left by a killed experiment
    node, kept, failures = keeper(tmp_path, {f'{WALL}/set_parameters': 2})
    node.servers.values[WALL] = {'stiffness': 900.0, 'damping': 9.0, 'setpoint': -0.2}
    prepare(node, kept)
    assert failures == [] and node.servers.values == FOUND
    assert len(requests(node, f'{WALL}/set_parameters')) >= 3


def test_a_lost_restore_on_the_way_out_is_sent_again(tmp_path):
    node, kept, _ = keeper(tmp_path, {f'{WALL}/set_parameters': 1,
                                      f'{DELAY}/set_parameters': 2})
    prepare(node, kept)
    node.servers.values[WALL].update(stiffness=2500.0, setpoint=-0.006)   # a trial's
    node.servers.values[DELAY]['delay_ticks'] = 3
    kept.restore()
    assert node.servers.values == FOUND
    assert any(line.startswith('loop restored as found') for line in node.logger.lines)
    assert not kept.guard.sidecar.exists()
    wall = requests(node, f'{WALL}/set_parameters')
    assert len(wall) == 2 and wall[0] is not wall[1]
    assert [p.name for p in wall[1].parameters] == ['stiffness', 'damping', 'setpoint']
    assert len(requests(node, f'{DELAY}/set_parameters')) == 3


def test_a_restore_never_answered_gives_up_and_keeps_the_sidecar(tmp_path, monkeypatch):
    monkeypatch.setattr(loop_keeper, 'EXIT_TIMEOUT_S', 0.5)
    node, kept, _ = keeper(tmp_path, {f'{WALL}/set_parameters': 10**6})
    prepare(node, kept)
    began = time.monotonic()
    kept.restore()
    assert time.monotonic() - began < 2.0
    assert len(requests(node, f'{WALL}/set_parameters')) >= 3    # every RESEND_S
    assert any('loop NOT restored (no answer)' in line for line in node.logger.lines)
    assert load(kept.guard.sidecar) == FOUND
