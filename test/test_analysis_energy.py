"""The energy observer of a trial: by hand, against the exact ZOH motion, and on a bag."""

import doctest

from haptic_settle.analysis import energy
from haptic_settle.analysis.energy import (
    device_dissipation,
    joint_velocities,
    observe_trial,
    trial_energy,
    wall_energy,
)
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
from haptic_settle.loop.mock_joint import MockJoint
from haptic_settle.theory.passivity import b_min
from haptic_settle.theory.plant import free_response
import numpy as np
import pytest
from scipy.integrate import simpson
from synthetic_bags import MockPlant, Protocol, write_bag

PERIOD = 1e-3


def test_wall_energy_by_hand():
    """Four periods of a trial with tau0 = 15 Nm, worked out on paper."""
    position = [0.0, 0.002, 0.005, 0.006, 0.006]
    torque = [15.0, 13.0, 9.0, 7.0, 99.0]          # the last one acts after the record
    # wall torques 0, -2, -6, -8 Nm over displacements 2, 3, 1, 0 mrad:
    # absorbed 0, 0.006, 0.006, 0 J.
    expected = [0.0, 0.0, 0.006, 0.012, 0.012]
    np.testing.assert_allclose(wall_energy(position, torque, 15.0), expected, atol=1e-15)
    np.testing.assert_allclose(wall_energy(position, torque, np.full(5, 15.0)), expected,
                               atol=1e-15)
    np.testing.assert_allclose(wall_energy(position, torque, 15.0, onset=1),
                               [0.0, 0.006, 0.012, 0.012], atol=1e-15)
    summary = trial_energy(position, torque, 15.0)
    assert summary.wall_energy_min == 0.0 and summary.samples == 5
    assert summary.wall_energy_end == pytest.approx(0.012, abs=1e-15)
    assert summary.device_dissipation_end is None and summary.energy_generated is None
    # A wall that pushes the joint along gives energy out: E < 0.
    pushing = trial_energy([0.0, 0.001, 0.003], [16.0, 17.0, 0.0], 15.0)
    assert pushing.wall_energy_min == pytest.approx(-0.001 - 0.004, abs=1e-15)


def test_dissipation_by_hand_under_a_constant_torque_from_rest():
    """I v' + b v = tau from rest: v = (tau / b)(1 - e^-lt), int b v^2 in closed form."""
    inertia, damping, torque = 0.19, 3.8, 2.0
    rate = damping / inertia
    t = PERIOD * np.arange(40)
    position = torque / damping * (t + np.expm1(-rate * t) / rate)
    dissipated = device_dissipation(position, np.full(t.size, torque), period=PERIOD,
                                    inertia=inertia, damping=damping)
    by_hand = torque ** 2 / damping * (t + 2 * np.expm1(-rate * t) / rate
                                       - np.expm1(-2 * rate * t) / (2 * rate))
    np.testing.assert_allclose(dissipated, by_hand, rtol=1e-9, atol=1e-18)
    velocity = joint_velocities(position, np.full(t.size, torque), period=PERIOD,
                                inertia=inertia, damping=damping)
    np.testing.assert_allclose(velocity, -torque / damping * np.expm1(-rate * t), rtol=1e-8,
                               atol=1e-12)


def simulate(inertia, damping, stiffness, torques, start=(0.0, 0.0)):
    """Return positions and velocities of the mock joint (exact ZOH) under held torques."""
    joint = MockJoint(inertia, damping=damping, stiffness=stiffness, period=PERIOD,
                      initial_position=start[0])
    joint.velocity = start[1]
    positions, velocities = [], []
    for torque in torques:
        positions.append(joint.position)
        velocities.append(joint.velocity)
        joint.step(torque)
    return np.array(positions), np.array(velocities)


@pytest.mark.parametrize(('damping', 'stiffness'), [(0.0, 0.0), (3.8, 0.0), (3.8, 400.0),
                                                    (1e-9, 0.0), (150.0, 0.0)])
def test_against_the_exact_intersample_motion_of_the_mock(damping, stiffness):
    inertia = 0.19
    rng = np.random.default_rng(7)
    torques = rng.normal(0.0, 5.0, 60)
    position, velocity = simulate(inertia, damping, stiffness, torques, start=(0.01, -0.3))
    reconstructed = joint_velocities(position, torques, period=PERIOD, inertia=inertia,
                                     damping=damping, stiffness=stiffness)
    np.testing.assert_allclose(reconstructed, velocity, rtol=1e-7, atol=1e-9)
    dissipated = device_dissipation(position, torques, period=PERIOD, inertia=inertia,
                                    damping=damping, stiffness=stiffness)
    assert np.all(np.diff(dissipated) >= 0.0)
    # Oracle: b int v^2 of the exact intersample solution (normalized plant, s = t / T),
    # integrated with Simpson's rule on 2001 points per period.
    s = np.linspace(0.0, 1.0, 2001)
    basis = free_response(s, gamma=stiffness * PERIOD ** 2 / inertia,
                          delta=damping * PERIOD / inertia)
    chi = position * inertia / PERIOD ** 2
    rate = velocity * inertia / PERIOD
    speeds = (basis.p21 * chi[:-1, None] + basis.p22 * rate[:-1, None]
              + basis.g2 * torques[:-1, None]) * PERIOD / inertia
    per_period = damping * PERIOD * simpson(speeds ** 2, x=s, axis=1)
    np.testing.assert_allclose(np.diff(dissipated), per_period, rtol=1e-9, atol=1e-18)
    # Energy balance of the mass: E + D = work of the excitation - change of stored energy.
    excitation = rng.normal(0.0, 1.0, torques.size)
    coupled = wall_energy(position, torques, excitation) + dissipated
    stored = 0.5 * inertia * velocity ** 2 + 0.5 * stiffness * position ** 2
    balance = np.concatenate([[0.0], np.cumsum(excitation[:-1] * np.diff(position))])
    np.testing.assert_allclose(coupled, balance - (stored - stored[0]),
                               atol=1e-12 * np.abs(torques * 0.01).sum())


def test_the_summary_flags_energy_generated_by_the_coupled_port():
    inertia, damping = 0.19, 3.8
    # A wall (-2 Nm after the step) that pushes the joint along its motion.
    torques = np.array([17.0, 17.0, 17.0, 0.0])
    position, _ = simulate(inertia, damping, 0.0, torques)
    active = trial_energy(position, torques, 15.0, period=PERIOD, inertia=inertia,
                          damping=damping)
    assert active.wall_energy_min < 0.0 and active.energy_generated
    assert active.coupled_energy_min == pytest.approx(
        active.wall_energy_min + active.device_dissipation_end, rel=1e-12)
    # A wall at rest (the joint pushed by the step alone): E = 0, E_c = D > 0.
    torques = np.full(4, 15.0)
    position, _ = simulate(inertia, damping, 0.0, torques)
    alone = trial_energy(position, torques, 15.0, period=PERIOD, inertia=inertia,
                         damping=damping)
    assert alone.wall_energy_min == alone.wall_energy_end == 0.0
    assert alone.coupled_energy_min == 0.0 and alone.energy_generated is False
    assert alone.coupled_energy_end == alone.device_dissipation_end > 0.0


@pytest.mark.parametrize(('call', 'message'), [
    (lambda: wall_energy([0.0, np.nan, 0.0], [1.0, 1.0, 1.0], 1.0),
     'needs every sample from the onset on: 1 positions'),
    (lambda: wall_energy([0.0, 0.1], [1.0], 1.0), 'one length'),
    (lambda: wall_energy([0.0, 0.1], [1.0, 1.0], 1.0, onset=2), 'onset 2 is outside'),
    (lambda: wall_energy([0.0, 0.1], [1.0, 1.0], [1.0, 1.0, 1.0]), 'one value per sample'),
    (lambda: trial_energy([0.0, 0.1], [1.0, 1.0], 1.0, inertia=1.0), 'together'),
    (lambda: trial_energy([0.0, 0.1], [1.0, 1.0], 1.0, inertia=1.0, damping=0.0),
     'sampling period'),
    (lambda: device_dissipation([0.0, 0.1], [1.0, 1.0], period=0.0, inertia=1.0,
                                damping=0.0), 'period must be finite and > 0'),
    (lambda: device_dissipation([0.0, 0.1], [1.0, 1.0], period=1e-3, inertia=-1.0,
                                damping=0.0), 'mass must be > 0'),
])
def test_bad_input_is_refused_with_the_reason(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_a_missing_sample_before_the_onset_does_not_matter():
    energy_after = wall_energy([np.nan, 0.0, 0.1], [np.nan, 2.0, 0.0], 1.0, onset=1)
    np.testing.assert_allclose(energy_after, [0.0, -0.1])


@pytest.mark.slow
def test_observer_of_the_trials_of_a_bag(tmp_path):
    """A damped mock (b = 3.8 Nms/rad, delta = 0.02) recorded as the experiment does.

    The gains are passive with that damping (K up to 1000 Nm/rad, B = 1 Nms/rad, d = 2);
    every settled trial ends with the work of the step, ``tau0^2 / K``, in the port
    (``E_c = tau0 (theta_end - theta_n0)`` less the kinetic energy, about 0 once settled).
    The delayed wall alone gives energy out at K = 1000 Nm/rad; the damper covers it.
    """
    plant = MockPlant(inertia=0.19, damping=3.8, intrinsic_delay_ticks=2)
    protocol = Protocol(mode='grid', stiffnesses=(400.0, 1000.0), dampings=(1.0,),
                        max_ticks=3000, hold_ticks=600)
    write_bag(tmp_path / 'bag', plant, protocol)
    trials = []
    cutter = TrialCutter(on_trial=trials.append)
    stream_bag(tmp_path / 'bag', cutter)
    cutter.finish()
    assert len(trials) == 2
    for trial in trials:
        stiffness, tau0 = trial.event['K'], trial.event['tau0']
        assert b_min(period=PERIOD, delay_samples=2, stiffness=stiffness,
                     damping=trial.event['B']) <= plant.damping
        observed = observe_trial(trial, inertia=plant.inertia, damping=plant.damping)
        window = trial.position[trial.onset:]
        assert observed.samples == window.size
        assert observed.energy_generated is False and observed.coupled_energy_min == 0.0
        assert observed.coupled_energy_end == pytest.approx(tau0 ** 2 / stiffness, rel=1e-3)
        assert observed.coupled_energy_end == pytest.approx(
            observed.wall_energy_end + observed.device_dissipation_end, rel=1e-12)
        assert (observed.wall_energy_min < 0.0) == (stiffness == 1000.0)
        by_hand = -np.sum((trial.effort[trial.onset:-1] - tau0) * np.diff(window))
        assert observed.wall_energy_end == pytest.approx(by_hand, rel=1e-12)
        wall_only = observe_trial(trial)
        assert wall_only.coupled_energy_end is None
        assert wall_only.wall_energy_end == observed.wall_energy_end


def test_docstring_examples_run():
    assert doctest.testmod(energy).failed == 0
