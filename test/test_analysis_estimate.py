"""Segmentation, per-trial measurements and the plant estimate (Sect. VI.B) on mock bags.

A bag recorded from the mock with known inertia, damping and delay must give them back:
the delay exactly, the inertia within 2 % (on the exact mock: to rounding).
"""

import math

from haptic_settle.analysis.estimate import estimate_plant
from haptic_settle.analysis.measure import measure_trial
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
import pytest
from synthetic_bags import MockPlant, Protocol, write_bag

PROTOCOL = Protocol(mode='grid', stiffnesses=(1500.0, 3000.0, 4500.0), dampings=(8.0, 16.0),
                    added_delays_ticks=(0, 2), max_ticks=500, hold_ticks=60)


def measure_bag(path, **cutter_options):
    measurements = []
    cutter = TrialCutter(on_trial=lambda data: measurements.append(measure_trial(data)),
                         **cutter_options)
    report = stream_bag(path, cutter)
    cutter.finish()
    return report, cutter, measurements


@pytest.fixture(scope='module')
def known_plant(tmp_path_factory):
    """Record a mock with I = 0.25 kg m^2, b = 1.5 Nms/rad, intrinsic delay 3 ticks."""
    plant = MockPlant(inertia=0.25, damping=1.5, intrinsic_delay_ticks=3)
    path = tmp_path_factory.mktemp('known') / 'bag'
    count = write_bag(path, plant, PROTOCOL)
    return plant, path, count


def test_known_plant_is_given_back(known_plant):
    plant, path, count = known_plant
    _, _, measurements = measure_bag(path)
    assert len(measurements) == count
    estimate = estimate_plant(measurements, plant.period)
    assert estimate.delay_ticks == plant.intrinsic_delay_ticks
    assert estimate.delay_stamps.std == 0.0 and estimate.delay_onset.std == 0.0
    assert estimate.inertia == pytest.approx(plant.inertia, rel=0.02)
    assert estimate.inertia == pytest.approx(plant.inertia, rel=1e-9)  # exact ZOH physics
    assert estimate.damping == pytest.approx(plant.damping, abs=1e-7)
    assert estimate.inertia_spread.count == sum(m.stable for m in measurements) > 0
    assert estimate.delta == pytest.approx(plant.damping * plant.period / plant.inertia)


def test_each_trial_measures_its_total_delay_both_ways(known_plant):
    plant, path, _ = known_plant
    _, _, measurements = measure_bag(path)
    for m in measurements:
        total = plant.intrinsic_delay_ticks + m.added_delay_ticks
        assert (m.delay_stamps, m.delay_onset) == (total, total), m.trial


def test_trial_cost_equals_the_experiments(known_plant):
    _, path, _ = known_plant
    _, _, measurements = measure_bag(path)
    settled = [m for m in measurements if m.verdict == 'settled']
    assert settled
    for m in measurements:
        if m.verdict == 'settled':
            assert m.Cstar == m.Cstar_recorded and m.stable
        else:
            assert not m.stable


def test_other_threshold_changes_the_cost(known_plant):
    _, path, _ = known_plant
    cutter_costs = {}
    for threshold in (0.02, 0.05):
        costs = []
        cutter = TrialCutter(on_trial=lambda d, t=threshold, c=costs: c.append(
            measure_trial(d, t).Cstar))
        stream_bag(path, cutter)
        cutter.finish()
        cutter_costs[threshold] = costs
    pairs = [(a, b) for a, b in zip(cutter_costs[0.02], cutter_costs[0.05], strict=True)
             if math.isfinite(a)]
    assert pairs and all(b <= a for a, b in pairs) and any(b < a for a, b in pairs)


def test_noisy_positions_still_give_delay_and_inertia(tmp_path):
    plant = MockPlant(inertia=0.19, damping=0.0, intrinsic_delay_ticks=2, position_noise=2e-7)
    write_bag(tmp_path / 'noisy', plant, Protocol(mode='grid', stiffnesses=(2000.0, 3000.0),
                                                  dampings=(10.0,), max_ticks=400))
    _, _, measurements = measure_bag(tmp_path / 'noisy')
    estimate = estimate_plant(measurements, plant.period)
    assert estimate.delay_ticks == 2
    assert estimate.inertia == pytest.approx(plant.inertia, rel=0.02)


def test_buffer_stays_bounded_by_the_trial_length(known_plant):
    _, path, _ = known_plant
    sizes = []
    cutter = TrialCutter(on_trial=lambda data: sizes.append(cutter.buffered))
    stream_bag(path, cutter)
    longest = max(PROTOCOL.max_ticks, PROTOCOL.hold_ticks) + PROTOCOL.rest_ticks + 10
    # Both streams (states and commands) of at most one trial and its pre-window.
    assert max(sizes) <= 2 * (longest + cutter.pre_ticks)


def test_events_before_their_samples_wait_for_them():
    """A trial event received before its last samples (other log-time order) still cuts."""
    cutter = TrialCutter(period=1e-3, pre_ticks=4)
    period_ns = 1_000_000
    for j in range(10):
        cutter.state(j * period_ns, 0.0, 0.0, 0.0)
        cutter.command(j * period_ns, 0.0)
    cutter.event('{"trial": 0, "K": 1.0, "tau0": 1.0, "start_ns": 12000000, '
                 '"onset_ns": 12000000, "end_ns": 20000000, "verdict": "settled"}')
    assert cutter.pop_ready() == [] and cutter.pending == 1
    for j in range(10, 25):
        cutter.state(j * period_ns, float(j), 0.0, 0.0)
        cutter.command(j * period_ns, 0.0)
    (trial,) = cutter.pop_ready()
    assert trial.first_tick == 8 and trial.response.tolist() == [float(j) for j in range(12, 21)]
    assert trial.missing == 0


def test_bad_events_are_counted_not_fatal():
    cutter = TrialCutter(period=1e-3)
    cutter.event('not json')
    cutter.event('{"trial": 1, "start_ns": "soon", "end_ns": 5}')
    cutter.event('[1, 2]')
    assert cutter.bad_events == 2 and cutter.pending == 0
    assert [(n, 'start_ns' in why) for n, why in cutter.skipped] == [(1, True)]  # named


def test_trials_without_a_response_are_kept_apart():
    """A refused trial (start_ns/end_ns null: docs/CONTRACT.md, The trials topic): no samples."""
    cutter = TrialCutter(period=1e-3)
    cutter.event('{"trial": 4, "K": 1.0, "B": 2.0, "start_ns": null, "end_ns": null, '
                 '"verdict": "refused"}')
    assert cutter.bad_events == 0 and cutter.pending == 0
    assert [e['trial'] for e in cutter.without_response] == [4]
