"""The energy observer of two trials over time (matplotlib object API, Agg canvas, PNG).

One panel per trial (docs/passivity.md, The energy observer in the analysis): the energy
the wall absorbs, ``E(n)``, the device's dissipation ``D(n)`` and the coupled port
``E_c = E + D`` (J) against the time from the step onset; the coupled port below 0 is
energy the system generated.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure
import numpy as np
from numpy.typing import NDArray

__all__ = ['EnergyPanel', 'figure_energy']


@dataclass(frozen=True)
class EnergyPanel:
    """One trial's observer: a title and the series from the onset on."""

    title: str
    time: NDArray[np.float64]
    """Time from the onset, s."""
    wall: NDArray[np.float64]
    """``E(n)``, J."""
    dissipated: NDArray[np.float64] | None
    """``D(n)``, J (None: the plant's damping is not known)."""


def figure_energy(panels: list[EnergyPanel], path: Path, note: str = '') -> Path:
    """Draw the observer of each trial side by side; return ``path``.

    Parameters
    ----------
    panels : list of EnergyPanel
        One or two trials (e.g. a passive and an active pair).
    path : Path
        The PNG to write.
    note : str
        A line under the title (e.g. which pair the bag lacks).

    Returns
    -------
    Path
        ``path``.
    """
    fig = Figure(figsize=(5.5 * len(panels), 4.4))
    axes = fig.subplots(1, len(panels), squeeze=False)
    for panel, ax in zip(panels, axes[0], strict=True):
        milliseconds = panel.time * 1e3
        ax.axhline(0.0, color='0.4', lw=0.8)
        ax.plot(milliseconds, panel.wall, color='tab:blue', label='wall E(n)')
        if panel.dissipated is not None:
            coupled = panel.wall + panel.dissipated
            ax.plot(milliseconds, panel.dissipated, '--', color='tab:green',
                    label='device dissipation D(n)')
            ax.plot(milliseconds, coupled, color='black', lw=1.4, label='coupled port E + D')
            below = np.minimum(coupled, 0.0)
            if below.min() < 0.0:
                ax.fill_between(milliseconds, below, 0.0, color='tab:red', alpha=0.35,
                                label='energy generated')
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel('time from the step onset (ms)')
        ax.set_ylabel('energy (J)')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc='best')
    title = 'Energy observer (exact under the zero-order hold)'
    fig.suptitle(f'{title}\n{note}' if note else title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
