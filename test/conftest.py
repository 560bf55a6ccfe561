"""Shared pytest fixtures (``ros_graph``, a :class:`ros_harness.RosGraph` per test) and hooks.

``make test`` runs the suite in three passes (the Makefile): in the background under
``SCHED_IDLE``, the tests that start no ROS process and need no timely CPU; meanwhile the
``serial`` tests alone, one at a time, without xdist; then the ``ros`` and ``foreground`` tests on
pytest-xdist workers (``-n``), each node test on a ROS_DOMAIN_ID of its own (a file lock,
ros_harness.DomainLease).  A ``serial`` test times the loop, holds SCHED_FIFO, or makes its
own CPU load: it must not share the machine with other tests (a ``SCHED_IDLE`` process gets
only the CPU no other wants).  A ``foreground`` test bounds or measures wall-clock time, or
sets the scheduler: it must not wait behind the others for the CPU, nor start under
``SCHED_IDLE``.  No example of a property-based test has a deadline:
timings belong in bench/, not in tests.  Under xdist the tests of a file that defines a
module-scoped fixture run on one worker (:class:`ModuleFixtureScheduling`), and the workers
take the ``slow`` tests first, then the other ``ros`` ones, so no worker is left with a long
test at the end while the others idle.
"""

import os
from pathlib import Path
import re
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')  # before numpy: haptic_settle/__init__.py

from hypothesis import settings  # noqa: E402
import pytest  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))

from ros_harness import RosGraph  # noqa: E402
from xdist.scheduler import LoadScopeScheduling  # noqa: E402

settings.register_profile('haptic_settle', deadline=None)
settings.load_profile('haptic_settle')

XDIST_WORKER = 'PYTEST_XDIST_WORKER'
"""Set by pytest-xdist in each of its worker processes."""


def _start_order(item):
    """0 for a ``slow`` test, 1 for another ``ros`` one, 2 for the rest."""
    if item.get_closest_marker('slow') is not None:
        return 0
    return 1 if item.get_closest_marker('ros') is not None else 2


MODULE_FIXTURE = re.compile(r"@pytest\.fixture\(scope='module'")


class ModuleFixtureScheduling(LoadScopeScheduling):
    """xdist's ``loadgroup``, the groups being the files that define a module-scoped fixture.

    Such a file's tests run on one worker, so its fixture (a bag, a run, a build made once
    per module) is made once, not once per worker; every other test is a unit of its own.
    (xdist 3.8 groups by ``xdist_group`` marks through ``item._nodeid``, which pytest 9's
    ``nodeid`` no longer reads: the marks would not reach the scheduler.)
    """

    def __init__(self, config, log=None):
        super().__init__(config, log)
        self._root = config.rootpath
        self._grouped = {}

    def _split_scope(self, nodeid):
        path = nodeid.split('::', 1)[0]
        if path not in self._grouped:
            source = self._root / path
            self._grouped[path] = source.is_file() and bool(
                MODULE_FIXTURE.search(source.read_text()))
        return path if self._grouped[path] else nodeid


class XdistScheduling:
    """The plugin giving ``--dist loadgroup`` its :class:`ModuleFixtureScheduling`."""

    @pytest.hookimpl(tryfirst=True)
    def pytest_xdist_make_scheduler(self, config, log):
        if config.getvalue('dist') == 'loadgroup':
            return ModuleFixtureScheduling(config, log)
        return None


def pytest_configure(config):
    """Register :class:`XdistScheduling` where xdist is (its hook is unknown otherwise)."""
    if config.pluginmanager.hasplugin('xdist'):
        config.pluginmanager.register(XdistScheduling(), 'haptic_settle_xdist_scheduling')


PASS_MARKERS = ('ros', 'foreground', 'serial')
"""The markers by whose text in a file (``mark.<name>``) make test picks the files of a pass."""


def _unfound_markers(items):
    """Return a line per test marked for a pass whose file lacks the marker's text."""
    texts, found = {}, []
    for item in items:
        path = item.path
        for name in PASS_MARKERS:
            if item.get_closest_marker(name) is None:
                continue
            if path not in texts:
                texts[path] = path.read_text()
            if f'mark.{name}' not in texts[path]:
                found.append(f'{item.nodeid}: marked {name}, but its file has no "mark.{name}"')
    return found


def pytest_collection_modifyitems(config, items):
    """Check the pass markers; under xdist order the tests longest kind first.

    ``make test`` collects in its ROS and serial passes only the files that hold
    ``mark.ros``, ``mark.foreground`` or ``mark.serial`` (collecting the 90 files costs each
    process 5 s): a test marked otherwise (a marker from a variable of another module) would
    not run, so the collection refuses it.  The sort is stable: alike on every worker.
    """
    unfound = _unfound_markers(items)
    if unfound:
        raise pytest.UsageError('\n'.join(unfound))
    if os.environ.get(XDIST_WORKER):
        items.sort(key=_start_order)


def pytest_runtest_setup(item):
    """Refuse to run a ``serial`` test beside others (on an xdist worker)."""
    if os.environ.get(XDIST_WORKER) and item.get_closest_marker('serial') is not None:
        pytest.fail('a serial test runs alone: run it without -n (make test runs the serial '
                    'tests in a pass of their own, -m serial)', pytrace=False)


@pytest.fixture
def ros_graph(request, tmp_path):
    """Yield a RosGraph on a domain of its own; fail the test if a node misbehaved.

    The test must be marked ``@pytest.mark.ros``.  At teardown every process group is
    ended; a node that died unexpectedly, did not stop cleanly on SIGINT, or printed a
    traceback fails the test (reported as an error in teardown, with the output's tail).
    """
    if request.node.get_closest_marker('ros') is None:
        pytest.fail('a test that uses ros_graph must be marked @pytest.mark.ros')
    graph = RosGraph(tmp_path)
    yield graph
    problems = graph.close()
    if problems:
        pytest.fail('\n\n'.join(problems), pytrace=False)


@pytest.fixture
def quiet_ros_graph(request, tmp_path):
    """Yield a RosGraph on a domain no other participant is seen on (checked for 1.5 s).

    For tests that reason about every participant of the domain (a foreign participant,
    nodes that learn each other by name): a process started by hand on a leased domain
    (outside the harness' leases) would answer their services too.  Up to 5 domains are
    tried.
    """
    if request.node.get_closest_marker('ros') is None:
        pytest.fail('a test that uses quiet_ros_graph must be marked @pytest.mark.ros')
    for attempt in range(5):
        graph = RosGraph(tmp_path / f'domain{attempt}')
        graph.spin_for(1.5)
        others = sorted(set(graph.probe.get_node_names_and_namespaces())
                        - {('harness_probe', '/')})
        if not others:
            break
        graph.close()
    else:
        pytest.fail(f'no quiet ROS_DOMAIN_ID in 5 tries (last: {graph.domain_id}, '
                    f'nodes {others})', pytrace=False)
    yield graph
    problems = graph.close()
    if problems:
        pytest.fail('\n\n'.join(problems), pytrace=False)
