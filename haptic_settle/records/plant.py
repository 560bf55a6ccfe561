"""The plant as the analysis estimates it (paper Sect. VI.B): delay, inertia, damping, friction.

:func:`haptic_settle.analysis.estimate.estimate_plant` makes a :class:`PlantEstimate`;
the comparisons, the reports, the figures and the adaptive schedule read it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
import math

import numpy as np

__all__ = ['DELTA_RESOLUTION', 'PlantEstimate', 'Spread']

#: Normalized damping below which the fit's ``delta`` is a numerical zero (rounding of
#: an undamped plant's data, ~1e-17): taken as 0, far below the realistic range (3).
DELTA_RESOLUTION = 1e-9


@dataclass(frozen=True)
class Spread:
    """An estimate with the spread of the per-trial values it summarizes."""

    value: float | None
    std: float | None
    min: float | None  # noqa: A003 (the names of the spread in results.json)
    max: float | None  # noqa: A003
    count: int

    @classmethod
    def of(cls, values: Iterable[float], value: float | None = None) -> Spread:
        """Summarize ``values``; ``value`` overrides the central value (default: median).

        Parameters
        ----------
        values : iterable of float
            Per-trial values; None and non-finite ones are left out.
        value : float, optional
            Central value; default the median.

        Returns
        -------
        Spread
            Value, standard deviation, range and count.
        """
        array = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
        if not array.size:
            return cls(value, None, None, None, 0)
        center = float(np.median(array)) if value is None else value
        return cls(center, float(array.std()), float(array.min()), float(array.max()),
                   int(array.size))


@dataclass(frozen=True)
class PlantEstimate:
    """Estimated plant: delay, inertia, damping and Coulomb friction.

    ``delay_ticks`` (intrinsic), ``inertia`` (kg m^2), ``damping`` (Nms/rad),
    ``coulomb_friction`` (Nm).
    ``delay_stamps`` / ``delay_onset`` are the per-trial intrinsic delays from the two
    methods, ``inertia_spread``, ``damping_spread``, ``coulomb_friction_spread`` the
    per-trial momentum fits.
    """

    period: float
    delay_ticks: int | None
    delay_stamps: Spread
    delay_onset: Spread
    inertia: float | None
    inertia_spread: Spread
    damping: float | None
    damping_spread: Spread
    coulomb_friction: float | None = None
    coulomb_friction_spread: Spread = Spread(None, None, None, None, 0)
    stiffness: float = 0.0

    @property
    def delta(self) -> float:
        """Normalized physical damping ``delta = b T / m`` (Table I) for the theory, >= 0.

        0 when unknown, negative, or below :data:`DELTA_RESOLUTION`.
        """
        if not self.inertia or self.damping is None:
            return 0.0
        delta = self.damping * self.period / self.inertia
        return delta if delta >= DELTA_RESOLUTION else 0.0

    def as_dict(self) -> dict:
        """JSON-ready dictionary (``results.json``'s ``plant``).

        Returns
        -------
        dict
            The fields and ``delta``.
        """
        result = asdict(self)
        result['delta'] = self.delta
        return result
