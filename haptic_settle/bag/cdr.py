"""The CDR layout of the messages read without deserializing them: one, or a column of many.

A serialized ROS 2 message is XCDR1: a 4-byte encapsulation header (byte 1 is ``0x01``
for little endian, ``0x00`` for big endian), then the fields, each aligned to its size
relative to the end of that header; a string is a ``uint32`` length (with the NUL), the
bytes and the NUL; a sequence is a ``uint32`` count and the elements (a non-empty
``float64[]`` 8-aligned).  A ``sensor_msgs/JointState`` starts with its
``std_msgs/Header``: ``int32 sec``, ``uint32 nanosec``, ``string frame_id``, then
``name[]``, ``position[]``, ``velocity[]``, ``effort[]``; a
``std_msgs/Float64MultiArray`` is ``layout.dim[]`` (``string label``, ``uint32 size``,
``uint32 stride``), ``uint32 layout.data_offset`` and ``data[]``.

- One message (the nodes' reads, :mod:`haptic_settle.nodes.cdr`): :func:`raw_stamp_ns`,
  :func:`joint_state_fields`, :func:`joint_state_names`, :func:`joint_state_picked`,
  :func:`float64_array`.  Reading
  a stamp takes well under a microsecond; a full deserialization of a JointState takes
  ~40 us (rosbags) to ~65 us (rclpy), which matters at several thousand states per second.
- Many messages (the analysis, :mod:`haptic_settle.bag.reader`): :class:`JointStateLayout`.
  JointStates of one joint list and one frame differ only in their stamp and values, so
  the messages of a bag chunk that match one layout byte for byte elsewhere are read as
  numpy columns, without a Python object per message.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
import math
import struct

import numpy as np
from numpy.typing import NDArray

__all__ = ['HEADER_BYTES', 'JointStateLayout', 'float64_array', 'joint_state_fields',
           'joint_state_names', 'joint_state_picked', 'raw_stamp_ns']

HEADER_BYTES = 4
"""Size of the CDR encapsulation header in front of the payload."""
_NS_PER_S = 1_000_000_000
#: The stamp's bytes: ``int32 sec, uint32 nanosec`` right after the encapsulation header.
_STAMP = slice(HEADER_BYTES, HEADER_BYTES + 8)
#: The JointState arrays read, in their order in the message.
VALUES = ('position', 'velocity', 'effort')

_LITTLE = (struct.Struct('<iI'), struct.Struct('<I'), struct.Struct('<d'))
_BIG = (struct.Struct('>iI'), struct.Struct('>I'), struct.Struct('>d'))


def _formats(raw: bytes) -> tuple:
    return _LITTLE if raw[1] & 1 else _BIG


def raw_stamp_ns(raw: bytes) -> int:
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
    return sec * _NS_PER_S + nanosec


def _skip_string(raw: bytes, offset: int, u32: struct.Struct) -> int:
    """Return the 4-aligned offset after the CDR string at ``offset``."""
    offset += 4 + u32.unpack_from(raw, offset)[0]
    return (offset + 3) & ~3


def _float64_sequence(raw: bytes, offset: int, u32: struct.Struct) -> tuple[int, int, int]:
    """Return count, offset of the first element and end of the ``float64[]`` at ``offset``.

    ``offset`` is where the count is (4-aligned); the elements of a non-empty sequence
    are 8-aligned in the payload.
    """
    count = u32.unpack_from(raw, offset)[0]
    offset += 4
    if count:
        offset += (HEADER_BYTES - offset) % 8
    return count, offset, offset + 8 * count


def _joint_state_walk(raw: bytes) -> tuple[tuple, int, list[bytes], list[tuple[int, int]], int]:
    """Walk a serialized JointState.

    Returns the formats (byte order), the stamp (ns), the ``name`` entries (raw bytes
    without the NUL), ``(count, offset of the first value)`` of ``position``,
    ``velocity`` and ``effort``, and the end of the payload.
    """
    formats = _formats(raw)
    stamp_struct, u32, _ = formats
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
    arrays = []
    for _ in VALUES:
        count, start, offset = _float64_sequence(raw, (offset + 3) & ~3, u32)
        arrays.append((count, start))
    return formats, sec * _NS_PER_S + nanosec, names, arrays, offset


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
    (_, _, f64), stamp, _, arrays, _ = _joint_state_walk(raw)
    return (stamp, *_values(raw, f64, arrays, index))


def joint_state_picked(raw: bytes, pick: Callable[[list[bytes]], int | None]
                       ) -> tuple[int, float, float, float] | None:
    """Return the stamp and the values of the joint ``pick`` chooses by name, in one walk.

    As :func:`joint_state_fields` with ``index = pick(names)``, where :func:`joint_state_names`
    and :func:`joint_state_fields` would walk the message twice.  ``pick`` gets the
    ``name`` entries as bytes (without the NUL, as :func:`joint_state_raw_names`) and
    returns the joint's index, or None: no joint is read (None is returned).
    """
    (_, _, f64), stamp, names, arrays, _ = _joint_state_walk(raw)
    index = pick(names)
    return None if index is None else (stamp, *_values(raw, f64, arrays, index))


def _values(raw: bytes, f64: struct.Struct, arrays: list, index: int) -> list[float]:
    """Return entry ``index`` of each of the walked arrays (NaN where it has none)."""
    return [f64.unpack_from(raw, start + 8 * index)[0] if index < count else math.nan
            for count, start in arrays]


def joint_state_names(raw: bytes) -> list[str]:
    """Return the ``name`` list of a serialized JointState."""
    return [name.decode('utf-8', 'replace') for name in joint_state_raw_names(raw)]


def joint_state_raw_names(raw: bytes) -> list[bytes]:
    """Return the ``name`` entries of a serialized JointState as bytes (no decoding)."""
    return _joint_state_walk(raw)[2]


def float64_array(raw: bytes) -> tuple[float, ...]:
    """Return the ``data`` of a serialized ``std_msgs/Float64MultiArray``.

    Parameters
    ----------
    raw : bytes
        A serialized ``std_msgs/Float64MultiArray`` (the ``layout`` is skipped).

    Returns
    -------
    tuple of float
        ``data``, one entry per element.
    """
    _, u32, f64 = _formats(raw)
    offset = HEADER_BYTES + 4
    for _ in range(u32.unpack_from(raw, HEADER_BYTES)[0]):   # layout.dim[]
        offset = _skip_string(raw, offset, u32) + 8            # label, size, stride
    count, start, _ = _float64_sequence(raw, offset + 4, u32)  # after layout.data_offset
    return struct.unpack_from(f'{f64.format[0]}{count}d', raw, start)


@dataclass(frozen=True)
class JointStateLayout:
    """The layout of serialized JointStates alike in every byte but the stamp and the values.

    Messages of one publisher with one joint list (and frame) have one length and the
    same bytes everywhere except ``header.stamp`` and the ``float64`` values of
    ``position``, ``velocity`` and ``effort``: :meth:`matches` tells which rows of a
    batch are such messages, :meth:`columns` reads them as numpy columns.

    Use :meth:`of` to make one from a message.

    Attributes
    ----------
    template : bytes
        The message the layout was made from.
    names : tuple of str
        Its ``name`` entries.
    counts : tuple of int
        Entries of ``position``, ``velocity``, ``effort``.
    starts : tuple of int
        Byte offset of the first entry of each (meaningless for an empty array).
    """

    template: bytes
    names: tuple[str, ...]
    counts: tuple[int, int, int]
    starts: tuple[int, int, int]

    @classmethod
    def of(cls, raw: bytes) -> JointStateLayout | None:
        """Return the layout of the serialized JointState ``raw`` (None: it does not parse).

        A message that does not walk to its end (up to 3 bytes of padding after it, as
        in rosbags' deserializer) has no layout.

        Examples
        --------
        >>> from rosbags.typesys import get_typestore, Stores
        >>> store = get_typestore(Stores.ROS2_JAZZY)
        >>> msg = store.types['sensor_msgs/msg/JointState'](
        ...     header=store.types['std_msgs/msg/Header'](
        ...         stamp=store.types['builtin_interfaces/msg/Time'](sec=1, nanosec=2),
        ...         frame_id=''), name=['joint5'], position=np.array([0.5]),
        ...     velocity=np.array([]), effort=np.array([15.0]))
        >>> raw = bytes(store.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
        >>> layout = JointStateLayout.of(raw)
        >>> layout.names, layout.counts
        (('joint5',), (1, 0, 1))
        >>> rows = np.frombuffer(raw * 2, np.uint8).reshape(2, -1)
        >>> stamps, columns = layout.columns(rows, 0)
        >>> stamps.tolist(), [column.tolist() for column in columns]
        ([1000000002, 1000000002], [[0.5, 0.5], [nan, nan], [15.0, 15.0]])
        """
        raw = bytes(raw)
        try:
            _, _, names, arrays, end = _joint_state_walk(raw)
            text = tuple(name.decode('utf-8') for name in names)
        except (struct.error, UnicodeDecodeError, IndexError):
            return None
        if not end <= len(raw) <= end + 3:
            return None
        counts = tuple(count for count, _ in arrays)
        starts = tuple(start for _, start in arrays)
        return cls(raw, text, counts, starts)

    @property
    def size(self) -> int:
        """Length of a message of this layout (bytes)."""
        return len(self.template)

    @cached_property
    def signature(self) -> bytes:
        """The template with its stamp and values zeroed: what the layout's messages share."""
        shared = np.zeros(self.size, dtype=np.uint8)
        shared[self._fixed] = np.frombuffer(self.template, dtype=np.uint8)[self._fixed]
        return shared.tobytes()

    @property
    def little_endian(self) -> bool:
        """Whether the messages are little endian (CDR_LE)."""
        return bool(self.template[1] & 1)

    @cached_property
    def _fixed(self) -> NDArray[np.intp]:
        """Byte offsets that every message of the layout has as the template has them."""
        variable = np.zeros(self.size, dtype=bool)
        variable[_STAMP] = True
        for count, start in zip(self.counts, self.starts, strict=True):
            variable[start:start + 8 * count] = True
        return np.flatnonzero(~variable)

    def matches(self, rows: NDArray[np.uint8]) -> NDArray[np.bool_]:
        """Return which rows (messages of :attr:`size` bytes, one per row) have this layout.

        Parameters
        ----------
        rows : ndarray of uint8, shape (n, size)
            The messages.

        Returns
        -------
        ndarray of bool, shape (n,)
            True where every byte but the stamp and the values equals the template's.
        """
        fixed = self._fixed
        template = np.frombuffer(self.template, dtype=np.uint8)
        return np.all(rows[:, fixed] == template[fixed], axis=1)

    def columns(self, rows: NDArray[np.uint8], index: int
                ) -> tuple[NDArray[np.int64], list[NDArray[np.float64]]]:
        """Read the stamps and one joint's values of messages of this layout.

        Parameters
        ----------
        rows : ndarray of uint8, shape (n, size)
            Messages that :meth:`matches`, one per row.
        index : int
            The joint's index in the arrays.

        Returns
        -------
        stamps : ndarray of int64, shape (n,)
            ``header.stamp`` (ns).
        columns : list of three ndarray of float64, shape (n,)
            ``position[index]`` (rad), ``velocity[index]`` (rad/s), ``effort[index]``
            (Nm), bit for bit; NaN where the array has no entry ``index``.
        """
        order = '<' if self.little_endian else '>'
        names, formats, offsets = ['sec', 'nanosec'], [order + 'i4', order + 'u4'], [4, 8]
        for name, count, start in zip(VALUES, self.counts, self.starts, strict=True):
            if index < count:
                names.append(name)
                formats.append(order + 'f8')
                offsets.append(start + 8 * index)
        view = np.ascontiguousarray(rows).view(np.dtype(
            {'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': self.size}))
        view = view.reshape(len(rows))
        stamps = view['sec'].astype(np.int64) * _NS_PER_S + view['nanosec']
        columns = [view[name].astype(np.float64) if name in names
                   else np.full(len(rows), np.nan) for name in VALUES]
        return stamps, columns
