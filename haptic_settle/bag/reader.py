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

from contextlib import ExitStack
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Protocol, TYPE_CHECKING

from haptic_settle.bag.mcap import BagError, check_integrity, Integrity, jazzy_typestore, MAGIC
from haptic_settle.bag.recovery import has_footer, scan_view
from rosbags.highlevel import AnyReader, AnyReaderError
from ruamel.yaml import YAML

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from rosbags.interfaces import Connection

__all__ = [
    'BagError',
    'MessageSink',
    'StreamReport',
    'TOPICS',
    'peek',
    'stream_bag',
    'topic_matches',
]

#: Relative topic names the analysis reads (docs/CONTRACT.md, Topics), and their types.
TOPICS = {
    'joint_states': 'sensor_msgs/msg/JointState',
    'joint_command': 'sensor_msgs/msg/JointState',
    'trials': 'std_msgs/msg/String',
}
#: Topics without which nothing can be analyzed.
REQUIRED = ('joint_states', 'trials')

_PROGRESS_EVERY = 1 << 14
#: Corrupt chunks named one by one in the problems; the rest are counted.
_LISTED = 5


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
    joint: str | None = None
    """Name of the joint read out of ``joint_states`` (None: unnamed or none read)."""
    problems: list[str] = field(default_factory=list)


def _listed_files(directory: Path) -> list[Path]:
    """Return the storage files ``metadata.yaml`` names that exist (none without one)."""
    try:
        info = YAML(typ='safe').load((directory / 'metadata.yaml').read_text())
        names = info['rosbag2_bagfile_information']['relative_file_paths']
        return [directory / name for name in names if (directory / name).is_file()]
    except Exception:  # missing or damaged metadata.yaml: the directory decides
        return []


def _storage_files(directory: Path) -> list[Path]:
    """Return the storage files of a bag directory, those ``metadata.yaml`` names first."""
    found = sorted([*directory.glob('*.mcap'), *directory.glob('*.db3')])
    listed = [file for file in _listed_files(directory) if file in found]
    return listed + [file for file in found if file not in listed]


def _any_reader(source: Path) -> AnyReader:
    """Open AnyReader; the Jazzy typestore (slow to build) only for bags without types."""
    reader = AnyReader([source])
    try:
        reader.open()
    except AnyReaderError as error:
        if 'no type definitions' not in str(error):
            raise
        reader = AnyReader([source], default_typestore=jazzy_typestore())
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
    if path.is_dir() and (listed := _listed_files(path)) and len(files) > len(listed):
        report.problems.append(f'ignored {", ".join(f.name for f in files[len(listed):])}: '
                               'not in metadata.yaml')
    candidates: list[tuple[Path, bool, str]] = []
    if path.is_dir() and (path / 'metadata.yaml').exists():
        candidates.append((path, False, ''))
    elif path.is_dir():
        report.problems.append(
            f'no metadata.yaml (the recording was not closed): read {storage.name} directly')
    integrity = _integrity(storage, report) if storage.suffix == '.mcap' else None
    if storage.suffix == '.mcap' and not has_footer(storage):
        report.problems.append(f'{storage.name} is truncated (no MCAP footer): '
                               'read its complete records')
        candidates = [(scan_view(storage, integrity.bad_chunks if integrity else ()), True, '')]
    elif integrity is not None and (integrity.damaged or integrity.broken_at is not None):
        candidates = [(scan_view(storage, integrity.bad_chunks), True, '')]
    else:
        candidates.append((storage, False, f'read {storage.name} directly'))
        if storage.suffix == '.mcap':
            candidates.append((scan_view(storage), True,
                               f'read the complete records of {storage.name} without its index'))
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


def _integrity(storage: Path, report: StreamReport) -> Integrity | None:
    """Check the CRC32s of an MCAP file; one problem per failed check (None: not MCAP)."""
    size = storage.stat().st_size
    with storage.open('rb') as bio:
        if bio.read(len(MAGIC)) != MAGIC:
            return None
        integrity = check_integrity(bio, size)
        footer = has_footer(storage)
    name = storage.name
    for offset, why in list(integrity.bad_chunks.items())[:_LISTED]:
        report.problems.append(f'{name}: the chunk at byte {offset} fails its CRC ({why}): '
                               'its messages are left out')
    if len(integrity.bad_chunks) > _LISTED:
        report.problems.append(f'{name}: {len(integrity.bad_chunks) - _LISTED} more chunks '
                               'fail their CRC and are left out')
    if integrity.broken_at is not None and footer:
        report.problems.append(f'{name}: damaged record at byte {integrity.broken_at}: read the '
                               'records before it, without the index')
    elif integrity.data_crc is False and not integrity.bad_chunks:
        report.problems.append(f'{name}: the data section fails its CRC (a damaged record '
                               'outside the chunks): read its records without the index')
    if integrity.summary_crc is False:
        report.problems.append(f'{name}: the summary fails its CRC: read the records without '
                               'the index')
    return integrity


def _one_line(error: BaseException) -> str:
    text = ' '.join(str(error).split()) or type(error).__name__
    return text if len(text) <= 200 else text[:197] + '...'


def topic_matches(topic: str, name: str) -> bool:
    """Whether bag topic ``topic`` is ``name``.

    An absolute name matches exactly, a relative one as the last components
    (``'lwr/joint_states'`` and ``'joint_states'`` both match ``'/lwr/joint_states'``).
    """
    if name.startswith('/'):
        return topic == name
    return topic == '/' + name or topic.endswith('/' + name)


def _find_connections(reader: AnyReader, names: dict[str, str], report: StreamReport
                      ) -> dict[str, list[Connection]]:
    """Map each topic name to the bag's connections of that topic and type.

    A relative name that matches several topics is refused, with the candidates.
    """
    found: dict[str, list[Connection]] = {}
    for key, name in names.items():
        msgtype = TOPICS[key]
        matches = [c for c in reader.connections
                   if c.msgtype == msgtype and topic_matches(c.topic, name)]
        if len(candidates := sorted({c.topic for c in matches})) > 1:
            raise BagError(f'{report.path}: {name!r} is ambiguous, the bag has '
                           f'{", ".join(candidates)}: choose one (analyze --topics or '
                           '--namespace)')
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
    """Index of ``joint`` in ``names``; no joint: the only one (several are refused)."""
    names = list(names)
    if not joint:
        if len(names) > 1:
            raise BagError(f'joint_states has {len(names)} joints {names} and the bag does not '
                           'say which one the experiment ran on: choose one (analyze --joint)')
        return 0
    try:
        return names.index(joint)
    except ValueError:
        raise BagError(f'joint {joint!r} not in joint_states (joints: {names})') from None


def _command_index(names, count: int, joint: str | None, state_index: int) -> int:
    """Index of the joint's effort in a command (by name, its only entry, or as in the states)."""
    if joint and joint in names:
        return list(names).index(joint)
    return 0 if count == 1 else state_index


def _handlers(sink: MessageSink, joint: str | None, report: StreamReport
              ) -> dict[str, Callable]:
    """Build the per-topic handlers that turn a deserialized message into sink calls."""
    nan = math.nan
    index: list[int] = []

    def joint_states(msg) -> None:
        if not index:
            index.append(_joint_index(msg.name, joint))
            report.joint = msg.name[index[0]] if len(msg.name) else None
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
        i = _command_index(msg.name, len(effort), joint, index[0] if index else 0)
        if len(effort) > i:
            sink.command(stamp.sec * 1_000_000_000 + stamp.nanosec, effort[i])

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


def _deliver(messages, by_id: dict, deserialize, report: StreamReport,
             progress: Callable[[int, int], None] | None) -> tuple[int, int]:
    """Hand each raw message, deserialized, to its handler; return (delivered, skipped).

    A message that does not deserialize is skipped; an error of the reader itself (corrupt
    data) stops the reading there, with a problem in ``report``.
    """
    count = skipped = 0
    last_ns = None
    try:
        for connection, timestamp, rawdata in messages:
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
    return count, skipped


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
        Topic names to read instead of :data:`TOPICS`' keys (``{'joint_states':
        '/lwr/joint_states', ...}``); an absolute name matches exactly, a relative one
        (``'lwr/joint_states'``, ``'joint_states'``) as the last components of a topic
        (:func:`topic_matches`), and must match one topic only.
    joint : str, optional
        Joint name to pick out of multi-joint ``JointState`` messages (default: the
        only joint; several joints and none named is refused).
    progress : callable, optional
        Called as ``progress(messages_read, messages_expected)`` now and then.

    Returns
    -------
    StreamReport
        Counts and the problems found (one sentence each).

    Raises
    ------
    BagError
        The bag is missing, cannot be opened or lacks ``joint_states`` or ``trials``; a
        topic name is ambiguous; the joint is not in the states or cannot be told.
    """
    path = Path(path)
    report = StreamReport(path=path)
    names = {key: (topics or {}).get(key, key) for key in TOPICS}
    with ExitStack() as stack:
        reader, scan = _open_reader(path, report, stack)
        files = _storage_files(path) if path.is_dir() else [path]
        report.storage = 'sqlite3' if files[0].suffix == '.db3' else 'mcap'
        found = _find_connections(reader, names, report)
        handlers = _handlers(sink, joint, report)
        by_id = {}
        for key, conns in found.items():
            for conn in conns:
                by_id[id(conn)] = (conn.msgtype, handlers[key])
        connections = [c for conns in found.values() for c in conns]
        report.expected_messages = sum(c.msgcount for c in connections)
        count, skipped = _deliver(_raw_messages(reader, connections, scan), by_id,
                                  reader.typestore.deserialize_cdr, report, progress)
        report.messages = count
        report.skipped_messages = skipped
        if skipped:
            report.problems.append(f'{skipped} damaged messages skipped')
        if progress is not None:
            progress(count, report.expected_messages)
    return report


def peek(path: str | Path, count: int = 4) -> tuple[dict[str, str], dict[str, list[str]]]:
    """Return the bag's topics and the first messages of its ``std_msgs/String`` topics.

    What the analysis needs to choose its topics before reading the bag: the ``config``
    record is the first message of the experiment's ``trials``.

    Parameters
    ----------
    path : str or Path
        The bag (as for :func:`stream_bag`).
    count : int
        Messages to read at most per String topic.

    Returns
    -------
    topics : dict
        Topic name -> message type.
    texts : dict
        String topic name -> the text of its first ``count`` messages.

    Raises
    ------
    BagError
        The bag is missing or cannot be opened.
    """
    path = Path(path)
    with ExitStack() as stack:
        reader, scan = _open_reader(path, StreamReport(path=path), stack)
        topics = {c.topic: c.msgtype for c in reader.connections}
        texts: dict[str, list[str]] = {}
        for connection in reader.connections:
            if connection.msgtype != TOPICS['trials']:
                continue
            found = texts.setdefault(connection.topic, [])
            try:
                for _, _, raw in _raw_messages(reader, [connection], scan):
                    found.append(reader.typestore.deserialize_cdr(raw, connection.msgtype).data)
                    if len(found) >= count:
                        break
            except Exception:  # damaged data: stream_bag reports it
                continue
    return topics, texts
