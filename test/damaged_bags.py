"""Damaged bags for the reader's and the analysis' tests: split, truncated, bad definitions.

Built from a bag the tests wrote (:func:`synthetic_bags.write_bag`)
with the package's writer (:class:`~haptic_settle.bag.writer.BagWriter`) or rosbags'.
"""

import os
from pathlib import Path
import shutil
import struct

from haptic_settle.bag.reader import TOPICS
from haptic_settle.bag.recovery import readable_messages
from haptic_settle.bag.writer import BagWriter
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import StoragePlugin
from ruamel.yaml import YAML

READ = {'/' + key for key in TOPICS}
"""The topics stream_bag reads."""


def split_bag(source: Path, target: Path, metadata: bool = True):
    """Write the bag ``source`` as ``ros2 bag record --max-bag-size`` splits it: two files.

    The split falls in the middle of a trial; each file is a BagWriter bag checkpointed
    after each trial event (one MCAP chunk per trial).  ``metadata`` False: no
    ``metadata.yaml`` (the recorder was killed).  Returns the second file and, per file,
    the count of the messages stream_bag reads at the end of each chunk.
    """
    root, name = target.parent, target.name
    shutil.rmtree(target, ignore_errors=True)
    target.mkdir()
    messages = list(readable_messages(source))
    half = len(messages) // 2
    chunk_ends = []
    for number, part in enumerate((messages[:half], messages[half:])):
        ends, count = [], 0
        with BagWriter(root / f'{name}_{number}') as bag:
            for topic, log_ns, data in part:
                bag.write(topic, log_ns, data)
                count += topic in READ
                if topic == '/trials':
                    bag.checkpoint()
                    ends.append(count)
        chunk_ends.append(sorted({*ends, count} - {0}))
        os.replace(root / f'{name}_{number}' / f'{name}_{number}.mcap',
                   target / f'{name}_{number}.mcap')
    if metadata:
        _split_metadata([root / f'{name}_{n}' for n in (0, 1)], target)
    return target / f'{name}_1.mcap', chunk_ends


def _split_metadata(parts, target):
    """Write ``metadata.yaml`` naming the storage files of the one-file bags ``parts``."""
    yaml = YAML(typ='safe')
    infos = [yaml.load((part / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
             for part in parts]
    info = infos[0]
    info['relative_file_paths'] = [f'{part.name}.mcap' for part in parts]
    info['files'] = [{**other['files'][0], 'path': f'{part.name}.mcap'}
                     for other, part in zip(infos, parts, strict=True)]
    info['message_count'] = sum(other['message_count'] for other in infos)
    info['duration']['nanoseconds'] = (infos[-1]['starting_time']['nanoseconds_since_epoch']
                                       + infos[-1]['duration']['nanoseconds'])
    for topic, *others in zip(*(other['topics_with_message_count'] for other in infos),
                              strict=True):
        topic['message_count'] += sum(other['message_count'] for other in others)
    with (target / 'metadata.yaml').open('w') as stream:
        yaml.dump({'rosbag2_bagfile_information': info}, stream)


def cut_last_chunk(mcap: Path) -> int:
    """Cut ``mcap`` as a SIGKILL does: no summary, half its last chunk; return its length."""
    data = mcap.read_bytes()
    position, chunks = 8, []
    while position + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, position)
        if opcode == 0x0F:
            break
        if opcode == 0x06:
            chunks.append((position, length))
        position += 9 + length
    offset, length = chunks[-1]
    mcap.write_bytes(data[:offset + 9 + length // 2])
    return length


#: Message definitions rosbags cannot use: one that does not parse (AnyReader refuses
#: the bag at open) and one that names a type the bag does not define (deserializing
#: its messages fails).
BAD_DEFINITIONS = {'unparseable': 'float64 = 3\n', 'unknown_type': 'foo_msgs/Missing part\n'}
EXTRA_TOPIC, EXTRA_TYPE, EXTRA_COUNT = '/gripper_status', 'foo_msgs/msg/Status', 7


def copy_with_bad_definition(source, target, msgtype, definition):
    """Copy the bag ``source`` with rosbags' Writer, giving ``msgtype`` ``definition``.

    A ``msgtype`` not in the bag is a new topic (EXTRA_TOPIC, EXTRA_COUNT messages).
    """
    bogus_hash = 'RIHS01_' + '0' * 64
    with AnyReader([source]) as reader, Writer(target, version=9,
                                               storage_plugin=StoragePlugin.MCAP) as writer:
        def add(topic, connection_type, msgdef):
            return writer.add_connection(topic, connection_type, msgdef=msgdef,
                                         rihs01=bogus_hash if msgdef == definition else
                                         reader.typestore.hash_rihs01(connection_type))
        out = {}
        for c in reader.connections:
            msgdef = definition if c.msgtype == msgtype else c.msgdef.data
            out[c.id] = add(c.topic, c.msgtype, msgdef)
        for c, log_ns, data in reader.messages():
            writer.write(out[c.id], log_ns, data)
        if msgtype == EXTRA_TYPE:
            extra = add(EXTRA_TOPIC, EXTRA_TYPE, definition)
            for number in range(EXTRA_COUNT):
                writer.write(extra, log_ns + number, data)
