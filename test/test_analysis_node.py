"""The ``analysis`` node as a real process: online per-trial results, and a bag offline."""

import json

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import RosGraph
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from synthetic_bags import MockPlant, Protocol, write_bag

PLANT = MockPlant(inertia=0.19, damping=0.0, intrinsic_delay_ticks=2)
GRID = Protocol(mode='grid', stiffnesses=(3000.0, 3400.0, 12500.0), dampings=(37.0,),
                max_ticks=300, hold_ticks=60)
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                      reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('node') / 'bag'
    write_bag(path, PLANT, GRID)
    return path


def bag_messages(path):
    """Yield (topic, rclpy message) of the bag in log-time order."""
    with AnyReader([path]) as reader:
        for connection, _, rawdata in reader.messages():
            msg = reader.deserialize(rawdata, connection.msgtype)
            if connection.topic == '/trials':
                yield connection.topic, String(data=msg.data)
            elif connection.topic in ('/joint_states', '/joint_command'):
                out = JointState(name=list(msg.name), position=msg.position.tolist(),
                                 velocity=msg.velocity.tolist(), effort=msg.effort.tolist())
                out.header.stamp.sec = msg.header.stamp.sec
                out.header.stamp.nanosec = msg.header.stamp.nanosec
                yield connection.topic, out


@pytest.mark.ros
def test_online_results_one_per_trial(ros_graph, bag):
    node = ros_graph.start('analysis', params={'threshold': 0.02})
    results = ros_graph.subscribe('trial_results', String, LATCHED)
    publishers = {'/joint_states': ros_graph.publisher('joint_states', JointState, RELIABLE),
                  '/joint_command': ros_graph.publisher('joint_command', JointState, RELIABLE),
                  '/trials': ros_graph.publisher('trials', String, LATCHED)}
    for topic in ('joint_states', 'joint_command', 'trials'):
        ros_graph.wait_for_subscribers(topic)
    events = []
    for count, (topic, msg) in enumerate(bag_messages(bag)):
        publishers[topic].publish(msg)
        if topic == '/trials':
            events.append(json.loads(msg.data))
            finished = sum('trial' in e for e in events)
            # Flow control, as a recorder's pace would give: the node's queues hold one
            # trial, so the next trial is sent once this one's result is out.
            ros_graph.spin_until(lambda n=finished: len(results) >= n, timeout=60.0,
                                 what=f'the result of trial {finished}')
        elif not count % 200:
            ros_graph.spin_for(0.01)
    trials = [e for e in events if 'trial' in e]
    ros_graph.spin_until(lambda: len(results) >= len(trials), timeout=30.0,
                         what=f'{len(trials)} trial results')
    got = {r['trial']: r for r in (json.loads(m.data) for m in results)}
    assert sorted(got) == [e['trial'] for e in trials]
    for event in trials:
        result = got[event['trial']]
        assert result['delay_ticks'] == 2 and result['missing'] == 0
        assert result['Cstar'] == event['Cstar'] and result['verdict'] == event['verdict']
    assert any(r['stable'] for r in got.values()) and not all(r['stable'] for r in got.values())

    def logged():
        return [line for line in node.output().splitlines()
                if 'trial ' in line and ('C* = ' in line or 'not settled' in line)]

    ros_graph.spin_until(lambda: len(logged()) >= len(trials), timeout=10.0,
                         what='one log line per trial')
    ros_graph.stop(node)
    assert len(logged()) == len(trials)


@pytest.mark.ros
def test_offline_bag_parameter_analyzes_and_exits(ros_graph, bag, tmp_path):
    out = tmp_path / 'out'
    process = ros_graph.start('analysis', node=None, expect_exit=True,
                              params={'bag': str(bag), 'out_dir': str(out)})
    assert process.wait(240) == 0, process.tail()
    results = json.loads((out / 'results.json').read_text())
    assert results['plant']['delay_ticks'] == 2 and results['trials_analyzed'] == 3
    assert 'C*_opt = 17' in process.output()


@pytest.mark.ros
def test_offline_missing_bag_fails_with_one_line(tmp_path):
    graph = RosGraph(tmp_path)  # not the fixture: this exit code 2 is the expected outcome
    try:
        process = graph.start('analysis', node=None, expect_exit=True,
                              params={'bag': str(tmp_path / 'nowhere')})
        assert process.wait(60) == 2
        output = process.output()
    finally:
        problems = graph.close()
    assert [p.splitlines()[0] for p in problems] == ['0_analysis exited with code 2']
    assert 'Traceback' not in output
    errors = [line for line in output.splitlines() if 'ERROR' in line]
    assert len(errors) == 1 and 'no such bag' in errors[0]


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_online_node_stops_cleanly_on_ctrl_c(ros_graph):
    process = ros_graph.start('analysis')
    assert ros_graph.stop(process) == 0
    assert 'Traceback' not in process.output()
    assert 'RuntimeError' not in process.output()


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_trial_whose_samples_did_not_all_arrive_is_incomplete_not_judged(ros_graph, bag):
    """As when the node starts after the experiment: never a verdict on samples it missed."""
    messages = list(bag_messages(bag))
    trials = [json.loads(m.data) for t, m in messages if t == '/trials']
    trials = [t for t in trials if 'trial' in t]
    first = trials[0]
    period_ns = round(first['period'] * 1e9)
    lost = range(first['start_ns'], first['start_ns'] + 81 * period_ns)

    def stamp(msg):
        return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec

    node = ros_graph.start('analysis', params={'threshold': 0.02})
    results = ros_graph.subscribe('trial_results', String, LATCHED)
    publishers = {'/joint_states': ros_graph.publisher('joint_states', JointState, RELIABLE),
                  '/joint_command': ros_graph.publisher('joint_command', JointState, RELIABLE),
                  '/trials': ros_graph.publisher('trials', String, LATCHED)}
    for topic in ('joint_states', 'joint_command', 'trials'):
        ros_graph.wait_for_subscribers(topic)
    for count, (topic, msg) in enumerate(messages):
        if topic == '/joint_states' and stamp(msg) in lost:
            continue
        publishers[topic].publish(msg)
        if topic == '/trials' and 'trial' in json.loads(msg.data):
            wanted = len(results) + 1
            ros_graph.spin_until(lambda n=wanted: len(results) >= n, timeout=60.0)
        elif not count % 200:
            ros_graph.spin_for(0.01)
    got = {r['trial']: r for r in (json.loads(m.data) for m in results)}
    assert first['verdict'] == 'settled'                     # the experiment's verdict
    incomplete = got[first['trial']]
    assert incomplete['verdict'] == 'incomplete' and incomplete['missing'] == 81
    assert incomplete['verdict_recorded'] == 'settled'
    assert incomplete['stable'] is None and incomplete['Cstar'] is None
    for trial in trials[1:]:                                 # the others are judged
        result = got[trial['trial']]
        assert result['missing'] == 0 and result['verdict'] == trial['verdict']
        assert result['Cstar'] == trial['Cstar']
    ros_graph.spin_until(lambda: '81 response samples not received, not judged'
                         in node.output(), timeout=10.0)
    assert ros_graph.stop(node) == 0
