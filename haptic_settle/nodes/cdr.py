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


def _joint_state_walk(raw: bytes, index: int | None) -> tuple[int, list, list[float]]:
    """Walk a serialized JointState: stamp (ns), ``name`` (raw bytes), values at ``index``.

    ``index`` None reads no values (an empty list); an array too short reads NaN.
    """
    stamp_struct, u32, f64 = _formats(raw)
    sec, nanosec = stamp_struct.unpack_from(raw, HEADER_BYTES)
    offset = _skip_string(raw, HEADER_BYTES + 8, u32)        # frame_id
    count = u32.unpack_from(raw, offset)[0]
    offset += 4
    names = []
    for _ in range(count):
        end = _skip_string(raw, offset, u32)
        length = u32.unpack_from(raw, offset)[0]
        names.append(bytes(raw[offset + 4:offset + 3 + length]))  # without the NUL
        offset = end
    values = []
    for _ in range(0 if index is None else 3):                 # position, velocity, effort
        offset = (offset + 3) & ~3
        count = u32.unpack_from(raw, offset)[0]
        offset += 4
        if count:
            offset += (HEADER_BYTES - offset) % 8              # 8-aligned in the payload
            values.append(f64.unpack_from(raw, offset + 8 * index)[0] if index < count
                          else math.nan)
            offset += 8 * count
        else:
            values.append(math.nan)
    return sec * NS_PER_S + nanosec, names, values


def joint_state_fields(raw: bytes, index: int = 0) -> tuple[int, float, float, float]:
    """Return the stamp and one joint's values of a serialized JointState.

    A walk over the CDR layout (see the module docstring); an array without entry
    ``index`` reads as NaN.

    Parameters
    ----------
    raw : bytes
        A serialized ``sensor_msgs/JointState``.
    index : int
        The joint's index in the arrays (0: the first).

    Returns
    -------
    tuple of (int, float, float, float)
        Stamp (ns), ``position[index]`` (rad), ``velocity[index]`` (rad/s),
        ``effort[index]`` (Nm).
    """
    stamp, _, values = _joint_state_walk(raw, index)
    return stamp, values[0], values[1], values[2]


def joint_state_names(raw: bytes) -> list[str]:
    """Return the ``name`` list of a serialized JointState."""
    return [name.decode('utf-8', 'replace') for name in _joint_state_walk(raw, None)[1]]


class NamedJoint:
    """Reads one joint, picked by name, out of serialized JointStates.

    ``joint_name`` ``''`` takes the only joint of the states; several joints and no
    name is refused (as is a name that is not in the states), since which one moves
    cannot be told.  The index is looked up again whenever the ``name`` list changes.

    Parameters
    ----------
    joint_name : str
        The joint to read (``''``: the only one).
    """

    def __init__(self, joint_name: str = '') -> None:
        self.joint_name = joint_name
        self._names: list | None = None
        self._index: int | None = None
        self._why = ''

    def fields(self, raw: bytes) -> tuple[int, float, float, float]:
        """Return stamp (ns), position (rad), velocity (rad/s), effort (Nm) of the joint.

        Raises
        ------
        ValueError
            The joint cannot be picked from this state (one line: why, and the joints).
        """
        stamp, names, _ = _joint_state_walk(raw, None)
        if names != self._names:
            self._names = names
            self._index, self._why = self._pick([n.decode('utf-8', 'replace') for n in names])
        if self._index is None:
            raise ValueError(self._why)
        return (stamp, *_joint_state_walk(raw, self._index)[2])

    def _pick(self, names: list[str]) -> tuple[int | None, str]:
        """Return the index of the joint in ``names`` (None: refused) and why refused."""
        if self.joint_name:
            if self.joint_name in names:
                return names.index(self.joint_name), ''
            return None, f'joint_name {self.joint_name!r} is not in joint_states {names}'
        if len(names) > 1:
            return None, (f'joint_states has {len(names)} joints {names} and joint_name is '
                          "'': set joint_name to the one the wall renders on")
        return 0, ''
