"""Plant descriptions (rigid or flexible joint) and their exact sampled models.

Two plants, link-side quantities, SI units (rotational: kg m^2, Nm/rad, Nms/rad):

- :class:`RigidPlant`, the paper's eq. (1): ``I th'' + b th' + k th = tau``.
- :class:`FlexiblePlant`, a motor and a link coupled by an elastic joint, with an inner
  joint-torque loop running ``N = torque_rate * period`` times per control period::

      I_m th_m'' = u - k_j (th_m - th_l) - d_j (th_m' - th_l') - b_m th_m'
      I_l th_l'' =     k_j (th_m - th_l) + d_j (th_m' - th_l') - b_l th_l'
      u = tau_d + K_T (tau_d - tau_j) - D_T tau_j',   tau_j = k_j (th_m - th_l)

  ``u`` is held over each substep from the state at its start, the wall's command
  ``tau_d`` over its whole hold; the measured position is ``th_l``.  ``K_T = D_T = 0``
  is a joint without a torque loop; the inertia the wall sees at low frequency is
  ``I_l + I_m / (1 + K_T)``.

:func:`sampled_plant` gives the exact discrete model (matrix exponentials of the
substeps, no integrator) on which :mod:`.general` builds the theory of any such plant.
A joint-driver parameters YAML (``joint_driver: ros__parameters:``) is a plant file
(:func:`read_plant_file`); :data:`PLANT_PARAMETERS` lists the parameter names, defaults
and ranges a node declares, :func:`plant_from_parameters` builds the plant from them.
A third ``plant_model``, ``mujoco``, names an MJCF model whose joints but the driver's
``active_joint`` are braked; its theory plant is the rigid one of that joint,
``M_jj + armature`` (:mod:`.mujoco_model`).
"""

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
import math
from pathlib import Path

from haptic_settle.records.choices import PlantKind
from haptic_settle.records.parameters import ParameterSpec
import numpy as np
from numpy.typing import NDArray
import yaml

from .plant import zoh

__all__ = [
    'PACKAGE_CONFIG', 'PLANT_PARAMETERS', 'FlexiblePlant',
    'Plant', 'PlantFile', 'RigidPlant', 'SampledPlant', 'check_plant', 'config_dirs',
    'config_file', 'plant_from_parameters', 'plant_parameters', 'read_plant_file',
    'sampled_plant', 'substeps',
]

Array = NDArray[np.float64]

#: The package's config folder in the source tree.
PACKAGE_CONFIG = Path(__file__).resolve().parents[2] / 'config'
#: ``torque_rate * period`` may differ from an integer by this (relative) rounding.
_INTEGER_TOLERANCE = 1e-9


#: The plant parameters of the joint driver: name, default, meaning, range, unit, model.
_P = ParameterSpec
PLANT_PARAMETERS = (
    _P('plant_model', PlantKind.RIGID.value, 'rigid | flexible | mujoco', model='any'),
    _P('inertia', 0.19, 'joint inertia I', 1e-9, 1e6, unit='kg m^2', model='rigid'),
    _P('damping', 0.0, 'physical damping b', 0.0, 1e6, unit='Nms/rad', model='rigid'),
    _P('stiffness', 0.0, 'physical stiffness k', 0.0, 1e9, unit='Nm/rad', model='rigid'),
    _P('motor_inertia', 0.1, 'motor inertia I_m (link side)',
       1e-9, 1e6, unit='kg m^2', model='flexible'),
    _P('link_inertia', 0.19, 'link inertia I_l', 1e-9, 1e6, unit='kg m^2', model='flexible'),
    _P('joint_stiffness', 1e4, 'joint stiffness k_j', 1e-6, 1e9, unit='Nm/rad', model='flexible'),
    _P('joint_damping', 0.0, 'joint damping d_j', 0.0, 1e6, unit='Nms/rad', model='flexible'),
    _P('motor_damping', 0.0, 'motor damping b_m', 0.0, 1e6, unit='Nms/rad', model='flexible'),
    _P('link_damping', 0.0, 'link damping b_l', 0.0, 1e6, unit='Nms/rad', model='flexible'),
    _P('torque_gain', 0.0, 'torque loop gain K_T', 0.0, 1e3, unit='1', model='flexible'),
    _P('torque_damping', 0.0, 'torque loop damping D_T', 0.0, 1.0, unit='s', model='flexible'),
    _P('torque_rate', 3000.0, 'torque loop rate', 1.0, 1e7, unit='Hz', model='flexible'),
    _P('model_file', 'lwr_arm.xml', 'MJCF model (relative: in the config share)', model='mujoco'),
    _P('keyframe', 'braked', "keyframe of the braked configuration ('': the model's qpos0)",
       model='mujoco'),
    _P('integrator', 'RK4', 'Euler | RK4 | implicit | implicitfast | discrete', model='mujoco'),
    _P('physics_steps', 1, 'MuJoCo steps per period', 1, 10000, model='mujoco'),
    _P('gravity_compensation', True, 'cancel gravity on the active joint', model='mujoco'),
)
_SPECS = {spec.name: spec for spec in PLANT_PARAMETERS}


def _checked(name: str, value: object) -> float:
    """Return ``value`` as float after checking it against its :data:`PLANT_PARAMETERS` range."""
    spec = _SPECS[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    if value < spec.low or value > spec.high:
        raise ValueError(f'{name} must lie in [{spec.low:g}, {spec.high:g}] {spec.unit}, '
                         f'got {value!r}')
    return value


def _validate(plant: object) -> None:
    """Check every field of a plant dataclass against its range (in place: float values)."""
    for field in fields(plant):
        object.__setattr__(plant, field.name, _checked(field.name, getattr(plant, field.name)))


@dataclass(frozen=True)
class RigidPlant:
    """The paper's rigid joint, eq. (1): ``I th'' + b th' + k th = tau``.

    Raises ValueError (one line) on a value outside :data:`PLANT_PARAMETERS`.
    """

    inertia: float
    damping: float = 0.0
    stiffness: float = 0.0

    def __post_init__(self):
        _validate(self)

    @property
    def low_frequency_inertia(self) -> float:
        """Inertia seen by the wall at low frequency, kg m^2."""
        return self.inertia


@dataclass(frozen=True)
class FlexiblePlant:
    """Motor and link coupled by an elastic joint, with an inner torque loop (module doc).

    Raises ValueError (one line) on a value outside :data:`PLANT_PARAMETERS`.
    """

    motor_inertia: float
    link_inertia: float
    joint_stiffness: float
    joint_damping: float = 0.0
    motor_damping: float = 0.0
    link_damping: float = 0.0
    torque_gain: float = 0.0
    torque_damping: float = 0.0
    torque_rate: float = 3000.0

    def __post_init__(self):
        _validate(self)

    @property
    def low_frequency_inertia(self) -> float:
        """``I_l + I_m / (1 + K_T)``, kg m^2: the inertia the wall sees at low frequency."""
        return self.link_inertia + self.motor_inertia / (1.0 + self.torque_gain)


Plant = RigidPlant | FlexiblePlant


def config_dirs() -> list[Path]:
    """Return where a config or model file given without a folder is looked up.

    The source tree's config folder (:data:`PACKAGE_CONFIG`), then the installed package's
    ``share/haptic_settle/config`` when ament knows the package.
    """
    folders = [PACKAGE_CONFIG]
    try:
        from ament_index_python.packages import get_package_share_directory
        folders.append(Path(get_package_share_directory('haptic_settle')) / 'config')
    except (ImportError, LookupError, OSError, ValueError):
        pass  # not installed through ament (e.g. a plain pip install)
    return folders


def config_file(name: str | Path, what: str) -> Path:
    """Return the file ``name``: an absolute path as is, a relative one in :func:`config_dirs`.

    ``what`` names the file in the error (e.g. ``'model_file'``).

    Raises
    ------
    ValueError
        One line, if there is no such file.
    """
    path = Path(name)
    candidates = [path] if path.is_absolute() else [folder / path for folder in config_dirs()]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    where = ', '.join(str(c.parent) for c in candidates)
    raise ValueError(f'{what} {str(name)!r} not found (looked in {where})')


def substeps(plant: Plant, period: float) -> int:
    """Return ``N = torque_rate * period`` (1 for a rigid plant); ValueError if not integer."""
    if isinstance(period, bool) or not isinstance(period, (int, float)) or not (
            math.isfinite(period) and period > 0.0):
        raise ValueError(f'period must be a finite number > 0 s, got {period!r}')
    if isinstance(plant, RigidPlant):
        return 1
    product = plant.torque_rate * period
    count = round(product)
    if count < 1 or abs(product - count) > _INTEGER_TOLERANCE * max(1.0, product):
        raise ValueError(f'torque_rate * period must be an integer >= 1, got '
                         f'{plant.torque_rate:g} Hz * {period:g} s = {product:g}')
    return count


def check_plant(plant: Plant, period: float) -> str | None:
    """Return why the plant cannot be sampled at ``period`` (one line), or ``None``."""
    try:
        substeps(plant, period)
    except ValueError as error:
        return str(error)
    return None


def plant_from_parameters(parameters: Mapping[str, object]) -> Plant:
    """Build the plant from joint-driver parameters (names of :data:`PLANT_PARAMETERS`).

    ``plant_model`` (default ``rigid``) selects the model; its parameters that are
    missing take their defaults; parameters of the other model and any other driver
    parameters are ignored.  ``mujoco`` loads the model and returns the rigid plant of
    its ``active_joint`` (:attr:`.mujoco_model.BrakedModel.plant`).  Raises ValueError
    (one line) on a bad value.
    """
    model = parameters.get('plant_model', PlantKind.RIGID)
    if model not in PlantKind.values():
        raise ValueError(f'plant_model must be one of {", ".join(PlantKind)}, got {model!r}')
    if model == PlantKind.MUJOCO:
        from .mujoco_model import braked_model, mujoco_parameters  # imports MuJoCo: only here
        values = mujoco_parameters(parameters)
        return braked_model(values['model_file'], values['active_joint'],
                            values['keyframe']).plant
    kind = RigidPlant if model == PlantKind.RIGID else FlexiblePlant
    values = {field.name: parameters.get(field.name, _SPECS[field.name].default)
              for field in fields(kind)}
    return kind(**values)


def plant_parameters(plant: Plant) -> dict[str, object]:
    """Return the joint-driver parameters of ``plant`` (:func:`plant_from_parameters` inverted)."""
    return {'plant_model': (PlantKind.RIGID if isinstance(plant, RigidPlant)
                            else PlantKind.FLEXIBLE).value,
            **asdict(plant)}


@dataclass(frozen=True)
class PlantFile:
    """What a plant file (a joint-driver parameters YAML) says about the plant."""

    plant: Plant
    period: float
    """Sampling period ``T``, s (``period``, default 0.001)."""
    intrinsic_delay_ticks: int
    """The driver's own loop delay, periods (``intrinsic_delay_ticks``, default 0)."""
    plant_model: str = PlantKind.RIGID.value
    """The file's ``plant_model`` (``mujoco``: :attr:`plant` is its joint's rigid plant)."""


def _driver_sections(document: object) -> list[Mapping]:
    """Return the ``ros__parameters`` that apply to the node ``joint_driver``, wildcards first.

    Keys may be ``joint_driver``, ``/**``, ``/**/joint_driver``, ``/ns/joint_driver`` or a
    namespace mapping containing one of these (ROS 2 parameter-file rules).
    """
    found = []

    def visit(mapping: Mapping, depth: int) -> None:
        for key, value in mapping.items():
            if not isinstance(value, Mapping):
                continue
            name = str(key).rstrip('/').rsplit('/', 1)[-1]
            parameters = value.get('ros__parameters')
            if isinstance(parameters, Mapping) and name in ('joint_driver', '**', '*'):
                found.append((name != 'joint_driver', parameters))
            elif depth < 4:
                visit(value, depth + 1)

    if isinstance(document, Mapping):
        visit(document, 0)
    return [parameters for _, parameters in sorted(found, key=lambda item: not item[0])]


def read_plant_file(path: str | Path) -> PlantFile:
    """Read the plant from a joint-driver parameters YAML (``joint_driver: ros__parameters:``).

    Wildcard sections (``/**``) apply first, the driver's own section overrides them.
    Raises ValueError (one line, naming the file) if it is unreadable, has no driver
    section or holds a bad value.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ValueError(f'cannot read plant file {path}: {reason}') from None
    sections = _driver_sections(document)
    if not sections:
        raise ValueError(f'plant file {path}: no joint_driver ros__parameters section')
    parameters: dict = {}
    for section in sections:
        parameters.update(section)
    try:
        plant = plant_from_parameters(parameters)
        period = parameters.get('period', 0.001)
        substeps(plant, period)
        ticks = parameters.get('intrinsic_delay_ticks', 0)
        if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 0:
            raise ValueError(f'intrinsic_delay_ticks must be an integer >= 0, got {ticks!r}')
    except ValueError as error:
        raise ValueError(f'plant file {path}: {error}') from None
    return PlantFile(plant, float(period), ticks,
                     parameters.get('plant_model', PlantKind.RIGID.value))


@dataclass(frozen=True)
class SampledPlant:
    """Exact discrete model of a plant under a command held per substep (no integrator).

    The state is ``x = [th, ...]`` with the measured position first (rigid:
    ``[th, th']``; flexible: ``[th_l, th_m - th_l, th_l', th_m' - th_l']``); one substep
    of length ``period / substeps`` maps ``x`` to ``phi_step @ x + gamma_step * tau_d``
    (the inner torque loop included).  ``phi``, ``gamma`` are the whole period.
    """

    plant: Plant
    period: float
    substeps: int
    phi_step: Array
    gamma_step: Array
    phi: Array
    gamma: Array

    def hold(self, count: int) -> tuple[Array, Array]:
        """Return ``(Phi, Gamma)`` over ``count`` substeps (``0 <= count <= substeps``)."""
        phi, gamma = np.eye(self.phi.shape[0]), np.zeros(self.phi.shape[0])
        for _ in range(count):
            phi, gamma = self.phi_step @ phi, self.phi_step @ gamma + self.gamma_step
        return phi, gamma

    def hold_fraction(self, fraction: float) -> tuple[Array, Array]:
        """Return ``(Phi, Gamma)`` of a hold over the first ``fraction`` of a period (0..1).

        Rigid: exact ZOH over ``fraction * period``.  Flexible: the inner loop reads
        ``tau_d`` at its substep starts, so a command that changes within a period acts
        from the next substep on: the hold is ``ceil(fraction * N)`` substeps.
        """
        if isinstance(self.plant, RigidPlant):
            return _rigid_zoh(self.plant, fraction * self.period)
        return self.hold(self.early_substeps(fraction))

    def hold_after(self, fraction: float) -> tuple[Array, Array]:
        """Return ``(Phi, Gamma)`` of the rest of the period after :meth:`hold_fraction`."""
        if isinstance(self.plant, RigidPlant):
            return _rigid_zoh(self.plant, (1.0 - fraction) * self.period)
        return self.hold(self.substeps - self.early_substeps(fraction))

    def early_substeps(self, fraction: float) -> int:
        """Substeps of a period before a command switching at ``fraction`` takes effect."""
        return min(self.substeps, math.ceil(fraction * self.substeps - _INTEGER_TOLERANCE))


def _rigid_zoh(plant: RigidPlant, dt: float) -> tuple[Array, Array]:
    """ZOH of the rigid plant over ``dt``; the integrator column exact when ``k = 0``."""
    phi, gamma = zoh(mass=plant.inertia, damping=plant.damping, stiffness=plant.stiffness,
                     dt=dt)
    if plant.stiffness == 0.0:
        phi[:, 0] = (1.0, 0.0)
    return phi, gamma


def flexible_matrices(plant: FlexiblePlant) -> tuple[Array, Array, Array]:
    """Return ``(A, B, F)``: ``x' = A x + B u`` and ``u = (1 + K_T) tau_d - F x``.

    State ``x = [th_l, delta, th_l', delta']`` with ``delta = th_m - th_l``.
    """
    i_m, i_l = plant.motor_inertia, plant.link_inertia
    k, d = plant.joint_stiffness, plant.joint_damping
    b_m, b_l = plant.motor_damping, plant.link_damping
    link = np.array([0.0, k, -b_l, d]) / i_l  # th_l''
    motor = np.array([0.0, -k, -b_m, -d - b_m]) / i_m  # th_m'' without u
    a = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], link, motor - link])
    b = np.array([0.0, 0.0, 0.0, 1.0 / i_m])
    f = np.array([0.0, plant.torque_gain * k, 0.0, plant.torque_damping * k])
    return a, b, f


def sampled_plant(plant: Plant, period: float) -> SampledPlant:
    """Exact discrete model of ``plant`` at ``period`` (s), inner loop included.

    Raises ValueError if ``torque_rate * period`` is not an integer.
    """
    from scipy.linalg import expm  # here: see theory/stability.py, _crossings

    count = substeps(plant, period)
    if isinstance(plant, RigidPlant):
        phi, gamma = _rigid_zoh(plant, period)
        return SampledPlant(plant, float(period), 1, phi, gamma, phi, gamma)
    a, b, f = flexible_matrices(plant)
    augmented = np.zeros((5, 5))
    augmented[:4, :4], augmented[:4, 4] = a, b
    exponential = expm(augmented * (period / count))
    ad, bd = exponential[:4, :4], exponential[:4, 4]
    ad[:, 0] = (1.0, 0.0, 0.0, 0.0)  # nothing depends on th_l: an exact integrator
    step = SampledPlant(plant, float(period), count, ad - np.outer(bd, f),
                        bd * (1.0 + plant.torque_gain), ad, bd)
    phi, gamma = step.hold(count)
    return SampledPlant(plant, float(period), count, step.phi_step, step.gamma_step, phi, gamma)
