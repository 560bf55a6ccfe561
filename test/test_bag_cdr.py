"""The CDR reads of haptic_settle.bag.cdr against rosbags' deserializer, bit for bit.

Every message type and joint count the package writes or reads: ``sensor_msgs/JointState``
with 1 and 7 joints (names of every string padding, frames, empty arrays, both byte
orders) and ``std_msgs/Float64MultiArray`` with 1 and 7 entries, with and without
``layout.dim``; values drawn as random bit patterns (NaN payloads, infinities, -0.0,
subnormals).
"""

import math
import random
import struct

from haptic_settle.bag.cdr import (
    float64_array,
    joint_state_fields,
    joint_state_names,
    joint_state_picked,
    JointStateLayout,
    raw_stamp_ns,
)
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores

STORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = STORE.types
JOINT_STATE = 'sensor_msgs/msg/JointState'
ARRAY = 'std_msgs/msg/Float64MultiArray'
#: Names of 1 to 19 characters: a CDR string of every length modulo 4 (with its NUL).
NAMES = {0: (), 1: ('joint5',),
         7: ('j', 'joint2', 'a_longer_joint_name', 'wrist', 'joint5', 'abc', 'elbow_joint')}
SPECIAL = [0.0, -0.0, math.inf, -math.inf, 5e-324, -1.5,
           struct.unpack('<d', struct.pack('<Q', 0x7FF8_0000_0000_0123))[0]]  # a NaN payload
RNG = random.Random(26)


def bits(value) -> bytes:
    return struct.pack('<d', value)


def random_values(count: int) -> np.ndarray:
    """Random float64 bit patterns, the first ones special values."""
    values = np.array([RNG.getrandbits(64) for _ in range(count)], dtype=np.uint64)
    values = values.view(np.float64).copy()
    values[:min(count, len(SPECIAL))] = SPECIAL[:count]
    RNG.shuffle(values)
    return values


def joint_state(names, arrays, sec=12, nanosec=345_678_901, frame_id='', little=True):
    msg = TYPES[JOINT_STATE](
        header=TYPES['std_msgs/msg/Header'](
            stamp=TYPES['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
            frame_id=frame_id),
        name=list(names), **{key: np.asarray(value, dtype=np.float64)
                             for key, value in arrays.items()})
    return bytes(STORE.serialize_cdr(msg, JOINT_STATE, little_endian=little))


def float64_multi_array(data, dims=(), little=True):
    dim = TYPES['std_msgs/msg/MultiArrayDimension']
    msg = TYPES[ARRAY](layout=TYPES['std_msgs/msg/MultiArrayLayout'](
        dim=[dim(label=label, size=size, stride=stride) for label, size, stride in dims],
        data_offset=0), data=np.asarray(data, dtype=np.float64))
    return bytes(STORE.serialize_cdr(msg, ARRAY, little_endian=little))


def expected_fields(msg, index):
    """Return the stamp and values at ``index`` of a deserialized JointState (NaN: none)."""
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    values = [getattr(msg, key)[index] if index < len(getattr(msg, key)) else math.nan
              for key in ('position', 'velocity', 'effort')]
    return stamp, values


def picker(index, seen):
    """Return a ``pick`` of :func:`joint_state_picked`: it notes the names, picks ``index``."""
    def pick(raw_names):
        seen.append(raw_names)
        return index
    return pick


ARRAYS = {
    'all': ('position', 'velocity', 'effort'),
    'no velocity': ('position', 'effort'),
    'position only': ('position',),
    'effort only': ('effort',),   # a wall command
    'none': (),
}


@pytest.mark.parametrize('little', [True, False], ids=['little', 'big'])
@pytest.mark.parametrize('frame_id', ['', 'world', 'base_link'])
@pytest.mark.parametrize('arrays', sorted(ARRAYS))
@pytest.mark.parametrize('joints', [0, 1, 7])
def test_joint_state_reads_equal_rosbags(joints, arrays, frame_id, little):
    names = NAMES[joints]
    raw = joint_state(names, {key: random_values(joints) if key in ARRAYS[arrays] else []
                              for key in ('position', 'velocity', 'effort')},
                      sec=-3 if little else 2_000_000_000, nanosec=999_999_999,
                      frame_id=frame_id, little=little)
    msg = STORE.deserialize_cdr(raw, JOINT_STATE)
    assert joint_state_names(raw) == list(msg.name) == list(names)
    for index in range(joints + 1):
        stamp, values = expected_fields(msg, index)
        fields = joint_state_fields(raw, index)
        assert fields[0] == stamp == raw_stamp_ns(raw)
        assert [bits(v) for v in fields[1:]] == [bits(v) for v in values]
        seen = []
        picked = joint_state_picked(raw, picker(index, seen))
        assert seen == [[name.encode() for name in names]]
        assert [bits(v) for v in picked[1:]] == [bits(v) for v in values]
        assert picked[0] == stamp
    assert joint_state_picked(raw, lambda raw_names: None) is None


@pytest.mark.parametrize('little', [True, False], ids=['little', 'big'])
@pytest.mark.parametrize('dims', [(), (('joints', 7, 7),),
                                  (('', 1, 1), ('rows_and_columns', 7, 7), ('abc', 2, 1))],
                         ids=['no dims', 'one dim', 'three dims'])
@pytest.mark.parametrize('entries', [1, 7, 0])
def test_float64_multi_array_data_equals_rosbags(entries, dims, little):
    raw = float64_multi_array(random_values(entries), dims, little)
    data = STORE.deserialize_cdr(raw, ARRAY).data
    assert [bits(v) for v in float64_array(raw)] == [bits(v) for v in data]
    assert len(float64_array(raw)) == entries


@pytest.mark.parametrize('little', [True, False], ids=['little', 'big'])
@pytest.mark.parametrize('arrays', sorted(ARRAYS))
@pytest.mark.parametrize('joints', [1, 7])
def test_a_layout_reads_many_messages_as_columns_equal_to_rosbags(joints, arrays, little):
    names = NAMES[joints]
    stamps = [(RNG.randrange(-2**31, 2**31), RNG.randrange(2**32)) for _ in range(50)]
    messages = [joint_state(names, {key: random_values(joints) if key in ARRAYS[arrays]
                                    else [] for key in ('position', 'velocity', 'effort')},
                            sec=sec, nanosec=nanosec, frame_id='world', little=little)
                for sec, nanosec in stamps]
    layout = JointStateLayout.of(messages[0])
    assert layout.names == names and layout.little_endian is little
    assert len({len(raw) for raw in messages}) == 1 and layout.size == len(messages[0])
    rows = np.frombuffer(b''.join(messages), dtype=np.uint8).reshape(len(messages), -1)
    assert layout.matches(rows).all()
    decoded = [STORE.deserialize_cdr(raw, JOINT_STATE) for raw in messages]
    for index in range(joints + 1):
        got_stamps, columns = layout.columns(rows, index)
        expected = [expected_fields(msg, index) for msg in decoded]
        assert got_stamps.tolist() == [stamp for stamp, _ in expected]
        for column, key in zip(columns, range(3), strict=True):
            assert [bits(v) for v in column.tolist()] == [bits(v[key]) for _, v in expected]


@pytest.mark.parametrize('other', [
    {'names': ('joint6',)},                        # another joint, same length
    {'frame_id': 'wrld'},                          # same length as 'base'
    {'little': False},                             # the other byte order
], ids=['name', 'frame', 'byte order'])
def test_a_layout_refuses_messages_of_the_same_length_that_differ_elsewhere(other):
    arrays = {'position': [0.5], 'velocity': [1.0], 'effort': [2.0]}
    base = {'names': ('joint5',), 'frame_id': 'base', 'little': True}
    layout = JointStateLayout.of(joint_state(base['names'], arrays, frame_id=base['frame_id']))
    changed = {**base, **other}
    raw = joint_state(changed['names'], arrays, frame_id=changed['frame_id'],
                      little=changed['little'])
    assert len(raw) == layout.size
    rows = np.frombuffer(layout.template + raw, dtype=np.uint8).reshape(2, -1)
    assert layout.matches(rows).tolist() == [True, False]


def test_a_message_that_does_not_parse_has_no_layout():
    raw = joint_state(NAMES[7], {'position': random_values(7), 'velocity': [], 'effort': []})
    assert JointStateLayout.of(raw) is not None
    assert JointStateLayout.of(raw[:-9]) is None                 # cut short
    assert JointStateLayout.of(raw + b'\x00' * 8) is None        # more than padding after it
    bad_name = raw.replace(b'joint2', b'joint\xff')               # not UTF-8
    assert JointStateLayout.of(bad_name) is None
    with pytest.raises(Exception, match='deserialize'):
        STORE.deserialize_cdr(bad_name, JOINT_STATE)
