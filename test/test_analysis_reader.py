"""Reading bags for the analysis: storages, layouts, damaged bags (haptic_settle.bag.reader).

The bags are synthetic (synthetic_bags: the mock's exact ZOH physics
and the wall law, the stamps, topics and trial events of docs/CONTRACT.md).
"""

import os
import shutil

from damaged_bags import (
    BAD_DEFINITIONS,
    copy_with_bad_definition,
    cut_last_chunk,
    EXTRA_COUNT,
    EXTRA_TOPIC,
    EXTRA_TYPE,
    split_bag,
)
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import BagError, stream_bag
import numpy as np
import pytest
from synthetic_bags import MockPlant, Protocol, write_bag

PLANT = MockPlant(inertia=0.19, damping=0.0, intrinsic_delay_ticks=2)
# 30 trials, about 3.5 MB: a few MCAP chunks of 1 MiB, so a cut leaves complete chunks.
GRID = Protocol(mode='grid', stiffnesses=(1000.0, 2000.0, 3000.0, 4000.0, 5000.0),
                dampings=(10.0, 20.0, 30.0), added_delays_ticks=(0, 1), max_ticks=400,
                hold_ticks=60)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Write the protocol as an experiment-style MCAP bag and a record-style sqlite3 bag."""
    root = tmp_path_factory.mktemp('bags')
    count = write_bag(root / 'experiment', PLANT, GRID)
    assert write_bag(root / 'record', PLANT, GRID, storage='sqlite3', style='record') == count
    return root, count


def read_trials(path):
    cutter = TrialCutter()
    report = stream_bag(path, cutter)
    return report, cutter.pop_ready() + cutter.finish()


def copy_bag(bags, name):
    root, _ = bags
    target = root / name
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(root / 'experiment', target)
    return target, target / 'experiment.mcap'


def assert_same_trials(got, expected):
    assert [t.event['trial'] for t in got] == [t.event['trial'] for t in expected]
    for a, b in zip(got, expected, strict=True):
        assert a.first_tick == b.first_tick and a.onset == b.onset
        for name in ('position', 'velocity', 'effort', 'command'):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_experiment_bag_gives_every_trial_complete(bags):
    root, count = bags
    report, trials = read_trials(root / 'experiment')
    assert report.problems == [] and report.storage == 'mcap'
    assert report.messages == report.expected_messages
    assert len(trials) == count
    assert all(t.missing == 0 for t in trials)
    # Trial windows hold the onset n0 = s_e + d: the applied torque steps by tau0 there.
    for t in trials:
        assert t.effort[t.onset] - t.effort[t.onset - 1] == pytest.approx(15.0)
        assert t.response[0] == pytest.approx(-15.0 / t.event['K'])


def test_record_style_sqlite3_bag_gives_the_same_trials(bags):
    root, _ = bags
    _, expected = read_trials(root / 'experiment')
    report, trials = read_trials(root / 'record')
    assert report.storage == 'sqlite3' and report.problems == []
    assert_same_trials(trials, expected)


def test_storage_file_alone_reads_the_same(bags):
    root, _ = bags
    _, expected = read_trials(root / 'experiment')
    _, trials = read_trials(root / 'experiment' / 'experiment.mcap')
    assert_same_trials(trials, expected)


def test_missing_metadata_reads_the_storage_file(bags):
    _, expected = read_trials(bags[0] / 'experiment')
    bag, _ = copy_bag(bags, 'no_metadata')
    (bag / 'metadata.yaml').unlink()
    report, trials = read_trials(bag)
    assert len(report.problems) == 1 and 'no metadata.yaml' in report.problems[0]
    assert_same_trials(trials, expected)


def test_corrupt_metadata_reads_the_storage_file(bags):
    _, expected = read_trials(bags[0] / 'experiment')
    bag, _ = copy_bag(bags, 'bad_metadata')
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    report, trials = read_trials(bag)
    assert len(report.problems) == 1 and 'read experiment.mcap directly' in report.problems[0]
    assert_same_trials(trials, expected)


def test_truncated_mcap_recovers_the_complete_trials(bags):
    _, expected = read_trials(bags[0] / 'experiment')
    bag, mcap = copy_bag(bags, 'truncated')
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) * 3 // 4])
    report, trials = read_trials(bag)
    assert any('truncated' in p for p in report.problems)
    assert 0 < len(trials) < len(expected)
    assert_same_trials(trials, expected[:len(trials)])


def test_interrupted_checkpoint_zero_opcode_is_read_up_to_it(bags):
    """The experiment's writer marks an unfinished summary block with a zero opcode."""
    _, expected = read_trials(bags[0] / 'experiment')
    bag, mcap = copy_bag(bags, 'zero_opcode')
    data = mcap.read_bytes()
    data_end = data.rindex(b'\x0f\x04\x00\x00\x00\x00\x00\x00\x00')  # DataEnd record
    mcap.write_bytes(data[:data_end] + b'\x00' + os.urandom(300))
    report, trials = read_trials(bag)
    assert any('truncated' in p for p in report.problems)
    assert_same_trials(trials, expected)


def test_corrupt_bytes_stop_reading_with_what_was_read(bags):
    _, expected = read_trials(bags[0] / 'experiment')
    bag, mcap = copy_bag(bags, 'corrupt')
    data = bytearray(mcap.read_bytes())
    where = len(data) * 4 // 5  # inside the last chunk (1 MiB each): the first ones are whole
    data[where:where + 4000] = b'\xff' * 4000
    mcap.write_bytes(bytes(data))
    report, trials = read_trials(bag)
    assert report.problems
    assert all('\n' not in p for p in report.problems)
    assert 0 < len(trials) < len(expected)
    assert_same_trials(trials, expected[:len(trials)])


@pytest.mark.parametrize('damage, words', [
    ('missing', 'no such bag'),
    ('garbage', 'not an MCAP file'),
    ('empty_dir', 'not a bag'),
    ('no_trials', 'no trials topic'),
])
def test_unusable_bags_raise_one_clear_line(bags, tmp_path, damage, words):
    if damage == 'missing':
        path = tmp_path / 'nowhere'
    elif damage == 'garbage':
        path, mcap = copy_bag(bags, 'garbage')
        mcap.write_bytes(b'this is not an mcap file' * 100)
    elif damage == 'empty_dir':
        path = tmp_path / 'empty'
        path.mkdir()
    else:
        path = tmp_path / 'no_trials'
        write_bag(path, PLANT, Protocol(mode='grid', stiffnesses=(2000.0,), dampings=(10.0,),
                                        max_ticks=50), storage='sqlite3')
        _drop_trials_topic(path)
    with pytest.raises(BagError) as error:
        read_trials(path)
    message = str(error.value)
    assert words in message and '\n' not in message and str(path.name) in message


def _drop_trials_topic(path):
    """Rewrite a sqlite3 bag without its /trials topic (a bag lacking a needed topic)."""
    import apsw
    from ruamel.yaml import YAML

    database = apsw.Connection(str(next(path.glob('*.db3'))))
    (topic_id,) = database.execute("SELECT id FROM topics WHERE name = '/trials'").fetchone()
    database.execute('DELETE FROM messages WHERE topic_id = ?', (topic_id,))
    database.execute('DELETE FROM topics WHERE id = ?', (topic_id,))
    database.close()
    yaml = YAML(typ='safe')
    metadata = yaml.load((path / 'metadata.yaml').read_text())
    info = metadata['rosbag2_bagfile_information']
    info['topics_with_message_count'] = [
        t for t in info['topics_with_message_count'] if t['topic_metadata']['name'] != '/trials']
    with (path / 'metadata.yaml').open('w') as stream:
        yaml.dump(metadata, stream)


def test_split_bag_reads_both_files_in_log_time_order(bags):
    expected_report, expected = read_trials(bags[0] / 'experiment')
    bag = bags[0] / 'split'
    _, chunk_ends = split_bag(bags[0] / 'experiment', bag)
    report, trials = read_trials(bag)
    assert report.problems == []
    assert report.messages == chunk_ends[0][-1] + chunk_ends[1][-1] == expected_report.messages
    assert_same_trials(trials, expected)   # the trial cut by the split is whole again


@pytest.mark.parametrize('metadata', [True, False], ids=['metadata', 'killed_before_metadata'])
def test_split_bag_with_a_truncated_second_file_keeps_its_complete_chunks(bags, metadata):
    _, expected = read_trials(bags[0] / 'experiment')
    bag = bags[0] / f'split_cut_{metadata}'
    second, chunk_ends = split_bag(bags[0] / 'experiment', bag, metadata)
    length = cut_last_chunk(second)
    report, trials = read_trials(bag)
    # Every message of the first file and of the complete chunks of the second one.
    assert report.messages == chunk_ends[0][-1] + chunk_ends[1][-2]
    truncated = [p for p in report.problems if 'truncated' in p]
    assert len(truncated) == 1
    assert second.name in truncated[0] and 'partial last chunk' in truncated[0]
    assert f'{length // 2 + 9} of its {length + 9} bytes' in truncated[0]
    assert len(trials) == len(expected) - 1   # the last trial was in the lost chunk
    assert_same_trials(trials, expected[:-1])


@pytest.mark.parametrize('bad', sorted(BAD_DEFINITIONS))
def test_a_bad_definition_of_a_topic_not_needed_is_counted_and_listed(bags, tmp_path, bad):
    _, expected = read_trials(bags[0] / 'experiment')
    bag = tmp_path / bad
    copy_with_bad_definition(bags[0] / 'experiment', bag, EXTRA_TYPE, BAD_DEFINITIONS[bad])
    report, trials = read_trials(bag)
    listed = [p for p in report.problems if EXTRA_TOPIC in p]
    assert len(listed) == 1, report.problems
    assert f'{EXTRA_COUNT} {EXTRA_TOPIC} messages ({EXTRA_TYPE}) cannot be decoded' in listed[0]
    assert_same_trials(trials, expected)


@pytest.mark.parametrize('bad', sorted(BAD_DEFINITIONS))
def test_a_bad_joint_states_definition_is_one_clear_error(bags, tmp_path, bad):
    bag = tmp_path / bad
    copy_with_bad_definition(bags[0] / 'experiment', bag, 'sensor_msgs/msg/JointState',
                             BAD_DEFINITIONS[bad])
    with pytest.raises(BagError) as error:
        read_trials(bag)
    message = str(error.value)
    assert '\n' not in message
    assert '/joint_states' in message and 'sensor_msgs/msg/JointState' in message, message
