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

from haptic_settle.records.measurement import TrialMeasurement
from haptic_settle.records.plant import PlantEstimate, Spread
import numpy as np

__all__ = ['estimate_plant']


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
