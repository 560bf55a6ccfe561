"""The loop on a robot PC, the experiment on a workstation, the network between them failing.

Two hosts on this machine (test/two_hosts.py: unprivileged network namespaces joined by a
veth pair, UDP only, no shared memory): the *robot* runs the robot layout of the mock
(``joint_driver`` | ``controller``, ``haptic-settle bringup --layout robot``) and a watcher
(test/robot_monitor.py); the *workstation* runs the experiment (recording the bag) and the
online analysis node.  docs/two_computers.md says what happens when the network fails.

- The same results as one host: in lockstep, the same trials and the same bag contents as
  the same grid run on one host (robot layout, localhost); in realtime, every trial judged
  and clean by the per-tick audit, with the robot's clock days away from the
  workstation's (the analysis and the audit use the robot's stamps).
- Faults (lockstep, the grid below, whose steps are long enough to cut): the link down for
  0.5 s, 3 s and past the DDS lease, during a step and between two trials; the experiment
  SIGKILLed.
  The robot keeps the joint safe alone (no brake; the wall zeroes the stale excitation
  within its ``excitation_timeout``; the joint comes to rest on the wall's parking or
  trial gains), the experiment repeats what the cut spoiled and loses nothing recorded; a
  link down longer than ``loop_timeout`` ends the run (exit 3, the reason), and a resume
  once the link is back gives the uninterrupted result.
"""

import json
import os
from pathlib import Path
import re
import sys
import time

from haptic_settle.analysis import analyze_bag
from haptic_settle.bag.reader import stream_bag
from haptic_settle.bag.writer import read_trials
from haptic_settle.cli.bringup import (
    loop_commands,
    loop_parameters,
    resolve_config,
    write_params_file,
)
from haptic_settle.cli.demo import robot_cores
from haptic_settle.experiment.restore import sidecar_path
from haptic_settle.nodes.loop_keeper import EXIT_TIMEOUT_S
from haptic_settle.nodes.params_file import parameters_for, read_sections
from haptic_settle.theory.costmap import settling_costs
import numpy as np
import pytest
from two_hosts import ROBOT, TwoHosts, WORKSTATION

# Link cuts timed against DDS leases, and a realtime loop with SCHED_FIFO: alone on the machine.
pytestmark = pytest.mark.serial

MOCK = resolve_config('mock')
MONITOR = str(Path(__file__).with_name('robot_monitor.py'))
INERTIA, PERIOD, PERIOD_NS, INTRINSIC, TAU0 = 0.19, 1e-3, 1_000_000, 2, 15.0
EXCITATION_TIMEOUT_S = 2.0
"""The wall's ``excitation_timeout`` (its default)."""
LOOP_TIMEOUT_S = 10.0
"""The experiment's ``loop_timeout`` in these tests: a link down longer ends the run."""
LEASE_S = 8.0
"""The participants' lease in the lockstep tests (Fast DDS's is 20 s): a host silent
longer is dropped by the other (``TwoHosts(lease_s=)``); longer than the short cuts."""
LONG_CUT_S = max(LEASE_S, LOOP_TIMEOUT_S + EXIT_TIMEOUT_S) + 2.0
"""The long cut: past the lease, and the experiment given up (its restore unanswered
within ``EXIT_TIMEOUT_S``) before the link is back."""
#: Three settling trials at d = 3 whose steps last over 1000 samples (``hold_ticks``), so
#: a cut made when the step reaches the robot falls inside the response; and 1000 samples
#: at rest before each step (``rest_ticks``; 1 to 3 s of the lockstep loop across the link
#: here), so a cut made when the robot has a trial's record falls before the next step.
GRID = {'mode': 'grid', 'grid_K_list': [1500.0, 2500.0, 3500.0], 'grid_B_list': [30.0],
        'added_delays_ticks': [1], 'hold_ticks': 1000, 'rest_ticks': 1000,
        'loop_timeout': LOOP_TIMEOUT_S}
#: A lease after the workstation's participant went silent (the link down, the experiment
#: killed) Fast DDS drops its readers, and with them the joint states kept unacknowledged
#: for them: the driver's ``joint_states`` writer is blocked meanwhile, 0.5 to 0.84 s
#: measured here (docs/two_computers.md).  The mock's 0.5 s lockstep command timeout
#: would brake on it; 2 s does not.
DRIVER = {'command_timeout': 2.0}


def experiment_file(path, **params):
    """Write the experiment's parameters: config/mock.yaml's, then :data:`GRID`, ``params``.

    (A ``-p`` given before a ``--params-file`` does not override the file's value.)
    """
    values = {**parameters_for(read_sections(MOCK), '/experiment'), **GRID, **params}
    return write_params_file({'experiment': values}, path)


def theory_cost(record):
    alpha, beta = record['K'] * PERIOD ** 2 / INERTIA, record['B'] * PERIOD / INERTIA
    return float(settling_costs(alpha, beta, INTRINSIC + record['added_delay_ticks'],
                                discrete=True))


def finals(bag):
    """Return the bag's trial records that are outcomes (not attempts run again)."""
    return [r for r in read_trials(bag)[1] if not r['repeated']]


def outcomes(records):
    return [(r['trial'], r['K'], r['B'], r['added_delay_ticks'], r['verdict'], r['Cstar'],
             r['samples']) for r in records]


class Streams:
    """A bag sink: every joint state's position and every command's torque, by stamp.

    ``repeated``: ``[states, commands]`` whose stamp came before: a state the lockstep
    driver sent again while it waited for its answer (at start-up), a command the wall
    gave twice when the added delay grew by one (the delay line gives its last state
    again).  ``changed``: states whose repetition was not the same state.
    """

    def __init__(self):
        self.positions, self.commands = {}, {}
        self.repeated = [0, 0]
        self.changed = 0

    def state(self, stamp_ns, position, velocity, effort):
        if stamp_ns in self.positions:
            self.repeated[0] += 1
            self.changed += self.positions[stamp_ns] != position
        self.positions[stamp_ns] = position

    def command(self, stamp_ns, effort):
        self.repeated[1] += stamp_ns in self.commands
        self.commands[stamp_ns] = effort

    def event(self, data):
        pass


def read_streams(bag):
    streams = Streams()
    stream_bag(bag, streams)
    return streams


def contiguous(stamps):
    """Whether ``stamps`` are every tick from the first to the last."""
    ticks = np.diff(sorted(stamps))
    return len(stamps) > 1 and bool(np.all(ticks == PERIOD_NS))


def trial_window(streams, record):
    """(positions of the response n0..end, the commands s_e..end - d) of a trial."""
    delay = INTRINSIC + record['added_delay_ticks']
    response = range(record['onset_ns'], record['end_ns'] + 1, PERIOD_NS)
    commands = range(record['onset_ns'] - delay * PERIOD_NS,
                     record['end_ns'] - delay * PERIOD_NS + 1, PERIOD_NS)
    return (np.array([streams.positions[s] for s in response]),
            np.array([streams.commands[s] for s in commands]))


class Monitor:
    """The robot's watcher's lines (test/robot_monitor.py), parsed as they come."""

    def __init__(self, process):
        self.process = process

    def lines(self, kind=None):
        found = []
        for line in self.process.stdout().splitlines():
            try:
                record = json.loads(line)
            except ValueError:
                continue            # a line being written
            if kind is None or record['kind'] == kind:
                found.append(record)
        return found

    def steps(self):
        """Return the times the robot got a step (an excitation of tau0)."""
        return [r['t'] for r in self.lines('excitation') if r['value'] == TAU0]

    def between(self, kind, begin, end):
        return [r for r in self.lines(kind) if begin <= r['t'] <= end]

    def stepping_at(self, t):
        """Return whether the robot's excitation was the step's at monotonic time ``t``."""
        values = [r['value'] for r in self.lines('excitation') if r['t'] <= t]
        return bool(values) and values[-1] == TAU0


class Run:
    """The processes of one two-host run (robot loop + watcher, workstation experiment).

    ``env``: extra environment of each host's processes, ``{host: {name: value}}``;
    ``monitor_every``: the watcher's joint line every, s.
    """

    def __init__(self, hosts, tmp_path, loop, bag, analysis=True, env=None, monitor_every=0.05,
                 **experiment):
        self.hosts = hosts
        self.bag = bag
        self.env = {ROBOT: {}, WORKSTATION: {}, **(env or {})}
        params_file = write_params_file(loop, tmp_path / 'loop.yaml')
        self.loop = {node: hosts.start_argv(ROBOT, node, argv, env=self.env[ROBOT])
                     for node, argv in loop_commands(params_file, 'robot')}
        self.monitor = Monitor(hosts.start(ROBOT, sys.executable, MONITOR, name='monitor',
                                           params={'every': monitor_every},
                                           env=self.env[ROBOT]))
        # The watcher sees the loop (its states and the wall's commands) before anything
        # happens that the test watches for: its subscriptions may match seconds later than
        # the experiment's on a loaded machine.
        hosts.wait_until(lambda: any(j['command'] is not None
                                     for j in self.monitor.lines('joint')), 60,
                         'the watcher on the robot seeing the loop')
        self.analysis = None
        if analysis:   # subscribed before the first trial (it judges no trial it saw part of)
            self.analysis = hosts.start(WORKSTATION, 'analysis', params_file=MOCK,
                                        env=self.env[WORKSTATION])
            hosts.wait_until(lambda: any('analysis' in g['nodes'] and g['state_readers'] >= 3
                                         for g in self.monitor.lines('graph')), 60,
                             'the analysis on the workstation subscribed')
        self.experiment = None
        self.started = 0
        self.start_experiment(**experiment)

    def start_experiment(self, **params):
        self.started += 1
        params_file = experiment_file(self.bag.with_name(f'experiment{self.started}.yaml'),
                                      bag=str(self.bag), **params)
        self.experiment = self.hosts.start(
            WORKSTATION, sys.executable, '-m', 'haptic_settle.nodes.experiment',
            name='experiment', expect_exit=True, params_file=params_file,
            env=self.env[WORKSTATION])
        return self.experiment

    def wait_found(self, timeout=60.0):
        """Wait until the experiment found the loop (its first trial starts)."""
        self.hosts.wait_until(lambda: 'loop found' in self.experiment.stderr()
                              or not self.experiment.running(), timeout, 'the loop found')

    def wall(self):
        return self.loop['controller']


def lockstep_loop():
    return loop_parameters('mock', {'joint_driver': DRIVER})


@pytest.fixture
def two_hosts(request, tmp_path):
    """Yield a :class:`TwoHosts`; fail the test if a process misbehaved (as ``ros_graph``)."""
    if request.node.get_closest_marker('ros') is None:
        pytest.fail('a test that uses two_hosts must be marked @pytest.mark.ros')
    hosts = TwoHosts(tmp_path, lease_s=LEASE_S)
    yield hosts
    problems = hosts.close()
    if problems:
        pytest.fail('\n\n'.join(problems), pytrace=False)


#: One host: every process on the robot PC, shared memory allowed among them (its own
#: ``/dev/shm``), as a lab PC runs the loop and the experiment.
ONE_HOST = {'FASTDDS_BUILTIN_TRANSPORTS': 'DEFAULT'}


@pytest.fixture(scope='module')
def one_host(tmp_path_factory):
    """Run the grid on one host (robot layout); return the bag and its final trials.

    On the robot PC of a :class:`TwoHosts` (nothing on the workstation): the same machine
    and the same isolation from other processes as the two-host runs.
    """
    tmp_path = tmp_path_factory.mktemp('one_host')
    hosts = TwoHosts(tmp_path, lease_s=LEASE_S)
    try:
        params_file = write_params_file(lockstep_loop(), tmp_path / 'loop.yaml')
        for node, argv in loop_commands(params_file, 'robot'):
            hosts.start_argv(ROBOT, node, argv, env=ONE_HOST)
        bag = tmp_path / 'bag'
        experiment = hosts.start(ROBOT, sys.executable, '-m', 'haptic_settle.nodes.experiment',
                                 name='experiment', expect_exit=True, env=ONE_HOST,
                                 params_file=experiment_file(tmp_path / 'experiment.yaml',
                                                             bag=str(bag)))
        assert experiment.wait(180) == 0, experiment.tail()
        received, sent = hosts.counters(ROBOT)
    finally:
        problems = hosts.close()
    assert not problems, problems
    assert sent < 10**5, sent                      # nothing of it crossed the link
    records = finals(bag)
    assert [r['verdict'] for r in records] == ['settled'] * 3, records
    assert all(r['Cstar'] == theory_cost(r) for r in records), records
    return bag, records


def assert_uninterrupted(bag, one_host):
    """Assert the bag's outcomes are the one-host run's, each response too (to the rest)."""
    reference_bag, reference = one_host
    records = finals(bag)
    assert outcomes(records) == outcomes(reference), (records, reference)
    ours, theirs = read_streams(bag), read_streams(reference_bag)
    for record, other in zip(records, reference, strict=True):
        positions, commands = trial_window(ours, record)
        reference_positions, reference_commands = trial_window(theirs, other)
        # The step starts from rest near the setpoint: a rest is a spread below
        # rest_tolerance (1e-6 of the step) over 10 ticks, which the parking (converging
        # by 4 % a tick) reaches a few times that away from the setpoint (6.4e-6 measured).
        # The two runs' responses may differ by 1e-5 of the step, no more, and the wall's
        # commands by what its law makes of it (K + 2 B / T times that).
        tolerance = 1e-5 * TAU0 / record['K']
        assert np.max(np.abs(positions - reference_positions)) <= tolerance
        assert np.max(np.abs(commands - reference_commands)) <= (
            record['K'] + 2 * record['B'] / PERIOD) * tolerance


def experiment_code(hosts, run, timeout=240):
    """Wait for the experiment to end; return its exit code (checked by the caller)."""
    code = run.experiment.wait(timeout)
    hosts.processes.remove(run.experiment)
    return code


# -- the same results as one host ----------------------------------------------------------

@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(400)
def test_lockstep_across_the_link_gives_the_one_host_trials_and_bag(two_hosts, tmp_path,
                                                                    one_host):
    bag = tmp_path / 'bag'
    run = Run(two_hosts, tmp_path, lockstep_loop(), bag)
    received, sent = two_hosts.counters(ROBOT)
    assert experiment_code(two_hosts, run) == 0, run.experiment.tail()
    assert_uninterrupted(bag, one_host)
    # The whole recording, not only the trials: every state and every command of the run,
    # as in the one-host bag.
    ours, theirs = read_streams(bag), read_streams(one_host[0])
    for streams in (ours, theirs):
        assert contiguous(streams.positions) and contiguous(streams.commands)
        assert streams.changed == 0 and streams.repeated[1] == 1   # one delay change
    # It did cross the link: the states and commands of the run (about 120 bytes each).
    states = len(read_streams(bag).positions)
    received_after, sent_after = two_hosts.counters(ROBOT)
    assert sent_after - sent > 2 * states * 100, (sent_after - sent, states)
    print(f'the robot sent {(sent_after - sent) / 1e6:.2f} MB over the link for {states} '
          f'states and their commands ({(sent_after - sent) / states:.0f} bytes per tick); '
          f'it received {(received_after - received) / 1e3:.0f} kB')
    # The online analysis on the workstation measured each trial as the experiment did.
    two_hosts.wait_until(lambda: run.analysis.stderr().count('(experiment: ') >= 3, 30,
                         'the analysis of every trial')
    measured = [float(c) for c in re.findall(r'C\* = ([\d.]+) \(experiment',
                                             run.analysis.stderr())]
    assert measured == [r['Cstar'] for r in finals(bag)], run.analysis.tail()


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_static_peers_without_multicast_give_the_same_run(tmp_path, one_host):
    # No socket of either host may join a multicast group: without static peers the hosts
    # do not find each other; each other's static peer, discovery otherwise kept to each
    # host (LOCALHOST), they run the grid as on one host.
    hosts = TwoHosts(tmp_path, multicast=False, lease_s=LEASE_S)
    try:
        alone = [hosts.start(ROBOT, sys.executable, MONITOR, name='monitor'),
                 hosts.start(WORKSTATION, 'analysis', params_file=MOCK)]
        watch = Monitor(alone[0])
        hosts.wait_until(lambda: len(watch.lines('graph')) >= 4, 30, 'the robot watching')
        assert not any('analysis' in g['nodes'] for g in watch.lines('graph'))
        for process in alone:
            hosts.stop(process)
        bag = tmp_path / 'bag'
        run = Run(hosts, tmp_path, lockstep_loop(), bag,
                  env={host: hosts.static_peers(host) for host in (ROBOT, WORKSTATION)})
        code = experiment_code(hosts, run)
    finally:
        problems = hosts.close()
    assert not problems, problems
    assert code == 0, run.experiment.tail()
    assert_uninterrupted(bag, one_host)


#: The robot PC's clock in the realtime test: 3 days and 1.234 s ahead of the workstation's
#: (test/clock_offset/sitecustomize.py); the realtime driver stamps its states with it.
ROBOT_CLOCK_OFFSET_S = 3 * 86400 + 1.234
CLOCK_OFFSET = {'PYTHONPATH': ':'.join(filter(None, (
    str(Path(__file__).with_name('clock_offset')), os.environ.get('PYTHONPATH')))),
    'HAPTIC_SETTLE_CLOCK_OFFSET_S': repr(ROBOT_CLOCK_OFFSET_S)}
#: The adaptive search at d = 2, each attempt run again up to 12 times (a late tick or a
#: lost command on this shared 2-core machine costs an attempt: test_stall_realtime.py).
ADAPTIVE = {'mode': 'adaptive', 'added_delays_ticks': [0], 'disturbed_retries': 12,
            'hold_ticks': 50, 'loop_timeout': 30.0}


def realtime_loop(privileged):
    """Return the mock in realtime, the robot layout on the last core under SCHED_FIFO 40.

    Idle CPUs polling too where the hosts may (``cpu_dma_latency`` 0).
    """
    hygiene = {'realtime_priority': 40, 'cpu_affinity': robot_cores()[0],
               'cpu_dma_latency': 0 if privileged else -1}
    return loop_parameters('mock', {'joint_driver': {'clock': 'realtime', **hygiene},
                                    'controller': hygiene})


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_realtime_across_the_link_audits_clean_and_finds_the_optimum(tmp_path):
    privileged = os.geteuid() == 0             # SCHED_FIFO needs the hosts without a userns
    hosts = TwoHosts(tmp_path, user_namespace=not privileged)
    try:
        bag = tmp_path / 'bag'
        params_file = write_params_file(realtime_loop(privileged), tmp_path / 'loop.yaml')
        loop = {node: hosts.start_argv(ROBOT, node, argv, env=CLOCK_OFFSET)
                for node, argv in loop_commands(params_file, 'robot')}
        experiment = hosts.start_argv(
            WORKSTATION, 'experiment',
            ['taskset', '-c', ','.join(map(str, robot_cores()[1])), sys.executable, '-m',
             'haptic_settle.nodes.experiment', '--ros-args', '--params-file',
             experiment_file(tmp_path / 'experiment.yaml', bag=str(bag), **ADAPTIVE)],
            expect_exit=True)
        code = experiment.wait(500)
        hosts.processes.remove(experiment)
        stats = loop['joint_driver'].stderr().splitlines()
    finally:
        problems = hosts.close()
    assert not problems, problems
    print(experiment.stderr()[-1500:])
    print([line for line in stats if 'tick stats' in line][-1])
    results = analyze_bag(bag, figures=False)
    config, records = read_trials(bag)
    # The stamps are the robot's clock: days ahead of the workstation's, and nothing minded.
    first_ns = min(r['onset_ns'] for r in records if r['onset_ns'] is not None)
    started = time.mktime(time.strptime(config['started'], '%Y-%m-%dT%H:%M:%S%z'))
    assert abs(first_ns / 1e9 - started - ROBOT_CLOCK_OFFSET_S) < 600, (first_ns, started)
    judged = [t for t in results['trials'] if t['verdict'] not in ('disturbed', 'incomplete')]
    assert judged, results['trials']
    for trial in judged:                      # clean by the per-tick audit, the theory's C*
        assert trial['disturbed'] is False, trial
        if trial['verdict'] == 'settled':
            assert trial['Cstar'] == trial['theory_Cstar'], trial
    if code == 0:
        report, = results['adaptive']
        assert report['found_predicted'], report
        assert report['measured']['Cstar'] == report['predicted']['Cstar'], report
    else:
        # A machine that gives no clean attempt of three trials in a row stops the run,
        # and says so (the shared 2-core VM: docs/two_computers.md).
        assert code in (3, 5), experiment.tail()
        assert 'without a clean attempt' in experiment.stderr(), experiment.tail()


# -- faults -----------------------------------------------------------------------------------

LOG_TIME = re.compile(r'\[(?:INFO|WARN|ERROR)\] \[(\d+\.\d+)\] \[[^\]]+\]: (.*)')
ZEROED = (f'excitation {TAU0:g} Nm not re-sent within excitation_timeout '
          f'{EXCITATION_TIMEOUT_S:g} s: zeroed')


def log_lines(process, text):
    """Return the wall-clock times (s) of the log lines of ``process`` containing ``text``."""
    return [float(at) for at, line in LOG_TIME.findall(process.stderr()) if text in line]


class Cut:
    """When the link went down and came up again, in monotonic and wall-clock time (s)."""

    def __init__(self, hosts, seconds):
        self.seconds = seconds
        self.down, self.down_wall = time.monotonic(), time.time()
        hosts.link_down()
        deadline = self.down + seconds
        while time.monotonic() < deadline:
            hosts.check_processes()
            time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))
        hosts.link_up()
        self.up = time.monotonic()


def wait_for_cut(run, when):
    """Wait until the run is where the cut goes.

    ``'step'``: the robot has the second trial's step; ``'between'``: the robot has the first
    trial's record.
    """
    if when == 'step':
        run.hosts.wait_until(lambda: len(run.monitor.steps()) >= 2, 120, 'the second step')
    else:
        run.hosts.wait_until(lambda: any(r['trial'] == 0 and not r['repeated']
                                         for r in run.monitor.lines('trial')), 120,
                             'the first trial recorded')


def at_rest(joint):
    """Whether there are joint lines, and each has a velocity below 1e-6 rad/s."""
    return bool(joint) and all(abs(j['velocity']) < 1e-6 for j in joint)


def coming_to_rest(joint):
    """Whether the joint lines end at rest, or at a tenth of their highest speed or less."""
    speeds = [abs(j['velocity']) for j in joint]
    return bool(speeds) and (speeds[-1] < 1e-6 or speeds[-1] <= 0.1 * max(speeds))


def assert_robot_kept_the_joint_safe(run, cut):
    """Assert the robot kept the joint safe alone through the cut; return whether it stepped.

    No brake; a step's excitation zeroed within the wall's timeout (kept through a cut
    shorter than that); the joint coming to rest before the link comes back. Whether a step
    was on at the cut is what the robot saw: a cut meant for between two trials can come
    after the next step began, on a loaded machine (the test sees the trial's record late).
    """
    stepping = run.monitor.stepping_at(cut.down)
    print(f'link down {cut.seconds:g} s with the robot {"in" if stepping else "between"} '
          'steps')
    statuses = run.monitor.between('status', cut.down, cut.up)
    assert not any(s['braked'] for s in statuses), statuses
    zeroed = [at - cut.down_wall for at in log_lines(run.wall(), ZEROED)]
    if stepping and cut.seconds > EXCITATION_TIMEOUT_S:
        assert len(zeroed) == 1 and 0 < zeroed[0] <= EXCITATION_TIMEOUT_S + 0.5, (
            zeroed, run.wall().tail())
    else:
        assert zeroed == [], run.wall().tail()
    if cut.seconds > EXCITATION_TIMEOUT_S + 0.5:        # the loop ran on without a pacer
        # Coming to rest alone: the loop runs on at 150 (a loaded machine) to 1000 ticks a
        # second here, and the joint needs some 200 ticks (the trial's gains) to 500 (the
        # parking's) to be at rest: at the end of the cut it is, or it is slowing down.
        joint = run.monitor.between('joint', cut.down + EXCITATION_TIMEOUT_S, cut.up)
        assert coming_to_rest(joint), joint
        assert log_lines(run.loop['joint_driver'], 'pace: /experiment silent for 2 s')
    return stepping


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize('when', ['step', 'between'])
@pytest.mark.parametrize('seconds', [0.5, 3.0])
def test_a_short_link_outage_repeats_what_it_spoiled(two_hosts, tmp_path, one_host,
                                                     seconds, when):
    bag = tmp_path / 'bag'
    run = Run(two_hosts, tmp_path, lockstep_loop(), bag, analysis=False)
    wait_for_cut(run, when)
    cut = Cut(two_hosts, seconds)
    assert experiment_code(two_hosts, run) == 0, run.experiment.tail()
    stepping = assert_robot_kept_the_joint_safe(run, cut)
    assert_uninterrupted(bag, one_host)
    attempts = read_trials(bag)[1]
    print(f'link down {seconds:g} s ({when}): attempts '
          f'{[(r["trial"], r["verdict"], r["reason"][:60]) for r in attempts]}')
    if seconds < EXCITATION_TIMEOUT_S:
        # The lockstep loop waited for its recorder (loop.pace) and went on: nothing spoiled.
        assert len(attempts) == 3, attempts
        progress = [j['states'] for j in run.monitor.between('joint', cut.down + 0.1, cut.up)]
        assert progress and progress[-1] - progress[0] <= 200, progress
        print(f'the loop ran {progress[-1] - progress[0]} states on during the cut')
    elif stepping:
        # The step's excitation went stale at the wall, the loop ran on without its
        # recorder: that attempt is run again, the one before it is kept as it was.
        repeated = [r for r in attempts if r['repeated']]
        assert [(r['trial'], r['verdict']) for r in repeated] in (
            [(1, 'incomplete')], [(1, 'disturbed')]), repeated
        assert attempts[0] == finals(bag)[0]


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize('when', ['step', 'between'])
def test_a_long_link_outage_ends_the_run_and_a_resume_gives_the_uninterrupted_result(
        two_hosts, tmp_path, one_host, when):
    bag = tmp_path / 'bag'
    run = Run(two_hosts, tmp_path, lockstep_loop(), bag, analysis=False)
    wait_for_cut(run, when)
    done = len(finals(bag))
    cut = Cut(two_hosts, LONG_CUT_S)
    # The experiment gave up after loop_timeout, said why, kept its bag and the values to
    # restore (the loop nodes could not be reached).
    assert experiment_code(two_hosts, run, timeout=10) == 3, run.experiment.tail()
    lost = f'experiment stopped early: lost the loop: no joint_states for {LOOP_TIMEOUT_S:g}'
    stopped = log_lines(run.experiment, lost)
    assert len(stopped) == 1, run.experiment.tail()
    assert LOOP_TIMEOUT_S <= stopped[0] - cut.down_wall <= LOOP_TIMEOUT_S + 2.0
    assert 'loop NOT restored (no answer)' in run.experiment.stderr()
    assert sidecar_path(bag).exists()
    kept = finals(bag)
    assert len(kept) >= done and outcomes(kept) == outcomes(one_host[1])[:len(kept)]
    assert_robot_kept_the_joint_safe(run, cut)
    # The robot dropped the silent workstation (its experiment with it) within the lease.
    graphs = run.monitor.between('graph', cut.down + LEASE_S + 0.5, cut.up)
    assert graphs and not any('experiment' in g['nodes'] for g in graphs), graphs
    # The workstation starts the experiment again: it restores the loop first, goes on.
    resumed = run.start_experiment(resume=True)
    assert experiment_code(two_hosts, run) == 0, resumed.tail()
    assert 'did not restore the loop: restoring' in resumed.stderr()
    assert not sidecar_path(bag).exists()
    assert_uninterrupted(bag, one_host)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_experiment_killed_mid_step_then_resumed_gives_the_uninterrupted_result(
        two_hosts, tmp_path, one_host):
    bag = tmp_path / 'bag'
    run = Run(two_hosts, tmp_path, lockstep_loop(), bag, analysis=False)
    wait_for_cut(run, 'step')
    killed, killed_wall = time.monotonic(), time.time()
    run.experiment.popen.kill()
    assert experiment_code(two_hosts, run, timeout=10) == -9
    two_hosts.wait_until(lambda: log_lines(run.wall(), ZEROED), EXCITATION_TIMEOUT_S + 3,
                         'the stale excitation zeroed')
    assert log_lines(run.wall(), ZEROED)[0] - killed_wall <= EXCITATION_TIMEOUT_S + 0.5
    two_hosts.wait_until(lambda: log_lines(run.loop['joint_driver'], 'pace: /experiment'), 10,
                         'the loop going on without its recorder')
    # The joint comes to rest within ticks of the loop running on alone, which a loaded
    # machine may run at 150 a second (measured): wait for it, bounded.
    two_hosts.wait_until(lambda: at_rest(run.monitor.between('joint', time.monotonic() - 0.5,
                                                             time.monotonic())),
                         30, 'the joint at rest')
    assert not any(s['braked'] for s in run.monitor.between('status', killed, time.monotonic()))
    assert sidecar_path(bag).exists()
    resumed = run.start_experiment(resume=True)
    assert experiment_code(two_hosts, run) == 0, resumed.tail()
    assert 'did not restore the loop: restoring' in resumed.stderr()
    assert_uninterrupted(bag, one_host)
