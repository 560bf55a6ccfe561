"""The MuJoCo plant: the braked model, the joint behind the mock's interface, bad input.

haptic_settle.theory.mujoco_model (the other joints folded into their bodies) against the
full model, haptic_settle.loop.mujoco_joint against MuJoCo stepped here with the same
torques and against the rigid ZOH theory of ``M_jj + armature``, the device effects, the
brake, and every refusal as one line.
"""

import copy
import math

from haptic_settle.experiment.parameters import defaults, make_runner
from haptic_settle.loop.driver_parameters import build_joint, declared_plant
from haptic_settle.loop.mock_joint import Realism, SafetyLimits
from haptic_settle.loop.mujoco_joint import MujocoJoint
from haptic_settle.nodes.joint_driver import PARAMETERS
from haptic_settle.theory.general import (
    delayed_loop,
    loop_is_stable,
    loop_optimum,
    sampled_response,
)
from haptic_settle.theory.mujoco_model import braked_model, INTEGRATORS
from haptic_settle.theory.plants import plant_from_parameters, RigidPlant
from haptic_settle.theory.settling import discrete_settling_cost
import mujoco
import numpy as np
import pytest
from sim_loop import SimLoop
from test_flexible_joint import run_lockstep
from test_lwr_arm import mass_matrix, MODEL

PERIOD = 1e-3
TAU0 = 15.0


@pytest.fixture(scope='module')
def arm():
    return braked_model('lwr_arm.xml', 'joint5')


@pytest.fixture(scope='module')
def full():
    return mujoco.MjModel.from_xml_path(str(MODEL))


def braked_qpos(full):
    return full.key_qpos[full.key('braked').id].copy()


# -- the braked model ----------------------------------------------------------------------

def test_the_active_joint_is_the_only_degree_of_freedom(arm, full):
    assert arm.model.nv == arm.model.nq == arm.model.njnt == 1
    assert arm.model.joint(0).name == 'joint5' and arm.active_joint == 'joint5'
    assert arm.joint_names == tuple(f'joint{i}' for i in range(1, 8))
    assert list(arm.braked_positions.values()) == braked_qpos(full).tolist()
    assert arm.model.nkey == arm.model.nu == arm.model.nsensor == 0


@pytest.mark.parametrize('angle', [0.0, 0.7, -2.0])
def test_the_braked_model_is_the_full_model_in_the_braked_configuration(arm, full, angle):
    qpos = braked_qpos(full)
    qpos[4] = angle
    matrix, data = mass_matrix(full, qpos)
    locked = mujoco.MjData(arm.model)
    locked.qpos[0] = angle
    mujoco.mj_forward(arm.model, locked)
    np.testing.assert_allclose(locked.xpos, data.xpos, rtol=0, atol=1e-15)
    np.testing.assert_allclose(locked.xmat, data.xmat, rtol=0, atol=1e-15)
    one = np.zeros((1, 1))
    mujoco.mj_fullM(arm.model, locked, one)
    assert one[0, 0] == pytest.approx(matrix[4, 4], rel=1e-14)  # M_55 + armature
    assert arm.inertia == pytest.approx(matrix[4, 4], rel=1e-14)
    assert locked.qfrc_bias[0] == pytest.approx(data.qfrc_bias[4], rel=1e-12)  # gravity


def test_the_theory_plant_of_the_model(arm):
    assert arm.plant == RigidPlant(arm.inertia, 0.0, 0.0)
    parameters = {'plant_model': 'mujoco', 'active_joint': 'joint5'}
    assert plant_from_parameters(parameters) == arm.plant
    assert braked_model(MODEL, 'joint5', '').inertia != arm.inertia  # qpos0: not braked


def test_the_other_joints_are_held_exactly(arm, full):
    joint = MujocoJoint(arm, PERIOD)
    data = joint.data
    mujoco.mj_forward(joint.model, data)
    proximal = data.xpos[:6].copy()   # world, base, link1..link4: braked
    for k in range(400):
        joint.step(joint.check_torque(20.0 * math.sin(k / 30.0)))
    assert abs(joint.position) > 0.1
    np.testing.assert_array_equal(data.xpos[:6], proximal)
    # links 5..7 turn rigidly about joint 5's axis: their distance to the axis stays
    anchor, axis = data.xanchor[0], data.xaxis[0]
    start = MujocoJoint(arm, PERIOD).data
    mujoco.mj_forward(arm.model, start)
    for body in (6, 7, 8):
        before, after = start.xipos[body] - anchor, data.xipos[body] - anchor
        assert np.linalg.norm(np.cross(after, axis)) == pytest.approx(
            np.linalg.norm(np.cross(before, axis)), rel=1e-12)


# -- the joint -----------------------------------------------------------------------------

def test_the_published_trajectory_is_mujoco_stepped_with_the_same_torques(arm):
    joint = MujocoJoint(arm, PERIOD, initial_position=0.05, integrator='implicitfast',
                        physics_steps=3, gravity_compensation=False)
    model = copy.copy(arm.model)
    model.opt.timestep = PERIOD / 3
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    data = mujoco.MjData(model)
    data.qpos[0] = 0.05
    rng = np.random.default_rng(5)
    for torque in rng.uniform(-10.0, 10.0, 300):
        joint.step(joint.check_torque(torque))
        data.qfrc_applied[0] = torque
        for _ in range(3):
            mujoco.mj_step(model, data)
        assert (joint.position, joint.velocity) == (data.qpos[0], data.qvel[0])


def test_a_constant_torque_accelerates_the_inertia_exactly(arm):
    joint = MujocoJoint(arm, PERIOD)
    for _ in range(100):
        joint.step(joint.check_torque(15.0))
    assert joint.position == pytest.approx(0.5 * 15.0 / arm.inertia * 0.1 ** 2, rel=1e-12)
    assert joint.velocity == pytest.approx(15.0 / arm.inertia * 0.1, rel=1e-12)


@pytest.mark.parametrize('delay, stiffness, damping', [(2, 3000.0, 35.0), (5, 900.0, 14.0),
                                                       (2, 11000.0, 60.0)])
def test_the_lockstep_loop_is_the_rigid_theory(arm, delay, stiffness, damping):
    loop = delayed_loop(arm.plant, delay, PERIOD)
    assert loop_is_stable(loop, stiffness, damping)
    theory = sampled_response(loop, stiffness, damping, 2000, TAU0)
    measured = run_lockstep(MujocoJoint(arm, PERIOD), stiffness, damping, delay, TAU0, 2000)
    step = TAU0 / stiffness
    assert np.abs(measured - theory).max() <= 1e-12 * step
    cost = discrete_settling_cost(theory, 0.0, step, threshold=0.02)
    assert math.isfinite(cost)
    assert discrete_settling_cost(measured, 0.0, step, threshold=0.02) == cost


def test_euler_is_first_order_and_not_exact(arm):
    stiffness, damping, delay = 3000.0, 35.0, 2
    theory = sampled_response(delayed_loop(arm.plant, delay, PERIOD), stiffness, damping,
                              1000, TAU0)
    errors = [np.abs(run_lockstep(MujocoJoint(arm, PERIOD, integrator='Euler',
                                              physics_steps=steps),
                                  stiffness, damping, delay, TAU0, 1000) - theory).max()
              for steps in (1, 10)]
    assert errors[0] > 1e-3 * TAU0 / stiffness
    assert errors[1] == pytest.approx(errors[0] / 10, rel=0.3)


def test_gravity_compensation(arm, full):
    held = MujocoJoint(arm, PERIOD)
    for _ in range(1000):
        held.step(held.check_torque(0.0))
    assert (held.position, held.velocity) == (0.0, 0.0)
    falling = MujocoJoint(arm, PERIOD, gravity_compensation=False)
    falling.step(falling.check_torque(0.0))
    gravity = -mass_matrix(full, braked_qpos(full))[1].qfrc_bias[4]  # at rest: gravity only
    assert falling.position == pytest.approx(0.5 * gravity / arm.inertia * PERIOD ** 2,
                                             rel=1e-6)


def test_coulomb_friction_is_the_joints_frictionloss(arm):
    stuck = MujocoJoint(arm, PERIOD, realism=Realism(coulomb_friction=2.0))
    assert stuck.model.dof_frictionloss[0] == 2.0 and arm.model.dof_frictionloss[0] == 0.0
    free = MujocoJoint(arm, PERIOD)
    for _ in range(200):
        stuck.step(stuck.check_torque(1.5))
        free.step(free.check_torque(1.5))
    # MuJoCo's dry friction is a soft constraint; config/lwr_arm.xml's solver parameters
    # make it hold like static friction
    assert abs(stuck.position) < 1e-5 * free.position
    sliding = MujocoJoint(arm, PERIOD, realism=Realism(coulomb_friction=2.0))
    for _ in range(200):
        sliding.step(sliding.check_torque(5.0))
    # above the friction it slides under the difference, 3 Nm
    assert sliding.position == pytest.approx(0.5 * 3.0 / arm.inertia * 0.2 ** 2, rel=1e-12)


def test_quantization_and_saturation(arm):
    resolution = 1e-4
    joint = MujocoJoint(arm, PERIOD, realism=Realism(encoder_resolution=resolution,
                                                     torque_saturation=2.0))
    exact = MujocoJoint(arm, PERIOD)
    for _ in range(60):
        joint.step(joint.check_torque(50.0))
        exact.step(exact.check_torque(2.0))
        counts = joint.measured_position() / resolution
        assert counts == pytest.approx(round(counts), abs=1e-9)
        assert abs(joint.measured_position() - joint.position) <= resolution / 2
    assert (joint.position, joint.velocity) == (exact.position, exact.velocity)
    assert abs(joint.position / resolution - round(joint.position / resolution)) > 1e-3


@pytest.mark.parametrize('limits, torque, words', [
    (SafetyLimits(torque_limit=10.0), 11.0, 'torque_limit'),
    (SafetyLimits(position_limit=1e-3), 15.0, 'position_limit'),
    (SafetyLimits(velocity_limit=0.1), 15.0, 'velocity_limit'),
])
def test_violations_brake_and_hold_and_reset_repeats_the_run(arm, limits, torque, words):
    joint = MujocoJoint(arm, PERIOD, initial_position=0.02, limits=limits)

    def run(ticks):
        """Step under ``torque`` until braked (at most ``ticks``); return the positions."""
        positions = []
        while len(positions) < ticks and not joint.braked:
            joint.step(joint.check_torque(torque))
            positions.append(joint.position)
        return positions

    first = run(50)
    assert joint.braked and words in joint.why
    held = joint.position
    assert [joint.check_torque(5.0) for _ in range(10)] == [0.0] * 10
    joint.step(0.0)
    assert (joint.position, joint.velocity, joint.data.qvel[0]) == (held, 0.0, 0.0)
    joint.reset()
    assert not joint.braked and (joint.position, joint.velocity) == (0.02, 0.0)
    assert run(len(first)) == first  # bit for bit


def test_joints_of_one_model_do_not_share_options(arm):
    one = MujocoJoint(arm, PERIOD, integrator='Euler', physics_steps=4,
                      gravity_compensation=False, realism=Realism(coulomb_friction=1.0))
    other = MujocoJoint(arm, PERIOD)
    assert other.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert other.model.opt.timestep == PERIOD and other.model.dof_frictionloss[0] == 0.0
    assert one.model.opt.timestep == PERIOD / 4


def test_held_positions_name_the_models_joints(arm):
    joint = MujocoJoint(arm, PERIOD)
    assert joint.joint_names == arm.joint_names and joint.active_joint == 'joint5'
    assert joint.held_position('joint6') == math.pi / 2
    with pytest.raises(ValueError, match="'elbow' is not a joint of lwr_arm.xml"):
        joint.held_position('elbow')


# -- the driver's parameters ---------------------------------------------------------------

DEFAULTS = {spec.name: spec.default for spec in PARAMETERS}


def test_build_joint_and_the_declared_plant(arm):
    p = {**DEFAULTS, 'plant_model': 'mujoco', 'active_joint': 'joint5', 'physics_steps': 2,
         'torque_saturation': 30.0, 'coulomb_friction': 0.5}
    joint = build_joint(p)
    assert isinstance(joint, MujocoJoint) and joint.physics_steps == 2
    assert joint.realism.torque_saturation == 30.0 and joint.model.dof_frictionloss[0] == 0.5
    declared = declared_plant(p, joint)
    assert declared == {'plant_model': 'mujoco', 'model_file': 'lwr_arm.xml',
                        'keyframe': 'braked', 'integrator': 'RK4', 'physics_steps': 2,
                        'gravity_compensation': True, 'active_joint': 'joint5',
                        'inertia': arm.inertia, 'damping': 0.0, 'stiffness': 0.0}
    assert plant_from_parameters(declared) == arm.plant
    first = build_joint({**DEFAULTS, 'plant_model': 'mujoco'})
    assert first.active_joint == 'joint1'  # '': the model's first joint


def test_every_integrator_steps(arm):
    for integrator in INTEGRATORS:
        joint = MujocoJoint(arm, PERIOD, integrator=integrator)
        joint.step(joint.check_torque(1.0))
        assert joint.position > 0.0


BALL = ('<mujoco><worldbody><body><joint name="a" type="ball"/><geom size="0.1"/>'
        '</body></worldbody></mujoco>')
SLIDE = ('<mujoco><worldbody><body><joint name="s" type="slide"/><geom size="0.1"/>'
         '<body><joint name="h"/><geom size="0.1"/></body></body></worldbody></mujoco>')
TWO = ('<mujoco><worldbody><body><joint name="a"/><joint name="b" axis="1 0 0"/>'
       '<geom size="0.1"/></body></worldbody></mujoco>')


@pytest.mark.parametrize('text, change, words', [
    (None, {'model_file': 'missing.xml'}, "model_file 'missing.xml' not found"),
    ('<mujoco><worldbody><bodyy/></worldbody></mujoco>', {}, 'unrecognized element'),
    ('not xml at all', {}, 'model_file'),
    (None, {'active_joint': 'elbow'}, "active_joint 'elbow' is not a joint of lwr_arm.xml"),
    (BALL, {}, "joint 'a' is a ball joint"),
    (SLIDE, {'active_joint': 's'}, "active_joint 's' is a slide joint"),
    (TWO, {'active_joint': 'a'}, "shares its body with joint 'b'"),
    (None, {'keyframe': 'home'}, "no keyframe 'home'"),
    (None, {'integrator': 'rk4'}, 'integrator must be one of Euler, RK4'),
    (None, {'physics_steps': 0}, 'physics_steps must lie in'),
    (None, {'model_file': 3}, 'model_file must be of type str'),
    (None, {'gravity_compensation': 1}, 'gravity_compensation must be of type bool'),
])
def test_bad_input_is_refused_with_one_line(tmp_path, text, change, words):
    p = {**DEFAULTS, 'plant_model': 'mujoco', 'active_joint': 'joint5'}
    if text is not None:
        path = tmp_path / 'bad.xml'
        path.write_text(text)
        p.update(model_file=str(path), active_joint='')
    p.update(change)
    for build in (build_joint, plant_from_parameters):
        with pytest.raises(ValueError, match=words) as error:
            build(p)
        assert '\n' not in str(error.value)


def test_a_slide_joint_is_braked_at_its_position(tmp_path):
    path = tmp_path / 'slide.xml'
    path.write_text(SLIDE.replace('</worldbody>', '</worldbody><keyframe><key name="braked" '
                                  'qpos="0.25 0"/></keyframe>'))
    arm = braked_model(path, 'h')
    assert arm.braked_positions == {'s': 0.25, 'h': 0.0} and arm.model.nv == 1
    data = mujoco.MjData(arm.model)
    mujoco.mj_forward(arm.model, data)
    assert data.xpos[1].tolist() == [0.0, 0.0, 0.25]  # along the slide's axis, z


def test_static_friction_is_refused(arm):
    with pytest.raises(ValueError, match='one dry friction level'):
        MujocoJoint(arm, PERIOD, realism=Realism(static_friction=1.0))


def test_several_joints_of_one_body_and_frames_fold_as_mujoco_moves_them(tmp_path):
    path = tmp_path / 'chain.xml'
    path.write_text(
        '<mujoco><worldbody><frame pos="0.1 0 0.2" euler="10 20 30">'
        '<body name="a" pos="0 0.3 0" euler="5 0 40"><joint name="h1" pos="0.1 0 0" '
        'axis="0 1 1"/><joint name="s1" type="slide" axis="1 0 0.5"/><joint name="h2" '
        'pos="0 0.2 0.1" axis="1 0 0" ref="0.3"/><geom size="0.1" mass="1"/>'
        '<body name="b" pos="0.4 0 0"><joint name="active"/><geom size="0.1" mass="1" '
        'pos="0.2 0 0"/></body></body></frame></worldbody>'
        '<keyframe><key name="braked" qpos="0.7 0.15 -0.4 0.2"/></keyframe></mujoco>')
    full = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(full)
    mujoco.mj_resetDataKeyframe(full, data, 0)
    mujoco.mj_forward(full, data)
    arm = braked_model(path, 'active')
    locked = mujoco.MjData(arm.model)
    locked.qpos[0] = 0.2
    mujoco.mj_forward(arm.model, locked)
    np.testing.assert_allclose(locked.xpos, data.xpos, rtol=0, atol=1e-14)
    np.testing.assert_allclose(locked.xmat, data.xmat, rtol=0, atol=1e-14)


@pytest.mark.slow
def test_the_adaptive_search_finds_the_theorys_optimum_at_every_delay(arm):
    # haptic-settle demo --config config/lwr_arm_mujoco.yaml --adaptive, in process
    runner = make_runner({**defaults(), 'mode': 'adaptive', 'added_delays_ticks': list(range(7)),
                          'park_stiffness': 300.0, 'park_damping': 15.0})
    loop = SimLoop(runner, joint=MujocoJoint(arm, PERIOD), plant=arm.plant)
    loop.run()
    assert not runner.stopped and len(loop.reports) == 7
    for added, report in enumerate(loop.reports):
        best = loop_optimum(delayed_loop(arm.plant, 2 + added, PERIOD))
        assert report['measured']['Cstar'] == best.discrete_cost, report
        assert report['plant']['inertia'] == pytest.approx(arm.inertia, rel=1e-9)
