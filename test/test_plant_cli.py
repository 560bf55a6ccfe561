"""The plant-file sub-commands of ``haptic-settle`` (stability, cost, design --plant)."""

import json
from pathlib import Path
import subprocess
import sys

from example_plants import FLEXIBLE
from haptic_settle.theory.general import (
    delayed_loop,
    discrete_cost,
    loop_poles,
    loop_stability_region,
)
from haptic_settle.theory.plants import FlexiblePlant, read_plant_file, RigidPlant
import mujoco
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

SCRIPT = Path(sys.executable).with_name('haptic-settle')
ARM = Path(__file__).resolve().parents[1] / 'config' / 'lwr_arm.xml'


def run(*args, timeout=120):
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


def run_json(*args):
    result = run(*args, '--json')
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.fixture
def plant_file(tmp_path):
    path = tmp_path / 'flexible.yaml'
    lines = [f'    {name}: {value!r}' for name, value in FLEXIBLE.items()]
    path.write_text('joint_driver:\n  ros__parameters:\n    plant_model: flexible\n'
                    '    period: 0.001\n' + '\n'.join(lines) + '\n')
    return path


def test_stability_of_a_plant_file(plant_file):
    payload = run_json('stability', '--plant', str(plant_file), '--delay-samples', '2')
    region = loop_stability_region(delayed_loop(FlexiblePlant(**FLEXIBLE), 2, 1e-3))
    assert payload['plant_model'] == 'flexible'
    assert payload['K_max'] == pytest.approx(region.K_max, rel=1e-12)
    assert payload['B_max'] == pytest.approx(region.B_max, rel=1e-12)
    boundary = np.array(payload['boundary'])
    loop = delayed_loop(FlexiblePlant(**FLEXIBLE), 2, 1e-3)
    radius = np.abs(loop_poles(loop, boundary[:, 0], boundary[:, 1])).max(axis=-1)
    np.testing.assert_allclose(radius, 1.0, atol=1e-7)


def test_rigid_plant_file_gives_todays_k_max():
    payload = run_json('stability', '--plant', 'config/mock.yaml', '--delay-samples', '2')
    assert payload['K_max'] == pytest.approx(11861.8, abs=0.05)
    assert payload['plant'] == {'inertia': 0.19, 'damping': 0.0, 'stiffness': 0.0}
    assert run('stability', '--delay', '2').returncode == 0  # the rigid command unchanged


def test_cost_of_a_gain_pair(plant_file):
    loop = delayed_loop(FlexiblePlant(**FLEXIBLE), 2, 1e-3)
    payload = run_json('cost', '--plant', str(plant_file), '--delay-samples', '2',
                       '--K', '1500', '--B', '15')
    assert payload['stable'] is True
    assert payload['Cstar'] == discrete_cost(loop, 1500.0, 15.0)
    payload = run_json('cost', '--plant', str(plant_file), '--delay-samples', '2',
                       '--K', '9000', '--B', '15')
    assert payload['stable'] is False and payload['Cstar'] is None


def test_design_of_a_plant_file(plant_file):
    payload = run_json('design', '--plant', str(plant_file), '--delay-samples', '2')
    assert {'K_opt', 'B_opt', 'discrete_settling_samples', 'K_max', 'B_max'} <= payload.keys()
    loop = delayed_loop(FlexiblePlant(**FLEXIBLE), 2, 1e-3)
    assert discrete_cost(loop, payload['K_opt'], payload['B_opt']) \
        == payload['discrete_settling_samples']
    rigid = delayed_loop(RigidPlant(0.19), 2, 1e-3)
    assert payload['K_max'] < loop_stability_region(rigid).K_max


def test_plant_from_mujoco_is_the_joints_rigid_plant_file(tmp_path):
    model = mujoco.MjModel.from_xml_path(str(ARM))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key('braked').id)
    mujoco.mj_forward(model, data)
    matrix = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, matrix)
    result = run('plant', '--from-mujoco', 'lwr_arm.xml', '--joint', 'joint5')
    assert result.returncode == 0, result.stderr
    path = tmp_path / 'joint5.yaml'
    path.write_text(result.stdout)
    found = read_plant_file(path)
    assert found.plant == RigidPlant(matrix[4, 4], 0.0, 0.0) and found.period == 0.001
    parameters = yaml.safe_load(result.stdout)['/**/joint_driver']['ros__parameters']
    assert parameters['coulomb_friction'] == 0.0 and parameters['joint_name'] == 'joint5'
    payload = run_json('plant', '--from-mujoco', str(ARM), '--joint', 'joint2', '--keyframe',
                       '', '--period', '0.002')
    mujoco.mj_resetData(model, data)                 # qpos0: the arm straight up
    mujoco.mj_forward(model, data)
    mujoco.mj_fullM(model, data, matrix)
    assert payload['inertia'] == matrix[1, 1] and payload['period'] == 0.002
    assert payload['active_joint'] == 'joint2' and payload['model_file'] == str(ARM)


def test_theory_of_a_mujoco_plant_file_is_that_of_its_rigid_plant():
    payload = run_json('stability', '--plant', 'config/lwr_arm_mujoco.yaml',
                       '--delay-samples', '2')
    inertia = payload['plant']['inertia']
    assert payload['plant_model'] == 'mujoco' and inertia == pytest.approx(0.1916, abs=1e-4)
    region = loop_stability_region(delayed_loop(RigidPlant(inertia), 2, 1e-3))
    assert payload['K_max'] == pytest.approx(region.K_max, rel=1e-12)


@pytest.mark.parametrize('args, words', [
    (('plant', '--from-mujoco', 'lwr_arm.xml', '--joint', 'elbow'),
     "active_joint 'elbow' is not a joint of lwr_arm.xml"),
    (('plant', '--from-mujoco', 'nowhere.xml', '--joint', 'joint5'),
     "model_file 'nowhere.xml' not found"),
    (('plant', '--from-mujoco', 'lwr_arm.xml', '--joint', 'joint5', '--keyframe', 'home'),
     "no keyframe 'home'"),
    (('plant', '--from-mujoco', 'lwr_arm.xml', '--joint', 'joint5', '--period', '0'),
     '--period must be > 0'),
    (('stability',), 'give --delay D'),
    (('stability', '--plant', 'nowhere.yaml', '--delay-samples', '2'), 'cannot read plant'),
    (('stability', '--plant', 'config/mock.yaml'), 'give --delay-samples'),
    (('cost', '--plant', 'config/mock.yaml', '--delay-samples', '-1', '--K', '1', '--B', '1'),
     '--delay-samples must be >= 0'),
    (('design', '--plant', 'config/mock.yaml', '--delay-samples', '2', '--mass', '1'),
     'not both'),
])
def test_bad_input_is_one_line(args, words):
    result = run(*args)
    assert result.returncode == 2
    assert words in result.stderr and len(result.stderr.strip().splitlines()) == 1
