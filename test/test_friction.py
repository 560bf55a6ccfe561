"""Static friction in the experiment and the analysis: the stuck verdict, the friction estimate.

The packaged arm (config/lwr_arm_mujoco_real.yaml: MuJoCo's joint 5 with 0.4 Nm of dry
friction, the encoder's quantization and the torque saturation) and the rigid mock with
its Coulomb friction run in the in-process lockstep loop (``sim_loop.SimLoop``); the trials
are recorded to a bag and analyzed as ``haptic-settle analyze`` does (its ``results.json``:
docs/CONTRACT.md, Analysis results).
"""

import math

from haptic_settle.analysis import analyze_bag
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
from haptic_settle.cli.bringup import resolve_config
from haptic_settle.experiment.parameters import defaults, make_runner
from haptic_settle.experiment.resume import open_bag
from haptic_settle.experiment.runner import Runner, TrialSettings
from haptic_settle.experiment.schedules import GridSchedule, Outcome, StaircaseSchedule
from haptic_settle.experiment.session import Session
from haptic_settle.loop.driver_parameters import build_joint
from haptic_settle.loop.mock_joint import MockJoint, Realism, SafetyLimits
from haptic_settle.nodes.joint_driver import PARAMETERS
from haptic_settle.nodes.params_file import parameters_for, read_sections
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory.general import (
    delayed_loop,
    discrete_cost,
    loop_is_stable,
    loop_optimum,
)
from haptic_settle.theory.plants import RigidPlant
import numpy as np
import pytest
from sim_loop import PERIOD, SimLoop

REAL = 'lwr_arm_mujoco_real.yaml'
FRICTION = 0.4          # Nm, config/lwr_arm_mujoco_real.yaml
LIMITS = SafetyLimits(position_limit=1.0, velocity_limit=10.0, torque_limit=200.0)


def config_sections(name):
    """Return the joint driver's and the experiment's parameters of a packaged config."""
    found = read_sections(resolve_config(name))
    driver = {**{spec.name: spec.default for spec in PARAMETERS},
              **parameters_for(found, '/joint_driver')}
    return driver, {**defaults(), **parameters_for(found, '/experiment')}


@pytest.fixture(scope='module')
def real():
    """Return the joint driver's and the experiment's parameters of the real arm's config."""
    return config_sections(REAL)


def settings(rest_tolerance=1e-3):
    return TrialSettings(period=PERIOD, intrinsic_delay_ticks=2, rest_tolerance=rest_tolerance)


def run(schedule, joint, plant, rest_tolerance=1e-3):
    """Run ``schedule`` on ``joint`` in the in-process loop; return the final records."""
    runner = Runner(schedule, settings(rest_tolerance), lambda d: (300.0, 15.0))
    results = SimLoop(runner, joint=joint, plant=plant).run()
    assert not runner.stopped, runner.stopped
    return [r for r in results if not r.repeated]


def record(path, config, joint, plant):
    """Run the experiment of ``config`` on ``joint``, recorded to the bag ``path``."""
    config = {**config, 'joint_name': ''}           # the in-process loop's one joint
    runner = make_runner(config)
    opened = open_bag(path, False, runner, '/experiment', config)
    session = Session(runner, opened, lambda line: None, lambda line: None)
    SimLoop(runner, session=session, joint=joint, plant=plant).run()
    session.finish(False, str(path))
    session.close()
    assert not runner.stopped, runner.stopped
    return path


def test_a_response_that_sticks_is_stuck_with_its_settling_cost_inside_the_band_only(real):
    driver, _ = real
    joint = build_joint(driver)
    grid = GridSchedule([0], [1000.0, 2000.0, 3000.0, 4000.0, 6000.0], [20.0, 40.0])
    results = run(grid, joint, joint.plant)
    stuck = [r for r in results if r.verdict == Verdict.STUCK]
    inside = [r for r in stuck if 'inside the band' in r.reason]
    outside = [r for r in stuck if 'outside the band' in r.reason]
    assert inside and outside, [(r.K, r.B, r.verdict, r.reason) for r in results]
    assert len(stuck) == len(results)        # 0.4 Nm holds every one of these pairs
    assert all(isinstance(r.Cstar, int) and r.Cstar > 0 for r in inside)
    assert all(r.Cstar is None for r in outside)
    for r in stuck:
        # at rest for the hold window: judged long before the trial window (3000) ends
        assert r.samples < 1000 and 'held by friction' in r.reason, r
        share = float(r.reason.split('came to rest ')[1].split(' ')[0])
        # friction holds the joint only where the spring pulls by less than it, K |e| <= F,
        # and the step from the rest before it is at least (tau0 - F) / K
        assert share <= FRICTION / (r.tau0 - FRICTION) * 1.001, r
        assert (share <= r.threshold) == (r in inside)


def test_the_same_trials_without_friction_settle_with_the_theorys_cost(real):
    driver, _ = real
    joint = build_joint({**driver, 'coulomb_friction': 0.0, 'encoder_resolution': 0.0})
    grid = GridSchedule([0], [1000.0, 2000.0, 4000.0], [20.0, 40.0])
    loop = delayed_loop(joint.plant, 2, PERIOD)
    for r in run(grid, joint, joint.plant, rest_tolerance=1e-6):
        assert r.verdict == Verdict.SETTLED, r
        assert r.Cstar == discrete_cost(loop, r.K, r.B, r.threshold)


def test_the_mocks_coulomb_friction_gives_stuck_verdicts_too():
    plant = RigidPlant(0.19)
    joint = MockJoint(0.19, period=PERIOD, limits=LIMITS,
                      realism=Realism(coulomb_friction=FRICTION))
    results = run(GridSchedule([0], [2000.0, 4000.0], [20.0, 40.0]), joint, plant)
    assert {r.verdict for r in results} == {Verdict.STUCK}, results
    without = run(GridSchedule([0], [2000.0, 4000.0], [20.0, 40.0]),
                  MockJoint(0.19, period=PERIOD, limits=LIMITS), plant, rest_tolerance=1e-6)
    assert {r.verdict for r in without} == {Verdict.SETTLED}


def test_a_stuck_trial_is_stable_evidence_the_column_goes_on_past_it(real):
    driver, _ = real
    joint = build_joint(driver)
    # B = 40 at d = 2: every K from 1000 sticks (many outside the band) up to the boundary
    results = run(StaircaseSchedule([0], [40.0], 1000.0), joint, joint.plant)
    assert Verdict.STUCK.stable and Outcome(Verdict.STUCK).stable
    assert not Outcome(Verdict.STUCK).ends_column
    column = [r for r in results if r.verdict == Verdict.STUCK]
    assert len(column) >= 8 and any(r.Cstar is None for r in column)
    last_stable = max(r.K for r in results if Verdict(r.verdict).stable)
    stiffness = np.arange(1000.0, 20000.0, 10.0)
    stable = loop_is_stable(delayed_loop(joint.plant, 2, PERIOD), stiffness, 40.0)
    boundary = stiffness[np.argmin(stable)]     # the linear theory's first unstable K
    assert abs(last_stable - boundary) < 0.1 * boundary    # the column reached the boundary
    unstable = [r for r in results if r.verdict == Verdict.UNSTABLE]
    assert unstable and min(r.K for r in unstable) > last_stable


def test_the_step_waits_for_rest_under_the_trials_gains(tmp_path, real):
    driver, experiment = real
    joint = build_joint(driver)
    config = {**experiment, 'damping_list': [20.0, 40.0], 'K_coarse_step': 2000.0,
              'bag': str(tmp_path / 'bag')}
    bag = record(tmp_path / 'bag', config, joint, joint.plant)
    trials = []
    stream_bag(bag, TrialCutter(on_trial=trials.append))
    assert len(trials) >= 8
    for data in trials:
        onset = data.onset
        before = data.position[onset - 12:onset + 1]
        stiffness, setpoint = data.event['K'], data.event['setpoint']
        # parked up to 0.4 / 300 = 1.3 mrad off the setpoint, the trial's gains moved it on
        # until it stopped within F / K of it; at rest there at the step
        assert np.ptp(before) <= 1e-3 * 15.0 / stiffness + 5e-6, data.event
        assert abs(before[-1] - setpoint) <= FRICTION / stiffness + 5e-6, data.event
        assert abs(data.velocity[onset]) * PERIOD <= 1e-3 * 15.0 / stiffness


def test_inertia_within_1_percent_and_friction_within_15_on_the_packaged_arm(tmp_path, real):
    driver, experiment = real
    joint = build_joint(driver)
    config = {**experiment, 'damping_list': [20.0, 30.0, 40.0], 'K_coarse_step': 2000.0,
              'bag': str(tmp_path / 'bag')}
    results = analyze_bag(record(tmp_path / 'bag', config, joint, joint.plant), figures=False)
    plant = results['plant']
    assert plant['inertia'] == pytest.approx(joint.plant.inertia, rel=0.01)
    assert plant['coulomb_friction'] == pytest.approx(FRICTION, rel=0.15)
    assert plant['coulomb_friction_spread']['count'] >= 5
    # without the friction term the joint would look damped: here b is about 0
    assert abs(plant['damping']) < 0.05 * FRICTION / 0.1   # << F / (a typical 0.1 rad/s)
    (delay,) = results['delays']
    assert delay['stuck_trials'] >= delay['stable_trials'] - 2 > 5
    assert delay['Cstar_opt'] is not None


def test_a_joint_without_friction_has_none_to_rounding(tmp_path, real):
    driver, experiment = real
    joint = build_joint({**driver, 'coulomb_friction': 0.0, 'encoder_resolution': 0.0,
                         'torque_saturation': math.inf})
    config = {**experiment, 'damping_list': [20.0, 40.0], 'K_coarse_step': 2000.0,
              'rest_tolerance': 1e-6, 'bag': str(tmp_path / 'bag')}
    plant = analyze_bag(record(tmp_path / 'bag', config, joint, joint.plant),
                        figures=False)['plant']
    assert plant['inertia'] == pytest.approx(joint.plant.inertia, rel=1e-9)
    assert abs(plant['coulomb_friction']) < 1e-9 and abs(plant['damping']) < 1e-9


def test_the_adaptive_search_probes_estimates_and_searches_with_friction(real):
    driver, experiment = real
    joint = build_joint(driver)
    runner = make_runner({**experiment, 'mode': 'adaptive', 'added_delays_ticks': [0, 3]})
    loop = SimLoop(runner, joint=joint, plant=joint.plant)
    loop.run()
    assert not runner.stopped and len(loop.reports) == 2, loop.reports
    for report, delay in zip(loop.reports, (2, 5), strict=True):
        plant = report['plant']
        assert plant['inertia'] == pytest.approx(joint.plant.inertia, rel=0.01)
        assert plant['coulomb_friction'] == pytest.approx(FRICTION, rel=0.15)
        theory = loop_optimum(delayed_loop(joint.plant, delay, PERIOD)).discrete_cost
        assert report['predicted']['Cstar'] == theory
        # friction holds the joint within 2.7 % of the step: about the linear optimum
        assert abs(report['measured']['Cstar'] - theory) <= 2, report


def test_unstable_gains_that_friction_bounds_before_the_step_are_unstable(real):
    driver, _ = real
    joint = build_joint(driver)
    loop = delayed_loop(joint.plant, 2, PERIOD)
    assert not loop_is_stable(loop, 8400.0, 90.0) and loop_is_stable(loop, 5000.0, 90.0)
    # parked up to 1.3 mrad off the setpoint, the trial's gains start an oscillation that
    # friction bounds (a limit cycle): it never comes to rest, nor diverges
    (stable, bounded) = run(GridSchedule([0], [5000.0, 8400.0], [90.0]), joint, joint.plant)
    assert Verdict(stable.verdict).stable
    assert bounded.verdict == Verdict.UNSTABLE and bounded.start_ns is None, bounded
    assert 'did not come to rest under the trial' in bounded.reason
