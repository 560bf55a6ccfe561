"""Tests of the ROS test harness itself, with the tiny node test/harness_node.py."""

from pathlib import Path
import re
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET

import pytest
from ros_harness import (
    DOMAIN_IDS,
    DomainLease,
    format_parameter,
    HarnessError,
    live_group_members,
    RosGraph,
)
from std_msgs.msg import String

TEST_DIR = Path(__file__).parent
NODE = str(TEST_DIR / 'harness_node.py')


def start_tiny(graph, *args, **kwargs):
    return graph.start(sys.executable, NODE, *args, node='harness_node', **kwargs)


@pytest.fixture
def bare_graph(tmp_path):
    """Yield a RosGraph whose problems the test inspects itself."""
    graph = RosGraph(tmp_path)
    yield graph
    graph.close()


@pytest.mark.ros
def test_discovery_topics_and_parameters(ros_graph):
    start_tiny(ros_graph)
    endpoints = ros_graph.wait_for_publishers('chatter')
    assert [(e.node_name, e.topic_type) for e in endpoints] == [
        ('harness_node', 'std_msgs/msg/String')]
    messages = ros_graph.subscribe('chatter', String)
    ros_graph.spin_until(lambda: len(messages) >= 3)
    assert messages[-1].data.startswith('hello ')

    assert [r.successful for r in ros_graph.set_parameters('harness_node',
                                                           {'greeting': 'hi'})] == [True]
    ros_graph.spin_until(lambda: messages[-1].data.startswith('hi '), what='new greeting')
    refused = ros_graph.set_parameters('harness_node', {'greeting': ''})
    assert not refused[0].successful and 'empty' in refused[0].reason
    assert ros_graph.get_parameters('harness_node', ['greeting']) == {'greeting': 'hi'}
    with pytest.raises(HarnessError, match='not declared'):
        ros_graph.get_parameters('harness_node', ['greeting', 'no_such_parameter'])


@pytest.mark.ros
def test_probe_publishes_to_a_node(ros_graph):
    # The tiny node does not subscribe; a second probe-side check: our own publisher is
    # seen by discovery as a publisher of the topic, with the probe as its node.
    ros_graph.publisher('probe_topic', String)
    endpoints = ros_graph.wait_for_publishers('probe_topic')
    assert endpoints[0].node_name == 'harness_probe'


@pytest.mark.ros
def test_discovery_wait_times_out_for_an_absent_node(bare_graph):
    start_tiny(bare_graph)
    with pytest.raises(HarnessError, match='timed out .* node /no_such_node'):
        bare_graph.wait_for_node('no_such_node', timeout=1.0)
    assert bare_graph.close() == []


@pytest.mark.ros
def test_clean_stop_on_sigint(bare_graph):
    process = start_tiny(bare_graph)
    assert bare_graph.stop(process) == 0
    assert not process.running()
    assert bare_graph.close() == []


@pytest.mark.ros
@pytest.mark.parametrize(('code', 'problem'), [(130, None), (3, 'exited with code 3')])
def test_exit_code_after_sigint(bare_graph, code, problem):
    """130 (interrupted, 128 + SIGINT) is a clean stop too; other non-zero codes are not."""
    start_tiny(bare_graph, '--exit-code', str(code))
    assert [problem in p for p in bare_graph.close()] == ([] if problem is None else [True])


@pytest.mark.ros
def test_crashing_node_fails_the_check(bare_graph):
    process = bare_graph.start(sys.executable, NODE, '--crash-after', '0.2', node=None)
    with pytest.raises(HarnessError, match='died unexpectedly'):
        bare_graph.spin_until(lambda: False, timeout=30.0)
    assert process.returncode == 1
    (problem,) = bare_graph.close()
    assert 'died unexpectedly (exit code 1)' in problem
    assert 'printed a Python traceback' in problem
    assert 'crashed on purpose' in problem


@pytest.mark.ros
def test_node_that_exits_by_itself(bare_graph):
    unexpected = bare_graph.start(sys.executable, NODE, '--exit-after', '0.2', node=None)
    expected = bare_graph.start(sys.executable, NODE, '--exit-after', '0.2', node=None,
                                expect_exit=True)
    assert expected.wait(20.0) == 0
    assert unexpected.wait(20.0) == 0
    problems = bare_graph.close()
    assert len(problems) == 1 and problems[0].startswith(f'{unexpected.label} died')


@pytest.mark.ros
def test_traceback_on_shutdown_fails_the_check(bare_graph):
    start_tiny(bare_graph, '--traceback-on-shutdown')
    (problem,) = bare_graph.close()
    assert 'printed a Python traceback' in problem


@pytest.mark.ros
@pytest.mark.parametrize(('ignored', 'ended_by', 'stacks'), [
    (['SIGINT'], 'SIGTERM', False),
    (['SIGINT', 'SIGTERM'], 'SIGKILL', False),
    (['SIGINT', 'SIGTERM'], 'SIGKILL', True),
])
def test_teardown_ends_a_node_that_ignores_signals(bare_graph, ignored, ended_by, stacks):
    """A node that can print its stacks is asked to before SIGTERM; the problem shows them."""
    process = start_tiny(bare_graph, *[a for s in ignored for a in ('--ignore', s)],
                         *(['--stacks'] if stacks else []))
    bare_graph.spin_until(lambda: 'up' in process.stdout(), what='the node up')
    bare_graph.sigint_timeout = bare_graph.sigterm_timeout = 1.0
    (problem,) = bare_graph.close()
    assert f'did not stop on SIGINT; ended by {ended_by}' in problem
    assert ('(most recent call first)' in problem and 'in main' in problem) == stacks, problem
    assert not process.running()


@pytest.mark.ros
@pytest.mark.parametrize(('child_args', 'expected'), [
    ([], None),
    (['--ignore', 'SIGINT'], 'did not stop on SIGINT; ended by SIGTERM'),
])
def test_teardown_ends_the_whole_group_of_a_wrapper(bare_graph, child_args, expected):
    """A ``ros2 run``-style wrapper ignores SIGTERM; its child must still be ended."""
    wrapper = start_tiny(bare_graph, '--wrap', *child_args)
    child_pid = int(bare_graph.spin_until(
        lambda: (found := re.search(r'child pid (\d+)', wrapper.stdout())) and found[1]))
    if expected:
        bare_graph.sigint_timeout = 1.0
    problems = bare_graph.close()
    assert [expected in p for p in problems] == ([] if expected is None else [True])
    assert not wrapper.running()
    assert child_pid not in live_group_members(wrapper.pid)


@pytest.mark.ros
def test_processes_run_in_their_domain_and_tmp_dirs(ros_graph, tmp_path):
    process = start_tiny(ros_graph)
    environ = Path(f'/proc/{process.pid}/environ').read_bytes().split(b'\0')
    assert f'ROS_DOMAIN_ID={ros_graph.domain_id}'.encode() in environ
    assert b'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in environ
    assert f'ROS_LOG_DIR={tmp_path / "ros_log"}'.encode() in environ
    assert Path(f'/proc/{process.pid}/cwd').resolve() == tmp_path.resolve()
    assert ros_graph.domain_id in DOMAIN_IDS


def test_domain_ids_are_unique_across_processes():
    holders = [subprocess.Popen(
        [sys.executable, '-c', textwrap.dedent(f"""
            import sys
            sys.path.insert(0, {str(TEST_DIR)!r})
            from ros_harness import DomainLease
            lease = DomainLease()
            print(lease.domain_id, flush=True)
            sys.stdin.read()
        """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) for _ in range(8)]
    try:
        own = [DomainLease() for _ in range(3)]
        ids = [int(h.stdout.readline()) for h in holders] + [lease.domain_id for lease in own]
    finally:
        for holder in holders:
            holder.communicate('', timeout=30)
    assert len(set(ids)) == len(ids) == 11
    assert set(ids) <= set(DOMAIN_IDS)
    for lease in own:
        lease.release()


def test_domain_lease_is_exclusive_until_released(tmp_path):
    first = DomainLease(ids=[7], lock_dir=tmp_path)
    with pytest.raises(HarnessError, match='no free ROS_DOMAIN_ID'):
        DomainLease(ids=[7], lock_dir=tmp_path)
    first.release()
    again = DomainLease(ids=[7], lock_dir=tmp_path)
    assert again.domain_id == 7
    again.release()


@pytest.mark.ros
def test_a_node_process_keeps_the_domain_until_it_ends(bare_graph):
    """A leaked node would keep its domain busy, so no later test shares it."""
    process = start_tiny(bare_graph, '--ignore', 'SIGINT', '--ignore', 'SIGTERM')
    bare_graph.sigint_timeout = bare_graph.sigterm_timeout = 1.0
    bare_graph._lease.release()
    with pytest.raises(HarnessError):
        DomainLease(ids=[bare_graph.domain_id])
    bare_graph.close()
    assert not process.running()
    DomainLease(ids=[bare_graph.domain_id]).release()


@pytest.mark.ros
def test_nodes_die_with_a_test_process_that_is_killed(tmp_path):
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(TEST_DIR)!r})
        from ros_harness import RosGraph
        graph = RosGraph({str(tmp_path)!r})
        process = graph.start(sys.executable, {NODE!r}, node='harness_node')
        print(process.pid, flush=True)
        os._exit(0)  # no teardown at all
    """)
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            timeout=120)
    pid = int(result.stdout)
    deadline = time.monotonic() + 10.0
    while live_group_members(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert live_group_members(pid) == []


def test_format_parameter():
    assert [format_parameter(v) for v in (True, 3, 0.001, 'lockstep', '', [1.0, 2.5])] == [
        'true', '3', '0.001', 'lockstep', "''", '[1.0, 2.5]']


@pytest.mark.ros
def test_fixture_fails_tests_of_misbehaving_nodes(tmp_path):
    """The ros_graph fixture turns a node crash into a test error, and requires the mark."""
    (tmp_path / 'conftest.py').write_text(
        f'import sys\nsys.path.insert(0, {str(TEST_DIR)!r})\n'
        + (TEST_DIR / 'conftest.py').read_text())
    (tmp_path / 'pytest.ini').write_text('[pytest]\nmarkers =\n    ros: ROS\n')
    (tmp_path / 'test_inner.py').write_text(textwrap.dedent(f"""
        import sys
        import time

        import pytest

        @pytest.mark.ros
        def test_clean(ros_graph):
            ros_graph.start(sys.executable, {NODE!r}, node='harness_node')

        @pytest.mark.ros
        def test_crash(ros_graph):
            ros_graph.start(sys.executable, {NODE!r}, '--crash-after', '0.1', node=None)
            time.sleep(3)

        def test_unmarked(ros_graph):
            pass
    """))
    result = subprocess.run(
        [sys.executable, '-m', 'pytest', '-p', 'no:cacheprovider', '--junitxml=out.xml',
         'test_inner.py'], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    outcomes = {}
    for case in ET.parse(tmp_path / 'out.xml').iter('testcase'):
        outcomes[case.get('name')] = [child.tag for child in case
                                      if child.tag in ('failure', 'error', 'skipped')]
    assert outcomes == {'test_clean': [], 'test_crash': ['error'],
                        'test_unmarked': ['error']}, result.stdout
    assert result.returncode == 1
