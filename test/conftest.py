"""Shared pytest fixtures: ``ros_graph``, a :class:`ros_harness.RosGraph` per test."""

from pathlib import Path
import sys

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from ros_harness import RosGraph  # noqa: E402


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
