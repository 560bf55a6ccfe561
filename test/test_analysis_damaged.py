"""What the analysis makes of damaged bags (haptic_settle.analysis.pipeline, the CLI).

Bags that lack the commands, hold a stray storage file, are split with their last file
cut short, or hold a bad message definition.
"""

import shutil

from damaged_bags import (
    BAD_DEFINITIONS,
    copy_with_bad_definition,
    cut_last_chunk,
    EXTRA_TOPIC,
    EXTRA_TYPE,
    split_bag,
)
from haptic_settle.analysis.pipeline import analyze_bag, load_results
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.recovery import readable_messages
from haptic_settle.bag.writer import BagWriter
from haptic_settle.cli.main import main
import pytest
from synthetic_bags import MockPlant, Protocol, write_bag

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

PLANT = MockPlant(intrinsic_delay_ticks=2)
PROTOCOL = Protocol(mode='grid', stiffnesses=(2000.0, 3000.0), dampings=(20.0,),
                    added_delays_ticks=(0, 3), max_ticks=500)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Write the synthetic bag and a copy of it without /joint_command."""
    root = tmp_path_factory.mktemp('damaged')
    write_bag(root / 'full', PLANT, PROTOCOL)
    with BagWriter(root / 'nocommand', {'/joint_states': 'sensor_msgs/msg/JointState',
                                        '/trials': 'std_msgs/msg/String'}) as bag:
        for topic, log_ns, data in readable_messages(root / 'full'):
            if topic in bag.connections:
                bag.write(topic, log_ns, data)
    return root


@pytest.fixture(scope='module')
def full(bags):
    """Return the analysis of the undamaged bag."""
    return analyze_bag(bags / 'full')


def test_without_commands_the_delay_comes_from_the_step_onset(bags, full):
    results = analyze_bag(bags / 'nocommand')
    assert any('step onset' in p for p in results['problems'])
    assert results['plant']['delay_ticks'] == full['plant']['delay_ticks'] == 2
    delays = sorted({t['delay_onset'] for t in results['trials']})
    assert delays == [2, 5]
    assert [d['total_delay_ticks'] for d in results['delays']] == [2, 5]


def test_a_stray_storage_file_is_ignored_for_the_one_metadata_names(bags, full, tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(bags / 'full', bag)
    shutil.copy(bags / 'nocommand' / 'nocommand.mcap', bag / 'aaa_stray.mcap')
    results = analyze_bag(bag)
    assert any('ignored aaa_stray.mcap' in p for p in results['problems'])
    assert results['trials'] == full['trials']


def test_an_attempt_the_experiment_ran_again_is_not_a_trial_nor_a_duplicate():
    cutter = TrialCutter(period=1e-3)
    first = {'trial': 4, 'attempt': 0, 'repeated': True, 'verdict': 'incomplete',
             'reason': '3 joint states missing; run again', 'start_ns': None, 'end_ns': None}
    final = {'trial': 4, 'attempt': 1, 'verdict': 'refused', 'reason': 'refused by the wall',
             'start_ns': None, 'end_ns': None}
    cutter.record(first)
    cutter.record(final)
    assert cutter.repeated == [first]
    assert cutter.skipped == []                 # the final attempt is not a duplicate
    assert cutter.without_response == [final]


def analyze(bag, out, capsys):
    """Run ``haptic-settle analyze BAG --out OUT``; return the exit code and stderr."""
    code = main(['analyze', str(bag), '--out', str(out)])
    return code, capsys.readouterr().err


def test_analyze_a_split_bag_cut_short_lists_what_was_lost(bags, full, tmp_path, capsys):
    second, chunk_ends = split_bag(bags / 'full', tmp_path / 'split')
    cut_last_chunk(second)
    code, err = analyze(tmp_path / 'split', tmp_path / 'out', capsys)
    assert code == 0 and 'Traceback' not in err
    results = load_results(tmp_path / 'out')
    assert results['messages'] == chunk_ends[0][-1] + chunk_ends[1][-2]
    lost = [p for p in results['problems'] if second.name in p]
    assert len(lost) == 1 and 'partial last chunk' in lost[0]
    assert lost[0] in (tmp_path / 'out' / 'report.md').read_text()
    assert [t['trial'] for t in results['trials']] == [t['trial'] for t in full['trials']][:-1]


@pytest.mark.parametrize('msgtype', [EXTRA_TYPE, 'sensor_msgs/msg/JointState'])
def test_analyze_a_bag_with_a_bad_definition(bags, full, tmp_path, capsys, msgtype):
    """Not needed: listed in results.json and report.md; joint_states: one error line.

    The definition does not parse, which rosbags' AnyReader refuses at open.
    """
    copy_with_bad_definition(bags / 'full', tmp_path / 'bag', msgtype,
                             BAD_DEFINITIONS['unparseable'])
    code, err = analyze(tmp_path / 'bag', tmp_path / 'out', capsys)
    assert 'Traceback' not in err
    if msgtype == EXTRA_TYPE:
        assert code == 0
        results = load_results(tmp_path / 'out')
        listed = [p for p in results['problems'] if EXTRA_TOPIC in p and EXTRA_TYPE in p]
        assert len(listed) == 1 and listed[0] in (tmp_path / 'out' / 'report.md').read_text()
        assert results['trials'] == full['trials']   # as if the topic were not there
    else:
        lines = err.strip().splitlines()
        assert code != 0 and len(lines) == 1 and 'error' in lines[0]
        assert '/joint_states' in lines[0] and msgtype in lines[0]
        assert not (tmp_path / 'out' / 'results.json').exists()
