"""What the bag writer and reader share about MCAP files: magic, record walk, :class:`BagError`.

An MCAP file is the magic, then records ``opcode (uint8), length (uint64 LE), body``
(MCAP specification, "Records"); the data section ends at a data-end (``0x0F``) or
footer (``0x02``) record.  The experiment's crash-safe writer (:mod:`.writer`) also
leaves a zero opcode where an interrupted checkpoint stopped.
"""

import io
import struct
from functools import lru_cache

from rosbags.typesys import Stores, get_typestore

MAGIC = b'\x89MCAP0\r\n'
"""The first and the last 8 bytes of an MCAP file."""
END_OPCODES = frozenset({0x00, 0x02, 0x0F})
"""Opcodes after which no data record follows: zero (an interrupted write), footer, data end."""
FOOTER_BYTES = 9 + 20 + len(MAGIC)
"""Size of the footer record plus the closing magic."""
_RECORD_HEADER = struct.Struct('<BQ')


class BagError(ValueError):
    """A bag cannot be written or read; the message names the bag and the problem."""


@lru_cache(maxsize=1)
def jazzy_typestore():
    """Return the ROS 2 Jazzy typestore of rosbags (built once: it is slow to build)."""
    return get_typestore(Stores.ROS2_JAZZY)


def records_end(bio, start: int, size: int) -> int:
    """Return the end of the complete data records of an MCAP file from ``start``.

    Walks the record headers and stops at the first record that runs past ``size`` or
    at one of :data:`END_OPCODES`.

    Parameters
    ----------
    bio : binary file
        The MCAP file, seekable.
    start : int
        Offset of the first record (after the magic, or after the header record).
    size : int
        Length of the file, bytes.

    Returns
    -------
    int
        Offset just after the last complete data record.
    """
    position = start
    while position + _RECORD_HEADER.size <= size:
        bio.seek(position)
        opcode, length = _RECORD_HEADER.unpack(bio.read(_RECORD_HEADER.size))
        if opcode in END_OPCODES or position + _RECORD_HEADER.size + length > size:
            break
        position += _RECORD_HEADER.size + length
    return position


def has_footer(bio) -> bool:
    """Return whether a binary file ends like a complete MCAP file (the closing magic)."""
    bio.seek(0, io.SEEK_END)
    if bio.tell() < len(MAGIC) + FOOTER_BYTES:
        return False
    bio.seek(-len(MAGIC), io.SEEK_END)
    return bio.read(len(MAGIC)) == MAGIC
