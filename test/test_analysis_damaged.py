"""What the analysis makes of a bag that lacks the commands or holds a stray storage file."""

import shutil

from haptic_settle.analysis.pipeline import analyze_bag
from haptic_settle.analysis.synthetic import MockPlant, Protocol, write_bag
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.recovery import readable_messages
from haptic_settle.bag.writer import BagWriter
import pytest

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


def test_without_commands_the_delay_comes_from_the_step_onset(bags):
    full = analyze_bag(bags / 'full')
    results = analyze_bag(bags / 'nocommand')
    assert any('step onset' in p for p in results['problems'])
    assert results['plant']['delay_ticks'] == full['plant']['delay_ticks'] == 2
    delays = sorted({t['delay_onset'] for t in results['trials']})
    assert delays == [2, 5]
    assert [d['total_delay_ticks'] for d in results['delays']] == [2, 5]


def test_a_stray_storage_file_is_ignored_for_the_one_metadata_names(bags, tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(bags / 'full', bag)
    shutil.copy(bags / 'nocommand' / 'nocommand.mcap', bag / 'aaa_stray.mcap')
    results = analyze_bag(bag)
    assert any('ignored aaa_stray.mcap' in p for p in results['problems'])
    assert results['trials'] == analyze_bag(bags / 'full')['trials']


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
