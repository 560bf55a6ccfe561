"""Energy observer of a trial: what the wall absorbs, what the device dissipates, exactly.

The time-domain passivity observer of Hannaford and Ryu (2002), exact under the
zero-order hold of the loop (docs/CONTRACT.md, Stamps: ``joint_states.effort[k]`` is the
torque ``tau_k`` applied over ``[k, k + 1)``).  From the onset ``n0`` of a step ``tau0``
(or any excitation ``e_k``, held like the torque):

- the wall.  Its torque ``tau_k - e_k`` is constant over each period, so its work on the
  joint there is ``(tau_k - e_k) (theta_{k+1} - theta_k)`` exactly, whatever the joint
  does between the samples; the energy the wall absorbs is

      E(n) = -sum_{n0 <= k < n} (tau_k - e_k) (theta_{k+1} - theta_k)    (J).

  At the onset the wall is relaxed (the joint rests at its setpoint), so a passive wall
  keeps ``E >= 0``; ``wall_energy_min = min(0, min_n E(n))``.
- the device.  For the plant ``I theta'' + b theta' + k theta = tau`` (eq. (1)) the
  motion over ``[k, k + 1)`` is the exact ZOH solution (:func:`.theory.plant.zoh`), fixed
  by ``theta_k``, ``theta_{k+1}`` and ``tau_k``: ``v_k = (theta_{k+1} - Phi_11 theta_k -
  Gamma_1 tau_k) / Phi_12``.  The damper dissipates ``D_k = b int_0^T v(s)^2 ds =
  b z_k^T W z_k`` with ``z_k = [theta_k, v_k, tau_k]`` and the Gramian
  ``W = int_0^T e^{A^T s} c c^T e^{A s} ds`` of the augmented system ``z' = A z``,
  ``c = [0, 1, 0]``, which Van Loan's block exponential gives exactly:
  ``expm([[-A^T, c c^T], [0, A]] T) = [[., F12], [0, F22]]``, ``W = F22^T F12``.
- the coupled port, the wall with the device's damper: ``E_c(n) = E(n) + D(n)``.  The
  coupled system generated energy if ``E_c < 0`` at some sample; the Colgate-Schenkel
  criterion (:mod:`.theory.passivity`) says this cannot happen for ``b >= b_min``.
  Below 0 means below the observer's tolerance (``energy_tolerance``): rounding
  (:data:`GENERATED_SHARE` of the work through the port) and, for a joint that rests
  only to a tolerance before the step (the experiment's ``rest_tolerance``), the work
  the wall's residual torque at rest can do over the response,
  ``rest_torque sum |theta_{k+1} - theta_k|``.
  The energy balance of the mass gives an independent check:
  ``E_c(n) = sum (e_k (theta_{k+1} - theta_k)) - Delta(I v^2 / 2 + k theta^2 / 2)``.

Pure numpy/scipy; nothing here reads a bag or writes results.
"""

from dataclasses import dataclass
from functools import lru_cache

from haptic_settle.analysis.trials import TrialData
from haptic_settle.theory.normalization import Record
from haptic_settle.theory.plant import continuous_matrices, zoh
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['GENERATED_SHARE', 'TrialEnergy', 'device_dissipation', 'joint_velocities',
           'observe_trial', 'trial_energy', 'wall_energy']

#: A coupled observer below ``-GENERATED_SHARE`` times the work that passed through the
#: port (``sum |tau_k (theta_{k+1} - theta_k)|``) counts as generated energy, not rounding.
GENERATED_SHARE = 1e-9


@dataclass(frozen=True)
class TrialEnergy(Record):
    """The energy observer of one trial (J); the device terms are None without a plant.

    Attributes
    ----------
    wall_energy_min : float
        ``min(0, min_n E(n))``: the most energy the wall has given out (<= 0).
    wall_energy_end : float
        ``E`` at the last sample.
    device_dissipation_end : float or None
        ``D`` at the last sample (>= 0).
    coupled_energy_min, coupled_energy_end : float or None
        ``min(0, min_n E_c(n))`` and ``E_c`` at the last sample.
    energy_generated : bool or None
        Whether the coupled system (wall and damper) generated energy: ``E_c`` below
        ``-energy_tolerance`` at some sample.
    energy_tolerance : float
        Energies above ``-energy_tolerance`` are not energy given out (J): rounding and
        the rest's residual (module docstring).
    samples : int
        Samples from the onset on (``E`` has one value per sample, ``E(n0) = 0``).
    """

    wall_energy_min: float
    wall_energy_end: float
    device_dissipation_end: float | None
    coupled_energy_min: float | None
    coupled_energy_end: float | None
    energy_generated: bool | None
    energy_tolerance: float
    samples: int


def _window(position: ArrayLike, torque: ArrayLike, onset: int
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return ``theta_{n0..N-1}`` and ``tau_{n0..N-2}``, refusing gaps and short records."""
    position = np.asarray(position, dtype=float)
    torque = np.asarray(torque, dtype=float)
    if position.ndim != 1 or torque.shape != position.shape:
        raise ValueError(f'position and torque must be 1-D arrays of one length, got shapes '
                         f'{position.shape} and {torque.shape}')
    if not 0 <= onset < position.size:
        raise ValueError(f'onset {onset} is outside the record of {position.size} samples')
    theta, tau = position[onset:], torque[onset:-1]
    missing = np.count_nonzero(~np.isfinite(theta)) + np.count_nonzero(~np.isfinite(tau))
    if missing:
        raise ValueError(f'the energy observer needs every sample from the onset on: '
                         f'{missing} positions or torques are missing or not finite')
    return theta, tau


def _excitation(excitation: ArrayLike, size: int, onset: int) -> NDArray[np.float64]:
    """Return the held excitation ``e_k`` over the window (a scalar step is constant)."""
    excitation = np.asarray(excitation, dtype=float)
    if excitation.ndim == 0:
        return np.full(size - onset - 1, float(excitation))
    if excitation.shape != (size,):
        raise ValueError(f'the excitation must be a number or one value per sample, got '
                         f'shape {excitation.shape} for {size} samples')
    return excitation[onset:-1]


def wall_energy(position: ArrayLike, torque: ArrayLike, excitation: ArrayLike, *,
                onset: int = 0) -> NDArray[np.float64]:
    """Return the energy the wall absorbs from the joint, ``E(n)``, exact under the ZOH (J).

    Parameters
    ----------
    position : array_like, 1-D
        Joint positions ``theta_k`` (rad or m), one per tick.
    torque : array_like, 1-D
        Applied torque ``tau_k`` over ``[k, k + 1)`` (Nm or N: ``joint_states.effort``).
    excitation : float or array_like
        The trial's step ``tau0``, or one excitation torque per tick, held like ``tau``.
    onset : int
        Index of the step onset ``n0``.

    Returns
    -------
    ndarray
        ``E(n)`` for ``n = n0 .. N - 1`` (``E(n0) = 0``).

    Raises
    ------
    ValueError
        For arrays of different lengths, an onset outside them, or a missing sample.

    Examples
    --------
    A wall torque of -2 Nm (the applied -1 Nm less the step of 1 Nm) against a joint
    that moves by +0.1 rad per period absorbs 0.2 J per period:

    >>> wall_energy([0.0, 0.1, 0.2], [-1.0, -1.0, 0.0], 1.0).tolist()
    [0.0, 0.2, 0.4]
    """
    theta, tau = _window(position, torque, onset)
    work = (tau - _excitation(excitation, len(np.asarray(position)), onset)) * np.diff(theta)
    return np.concatenate([[0.0], -np.cumsum(work)])


@lru_cache(maxsize=16)
def _plant(period: float, inertia: float, damping: float, stiffness: float
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Return the ZOH ``Phi``, ``Gamma`` and the Gramian ``W`` of the velocity (docstring).

    Cached: every trial of a bag has the same plant (the arrays are not to be changed).
    """
    from scipy.linalg import expm  # here: see theory/stability.py, _crossings

    if not (np.isfinite(period) and period > 0.0):
        raise ValueError(f'period must be finite and > 0, got {period!r}')
    phi, gamma = zoh(dt=period, mass=inertia, stiffness=stiffness, damping=damping)
    a, b = continuous_matrices(mass=inertia, stiffness=stiffness, damping=damping)
    augmented = np.zeros((3, 3))  # z = [theta, v, tau], tau held
    augmented[:2, :2], augmented[:2, 2] = a, b
    weight = np.zeros((3, 3))
    weight[1, 1] = 1.0
    block = expm(np.block([[-augmented.T, weight], [np.zeros((3, 3)), augmented]]) * period)
    gramian = block[3:, 3:].T @ block[:3, 3:]
    return phi, gamma, 0.5 * (gramian + gramian.T)


def joint_velocities(position: ArrayLike, torque: ArrayLike, *, period: float,
                     inertia: float, damping: float, stiffness: float = 0.0,
                     onset: int = 0) -> NDArray[np.float64]:
    """Return the velocities at the ticks that make the exact ZOH motion fit the samples.

    ``v_k = (theta_{k+1} - Phi_11 theta_k - Gamma_1 tau_k) / Phi_12`` for ``k < N - 1``,
    and ``v_{N-1} = Phi_21 theta_{N-2} + Phi_22 v_{N-2} + Gamma_2 tau_{N-2}``.

    Parameters
    ----------
    position, torque : array_like, 1-D
        As in :func:`wall_energy`.
    period : float
        Sampling period ``T`` (s); > 0.
    inertia, damping, stiffness : float
        ``I`` (kg m^2 or kg; > 0), ``b`` and ``k`` (>= 0) of eq. (1).
    onset : int
        Index of the step onset ``n0``.

    Returns
    -------
    ndarray
        ``v_n`` for ``n = n0 .. N - 1`` (rad/s or m/s).

    Examples
    --------
    A free unit inertia pushed by 1 Nm from rest for 1 s:

    >>> joint_velocities([0.0, 0.5, 2.0], [1.0, 1.0, 0.0], period=1.0, inertia=1.0,
    ...                  damping=0.0).tolist()
    [0.0, 1.0, 2.0]
    """
    theta, tau = _window(position, torque, onset)
    phi, gamma, _ = _plant(period, inertia, damping, stiffness)
    start = (theta[1:] - phi[0, 0] * theta[:-1] - gamma[0] * tau) / phi[0, 1]
    if not start.size:
        return start
    last = phi[1, 0] * theta[-2] + phi[1, 1] * start[-1] + gamma[1] * tau[-1]
    return np.append(start, last)


def device_dissipation(position: ArrayLike, torque: ArrayLike, *, period: float,
                       inertia: float, damping: float, stiffness: float = 0.0,
                       onset: int = 0) -> NDArray[np.float64]:
    """Return the energy the device's damper dissipates, ``int b theta'^2 dt``, exact (J).

    Parameters
    ----------
    position, torque : array_like, 1-D
        As in :func:`wall_energy`.
    period : float
        Sampling period ``T`` (s); > 0.
    inertia, damping, stiffness : float
        ``I`` (kg m^2 or kg; > 0), ``b`` (Nms/rad or Ns/m) and ``k`` (>= 0) of eq. (1).
    onset : int
        Index of the step onset ``n0``.

    Returns
    -------
    ndarray
        ``D(n)`` for ``n = n0 .. N - 1`` (``D(n0) = 0``; non-decreasing).

    Examples
    --------
    A unit inertia on a 1 Nms/rad damper, driven by 1 Nm from rest for 1 s, dissipates
    ``int_0^1 (1 - e^-t)^2 dt``:

    >>> theta1 = np.exp(-1.0)  # position after 1 s: t - 1 + e^-t
    >>> dissipated = device_dissipation([0.0, theta1], [1.0, 0.0], period=1.0,
    ...                                 inertia=1.0, damping=1.0)[-1]
    >>> exact = 1 - 2 * (1 - np.exp(-1)) + (1 - np.exp(-2)) / 2
    >>> bool(abs(dissipated - exact) < 1e-15)
    True
    """
    theta, tau = _window(position, torque, onset)
    velocity = joint_velocities(position, torque, period=period, inertia=inertia,
                                damping=damping, stiffness=stiffness, onset=onset)
    _, _, gramian = _plant(period, inertia, damping, stiffness)
    states = np.column_stack([theta[:-1], velocity[:-1], tau])
    per_period = damping * np.maximum(np.einsum('ki,ij,kj->k', states, gramian, states), 0.0)
    return np.concatenate([[0.0], np.cumsum(per_period)])


def trial_energy(position: ArrayLike, torque: ArrayLike, excitation: ArrayLike, *,
                 onset: int = 0, period: float | None = None, inertia: float | None = None,
                 damping: float | None = None, stiffness: float = 0.0,
                 rest_torque: float = 0.0) -> TrialEnergy:
    """Return the energy observer of one trial: the wall, with a known plant device and port.

    Parameters
    ----------
    position, torque, excitation, onset
        As in :func:`wall_energy`.
    period : float, optional
        Sampling period ``T`` (s); needed with the plant.
    inertia, damping : float, optional
        The plant's ``I`` and ``b`` (eq. (1)); both or neither.
    stiffness : float
        The plant's ``k`` (default 0, the paper's rigid plant).
    rest_torque : float
        The largest wall torque the rest before the onset leaves (Nm; 0: an exact rest),
        for ``energy_tolerance``.

    Returns
    -------
    TrialEnergy

    Examples
    --------
    >>> energy = trial_energy([0.0, 0.1, 0.2], [-1.0, -1.0, 0.0], 1.0)
    >>> energy.wall_energy_min, round(energy.wall_energy_end, 12), energy.energy_generated
    (0.0, 0.4, None)
    """
    wall = wall_energy(position, torque, excitation, onset=onset)
    theta, tau = _window(position, torque, onset)
    tolerance = (GENERATED_SHARE * float(np.sum(np.abs(tau * np.diff(theta))))
                 + abs(rest_torque) * float(np.sum(np.abs(np.diff(theta)))))
    summary = {'wall_energy_min': min(0.0, float(wall.min())),
               'wall_energy_end': float(wall[-1]), 'energy_tolerance': tolerance,
               'samples': int(wall.size)}
    if (inertia is None) != (damping is None):
        raise ValueError('give the plant inertia and damping together (or neither)')
    if inertia is None:
        return TrialEnergy(device_dissipation_end=None, coupled_energy_min=None,
                           coupled_energy_end=None, energy_generated=None, **summary)
    if period is None:
        raise ValueError('the device terms need the sampling period')
    dissipated = device_dissipation(position, torque, period=period, inertia=inertia,
                                    damping=damping, stiffness=stiffness, onset=onset)
    coupled = wall + dissipated
    return TrialEnergy(device_dissipation_end=float(dissipated[-1]),
                       coupled_energy_min=min(0.0, float(coupled.min())),
                       coupled_energy_end=float(coupled[-1]),
                       energy_generated=bool(coupled.min() < -tolerance), **summary)


def observe_trial(trial: TrialData, *, inertia: float | None = None,
                  damping: float | None = None, stiffness: float = 0.0,
                  rest_torque: float = 0.0) -> TrialEnergy:
    """Return :func:`trial_energy` of one cut trial (its positions, efforts, ``tau0``, onset).

    Parameters
    ----------
    trial : TrialData
        One trial of :class:`.trials.TrialCutter`; ``effort`` is the applied torque.
    inertia, damping, stiffness : float, optional
        The plant (eq. (1)), e.g. the analysis' estimate; without it only the wall terms.
    rest_torque : float
        As in :func:`trial_energy`.

    Returns
    -------
    TrialEnergy

    Raises
    ------
    ValueError
        If a sample of the response window is missing (the observer needs every one).
    """
    return trial_energy(trial.position, trial.effort, float(trial.event['tau0']),
                        onset=trial.onset, period=trial.period, inertia=inertia,
                        damping=damping, stiffness=stiffness, rest_torque=rest_torque)
