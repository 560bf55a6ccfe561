"""Normalization rules of Table I and the realistic parameter ranges of eqs. (2)-(3).

Table I maps the seven physical parameters (sampling period T, mass m, delay t_d,
virtual stiffness K and damping B, physical stiffness k and damping b) to five
dimensionless ones::

    d     = t_d / T          delay factor
    alpha = K T^2 / m        virtual stiffness
    beta  = B T / m          virtual damping
    gamma = k T^2 / m        physical stiffness
    delta = b T / m          physical damping

The same formulas hold for translational joints (m in kg, K and k in N/m, B and b in
Ns/m) and rotational joints (m is the inertia I in kg m^2, K and k in Nm/rad, B and b
in Nms/rad), because the normalized parameters are dimensionless.  The scaled
position of Fig. 2 is ``chi = x m / T^2`` (unit of the force: N, or Nm for a joint).
"""

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    'B_OVER_M_MAX', 'DELTA_MAX', 'GAMMA_MAX', 'K_OVER_M_MAX', 'MIN_SAMPLING_RATE',
    'NormalizedParameters', 'PhysicalParameters', 'Record', 'check_number', 'chi_to_position',
    'denormalize', 'normalize', 'position_to_chi', 'validate_threshold',
]

#: Eq. (2): realistic upper bound of k/m for devices and human arms (s^-2).
K_OVER_M_MAX = 1000.0
#: Eq. (2): realistic upper bound of b/m (s^-1).
B_OVER_M_MAX = 20.0
#: Widely accepted lower limit of the sampling rate of a haptic device (Hz), Sect. III.
MIN_SAMPLING_RATE = 1000.0
#: Eq. (3): realistic upper bound of gamma = k T^2 / m (eq. (2) at 1 kHz).
GAMMA_MAX = K_OVER_M_MAX / MIN_SAMPLING_RATE ** 2
#: Eq. (3): realistic upper bound of delta = b T / m (eq. (2) at 1 kHz).
DELTA_MAX = B_OVER_M_MAX / MIN_SAMPLING_RATE


class Record:
    """Mixin of the theory's result dataclasses: their fields as a JSON-ready dict."""

    def to_dict(self) -> dict:
        """Return the fields as a JSON-ready dict.

        Returns
        -------
        dict
            Field name to value.
        """
        return asdict(self)


@dataclass(frozen=True)
class NormalizedParameters(Record):
    """Dimensionless parameters of Table I (all >= 0), in its order.

    Attributes
    ----------
    delay : float
        Delay factor ``d = t_d / T`` (sampling periods).
    alpha, beta : float
        Virtual stiffness ``K T^2 / m`` and damping ``B T / m``.
    gamma, delta : float
        Physical stiffness ``k T^2 / m`` and damping ``b T / m``.
    """

    delay: float
    alpha: float
    beta: float
    gamma: float
    delta: float


@dataclass(frozen=True)
class PhysicalParameters(Record):
    """Physical parameters of Table I (SI units, translational or rotational), in its order.

    Attributes
    ----------
    period : float
        Sampling period ``T`` (s).
    mass : float
        Mass ``m`` (kg) or inertia (kg m^2), eq. (1).
    delay_s : float
        Total loop delay ``t_d`` (s).
    stiffness, damping : float
        Virtual wall ``K`` (N/m or Nm/rad) and ``B`` (Ns/m or Nms/rad).
    physical_stiffness, physical_damping : float
        Physical ``k`` and ``b`` of device and arm, eq. (1).
    """

    period: float
    mass: float
    delay_s: float
    stiffness: float
    damping: float
    physical_stiffness: float
    physical_damping: float


def check_number(name: str, value, *, positive: bool = False, minimum: float | None = 0.0,
                 given=None) -> float:
    """Return ``value`` as float after checking it is finite, > 0 if ``positive``, >= ``minimum``.

    Parameters
    ----------
    name : str
        What the message names (a parameter, or a command-line option).
    value : float
        The value.
    positive : bool
        Refuse 0 as well.
    minimum : float or None
        The smallest value accepted (None: no bound).
    given : object, optional
        What the message shows as the value given (default ``value``; the command line
        shows the text typed).

    Raises
    ------
    ValueError
        Naming ``name``, for a value that is not a number, not finite or out of range.
    """
    shown = value if given is None else given
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, got {shown!r}') from None
    if not np.isfinite(value):
        raise ValueError(f'{name} must be finite, got {shown!r}')
    if positive and value <= 0.0:
        raise ValueError(f'{name} must be > 0, got {shown!r}')
    if minimum is not None and value < minimum:
        raise ValueError(f'{name} must be >= {minimum:g}, got {shown!r}')
    return value


def validate_threshold(threshold: float) -> float:
    """Return the settling threshold ``p`` after checking ``0 < p < 1`` (Sect. IV.A).

    Parameters
    ----------
    threshold : float
        Settling band as a fraction of the step (0.02 for the 2 % criterion).

    Returns
    -------
    float
        ``threshold`` as a float.

    Raises
    ------
    ValueError
        If it is not a number in (0, 1).
    """
    value = check_number('threshold', threshold, positive=True)
    if value >= 1.0:
        raise ValueError(f'threshold must be a fraction in (0, 1), got {threshold!r}')
    return value


def normalize(*, period: float, mass: float, delay_s: float = 0.0, stiffness: float = 0.0,
              damping: float = 0.0, physical_stiffness: float = 0.0,
              physical_damping: float = 0.0) -> NormalizedParameters:
    """Convert physical to normalized parameters (Table I).

    Parameters
    ----------
    period : float
        Sampling period ``T`` (s); > 0.
    mass : float
        Effective mass ``m`` (kg) or inertia ``I`` (kg m^2), eq. (1); > 0.
    delay_s : float
        Total closed-loop delay ``t_d`` (s); >= 0.
    stiffness, damping : float
        Virtual wall ``K`` (N/m or Nm/rad) and ``B`` (Ns/m or Nms/rad); >= 0.
    physical_stiffness, physical_damping : float
        Physical ``k`` (N/m or Nm/rad) and ``b`` (Ns/m or Nms/rad) of device and arm,
        eq. (1); >= 0.

    Returns
    -------
    NormalizedParameters
        ``d``, ``alpha``, ``beta``, ``gamma``, ``delta`` (dimensionless).

    Raises
    ------
    ValueError
        For a parameter that is not a finite number >= 0 (``mass``, ``period`` > 0).
    """
    mass = check_number('mass', mass, positive=True)
    period = check_number('period', period, positive=True)
    return NormalizedParameters(
        alpha=check_number('stiffness', stiffness) * period ** 2 / mass,
        beta=check_number('damping', damping) * period / mass,
        gamma=check_number('physical_stiffness', physical_stiffness) * period ** 2 / mass,
        delta=check_number('physical_damping', physical_damping) * period / mass,
        delay=check_number('delay_s', delay_s) / period,
    )


def denormalize(alpha: float, beta: float, *, period: float, mass: float,
                delay: float = 0.0, gamma: float = 0.0, delta: float = 0.0
                ) -> PhysicalParameters:
    """Convert normalized to physical parameters (Table I inverted; eq. (5) for K, B).

    ``K = alpha m / T^2``, ``B = beta m / T``, ``k = gamma m / T^2``, ``b = delta m / T``,
    ``t_d = d T``.

    Parameters
    ----------
    alpha, beta : float
        Normalized virtual stiffness and damping (Table I); >= 0.
    period : float
        Sampling period ``T`` (s); > 0.
    mass : float
        Mass ``m`` (kg) or inertia (kg m^2); > 0.
    delay, gamma, delta : float
        Delay factor ``d`` and normalized physical stiffness and damping; >= 0.

    Returns
    -------
    PhysicalParameters
        SI values, units as in :func:`normalize`.
    """
    mass = check_number('mass', mass, positive=True)
    period = check_number('period', period, positive=True)
    return PhysicalParameters(
        period=period, mass=mass,
        stiffness=check_number('alpha', alpha) * mass / period ** 2,
        damping=check_number('beta', beta) * mass / period,
        physical_stiffness=check_number('gamma', gamma) * mass / period ** 2,
        physical_damping=check_number('delta', delta) * mass / period,
        delay_s=check_number('delay', delay) * period,
    )


def position_to_chi(position: ArrayLike, *, period: float, mass: float) -> NDArray[np.float64]:
    """Scaled position of Fig. 2: ``chi = x m / T^2``.

    Parameters
    ----------
    position : array_like
        Position ``x`` (m or rad).
    period : float
        Sampling period ``T`` (s); > 0.
    mass : float
        Mass ``m`` (kg) or inertia (kg m^2); > 0.

    Returns
    -------
    ndarray
        ``chi`` in the unit of the force (N or Nm).
    """
    mass = check_number('mass', mass, positive=True)
    period = check_number('period', period, positive=True)
    return np.asarray(position, dtype=float) * mass / period ** 2


def chi_to_position(chi: ArrayLike, *, period: float, mass: float) -> NDArray[np.float64]:
    """Inverse of :func:`position_to_chi`: ``x = chi T^2 / m``.

    Parameters
    ----------
    chi : array_like
        Scaled position (N or Nm), Fig. 2.
    period, mass : float
        Sampling period ``T`` (s) and mass ``m`` (kg or kg m^2); > 0.

    Returns
    -------
    ndarray
        Position ``x`` (m or rad).
    """
    period = check_number('period', period, positive=True)
    mass = check_number('mass', mass, positive=True)
    return np.asarray(chi, dtype=float) * period ** 2 / mass
