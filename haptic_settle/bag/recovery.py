"""Reading what a crash or a damaged file left of an MCAP bag.

Two ways, both stopping after the last complete record
(:func:`haptic_settle.bag.mcap.records_end`):

- :func:`scan_view`: a read-only view of the file's complete records followed by an
  empty footer, which rosbags' ``AnyReader`` opens and scans (the analysis reader);
- :func:`salvage` / :func:`readable_messages`: the raw messages through rosbags' own
  MCAP record parser (the writer's :meth:`~haptic_settle.bag.writer.BagWriter.resume`).

And a bag with a message definition that does not parse, which ``AnyReader`` refuses
as a whole: :class:`DefinedTypesReader` reads it with the definitions that parse.
"""

from collections.abc import Iterator
import io
import os
from pathlib import Path
import struct

from haptic_settle.bag.mcap import BagError, check_integrity, has_footer, MAGIC, records_end
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores

READER_ERRORS = (ReaderError, OSError, KeyError, ValueError, OverflowError)
"""What rosbags' ``Reader`` raises on a bag it cannot read (``OverflowError``: a record
length past any file, as a bag read while written or a damaged one can hold)."""

# Footer record (op 0x02) with summary_start = summary_offset_start = crc = 0, then magic.
EMPTY_FOOTER = b'\x02' + struct.pack('<QQQI', 20, 0, 0, 0) + MAGIC
#: An opcode of the range reserved for user records (MCAP specification): readers skip it.
MASK_OPCODE = 0x80


class McapView(type(Path())):
    """Path of a truncated MCAP file that opens as the readable part plus an empty footer."""

    cut: int = 0
    masked: frozenset[int] = frozenset()

    def open(self, mode='r', buffering=-1, encoding=None, errors=None,  # noqa: A003
             newline=None):
        """Open the view (binary read only, the only way rosbags opens storage files)."""
        if mode != 'rb':
            raise OSError(f'{self} is a read-only view')
        return io.BufferedReader(TruncatedMcap(Path(self), self.cut, self.masked))


class TruncatedMcap(io.RawIOBase):
    """Bytes ``[0, cut)`` of an MCAP file followed by :data:`EMPTY_FOOTER`.

    The opcode of each record at an offset in ``masked`` (a corrupt chunk) reads as
    :data:`MASK_OPCODE`, a record type that readers skip.
    """

    def __init__(self, path: Path, cut: int, masked: frozenset[int] = frozenset()) -> None:
        super().__init__()
        self._file = path.open('rb')
        self._cut = cut
        self._masked = masked
        self._size = cut + len(EMPTY_FOOTER)
        self._position = 0

    def readable(self) -> bool:
        """Return True."""
        return True

    def seekable(self) -> bool:
        """Return True."""
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        """Move within the view."""
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._position, io.SEEK_END: self._size}[whence]
        self._position = max(0, base + offset)
        return self._position

    def tell(self) -> int:
        """Return the position in the view."""
        return self._position

    def readinto(self, buffer) -> int:
        """Read from the file part, then from the footer."""
        view = memoryview(buffer).cast('B')
        if self._position < self._cut:
            self._file.seek(self._position)
            count = self._file.readinto(view[:min(len(view), self._cut - self._position)])
            for offset in self._masked:
                if self._position <= offset < self._position + count:
                    view[offset - self._position] = MASK_OPCODE
        else:
            tail = EMPTY_FOOTER[self._position - self._cut:][:len(view)]
            count = len(tail)
            view[:count] = tail
        self._position += count
        return count

    def close(self) -> None:
        """Close the underlying file."""
        self._file.close()
        super().close()


def _records_end(path: Path) -> int:
    """Return the length of the complete data records at the start of an MCAP file."""
    size = path.stat().st_size
    with path.open('rb') as bio:
        if bio.read(len(MAGIC)) != MAGIC:
            raise BagError(f'{path}: not an MCAP file (bad magic), nothing to analyze')
        return records_end(bio, len(MAGIC), size)


def lost_tail(mcap: Path) -> str:
    """Say what a truncated MCAP file loses after its complete records (one clause)."""
    cut = _records_end(mcap)
    size = mcap.stat().st_size
    with mcap.open('rb') as bio:
        bio.seek(cut)
        head = bio.read(9)
    if cut >= size:
        return 'nothing after them is lost'
    if len(head) == 9 and head[0] == 0x06:
        whole = 9 + struct.unpack_from('<Q', head, 1)[0]
        return f'lost a partial last chunk ({size - cut} of its {whole} bytes, from byte {cut})'
    return f'lost the {size - cut} bytes after byte {cut} (an incomplete record)'


def scan_view(mcap: Path, masked=()) -> McapView:
    """Return a view of the complete records of ``mcap`` followed by an empty footer.

    The records at the offsets ``masked`` (corrupt chunks) are skipped by readers.
    """
    view = McapView(mcap)
    view.cut = _records_end(mcap)
    view.masked = frozenset(masked)
    return view


def mcap_path(path: Path) -> Path:
    """Return the one MCAP file of the bag directory ``path``."""
    if not path.is_dir():
        raise BagError(f'{path}: no such bag directory')
    files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{path}: expected one .mcap file in the bag, found {len(files)}')
    return files[0]


def readable_messages(path: Path) -> Iterator[tuple[str, int, bytes]]:
    """Yield (topic, log time, data) of every message of the bag that can be read.

    A bag whose CRCs fail is read by :func:`salvage`, without the index and the bad chunks.
    """
    if _damaged(mcap_path(path)):
        yield from salvage(mcap_path(path))
        return
    try:
        reader = Reader(path)
        reader.open()
    except READER_ERRORS:
        yield from salvage(mcap_path(path))
        return
    try:
        for connection, timestamp, data in reader.messages():
            yield connection.topic, timestamp, data
    finally:
        reader.close()


def _damaged(mcap: Path) -> bool:
    """Return whether an MCAP file with a footer fails one of its CRCs."""
    with mcap.open('rb') as bio:
        if bio.read(len(MAGIC)) != MAGIC or not has_footer(bio):
            return False
        return check_integrity(bio, os.fstat(bio.fileno()).st_size).damaged


def salvage(mcap: Path) -> Iterator[tuple[str, int, bytes]]:
    """Yield the messages of the complete records of an MCAP file cut short.

    The records are scanned with ``rosbags``' own record parser (``meta_scan`` and
    ``messages_scan`` of :class:`McapReader`), stopped at the last complete record; a
    chunk that fails its CRC is left out.
    """
    with mcap.open('rb') as raw:
        size = os.fstat(raw.fileno()).st_size
        if raw.read(9) != MAGIC + b'\x01':
            raise BagError(f'{mcap}: not an MCAP file (bad magic or header)')
        header_end = 17 + int.from_bytes(raw.read(8), 'little')
        if header_end > size:
            raise BagError(f'{mcap}: the MCAP header is cut short')
        bad_chunks = check_integrity(raw, size).bad_chunks
    with scan_view(mcap, bad_chunks).open('rb') as bio:
        size = bio.seek(0, io.SEEK_END) - len(EMPTY_FOOTER)
        reader = McapReader(mcap)
        reader.bio = bio
        reader.data_start = header_end
        reader.data_end = records_end(bio, header_end, size)
        try:
            reader.meta_scan()
            for connection, timestamp, data in reader.messages_scan(reader.connections):
                yield connection.topic, timestamp, data
        except ReaderError as error:
            raise BagError(f'{mcap}: corrupt record: {error}') from None


class DefinedTypesReader:
    """The storage files ``sources`` opened with rosbags' ``Reader``, one each.

    Offers what the analysis uses of ``AnyReader`` (``readers``, ``connections``,
    ``typestore``, ``close``), with a typestore of the message definitions that parse:
    the type of a connection whose definition does not parse is missing from it (its
    messages cannot be decoded), where ``AnyReader`` refuses the whole bag.
    """

    def __init__(self, sources: list[Path]) -> None:
        self.readers = []
        try:
            for source in sources:
                self.readers.append(Reader(source))
                self.readers[-1].open()
        except BaseException:
            self.close()
            raise
        self.connections = [c for reader in self.readers for c in reader.connections]
        self.typestore = get_typestore(Stores.EMPTY)
        parse = {MessageDefinitionFormat.MSG: get_types_from_msg,
                 MessageDefinitionFormat.IDL: lambda text, _: get_types_from_idl(text)}
        for connection in self.connections:
            try:
                self.typestore.register(
                    parse[connection.msgdef.format](connection.msgdef.data, connection.msgtype))
            except Exception:  # noqa: S112 (rosbags: TypesysError, KeyError; no definition)
                continue

    def close(self) -> None:
        """Close the storage files."""
        for reader in self.readers:
            if reader.is_open:
                reader.close()
