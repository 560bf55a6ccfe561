"""Design calculator: optimal virtual wall gains for a physical device (eq. (5)).

From the device's mass, sampling rate, loop delay and physical damping/stiffness,
normalize (Table I), find the optimum of the settling-time criterion
(:func:`.optimum.continuous_optimum`) and map it back:
``K_opt = alpha_opt m / T^2``, ``B_opt = beta_opt m / T`` (eq. (5)).  Translational
(kg, N/m, Ns/m) or rotational (kg m^2, Nm/rad, Nms/rad) units alike.

:func:`robust_gains` gives the gains at the centre of the least-``C*`` island (the
continuous optimum sits where one more extremum leaving the band costs a whole
oscillation); :func:`delay_budget` the delay that may still be added before the
optimal settling time exceeds a target, by the rule of thumb (eqs. (6), (8)) and exactly;
:func:`passive_design` the fastest-settling gains that are passive with the device's
damping (:mod:`.passivity`) and what passivity costs against the stable optimum.
"""

from dataclasses import dataclass
import math

from .normalization import denormalize, normalize, Record, validate_threshold
from .optimum import centered_optimum, continuous_optimum, discrete_optimum
from .passivity import b_min, passive_limit
from .rule import max_delay, slope
from .settling import settling_cost
from .stability import stability_region

__all__ = ['DelayBudget', 'Design', 'PassiveDesign', 'RobustGains', 'delay_budget', 'design',
           'passive_design', 'robust_gains']


@dataclass(frozen=True)
class Design(Record):
    """Result of :func:`design` (SI units; costs in sampling periods)."""

    mass: float
    rate_hz: float
    delay_s: float
    delay_samples: float
    physical_damping: float
    """The device's physical damping ``b``, Ns/m or Nms/rad (eq. (1))."""
    physical_stiffness: float
    """The device's physical stiffness ``k``, N/m or Nm/rad (eq. (1))."""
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


def design(*, rate_hz: float, mass: float, delay_s: float | None = None,
           delay_samples: float | None = None, physical_stiffness: float = 0.0,
           physical_damping: float = 0.0, threshold: float = 0.02) -> Design:
    """Optimal ``K`` and ``B`` of the virtual wall and the settling time they achieve.

    Parameters
    ----------
    rate_hz : float
        Sampling rate ``1/T`` (Hz); > 0.
    mass : float
        Effective mass (kg) or inertia (kg m^2), eq. (1); > 0.
    delay_s, delay_samples : float
        Total loop delay ``t_d``, in seconds or in sampling periods (exactly one).
    physical_stiffness, physical_damping : float
        Physical stiffness ``k`` (N/m or Nm/rad) and damping ``b`` (Ns/m or Nms/rad) of
        device and operator, eq. (1).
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
    p = normalize(period=period, mass=mass, delay_s=delay_s,
                  physical_stiffness=physical_stiffness, physical_damping=physical_damping)
    plant = {'gamma': p.gamma, 'delta': p.delta}
    alpha, beta, cost = continuous_optimum(p.delay, **plant, threshold=threshold)
    gains = denormalize(alpha, beta, period=period, mass=mass, delay=p.delay, **plant)
    region = stability_region(p.delay, **plant)
    return Design(
        mass=float(mass), rate_hz=rate_hz, delay_s=float(delay_s), delay_samples=p.delay,
        physical_damping=float(physical_damping),
        physical_stiffness=float(physical_stiffness), threshold=threshold,
        alpha_opt=alpha, beta_opt=beta, K_opt=gains.stiffness, B_opt=gains.damping,
        settling_samples=cost, settling_time_s=cost * period,
        discrete_settling_samples=settling_cost(alpha, beta, p.delay, **plant,
                                                threshold=threshold, discrete=True),
        K_max=region.alpha_max * mass / period ** 2, alpha_max=region.alpha_max)


@dataclass(frozen=True)
class RobustGains(Record):
    """Gains at the centre of the least-``C*`` island (SI units; costs in samples)."""

    K: float  # noqa: N815 (the paper's symbols)
    B: float  # noqa: N815
    discrete_settling_samples: float
    margin: float
    """Relative error of both gains (and of the mass) that keeps this ``C*``."""


def robust_gains(*, period: float, mass: float, delay_samples: float,
                 physical_stiffness: float = 0.0, physical_damping: float = 0.0,
                 threshold: float = 0.02) -> RobustGains:
    """Return :func:`.optimum.centered_optimum` in physical units (eq. (5)).

    Parameters
    ----------
    period : float
        Sampling period ``T`` (s); > 0.
    mass : float
        Mass (kg) or inertia (kg m^2); > 0.
    delay_samples : float
        Loop delay factor ``d`` (sampling periods).
    physical_stiffness, physical_damping : float
        Physical ``k`` (N/m or Nm/rad) and ``b`` (Ns/m or Nms/rad), eq. (1).
    threshold : float
        Settling band as a fraction of the step, in (0, 1) (0.02: the 2 % criterion).

    Returns
    -------
    RobustGains
        ``K`` (N/m or Nm/rad), ``B`` (Ns/m or Nms/rad), their ``C*`` and ``margin``.
    """
    p = normalize(period=period, mass=mass, physical_stiffness=physical_stiffness,
                  physical_damping=physical_damping)
    center = centered_optimum(delay_samples, gamma=p.gamma, delta=p.delta,
                              threshold=validate_threshold(threshold))
    gains = denormalize(center.alpha, center.beta, period=period, mass=mass)
    return RobustGains(gains.stiffness, gains.damping, center.discrete_cost, center.radius)


@dataclass(frozen=True)
class DelayBudget(Record):
    """How much loop delay may be added before the optimal settling time exceeds a target."""

    target_time_s: float
    target_samples: float
    max_delay_samples_rule: float
    """Rule of thumb: ``C_target / C0 - 1`` (eq. (6); ``t_total = t_d + T``, eq. (8))."""
    max_delay_samples: float
    """Exact: ``C_opt(d) = C_target`` for this plant (:func:`.rule.max_delay`)."""
    budget_ms_rule: float
    """``(max_delay_samples_rule - delay) T``, ms (negative: the target is missed now)."""
    budget_ms: float


def delay_budget(target_time_s: float, *, period: float, delay_samples: float,
                 gamma: float = 0.0, delta: float = 0.0, threshold: float = 0.02
                 ) -> DelayBudget:
    """Return the delay budget for a settling-time target (see :class:`DelayBudget`).

    Raises ValueError if the target is not reachable even without delay.

    Parameters
    ----------
    target_time_s : float
        Settling time to meet (s); > 0.
    period : float
        Sampling period ``T`` (s).
    delay_samples : float
        The present loop delay factor ``d``.
    gamma, delta, threshold : float
        The plant and the band, as in :func:`.rule.max_delay`.

    Returns
    -------
    DelayBudget
        Budgets by the rule of thumb (eqs. (6), (8)) and exactly, ms.
    """
    if not (math.isfinite(target_time_s) and target_time_s > 0.0):
        raise ValueError(f'the target settling time must be > 0 s, got {target_time_s!r}')
    threshold = validate_threshold(threshold)
    target = target_time_s / period
    rule = target / slope(threshold=threshold) - 1.0
    exact = max_delay(target, gamma=gamma, delta=delta, threshold=threshold)
    return DelayBudget(target_time_s, target, rule, exact,
                       (rule - delay_samples) * period * 1e3,
                       (exact - delay_samples) * period * 1e3)


@dataclass(frozen=True)
class PassiveDesign(Record):
    """Result of :func:`passive_design` (SI units; costs in sampling periods).

    ``K_opt``, ``B_opt`` settle fastest in the continuous cost ``C`` among the gains that
    are passive with the device damping; ``K_discrete``, ``B_discrete`` in the discrete
    ``C*``.  The prices compare them with the fastest stable gains (``*_stable``).
    """

    K_opt: float  # noqa: N815 (the paper's symbols)
    B_opt: float  # noqa: N815
    settling_samples: float
    settling_time_s: float
    K_discrete: float  # noqa: N815
    B_discrete: float  # noqa: N815
    discrete_settling_samples: float
    b_min: float
    """Device damping the continuous optimum needs (<= the device's), Nms/rad or Ns/m."""
    K_max_passive: float  # noqa: N815
    B_at_K_max_passive: float  # noqa: N815
    settling_samples_stable: float
    discrete_settling_samples_stable: float
    price_samples: float
    """``C`` of the passive optimum minus ``C`` of the stable optimum."""
    price_ratio: float
    """``C`` of the passive optimum over ``C`` of the stable optimum."""
    discrete_price_samples: float
    """Least passive ``C*`` minus least stable ``C*``."""


def passive_design(*, rate_hz: float, mass: float, delay_samples: float,
                   physical_damping: float, physical_stiffness: float = 0.0,
                   threshold: float = 0.02) -> PassiveDesign:
    """Fastest-settling passive wall gains and the price of passivity (eq. (5)).

    The optimum search of :mod:`.optimum` constrained to the passive region of the
    device damping ``b`` (``passive=True``), mapped back by eq. (5), beside the
    unconstrained optimum of the same plant.

    Parameters
    ----------
    rate_hz : float
        Sampling rate ``1/T`` (Hz); > 0.
    mass : float
        Effective mass (kg) or inertia (kg m^2), eq. (1); > 0.
    delay_samples : float
        Loop delay factor ``d`` (sampling periods), a whole number.
    physical_damping : float
        Physical damping ``b`` (Ns/m or Nms/rad) of device and operator, eq. (1); > 0.
    physical_stiffness : float
        Physical stiffness ``k`` (N/m or Nm/rad), eq. (1).
    threshold : float
        Settling band as a fraction of the step, in (0, 1).

    Returns
    -------
    PassiveDesign

    Raises
    ------
    ValueError
        For impossible parameters, a fractional delay or ``physical_damping = 0`` (no gains but
        zero are passive then).

    Examples
    --------
    The LWR joint of the paper (0.19 kg m^2, 1 kHz, d = 2) with 3.8 Nms/rad of damping
    (``delta = 0.02``, the edge of eq. (3)):

    >>> best = passive_design(rate_hz=1000.0, mass=0.19, delay_samples=2, physical_damping=3.8)
    >>> round(best.settling_samples), round(best.price_ratio)
    (139, 10)
    """
    period = 1.0 / rate_hz
    threshold = validate_threshold(threshold)
    p = normalize(period=period, mass=mass, delay_s=delay_samples * period,
                  physical_stiffness=physical_stiffness, physical_damping=physical_damping)
    if p.delta == 0.0:
        raise ValueError('no passive gains without physical damping: give the device '
                         'damping b > 0')
    plant = {'gamma': p.gamma, 'delta': p.delta, 'threshold': threshold}
    alpha, beta, cost = continuous_optimum(p.delay, **plant, passive=True)
    discrete = discrete_optimum(p.delay, **plant, seed=(alpha, beta), passive=True)
    stable_alpha, stable_beta, stable_cost = continuous_optimum(p.delay, **plant)
    stable = discrete_optimum(p.delay, **plant, seed=(stable_alpha, stable_beta))
    gains = denormalize(alpha, beta, period=period, mass=mass)
    at_discrete = denormalize(discrete.alpha, discrete.beta, period=period, mass=mass)
    limit = passive_limit(period=period, delay_samples=p.delay, physical_damping=physical_damping)
    return PassiveDesign(
        K_opt=gains.stiffness, B_opt=gains.damping, settling_samples=cost,
        settling_time_s=cost * period, K_discrete=at_discrete.stiffness,
        B_discrete=at_discrete.damping, discrete_settling_samples=discrete.discrete_cost,
        b_min=b_min(period=period, delay_samples=p.delay, stiffness=gains.stiffness,
                    damping=gains.damping),
        K_max_passive=limit.K_max_passive, B_at_K_max_passive=limit.B_at_K_max_passive,
        settling_samples_stable=stable_cost,
        discrete_settling_samples_stable=stable.discrete_cost,
        price_samples=cost - stable_cost, price_ratio=cost / stable_cost,
        discrete_price_samples=discrete.discrete_cost - stable.discrete_cost)
