"""One total delay of an analyzed bag: its trials, the experiment's results and the theory's.

:func:`haptic_settle.analysis.compare.compare_delays` makes a :class:`DelayComparison`
per delay (docs/CONTRACT.md, Analysis results: ``delays``); the report and the figures
read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from haptic_settle.records.choices import PlantKind
from haptic_settle.records.measurement import TrialMeasurement
import numpy as np

__all__ = ['DelayComparison', 'jsonable']


@dataclass
class DelayComparison:
    """One total delay: its trials, the experimental results and the theory's.

    Field names are the keys of ``results.json`` (``Cstar`` for ``C*``).
    """

    added_delay_ticks: int
    total_delay_ticks: int
    trials: int
    stable_trials: int
    stuck_trials: int
    Cstar_opt: float | None
    K_opt: float | None
    B_opt: float | None
    theory_grid_Cstar_opt: float | None  # noqa: N815 (results.json key)
    theory_grid_K_opt: float | None  # noqa: N815 (results.json key)
    theory_grid_B_opt: float | None  # noqa: N815 (results.json key)
    theory_Cstar_opt: float  # noqa: N815 (results.json key)
    theory_K_opt: float | None  # noqa: N815 (results.json key)
    theory_B_opt: float | None  # noqa: N815 (results.json key)
    theory_Cstar_opt_undamped: float  # noqa: N815 (results.json key)
    theory_C_opt: float  # noqa: N815 (results.json key)
    theory_C_opt_undamped: float  # noqa: N815 (results.json key)
    rule_of_thumb: float
    matching_trials: int
    disturbed_trials: int = 0
    boundary: list[dict] = field(default_factory=list)
    theory_model: str = PlantKind.RIGID.value
    """The model of the ``theory_*`` fields and ``matching_trials`` (:mod:`.models`)."""
    theory_source: str = 'estimated'
    """Its source: the momentum balance (Sect. VI.B)."""
    measurements: list[TrialMeasurement] = field(default_factory=list, repr=False)
    theory_trial_costs: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    def as_dict(self) -> dict:
        """JSON-ready entry of ``results.json``'s ``delays`` list.

        Returns
        -------
        dict
            Every field but the trials and their predicted costs.
        """
        return jsonable({k: v for k, v in self.__dict__.items()
                         if k not in ('measurements', 'theory_trial_costs')})


def jsonable(value):
    """``value`` with numpy scalars made plain and inf/NaN replaced by ``None`` (JSON null).

    Parameters
    ----------
    value : object
        A number, list, tuple or dict (nested).

    Returns
    -------
    object
        The same structure, JSON-ready.
    """
    if isinstance(value, (np.floating, np.integer)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (list, tuple)):
        return [jsonable(x) for x in value]
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    return value
