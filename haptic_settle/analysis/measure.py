"""Per-trial measurements: the discrete settling cost and the plant as the controller sees it.

For one :class:`~haptic_settle.analysis.trials.TrialData` (Sect. VI.B, VI.D):

- ``C*`` of the sampled response (``theory.settling.discrete_settling_cost``): samples
  from the onset ``n0``, initial ``theta_{n0}``, final ``setpoint + tau0 / K``;
- the excitation command ``s_e``: the last command before the onset that jumps by
  ``tau0`` (docs/CONTRACT.md, Stamps: the first command carrying the new excitation);
- the loop delay from the stamps: the lag ``L`` for which the applied torque
  ``joint_states.effort[j]`` equals the command stamped ``j - L``;
- the loop delay from the step onset: the first tick whose acceleration (second
  difference of the position) changes after ``s_e`` is ``n0 + 1``, so ``d = n0 - s_e``;
- the loop timing (:func:`haptic_settle.loop.timing_audit.audit_ticks`): which command
  the joint applied at each tick from the excitation on; a trial with any tick at
  another than the nominal delay is ``disturbed``;
- the momentum balance of the response (``k = 0``, as in the paper): over each window
  ``[a, b]`` of the hybrid system ``I (v_b - v_a) = T sum_{a <= j < b} (u_j - F s_j) - b
  (theta_b - theta_a)`` holds exactly (the integral of the held torque is ``T`` times the
  sum), a linear equation in the inertia ``I``, the physical damping ``b`` and the
  Coulomb friction torque ``F``, with ``s_j`` the sign of the velocity over tick ``j``.
  It is known where the velocity has one sign at both ends of the tick (under a held
  torque the velocity is monotonic within it, so it does not cross zero) and is further
  from zero there than it changes over the tick: a tick that ends near a stop is not
  known, for a joint stops there, or a soft friction model (MuJoCo's dry friction, its
  integrator's intermediate stages) gives less than ``F`` near zero velocity; nor is a
  joint that creeps (:data:`CREEP_SHARE`).  The
  windows leave out the ticks that stop, stick or reverse (friction's torque there is
  not ``F``).
"""

from __future__ import annotations

import math

from haptic_settle.analysis.trials import TrialData
from haptic_settle.loop.timing_audit import audit_ticks
from haptic_settle.records.measurement import TrialMeasurement
from haptic_settle.records.timing import TrialTiming
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory.settling import discrete_settling_cost
import numpy as np
from numpy.typing import NDArray

__all__ = ['MOMENTUM_WINDOW', 'measure_trial']

#: Ticks per window of the momentum balance (Sect. VI.B, conservation of momentum).
MOMENTUM_WINDOW = 10
#: A joint slower than this share of its response's largest speed creeps rather than
#: slides: a soft friction model holds it so (MuJoCo's dry friction: by 1e-6 of its free
#: motion), with less than ``F``.
CREEP_SHARE = 0.01
#: Largest loop delay searched, in ticks (the pre-onset part of a trial is longer).
MAX_DELAY_TICKS = 48
#: A command jump of at least this share of ``tau0`` marks the excitation.
_JUMP_SHARE = 0.5
#: The acceleration has "changed" when it moved by this share of its first step.
_ONSET_SHARE = 0.05


def _number(value, default=math.nan) -> float:
    """Return ``value`` as a float if it is a number (not a bool), else ``default``."""
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) \
        else default


def trial_settling_cost(data: TrialData, threshold: float) -> float:
    """``C*`` of the sampled response; ``final = setpoint + tau0 / K`` (docs/CONTRACT.md, Stamps).

    NaN without samples at the onset, inf without a usable ``K`` (> 0) or ``tau0``.

    Parameters
    ----------
    data : TrialData
        The trial's samples and event.
    threshold : float
        Settling band as a fraction of the step, in (0, 1).

    Returns
    -------
    float
        ``C*`` in samples.
    """
    event = data.event
    stiffness, tau0 = _number(event.get('K')), _number(event.get('tau0'))
    setpoint = _number(event.get('setpoint'), 0.0)
    response = data.response
    if not response.size or math.isnan(response[0]):
        return math.nan
    if not stiffness > 0.0 or math.isnan(tau0):
        return math.inf
    # Samples missing at the end are dropped; a missing one inside counts as outside
    # the band (never a cost lower than the samples prove).
    recorded = response[:int(np.flatnonzero(~np.isnan(response))[-1]) + 1]
    return float(discrete_settling_cost(recorded, response[0], setpoint + tau0 / stiffness,
                                        threshold=threshold))


def excitation_index(command: NDArray[np.float64], tau0: float, onset: int) -> int | None:
    """Index of the command that first carries the excitation: the last ``tau0`` jump <= onset.

    Parameters
    ----------
    command : ndarray
        Commanded torques per tick (Nm).
    tau0 : float
        The excitation torque step (Nm).
    onset : int
        Index of the step onset.

    Returns
    -------
    int or None
        The index ``s_e``; None without a jump.
    """
    if not tau0:
        return None
    jumps = np.diff(command[:onset + 1]) * math.copysign(1.0, tau0)
    found = np.flatnonzero(jumps >= _JUMP_SHARE * abs(tau0))
    return int(found[-1]) + 1 if found.size else None


def delay_from_stamps(effort: NDArray[np.float64], command: NDArray[np.float64], start: int
                      ) -> int | None:
    """Lag ``L`` minimizing ``mean |effort[j] - command[j - L]|`` from the excitation on.

    ``start`` is the excitation command ``s_e``; the window ``[s_e, s_e + 2 L_max]``
    holds the applied step for every lag searched, which is what tells them apart.

    Parameters
    ----------
    effort, command : ndarray
        Applied and commanded torques per tick (Nm).
    start : int
        Index of the excitation command ``s_e``.

    Returns
    -------
    int or None
        The loop delay in ticks; None without samples.
    """
    stop = min(effort.size, start + 2 * MAX_DELAY_TICKS + 2)
    best, best_error = None, math.inf
    for lag in range(min(MAX_DELAY_TICKS, start) + 1):
        difference = np.abs(effort[start:stop] - command[start - lag:stop - lag])
        difference = difference[~np.isnan(difference)]
        if difference.size:
            error = float(difference.mean())
            if error < best_error:
                best, best_error = lag, error
    return best


def delay_from_onset(position: NDArray[np.float64], excitation: int) -> int | None:
    """``n0 - s_e``, ``n0 + 1`` being the first tick whose acceleration changes after ``s_e``.

    Parameters
    ----------
    position : ndarray
        Positions per tick (rad).
    excitation : int
        Index of the excitation command ``s_e``.

    Returns
    -------
    int or None
        The loop delay in ticks; None if the acceleration before ``s_e`` varies by
        ``_ONSET_SHARE`` of the step's or more (noise, or a joint already moving: unstable
        gains diverge from any rest residual between the gain change and the step).
    """
    acceleration = np.full(position.size, np.nan)
    acceleration[2:] = np.diff(position, 2)  # acceleration[k] uses theta_{k-2..k}
    before = acceleration[max(2, excitation - 16):excitation + 1]
    before = before[~np.isnan(before)]
    if not before.size:
        return None
    after = acceleration[excitation + 1:excitation + MAX_DELAY_TICKS + 3] - np.median(before)
    noise = float(np.max(np.abs(before - np.median(before))))
    scale = float(np.nanmax(np.abs(after))) if np.any(~np.isnan(after)) else 0.0
    if not noise < _ONSET_SHARE * scale:
        return None
    changed = np.flatnonzero(np.abs(after) > max(_ONSET_SHARE * scale, 3.0 * noise))
    return int(changed[0]) if changed.size else None  # (excitation + 1 + i) - 1 - excitation


def momentum_equations(data: TrialData, window: int = MOMENTUM_WINDOW
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rows ``[v_b - v_a, theta_b - theta_a, T sum s]`` and right sides ``T sum u``.

    Windows of the response from the onset on, over the ticks whose friction torque is
    known to be ``F s_j`` (module docstring).  Each run of such ticks is cut into windows
    of at most ``window`` ticks; a tick with a sample missing is in none.

    Parameters
    ----------
    data : TrialData
        The trial's samples.
    window : int
        Ticks per equation, at most.

    Returns
    -------
    rows : ndarray, shape (n, 3)
        ``[v_b - v_a, theta_b - theta_a, T sum_{a <= j < b} s_j]`` (rad/s, rad, s), so that
        ``rows @ [I, b, F]`` is the impulse.
    impulse : ndarray, shape (n,)
        ``T sum u`` over each window (Nms).
    """
    start = data.onset
    velocity, position = data.velocity[start:], data.position[start:]
    effort = data.effort[start:]
    if velocity.size < 2:
        return np.zeros((0, 3)), np.zeros(0)
    # NaN compares False: a tick with a missing velocity is not known.
    floor = CREEP_SHARE * np.nanmax(np.abs(velocity), initial=0.0)
    change = np.maximum(np.abs(np.diff(velocity)), floor)
    sign = np.sign(velocity[1:])
    known = ((np.sign(velocity[:-1]) == sign) & (np.abs(velocity[:-1]) >= change)
             & (np.abs(velocity[1:]) >= change))
    known &= np.isfinite(effort[:-1]) & np.isfinite(position[:-1]) & np.isfinite(position[1:])
    ticks = np.flatnonzero(known)
    if not ticks.size:
        return np.zeros((0, 3)), np.zeros(0)
    first = np.diff(ticks, prepend=ticks[0] - 2) != 1        # the first tick of each run
    offset = ticks - ticks[first][np.cumsum(first) - 1]
    cuts = np.flatnonzero(first | (offset % window == 0))     # each window's first tick
    a = ticks[cuts]
    b = ticks[np.append(cuts[1:], ticks.size) - 1] + 1
    impulse = data.period * np.add.reduceat(effort[ticks], cuts)
    friction = data.period * np.add.reduceat(sign[ticks], cuts)
    rows = np.column_stack((velocity[b] - velocity[a], position[b] - position[a], friction))
    return rows, impulse


def measure_trial(data: TrialData, threshold: float | None = None) -> TrialMeasurement:
    """Measure one trial; ``threshold`` defaults to the trial's own (else 2 %).

    Parameters
    ----------
    data : TrialData
        The trial's samples and event.
    threshold : float, optional
        Settling band as a fraction of the step.

    Returns
    -------
    TrialMeasurement
        Cost, delays and the trial's share of the plant estimate.
    """
    event = data.event
    if threshold is None:
        threshold = _number(event.get('threshold'), 0.02)
    verdict = str(event.get('verdict', 'unknown'))
    cost = trial_settling_cost(data, threshold)
    excitation = excitation_index(data.command, _number(event.get('tau0'), 0.0), data.onset)
    delay_stamps = delay_onset = None
    if excitation is not None:
        delay_stamps = delay_from_stamps(data.effort, data.command, excitation)
        delay_onset = delay_from_onset(data.position, excitation)
    elif not np.any(np.isfinite(data.command)):
        # No stamped commands (none recorded, or Float64MultiArray): the excitation is the
        # onset minus the delay the event names (docs/CONTRACT.md, The trials topic,
        # intrinsic_delay_ticks), and the positions tell where the step really began.
        nominal = _nominal_delay(event)
        if nominal is not None and data.onset >= nominal:
            delay_onset = delay_from_onset(data.position, data.onset - nominal)
    gram, rhs = np.zeros((3, 3)), np.zeros(3)
    inertia = physical_damping = friction = None
    if verdict in (Verdict.SETTLED, Verdict.STUCK):
        rows, impulse = momentum_equations(data)
        if rows.shape[0] >= 3:
            gram, rhs = rows.T @ rows, rows.T @ impulse
            solution, _, rank, _ = np.linalg.lstsq(rows, impulse, rcond=None)
            if rank == 3:
                inertia, physical_damping, friction = (float(x) for x in solution)
    recorded = event.get('Cstar')
    timing = trial_timing(data, excitation, delay_stamps)
    return TrialMeasurement(
        trial=int(_number(event.get('trial'), -1)), stiffness=_number(event.get('K')),
        damping=_number(event.get('B')),
        added_delay_ticks=int(_number(event.get('added_delay_ticks'), 0)), verdict=verdict,
        threshold=threshold, Cstar=cost,
        Cstar_recorded=float(recorded) if isinstance(recorded, (int, float)) else None,
        excitation_tick=None if excitation is None else data.first_tick + excitation,
        delay_stamps=delay_stamps, delay_onset=delay_onset, inertia=inertia,
        physical_damping=physical_damping, coulomb_friction=friction, gram=gram, rhs=rhs,
        missing=data.missing, timing=timing, samples=int(data.response.size))


def trial_timing(data: TrialData, excitation: int | None, delay_stamps: int | None
                 ) -> TrialTiming | None:
    """Audit the ticks from the excitation on at the nominal delay (docs/CONTRACT.md, Stamps).

    The nominal delay is the event's ``intrinsic_delay_ticks + added_delay_ticks``, or
    the delay from the stamps when the intrinsic one is unknown; the excitation is the
    command jump, else the onset minus that delay.  None: nothing to audit.
    """
    nominal = _nominal_delay(data.event)
    if nominal is None or type(data.event.get('intrinsic_delay_ticks')) is not int:
        nominal = delay_stamps
    start = excitation if excitation is not None else (
        None if nominal is None else data.onset - nominal)
    if nominal is None or start is None or not 0 <= start < data.position.size:
        return None
    return audit_ticks(data.position, data.velocity, data.effort, data.command, start=start,
                       delay_ticks=nominal, period=data.period)


def _nominal_delay(event: dict) -> int | None:
    """Return ``intrinsic_delay_ticks + added_delay_ticks`` of a trial event (intrinsic 0 if null).

    docs/CONTRACT.md, The trials topic: with ``intrinsic_delay_ticks`` null the onset is
    ``s_e + added_delay_ticks``.  None when the added delay is not a finite number.
    """
    added = _number(event.get('added_delay_ticks'), 0.0)
    intrinsic = event.get('intrinsic_delay_ticks')
    if not math.isfinite(added):
        return None
    if isinstance(intrinsic, int) and not isinstance(intrinsic, bool):
        return intrinsic + int(added)
    return int(added)
