"""Which joint and which topics the analysis reads (docs/CONTRACT.md, Bag layout).

Synthetic bags as the mock loop writes them, on a multi-joint robot (the README's
ros2_control layout ``[shoulder, joint5, wrist]``, the wall on ``joint5``) and with the
loop's topics in a namespace next to a ``/joint_states`` broadcaster: the analysis must
give the single-joint bag's trials, take the joint and the topics from the config record
or the command line, and refuse what it cannot tell with the candidates (one line, exit
non-zero).
"""

from pathlib import Path
import subprocess
import sys

from haptic_settle.analysis import analyze_bag, BagError
from haptic_settle.bag.reader import topic_matches
from haptic_settle.nodes.cdr import joint_state_fields, joint_state_names, NamedJoint
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores
from synthetic_bags import Layout, MockPlant, Protocol, write_bag

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

PLANT = MockPlant(inertia=0.19, period=1e-3, intrinsic_delay_ticks=2)
GRID = Protocol(mode='grid', stiffnesses=(1000.0, 3000.0, 9000.0), dampings=(20.0,),
                max_ticks=800)
JOINTS = ('shoulder', 'joint5', 'wrist')
ARM = Layout(joints=JOINTS, active='joint5')
LWR = Layout(namespace='/lwr', broadcaster=True)
CLI = str(Path(sys.executable).parent / 'haptic-settle')


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Write the single-joint bag and its multi-joint and namespaced variants."""
    root = tmp_path_factory.mktemp('selection')
    layouts = {'single': Layout(), 'arm': ARM,
               'arm_unrecorded': Layout(joints=JOINTS, active='joint5', recorded=False),
               'lwr': LWR, 'lwr_unrecorded': Layout(namespace='/lwr', broadcaster=True,
                                                    recorded=False)}
    for name, layout in layouts.items():
        write_bag(root / name, PLANT, GRID, layout=layout)
    return root


@pytest.fixture(scope='module')
def single(bags):
    return analyze_bag(bags / 'single', figures=False)


def trials(results):
    return [(t['trial'], t['verdict'], t['Cstar'], t['delay_onset']) for t in results['trials']]


def run_cli(*args):
    return subprocess.run([CLI, 'analyze', *map(str, args)], capture_output=True, text=True,
                          timeout=240)


def test_the_single_joint_bag_has_settled_and_unstable_trials(single):
    verdicts = {t['verdict'] for t in single['trials']}
    assert verdicts == {'settled', 'unstable'}, verdicts
    assert single['joint'] == 'joint' and single['topics']['joint_states'] == '/joint_states'


def test_the_joint_named_in_the_config_record_is_analyzed(bags, single):
    results = analyze_bag(bags / 'arm', figures=False)
    assert results['joint'] == 'joint5'
    assert trials(results) == trials(single)
    assert results['plant']['inertia'] == pytest.approx(single['plant']['inertia'], rel=1e-12)
    assert results['delays'] == single['delays']


def test_joint_option_picks_the_joint_the_config_does_not_name(bags, single):
    results = analyze_bag(bags / 'arm_unrecorded', figures=False, joint='joint5')
    assert trials(results) == trials(single)
    done = run_cli(bags / 'arm_unrecorded', '--joint', 'joint5', '--json')
    assert done.returncode == 0, done.stderr
    assert '"joint": "joint5"' in done.stdout


def test_several_joints_and_none_named_is_refused_with_the_list(bags):
    with pytest.raises(BagError, match=r"\['shoulder', 'joint5', 'wrist'\]"):
        analyze_bag(bags / 'arm_unrecorded', figures=False)
    done = run_cli(bags / 'arm_unrecorded')
    assert done.returncode != 0 and done.stdout == ''
    assert done.stderr.count('\n') == 1, done.stderr
    assert "['shoulder', 'joint5', 'wrist']" in done.stderr and '--joint' in done.stderr
    unknown = run_cli(bags / 'arm', '--joint', 'elbow')
    assert unknown.returncode != 0 and unknown.stderr.count('\n') == 1, unknown.stderr
    assert "'elbow'" in unknown.stderr and "'joint5'" in unknown.stderr


def test_namespaced_topics_of_the_config_record_next_to_a_broadcaster(bags, single):
    for name in ('lwr', 'lwr_unrecorded'):   # the config's topics; else the trials' namespace
        results = analyze_bag(bags / name, figures=False)
        assert results['topics'] == {'joint_states': '/lwr/joint_states',
                                     'joint_command': '/lwr/joint_command',
                                     'trials': '/lwr/trials'}, name
        assert trials(results) == trials(single), name


@pytest.mark.parametrize('option', [('--namespace', '/lwr'), ('--namespace', 'lwr'),
                                    ('--topics', 'joint_states=lwr/joint_states'),
                                    ('--topics', 'joint_states=/lwr/joint_states,'
                                                 'trials=/lwr/trials')])
def test_namespace_and_topics_options(bags, single, option):
    done = run_cli(bags / 'lwr_unrecorded', *option, '--json')
    assert done.returncode == 0, done.stderr
    assert '"joint_states": "/lwr/joint_states"' in done.stdout


def test_an_ambiguous_topic_is_refused_with_the_candidates(bags):
    with pytest.raises(BagError, match='/joint_states, /lwr/joint_states'):
        analyze_bag(bags / 'lwr', figures=False, topics={'joint_states': 'joint_states'})
    done = run_cli(bags / 'lwr', '--topics', 'joint_states=joint_states')
    assert done.returncode != 0 and done.stderr.count('\n') == 1, done.stderr
    assert '/joint_states, /lwr/joint_states' in done.stderr
    missing = run_cli(bags / 'lwr', '--namespace', '/left')
    assert missing.returncode != 0 and missing.stderr.count('\n') == 1, missing.stderr
    assert "'/left/joint_states'" in missing.stderr and '/lwr/joint_states' in missing.stderr


def test_the_broadcaster_alone_is_what_a_bare_name_would_have_mixed_in(bags, single):
    # The refusal above guards a real difference: read as the experiment's states, the
    # broadcaster's /joint_states (joint at rest, every 10th tick) gives no trial at all.
    with pytest.raises(BagError, match='no complete trial'):
        analyze_bag(bags / 'lwr', figures=False,
                    topics={'joint_states': '/joint_states', 'trials': '/lwr/trials',
                            'joint_command': '/lwr/joint_command'})


def test_topic_names_match_absolute_exactly_and_relative_by_last_components():
    assert topic_matches('/lwr/joint_states', 'lwr/joint_states')
    assert topic_matches('/lwr/joint_states', 'joint_states')
    assert topic_matches('/lwr/joint_states', '/lwr/joint_states')
    assert not topic_matches('/lwr/joint_states', '/joint_states')
    assert not topic_matches('/xlwr/joint_states', 'lwr/joint_states')


def _joint_state(names, positions):
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    stamp = types['builtin_interfaces/msg/Time'](sec=3, nanosec=7)
    values = np.asarray(positions, dtype=float)
    msg = types['sensor_msgs/msg/JointState'](
        header=types['std_msgs/msg/Header'](stamp=stamp, frame_id='base'), name=list(names),
        position=values, velocity=values * 10, effort=values * 100)
    return store.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


def test_named_joint_reads_the_joint_by_name_from_cdr():
    raw = _joint_state(JOINTS, [0.1, 0.2, 0.3])
    assert joint_state_names(raw) == list(JOINTS)
    assert joint_state_fields(raw) == (3_000_000_007, 0.1, 1.0, 10.0)
    assert NamedJoint('joint5').fields(raw) == (3_000_000_007, 0.2, 2.0, 20.0)
    assert NamedJoint('wrist').fields(_joint_state(('wrist', 'joint5'), [0.3, 0.2]))[1] == 0.3
    assert NamedJoint('').fields(_joint_state(['only'], [0.5]))[1] == 0.5
    with pytest.raises(ValueError, match=r"3 joints \['shoulder', 'joint5', 'wrist'\]"):
        NamedJoint('').fields(raw)
    with pytest.raises(ValueError, match="'elbow' is not in joint_states"):
        NamedJoint('elbow').fields(raw)
