"""Stream the messages the analysis needs out of a rosbag2 bag with rosbags' AnyReader.

Reads bags written by the experiment (MCAP) and by ``ros2 bag record`` (MCAP or
sqlite3, one file or split in several by ``--max-bag-size``), whatever the order in
which the topics were registered.  Never loads the bag: the messages go to a sink in
log-time order over the storage files, an indexed MCAP file's one chunk at a time (its
JointStates read as numpy columns, :mod:`.decode`), the others deserialized one by one.

What a crash or a damaged file leaves is read as far as it goes, and every problem
is reported as one sentence in :attr:`StreamReport.problems`:

- no ``metadata.yaml`` (the writer was killed before closing) or an unreadable one:
  the storage files in the directory (``*.mcap`` / ``*.db3``) are read directly;
- an MCAP file without its footer (truncated; any file of a split bag): it is read
  through a view that ends after its last complete record, followed by an empty
  footer, so that rosbags scans the records instead of looking for the index; the
  problem says what was lost (a partial last chunk);
- a decoding error in the middle (corrupt bytes): reading stops there, everything
  read before it is kept; a single message that does not deserialize is skipped;
- a message definition that does not parse or names a type the bag does not define:
  the messages of its topic are counted and listed as not decoded (the bag is read
  with the definitions that parse).

A bag that cannot be opened at all, lacks the topics needed or whose ``joint_states``
or ``trials`` cannot be decoded raises :class:`BagError` (a :class:`ValueError`) with
one line saying why.
"""

from __future__ import annotations

from collections import Counter
from contextlib import ExitStack
from dataclasses import dataclass, field
from functools import lru_cache
import heapq
from itertools import pairwise
from pathlib import Path
from typing import TYPE_CHECKING

from haptic_settle.bag.chunks import chunk_messages, ChunkMessages
from haptic_settle.bag.decode import Decoder, MessageSink, one_line, Samples
from haptic_settle.bag.mcap import (
    BagError,
    check_integrity,
    has_footer,
    Integrity,
    jazzy_typestore,
    MAGIC,
)
from haptic_settle.bag.recovery import (
    DefinedTypesReader,
    lost_tail,
    McapView,
    scan_view,
)
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_mcap import McapReader
from ruamel.yaml import YAML

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from rosbags.interfaces import Connection

__all__ = [
    'BagError',
    'MessageSink',
    'Samples',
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

#: Corrupt chunks named one by one in the problems; the rest are counted.
_LISTED = 5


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


def _bag_files(path: Path, report: StreamReport) -> list[Path]:
    """Return the storage files to read: those ``metadata.yaml`` names, else the directory's.

    Without a usable ``metadata.yaml`` (a recording that was not closed) every storage
    file of the first one's kind is read (a split bag: ``*_0.mcap``, ``*_1.mcap``, ...).
    """
    if not path.is_dir():
        return [path]
    found = sorted([*path.glob('*.mcap'), *path.glob('*.db3')])
    listed = [file for file in _listed_files(path) if file in found]
    if listed and len(found) > len(listed):
        report.problems.append(f'ignored {", ".join(f.name for f in found if f not in listed)}: '
                               'not in metadata.yaml')
    return listed or [file for file in found if file.suffix == found[0].suffix]


def _any_reader(sources: list[Path]) -> AnyReader:
    """Open AnyReader; the Jazzy typestore (slow to build) only for bags without types."""
    reader = AnyReader(sources)
    try:
        reader.open()
    except AnyReaderError as error:
        if 'no type definitions' not in str(error):
            raise
        reader = AnyReader(sources, default_typestore=jazzy_typestore())
        reader.open()
    return reader


def _source(storage: Path, report: StreamReport) -> Path:
    """Return what to open of one storage file: the file, or a view of its complete records.

    An MCAP file without its footer (truncated), or whose CRCs fail, is read through
    :func:`~haptic_settle.bag.recovery.scan_view` (no index, corrupt chunks left out).
    """
    if storage.suffix != '.mcap':
        return storage
    integrity = _integrity(storage, report)
    bad_chunks = integrity.bad_chunks if integrity else ()
    with storage.open('rb') as bio:
        footer = has_footer(bio)
    if not footer:
        report.problems.append(f'{storage.name} is truncated (no MCAP footer): read its '
                               f'complete records; {lost_tail(storage)}')
        return scan_view(storage, bad_chunks)
    if integrity is not None and (integrity.damaged or integrity.broken_at is not None):
        return scan_view(storage, bad_chunks)
    return storage


def _open_reader(path: Path, report: StreamReport, stack: ExitStack) -> AnyReader:
    """Open AnyReader on the storage files of the bag (log-time order over the files).

    Tries, in order: the bag as it is; its storage files directly (when
    ``metadata.yaml`` is missing or unusable); for MCAP, a scan of their complete
    records (when the index is unusable).  A file whose footer is missing or whose CRCs
    fail is read by a scan of its complete records (:func:`_source`), the others as
    they are.
    """
    if not path.exists():
        raise BagError(f'{path}: no such bag (file or directory does not exist)')
    files = _bag_files(path, report)
    if not files:
        raise BagError(f'{path}: not a bag (no .mcap or .db3 file), nothing to analyze')
    report.storage = 'sqlite3' if files[0].suffix == '.db3' else 'mcap'
    sources = [_source(file, report) for file in files]
    names = ', '.join(file.name for file in files)
    candidates: list[tuple[Callable, list[Path], str]] = []
    if any(isinstance(source, McapView) for source in sources):
        candidates.append((_any_reader, sources, ''))
    else:
        if path.is_dir() and (path / 'metadata.yaml').exists():
            candidates.append((_any_reader, [path], ''))
        elif path.is_dir():
            report.problems.append(
                f'no metadata.yaml (the recording was not closed): read {names} directly')
        candidates.append((_any_reader, sources, f'read {names} directly'))
        if report.storage == 'mcap':
            candidates.append((_any_reader, [scan_view(file) for file in files],
                               f'read the complete records of {names} without the index'))
    candidates.append((DefinedTypesReader, sources,
                       'read the topics whose message definitions parse'))
    errors = []
    for opener, sources, note in candidates:
        try:
            reader = opener(sources)
        except Exception as error:  # rosbags raises many types for damaged files
            errors.append(one_line(error))
            continue
        stack.callback(reader.close)
        if errors:
            report.problems.append(f'bag not readable as it is ({errors[0]}): {note}')
        return reader
    raise BagError(f'{path}: not a readable bag ({errors[0]}), nothing to analyze')


def _integrity(storage: Path, report: StreamReport) -> Integrity | None:
    """Check the CRC32s of an MCAP file; one problem per failed check (None: not MCAP)."""
    status = storage.stat()
    checked = _checked(storage.resolve(), status.st_ino, status.st_size, status.st_mtime_ns)
    if checked is None:
        return None
    integrity, footer = checked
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


@lru_cache(maxsize=16)
def _checked(storage: Path, inode: int, size: int, mtime_ns: int
             ) -> tuple[Integrity, bool] | None:
    """Return the CRC checks and whether the footer is there (None: not MCAP).

    Cached by path, inode, size and modification time: choosing the topics
    (:func:`peek`) and reading (:func:`stream_bag`) check the same file one after the
    other.
    """
    with storage.open('rb') as bio:
        if bio.read(len(MAGIC)) != MAGIC:
            return None
        return check_integrity(bio, size), has_footer(bio)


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


def _raw_messages(reader: AnyReader, connections: list[Connection]
                  ) -> Iterator[tuple[Connection, int, bytes]]:
    """Yield raw messages in log-time order over the storage files.

    A file read by a record scan (no index) yields its messages in file order.
    """
    streams = []
    for file in reader.readers:
        own = {id(c) for c in file.connections}
        mine = [c for c in connections if id(c) in own]
        if mine:
            scan = isinstance(file.path, McapView)
            streams.append(file.storage.messages_scan(mine) if scan else file.messages(mine))
    yield from heapq.merge(*streams, key=lambda message: message[1])


def _same_connection(storage: Connection, connection: Connection) -> bool:
    """Whether a storage file's connection is ``connection`` of a bag directory (as rosbags)."""
    return (storage.topic == connection.topic and storage.msgtype == connection.msgtype
            and storage.ext == connection.ext
            and (not storage.digest or not connection.digest
                 or storage.digest == connection.digest))


def _storage_messages(file, mine: list[Connection]) -> Iterator:
    """Yield a bag file's messages: chunk by chunk where it can, else one by one.

    What rosbags' ``Reader.messages`` yields for ``mine``, in its order, with each
    indexed MCAP storage file whose chunks follow one another in time read as
    :class:`~haptic_settle.bag.chunks.ChunkMessages`.
    """
    if isinstance(file.path, McapView):
        yield from file.storage.messages_scan(mine)
        return
    if file.compression_mode == 'message':
        yield from file.messages(mine)
        return
    if isinstance(file.storage, DirectoryReader):
        storages = [(storage, {x.id: c for x in storage.connections
                               if (c := next((y for y in mine if _same_connection(x, y)),
                                             None))})
                    for storage in file.storage.storages]
    else:
        storages = [(file.storage, {c.id: c for c in mine})]
    for storage, channels in storages:
        if not channels:
            continue
        chunks = (chunk_messages(storage, channels) if isinstance(storage, McapReader)
                  else None)
        if chunks is not None:
            yield from chunks
            continue
        own = [x for x in storage.connections if x.id in channels]
        for connection, timestamp, data in storage.messages(own):
            yield channels[connection.id], timestamp, data


def _messages(reader: AnyReader, connections: list[Connection]) -> Iterator:
    """Yield the messages of ``connections`` in log-time order over the storage files.

    Chunks of indexed MCAP files come as
    :class:`~haptic_settle.bag.chunks.ChunkMessages`, other messages as
    ``(connection, log time, bytes)``; files whose time ranges overlap are merged message
    by message (:func:`_raw_messages`).
    """
    files = [file for file in reader.readers
             if any(id(c) in {id(x) for x in file.connections} for c in connections)]
    if any(a.end_time - 1 > b.start_time for a, b in pairwise(files)):
        yield from _raw_messages(reader, connections)
        return
    for file in files:
        own = {id(c) for c in file.connections}
        yield from _storage_messages(file, [c for c in connections if id(c) in own])


def _deliver(messages, decoder: Decoder, report: StreamReport) -> None:
    """Hand each message, or chunk of messages, to the decoder.

    An error of the reader itself (corrupt data) stops the reading there, with a problem
    in ``report``.
    """
    try:
        for item in messages:
            if isinstance(item, ChunkMessages):
                decoder.chunk(item)
            else:
                decoder.message(*item)
    except BagError:
        raise
    except Exception as error:  # corrupt data can make rosbags raise anything
        report.stopped_at_ns = decoder.last_ns
        report.problems.append(
            f'unreadable data after {decoder.count} messages (log time '
            f'{(decoder.last_ns or 0) / 1e9:.3f} s): {one_line(error)}; stopped reading there')


def _undecodable(reader: AnyReader) -> dict[int, str]:
    """Map the id of each connection whose type the bag does not define fully to why."""
    bad = {}
    for connection in reader.connections:
        try:
            reader.typestore.get_msgdef(connection.msgtype)
        except KeyError as error:  # rosbags: a type it was not given
            missing = error.args[0] if error.args else connection.msgtype
            bad[id(connection)] = ('the bag has no message definition of it that parses'
                                   if missing == connection.msgtype else
                                   f'its message definition uses {missing}, which the bag '
                                   'does not define')
    return bad


def _failures(connections: list[tuple[Connection, str]]) -> dict[tuple[str, str], list]:
    """Sum the messages of connections that cannot be decoded: (topic, type) -> [count, why]."""
    failed: dict[tuple[str, str], list] = {}
    for connection, why in connections:
        failed.setdefault((connection.topic, connection.msgtype), [0, why])[0] += \
            connection.msgcount
    return failed


def _refuse_or_list(report: StreamReport, needed: dict[str, str],
                    failed: dict[tuple[str, str], list], delivered: Counter) -> None:
    """List each topic whose messages cannot be decoded; refuse a required one without any.

    ``needed`` maps the topics read to their :data:`TOPICS` key; ``failed`` maps
    ``(topic, type)`` to ``[count, why]``; ``delivered`` counts the messages decoded
    per topic.
    """
    for (topic, msgtype), (count, why) in failed.items():
        if needed.get(topic) in REQUIRED and not delivered[topic]:
            raise BagError(f'{report.path}: no {topic} message ({msgtype}) can be decoded '
                           f'({why}), nothing to analyze')
        use = 'left out' if topic in needed else 'not needed by the analysis'
        report.problems.append(f'{count} {topic} messages ({msgtype}) cannot be decoded '
                               f'({why}): {use}')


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
        reader = _open_reader(path, report, stack)
        found = _find_connections(reader, names, report)
        needed = {c.topic: key for key, conns in found.items() for c in conns}
        bad = _undecodable(reader)
        _refuse_or_list(report, needed, _failures(
            [(c, bad[id(c)]) for c in reader.connections if id(c) in bad]), Counter())
        keys = {id(c): key for key, conns in found.items() for c in conns if id(c) not in bad}
        connections = [c for conns in found.values() for c in conns if id(c) in keys]
        report.expected_messages = sum(c.msgcount for c in connections)
        decoder = Decoder(sink, keys, reader.typestore, joint, progress,
                          report.expected_messages)
        _deliver(_messages(reader, connections), decoder, report)
        report.joint = decoder.joint_name
        report.messages = decoder.delivered.total()
        report.skipped_messages = sum(count for count, _ in decoder.failed.values())
        _refuse_or_list(report, needed, decoder.failed, decoder.delivered)
        if progress is not None:
            progress(report.messages, report.expected_messages)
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
        reader = _open_reader(path, StreamReport(path=path), stack)
        topics = {c.topic: c.msgtype for c in reader.connections}
        texts: dict[str, list[str]] = {}
        for connection in reader.connections:
            if connection.msgtype != TOPICS['trials']:
                continue
            found = texts.setdefault(connection.topic, [])
            try:
                for _, _, raw in _raw_messages(reader, [connection]):
                    found.append(reader.typestore.deserialize_cdr(raw, connection.msgtype).data)
                    if len(found) >= count:
                        break
            except Exception:  # damaged data: stream_bag reports it
                continue
    return topics, texts
