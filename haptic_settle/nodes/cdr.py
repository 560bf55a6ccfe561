"""Fields read straight from serialized (CDR) messages, without deserializing them.

The loop's raw subscriptions (``raw=True``) get the message as XCDR1 bytes: a 4-byte
encapsulation header (byte 1 is ``0x01`` for little endian, ``0x00`` for big endian),
then the fields, each aligned to its size relative to the end of that header.  A
``sensor_msgs/JointState`` starts with its ``std_msgs/Header``: ``int32 sec``,
``uint32 nanosec``, ``string frame_id``, then ``name[]``, ``position[]``,
``velocity[]``, ``effort[]``.  Reading a stamp here takes well under a microsecond;
a full deserialization of a JointState takes ~40 us (rosbags) to ~65 us (rclpy),
which matters at several thousand states per second.
"""

import math
import struct

from haptic_settle.nodes.common import NS_PER_S

HEADER_BYTES = 4
"""Size of the CDR encapsulation header in front of the payload."""

_LITTLE = (struct.Struct('<iI'), struct.Struct('<I'), struct.Struct('<d'))
_BIG = (struct.Struct('>iI'), struct.Struct('>I'), struct.Struct('>d'))


def _formats(raw: bytes) -> tuple:
    return _LITTLE if raw[1] & 1 else _BIG


def stamp_ns(raw: bytes) -> int:
    """Return the header stamp of a serialized stamped message.

    Parameters
    ----------
    raw : bytes
        A serialized message whose first field is a ``std_msgs/Header`` (e.g.
        ``sensor_msgs/JointState``), with its CDR encapsulation header.

    Returns
    -------
    int
        ``header.stamp`` in integer nanoseconds.
    """
    sec, nanosec = _formats(raw)[0].unpack_from(raw, HEADER_BYTES)
    return sec * NS_PER_S + nanosec


def _skip_string(raw: bytes, offset: int, u32: struct.Struct) -> int:
    """Return the 4-aligned offset after the CDR string at ``offset``."""
    offset += 4 + u32.unpack_from(raw, offset)[0]
    return (offset + 3) & ~3


def joint_state_fields(raw: bytes) -> tuple[int, float, float, float]:
    """Return the stamp and the first joint's values of a serialized JointState.

    A walk over the CDR layout (see the module docstring); an empty array reads as NaN.

    Parameters
    ----------
    raw : bytes
        A serialized ``sensor_msgs/JointState``.

    Returns
    -------
    tuple of (int, float, float, float)
        Stamp (ns), ``position[0]`` (rad), ``velocity[0]`` (rad/s), ``effort[0]`` (Nm).
    """
    stamp_struct, u32, f64 = _formats(raw)
    sec, nanosec = stamp_struct.unpack_from(raw, HEADER_BYTES)
    offset = _skip_string(raw, HEADER_BYTES + 8, u32)        # frame_id
    names = u32.unpack_from(raw, offset)[0]
    offset += 4
    for _ in range(names):
        offset = _skip_string(raw, offset, u32)
    values = []
    for _ in range(3):                                         # position, velocity, effort
        offset = (offset + 3) & ~3
        count = u32.unpack_from(raw, offset)[0]
        offset += 4
        if count:
            offset += (HEADER_BYTES - offset) % 8              # 8-aligned in the payload
            values.append(f64.unpack_from(raw, offset)[0])
            offset += 8 * count
        else:
            values.append(math.nan)
    return sec * NS_PER_S + nanosec, values[0], values[1], values[2]
