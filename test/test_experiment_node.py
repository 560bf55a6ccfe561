"""The experiment node against the real loop nodes (lockstep mock, small sweeps).

Every trial must be in the bag with its verdict and the theory engine's C*; the
boundary found must be the theory's to the resolution of the K steps; a SIGKILL must
leave a readable bag that ``resume:=true`` completes without repeating a trial; a
refused gain is a ``refused`` trial and the experiment goes on.

The protocol run and the lost loop run on the loop's three processes (as ``ros2 run``
starts them); the longer runs that check the experiment's logic run on the ``single``
layout (the three nodes on one executor, the experiment its own process over DDS as
before), which costs a lockstep tick about a tenth of the CPU of three processes
(docs/benchmarks.md, Test suite).
"""

from itertools import pairwise
import os
import signal
import statistics
import sys
import time

from haptic_settle.analysis import analyze_bag
from haptic_settle.bag import writer
from haptic_settle.experiment.schedules import StaircaseSchedule
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.optimum import discrete_optimum
from haptic_settle.theory.stability import is_stable
import numpy as np
import pytest
from test_loop_nodes import start_loop

INERTIA = 0.19
PERIOD = 1e-3
INTRINSIC = 2


def read_trials(bag):
    """Return the bag's config and trial outcomes (a repeated attempt is none)."""
    config, records = writer.read_trials(bag)
    return config, [record for record in records if not record['repeated']]


def start_experiment(graph, bag, **params):
    # node=None: not waiting for discovery, a short run may be over before that.
    return graph.start(sys.executable, '-m', 'haptic_settle.nodes.experiment',
                       node=None, expect_exit=True,
                       params={'bag': str(bag), 'trial_ticks': 20000, **params})


def theory(trial):
    alpha = trial['K'] * PERIOD ** 2 / INERTIA
    beta = trial['B'] * PERIOD / INERTIA
    d = INTRINSIC + trial['added_delay_ticks']
    return bool(is_stable(alpha, beta, d)), float(settling_costs(alpha, beta, d, discrete=True))


def assert_trials_match_theory(trials):
    for trial in trials:
        stable, cost = theory(trial)
        assert trial['missing_samples'] == 0, trial
        if trial['verdict'] == 'refused':
            continue
        if trial['verdict'] == 'settled':
            assert stable and trial['Cstar'] == cost, trial
        else:
            # unstable, or too slow for the trial window (20000 samples, hold included)
            assert trial['verdict'] == 'unstable' and trial['Cstar'] is None, trial
            assert not stable or ('not settled' in trial['reason'] and cost > 15000), trial


@pytest.mark.ros
def test_protocol_run_every_trial_in_the_bag_costs_and_boundary_of_the_theory(ros_graph,
                                                                              tmp_path):
    start_loop(ros_graph, tmp_path)
    bag = tmp_path / 'bag'
    experiment = start_experiment(ros_graph, bag, damping_list=[25.0], K_coarse_step=2000.0,
                                  added_delays_ticks=[0, 1])
    assert experiment.wait(240) == 0, experiment.tail()
    config, trials = read_trials(bag)
    assert config['event'] == 'config' and config['damping_list'] == [25.0]
    expected = StaircaseSchedule([0, 1], [25.0], 2000.0)
    for trial in trials:
        spec = expected.next_trial()
        assert (trial['trial'], trial['K'], trial['added_delay_ticks']) == (
            spec.trial, spec.K, spec.added_delay_ticks)
        assert trial['mode'] == 'protocol' and trial['intrinsic_delay_ticks'] == INTRINSIC
        expected.record(trial['verdict'])
    assert expected.next_trial() is None                  # every trial is there, in order
    assert_trials_match_theory(trials)
    for added in (0, 1):
        column = [t for t in trials if t['added_delay_ticks'] == added]
        last_stable = max(t['K'] for t in column if t['verdict'] == 'settled')
        stiffness = np.linspace(last_stable, last_stable + 800.0, 801)
        stable = is_stable(stiffness * PERIOD ** 2 / INERTIA, 25.0 * PERIOD / INERTIA,
                           INTRINSIC + added)
        assert last_stable <= stiffness[stable].max() < last_stable + 400.0   # one fine step
    assert 'experiment done' in experiment.stderr()


def wait_for_trials(bag, count, process, timeout=240.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert process.popen.poll() is None, process.tail()
        try:
            if len(read_trials(bag)[1]) >= count:
                return
        except ValueError:
            pass                                          # not created yet
        time.sleep(0.2)
    raise AssertionError(f'fewer than {count} trials after {timeout} s\n{process.tail()}')


@pytest.mark.ros
def test_sigkill_leaves_a_readable_bag_and_resume_finishes_without_repeating(ros_graph,
                                                                             tmp_path):
    start_loop(ros_graph, tmp_path, 'single')
    bag = tmp_path / 'bag'
    # 21 trials: killed after the 3rd (in the first column); the last (K = 10400,
    # B = 37) is stable but too slow to settle within the trial window.
    params = {'damping_list': [10.0, 37.0], 'K_coarse_step': 1000.0}
    first = start_experiment(ros_graph, bag, **params)
    wait_for_trials(bag, 3, first)
    os.killpg(first.pid, signal.SIGKILL)
    first.popen.wait(10)
    ros_graph.processes.remove(first)                     # killed on purpose
    _, kept = read_trials(bag)                            # readable as it is
    assert len(kept) >= 3
    assert [t['trial'] for t in kept] == list(range(len(kept)))
    second = start_experiment(ros_graph, bag, resume=True, **params)
    assert second.wait(240) == 0, second.tail()
    assert f'going on with trial {len(kept)}' in second.stderr()
    _, trials = read_trials(bag)
    assert trials[:len(kept)] == kept
    assert [t['trial'] for t in trials] == list(range(len(trials)))   # none twice
    expected = StaircaseSchedule([0], params['damping_list'], 1000.0)
    for trial in trials:
        spec = expected.next_trial()
        assert (trial['K'], trial['B']) == (spec.K, spec.B)
        expected.record(trial['verdict'])
    assert expected.next_trial() is None
    assert_trials_match_theory(trials)
    # Killed in an unstable trial, the joint diverges until the driver brakes; the brake
    # reset of the resumed run must keep the loop delay (torque = command d ticks older).
    measured = analyze_bag(bag, figures=False)
    assert {t['delay_stamps'] for t in measured['trials']} == {INTRINSIC}, measured['trials']


@pytest.mark.ros
def test_a_refused_gain_is_reported_and_the_experiment_goes_on(ros_graph, tmp_path):
    start_loop(ros_graph, tmp_path, 'single', virtual_wall={'stiffness_limit': 5000.0})
    bag = tmp_path / 'bag'
    experiment = start_experiment(ros_graph, bag, damping_list=[20.0, 30.0],
                                  K_coarse_step=2000.0)
    assert experiment.wait(240) == 0, experiment.tail()
    _, trials = read_trials(bag)
    refused = [t for t in trials if t['verdict'] == 'refused']
    assert [(t['K'], t['B']) for t in refused] == [(6000.0, 20.0), (5200.0, 20.0),
                                                   (6000.0, 30.0), (5200.0, 30.0)]
    assert all(t['reason'].startswith('virtual_wall refused') and 'stiffness' in t['reason']
               and t['Cstar'] is None for t in refused)
    assert [t['B'] for t in trials].count(30.0) >= 3          # the next column ran
    assert_trials_match_theory(trials)
    assert 'refused' in experiment.stderr()


ADAPTIVE = {'mode': 'adaptive', 'added_delays_ticks': [0, 3], 'park_stiffness': 300.0,
            'park_damping': 15.0}


def assert_adaptive_found_the_optimum(bag):
    results = analyze_bag(bag, figures=False)
    reports = results['adaptive']
    assert [r['added_delay_ticks'] for r in reports] == [0, 3]
    for report in reports:
        d = INTRINSIC + report['added_delay_ticks']
        assert report['measured']['Cstar'] == discrete_optimum(d).discrete_cost, report
        assert report['plant']['intrinsic_delay_ticks'] == INTRINSIC
        assert report['plant']['inertia'] == pytest.approx(INERTIA, rel=1e-6)
        assert report['trials'] <= 60
    return reports


@pytest.mark.ros
def test_adaptive_mode_finds_the_discrete_optimum_at_two_delays(ros_graph, tmp_path):
    start_loop(ros_graph, tmp_path, 'single')
    bag = tmp_path / 'bag'
    experiment = start_experiment(ros_graph, bag, **ADAPTIVE)
    assert experiment.wait(240) == 0, experiment.tail()
    _, trials = read_trials(bag)
    assert all(t['verdict'] == 'settled' and t['mode'] == 'adaptive' for t in trials)
    assert_trials_match_theory(trials)
    reports = assert_adaptive_found_the_optimum(bag)
    assert sum(r['trials'] for r in reports) == len(trials)
    log = experiment.stderr()
    assert 'adaptive, added delay 3: predicted C* = 30.0' in log and 'measured C* = 30' in log
    # The lockstep loop waits while the schedule computes (the probes' identification and
    # prediction: 1 to 4 s, 5000 to 33000 ticks of a loop running on): the samples from one
    # trial's end to the next one's step after the probes are about as few as between two
    # trials (600 to 900 here).
    gaps = [(after['onset_ns'] - before['end_ns']) // 1_000_000
            for before, after in pairwise(trials)]
    probes = 3
    assert gaps[probes - 1] < 3 * statistics.median(gaps[probes:]), gaps


@pytest.mark.ros
def test_adaptive_resume_relearns_the_plant_from_the_bag(ros_graph, tmp_path):
    start_loop(ros_graph, tmp_path, 'single')
    bag = tmp_path / 'bag'
    first = start_experiment(ros_graph, bag, **ADAPTIVE)
    wait_for_trials(bag, 6, first)                        # past the probes
    os.killpg(first.pid, signal.SIGKILL)
    first.popen.wait(10)
    ros_graph.processes.remove(first)
    _, kept = read_trials(bag)
    second = start_experiment(ros_graph, bag, resume=True, **ADAPTIVE)
    assert second.wait(240) == 0, second.tail()
    assert f'going on with trial {len(kept)}' in second.stderr()
    _, trials = read_trials(bag)
    assert trials[:len(kept)] == kept
    assert [t['trial'] for t in trials] == list(range(len(trials)))   # none twice
    assert_trials_match_theory(trials)
    assert_adaptive_found_the_optimum(bag)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_lost_loop_stops_the_run_says_why_and_exits_3(ros_graph, tmp_path):
    start_loop(ros_graph, tmp_path)
    bag = tmp_path / 'bag'
    experiment = start_experiment(ros_graph, bag, damping_list=[20.0, 30.0],
                                  K_coarse_step=1000.0, loop_timeout=2.0)
    wait_for_trials(bag, 1, experiment)
    driver = ros_graph.processes[0]                       # the loop's clock: joint_driver
    os.killpg(driver.pid, signal.SIGKILL)
    driver.popen.wait(10)
    ros_graph.processes.remove(driver)                    # killed on purpose
    assert experiment.wait(60) == 3, experiment.tail()
    ros_graph.processes.remove(experiment)               # exit code 3 is the point
    assert 'experiment stopped early: lost the loop: no joint_states for' in (
        experiment.stderr())
    _, trials = read_trials(bag)                          # the bag is closed and readable
    assert trials and all(t['verdict'] in ('settled', 'unstable') for t in trials), trials


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_parameters_are_read_only_a_set_is_refused_and_the_value_stays(ros_graph, tmp_path):
    # No loop: the node waits for its services, its parameters answer meanwhile.
    ros_graph.start(sys.executable, '-m', 'haptic_settle.nodes.experiment', node='experiment',
                    params={'bag': str(tmp_path / 'bag'), 'tau0': 12.0})
    for values in ({'tau0': 20.0}, {'damping_list': [5.0]}, {'mode': 'grid'},
                   {'service_timeout': 1.0}):
        result = ros_graph.set_parameters('experiment', values)[0]
        assert not result.successful and 'read-only' in result.reason, (values, result.reason)
    assert ros_graph.get_parameters('experiment', ['tau0', 'mode', 'service_timeout']) == {
        'tau0': 12.0, 'mode': 'protocol', 'service_timeout': 30.0}
    assert ros_graph.get_parameters('experiment', ['damping_list'])['damping_list'] == [
        float(b) for b in range(41)]
