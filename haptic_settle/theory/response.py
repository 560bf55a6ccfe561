"""Exact step response of the hybrid control loop of Fig. 2 (paper Sect. II).

Normalized model (Table I, time in sampling periods ``t/T``)::

    chi'' + delta chi' + gamma chi = 1 + u(t),      chi(0) = chi'(0) = 0,
    u_j = -(alpha chi_j + beta (chi_j - chi_{j-1}))  (virtual wall, sample j),

where the wall force ``u_j`` computed from sample ``j`` is held (ZOH) and acts on the
plant from ``j + d`` to ``j + 1 + d``.  With ``d = n + f`` (``n`` integer,
``0 <= f < 1``) the plant period ``[k, k + 1)`` sees ``u_{k-n}`` if ``f = 0``, and
otherwise ``u_{k-n-1}`` on ``[k, k + f)`` and ``u_{k-n}`` on ``[k + f, k + 1)``.
Each such sub-interval is integrated exactly with the plant's analytic solution
(:mod:`.plant`), so samples and intersample values are exact (no time stepping).

Relation to the paper's z-substitution: for rational ``d = p/q`` the paper runs the
system at ``q`` times the sampling rate, where the delay is ``p`` whole fast periods
and the wall output is held for ``q`` fast periods.  That fast-rate model is exact
for the hybrid system, and sampled every ``q`` fast periods it is this model: the
two ZOH sub-steps of lengths ``f`` and ``1 - f`` are the fast periods grouped by the
force acting on them.  Both give the same samples and the same poles (up to the
``z -> z^q`` change of variable); this module needs no common denominator ``q``.
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .plant import free_response, velocity_zero, zoh_normalized

__all__ = [
    'LoopSimulator', 'Segments', 'SubInterval', 'closed_loop_matrices',
    'discrete_step_response', 'extrema', 'hold_schedule', 'hold_segments', 'split_delay',
    'steady_state', 'step_response',
]

#: A fractional delay part closer than this to 0 or 1 counts as an integer delay.
_FRACTION_TOLERANCE = 1e-12


def split_delay(delay: float) -> tuple[int, float]:
    """Split the delay factor ``d = t_d / T`` (Table I) into ``(n, f)``, ``d = n + f``.

    Parameters
    ----------
    delay : float
        Delay factor ``d = t_d / T`` (sampling periods; >= 0, any real value).

    Returns
    -------
    n : int
        Whole sampling periods of the delay.
    f : float
        Fractional part in [0, 1); within 1e-12 of 0 or 1 it counts as 0.
    """
    try:
        delay = float(delay)
    except (TypeError, ValueError):
        raise ValueError(f'delay must be a number, got {delay!r}') from None
    if not np.isfinite(delay) or delay < 0.0:
        raise ValueError(f'delay factor d must be finite and >= 0, got {delay!r}')
    n = int(np.floor(delay))
    f = delay - n
    if f < _FRACTION_TOLERANCE:
        return n, 0.0
    if f > 1.0 - _FRACTION_TOLERANCE:
        return n + 1, 0.0
    return n, f


@dataclass(frozen=True)
class SubInterval:
    """Part ``[k + offset, k + offset + length)`` of plant period ``k`` with one force.

    The force acting there is ``1 + u_{k - lag}`` (unit step plus held wall force).
    """

    offset: float
    length: float
    lag: int


def hold_schedule(delay: float) -> tuple[SubInterval, ...]:
    """Return the sub-intervals of one plant period for delay factor ``d`` (Sect. II).

    Parameters
    ----------
    delay : float
        As in :func:`split_delay`.

    Returns
    -------
    tuple of SubInterval
        One part for integer ``d``, else two: ``[k, k + f)`` under ``u_{k-n-1}`` and
        ``[k + f, k + 1)`` under ``u_{k-n}``.
    """
    n, f = split_delay(delay)
    if f == 0.0:
        return (SubInterval(0.0, 1.0, n),)
    return (SubInterval(0.0, f, n + 1), SubInterval(f, 1.0 - f, n))


def steady_state(alpha: ArrayLike, *, gamma: float = 0.0) -> NDArray[np.float64]:
    """Return the final value of the step response, ``chi_inf = 1 / (alpha + gamma)``.

    Parameters
    ----------
    alpha : array_like
        Normalized virtual stiffness (Table I).
    gamma : float
        Normalized physical stiffness (Table I); >= 0.

    Returns
    -------
    ndarray
        ``chi_inf`` (the unit of the normalized force, Fig. 2); inf where ``alpha + gamma = 0``.
    """
    with np.errstate(divide='ignore'):
        return 1.0 / (np.asarray(alpha, dtype=float) + gamma)


@lru_cache(maxsize=64)
def _sub_step(gamma: float, delta: float, length: float
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ZOH ``(Phi, Gamma)`` of one hold of ``length`` periods (cached, read-only)."""
    phi, gam = zoh_normalized(length, gamma=gamma, delta=delta)
    phi.flags.writeable = gam.flags.writeable = False
    return phi, gam


def _check_gains(alpha: ArrayLike, beta: ArrayLike
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Broadcast the gains and refuse NaN or infinite values (any sign is allowed)."""
    alpha, beta = np.broadcast_arrays(np.asarray(alpha, dtype=float),
                                      np.asarray(beta, dtype=float))
    if np.any(~np.isfinite(alpha)) or np.any(~np.isfinite(beta)):
        raise ValueError('alpha and beta must be finite')
    return alpha, beta


def closed_loop_matrices(alpha: ArrayLike, beta: ArrayLike, delay: float, *,
                         gamma: float = 0.0, delta: float = 0.0
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the sampled closed loop ``z_{k+1} = A z_k + b`` of Fig. 2 (unit step).

    State ``z_k = [chi_k, chi'_k, chi_{k-1}, u_{k-1}, ..., u_{k-M}]`` (delay line of
    held wall forces, ``M`` = the largest lag of :func:`hold_schedule`), dimension
    ``n + 3`` for integer ``d = n`` and ``n + 4`` otherwise; minimal, so the
    eigenvalues of ``A`` are the closed-loop poles.  ``z_0 = 0``.

    Parameters
    ----------
    alpha, beta : array_like
        Normalized virtual stiffness and damping (Table I); broadcast together.
    delay : float
        Delay factor ``d = t_d / T`` (sampling periods; >= 0, any real value).
    gamma, delta : float
        Normalized physical stiffness and damping (Table I); >= 0.

    Returns
    -------
    A : ndarray, shape broadcast(alpha, beta).shape + (dim, dim)
        Transition of the state over one sampling period.
    b : ndarray, shape broadcast(alpha, beta).shape + (dim,)
        Effect of the unit step force over one sampling period.
    """
    alpha, beta = _check_gains(alpha, beta)
    schedule = hold_schedule(delay)
    memory = max(part.lag for part in schedule)
    dim = 3 + memory
    phi, _ = _sub_step(gamma, delta, 1.0)
    a = np.zeros(alpha.shape + (dim, dim))
    b = np.zeros(alpha.shape + (dim,))
    wall = np.zeros(alpha.shape + (dim,))  # u_k as a row acting on z_k
    wall[..., 0] = -(alpha + beta)
    wall[..., 2] = beta
    a[..., :2, :2] = phi
    for part in schedule:
        # Effect of the force held over this part on the state at the period's end.
        phi_rest, _ = _sub_step(gamma, delta, 1.0 - part.offset - part.length)
        _, gam_part = _sub_step(gamma, delta, part.length)
        kick = phi_rest @ gam_part
        row = wall if part.lag == 0 else np.eye(dim)[2 + part.lag]
        a[..., :2, :] += kick[:, None] * row[..., None, :]
        b[..., :2] += kick
    a[..., 2, 0] = 1.0
    if memory:
        a[..., 3, :] = wall
        for j in range(4, dim):
            a[..., j, j - 1] = 1.0
    return a, b


class LoopSimulator:
    """Batched sample-by-sample recursion of Fig. 2 for many gain pairs at once.

    Equivalent to iterating :func:`closed_loop_matrices`, but in O(1) work per point
    and period whatever the delay (the delay line is a ring buffer).  All points
    advance in lock step; :meth:`keep` drops points (active set).

    Parameters
    ----------
    alpha, beta : array_like, 1-D of equal length
        Normalized virtual stiffness and damping (Table I).
    delay, gamma, delta : float
        Delay factor ``d`` and the normalized physical stiffness and damping.
    """

    def __init__(self, alpha: ArrayLike, beta: ArrayLike, delay: float, *,
                 gamma: float = 0.0, delta: float = 0.0):
        alpha, beta = _check_gains(alpha, beta)
        self.alpha = alpha.ravel().copy()
        self.beta = beta.ravel().copy()
        self.schedule = hold_schedule(delay)
        self.memory = max(part.lag for part in self.schedule)
        self._maps = [_sub_step(gamma, delta, part.length) for part in self.schedule]
        size = self.alpha.size
        self.chi = np.zeros(size)
        self.velocity = np.zeros(size)
        self.chi_previous = np.zeros(size)
        self._forces = np.zeros((size, max(self.memory, 1)))
        self._count = 0  # periods stepped by this simulator (ring-buffer position)

    def keep(self, mask: NDArray[np.bool_]) -> None:
        """Keep only the points where ``mask`` is true.

        Parameters
        ----------
        mask : ndarray of bool
            One entry per point still simulated.
        """
        for name in ('alpha', 'beta', 'chi', 'velocity', 'chi_previous', '_forces'):
            setattr(self, name, getattr(self, name)[mask])

    def wall_force(self) -> NDArray[np.float64]:
        """Return the wall force ``u_k`` (Fig. 2) computed from the current sample.

        Returns
        -------
        ndarray
            ``u_k = -(alpha chi_k + beta (chi_k - chi_{k-1}))`` per point.
        """
        return -(self.alpha * self.chi + self.beta * (self.chi - self.chi_previous))

    def step(self) -> list[tuple[NDArray[np.float64], NDArray[np.float64],
                                 NDArray[np.float64]]]:
        """Advance one period; return ``(chi, chi', force)`` at the start of each part.

        Returns
        -------
        list of (chi, chi', force)
            One tuple of arrays (per point) for each part of :func:`hold_schedule`.
        """
        u_now = self.wall_force()
        parts = []
        chi, velocity = self.chi, self.velocity
        for part, (phi, gam) in zip(self.schedule, self._maps, strict=True):
            if part.lag == 0:
                force = 1.0 + u_now
            else:
                force = 1.0 + self._forces[:, (self._count - part.lag) % self.memory]
            parts.append((chi, velocity, force))
            chi, velocity = (phi[0, 0] * chi + phi[0, 1] * velocity + gam[0] * force,
                             phi[1, 0] * chi + phi[1, 1] * velocity + gam[1] * force)
        if self.memory:
            self._forces[:, self._count % self.memory] = u_now
        self._count += 1
        self.chi_previous, self.chi, self.velocity = self.chi, chi, velocity
        return parts


def discrete_step_response(alpha: ArrayLike, beta: ArrayLike, delay: float, n: int, *,
                           gamma: float = 0.0, delta: float = 0.0) -> NDArray[np.float64]:
    """Return the unit step response at the samples ``chi_k``, ``k = 0..n-1``.

    Exact (ZOH equivalent, Sect. III step 1).  Broadcasts over ``alpha`` and ``beta``:
    the result has shape ``broadcast(alpha, beta).shape + (n,)``.

    Parameters
    ----------
    alpha, beta : array_like
        Normalized virtual stiffness ``K T^2 / m`` and damping ``B T / m`` (Table I);
        broadcast together.
    delay : float
        Delay factor ``d`` (sampling periods).
    n : int
        Number of samples; >= 0.
    gamma, delta : float
        As in :func:`closed_loop_matrices`.

    Returns
    -------
    ndarray, shape broadcast(alpha, beta).shape + (n,)
        ``chi_k`` of the unit step response (Fig. 2 scaling).
    """
    alpha, beta = _check_gains(alpha, beta)
    if n < 0:
        raise ValueError(f'n must be >= 0, got {n!r}')
    simulator = LoopSimulator(alpha.ravel(), beta.ravel(), delay, gamma=gamma, delta=delta)
    samples = np.empty((alpha.size, n))
    for k in range(n):
        samples[:, k] = simulator.chi
        simulator.step()
    return samples.reshape(alpha.shape + (n,))


@dataclass(frozen=True)
class Segments:
    """The holds of one step response, in time order.

    On ``[start, start + length)`` the force ``force`` (unit step plus wall force) is
    constant; ``chi`` and ``velocity`` are the plant state at ``start``.
    """

    start: NDArray[np.float64]
    length: NDArray[np.float64]
    chi: NDArray[np.float64]
    velocity: NDArray[np.float64]
    force: NDArray[np.float64]


def hold_segments(alpha: float, beta: float, delay: float, periods: int, *,
                  gamma: float = 0.0, delta: float = 0.0) -> Segments:
    """Return the holds of the first ``periods`` sampling periods, in time order.

    Iterates :func:`closed_loop_matrices` (one matrix-vector product per period) and
    maps the states to the start of every hold with the sub-step ZOH.

    Parameters
    ----------
    alpha, beta, delay : float
        The gains and the delay factor, as in :func:`closed_loop_matrices`.
    periods : int
        Number of sampling periods.
    gamma, delta : float
        As in :func:`closed_loop_matrices`.

    Returns
    -------
    Segments
        Start (periods), length, plant state and held force of every hold.
    """
    a, b = closed_loop_matrices(alpha, beta, delay, gamma=gamma, delta=delta)
    states = np.empty((periods, b.size))
    z = np.zeros(b.size)
    for k in range(periods):
        states[k] = z
        z = a @ z + b
    schedule = hold_schedule(delay)
    chi, velocity, force = [], [], []
    x = states[:, :2].T
    wall = -(alpha + beta) * states[:, 0] + beta * states[:, 2]
    for part in schedule:
        held = 1.0 + (wall if part.lag == 0 else states[:, 2 + part.lag])
        chi.append(x[0])
        velocity.append(x[1])
        force.append(held)
        phi, gam = _sub_step(gamma, delta, part.length)
        x = phi @ x + gam[:, None] * held
    offsets = np.array([part.offset for part in schedule])
    lengths = np.array([part.length for part in schedule])
    start = (np.arange(periods)[:, None] + offsets).ravel()
    return Segments(start, np.tile(lengths, periods), *(np.stack(q, axis=1).ravel()
                                                        for q in (chi, velocity, force)))


def step_response(alpha: float, beta: float, delay: float, t: ArrayLike, *,
                  gamma: float = 0.0, delta: float = 0.0) -> NDArray[np.float64]:
    """Return the continuous unit step response ``chi(t)`` at times ``t >= 0`` (periods).

    Exact between the samples: the plant's analytic solution under the held force
    (:func:`.plant.free_response`) on every hold of :func:`hold_segments`.

    Parameters
    ----------
    alpha, beta, delay : float
        The gains and the delay factor, as in :func:`closed_loop_matrices`.
    t : array_like
        Times in sampling periods (``t/T``); >= 0.
    gamma, delta : float
        As in :func:`closed_loop_matrices`.

    Returns
    -------
    ndarray
        ``chi(t)``, the shape of ``t``.
    """
    t = np.asarray(t, dtype=float)
    if np.any(~np.isfinite(t)) or np.any(t < 0.0):
        raise ValueError('times must be finite and >= 0')
    periods = int(np.floor(t.max())) + 1 if t.size else 0
    segments = hold_segments(alpha, beta, delay, periods, gamma=gamma, delta=delta)
    index = np.searchsorted(segments.start, t, side='right') - 1
    basis = free_response(t - segments.start[index], gamma=gamma, delta=delta)
    return (basis.p11 * segments.chi[index] + basis.p12 * segments.velocity[index]
            + basis.g1 * segments.force[index])


def extrema(alpha: float, beta: float, delay: float, periods: int, *, gamma: float = 0.0,
            delta: float = 0.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return times and values of all local extrema of ``chi(t)`` in the first periods.

    Exact: the zeros of the velocity inside every hold in closed form
    (:func:`.plant.velocity_zero`), e.g. the band-touching points of Fig. 6.

    Parameters
    ----------
    alpha, beta, delay : float
        The gains and the delay factor, as in :func:`closed_loop_matrices`.
    periods : int
        Number of sampling periods searched.
    gamma, delta : float
        As in :func:`closed_loop_matrices`.

    Returns
    -------
    times : ndarray
        Times of the extrema in sampling periods, increasing.
    values : ndarray
        ``chi`` at those times.
    """
    segments = hold_segments(alpha, beta, delay, periods, gamma=gamma, delta=delta)
    acceleration = segments.force - delta * segments.velocity - gamma * segments.chi
    peak = velocity_zero(segments.velocity, acceleration, gamma=gamma, delta=delta)
    inside = peak < segments.length
    s = peak[inside]
    basis = free_response(s, gamma=gamma, delta=delta)
    chi = (basis.p11 * segments.chi[inside] + basis.p12 * segments.velocity[inside]
           + basis.g1 * segments.force[inside])
    return segments.start[inside] + s, chi
