"""joint_driver with the MuJoCo plant (config/lwr_arm_mujoco.yaml) as real processes over DDS.

Lockstep: the step response of joint 5 through the three nodes is the rigid theory of
``M_55 + armature``, and the published trajectory is MuJoCo stepped by this test with the
published torques; ``joint_states`` carries the seven joints under the model's names, the
braked ones where the keyframe holds them.  Brake and reset, a restart, the realtime clock
and a refused model work as for the other plants; ``haptic-settle demo`` runs the
experiment and the analysis on the arm.
"""

import copy
import json
from pathlib import Path
import subprocess
import sys
import time

from haptic_settle.cli.bringup import loop_parameters, write_params_file
from haptic_settle.nodes.common import STATS_QOS, STATUS_QOS
from haptic_settle.theory.general import delayed_loop, loop_is_stable, sampled_response
from haptic_settle.theory.mujoco_model import braked_model
import mujoco
import numpy as np
import pytest
from ros_harness import DomainLease, RosGraph
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_loop_nodes import excite, Recorder, statuses, TAU0, wait_recording, wait_ticks

CONFIG = 'lwr_arm_mujoco'
LOOP = ('joint_driver', 'delay_injection', 'virtual_wall')
JOINTS = [f'joint{i}' for i in range(1, 8)]
ACTIVE = JOINTS.index('joint5')


@pytest.fixture(scope='module')
def arm():
    return braked_model('lwr_arm.xml', 'joint5')


def start_loop(graph, tmp_path, **overrides):
    """Start the three nodes with config/lwr_arm_mujoco.yaml plus ``{node: {param: value}}``."""
    parameters = loop_parameters(CONFIG, overrides)
    params_file = write_params_file(parameters, tmp_path / 'loop.yaml')
    processes = {name: graph.start(name, params_file=params_file) for name in LOOP}
    return params_file, processes


@pytest.mark.ros
@pytest.mark.timeout(90)
@pytest.mark.parametrize('stiffness, damping, added', [(3000.0, 35.0, 0), (900.0, 14.0, 3)])
def test_lockstep_response_is_the_theory_and_mujoco_itself(
        ros_graph, tmp_path, arm, stiffness, damping, added):
    d = 2 + added                                   # the config's intrinsic 2 ticks + added
    loop = delayed_loop(arm.plant, d, 1e-3)
    assert loop_is_stable(loop, stiffness, damping)
    states = Recorder(ros_graph, 'joint_states', joints=7, index=ACTIVE)
    commands = Recorder(ros_graph, 'joint_command')
    # The step is published once: the wall holds it however long the 600 ticks take in
    # wall time (a loaded machine ran this lockstep loop at 140 ticks/s, past the default
    # 2 s excitation_timeout, which zeroed the step mid-response).
    start_loop(ros_graph, tmp_path, delay_injection={'delay_ticks': added},
               virtual_wall={'stiffness': stiffness, 'damping': damping,
                             'excitation_timeout': 0.0})
    wait_recording(ros_graph, states, commands)
    excite(ros_graph)
    n = 600
    ros_graph.spin_until(lambda: commands.first_nonzero_effort is not None, 20, 'the onset')
    n0 = commands.first_nonzero_effort + d          # docs/CONTRACT.md, Stamps
    ros_graph.spin_until(lambda: states.last >= n0 + n, 30, 'the step response')
    theta = states.by_tick
    start = n0 - d - 1
    assert all(k in theta for k in range(start, n0 + n)), 'the recording lost ticks'
    first = theta[start]
    assert first.name == JOINTS
    assert [first.position[i] for i in range(7) if i != ACTIVE] == [
        arm.braked_positions[name] for name in JOINTS if name != 'joint5']
    assert first.position[ACTIVE] == first.velocity[ACTIVE] == 0.0   # at rest
    measured = np.array([theta[k].position[ACTIVE] for k in range(n0, n0 + n)])
    expected = sampled_response(loop, stiffness, damping, n, TAU0)
    np.testing.assert_allclose(measured, expected, rtol=0,
                               atol=1e-12 * TAU0 / stiffness)
    # MuJoCo stepped here with the published torques (effort[j]: the torque over [j, j+1))
    model = copy.copy(arm.model)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_GRAVITY
    data = mujoco.MjData(model)
    for k in range(start, n0 + n):
        message = theta[k]
        assert (message.position[ACTIVE], message.velocity[ACTIVE]) == (data.qpos[0],
                                                                        data.qvel[0]), k
        assert [message.position[i] for i in range(7)] == [
            data.qpos[0] if i == ACTIVE else first.position[i] for i in range(7)]
        data.qfrc_applied[0] = message.effort[ACTIVE]
        mujoco.mj_step(model, data)


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_brake_reset_and_restart(ros_graph, tmp_path, arm):
    status = ros_graph.subscribe('driver_status', String, STATUS_QOS)
    states = Recorder(ros_graph, 'joint_states', joints=7, index=ACTIVE)
    assert not loop_is_stable(delayed_loop(arm.plant, 2, 1e-3), 30000.0, 0.0)
    params_file, processes = start_loop(
        ros_graph, tmp_path, virtual_wall={'stiffness': 30000.0, 'damping': 0.0,
                                           'torque_limit': 1.0e4})
    wait_ticks(ros_graph, states, 50)
    start = next(s for s in statuses(status) if s['event'] == 'start')
    assert start['plant']['plant_model'] == 'mujoco'
    assert start['plant']['inertia'] == arm.inertia and start['plant']['active_joint'] == 'joint5'
    excite(ros_graph)
    ros_graph.spin_until(lambda: any(s['event'] == 'brake' for s in statuses(status)), 25,
                         'the brake')
    brake = next(s for s in statuses(status) if s['event'] == 'brake')
    assert 'exceeds' in brake['why'] and '_limit' in brake['why']
    wait_ticks(ros_graph, states, 60)
    held = [states.by_tick[k] for k in range(states.last - 50, states.last + 1)]
    assert all(m.position[ACTIVE] == held[0].position[ACTIVE] and m.velocity[ACTIVE] == 0.0
               and m.effort[ACTIVE] == 0.0 for m in held)
    assert ros_graph.set_parameters('virtual_wall', {'stiffness': 2000.0, 'damping': 20.0})[
        0].successful
    excite(ros_graph, 0.0)
    assert ros_graph.call(Trigger, 'joint_driver/reset_brake', Trigger.Request()).success
    ros_graph.spin_until(lambda: statuses(status)[-1]['event'] == 'reset', 10, 'the reset')
    wait_ticks(ros_graph, states, 400)
    assert not statuses(status)[-1]['braked']
    assert abs(states.latest().position[ACTIVE]) < 1e-6   # back at rest at the wall

    ros_graph.stop(processes['joint_driver'])
    ros_graph.start('joint_driver', params_file=params_file)
    ros_graph.spin_until(lambda: len({s['session'] for s in statuses(status)
                                      if s['event'] == 'start'}) == 2, 20, 'the new start')
    wait_ticks(ros_graph, states, 300)
    current = [s for s in statuses(status) if s['session'] == statuses(status)[-1]['session']]
    assert not any(s['event'] == 'brake' for s in current), current
    assert states.latest().position[ACTIVE] == 0.0     # a new run at rest at its start


@pytest.mark.ros
@pytest.mark.serial
@pytest.mark.timeout(60)
def test_realtime_clock_runs_the_mujoco_plant(ros_graph, tmp_path):
    stats = ros_graph.subscribe('tick_stats', String, STATS_QOS)
    start_loop(ros_graph, tmp_path, joint_driver={'clock': 'realtime', 'stats_interval': 0.5,
                                                  'command_timeout': 5.0})
    ros_graph.spin_until(lambda: any('latency_ms' in json.loads(m.data) for m in stats[1:]),
                         20, 'a realtime tick report')
    began = json.loads(stats[-1].data)
    ros_graph.spin_for(2.0)
    report = json.loads(stats[-1].data)
    # the rate is the machine's (a loaded one misses timer calls, the rigid mock as well)
    assert report['clock'] == 'realtime' and not report['braked']
    assert report['ticks'] > began['ticks'] and report['answered_ticks'] > 0
    assert report['commands'] > 0 and report['loop_delay_ticks'] >= 2  # intrinsic 2


@pytest.mark.ros
@pytest.mark.parametrize('params, words', [
    ({'active_joint': 'elbow'}, "active_joint 'elbow' is not a joint of lwr_arm.xml"),
    ({'model_file': 'nowhere.xml'}, "model_file 'nowhere.xml' not found"),
    ({'joint_names': ['joint5', 'gripper']}, "'gripper' is not a joint of lwr_arm.xml"),
])
def test_a_bad_model_is_refused_at_start_with_one_line(tmp_path, params, words):
    graph = RosGraph(tmp_path)  # not the fixture: this exit code 2 is the expected outcome
    try:
        process = graph.start('joint_driver', node=None, expect_exit=True,
                              params={'plant_model': 'mujoco', 'active_joint': 'joint5',
                                      **params})
        began = time.monotonic()
        assert process.wait(60) == 2
        output = process.output()
    finally:
        graph.close()
    assert time.monotonic() - began < 60
    assert 'Traceback' not in output
    errors = [line for line in output.splitlines() if 'error' in line.lower()]
    assert len(errors) == 1 and words in errors[0], output


@pytest.mark.ros
@pytest.mark.slow
def test_demo_on_the_arm_measures_the_theorys_costs(tmp_path, arm):
    lease = DomainLease()
    try:
        done = subprocess.run(
            [str(Path(sys.executable).parent / 'haptic-settle'), 'demo', '--config',
             f'config/{CONFIG}.yaml', '--out', str(tmp_path / 'out'), '--dampings', '20',
             '--delays', '0', '--K-step', '2000', '--domain-id', str(lease.domain_id)],
            capture_output=True, text=True, timeout=300)
    finally:
        lease.release()
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads((tmp_path / 'out' / 'protocol' / 'analysis' / 'results.json')
                         .read_text())
    (delay,) = results['delays']
    assert delay['total_delay_ticks'] == 2 and delay['stable_trials'] > 0
    assert delay['matching_trials'] == delay['stable_trials'], delay   # every settled C*
    assert results['plant']['inertia'] == pytest.approx(arm.inertia, rel=0.02)
    assert 'Traceback' not in done.stderr
