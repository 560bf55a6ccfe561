"""Which plant model a comparison uses: the candidates and the one the analysis selects.

Every comparison of the analysis names its model (docs/models.md) by its kind,

- ``rigid``: the paper's joint, eq. (1), ``I th'' + b th' + k th = tau``;
- ``flexible``: motor and link on an elastic joint under a torque loop
  (:class:`~haptic_settle.theory.plants.FlexiblePlant`);
- ``mujoco``: one joint of an MJCF arm, as the theory's rigid plant of that joint
  (docs/mujoco.md),

and by the source of its parameters:

- ``estimated``: the momentum balance of the settled trials (Sect. VI.B,
  :mod:`.estimate`); always rigid with ``k = 0``, a negative or negligible damping
  taken as 0 as the theory takes it (``PlantEstimate.delta``);
- ``identified``: the least-squares fit to the step responses that the Bayesian
  information criterion selects (:mod:`.identify`), rigid or flexible;
- ``configured``: the plant the driver declares it runs (its ``driver`` event,
  docs/CONTRACT.md, The trials topic).

The headline comparison uses the *selected* model: the identified one when the
identification ran, else the estimated one; the estimated rigid model (the paper's
theory, :mod:`.compare`) is shown beside it where they differ.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

from haptic_settle.analysis.identify import Identification
from haptic_settle.records.choices import PlantKind
from haptic_settle.records.plant import PlantEstimate
from haptic_settle.theory.plants import FlexiblePlant, Plant, RigidPlant

__all__ = ['PlantModel', 'SOURCES', 'configured_model', 'estimated_model',
           'identified_model', 'model_label', 'selected_model']

#: The sources of a plant model's parameters (module docstring).
SOURCES = ('configured', 'estimated', 'identified')


@dataclass(frozen=True)
class PlantModel:
    """A plant model as a comparison uses it: its kind, its source and the theory's plant.

    Attributes
    ----------
    model : str
        ``rigid``, ``flexible`` or ``mujoco``
        (:class:`~haptic_settle.records.choices.PlantKind`).
    source : str
        ``configured``, ``estimated`` or ``identified`` (:data:`SOURCES`).
    plant : RigidPlant or FlexiblePlant
        The plant the theory computes with (SI units; ``mujoco``: the joint's rigid plant).
    how : str
        Where the parameters come from, one clause.
    """

    model: str
    source: str
    plant: Plant
    how: str

    @property
    def label(self) -> str:
        """``'<source> <model>'``, e.g. ``'identified flexible'``: how text names the model."""
        return model_label({'model': self.model, 'source': self.source})

    @property
    def key(self) -> tuple[str, str]:
        """``(model, source)``: two models with one key are the same model."""
        return self.model, self.source

    def as_dict(self) -> dict:
        """JSON-ready: ``model``, ``source``, ``how`` and the plant's ``parameters`` (SI)."""
        return {'model': self.model, 'source': self.source, 'how': self.how,
                'parameters': asdict(self.plant)}


def estimated_model(estimate: PlantEstimate) -> PlantModel | None:
    """Return the rigid model of the momentum-balance estimate; None without an inertia.

    The damping is the theory's: ``delta I / T`` (0 for a negative or negligible
    estimate, :attr:`~haptic_settle.records.plant.PlantEstimate.delta`).
    """
    if not estimate.inertia or estimate.inertia <= 0.0:
        return None
    damping = estimate.delta * estimate.inertia / estimate.period
    return PlantModel(PlantKind.RIGID.value, 'estimated', RigidPlant(estimate.inertia, damping),
                      'momentum balance of the settled trials (Sect. VI.B)')


def identified_model(identification: Identification) -> PlantModel:
    """Return the model the identification selected (the lower BIC), with its fit."""
    fit = (identification.flexible if identification.chosen == PlantKind.FLEXIBLE
           else identification.rigid)
    return PlantModel(identification.chosen, 'identified', fit.plant,
                      f'least squares on {identification.trials_used} step responses, the '
                      f'lower BIC of the rigid and the flexible fit (rms residual '
                      f'{fit.rms:.2g} of the step)')


def configured_model(declared: Mapping[str, object]) -> PlantModel | None:
    """Return the plant a driver declares (its ``start`` status); None if it declares none.

    Parameters
    ----------
    declared : mapping
        The ``plant`` of the bag's latest ``driver`` event
        (:meth:`~haptic_settle.analysis.trials.TrialCutter.declared_plant`).

    Returns
    -------
    PlantModel or None
        ``rigid``, ``flexible`` or ``mujoco`` (its joint's rigid plant, as declared);
        None for no declaration, another model or values the plant refuses.
    """
    model = declared.get('plant_model')
    kind = FlexiblePlant if model == PlantKind.FLEXIBLE else RigidPlant
    if model not in PlantKind.values():
        return None
    names = kind.__dataclass_fields__
    try:
        plant = kind(**{name: float(declared[name]) for name in names if name in declared})
    except (TypeError, ValueError):
        return None
    return PlantModel(str(model), 'configured', plant, 'the plant the driver declares it runs')


def selected_model(estimated: PlantModel | None, identified: PlantModel | None
                   ) -> PlantModel | None:
    """Return the model of the headline comparison: the identified one, else the estimated."""
    return identified if identified is not None else estimated


def model_label(entry: dict | None) -> str:
    """Name a model of ``results.json`` (``model`` and ``source``): ``'identified flexible'``.

    Parameters
    ----------
    entry : dict or None
        Any object with ``model`` and ``source`` (``selected_model``, ``models[]``,
        ``delays[].models[]``); an adaptive prediction without ``source`` (older bags)
        is ``identified`` when flexible, else ``estimated``.

    Returns
    -------
    str
        ``'<source> <model>'``; ``'no model'`` for None.
    """
    if not entry:
        return 'no model'
    model = entry.get('model', PlantKind.RIGID.value)
    source = entry.get('source') or ('identified' if model == PlantKind.FLEXIBLE else 'estimated')
    return f'{source} {model}'
