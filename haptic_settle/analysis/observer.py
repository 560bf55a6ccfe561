"""The energy observer on every trial of a bag: its plant, its fields, the trials drawn.

:mod:`.energy` computes the observer of one trial exactly under the zero-order hold.
Here it meets the analysis (docs/passivity.md, The energy observer in the analysis):

- every trial with a response gets the wall's terms, ``wall_energy_min`` and
  ``wall_energy_end`` (J), and the theory's ``b_min`` of its pair at its measured delay
  (:func:`haptic_settle.theory.passivity.b_min`, Nms/rad);
- where the damping of a rigid plant (eq. (1)) is known, also the device's dissipation,
  the coupled port and ``energy_generated``, with ``passive`` (the theory's verdict,
  ``b >= b_min``).  The plant is the one the driver declares (``configured``: ``rigid``,
  or ``mujoco``'s rigid plant of its joint), else the momentum-balance estimate
  (``estimated``, :mod:`.models`), the model and source named in ``energy_model`` and
  ``energy_source``.  A flexible plant has its dampers inside the joint, which the link
  position does not show: only the wall's terms;
- the joint rests before the step only to the experiment's ``rest_tolerance`` (a
  fraction of the step ``tau0 / K``: the spread of the positions and ``|v| T``), so the
  wall starts with a residual torque up to ``rest_tolerance |tau0| (1 + B / (K T))``
  (:func:`rest_torque`), which the observer's ``energy_tolerance`` allows for;
- a trial without the applied torque (``joint_states.effort`` NaN: lockstep with
  ``intrinsic_delay_ticks`` 0, docs/CONTRACT.md, Stamps) or with a missing sample gets
  null fields and ``energy_why``, never an error.

:class:`EnergyRecorder` keeps the fields of every trial and, for the figure, the samples
of two trials only: the passive pair whose wall gave out the most energy, and the active
pair whose coupled port generated the most (memory does not grow with the bag).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from haptic_settle.analysis.energy import device_dissipation, trial_energy, wall_energy
from haptic_settle.analysis.models import PlantModel
from haptic_settle.analysis.trials import TrialData
from haptic_settle.theory.passivity import b_min
from haptic_settle.theory.plants import RigidPlant
import numpy as np
from numpy.typing import NDArray

__all__ = ['EnergyRecorder', 'FIELDS', 'ObserverPlant', 'observer_plant', 'observer_series',
           'rest_torque', 'trial_observer']

#: The observer's keys in a trial record of ``results.json`` (docs/CONTRACT.md).
FIELDS = ('wall_energy_min', 'wall_energy_end', 'device_dissipation_end', 'coupled_energy_min',
          'coupled_energy_end', 'energy_generated', 'energy_tolerance', 'energy_model',
          'energy_source', 'energy_why', 'b_min', 'passive')
#: Why a flexible plant gets the wall's terms only.
FLEXIBLE_WHY = ('the plant is flexible: its dampers act inside the joint, which the link '
                'position does not show (the device terms need a rigid plant, eq. (1))')


@dataclass(frozen=True)
class ObserverPlant:
    """The rigid plant of the device terms (eq. (1), SI units) and which model it is."""

    model: str
    """``rigid`` or ``mujoco`` (:mod:`.models`)."""
    source: str
    """``configured`` or ``estimated``."""
    inertia: float
    damping: float
    stiffness: float = 0.0


def observer_plant(model: PlantModel | None) -> tuple[ObserverPlant | None, str]:
    """Return the observer's plant of a model, or None and why (a flexible one).

    Parameters
    ----------
    model : PlantModel or None
        A configured or estimated model (:mod:`.models`).

    Returns
    -------
    plant : ObserverPlant or None
    why : str
        Empty with a plant; else why there is none (empty for no model at all).
    """
    if model is None:
        return None, ''
    if not isinstance(model.plant, RigidPlant):
        return None, FLEXIBLE_WHY
    plant = model.plant
    return ObserverPlant(model.model, model.source, plant.inertia, plant.damping,
                         plant.stiffness), ''


def _pair_b_min(data: TrialData, delay_ticks: int | None) -> float | None:
    """Return ``b_min`` of the trial's pair at its delay (Nms/rad); None if not computable."""
    stiffness, damping = data.event.get('K'), data.event.get('B', 0.0)
    if delay_ticks is None or not isinstance(stiffness, (int, float)) \
            or not isinstance(damping, (int, float)):
        return None
    try:
        return b_min(period=data.period, delay_samples=delay_ticks, stiffness=float(stiffness),
                     damping=float(damping))
    except ValueError:
        return None


def rest_torque(event: dict, rest_tolerance: object) -> float:
    """Return the largest wall torque the rest before a trial's step leaves (Nm).

    At rest the spread of the positions and ``|v| T`` are below ``rest_tolerance``
    times the step ``tau0 / K`` (docs/CONTRACT.md, Parameters), so the wall's
    ``K`` and ``B`` terms are below ``rest_tolerance |tau0|`` and ``rest_tolerance |tau0|
    B / (K T)``.  0 without a tolerance (an exact rest, e.g. a synthetic bag).
    """
    tau0, stiffness = event.get('tau0'), event.get('K')
    damping, period = event.get('B', 0.0), event.get('period')
    numbers = (rest_tolerance, tau0, stiffness, damping, period)
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in numbers) \
            or not stiffness > 0.0 or not period > 0.0:
        return 0.0
    return float(rest_tolerance * abs(tau0) * (1.0 + abs(damping) / (stiffness * period)))


def _missing_why(data: TrialData) -> str:
    """Say why the observer cannot run on the trial's samples ('' if it can)."""
    effort = data.effort[data.onset:-1]
    if effort.size and np.all(np.isnan(effort)):
        return ('joint_states carry no applied torque (effort NaN: lockstep with '
                'intrinsic_delay_ticks 0, docs/CONTRACT.md, Stamps)')
    missing = (np.count_nonzero(~np.isfinite(data.position[data.onset:]))
               + np.count_nonzero(~np.isfinite(effort)))
    if missing:
        return (f'{missing} positions or applied torques of the response are missing (the '
                'observer needs every sample from the onset on)')
    if data.position.size - data.onset < 2:
        return 'the response has fewer than two samples'
    return ''


def trial_observer(data: TrialData, delay_ticks: int | None, plant: ObserverPlant | None,
                   why: str = '', rest_tolerance: float | None = None) -> dict:
    """Return the observer's fields of one trial (:data:`FIELDS`), null where not known.

    Parameters
    ----------
    data : TrialData
        The trial's samples; ``effort`` is the applied torque.
    delay_ticks : int or None
        Its measured total delay ``d`` (for ``b_min``).
    plant : ObserverPlant or None
        The plant of the device terms; None: the wall's terms only.
    why : str
        Why there is no plant (goes to ``energy_why``).
    rest_tolerance : float, optional
        The experiment's ``rest_tolerance`` (the bag's config; None: an exact rest).

    Returns
    -------
    dict
        JSON-ready (None for null); never raises for missing data.
    """
    fields = dict.fromkeys(FIELDS)
    fields['b_min'] = _pair_b_min(data, delay_ticks)
    problem = _missing_why(data)
    if problem:
        fields['energy_why'] = problem
        return fields
    tau0 = float(data.event['tau0'])
    residual = rest_torque(data.event, rest_tolerance)
    if plant is None:
        energy = trial_energy(data.position, data.effort, tau0, onset=data.onset,
                              rest_torque=residual)
        fields['energy_why'] = why or None
    else:
        energy = trial_energy(data.position, data.effort, tau0, onset=data.onset,
                              period=data.period, inertia=plant.inertia,
                              damping=plant.damping, stiffness=plant.stiffness,
                              rest_torque=residual)
        fields['energy_model'], fields['energy_source'] = plant.model, plant.source
        if fields['b_min'] is not None:
            fields['passive'] = bool(plant.damping >= fields['b_min'])
    values = energy.to_dict()
    values.pop('samples')
    fields.update(values)
    return fields


def observer_series(data: TrialData, plant: ObserverPlant | None
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                               NDArray[np.float64] | None]:
    """Return the time from the onset (s), ``E(n)`` and ``D(n)`` (J; None without a plant)."""
    tau0 = float(data.event['tau0'])
    wall = wall_energy(data.position, data.effort, tau0, onset=data.onset)
    time = np.arange(wall.size) * data.period
    if plant is None:
        return time, wall, None
    dissipated = device_dissipation(data.position, data.effort, period=data.period,
                                    inertia=plant.inertia, damping=plant.damping,
                                    stiffness=plant.stiffness, onset=data.onset)
    return time, wall, dissipated


def _passive_score(fields: dict) -> tuple | None:
    """Rank a passive pair for the figure: the wall that gave out the most (None: not one)."""
    if fields['passive'] is not True:
        return None
    return (fields['wall_energy_min'],)


def _active_score(fields: dict) -> tuple | None:
    """Rank an active pair: generated energy first, then the lowest port, then the wall."""
    if fields['passive'] is not False:
        return None
    return (not fields['energy_generated'], fields['coupled_energy_min'],
            fields['wall_energy_min'])


@dataclass
class EnergyRecorder:
    """The observer of every trial of a stream, and two trials' samples for the figure.

    ``observed`` maps each trial to its fields (:func:`trial_observer`); ``shown`` holds
    ``'passive'`` and ``'active'``: ``(TrialData, plant, fields)`` of the pairs drawn.
    """

    observed: dict[int, dict] = field(default_factory=dict)
    shown: dict[str, tuple] = field(default_factory=dict)

    def add(self, data: TrialData, delay_ticks: int | None, plant: ObserverPlant | None,
            why: str = '', rest_tolerance: float | None = None) -> None:
        """Observe one trial with ``plant`` (None: the wall only, ``why``) and keep it.

        The arguments are those of :func:`trial_observer`.
        """
        fields = trial_observer(data, delay_ticks, plant, why, rest_tolerance)
        self.observed[int(data.event.get('trial', -1))] = fields
        for name, score in (('passive', _passive_score), ('active', _active_score)):
            rank = score(fields)
            if rank is not None and (name not in self.shown
                                     or rank < score(self.shown[name][2])):
                self.shown[name] = (data, plant, fields)
