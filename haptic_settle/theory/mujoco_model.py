"""A MuJoCo model with one joint moving and the others braked, and its theory plant.

The paper's experiment moves joint 5 of the LWR with every other joint braked (Hulin,
Sect. VI).  Held still, the other joints of a serial chain leave the active joint ``j`` a
rigid inertia (eq. (1)): ``M_jj(q)`` does not depend on ``q_j`` itself, so it stays
constant while ``q_j`` moves, and no Coriolis or centrifugal torque acts on ``j``
(``c_j = 1/2 dM_jj/dq_j q_j'^2 = 0``); gravity the plant compensates
(:mod:`haptic_settle.loop.mujoco_joint`).  The theory's plant of the model is then
``RigidPlant(M_jj + armature, damping, stiffness)`` of the active joint, ``M_jj`` from
``mj_fullM`` of the whole model in the braked configuration (MuJoCo adds the armature on
the diagonal).

:func:`braked_model` loads an MJCF file and builds the model the plant steps.  The braked
joints are not degrees of freedom in it at all: the displacement of each at the braked
configuration is folded into its body's frame (``pos``, ``quat``, with MuJoCo's own
quaternion functions, in the order MuJoCo applies a body's joints) and the joint is
deleted (``MjSpec``).  They are held exactly (no constraint to violate, no stiffness, no
drift), and the step of a one-degree-of-freedom model is fast.  Resetting the
positions of the other joints of the full model after each step would not do: the
full model accelerates all of them together, the active joint with ``1 / (M^-1)_jj``
instead of ``M_jj`` (docs/mujoco.md).

The braked configuration is the model's keyframe ``keyframe`` (``''``: the model's
``qpos0``); actuators, sensors and keyframes of the file are dropped from the stepped
model (the plant drives the joint with a generalized force).  Only hinge and slide joints
can be braked; the active joint must be a hinge.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from haptic_settle.records.choices import PlantKind
import mujoco
import numpy as np

from .plants import config_file, PLANT_PARAMETERS, RigidPlant

__all__ = ['BrakedModel', 'INTEGRATORS', 'braked_model', 'model_path', 'mujoco_parameters']

#: MJCF names of MuJoCo's integrators (``<option integrator=...>``).
INTEGRATORS = ('Euler', 'RK4', 'implicit', 'implicitfast', 'discrete')
_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_TYPE_NAMES = {int(mujoco.mjtJoint.mjJNT_FREE): 'free', int(mujoco.mjtJoint.mjJNT_BALL): 'ball',
               _SLIDE: 'slide', _HINGE: 'hinge'}
_DEFAULTS = {spec.name: spec.default for spec in PLANT_PARAMETERS}


def model_path(model_file: str | Path) -> Path:
    """Return the MJCF file ``model_file`` names: absolute as is, relative in the config share.

    Raises
    ------
    ValueError
        One line, if there is no such file.
    """
    return config_file(model_file, 'model_file')


def mujoco_parameters(parameters: Mapping[str, object]) -> dict[str, object]:
    """Return the checked ``mujoco`` plant parameters of joint-driver ``parameters``.

    The names of :data:`~.plants.PLANT_PARAMETERS` with model ``mujoco`` (a missing one
    takes its default) and the driver's ``active_joint`` (default ``''``).

    Raises
    ------
    ValueError
        One line, on a value of the wrong type or out of range.
    """
    names = [spec.name for spec in PLANT_PARAMETERS if spec.model == PlantKind.MUJOCO]
    values = {name: parameters.get(name, _DEFAULTS[name]) for name in names}
    values['active_joint'] = parameters.get('active_joint', '')
    for name, value in values.items():
        kind = type(_DEFAULTS.get(name, ''))
        if type(value) is not kind:
            raise ValueError(f'{name} must be of type {kind.__name__}, got {value!r}')
    if values['integrator'] not in INTEGRATORS:
        raise ValueError(f'integrator must be one of {", ".join(INTEGRATORS)}, '
                         f'got {values["integrator"]!r}')
    spec = next(s for s in PLANT_PARAMETERS if s.name == 'physics_steps')
    if not spec.low <= values['physics_steps'] <= spec.high:
        raise ValueError(f'physics_steps must lie in [{spec.low}, {spec.high}], '
                         f'got {values["physics_steps"]}')
    return values


def _one_line(error: Exception) -> str:
    """Return MuJoCo's (multi-line) error message as one line."""
    return ' '.join(str(error).split()) or type(error).__name__


@dataclass(frozen=True)
class BrakedModel:
    """An MJCF model with its active joint free and every other joint braked.

    ``model`` is the stepped model (the active joint its only degree of freedom, at
    ``qpos[0]``, ``qvel[0]``); the other fields describe the active joint in the braked
    configuration of the full model.
    """

    path: Path
    """The MJCF file."""
    active_joint: str
    """The joint that moves."""
    joint_names: tuple[str, ...]
    """Every joint of the model, in its order."""
    braked_positions: dict[str, float]
    """Position of every joint in the braked configuration (rad; m for a slide joint)."""
    inertia: float
    """``M_jj + armature`` of the active joint (``mj_fullM``), kg m^2."""
    damping: float
    """The active joint's ``damping``, Nms/rad."""
    stiffness: float
    """The active joint's ``stiffness``, Nm/rad."""
    frictionloss: float
    """The active joint's ``frictionloss`` (dry friction), Nm."""
    model: mujoco.MjModel = field(repr=False)
    """The stepped model: the braked joints folded into their bodies."""

    @property
    def plant(self) -> RigidPlant:
        """Return the theory's plant of the active joint (module docstring)."""
        return RigidPlant(self.inertia, self.damping, self.stiffness)


def _joints(model: mujoco.MjModel, path: Path, active_joint: str) -> tuple[list[str], int]:
    """Return the joint names and the active joint's index; check names and types."""
    names = [model.joint(j).name for j in range(model.njnt)]
    if not names:
        raise ValueError(f'model_file {path}: the model has no joints')
    for j, name in enumerate(names):
        kind = int(model.jnt_type[j])
        if not name:
            raise ValueError(f'model_file {path}: joint {j} has no name (joint_states '
                             'carries the joints by name)')
        if kind not in (_HINGE, _SLIDE):
            raise ValueError(f'model_file {path}: joint {name!r} is a {_TYPE_NAMES[kind]} '
                             'joint; only hinge and slide joints can be braked')
    active_joint = active_joint or names[0]
    if active_joint not in names:
        raise ValueError(f'active_joint {active_joint!r} is not a joint of {path.name} '
                         f'(its joints: {", ".join(names)})')
    index = names.index(active_joint)
    if model.jnt_type[index] != _HINGE:
        raise ValueError(f'active_joint {active_joint!r} is a slide joint; the active joint '
                         'must be a hinge')
    body = model.jnt_bodyid[index]
    shared = [n for j, n in enumerate(names) if j != index and model.jnt_bodyid[j] == body]
    if shared:
        raise ValueError(f'active_joint {active_joint!r} shares its body with joint '
                         f'{shared[0]!r}; unsupported')
    return names, index


def _configuration(model: mujoco.MjModel, path: Path, keyframe: str) -> np.ndarray:
    """Return ``qpos`` of the braked configuration: the keyframe's, or ``qpos0``."""
    if not keyframe:
        return model.qpos0.copy()
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
    if key < 0:
        raise ValueError(f"model_file {path}: no keyframe {keyframe!r} (keyframe '' is "
                         "the model's qpos0)")
    return model.key_qpos[key].copy()


def _fold(spec: mujoco.MjSpec, model: mujoco.MjModel, joint: int, qpos: np.ndarray) -> None:
    """Fold joint ``joint`` at its braked position into its body's frame; delete it.

    MuJoCo moves a body by its joints in order, each in the frame the previous ones left:
    a hinge turns it by ``q - qpos0`` about ``jnt_axis`` through ``jnt_pos``, a slide
    shifts it by ``(q - qpos0) jnt_axis``.  The body's own ``pos``, ``quat`` (relative to
    its parent or its frame) take the same product on the right.
    """
    adr = model.jnt_qposadr[joint]
    turn = float(qpos[adr] - model.qpos0[adr])
    axis, anchor = model.jnt_axis[joint], model.jnt_pos[joint]
    element = spec.joint(model.joint(joint).name)
    body = element.parent
    quat = np.array(body.quat if body.alt.type == mujoco.mjtOrientation.mjORIENTATION_QUAT
                    else spec.resolve_orientation(spec.compiler.degree,
                                                  spec.compiler.eulerseq, body.alt))
    mujoco.mju_normalize4(quat)
    shift = np.zeros(3)
    rotation = np.array([1.0, 0.0, 0.0, 0.0])
    if model.jnt_type[joint] == _HINGE:
        mujoco.mju_axisAngle2Quat(rotation, axis, turn)
        moved = np.zeros(3)
        mujoco.mju_rotVecQuat(moved, anchor, rotation)
        local = anchor - moved                    # the anchor stays where it is
    else:
        local = turn * axis
    mujoco.mju_rotVecQuat(shift, local, quat)
    folded = np.zeros(4)
    mujoco.mju_mulQuat(folded, quat, rotation)
    body.pos = np.asarray(body.pos) + shift
    body.quat = folded
    body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
    spec.delete(element)


def braked_model(model_file: str | Path, active_joint: str = '', keyframe: str = 'braked'
                 ) -> BrakedModel:
    """Load ``model_file`` and brake every joint but ``active_joint`` (module docstring).

    Parameters
    ----------
    model_file : str or Path
        MJCF file; a relative path is looked up in the config share (:func:`model_path`).
    active_joint : str
        The joint that moves (``''``: the model's first joint); a hinge.
    keyframe : str
        The keyframe of the braked configuration (``''``: the model's ``qpos0``).

    Raises
    ------
    ValueError
        One line: no such file, an MJCF MuJoCo refuses, no such joint or keyframe, a
        joint that cannot be braked or moved.

    Examples
    --------
    >>> arm = braked_model('lwr_arm.xml', 'joint5')
    >>> round(arm.inertia, 4), arm.model.nv
    (0.1916, 1)
    """
    path = model_path(model_file)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        full = spec.compile()
    except ValueError as error:
        raise ValueError(f'model_file {path}: {_one_line(error)}') from None
    names, active = _joints(full, path, active_joint)
    qpos = _configuration(full, path, keyframe)
    data = mujoco.MjData(full)
    data.qpos[:] = qpos
    mujoco.mj_forward(full, data)
    mass_matrix = np.zeros((full.nv, full.nv))
    mujoco.mj_fullM(full, data, mass_matrix)
    dof = full.jnt_dofadr[active]
    for element in (*spec.keys, *spec.actuators, *spec.sensors):
        spec.delete(element)
    for joint in range(full.njnt):
        if joint != active:
            _fold(spec, full, joint, qpos)
    try:
        model = spec.compile()
    except ValueError as error:
        raise ValueError(f'model_file {path}: cannot brake the joints but '
                         f'{names[active]!r}: {_one_line(error)}') from None
    return BrakedModel(
        path=path, active_joint=names[active], joint_names=tuple(names),
        braked_positions={n: float(qpos[full.jnt_qposadr[j]]) for j, n in enumerate(names)},
        inertia=float(mass_matrix[dof, dof]), damping=float(full.dof_damping[dof]),
        stiffness=float(full.jnt_stiffness[active]),
        frictionloss=float(full.dof_frictionloss[dof]), model=model)
