"""What the bag writer and reader share about MCAP files: magic, record walk, :class:`BagError`.

An MCAP file is the magic, then records ``opcode (uint8), length (uint64 LE), body``
(MCAP specification, "Records"); the data section ends at a data-end (``0x0F``) or
footer (``0x02``) record.  The experiment's crash-safe writer (:mod:`.writer`) also
leaves a zero opcode where an interrupted checkpoint stopped.
"""

from dataclasses import dataclass, field
from functools import lru_cache
import io
import struct
import zlib

from rosbags.rosbag2.storage_mcap import decompress
from rosbags.typesys import get_typestore, Stores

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


@dataclass
class Integrity:
    """What the CRC32s of an MCAP file say (MCAP specification: a CRC of 0 is not computed).

    ``bad_chunks`` maps the offset of each chunk record that fails its
    ``uncompressed_crc`` (or does not decompress) to why; ``data_crc`` and
    ``summary_crc`` are True (matches), False (does not) or None (not written, or not
    reached); ``broken_at`` is the offset of a record that runs past the file or an
    interrupted write, before the data end.
    """

    bad_chunks: dict[int, str] = field(default_factory=dict)
    data_crc: bool | None = None
    summary_crc: bool | None = None
    broken_at: int | None = None

    @property
    def damaged(self) -> bool:
        """Some CRC failed: the index or some chunks cannot be trusted."""
        return bool(self.bad_chunks) or self.data_crc is False or self.summary_crc is False


def check_integrity(bio, size: int) -> Integrity:
    """Walk the data records of an MCAP file and check every CRC32 that was written.

    One sequential read of the file: the data section's CRC (Data End), each chunk's
    ``uncompressed_crc`` (the chunk is decompressed only when it has one) and the
    summary's CRC (Footer).

    Parameters
    ----------
    bio : binary file
        The MCAP file, seekable, magic already checked.
    size : int
        Length of the file, bytes.

    Returns
    -------
    Integrity
        The result of every check.
    """
    result = Integrity()
    bio.seek(0)
    crc = zlib.crc32(bio.read(len(MAGIC)))
    position = len(MAGIC)
    while True:
        head = bio.read(_RECORD_HEADER.size)
        if len(head) < _RECORD_HEADER.size:
            result.broken_at = position
            break
        opcode, length = _RECORD_HEADER.unpack(head)
        if opcode == 0x00 or position + _RECORD_HEADER.size + length > size:
            result.broken_at = position
            break
        body = bio.read(length)
        if opcode == 0x0F:
            written = struct.unpack_from('<I', body)[0] if length >= 4 else 0
            result.data_crc = None if not written else written == crc
            break
        if opcode == 0x06:
            why = _chunk_problem(body)
            if why:
                result.bad_chunks[position] = why
        crc = zlib.crc32(body, zlib.crc32(head, crc))
        position += _RECORD_HEADER.size + length
    if has_footer(bio):
        bio.seek(size - FOOTER_BYTES)
        footer = bio.read(FOOTER_BYTES)
        summary_start, _, written = struct.unpack_from('<QQI', footer, _RECORD_HEADER.size)
        if written and 0 < summary_start < size - FOOTER_BYTES:
            bio.seek(summary_start)
            summary = bio.read(size - len(MAGIC) - 4 - summary_start)
            result.summary_crc = zlib.crc32(summary) == written
        elif written:
            result.summary_crc = False
    return result


def _chunk_problem(body: bytes) -> str:
    """Why a chunk record's body fails its CRC (empty when it passes or has none)."""
    try:
        _, _, uncompressed_size, crc = struct.unpack_from('<QQQI', body)
        if not crc:
            return ''
        (name_length,) = struct.unpack_from('<I', body, 28)
        compression = body[32:32 + name_length].decode()
        (compressed_size,) = struct.unpack_from('<Q', body, 32 + name_length)
        start = 40 + name_length
        if start + compressed_size > len(body):
            return 'its data runs past the record'
        decompress(body[start:start + compressed_size], compression, uncompressed_size, crc)
    except Exception as error:  # struct, unicode, zstd and rosbags' own errors
        return ' '.join(str(error).split()) or type(error).__name__
    return ''
