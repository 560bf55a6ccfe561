"""The crash-safe MCAP bag.

Readable by rosbags after every checkpoint, after SIGKILL and after a cut (once
recovered), and resumable without losing a message.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from haptic_settle.bag import writer as bag_writer
from haptic_settle.bag.writer import (
    BagError,
    BagWriter,
    JOINT_STATE,
    read_trials,
    recover,
    TYPESTORE,
)
import numpy as np
import pytest
from rosbags.rosbag2 import Reader, ReaderError

JointState = TYPESTORE.types[JOINT_STATE]
Time = TYPESTORE.types['builtin_interfaces/msg/Time']
Header = TYPESTORE.types['std_msgs/msg/Header']
TICKS = 400


def state(tick: int) -> bytes:
    message = JointState(header=Header(stamp=Time(sec=tick // 1000,
                                                  nanosec=tick % 1000 * 1_000_000),
                                       frame_id=''),
                         name=['joint5'], position=np.array([tick * 1e-3]),
                         velocity=np.array([0.0]), effort=np.array([1.0]))
    return bytes(TYPESTORE.serialize_cdr(message, JOINT_STATE))


def write_trial(bag: BagWriter, trial: int) -> None:
    """One trial's worth of messages and its /trials record, then a checkpoint."""
    first = trial * TICKS
    for tick in range(first, first + TICKS):
        bag.write('/joint_states', tick * 1_000_000, state(tick))
        bag.write('/joint_command', tick * 1_000_000, state(tick))
    bag.write_json('/trials', (first + TICKS) * 1_000_000,
                   {'trial': trial, 'start_ns': first * 1_000_000,
                    'end_ns': (first + TICKS - 1) * 1_000_000, 'verdict': 'settled'})
    bag.checkpoint()


def messages(path):
    with Reader(path) as reader:
        return [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]


def assert_trials_intact(path, trials):
    """Every listed trial is in /trials and all its samples are in the bag."""
    _, records = read_trials(path)
    assert [r['trial'] for r in records] == list(trials)
    stamps = {t for topic, t, _ in messages(path) if topic == '/joint_states'}
    for record in records:
        window = range(record['start_ns'], record['end_ns'] + 1, 1_000_000)
        assert set(window) <= stamps


def test_round_trip_one_mcap_file_with_every_message(tmp_path):
    path = tmp_path / 'bag'
    with BagWriter(path) as bag:
        bag.write_json('/trials', 0, {'event': 'config', 'tau0': 15.0})
        for trial in range(3):
            write_trial(bag, trial)
    assert sorted(p.name for p in path.iterdir()) == ['bag.mcap', 'metadata.yaml']
    with Reader(path) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts['/joint_states'] == counts['/joint_command'] == 3 * TICKS
    assert counts['/trials'] == 4
    read = [m for m in messages(path) if m[0] == '/joint_states']
    assert read[5] == ('/joint_states', 5_000_000, state(5))
    config, records = read_trials(path)
    assert config == {'event': 'config', 'tau0': 15.0}
    assert [r['trial'] for r in records] == [0, 1, 2]
    text = (path / 'metadata.yaml').read_text()
    assert 'storage_identifier: mcap' in text and 'relative_file_paths:\n  - bag.mcap' in text


def test_every_checkpoint_leaves_a_readable_bag_while_writing_goes_on(tmp_path):
    path = tmp_path / 'bag'
    bag = BagWriter(path)
    assert messages(path) == []                       # readable from the start
    write_trial(bag, 0)
    assert_trials_intact(path, [0])
    bag.write('/joint_states', 10**12, state(10**6))  # not yet checkpointed: not on disk
    assert_trials_intact(path, [0])
    write_trial(bag, 1)
    assert_trials_intact(path, [0, 1])
    bag.close()
    assert len([m for m in messages(path) if m[0] == '/joint_states']) == 2 * TICKS + 1


WRITER = """
import sys, time
sys.path.insert(0, {test_dir!r})
from test_bag_writer import BagWriter, write_trial
bag = BagWriter(sys.argv[1])
trial = 0
while True:
    write_trial(bag, trial)
    print(trial, flush=True)
    trial += 1
"""


@pytest.mark.foreground       # the writer must have written trials by the kill
@pytest.mark.parametrize('kill_after', [0.7, 1.3])
def test_sigkill_leaves_a_readable_bag_with_every_finished_trial(tmp_path, kill_after):
    path = tmp_path / 'bag'
    code = WRITER.format(test_dir=str(Path(__file__).parent))
    process = subprocess.Popen([sys.executable, '-c', code, str(path)],
                               stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(kill_after)
    process.send_signal(signal.SIGKILL)
    printed = process.communicate()[0].split()
    assert process.returncode == -signal.SIGKILL
    _, records = read_trials(path)                    # rosbags reads it as it is
    finished = [int(t) for t in printed]
    assert len(records) >= len(finished) >= 1
    assert_trials_intact(path, range(len(records)))


def cut_bag(path, trials, fraction=0.6):
    """Write ``trials`` trials to the bag at ``path``, keep ``fraction`` of its MCAP file."""
    with BagWriter(path) as bag:
        for trial in range(trials):
            write_trial(bag, trial)
    mcap = path / 'bag.mcap'
    os.truncate(mcap, int(mcap.stat().st_size * fraction))
    return mcap


def test_a_cut_bag_is_refused_clearly_and_recovered(tmp_path):
    path = tmp_path / 'bag'
    cut_bag(path, 4)
    with pytest.raises(BagError, match='cannot read bag'):
        read_trials(path)
    count = recover(path)
    _, records = read_trials(path)
    assert 1 <= len(records) < 4
    assert_trials_intact(path, range(len(records)))
    assert count == len(messages(path))
    assert not (path / '.resume').exists()


def test_a_record_length_past_any_file_is_refused_clearly(tmp_path):
    # What a reader of a bag being written can meet: no footer, then a record whose length
    # field holds garbage (rosbags raises OverflowError reading it).
    path = tmp_path / 'bag'
    mcap = cut_bag(path, 2)
    with open(mcap, 'r+b') as out:
        out.seek(9)                           # the header record's length, after the magic
        out.write(b'\xff' * 8)
    with pytest.raises(BagError, match=f'cannot read bag {path}: '):
        read_trials(path)
    with pytest.raises(BagError, match='the MCAP header is cut short'):
        recover(path)                        # what resume:=true does first


def test_a_checkpoint_cut_mid_write_is_recovered(tmp_path, monkeypatch):
    path = tmp_path / 'bag'
    bag = BagWriter(path)
    write_trial(bag, 0)
    write_trial(bag, 1)
    real_pwrite = os.pwrite
    calls = []

    def dying_pwrite(fd, data, offset):
        calls.append(len(data))
        if len(calls) == 2:                           # the block after the zeroed opcode
            real_pwrite(fd, bytes(data[:len(data) // 2]), offset)
            raise KeyboardInterrupt('killed in the middle of the checkpoint')
        return real_pwrite(fd, data, offset)

    monkeypatch.setattr(bag_writer.os, 'pwrite', dying_pwrite)
    with pytest.raises(KeyboardInterrupt):
        write_trial(bag, 2)
    monkeypatch.undo()
    with pytest.raises((ReaderError, BagError)):
        read_trials(path)
    recover(path)
    assert_trials_intact(path, [0, 1])


def test_resume_appends_after_the_old_messages(tmp_path):
    path = tmp_path / 'bag'
    with BagWriter(path) as bag:
        bag.write_json('/trials', 0, {'event': 'config'})
        write_trial(bag, 0)
    before = messages(path)
    with BagWriter.resume(path) as bag:
        write_trial(bag, 1)
    after = messages(path)
    assert after[:len(before)] == before
    assert_trials_intact(path, [0, 1])
    assert sorted(p.name for p in path.iterdir()) == ['bag.mcap', 'metadata.yaml']
    assert json.loads(json.dumps(read_trials(path)[0])) == {'event': 'config'}


def test_bad_paths_give_one_line_errors(tmp_path):
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'exists')
    with pytest.raises(BagError, match='no such bag directory'):
        BagWriter.resume(tmp_path / 'missing')
    junk = tmp_path / 'junk'
    junk.mkdir()
    (junk / 'junk.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='not an MCAP file'):
        recover(junk)


def test_chunks_carry_crcs_and_recover_leaves_out_only_a_corrupt_chunk(tmp_path):
    bag = tmp_path / 'bag'
    with BagWriter(bag) as writer:
        for trial in range(4):
            write_trial(writer, trial)
    mcap = bag / 'bag.mcap'
    data = bytearray(mcap.read_bytes())
    complete = messages(bag)
    chunks, position = [], 8
    while data[position] != 0x0F:
        length = int.from_bytes(data[position + 1:position + 9], 'little')
        if data[position] == 0x06:
            chunks.append(position)
            assert int.from_bytes(data[position + 33:position + 37], 'little') != 0
        position += 9 + length
    data[chunks[2] + 200] ^= 0x08  # inside the third chunk's compressed records
    mcap.write_bytes(data)
    with pytest.raises(ReaderError, match='checksum|[Dd]ecompress|zstd|[Ee]rror'):
        messages(bag)
    kept = recover(bag)
    recovered = messages(bag)
    assert kept == len(recovered)
    assert 0 < len(complete) - len(recovered) <= 2 * TICKS + 1
    assert set(recovered) < set(complete)


def test_a_recovered_bag_lists_what_it_holds(tmp_path, monkeypatch):
    monkeypatch.setattr(bag_writer, 'METADATA_INTERVAL', 1e9)  # metadata.yaml lags behind
    bag = tmp_path / 'bag'
    writer = BagWriter(bag)
    for trial in range(3):
        write_trial(writer, trial)
    with Reader(bag) as reader:  # as a SIGKILL leaves it: the MCAP is current, the YAML not
        assert reader.message_count < len(messages(bag))
    writer._writer.storage.release()
    kept = recover(bag)
    with Reader(bag) as reader:
        assert reader.message_count == kept == len(messages(bag)) == 3 * (2 * TICKS + 1)
