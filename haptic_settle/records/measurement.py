"""What one trial says (paper Sect. VI.B, VI.D): its cost, and its share of the plant.

:func:`haptic_settle.analysis.measure.measure_trial` makes a :class:`TrialMeasurement`
of a recorded trial; the schedules of :mod:`haptic_settle.experiment` and the analysis
read it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from haptic_settle.records.timing import TrialTiming
from haptic_settle.records.verdict import UNJUDGED, Verdict
import numpy as np
from numpy.typing import NDArray

__all__ = ['TrialMeasurement']


@dataclass(frozen=True)
class TrialMeasurement:
    """What one trial says: its cost, and its share of the plant estimate.

    ``Cstar`` is inf when the record ends outside the band and NaN without data;
    delays are in ticks (``None`` when not measurable); ``gram`` (3 x 3) and ``rhs``
    (3) are the normal equations of the momentum balance for ``[I, b, F]``.
    """

    trial: int
    stiffness: float
    damping: float
    added_delay_ticks: int
    verdict: str
    threshold: float
    Cstar: float
    Cstar_recorded: float | None
    excitation_tick: int | None
    delay_stamps: int | None
    delay_onset: int | None
    inertia: float | None
    physical_damping: float | None
    coulomb_friction: float | None
    gram: NDArray[np.float64]
    rhs: NDArray[np.float64]
    missing: int
    timing: TrialTiming | None = None
    samples: int = 0
    """Response samples the trial recorded from the onset on (the window a model's
    predicted ``C*`` and hold must fit in to predict ``settled``)."""

    @property
    def stable(self) -> bool:
        """Settled (or stuck inside the band) according to the experiment and the samples.

        A ``stuck`` trial that rests outside the band is stable too (:attr:`Verdict.stable`)
        but has no ``C*``: :attr:`bounded` counts it in the stability boundary.
        """
        return self.bounded and math.isfinite(self.Cstar)

    @property
    def bounded(self) -> bool:
        """The response did not diverge: ``settled`` or ``stuck`` (:attr:`Verdict.stable`)."""
        return self.verdict in (Verdict.SETTLED, Verdict.STUCK)

    @property
    def disturbed(self) -> bool:
        """Some tick from the excitation on applied another than the nominal delay."""
        return self.timing is not None and self.timing.disturbed

    @property
    def unjudged(self) -> bool:
        """The experiment could not judge the trial: no clean attempt (``Verdict.unjudged``)."""
        return self.verdict in UNJUDGED

    @property
    def left_out(self) -> bool:
        """Left out of the boundary and the optimum: :attr:`disturbed` or :attr:`unjudged`."""
        return self.disturbed or self.unjudged

    @property
    def delay_ticks(self) -> int | None:
        """Total loop delay of the trial: from the stamps, else from the onset."""
        return self.delay_stamps if self.delay_stamps is not None else self.delay_onset
