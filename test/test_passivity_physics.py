"""Physics check of the passive region on a damped mock joint (exact ZOH, in-process, no ROS).

The loop of docs/CONTRACT.md in one process: :class:`MockJoint` (exact ZOH physics), the
wall law :class:`WallLaw` on the state delayed by a :class:`DelayLine`, the excitation
added to the wall's torque and held with it.  The coupled observer (wall plus the joint's
damper, :mod:`haptic_settle.analysis.energy`) must never go negative for gains inside the
passive region of the joint's damping, whatever the excitation, and must for gains outside
it under a sinusoid at the frequency where the criterion is tight.
"""

from haptic_settle.analysis.energy import device_dissipation, trial_energy, wall_energy
from haptic_settle.loop.delay_line import DelayLine
from haptic_settle.loop.mock_joint import MockJoint
from haptic_settle.loop.wall import WallLaw, WallLimits
from haptic_settle.theory.passivity import b_min, passive_limit, passivity_bound
import numpy as np
import pytest

INERTIA, PERIOD, DAMPING = 0.19, 1e-3, 3.8      # the LWR joint, delta = 0.02 (eq. (3))
TICKS = 3000
#: The paper's optimum at d = 2 (Table II on the LWR joint), Nm/rad and Nms/rad.
PAPER = (3798.47, 39.3447)
LIMITS = WallLimits(stiffness_limit=1e6, damping_limit=1e4, torque_limit=1e6)


def run(stiffness, wall_damping, damping, delay, excitation):
    """Return the positions and applied torques of the loop under the excitation (Nm per tick)."""
    joint = MockJoint(INERTIA, damping=damping, period=PERIOD)
    wall = WallLaw(stiffness, wall_damping, period=PERIOD, limits=LIMITS)
    line = DelayLine(delay, delay)
    positions, torques = [], []
    for value in excitation:
        positions.append(joint.position)
        wall.excitation = float(value)
        torque = joint.check_torque(wall.torque(line.push(joint.position)))
        torques.append(torque)
        joint.step(torque)
    assert not joint.braked
    return np.array(positions), np.array(torques)


def observe(stiffness, wall_damping, damping, delay, excitation):
    """Return the energy observer of one run, its positions and applied torques."""
    position, torque = run(stiffness, wall_damping, damping, delay, excitation)
    summary = trial_energy(position, torque, excitation, period=PERIOD, inertia=INERTIA,
                           damping=damping)
    return summary, position, torque


def criterion(stiffness, wall_damping, delay, theta):
    """Evaluate (P1) at the frequencies theta: (K T / 2) D_d(theta) - B cos((d + 1) theta)."""
    theta = np.asarray(theta, dtype=float)
    kernel = 1.0 + 2.0 * sum(np.cos(k * theta) for k in range(1, delay + 1))
    return stiffness * PERIOD / 2.0 * kernel - wall_damping * np.cos((delay + 1) * theta)


def excitations(theta_star):
    """Return steps, a chirp to the Nyquist frequency, a sinusoid at theta*, random torques."""
    rng = np.random.default_rng(2024)
    n = np.arange(TICKS)
    return {
        'step': np.full(TICKS, 15.0),
        'chirp': 5.0 * np.sin(0.5 * np.pi * n ** 2 / TICKS),
        'tight': 5.0 * np.sin(theta_star * n),
        'gaussian': rng.normal(0.0, 5.0, TICKS),
        'telegraph': 5.0 * np.cumprod(np.sign(rng.normal(size=TICKS))),
        'steps': 15.0 * (rng.random(TICKS) < 0.01).cumsum() % 2,
    }


def inside_pairs(delay):
    """Return passive gains (B >= 0, as the wall takes them) for the joint's damping."""
    limit = passive_limit(period=PERIOD, delay_samples=delay, physical_damping=DAMPING)
    rng = np.random.default_rng(delay)
    pairs = [(limit.K_max_passive, limit.B_at_K_max_passive),
             (0.5 * limit.K_max_passive, 0.25 * DAMPING)]
    for stiffness, wall_damping in zip(rng.uniform(0.0, limit.K_max_passive, 2),
                                       rng.uniform(0.0, DAMPING, 2), strict=True):
        scale = DAMPING / b_min(period=PERIOD, delay_samples=delay, stiffness=stiffness,
                                damping=wall_damping)
        pairs.append((stiffness * scale, wall_damping * scale))  # on the boundary
    return pairs


@pytest.mark.parametrize('delay', [0, 1, 2, 4, 8])
def test_passive_gains_never_drive_the_coupled_observer_negative(delay):
    for stiffness, wall_damping in inside_pairs(delay):
        needed = b_min(period=PERIOD, delay_samples=delay, stiffness=stiffness,
                       damping=wall_damping)
        assert needed <= DAMPING * (1 + 1e-12)
        theta = passivity_bound(stiffness * PERIOD, wall_damping, delay).theta_star
        for name, excitation in excitations(theta).items():
            summary, _, _ = observe(stiffness, wall_damping, DAMPING, delay, excitation)
            assert summary.energy_generated is False, (delay, stiffness, wall_damping, name)


def test_the_papers_optimum_is_passive_with_the_damping_it_needs():
    stiffness, wall_damping = PAPER
    needed = b_min(period=PERIOD, delay_samples=2, stiffness=stiffness, damping=wall_damping)
    theta = passivity_bound(stiffness * PERIOD, wall_damping, 2).theta_star
    for name, excitation in excitations(theta).items():
        summary, _, _ = observe(stiffness, wall_damping, needed, 2, excitation)
        assert summary.energy_generated is False, name


@pytest.mark.parametrize(('pair', 'delay', 'share'), [
    (PAPER, 2, None),                  # the optimum on the real joint's damping: 3.8
    (PAPER, 2, 0.8),                   # 80 % of the damping it needs
    ('corner', 1, 0.9), ('corner', 4, 0.9),
])
def test_outside_the_region_a_sinusoid_at_theta_star_generates_energy(pair, delay, share):
    if pair == 'corner':
        limit = passive_limit(period=PERIOD, delay_samples=delay, physical_damping=DAMPING)
        pair = (limit.K_max_passive, limit.B_at_K_max_passive)
    stiffness, wall_damping = pair
    needed = b_min(period=PERIOD, delay_samples=delay, stiffness=stiffness,
                   damping=wall_damping)
    damping = DAMPING if share is None else share * needed
    assert damping < needed
    theta = passivity_bound(stiffness * PERIOD, wall_damping, delay).theta_star
    n = np.arange(TICKS)
    summary, position, torque = observe(stiffness, wall_damping, damping, delay,
                                        5.0 * np.sin(theta * n))
    assert summary.energy_generated and summary.coupled_energy_min < 0.0
    assert steady_flow(stiffness, wall_damping, damping, delay, theta) < 0.0
    # At frequencies where the criterion holds (f(theta) < b) the same gains absorb, once
    # the start (which rings at the loop's own frequency) has died away.
    safe = [t for t in np.linspace(0.1, 3.0, 12)
            if criterion(stiffness, wall_damping, delay, t) < damping]
    assert len(safe) >= 3
    for other in safe:
        assert steady_flow(stiffness, wall_damping, damping, delay, other) > 0.0, other


def steady_flow(stiffness, wall_damping, damping, delay, theta):
    """Return the mean power into the coupled port under 5 Nm at theta (W).

    The slope of E_c(n), least squares over the second half of the run, where it oscillates
    about a straight line with the energy the spring holds within a cycle.
    """
    excitation = 5.0 * np.sin(theta * np.arange(TICKS))
    position, torque = run(stiffness, wall_damping, damping, delay, excitation)
    coupled = (wall_energy(position, torque, excitation)
               + device_dissipation(position, torque, period=PERIOD, inertia=INERTIA,
                                    damping=damping))
    late = np.arange(TICKS // 2, TICKS)
    return np.polyfit(late * PERIOD, coupled[late], 1)[0]


def test_a_held_torque_does_not_show_a_violation_the_intersample_motion_dissipates():
    """Just outside (97 % of b_min) a held sinusoid at theta* is still absorbed.

    The criterion allows any operator velocity; a torque held over each period makes the
    velocity ramp within it, and the damper dissipates ``b int v^2``, about
    ``1 + tan^2(theta / 2) / 3`` times the ``b (Delta theta)^2 / T`` the criterion counts
    (a rigid joint, small ``b T / m``): here 10 % more than the deficit of 3 %.
    """
    stiffness, wall_damping = PAPER
    needed = b_min(period=PERIOD, delay_samples=2, stiffness=stiffness, damping=wall_damping)
    theta = passivity_bound(stiffness * PERIOD, wall_damping, 2).theta_star
    assert 0.97 * (1 + np.tan(theta / 2) ** 2 / 3) > 1.05
    summary, _, _ = observe(stiffness, wall_damping, 0.97 * needed, 2,
                            5.0 * np.sin(theta * np.arange(TICKS)))
    assert summary.energy_generated is False
