"""The loop values an experiment found and puts back (pure), and the wall's stale excitation."""

import json

from haptic_settle.experiment.actions import DELAY, WALL
from haptic_settle.experiment.restore import (
    load,
    LoopGuard,
    restore_actions,
    save,
    sidecar_path,
)
from haptic_settle.loop.wall import WallLaw
import pytest

FOUND = {WALL: {'stiffness': 50.0, 'damping': 3.0, 'setpoint': 0.01}, DELAY: {'delay_ticks': 1}}


def test_sidecar_is_next_to_the_bag_and_round_trips(tmp_path):
    path = sidecar_path(tmp_path / 'runs' / 'lwr_d2')
    assert path == tmp_path / 'runs' / 'lwr_d2.restore.json'
    path.parent.mkdir()
    assert load(path) is None
    save(path, {WALL: {'stiffness': 50, 'damping': 3.0, 'setpoint': 0.01}, DELAY: {
        'delay_ticks': 1}})
    assert load(path) == FOUND and isinstance(load(path)[WALL]['stiffness'], float)
    assert list(path.parent.iterdir()) == [path]              # no temporary file left


@pytest.mark.parametrize('content', [
    'not json', '{}', json.dumps({WALL: FOUND[WALL]}),
    json.dumps({**FOUND, DELAY: {'delay_ticks': 1.5}}),
    json.dumps({**FOUND, WALL: {**FOUND[WALL], 'setpoint': 'x'}}),
])
def test_a_broken_sidecar_is_refused_with_its_name(tmp_path, content):
    path = tmp_path / 'bag.restore.json'
    path.write_text(content)
    with pytest.raises(ValueError, match='bag.restore.json: not a loop restore file'):
        load(path)
    with pytest.raises(ValueError):
        LoopGuard(path)


def test_a_fresh_start_reads_saves_and_restores_at_the_end(tmp_path):
    path = tmp_path / 'bag.restore.json'
    guard = LoopGuard(path)
    assert not guard.left_unrestored and guard.exit_actions() == []   # nothing to restore yet
    guard = LoopGuard(path)
    assert guard.begin() == {WALL: ['stiffness', 'damping', 'setpoint'], DELAY: ['delay_ticks']}
    guard.read(WALL, FOUND[WALL])
    assert not guard.ready and not path.exists()
    guard.read(DELAY, FOUND[DELAY])
    assert guard.ready and load(path) == FOUND            # kept, in case of a SIGKILL
    wall, delay = guard.exit_actions()
    assert (wall.node, wall.values, delay.node, delay.values) == (
        WALL, FOUND[WALL], DELAY, FOUND[DELAY])
    assert guard.answered(delay, True) is False and path.exists()
    assert guard.answered(wall, True) is True and guard.restored and not path.exists()


def test_a_left_sidecar_is_restored_first_and_kept_until_the_end(tmp_path):
    path = tmp_path / 'bag.restore.json'
    save(path, FOUND)
    guard = LoopGuard(path)
    assert guard.left_unrestored
    actions = guard.begin()
    assert [a.values for a in actions] == [FOUND[WALL], FOUND[DELAY]]
    for action in actions:
        guard.answered(action, True)
    assert guard.ready and path.exists()                    # this run's own way out needs it
    for action in guard.exit_actions():
        guard.answered(action, True)
    assert not path.exists()


def test_a_refused_restore_keeps_the_sidecar_and_says_why(tmp_path):
    path = tmp_path / 'bag.restore.json'
    save(path, FOUND)
    guard = LoopGuard(path)
    wall, delay = guard.exit_actions()
    guard.answered(wall, False, 'stiffness 50.0 exceeds stiffness_limit 10.0')
    assert guard.answered(delay, True) is True
    assert not guard.restored and path.exists()
    assert guard.refusals == [f'virtual_wall refused {FOUND[WALL]}: stiffness 50.0 exceeds '
                              f'stiffness_limit 10.0']


def test_restore_actions_are_one_request_per_node():
    assert [(a.node, a.values) for a in restore_actions(FOUND)] == list(FOUND.items())


class Clock:

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_the_wall_zeroes_an_excitation_not_re_sent_within_the_timeout():
    clock = Clock()
    wall = WallLaw(0.0, 0.0, excitation_timeout=2.0, clock=clock)
    wall.update(excitation=15.0)
    clock.now += 1.9
    assert wall.torque(0.0) == 15.0
    wall.update(excitation=15.0)                            # re-sent: in force again
    clock.now += 1.9
    assert wall.torque(0.0) == 15.0
    assert wall.dropped == 0.0
    clock.now += 0.2
    assert wall.torque(0.0) == 0.0 and wall.excitation == 0.0
    assert wall.dropped == 15.0                             # for the node's warning line
    wall.dropped = 0.0
    clock.now += 100.0
    assert wall.torque(0.0) == 0.0 and wall.dropped == 0.0


def test_a_zero_timeout_keeps_the_excitation_and_a_bad_one_is_refused():
    clock = Clock()
    wall = WallLaw(0.0, 0.0, clock=clock)
    wall.update(excitation=15.0)
    clock.now += 1e6
    assert wall.torque(0.0) == 15.0
    for bad in (-1.0, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='excitation_timeout'):
            WallLaw(0.0, 0.0, excitation_timeout=bad)
