"""The plant as seen from the controller, estimated from all trials (paper Sect. VI.B).

- Delay: every trial measures its total loop delay ``d`` twice (stamps, step onset,
  see :mod:`~haptic_settle.analysis.measure`); the intrinsic delay is the most
  frequent ``d - added_delay_ticks``.
- Inertia, physical damping and Coulomb friction: the least-squares solution of the
  momentum balance pooled over the windows of all settled and stuck trials (sum of their
  normal equations; :func:`~haptic_settle.analysis.measure.momentum_equations`); the
  spread is that of the per-trial solutions.  Without the friction term a joint with
  friction looks damped: friction opposes the velocity like a damper, so the two-term
  fit reads it as physical damping ``b``, and the theory then predicts another optimum
  (``delta = b T / I``, Table I).
- Physical stiffness: assumed zero, as in the paper (no human operator).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass
import math

from haptic_settle.analysis.measure import TrialMeasurement
import numpy as np

__all__ = ['DELTA_RESOLUTION', 'PlantEstimate', 'Spread', 'estimate_plant']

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


def _mode(values: list[int]) -> int | None:
    """Return the most frequent value (the smallest of a tie), None for no values."""
    if not values:
        return None
    counts = Counter(values).most_common()
    return min(v for v, c in counts if c == counts[0][1])


def estimate_plant(measurements: list[TrialMeasurement], period: float) -> PlantEstimate:
    """Pool the trials' measurements into one plant estimate (see the module docstring).

    Parameters
    ----------
    measurements : list of TrialMeasurement
        The measured trials.
    period : float
        Sampling period ``T`` (s).

    Returns
    -------
    PlantEstimate
        Intrinsic delay (ticks, the mode over the trials), inertia (kg m^2), damping
        (Nms/rad) and Coulomb friction (Nm) of the pooled momentum balance (Sect. VI.B).
    """
    stamps = [m.delay_stamps - m.added_delay_ticks for m in measurements
              if m.delay_stamps is not None]
    onset = [m.delay_onset - m.added_delay_ticks for m in measurements
             if m.delay_onset is not None]
    delay = _mode(stamps) if stamps else _mode(onset)
    gram = sum((m.gram for m in measurements), np.zeros((3, 3)))
    rhs = sum((m.rhs for m in measurements), np.zeros(3))
    inertia = damping = friction = None
    if np.linalg.matrix_rank(gram) == 3:
        inertia, damping, friction = (float(x) for x in np.linalg.solve(gram, rhs))
    return PlantEstimate(
        period=period, delay_ticks=delay,
        delay_stamps=Spread.of(stamps, None if delay is None or not stamps else float(delay)),
        delay_onset=Spread.of(onset, _mode(onset) if onset else None),
        inertia=inertia, inertia_spread=Spread.of([m.inertia for m in measurements], inertia),
        damping=damping,
        damping_spread=Spread.of([m.physical_damping for m in measurements], damping),
        coulomb_friction=friction,
        coulomb_friction_spread=Spread.of([m.coulomb_friction for m in measurements],
                                          friction))
