"""Crash-safe rosbag2 MCAP bags of the step-excitation experiment (docs/CONTRACT.md, Bag layout).

The experiment records raw CDR messages (rclpy ``raw=True`` subscriptions) into one
rosbag2 directory, storage ``mcap``, not split, written by ``rosbags`` (typestore
``ROS2_JAZZY``), so ``rosbags``, ``ros2 bag`` and PlotJuggler open it.

Crash safety.  ``rosbags``' own MCAP writer keeps the chunk index, the statistics and
the footer in memory and writes them on ``close()``; a process that is killed before
leaves a file that no reader opens (``File end magic is invalid``).  Here the MCAP
storage writes its summary and footer at every :meth:`BagWriter.checkpoint` (the
experiment checkpoints after each finished trial) and ``metadata.yaml`` is refreshed
at the same time, so the bag on disk is a complete, indexed bag of every finished trial
at all times.  Between checkpoints new records only live in memory.  A checkpoint
extends the file by one block written over the old summary: the block's first byte (an
MCAP opcode) is written as 0 first and set last, so a kill in the middle of the copy
leaves a file whose records end cleanly at that zero byte; :func:`recover` rebuilds a
readable bag from such a file (or from any MCAP cut short), and
:meth:`BagWriter.resume` does so before it appends.

Resuming rewrites the bag: every readable message of the old bag is copied into a new
MCAP file that then atomically replaces the old one, and recording continues in it.
"""

from collections.abc import Mapping
from io import BytesIO
import json
import os
from pathlib import Path
import shutil
import struct
import time
import zlib

from haptic_settle.bag.mcap import BagError, FOOTER_BYTES, jazzy_typestore
from haptic_settle.bag.recovery import mcap_path, readable_messages, READER_ERRORS
from rosbags.rosbag2 import Reader, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter

TYPESTORE = jazzy_typestore()

JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64 = 'std_msgs/msg/Float64'
STRING = 'std_msgs/msg/String'

#: The bag topics (name -> message type; docs/CONTRACT.md, Bag layout), required and optional.
TOPICS = {
    '/joint_states': JOINT_STATE,
    '/joint_command': JOINT_STATE,
    '/excitation': FLOAT64,
    '/trials': STRING,
    '/delayed_joint_states': JOINT_STATE,
    '/driver_status': STRING,
}
TRIALS_TOPIC = '/trials'
#: Seconds between refreshes of ``metadata.yaml`` at checkpoints.
METADATA_INTERVAL = 2.0


_RECORD = struct.Struct('<BQ')
#: Offset of ``uncompressed_crc`` in a chunk record (opcode, length, 3 x uint64).
_CHUNK_CRC = _RECORD.size + 24


class _FileTail:
    """The bytes that will extend an MCAP file at ``offset``, kept in memory.

    It is the ``bio`` that ``rosbags``' :class:`McapWriter` writes its chunks and its
    summary to: ``tell()`` is the position in the file, ``close()`` fills in the
    data-end and footer CRCs and writes the block.  ``crc`` is the CRC32 of the file's
    bytes before ``offset`` (MCAP specification, Data End: the data section's CRC
    runs from the magic on).
    """

    def __init__(self, fd: int, offset: int, crc: int):
        self.fd = fd
        self.offset = offset
        self.crc = crc
        self.block = BytesIO()

    def write(self, data) -> int:
        return self.block.write(data)

    def tell(self) -> int:
        return self.offset + self.block.tell()

    def crc_to(self, offset: int) -> int:
        """Return the CRC32 of the file's bytes before ``offset`` (>= ``self.offset``)."""
        with self.block.getbuffer() as block:
            return zlib.crc32(block[:offset - self.offset], self.crc)

    def _seal(self, block: memoryview) -> None:
        """Fill in the data section CRC (Data End) and the summary CRC (Footer)."""
        position = 0
        while position < len(block):
            opcode, length = _RECORD.unpack_from(block, position)
            if opcode == 0x0F:
                struct.pack_into('<I', block, position + _RECORD.size,
                                 zlib.crc32(block[:position], self.crc))
                break
            position += _RECORD.size + length
        footer = len(block) - FOOTER_BYTES
        if position >= len(block) or block[footer] != 0x02:
            return
        summary_start = struct.unpack_from('<Q', block, footer + _RECORD.size)[0]
        if summary_start:
            crc_field = footer + _RECORD.size + 16
            struct.pack_into('<I', block, crc_field,
                             zlib.crc32(block[summary_start - self.offset:crc_field]))

    def close(self) -> None:
        """Write the block over the old summary: opcode 0 first, the rest, the opcode."""
        block = self.block.getbuffer()
        if not block:
            return
        self._seal(block)
        os.pwrite(self.fd, b'\x00', self.offset)
        done = 1
        while done < len(block):
            done += os.pwrite(self.fd, block[done:], self.offset + done)
        os.pwrite(self.fd, block[:1], self.offset)
        os.ftruncate(self.fd, self.offset + len(block))
        block.release()


class _CheckpointMcapWriter(McapWriter):
    """``rosbags``' MCAP storage writer whose ``close()`` is a checkpoint.

    ``close()`` writes the pending chunk, the summary and the footer, and the writer
    goes on: the next checkpoint writes over that summary.  :meth:`release` ends it.
    """

    def __init__(self, path: Path, compression):
        super().__init__(path, compression)
        self.bio.flush()
        self.fd = os.dup(self.bio.fileno())
        data_end = self.bio.tell()
        self.bio.close()
        self.bio = _FileTail(self.fd, data_end, zlib.crc32(self.path.read_bytes()[:data_end]))

    def close_chunk(self) -> None:
        """Write the pending chunk with its ``uncompressed_crc`` (MCAP specification, Chunk)."""
        crc = zlib.crc32(self.chunk.bio.getbuffer())
        start = self.bio.tell() - self.bio.offset
        super().close_chunk()
        with self.bio.block.getbuffer() as block:
            struct.pack_into('<I', block, start + _CHUNK_CRC, crc)

    def close(self, version: int, metadata: str) -> None:
        if self.chunk.bio.tell():
            self.close_chunk()
        data_end = self.bio.tell()
        tail = self.bio
        super().close(version, metadata)
        self.bio = _FileTail(self.fd, data_end, tail.crc_to(data_end))
        self.version, self.metadata = version, metadata

    def release(self) -> None:
        """Close the file (after a checkpoint)."""
        os.close(self.fd)

    abort = release


class _CheckpointWriter(Writer):
    """``rosbags``' rosbag2 writer that can write its summary and metadata any time."""

    STORAGE_PLUGINS = {StoragePlugin.MCAP: _CheckpointMcapWriter}

    def checkpoint(self) -> None:
        """Write summary, footer and ``metadata.yaml`` for what was written so far."""
        storage = self.storage
        self.close()
        self.storage = storage


class BagWriter:
    """Write raw CDR messages to a crash-safe rosbag2 MCAP bag; use as a context manager.

    Args:
        path: The bag directory; it must not exist (see :meth:`resume`).
        topics: Topic name -> message type (e.g. ``'sensor_msgs/msg/JointState'``).
        compress: Compress the MCAP chunks with zstd (MCAP storage compression, which
            ``ros2 bag`` reads; joint states shrink about tenfold).

    Raises:
        BagError: The directory exists or cannot be created.

    """

    def __init__(self, path, topics: Mapping[str, str] = TOPICS, compress: bool = True):
        self.path = Path(path)
        try:
            self._writer = _CheckpointWriter(self.path, version=9,
                                             storage_plugin=StoragePlugin.MCAP)
            if compress:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except (WriterError, OSError) as error:
            raise BagError(f'cannot create bag {self.path}: {error}') from None
        self.connections = {
            topic: self._writer.add_connection(topic, msgtype, typestore=TYPESTORE)
            for topic, msgtype in topics.items()
        }
        self._writer.checkpoint()
        self._metadata_written = time.monotonic()

    @classmethod
    def resume(cls, path, topics: Mapping[str, str] = TOPICS,
               compress: bool = True) -> 'BagWriter':
        """Reopen the bag at ``path`` to append to it, recovering it if it was cut short.

        Every readable message is copied into a new MCAP file, which then replaces the
        old one atomically; a kill at any moment leaves either bag readable.

        Raises:
            BagError: ``path`` is not a bag this writer can read or recover.

        """
        path = Path(path)
        mcap = mcap_path(path)
        scratch = path / '.resume'
        if scratch.exists():
            shutil.rmtree(scratch)
        scratch.mkdir()
        fresh = cls(scratch / mcap.stem, topics, compress)
        try:
            for topic, timestamp, data in readable_messages(path):
                if topic in fresh.connections:
                    fresh.write(topic, timestamp, data)
            fresh._writer.checkpoint()
        except BaseException:
            fresh.close()
            shutil.rmtree(scratch)
            raise
        storage = fresh._writer.storage
        os.replace(storage.path, mcap)
        storage.path = mcap
        fresh._writer.metapath = path / 'metadata.yaml'
        fresh.path = path
        fresh._writer.checkpoint()
        shutil.rmtree(scratch)
        return fresh

    def write(self, topic: str, timestamp: int, data) -> None:
        """Record one serialized (CDR) message of ``topic`` at log time ``timestamp`` (ns)."""
        self._writer.write(self.connections[topic], timestamp, data)

    def write_json(self, topic: str, timestamp: int, record: Mapping) -> None:
        """Record ``record`` as a JSON ``std_msgs/String`` (the ``/trials`` events)."""
        message = TYPESTORE.types[STRING](data=json.dumps(record, allow_nan=False))
        self.write(topic, timestamp, TYPESTORE.serialize_cdr(message, STRING))

    def checkpoint(self) -> None:
        """Make everything written so far durable: MCAP summary and footer, metadata.yaml.

        ``metadata.yaml`` (two YAML dumps, the slow part) is refreshed at most every
        :data:`METADATA_INTERVAL` seconds; between refreshes only its message counts lag
        (readers take the messages from the MCAP file, whose summary is always current).
        """
        now = time.monotonic()
        storage = self._writer.storage
        if now - self._metadata_written < METADATA_INTERVAL:
            storage.close(storage.version, storage.metadata)
        else:
            self._writer.checkpoint()
            self._metadata_written = now

    def close(self) -> None:
        """Checkpoint (with ``metadata.yaml``) and close the bag."""
        if self._writer.storage is None:
            return
        self._writer.checkpoint()
        self._writer.storage.release()
        self._writer.storage = None

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def recover(path) -> int:
    """Rebuild a readable bag at ``path`` from what an interrupted writer left.

    Returns:
        The number of messages in the recovered bag.

    Raises:
        BagError: Nothing readable (not an MCAP bag).

    """
    with BagWriter.resume(path) as writer:
        return sum(writer._writer.counts.values())


def read_trials(path) -> tuple[dict | None, list[dict]]:
    """Return the ``config`` event and the finished-trial records of ``/trials``, in order.

    Other events (the adaptive schedule's reports) are left out.

    Raises:
        BagError: The bag cannot be read (try :func:`recover`).

    """
    config = None
    trials = []
    try:
        with Reader(Path(path)) as reader:
            connections = [c for c in reader.connections if c.topic == TRIALS_TOPIC]
            for _, _, data in reader.messages(connections=connections):
                record = json.loads(TYPESTORE.deserialize_cdr(data, STRING).data)
                if record.get('event') == 'config':
                    config = record
                elif 'event' not in record:   # other events are reports, not trials
                    trials.append(record)
    except READER_ERRORS as error:
        raise BagError(f'cannot read bag {path}: {error}') from None
    trials.sort(key=lambda trial: trial['trial'])
    return config, trials
