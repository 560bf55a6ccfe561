"""The timing of one trial, tick by tick (docs/CONTRACT.md, Stamps).

:class:`TrialTiming` holds which command the joint applied at each tick of a trial and
summarizes it (late, early, skipped, unmatched, braked ticks);
:func:`haptic_settle.loop.timing_audit.audit_ticks` finds it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['BRAKED', 'TrialTiming', 'UNKNOWN', 'UNMATCHED']

#: Lag code of a tick without data (no state, no applied torque or no command to compare).
UNKNOWN = -1
#: Lag code of a tick with a torque no command explains.
UNMATCHED = -2
#: Lag code of a tick of a braked joint (zero torque, held still).
BRAKED = -3


@dataclass(frozen=True)
class TrialTiming:
    """The timing truth of one trial, from its excitation to its end.

    ``lags`` holds, per audited tick (``start``, ``start + 1``, ... as indices of the
    arrays given), the lag in ticks of the command applied, or ``UNKNOWN`` (-1),
    ``UNMATCHED`` (-2), ``BRAKED`` (-3).  ``tolerance`` is in Nm.
    """

    nominal_delay_ticks: int
    source: str
    tolerance: float
    start: int
    lags: NDArray[np.int64]

    @property
    def late_ticks(self) -> int:
        """Ticks that applied a command older than nominal (or held the previous one)."""
        return int(np.count_nonzero(self.lags > self.nominal_delay_ticks))

    @property
    def early_ticks(self) -> int:
        """Ticks that applied a command younger than nominal."""
        return int(np.count_nonzero((self.lags >= 0) & (self.lags < self.nominal_delay_ticks)))

    @property
    def unmatched_ticks(self) -> int:
        """Ticks whose applied torque matches no command within the tolerance."""
        return int(np.count_nonzero(self.lags == UNMATCHED))

    @property
    def braked_ticks(self) -> int:
        """Ticks of a braked joint (zero torque, held still)."""
        return int(np.count_nonzero(self.lags == BRAKED))

    @property
    def unknown_ticks(self) -> int:
        """Ticks without the data to tell (missing sample)."""
        return int(np.count_nonzero(self.lags == UNKNOWN))

    @property
    def skipped_commands(self) -> int:
        """Commands between the first and the last one applied that no tick applied."""
        ticks = np.arange(self.lags.size) + self.start
        known = self.lags >= 0
        applied = np.unique(ticks[known] - self.lags[known])
        if not applied.size:
            return 0
        return int(applied[-1] - applied[0] + 1 - applied.size)

    @property
    def applied_delay_ticks(self) -> tuple[int, int] | None:
        """Smallest and largest lag applied, in ticks (None: no tick matched)."""
        known = self.lags[self.lags >= 0]
        return (int(known.min()), int(known.max())) if known.size else None

    @property
    def histogram(self) -> dict[int, int]:
        """Applied lag (ticks) -> ticks that applied it."""
        return {int(lag): int(n) for lag, n in sorted(Counter(self.lags[self.lags >= 0]).items())}

    @property
    def disturbed(self) -> bool:
        """Some tick applied other than the nominal delay, or a torque no command explains."""
        return bool(self.late_ticks or self.early_ticks or self.unmatched_ticks)

    def as_dict(self) -> dict:
        """JSON-ready summary (the per-trial fields of ``results.json`` and ``/trials``)."""
        return {'disturbed': self.disturbed, 'late_ticks': self.late_ticks,
                'early_ticks': self.early_ticks, 'skipped_commands': self.skipped_commands,
                'unmatched_ticks': self.unmatched_ticks, 'braked_ticks': self.braked_ticks,
                'unknown_ticks': self.unknown_ticks,
                'applied_delay_ticks': (list(self.applied_delay_ticks)
                                        if self.applied_delay_ticks else None),
                'applied_delay_histogram': {str(k): v for k, v in self.histogram.items()},
                'timing_source': self.source, 'timing_tolerance': self.tolerance,
                'audited_ticks': int(self.lags.size)}
