"""Tests of haptic_settle.loop.timing_audit: which command the joint applied at each tick."""

from haptic_settle.experiment.runner import Runner, TrialSettings
from haptic_settle.experiment.schedules import GridSchedule
from haptic_settle.loop.mock_joint import MockJoint, Realism
from haptic_settle.loop.timing_audit import audit_ticks, audit_trial, EXTRA_LAG_TICKS
from haptic_settle.loop.wall import WallLaw
from haptic_settle.records.timing import BRAKED
from haptic_settle.theory.optimum import discrete_optimum
import numpy as np
import pytest
from sim_loop import SimLoop

PERIOD = 1e-3
DELAY = 2
EXCITE = 60
TICKS = 400
TAU0 = 15.0
IDEAL = Realism()


def run_loop(lags: dict, realism=IDEAL, damping=0.0, stiffness=3000.0, wall_damping=30.0,
             brake_at=None):
    """Wall + mock joint; tick j applies command[j - lags.get(j, DELAY)]; return the arrays."""
    setpoint = -TAU0 / stiffness
    joint = MockJoint(0.19, damping, 0.0, PERIOD, setpoint, realism=realism)
    wall = WallLaw(stiffness, wall_damping, setpoint, PERIOD)
    position, velocity, effort, command = (np.zeros(TICKS) for _ in range(4))
    for j in range(TICKS):
        if j == EXCITE:
            wall.update(excitation=TAU0)
        if j == brake_at:
            joint.brake('test')
        position[j], velocity[j] = joint.measured_position(), joint.velocity
        command[j] = wall.torque(position[j])
        source = j - lags.get(j, DELAY)
        effort[j] = joint.check_torque(command[source] if source >= 0 else 0.0)
        joint.step(effort[j])
    return position, velocity, effort, command


def truth(lags: dict) -> np.ndarray:
    return np.array([lags.get(j, DELAY) for j in range(EXCITE, TICKS)])


def assert_lags(timing, lags: dict, command, stop=TICKS):
    """Every tick's lag is the true one, or one whose command is the same within tolerance."""
    expected = truth(lags)[:stop - EXCITE]
    found = timing.lags[:stop - EXCITE]
    ticks = np.arange(EXCITE, stop)
    wrong = found != expected
    difference = np.abs(command[ticks - found] - command[ticks - expected])[wrong]
    assert np.all(found[wrong] >= 0) and np.all(difference <= timing.tolerance), (
        ticks[wrong], found[wrong], expected[wrong], difference)
    # The disturbed ticks whose torque differs measurably from the nominal one are all found.
    measurable = np.abs(command[ticks - expected] - command[ticks - DELAY]) > timing.tolerance
    assert np.count_nonzero(found[measurable] != DELAY) == np.count_nonzero(measurable)
    return np.count_nonzero(wrong)


def audit(arrays, **kwargs):
    position, velocity, effort, command = arrays
    return audit_ticks(position, velocity, effort, command, start=EXCITE, delay_ticks=DELAY,
                       period=PERIOD, **kwargs)


# While the joint has not moved yet the commands s_e .. s_e + d are equal (indistinguishable
# torques), so the cases start later.  late: one tick holds the previous command, the
# nominal one is skipped; burst: a 3-tick stall, then the newest command, the ones in
# between never applied; held: the delay one tick longer for 70 ticks, then the loop
# catches up (one command skipped); early: one tick too young (the one before skipped).
CASES = {
    'late': ({EXCITE + 7: DELAY + 1}, 1, 1, (2, 3)),
    'burst': ({EXCITE + 14: 3, EXCITE + 15: 4, EXCITE + 16: 5}, 3, 3, (2, 5)),
    'held': (dict.fromkeys(range(EXCITE + 10, EXCITE + 80), DELAY + 1), 70, 1, (2, 3)),
    'early': ({EXCITE + 12: DELAY - 1}, 0, 1, (1, 2)),
    'late in the tail': ({EXCITE + 150: DELAY + 1}, 1, 1, (2, 3)),
}


@pytest.mark.parametrize('name', CASES)
def test_effort_trace_gives_each_tick_its_command(name):
    lags, late, skipped, span = CASES[name]
    arrays = run_loop(lags)
    timing = audit(arrays)
    assert timing.source == 'effort'
    assert timing.tolerance < 1e-7
    np.testing.assert_array_equal(timing.lags, truth(lags))
    assert (timing.late_ticks, timing.skipped_commands) == (late, skipped)
    assert timing.applied_delay_ticks == span
    assert timing.disturbed
    assert timing.as_dict()['applied_delay_histogram'][str(DELAY)] > 0


@pytest.mark.parametrize('gain, offset', [(1.0, 0.0), (0.95, 0.3)])
@pytest.mark.parametrize('name', ['late', 'burst', 'early'])
def test_measured_torque_with_sensor_noise(name, gain, offset):
    """A torque sensor: gain, offset and noise on the applied torque; the tolerance follows."""
    lags = CASES[name][0]
    position, velocity, effort, command = run_loop(lags)
    noise = np.random.default_rng(1).normal(0.0, 0.002, effort.size)
    timing = audit((position, velocity, gain * effort + offset + noise, command))
    assert 0.002 < timing.tolerance < 0.05
    np.testing.assert_array_equal(timing.lags, truth(lags))
    position, velocity, effort, command = run_loop({})
    assert not audit((position, velocity, gain * effort + offset + noise, command)).disturbed


def test_nominal_loop_is_not_flagged():
    timing = audit(run_loop({}))
    assert not timing.disturbed
    assert timing.late_ticks == timing.skipped_commands == timing.early_ticks == 0
    assert timing.applied_delay_ticks == (DELAY, DELAY)
    assert timing.histogram == {DELAY: TICKS - EXCITE}


@pytest.mark.parametrize('damping', [0.0, 3.8])
@pytest.mark.parametrize('name', ['late', 'burst', 'held'])
def test_momentum_fallback_on_the_exact_mock(name, damping):
    """No effort reported: the torque comes from I dv + b dx = T u (I, b fitted)."""
    lags = CASES[name][0]
    position, velocity, _, command = run_loop(lags, damping=damping)
    timing = audit((position, velocity, np.full(TICKS, np.nan), command))
    assert timing.source == 'momentum'
    # The last tick has no following state, so no momentum balance.
    np.testing.assert_array_equal(timing.lags[:-1], truth(lags)[:-1])
    assert timing.unknown_ticks == 1
    assert timing.disturbed
    known = audit((position, velocity, np.full(TICKS, np.nan), command), inertia=0.19,
                  damping=damping)
    np.testing.assert_array_equal(known.lags[:-1], truth(lags)[:-1])


@pytest.mark.parametrize('noise', [1e-6, 1e-5])
@pytest.mark.parametrize('name', ['late', 'burst', 'held'])
def test_momentum_fallback_with_position_noise(name, noise):
    """Noisy positions (mock realism) make noisy commands; the balance uses the velocities."""
    lags = CASES[name][0]
    realism = Realism(position_noise=noise, seed=4)
    position, velocity, _, command = run_loop(lags, realism=realism, damping=3.8)
    timing = audit((position, velocity, np.full(TICKS, np.nan), command))
    assert timing.disturbed and timing.tolerance < 1e-7
    assert_lags(timing, lags, command, stop=TICKS - 1)
    if name != 'held':
        np.testing.assert_array_equal(timing.lags[:-1], truth(lags)[:-1])
    position, velocity, _, command = run_loop({}, realism=realism, damping=3.8)
    assert not audit((position, velocity, np.full(TICKS, np.nan), command)).disturbed


def test_brake_is_counted_apart_from_late_ticks():
    stop = EXCITE + 30
    timing = audit(run_loop({}, brake_at=stop))
    assert timing.braked_ticks == TICKS - stop
    assert np.all(timing.lags[stop - EXCITE:] == BRAKED)
    assert not timing.disturbed


def test_a_torque_no_command_explains_is_unmatched():
    position, velocity, effort, command = run_loop({})
    effort[EXCITE + 9] += 0.7
    timing = audit((position, velocity, effort, command))
    assert timing.unmatched_ticks == 1
    assert timing.disturbed


def test_a_late_tick_before_the_excitation_changes_no_cost():
    """The audit starts at the excitation command ``s_e``: nothing before it moves ``C*``.

    The runner arms a trial only at rest (``rest_ticks`` and ``delay + 2 + EXTRA_LAG_TICKS``
    samples still, to ``rest_tolerance`` of the step), so the commands before ``s_e`` answer
    rest states and a tick holding one of them instead of the next applies the same torque
    to about 1e-9 of the step, while the response samples nearest the band edge are 2e-5 of
    the step away or more (measured over 50 gains within 10 % of the optima of d = 2, 5).
    Checked at the optimum of ``d = 2``, where the cost is discontinuous: a held command at
    each tick before ``s_e`` leaves ``C*`` and the verdict as they are, the attempt clean.
    """
    optimum = discrete_optimum(DELAY)
    stiffness, damping = optimum.alpha * 0.19 / PERIOD ** 2, optimum.beta * 0.19 / PERIOD

    def attempts(hold=()):
        runner = Runner(GridSchedule([0], [stiffness], [damping]),
                        TrialSettings(period=PERIOD, intrinsic_delay_ticks=DELAY),
                        lambda d: (300.0, 15.0))
        return SimLoop(runner, hold_commands=hold).run()

    def outcomes(hold):
        return [(r.verdict, r.Cstar, r.timing['disturbed']) for r in attempts(hold)]

    clean = attempts()[0]
    assert clean.Cstar == optimum.discrete_cost and not clean.timing['disturbed']
    excitation = clean.onset_ns // 1_000_000 - DELAY
    for before in range(1, DELAY + 3 + EXTRA_LAG_TICKS):
        assert outcomes({excitation - before}) == [('settled', clean.Cstar, False)], before
    # The same hold from the excitation on is a late tick the audit finds.
    assert outcomes({excitation + DELAY})[0][2] is True


def test_raw_streams_give_the_same_audit():
    """audit_trial (stamps as the runner holds them) bins into ticks like the cutter."""
    lags = CASES['burst'][0]
    position, velocity, effort, command = run_loop(lags)
    t0 = 1_700_000_000_000_000_000
    stamps = t0 + np.arange(TICKS) * 1_000_000
    order = np.random.default_rng(5).permutation(TICKS)  # commands may arrive out of order
    missing = EXCITE + 40
    keep = np.arange(TICKS) != missing
    timing = audit_trial(stamps[keep], position[keep], velocity[keep], effort[keep],
                         stamps[order] + 3_000, command[order],
                         excitation_ns=int(stamps[EXCITE]), delay_ticks=DELAY, period=PERIOD)
    expected = truth(lags)
    expected[missing - EXCITE] = -1
    np.testing.assert_array_equal(timing.lags, expected)
    assert timing.unknown_ticks == 1


def test_bad_arguments_are_refused():
    arrays = run_loop({})
    with pytest.raises(ValueError, match='start'):
        audit_ticks(*arrays, start=TICKS, delay_ticks=DELAY, period=PERIOD)
    with pytest.raises(ValueError, match='no joint_states'):
        audit_trial([], [], [], [], [], [], excitation_ns=0, delay_ticks=2, period=PERIOD)
