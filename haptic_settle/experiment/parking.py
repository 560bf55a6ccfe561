"""Parking gains: well-damped wall gains that bring the joint to rest before each step.

:func:`park_gains` picks, in the model's stable region (Fig. 3; normalized by Table I),
the gains with the smallest spectral radius of the closed loop.
"""

from functools import lru_cache

from haptic_settle.theory.normalization import denormalize, normalize
from haptic_settle.theory.stability import closed_loop_poles, stability_region
import numpy as np


@lru_cache(maxsize=64)
def _fastest_decay(delay: int, gamma: float, delta: float, points: int = 60
                   ) -> tuple[float, float]:
    """Return the normalized gains (alpha, beta) whose slowest closed-loop pole is fastest."""
    box = stability_region(delay, gamma=gamma, delta=delta).bounding_box
    alpha, beta = np.meshgrid(np.linspace(box[0], box[1], points + 1)[1:],
                              np.linspace(box[2], box[3], points + 1)[1:])
    radius = np.abs(closed_loop_poles(alpha.ravel(), beta.ravel(), delay, gamma=gamma,
                                      delta=delta)).max(axis=-1)
    best = int(np.argmin(radius))
    return float(alpha.ravel()[best]), float(beta.ravel()[best])


def park_gains(inertia: float, period: float, delay_ticks: int, damping: float = 0.0,
               stiffness: float = 0.0) -> tuple[float, float]:
    """Return parking gains ``(K, B)`` (Nm/rad, Nms/rad) that bring the joint to rest fastest.

    The gains of the model's stable region (Fig. 3; normalized by Table I) with the
    smallest spectral radius of the closed loop (:mod:`haptic_settle.theory.stability`):
    a displacement decays to 1e-6 of itself in about 75 samples at ``d = 2``.

    Parameters
    ----------
    inertia : float
        Model inertia ``I``, kg m^2.
    period : float
        Sampling period ``T``, s.
    delay_ticks : int
        Total loop delay ``d``, ticks.
    damping : float
        Physical damping ``b``, Nms/rad.
    stiffness : float
        Physical stiffness ``k``, Nm/rad.

    Returns
    -------
    tuple of float
        ``(K, B)``, Nm/rad and Nms/rad.
    """
    plant = normalize(period=period, mass=inertia, physical_stiffness=stiffness,
                      physical_damping=damping)
    alpha, beta = _fastest_decay(int(delay_ticks), plant.gamma, plant.delta)
    gains = denormalize(alpha, beta, period=period, mass=inertia)
    return gains.stiffness, gains.damping
