"""Design calculator: optimal virtual wall gains for a physical device (eq. (5)).

From the device's mass, sampling rate, loop delay and physical damping/stiffness,
normalize (Table I), find the optimum of the settling-time criterion
(:func:`.optimum.continuous_optimum`) and map it back:
``K_opt = alpha_opt m / T^2``, ``B_opt = beta_opt m / T`` (eq. (5)).  Translational
(kg, N/m, Ns/m) or rotational (kg m^2, Nm/rad, Nms/rad) units alike.
"""

from dataclasses import dataclass

from .normalization import Record, denormalize, normalize, validate_threshold
from .optimum import continuous_optimum
from .settling import settling_cost
from .stability import stability_region

__all__ = ['Design', 'design']


@dataclass(frozen=True)
class Design(Record):
    """Result of :func:`design` (SI units; costs in sampling periods)."""

    mass: float
    rate_hz: float
    delay_s: float
    delay_samples: float
    damping: float
    stiffness: float
    threshold: float
    alpha_opt: float
    beta_opt: float
    K_opt: float  # noqa: N815 (the paper's symbols)
    B_opt: float  # noqa: N815
    settling_samples: float
    settling_time_s: float
    discrete_settling_samples: float
    K_max: float  # noqa: N815
    alpha_max: float


def design(mass: float, rate_hz: float, delay_s: float | None = None,
           delay_samples: float | None = None, damping: float = 0.0, stiffness: float = 0.0,
           threshold: float = 0.02) -> Design:
    """Optimal ``K`` and ``B`` of the virtual wall and the settling time they achieve.

    Parameters
    ----------
    mass : float
        Effective mass (kg) or inertia (kg m^2), eq. (1); > 0.
    rate_hz : float
        Sampling rate ``1/T`` (Hz); > 0.
    delay_s, delay_samples : float
        Total loop delay ``t_d``, in seconds or in sampling periods (exactly one).
    damping, stiffness : float
        Physical damping ``b`` and stiffness ``k`` of device and operator, eq. (1).
    threshold : float
        Settling band as a fraction of the step, in (0, 1).

    Returns
    -------
    Design
        ``K_opt``, ``B_opt`` (eq. (5)), ``settling_samples`` (continuous cost ``C``,
        eq. (4)) and ``settling_time_s = C T``, ``discrete_settling_samples`` (``C*``
        of the sampled response at these gains) and ``K_max`` (the largest stable
        stiffness, Fig. 4).
    """
    if (delay_s is None) == (delay_samples is None):
        raise ValueError('give the delay either in seconds or in samples (exactly one)')
    try:
        rate_hz = float(rate_hz)
    except (TypeError, ValueError):
        raise ValueError(f'rate must be a number, got {rate_hz!r}') from None
    if not rate_hz > 0.0 or rate_hz == float('inf'):
        raise ValueError(f'rate must be finite and > 0 Hz, got {rate_hz!r}')
    period = 1.0 / rate_hz
    if delay_s is None:
        delay_s = float(delay_samples) * period
    threshold = validate_threshold(threshold)
    p = normalize(mass, period, physical_stiffness=stiffness, physical_damping=damping,
                  delay_s=delay_s)
    alpha, beta, cost = continuous_optimum(p.delay, threshold, p.gamma, p.delta)
    gains = denormalize(alpha, beta, mass, period, p.gamma, p.delta, p.delay)
    region = stability_region(p.delay, p.gamma, p.delta)
    return Design(
        mass=float(mass), rate_hz=rate_hz, delay_s=float(delay_s), delay_samples=p.delay,
        damping=float(damping), stiffness=float(stiffness), threshold=threshold,
        alpha_opt=alpha, beta_opt=beta, K_opt=gains.stiffness, B_opt=gains.damping,
        settling_samples=cost, settling_time_s=cost * period,
        discrete_settling_samples=settling_cost(alpha, beta, p.delay, threshold, p.gamma,
                                                p.delta, discrete=True),
        K_max=region.alpha_max * mass / period ** 2, alpha_max=region.alpha_max)
