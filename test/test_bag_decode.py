"""Reading bags chunk by chunk as numpy columns (haptic_settle.bag.chunks, .decode), bit for bit.

The reference is rosbags: every message deserialized one by one by ``AnyReader``, in
its order.  On the packaged bags (bags/), on synthetic bags with one and seven joints,
in a namespace beside a broadcaster, ``ros2 bag record``-style, sqlite3, and on a bag
whose chunks mix layouts, byte orders and a damaged message, the analysis' reader must
hand its sink exactly what the reference gives, and the trials cut from columns must be
those cut one message at a time.
"""

import json
import math
from pathlib import Path
import struct

from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.chunks import chunk_messages
from haptic_settle.bag.reader import stream_bag
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores
from synthetic_bags import Layout, MockPlant, Protocol, write_bag

BAGS = Path(__file__).resolve().parent.parent / 'bags'
PLANT = MockPlant(inertia=0.19, damping=0.0, intrinsic_delay_ticks=2)
GRID = Protocol(mode='grid', stiffnesses=(2000.0, 4000.0), dampings=(20.0, 30.0),
                added_delays_ticks=(0, 1), max_ticks=400, hold_ticks=60)
SEVEN = ('j', 'joint2', 'a_longer_joint_name', 'wrist', 'joint5', 'abc', 'elbow_joint')
STORE = get_typestore(Stores.ROS2_JAZZY)
JOINT_STATE = 'sensor_msgs/msg/JointState'


def bits(value) -> bytes:
    return struct.pack('<d', value)


class Calls:
    """A sink that keeps every call, values as their bits (no ``samples``: one by one)."""

    def __init__(self):
        self.calls = []

    def state(self, stamp_ns, position, velocity, effort):
        self.calls.append(('state', stamp_ns, bits(position), bits(velocity), bits(effort)))

    def command(self, stamp_ns, effort):
        self.calls.append(('command', stamp_ns, bits(effort)))

    def event(self, data):
        self.calls.append(('event', data))


class ColumnCalls(Calls):
    """The same, taking runs of samples as columns and counting their rows."""

    def __init__(self):
        super().__init__()
        self.rows = 0

    def samples(self, block):
        self.rows += len(block.stamp_ns) + len(block.command_stamp_ns)
        block.replay(self)


def reference(path, topics, joint=None):
    """Return the calls of the messages of ``topics``, deserialized one by one by rosbags.

    ``topics`` maps ``joint_states``, ``joint_command``, ``trials`` to the bag's topics.
    Messages that do not deserialize are left out and counted; returns the calls and
    that count.
    """
    calls, skipped, index = [], 0, None
    kinds = {topic: key for key, topic in topics.items()}
    with AnyReader([Path(path)]) as reader:
        connections = [c for c in reader.connections if c.topic in kinds]
        for connection, _, raw in reader.messages(connections):
            try:
                msg = reader.deserialize(raw, connection.msgtype)
            except Exception:
                skipped += 1
                continue
            kind = kinds[connection.topic]
            if kind == 'trials':
                calls.append(('event', msg.data))
                continue
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            names = list(msg.name)
            if kind == 'joint_states':
                if index is None:
                    index = names.index(joint) if joint else 0
                calls.append(('state', stamp, *(
                    bits(getattr(msg, key)[index] if index < len(getattr(msg, key))
                         else math.nan) for key in ('position', 'velocity', 'effort'))))
            else:
                i = names.index(joint) if joint in names else 0
                if i < len(msg.effort):
                    calls.append(('command', stamp, bits(msg.effort[i])))
    return calls, skipped


def topics_of(namespace=''):
    return {key: f'{namespace}/{key}' for key in ('joint_states', 'joint_command', 'trials')}


@pytest.fixture(scope='module')
def synthetic(tmp_path_factory):
    """Synthetic bags: name -> (path, topics, joint, read as columns)."""
    root = tmp_path_factory.mktemp('decode')
    bags = {}
    for name, kwargs, joint, columns in [
        ('one joint', {}, None, True),
        ('seven joints', {'layout': Layout(joints=SEVEN, active='joint5')}, 'joint5', True),
        ('namespace and broadcaster', {'layout': Layout(
            joints=SEVEN, active='wrist', namespace='/lwr', broadcaster=True)}, 'wrist', True),
        ('record style', {'style': 'record', 'layout': Layout(joints=SEVEN, active='abc')},
         'abc', None),
        ('sqlite3', {'storage': 'sqlite3', 'layout': Layout(joints=SEVEN, active='j')}, 'j',
         False),
    ]:
        write_bag(root / name.replace(' ', '_'), PLANT, GRID, **kwargs)
        namespace = kwargs['layout'].namespace if 'layout' in kwargs else ''
        bags[name] = (root / name.replace(' ', '_'), topics_of(namespace), joint, columns)
    return bags


PACKAGED = {'lwr_d2_small': (BAGS / 'lwr_d2_small', topics_of(), None, True),
            'lwr_d2_damped': (BAGS / 'lwr_d2_damped', topics_of(), None, True)}
NAMES = [*PACKAGED, 'one joint', 'seven joints', 'namespace and broadcaster', 'record style',
         'sqlite3']


def bag_case(name, synthetic):
    return PACKAGED[name] if name in PACKAGED else synthetic[name]


@pytest.mark.parametrize('name', NAMES)
def test_the_reader_hands_the_sink_what_rosbags_deserializes(synthetic, name):
    path, topics, joint, columns = bag_case(name, synthetic)
    expected, skipped = reference(path, topics, joint)
    sink = ColumnCalls()
    progress = []
    report = stream_bag(path, sink, topics=topics, joint=joint,
                        progress=lambda done, total: progress.append(done))
    assert skipped == report.skipped_messages == 0 and report.problems == []
    assert sink.calls == expected
    assert report.messages == report.expected_messages == progress[-1]
    assert progress == sorted(progress)
    samples = sum(call[0] != 'event' for call in expected)
    if columns is True:          # every sample was read as a column, none one by one
        assert sink.rows == samples
    elif columns is False:
        assert sink.rows == 0
    plain = Calls()              # a sink without ``samples`` gets the same, one by one
    stream_bag(path, plain, topics=topics, joint=joint)
    assert plain.calls == expected


def assert_same_cut(got: TrialCutter, trials, expected: TrialCutter, expected_trials):
    assert len(trials) == len(expected_trials) > 0
    for a, b in zip(trials, expected_trials, strict=True):
        assert a.event == b.event and a.first_tick == b.first_tick and a.onset == b.onset
        for key in ('position', 'velocity', 'effort', 'command'):
            assert getattr(a, key).tobytes() == getattr(b, key).tobytes(), key
    for key in ('skipped', 'dropped_samples', 'bad_events', 'without_response', 'notes'):
        assert getattr(got, key) == getattr(expected, key), key


@pytest.mark.parametrize('max_buffer', [None, 2000, 700], ids=['default', 'overflow',
                                                               'small buffer'])
@pytest.mark.parametrize('name', ['lwr_d2_small', 'lwr_d2_damped', 'seven joints'])
def test_trials_cut_from_columns_are_those_cut_one_message_at_a_time(synthetic, name,
                                                                     max_buffer):
    path, topics, joint, _ = bag_case(name, synthetic)
    options = {} if max_buffer is None else {'max_buffer': max_buffer}
    cutter = TrialCutter(**options)
    stream_bag(path, cutter, topics=topics, joint=joint)
    trials = cutter.pop_ready() + cutter.finish()
    one_by_one = TrialCutter(**options)
    for kind, *values in reference(path, topics, joint)[0]:
        if kind == 'event':
            one_by_one.event(values[0])
        else:
            getattr(one_by_one, kind)(values[0], *(struct.unpack('<d', v)[0]
                                                   for v in values[1:]))
    assert_same_cut(cutter, trials, one_by_one, one_by_one.pop_ready() + one_by_one.finish())
    if max_buffer is not None and name == 'lwr_d2_small':
        assert cutter.dropped_samples > 0


@pytest.mark.parametrize('name', [*PACKAGED, 'seven joints', 'namespace and broadcaster'])
def test_chunks_hold_what_rosbags_reads(synthetic, name):
    path = bag_case(name, synthetic)[0]
    with AnyReader([path]) as reader:
        for storage in reader.readers[0].storage.storages:
            channels = {c.id: c for c in storage.connections}
            got = [(batch.channels[int(channel)].topic, int(log_time), batch.data(i))
                   for batch in chunk_messages(storage, channels)
                   for i, (channel, log_time) in enumerate(zip(batch.channel, batch.log_time,
                                                               strict=True))]
            expected = [(c.topic, log_time, bytes(data))
                        for c, log_time, data in storage.messages(storage.connections)]
            assert got == expected and len(got) > 1000


def joint_state(stamp_ns, names, values, frame_id='', little=True):
    types = STORE.types
    msg = types[JOINT_STATE](
        header=types['std_msgs/msg/Header'](stamp=types['builtin_interfaces/msg/Time'](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
            frame_id=frame_id),
        name=list(names), position=np.asarray(values[0], dtype=np.float64),
        velocity=np.asarray(values[1], dtype=np.float64),
        effort=np.asarray(values[2], dtype=np.float64))
    return bytes(STORE.serialize_cdr(msg, JOINT_STATE, little_endian=little))


def write_mixed_bag(path):
    """One chunk of states in four layouts, both byte orders, one damaged, and commands.

    The fifth layout (a frame of its own, ticks 500 to 509) is one more than the reader
    tries per chunk: its states go one by one.
    """
    rng = np.random.default_rng(26)
    text = STORE.types['std_msgs/msg/String']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(topic, msgtype, typestore=STORE)
                       for topic, msgtype in (('/joint_states', JOINT_STATE),
                                              ('/joint_command', JOINT_STATE),
                                              ('/trials', 'std_msgs/msg/String'))}
        for tick in range(600):
            stamp = 1_000_000_000 + tick * 1_000_000
            values = rng.standard_normal((3, 7))
            if tick < 200:
                raw = joint_state(stamp, ('joint5',), values[:, :1])
            elif tick < 300:
                raw = joint_state(stamp, ('joint5', 'other'), values[:, :2], frame_id='world')
            elif tick % 50 == 7:
                raw = joint_state(stamp, ('joint5',), values[:, :1], little=False)
            elif 500 <= tick < 510:
                raw = joint_state(stamp, ('joint5',), values[:, :1], frame_id='tool')
            else:
                raw = joint_state(stamp, ('joint5',), values[:, :1])
            if tick == 450:     # the name's NUL lost: rosbags refuses it
                raw = raw.replace(b'joint5\x00', b'joint5x')
            writer.write(connections['/joint_states'], stamp, raw)
            writer.write(connections['/joint_command'], stamp,
                         joint_state(stamp, ('joint5',), ([], [], values[2, :1])))
            if tick % 150 == 0:
                writer.write(connections['/trials'], stamp, STORE.serialize_cdr(
                    text(data=json.dumps({'event': 'tick', 'tick': tick})),
                    'std_msgs/msg/String'))


def test_mixed_layouts_byte_orders_and_a_damaged_message_read_as_rosbags_reads_them(tmp_path):
    path = tmp_path / 'mixed'
    write_mixed_bag(path)
    topics = topics_of()
    expected, skipped = reference(path, topics, 'joint5')
    sink = ColumnCalls()
    report = stream_bag(path, sink, topics=topics, joint='joint5')
    assert sink.calls == expected
    assert skipped == report.skipped_messages == 1
    assert report.problems == ['1 /joint_states messages (sensor_msgs/msg/JointState) cannot be '
                               'decoded (Missing string terminator at offset 30.): left out']
    one_by_one = len([tick for tick in range(500, 510) if tick % 50 != 7])   # frame 'tool'
    assert sink.rows == sum(call[0] != 'event' for call in expected) - one_by_one
