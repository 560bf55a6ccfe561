"""A stall injected on purpose in a realtime run: flagged, run again, and no result changes.

The mock driver runs in ``clock: realtime`` in the robot layout (driver | controller); the
wall (``HAPTIC_SETTLE_STALL``: haptic_settle.loop.stall) answers
the 20th state of every second step 1.5 ms late, so the driver holds the previous command
for a tick (a late tick) and skips the late one.  Every stalled attempt must be recorded
``disturbed`` and ``repeated``, the clean attempt after it must have the same gains, and the
trials' outcomes must be those of the same schedule in lockstep (the in-process loop) and of
the theory; the offline analysis must leave the disturbed attempts out.
"""

import re
import sys
import time

from haptic_settle.analysis import analyze_bag
from haptic_settle.bag.reader import stream_bag
from haptic_settle.bag.writer import read_trials
from haptic_settle.cli.bringup import loop_commands, loop_parameters, write_params_file
from haptic_settle.experiment.parameters import defaults, make_runner
from haptic_settle.loop.stall import STALL_VARIABLE
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.stability import is_stable
import pytest
from sim_loop import SimLoop

INERTIA = 0.19
PERIOD = 1e-3
PERIOD_NS = 1_000_000
INTRINSIC = 2
#: One damping, a coarse K step, one delay: 4 short trials (settled in 78 and 231 samples,
#: unstable after 27 and 93), so a natural late tick (the machine is shared) seldom hits one.
SCHEDULE = {'damping_list': [50.0], 'K_coarse_step': 5000.0, 'refine_fraction': 0.5,
            'added_delays_ticks': [0], 'park_stiffness': 300.0, 'park_damping': 15.0,
            # A natural late tick or lost state costs an attempt too (measured on the
            # shared, loaded 2-core machine with SCHED_FIFO: 16 of the 17 attempts of the
            # 231-sample trial); each one in a row makes the next rest up to 2 s longer.
            'disturbed_retries': 12}
#: Longer than a period (the command misses its tick), shorter than two (no state is lost).
STALL = {STALL_VARIABLE: 'stall_ms=1.5,every=2,after=20'}
#: The loop processes under SCHED_FIFO (refused by the OS: one warning line, the test runs on):
#: on the shared 2-core machine an unprotected loop loses states at most attempts.
PRIORITY = {'realtime_priority': 10}
STALL_LINE = re.compile(r'stall: [\d.]+ ms before the answer to the state stamped (\d+) ns '
                        r'\(step (\d+), command (\d+)\)')


class Streams:
    """A bag sink keeping the applied torque of every state and every command, by stamp."""

    def __init__(self):
        self.efforts, self.commands = {}, {}

    def state(self, stamp_ns, position, velocity, effort):
        self.efforts[stamp_ns] = effort

    def command(self, stamp_ns, effort):
        self.commands[stamp_ns] = effort

    def event(self, data):
        pass


def applied_lags(streams, first_ns, last_ns, delay):
    """Tick stamp -> the lags ``L`` (0..delay + 3) whose command ``j - L`` the tick applied.

    Ticks whose state or nominal command the bag lacks are left out.
    """
    lags = {}
    for tick_ns in range(first_ns, last_ns + 1, PERIOD_NS):
        effort = streams.efforts.get(tick_ns)
        if effort is not None and tick_ns - delay * PERIOD_NS in streams.commands:
            lags[tick_ns] = {lag for lag in range(delay + 4)
                             if streams.commands.get(tick_ns - lag * PERIOD_NS) == effort}
    return lags


def lockstep_outcomes():
    """(K, B, verdict, C*) of the same schedule on the in-process lockstep loop."""
    config = {**defaults(), **SCHEDULE}
    return [(r.K, r.B, str(r.verdict), r.Cstar) for r in SimLoop(make_runner(config)).run()]


@pytest.mark.ros
@pytest.mark.serial
@pytest.mark.timeout(300)
def test_an_injected_stall_is_flagged_repeated_and_changes_no_outcome(ros_graph, tmp_path):
    loop = loop_parameters('mock', {'joint_driver': {'clock': 'realtime', **PRIORITY},
                                    'controller': PRIORITY})
    params_file = write_params_file(loop, tmp_path / 'loop.yaml')
    processes = {}
    for node, argv in loop_commands(params_file, 'robot'):
        wait_for = 'virtual_wall' if node == 'controller' else node
        processes[node] = ros_graph.start(argv[0], *argv[1:], node=wait_for, env=STALL)
    bag = tmp_path / 'bag'
    started = time.monotonic()
    experiment = ros_graph.start(sys.executable, '-m', 'haptic_settle.nodes.experiment',
                                 node=None, expect_exit=True,
                                 params={'bag': str(bag), **SCHEDULE})
    code = experiment.wait(240)
    elapsed = time.monotonic() - started
    _, records = read_trials(bag)
    finals = [r for r in records if not r['repeated']]
    unjudged = [r for r in finals if r['verdict'] in ('disturbed', 'incomplete')]
    ended = [r for r in finals if r not in unjudged]      # the trials with an outcome
    if unjudged:
        # A machine that gives no clean attempt of a trial in ``disturbed_retries + 1``
        # (a CI machine did: 41 attempts of the 231-sample trial, each disturbed or missing
        # a command by its own late ticks) records that trial as what its attempts were,
        # never as a result, and goes on: exit 5 at the end, or 3 once three trials in a
        # row had no clean attempt.
        ros_graph.processes.remove(experiment)          # the exit code is the point
        attempts = SCHEDULE['disturbed_retries'] + 1
        assert all(f'(no clean attempt in {attempts}: ' in r['reason'] for r in unjudged)
        if code == 3:
            assert re.search(r'experiment stopped early: trial \d+: (disturbed|incomplete): '
                             r'.* 3 trials in a row without a clean attempt',
                             experiment.stderr()), experiment.tail()
        else:
            assert code == 5, experiment.tail()
            assert f'experiment done, but {len(unjudged)} trials had no clean attempt' in (
                experiment.stderr()), experiment.tail()
    else:
        assert code == 0, experiment.tail()
    stalls = [(int(stamp), int(step)) for stamp, step, _ in
              STALL_LINE.findall(processes['controller'].stderr())]
    if 'realtime_priority' in processes['controller'].stderr():
        print(processes['controller'].stderr())
    print(f'{len(records)} attempts for {len(finals)} trials in {elapsed:.0f} s; '
          f'{len(stalls)} stalls; '
          f'disturbed attempts: {[(r["trial"], r["attempt"]) for r in records if r["disturbed"]]}')
    # Every second step stalls (a step with fewer than ``stall_after`` commands has none).
    steps = [step for _, step in stalls]
    assert steps == sorted(set(steps)) and all(step % 2 == 0 for step in steps), stalls

    # A stall inside an attempt's audited window (the excitation command on) whose command
    # the bag shows missed its tick disturbed that attempt: it is flagged and run again.
    streams = Streams()
    stream_bag(bag, streams)
    delay = INTRINSIC + SCHEDULE['added_delays_ticks'][0]
    flagged, lost, harmless = [], 0, 0
    for stamp, _ in stalls:
        index = next((i for i, r in enumerate(records) if r['onset_ns'] is not None
                      and r['onset_ns'] - delay * PERIOD_NS <= stamp
                      and stamp + delay * PERIOD_NS <= r['end_ns']), None)
        if index is None:
            continue                      # the step ended before its stalled command
        due = stamp + delay * PERIOD_NS   # the tick the stalled command was due at
        lags = applied_lags(streams, due, due + 2 * PERIOD_NS, delay)
        if not any(found and delay not in found for found in lags.values()):
            harmless += 1                 # the driver's tick came as late: no late tick
            continue
        stalled = records[index]
        if stalled['repeated']:
            repeat = records[index + 1]
            assert (repeat['trial'], repeat['attempt']) == (stalled['trial'],
                                                            stalled['attempt'] + 1)
            assert (repeat['K'], repeat['B']) == (stalled['K'], stalled['B'])
        else:                             # the last attempt of a trial out of retries
            assert stalled in unjudged, stalled
        if stalled['missing_commands'] or stalled['missing_samples']:
            assert stalled['verdict'] == 'incomplete', stalled   # a state was lost too
            lost += 1
            continue
        assert stalled['disturbed'] is True and stalled['verdict'] == 'disturbed', stalled
        assert stalled['late_ticks'] >= 1, stalled
        flagged.append((stalled['trial'], stalled['attempt']))
    print(f'stalls whose command missed its tick and were flagged disturbed: {flagged}; '
          f'stalls in an attempt that lost states too: {lost}; '
          f'stalls the driver did not see: {harmless}')
    # Whether a stall makes a late tick depends on the driver's own timing (a tick that
    # came as late hides it): every stall is judged by the bag, and each one that made a
    # late tick was flagged above (the detection itself: test_trial_integrity.py).  Every
    # second step stalls and the 4 trials take 4 steps at least: 2 stalls at least.
    assert len(flagged) + lost + harmless >= 2, (stalls, flagged, lost, harmless)

    # The outcomes are lockstep's and the theory's; no final record is disturbed.
    assert all(r['disturbed'] is False for r in ended), ended
    outcomes = lockstep_outcomes()
    if not unjudged:
        assert [(r['K'], r['B'], r['verdict'], r['Cstar']) for r in ended] == outcomes
    lockstep = {(k, b): (verdict, cost) for k, b, verdict, cost in outcomes}
    for r in ended:          # past an unjudged trial the staircase may take other K
        assert lockstep.get((r['K'], r['B']), (r['verdict'], r['Cstar'])) == (
            r['verdict'], r['Cstar']), r
    for record in ended:
        alpha, beta = record['K'] * PERIOD ** 2 / INERTIA, record['B'] * PERIOD / INERTIA
        if record['verdict'] == 'settled':
            assert record['Cstar'] == float(settling_costs(alpha, beta, delay, discrete=True))
        else:
            assert record['verdict'] == 'unstable' and not is_stable(alpha, beta, delay)

    # The offline analysis takes the clean attempts only.
    results = analyze_bag(bag, tmp_path / 'analysis')
    repeated = {(a['trial'], a['attempt']) for a in results['attempts_repeated']}
    last_attempts = {(r['trial'], r['attempt']) for r in unjudged}   # trials, never judged
    assert set(flagged) - last_attempts <= repeated
    assert all(t['verdict'] in ('disturbed', 'incomplete') for t in results['trials']
               if t['trial'] in {r['trial'] for r in unjudged}), results['trials']
    assert [t['trial'] for t in results['trials']] == [r['trial'] for r in finals]
    numbers = {r['trial'] for r in ended}
    assert not any(t['disturbed'] for t in results['trials'] if t['trial'] in numbers), (
        results['trials'])
    assert [t['Cstar'] for t in results['trials'] if t['verdict'] == 'settled'] == [
        r['Cstar'] for r in ended if r['verdict'] == 'settled']
