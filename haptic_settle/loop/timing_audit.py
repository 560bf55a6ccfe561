"""Per-tick timing truth of one trial: which command the joint applied at each tick.

docs/CONTRACT.md, Stamps: state ``j`` is stamped ``t0 + j T``, the command stamped
``s`` answers state ``s`` and the driver applies it over ``[s + d, s + d + 1)``, ``d`` the
nominal total delay (intrinsic + added).  The paper's loop (Sect. II, eq. (1), Fig. 2)
is that loop with a *constant* ``d``; a real-time loop may hold an older command (a
late command), skip one (a burst after a stall) or apply one early.  This module finds
out, per tick ``j`` from the excitation on, the lag ``L_j`` of the command applied over
``[j, j + 1)`` (``command[j - L_j]``), from

- ``effort`` (source ``'effort'``): ``joint_states.effort`` when the driver reports
  the applied or measured torque (the mock: exactly; ros2_control effort state
  interfaces and torque sensors: approximately), or else
- the momentum balance (source ``'momentum'``, when no effort is reported): over one
  tick of the hybrid system (``k = 0``, Sect. VI.B) ``v_{j+1} = p v_j + g u_j`` holds
  exactly (:func:`_momentum_torque`); ``I`` and ``b`` are given or fitted to the
  commands of the constant lag that explains the most ticks.  It takes the reported
  velocities; the positions enter only through them (so position noise does not).

A reported effort is first mapped onto the commands' scale (gain and offset of a
measured torque, fitted on the best constant lag; none for the mock).  The applied
torque is matched against the commands with a tolerance derived from the data:
``TOLERANCE_SIGMAS`` robust standard deviations of the residual of the best constant
lag (zero for the exact mock, so the floor of float rounding applies).  A tick
whose torque matches the nominal command is on time (also when neighbouring commands
are equal within the tolerance: then what was applied is indistinguishable from the
nominal torque); otherwise the closest matching lag wins.  A tick of a braked joint
(zero torque, held still) is counted apart: the driver's ``driver_status`` says why.

Pure numpy; used online (the experiment, when a trial ends) and offline (the analysis).
"""

from __future__ import annotations

import math

from haptic_settle.records.timing import BRAKED, TrialTiming, UNKNOWN, UNMATCHED
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['EXTRA_LAG_TICKS', 'TOLERANCE_SIGMAS', 'audit_ticks', 'audit_trial']

#: Lags searched beyond the nominal delay, in ticks (a command held that long is found).
EXTRA_LAG_TICKS = 8
#: Matching tolerance in robust standard deviations of the applied-torque residual.
TOLERANCE_SIGMAS = 6.0
#: Relative floor of the tolerance (float rounding of the torque on its way), of max |command|.
RELATIVE_FLOOR = 1e-9
#: Rounds of the outlier-resistant least squares of the momentum balance, per lag.
FIT_ROUNDS = 12
#: Refits of the momentum balance with each tick's best-fitting lag.
REFINEMENTS = 4


def _lagged(command: NDArray[np.float64], start: int, stop: int, lags: int) -> NDArray:
    """``out[i, L] = command[start + i - L]`` (NaN before the first command)."""
    index = np.arange(start, stop)[:, None] - np.arange(lags + 1)[None, :]
    out = np.full(index.shape, np.nan)
    inside = (index >= 0) & (index < command.size)
    out[inside] = command[index[inside]]
    return out


def _momentum_torque(velocity, command, start, delay, period, inertia, damping):
    """Torque over each tick from the momentum balance; ``I``, ``b`` fitted if not given.

    The exact one-tick balance of ``I theta'' + b theta' = u`` under a held torque:
    ``v_{j+1} = p v_j + g u_j`` with ``p = exp(-b T / I)``, ``g = (1 - p) / b`` (``T / I``
    for ``b = 0``), i.e. ``u_j = (v_{j+1} - v_j) / g + b v_j`` -- linear in ``1 / g``
    and ``b``, the reported velocities only (position noise does not enter).
    """
    dv = velocity[1:] - velocity[:-1]
    v = velocity[:-1]
    if inertia is None:
        inverse_gain, damping = _fit_plant(dv, v, command, start, delay)
    else:
        damping = damping or 0.0
        decay = math.exp(-damping * period / inertia)
        inverse_gain = damping / (1.0 - decay) if damping else inertia / period
    return inverse_gain * dv + damping * v


def _fit_plant(dv, v, command, start, delay):
    """``(1 / g, b)`` of ``u_j = dv_j / g + b v_j`` from the excitation on, best constant lag.

    Each lag is fitted by least squares on the ticks within half the largest residual of
    the previous fit (at most ``FIT_ROUNDS`` times, until every tick used is within
    ``TOLERANCE_SIGMAS`` robust sigmas): a tick that applied another lag must not bend
    the fit.  From each lag's fit each tick takes the lag its torque fits best and all are
    refitted (:func:`_refine`); the fit closest to explaining every tick wins.  NaN, NaN
    without the data.
    """
    lagged = _lagged(command, 0, dv.size, delay + EXTRA_LAG_TICKS)
    floor = RELATIVE_FLOOR * float(np.nanmax(np.abs(lagged), initial=0.0)) + 1e-300
    base = np.isfinite(dv) & np.isfinite(v)
    base[:start] = False
    candidates = []
    for torque in lagged.T:
        usable = base & np.isfinite(torque)
        use, solution = usable, (math.nan, math.nan)
        for _ in range(FIT_ROUNDS):
            solution = _solve(dv[use], v[use], torque[use])
            residual = np.abs(solution[0] * dv + solution[1] * v - torque)
            largest = float(residual[use].max(initial=0.0))
            limit = TOLERANCE_SIGMAS * float(np.median(residual[use])) / 0.6745 + floor
            if largest <= limit:
                break
            use = usable & (residual <= max(0.5 * largest, limit))
        candidates.append(_refine(solution, dv, v, lagged, base))
    return min(candidates, key=lambda fit: fit[2])[:2]


def _refine(solution, dv, v, lagged, base) -> tuple[float, float, float]:
    """Let each tick take the lag its torque fits best and refit, ``REFINEMENTS`` times.

    Returns ``(1 / g, b, score)``, the score being the sum over the ticks of the distance
    to the closest command: zero for the true plant whatever lag each tick applied.
    """
    best = (math.nan, math.nan, math.inf)
    rows = np.arange(dv.size)
    for _ in range(REFINEMENTS + 1):
        distance = np.abs((solution[0] * dv + solution[1] * v)[:, None] - lagged)
        distance[~np.isfinite(distance)] = np.inf
        closest = np.argmin(distance, axis=1)
        nearest = distance[rows, closest]
        use = base & np.isfinite(nearest)
        score = float(nearest[use].sum()) if use.any() else math.inf
        if not score < best[2]:
            break
        best = (float(solution[0]), float(solution[1]), score)
        chosen = lagged[rows, closest]
        solution = _solve(dv[use], v[use], chosen[use])
    return best


def _solve(x1: NDArray, x2: NDArray, y: NDArray) -> tuple[float, float]:
    """Least squares ``y = a x1 + b x2`` (normal equations; ``b = 0`` if ``x2`` is null)."""
    s11, s12, s22 = float(x1 @ x1), float(x1 @ x2), float(x2 @ x2)
    r1, r2 = float(x1 @ y), float(x2 @ y)
    determinant = s11 * s22 - s12 * s12
    if x1.size >= 3 and determinant > 1e-12 * s11 * s22:
        return (r1 * s22 - r2 * s12) / determinant, (s11 * r2 - s12 * r1) / determinant
    return (r1 / s11 if s11 > 0 else math.nan), 0.0


def _best_column(distance: NDArray, floor: float) -> tuple[int, float]:
    """Return the constant lag that explains the most ticks and its residual's robust sigma.

    ``distance[i, L]`` is ``|applied - command|`` at tick ``i`` for lag ``L``.  The quiet
    ticks (the settled tail) fit every lag about equally, so the lag is chosen by the count
    of ticks within ``TOLERANCE_SIGMAS`` sigmas of the best-fitting lag's median, not by
    a median (ties: the smaller median).
    """
    finite = np.isfinite(distance)
    medians = np.array([np.median(col[ok]) if ok.any() else np.inf
                        for col, ok in zip(distance.T, finite.T, strict=True)])
    if not np.isfinite(medians).any():
        return 0, 0.0
    limit = TOLERANCE_SIGMAS * float(medians.min()) / 0.6745 + floor
    inliers = np.count_nonzero(finite & (distance <= limit), axis=0)
    best = int(np.lexsort((medians, -inliers))[0])
    return best, float(medians[best]) / 0.6745


def audit_ticks(position: ArrayLike, velocity: ArrayLike, effort: ArrayLike,
                command: ArrayLike, *, start: int, delay_ticks: int, period: float,
                inertia: float | None = None, damping: float | None = None) -> TrialTiming:
    """Audit ticks ``start, ..., end`` of arrays aligned one element per tick.

    Parameters
    ----------
    position, velocity, effort : array_like
        ``joint_states`` at each tick: rad, rad/s, torque over ``[j, j + 1)`` in Nm
        (NaN: missing; all NaN effort: use the momentum balance).
    command : array_like
        The command (Nm) stamped with each tick (NaN: missing).  Elements before
        ``start`` must hold the commands up to ``delay_ticks + EXTRA_LAG_TICKS`` older.
    start : int
        Index of the excitation command ``s_e`` (docs/CONTRACT.md, Stamps); audited to the end.
    delay_ticks : int
        Nominal total loop delay ``d`` (intrinsic + added), ticks.
    period : float
        Sampling period ``T`` in s (for the momentum balance).
    inertia, damping : float, optional
        ``I`` (kg m^2) and ``b`` (Nms/rad) for the momentum balance; fitted when None.
    """
    position, velocity, effort, command = (np.asarray(a, dtype=np.float64) for a in
                                           (position, velocity, effort, command))
    size = position.size
    if not 0 <= start < size or delay_ticks < 0:
        raise ValueError(f'start {start} must index the arrays (size {size}) and '
                         f'delay_ticks {delay_ticks} must be >= 0')
    lagged = _lagged(command, start, size, delay_ticks + EXTRA_LAG_TICKS)
    if np.isfinite(effort[start:]).any():
        source, applied = 'effort', effort[start:]
    else:
        source = 'momentum'
        applied = np.full(size, np.nan)
        applied[:-1] = _momentum_torque(velocity, command, start, delay_ticks, period,
                                        inertia, damping)
        applied = applied[start:]
    # Braked (mock_joint): exactly zero torque, the velocity held at exactly zero.
    following = np.append(velocity[start + 1:], velocity[-1])  # the last: its own
    held = (applied == 0.0) & (velocity[start:] == 0.0) & (following == 0.0)
    if source == 'effort':
        applied = _calibrated(applied, lagged, held)
    residual = applied[:, None] - lagged
    tolerance = _tolerance(residual[~held], command)
    return TrialTiming(delay_ticks, source, tolerance, start,
                       _classify(residual, tolerance, delay_ticks, applied, held))


def _calibrated(effort: NDArray, lagged: NDArray, held: NDArray) -> NDArray:
    """``(effort - c) / a``, with ``effort = a u + c`` fitted on the best constant lag.

    A measured torque (ros2_control effort state interface, torque sensor) may carry a
    gain and an offset; the fit skips the ticks it does not explain (another lag) like
    the momentum balance does.  The mock's applied torque gives ``a = 1``, ``c = 0``.
    """
    best, _ = _best_column(np.abs(effort[:, None] - lagged)[~held], 0.0)
    torque = lagged[:, best]
    use = np.isfinite(effort) & np.isfinite(torque) & ~held
    ones = np.ones(effort.size)
    floor = RELATIVE_FLOOR * float(np.nanmax(np.abs(torque), initial=0.0)) + 1e-300
    gain, offset = 1.0, 0.0
    for _ in range(FIT_ROUNDS):
        if np.count_nonzero(use) < 3:
            return effort
        gain, offset = _solve(torque[use], ones[use], effort[use])
        residual = np.abs(gain * torque + offset - effort)
        largest = float(residual[use].max())
        limit = TOLERANCE_SIGMAS * float(np.median(residual[use])) / 0.6745 + floor
        if largest <= limit:
            break
        use = np.isfinite(residual) & ~held & (residual <= max(0.5 * largest, limit))
    if not (math.isfinite(gain) and gain > 0.0 and math.isfinite(offset)):
        return effort
    return (effort - offset) / gain


def _tolerance(residual: NDArray, command: NDArray) -> float:
    """``TOLERANCE_SIGMAS`` robust sigmas of the best constant lag's residual, with a floor."""
    floor = RELATIVE_FLOOR * float(np.nanmax(np.abs(command), initial=0.0)) + 1e-12
    _, sigma = _best_column(np.abs(residual), floor)
    return max(TOLERANCE_SIGMAS * sigma, floor)


def _classify(residual: NDArray, tolerance: float, delay: int, applied: NDArray,
              held: NDArray) -> NDArray[np.int64]:
    """Lag per tick: nominal if it matches, else the closest match, else a code."""
    distance = np.abs(residual)
    match = distance <= tolerance
    # Closest match, ties broken toward the nominal lag.
    penalty = np.where(match, distance, np.inf) + 1e-15 * np.abs(np.arange(match.shape[1])
                                                                 - delay)
    lags = np.argmin(penalty, axis=1).astype(np.int64)
    lags[match[:, delay]] = delay
    lags[~match.any(axis=1)] = UNMATCHED
    lags[held & ~match[:, delay]] = BRAKED
    # Without the nominal command (not recorded) a tick cannot be told on time or not.
    lags[~np.isfinite(applied) | ~np.isfinite(residual[:, delay])] = UNKNOWN
    return lags


def audit_trial(state_stamps_ns: ArrayLike, position: ArrayLike, velocity: ArrayLike,
                effort: ArrayLike, command_stamps_ns: ArrayLike, command: ArrayLike, *,
                excitation_ns: int, delay_ticks: int, period: float,
                inertia: float | None = None, damping: float | None = None) -> TrialTiming:
    """Audit one trial from the raw streams (what the experiment's runner holds).

    Parameters
    ----------
    state_stamps_ns, position, velocity, effort : array_like
        Every ``joint_states`` sample from at least ``delay_ticks + EXTRA_LAG_TICKS``
        ticks before the excitation to the trial's end: header stamp (int ns), rad,
        rad/s, applied torque (Nm; NaN if the driver reports none).
    command_stamps_ns, command : array_like
        Every ``joint_command`` over the same span: header stamp (int ns, the stamp of
        the state it answers) and torque (Nm).
    excitation_ns : int
        Stamp of the first command with the excitation, ``s_e`` (docs/CONTRACT.md, Stamps: the step
        onset is ``n0 = s_e + d``); the audit runs from it to the last state.
    delay_ticks, period, inertia, damping
        As in :func:`audit_ticks`.

    Ticks are ``round((stamp - excitation_ns) / T)``; a repeated stamp keeps its last
    sample, a missing one is NaN (counted in ``unknown_ticks``).
    """
    period_ns = period * 1e9
    stamps = np.asarray(state_stamps_ns, dtype=np.int64)
    command_stamps = np.asarray(command_stamps_ns, dtype=np.int64)
    if not stamps.size:
        raise ValueError('no joint_states sample to audit')
    first = int(min(stamps.min(), command_stamps.min(initial=stamps.min())))
    first_tick = round((first - excitation_ns) / period_ns)
    ticks = np.rint((stamps - excitation_ns) / period_ns).astype(np.int64) - first_tick
    size = int(ticks.max()) + 1
    columns = []
    for index, values in ((ticks, position), (ticks, velocity), (ticks, effort)):
        column = np.full(size, np.nan)
        column[index] = np.asarray(values, dtype=np.float64)
        columns.append(column)
    command_ticks = np.rint((command_stamps - excitation_ns) / period_ns).astype(np.int64)
    command_ticks -= first_tick
    keep = (command_ticks >= 0) & (command_ticks < size)
    command_column = np.full(size, np.nan)
    command_column[command_ticks[keep]] = np.asarray(command, dtype=np.float64)[keep]
    return audit_ticks(*columns, command_column, start=-first_tick, delay_ticks=delay_ticks,
                       period=period, inertia=inertia, damping=damping)
