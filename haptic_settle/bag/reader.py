"""Stream the messages the analysis needs out of a rosbag2 bag with rosbags' AnyReader.

Reads bags written by the experiment (MCAP) and by ``ros2 bag record`` (MCAP or
sqlite3), whatever the order in which the topics were registered.  Never loads the
bag: messages are deserialized one at a time and handed to a sink.

What a crash or a damaged file leaves is read as far as it goes, and every problem
is reported as one sentence in :attr:`StreamReport.problems`:

- no ``metadata.yaml`` (the writer was killed before closing) or an unreadable one:
  the storage file in the directory (``*.mcap`` / ``*.db3``) is read directly;
- an MCAP file without its footer (truncated): it is read through a view that ends
  after its last complete record, followed by an empty footer, so that rosbags scans
  the records instead of looking for the index;
- a decoding error in the middle (corrupt bytes): reading stops there, everything
  read before it is kept; a single message that does not deserialize is skipped.

A bag that cannot be opened at all, or lacks the topics needed, raises
:class:`BagError` (a :class:`ValueError`) with one line saying why.
"""

from __future__ import annotations

import io
import math
import struct
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from rosbags.interfaces import Connection

__all__ = [
    'BagError',
    'MessageSink',
    'StreamReport',
    'TOPICS',
    'stream_bag',
]

#: Relative topic names the analysis reads (docs/CONTRACT.md, Topics), and their types.
TOPICS = {
    'joint_states': 'sensor_msgs/msg/JointState',
    'joint_command': 'sensor_msgs/msg/JointState',
    'trials': 'std_msgs/msg/String',
}
#: Topics without which nothing can be analyzed.
REQUIRED = ('joint_states', 'trials')

_MCAP_MAGIC = b'\x89MCAP0\r\n'
# Footer record (op 0x02) with summary_start = summary_offset_start = crc = 0, then magic.
_EMPTY_FOOTER = b'\x02' + struct.pack('<QQQI', 20, 0, 0, 0) + _MCAP_MAGIC
#: Opcodes after which no data record follows: a zeroed opcode (an interrupted write),
#: footer, data end.
_MCAP_END_OPCODES = frozenset({0x00, 0x02, 0x0F})
_PROGRESS_EVERY = 1 << 14


class BagError(ValueError):
    """The bag cannot be analyzed at all (missing, unreadable, lacking topics)."""


class MessageSink(Protocol):
    """Receives the decoded messages, in the bag's log-time order."""

    def state(self, stamp_ns: int, position: float, velocity: float, effort: float) -> None:
        """Take one ``joint_states`` sample (stamp in ns, rad, rad/s, Nm)."""

    def command(self, stamp_ns: int, effort: float) -> None:
        """Take one ``joint_command`` (stamp of the state it answers, torque in Nm)."""

    def event(self, data: str) -> None:
        """Take one ``trials`` message (JSON text)."""


@dataclass
class StreamReport:
    """What was read from a bag, and what was wrong with it."""

    path: Path
    storage: str = ''
    topics: dict[str, str] = field(default_factory=dict)
    messages: int = 0
    expected_messages: int = 0
    skipped_messages: int = 0
    stopped_at_ns: int | None = None
    problems: list[str] = field(default_factory=list)


class _McapView(type(Path())):
    """Path of a truncated MCAP file that opens as the readable part plus an empty footer."""

    cut: int = 0

    def open(self, mode='r', buffering=-1, encoding=None, errors=None, newline=None):
        """Open the view (binary read only, the only way rosbags opens storage files)."""
        if mode != 'rb':
            raise OSError(f'{self} is a read-only view')
        return io.BufferedReader(_TruncatedMcap(Path(self), self.cut))


class _TruncatedMcap(io.RawIOBase):
    """Bytes ``[0, cut)`` of an MCAP file followed by :data:`_EMPTY_FOOTER`."""

    def __init__(self, path: Path, cut: int) -> None:
        super().__init__()
        self._file = path.open('rb')
        self._cut = cut
        self._size = cut + len(_EMPTY_FOOTER)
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
        else:
            tail = _EMPTY_FOOTER[self._position - self._cut:][:len(view)]
            count = len(tail)
            view[:count] = tail
        self._position += count
        return count

    def close(self) -> None:
        """Close the underlying file."""
        self._file.close()
        super().close()


def _records_end(path: Path) -> int:
    """Return the length of the complete data records at the start of an MCAP file.

    Walks the record headers (opcode, uint64 length) from the file header on, and
    stops at the first record that runs past the end of the file, or at a record that
    ends the data (data end, footer, or the zero opcode an interrupted checkpoint of
    the experiment's writer leaves).
    """
    size = path.stat().st_size
    with path.open('rb') as bio:
        if bio.read(8) != _MCAP_MAGIC:
            raise BagError(f'{path}: not an MCAP file (bad magic), nothing to analyze')
        position = 8
        while position + 9 <= size:
            bio.seek(position)
            opcode, length = struct.unpack('<BQ', bio.read(9))
            if opcode in _MCAP_END_OPCODES or position + 9 + length > size:
                break
            position += 9 + length
        return position


def _has_footer(path: Path) -> bool:
    with path.open('rb') as bio:
        bio.seek(0, io.SEEK_END)
        if bio.tell() < 8 + 37:
            return False
        bio.seek(-8, io.SEEK_END)
        return bio.read(8) == _MCAP_MAGIC


def _storage_files(directory: Path) -> list[Path]:
    return sorted([*directory.glob('*.mcap'), *directory.glob('*.db3')])


def _scan_view(mcap: Path) -> _McapView:
    view = _McapView(mcap)
    view.cut = _records_end(mcap)
    return view


def _any_reader(source: Path) -> AnyReader:
    """Open AnyReader; the Jazzy typestore (slow to build) only for bags without types."""
    reader = AnyReader([source])
    try:
        reader.open()
    except AnyReaderError as error:
        if 'no type definitions' not in str(error):
            raise
        reader = AnyReader([source], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    return reader


def _open_reader(path: Path, report: StreamReport, stack: ExitStack) -> tuple[AnyReader, bool]:
    """Open AnyReader on the bag; return it and whether it reads a record scan (no index).

    Tries, in order: the bag as it is; its storage file directly (when
    ``metadata.yaml`` is missing or unusable); for MCAP, a scan of its complete records
    (when the footer or the index is missing or damaged).
    """
    if not path.exists():
        raise BagError(f'{path}: no such bag (file or directory does not exist)')
    files = _storage_files(path) if path.is_dir() else [path]
    if not files:
        raise BagError(f'{path}: not a bag (no .mcap or .db3 file), nothing to analyze')
    storage = files[0]
    candidates: list[tuple[Path, bool, str]] = []
    if path.is_dir() and (path / 'metadata.yaml').exists():
        candidates.append((path, False, ''))
    elif path.is_dir():
        report.problems.append(
            f'no metadata.yaml (the recording was not closed): read {storage.name} directly')
    if storage.suffix == '.mcap' and not _has_footer(storage):
        report.problems.append(f'{storage.name} is truncated (no MCAP footer): '
                               'read its complete records')
        candidates = [(_scan_view(storage), True, '')]
    else:
        candidates.append((storage, False, f'read {storage.name} directly'))
        if storage.suffix == '.mcap':
            candidates.append((_scan_view(storage), True, f'read the complete records of '
                                                          f'{storage.name} without its index'))
    errors = []
    for source, scan, note in candidates:
        try:
            reader = _any_reader(source)
        except Exception as error:  # rosbags raises many types for damaged files
            errors.append(_one_line(error))
            continue
        stack.callback(reader.close)
        if errors:
            report.problems.append(f'bag not readable as it is ({errors[0]}): {note}')
        return reader, scan
    raise BagError(f'{path}: not a readable bag ({errors[0]}), nothing to analyze')


def _one_line(error: BaseException) -> str:
    text = ' '.join(str(error).split()) or type(error).__name__
    return text if len(text) <= 200 else text[:197] + '...'


def _find_connections(reader: AnyReader, names: dict[str, str], report: StreamReport
                      ) -> dict[str, list[Connection]]:
    """Map each relative topic name to the bag's connections of that topic and type."""
    found: dict[str, list[Connection]] = {}
    for key, relative in names.items():
        msgtype = TOPICS[key]
        matches = [c for c in reader.connections
                   if c.msgtype == msgtype and (c.topic == relative
                                                or c.topic.rsplit('/', 1)[-1] == relative)]
        if matches:
            found[key] = [c for c in matches if c.topic == matches[0].topic]
            report.topics[key] = matches[0].topic
    missing = [names[k] for k in REQUIRED if k not in found]
    if missing:
        present = ', '.join(sorted({f'{c.topic} ({c.msgtype})' for c in reader.connections}))
        raise BagError(f'{report.path}: no {" or ".join(missing)} topic in the bag, nothing to '
                       f'analyze (topics: {present or "none"})')
    if 'joint_command' not in found:
        report.problems.append(f'no {names["joint_command"]} topic: the delay is estimated from '
                               'the step onset only')
    return found


def _joint_index(names, joint: str | None) -> int:
    if joint is None or not len(names):
        return 0
    try:
        return list(names).index(joint)
    except ValueError:
        raise BagError(f'joint {joint!r} not in joint_states (joints: {list(names)})') from None


def _handlers(sink: MessageSink, joint: str | None) -> dict[str, Callable]:
    """Build the per-topic handlers that turn a deserialized message into sink calls."""
    nan = math.nan
    index: list[int] = []

    def joint_states(msg) -> None:
        if not index:
            index.append(_joint_index(msg.name, joint))
        i = index[0]
        stamp = msg.header.stamp
        velocity = msg.velocity
        effort = msg.effort
        sink.state(stamp.sec * 1_000_000_000 + stamp.nanosec, msg.position[i],
                   velocity[i] if len(velocity) > i else nan,
                   effort[i] if len(effort) > i else nan)

    def joint_command(msg) -> None:
        stamp = msg.header.stamp
        effort = msg.effort
        if len(effort):
            sink.command(stamp.sec * 1_000_000_000 + stamp.nanosec,
                         effort[index[0] if index else 0])

    def trials(msg) -> None:
        sink.event(msg.data)

    return {'joint_states': joint_states, 'joint_command': joint_command, 'trials': trials}


def _raw_messages(reader: AnyReader, connections: list[Connection], scan: bool
                  ) -> Iterator[tuple[Connection, int, bytes]]:
    """Yield raw messages; a record scan yields them in file order (no index to merge)."""
    if scan:
        storage = reader.readers[0].storage
        yield from storage.messages_scan(connections)
    else:
        yield from reader.messages(connections=connections)


def stream_bag(path: str | Path, sink: MessageSink, *, topics: dict[str, str] | None = None,
               joint: str | None = None,
               progress: Callable[[int, int], None] | None = None) -> StreamReport:
    """Read ``joint_states``, ``joint_command`` and ``trials`` of a bag into ``sink``.

    Parameters
    ----------
    path : str or Path
        The bag directory (rosbag2 layout, MCAP or sqlite3) or one storage file.
    sink : MessageSink
        Receives every message, decoded, in log-time order (file order for a
        truncated MCAP).
    topics : dict, optional
        Relative topic names to read instead of :data:`TOPICS`' keys
        (``{'joint_states': 'robot/joint_states', ...}``); a topic matches by full
        name or by its last path component.
    joint : str, optional
        Joint name to pick out of multi-joint ``JointState`` messages (default: the first).
    progress : callable, optional
        Called as ``progress(messages_read, messages_expected)`` now and then.

    Returns
    -------
    StreamReport
        Counts and the problems found (one sentence each).

    Raises
    ------
    BagError
        The bag is missing, cannot be opened or lacks ``joint_states`` or ``trials``.
    """
    path = Path(path)
    report = StreamReport(path=path)
    names = {key: (topics or {}).get(key, key) for key in TOPICS}
    with ExitStack() as stack:
        reader, scan = _open_reader(path, report, stack)
        files = _storage_files(path) if path.is_dir() else [path]
        report.storage = 'sqlite3' if files[0].suffix == '.db3' else 'mcap'
        found = _find_connections(reader, names, report)
        handlers = _handlers(sink, joint)
        by_id = {}
        for key, conns in found.items():
            for conn in conns:
                by_id[id(conn)] = (conn.msgtype, handlers[key])
        connections = [c for conns in found.values() for c in conns]
        report.expected_messages = sum(c.msgcount for c in connections)
        deserialize = reader.typestore.deserialize_cdr
        count = 0
        skipped = 0
        last_ns = None
        try:
            for connection, timestamp, rawdata in _raw_messages(reader, connections, scan):
                msgtype, handler = by_id[id(connection)]
                try:
                    msg = deserialize(rawdata, msgtype)
                except Exception:  # a damaged message: skip it, count it
                    skipped += 1
                    continue
                handler(msg)
                count += 1
                last_ns = timestamp
                if progress is not None and not count % _PROGRESS_EVERY:
                    progress(count, report.expected_messages)
        except BagError:
            raise
        except Exception as error:  # corrupt data can make rosbags raise anything
            report.stopped_at_ns = last_ns
            report.problems.append(
                f'unreadable data after {count} messages (log time {(last_ns or 0) / 1e9:.3f} s): '
                f'{_one_line(error)}; stopped reading there')
        report.messages = count
        report.skipped_messages = skipped
        if skipped:
            report.problems.append(f'{skipped} damaged messages skipped')
        if progress is not None:
            progress(count, report.expected_messages)
    return report
