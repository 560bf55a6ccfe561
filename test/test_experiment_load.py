"""The experiment node in lockstep under a CPU load the test makes: nothing lost, nothing stalls.

Nothing is judged from a trial with a gap (docs/CONTRACT.md, The trials topic).

Four busy processes (two per core of the 2-core machine: the load under which the demo
stalled at its fifth trial and recorded false safety stops) run for the test's duration and
are killed after it; the run is the demo's (its parking gains, dampings 25 and 35).  The loop
may slow down but the record must stay complete: every trial complete, the bag holds every
tick of every trial window (states and commands), every verdict and every settled trial's C*
is the theory's, and the run ends with exit 0.
"""

import subprocess
import sys

from haptic_settle.bag.reader import stream_bag
from haptic_settle.bag.writer import read_trials
from haptic_settle.cli.bringup import loop_parameters, write_params_file
from haptic_settle.theory.costmap import settling_costs
from haptic_settle.theory.stability import is_stable
import numpy as np
import pytest

INERTIA = 0.19
PERIOD = 1e-3
PERIOD_NS = 1_000_000
INTRINSIC = 2
#: Busy processes: two per core of the machine the tests are measured on.
BUSY_PROCESSES = 4
#: Each busy process ends by itself after this (s), should the test process die.
BUSY_SECONDS = 170


class Stamps:
    """A bag sink keeping the stamps of ``joint_states`` and ``joint_command``."""

    def __init__(self):
        self.states, self.commands = [], []

    def state(self, stamp_ns, position, velocity, effort):
        self.states.append(stamp_ns)

    def command(self, stamp_ns, effort):
        self.commands.append(stamp_ns)

    def event(self, data):
        pass


def missing_ticks(stamps, first_ns, last_ns):
    """Ticks of ``[first_ns, last_ns]`` without a stamp in ``stamps``."""
    wanted = np.arange(first_ns, last_ns + 1, PERIOD_NS)
    return int(np.count_nonzero(~np.isin(wanted, np.asarray(stamps, dtype=np.int64))))


@pytest.fixture
def cpu_load():
    """Busy processes on every core for the test's duration (bounded; killed after)."""
    busy = [subprocess.Popen([sys.executable, '-c',
                              f'import time\nend = time.monotonic() + {BUSY_SECONDS}\n'
                              'while time.monotonic() < end:\n    pass\n'])
            for _ in range(BUSY_PROCESSES)]
    yield busy
    for process in busy:
        process.kill()
        process.wait(10)


@pytest.mark.ros
@pytest.mark.serial
@pytest.mark.timeout(240)
def test_lockstep_under_cpu_load_every_tick_of_every_trial_is_in_the_bag(ros_graph, tmp_path,
                                                                         cpu_load):
    params_file = write_params_file(loop_parameters('mock', {}), tmp_path / 'loop.yaml')
    # The single layout (as the demo runs it): the fastest lockstep loop, so the recorder
    # has the least time per sample.
    ros_graph.start(sys.executable, '-m', 'haptic_settle.cli.bringup', params_file=params_file,
                    node='joint_driver')
    bag = tmp_path / 'bag'
    experiment = ros_graph.start(
        sys.executable, '-m', 'haptic_settle.nodes.experiment', node=None, expect_exit=True,
        params={'bag': str(bag), 'trial_ticks': 20000, 'damping_list': [25.0, 35.0],
                'K_coarse_step': 1000.0, 'refine_fraction': 0.2, 'added_delays_ticks': [0],
                'park_stiffness': 300.0, 'park_damping': 15.0})
    assert all(process.poll() is None for process in cpu_load)     # loaded throughout
    assert experiment.wait(200) == 0, experiment.tail()
    assert all(process.poll() is None for process in cpu_load)
    _, records = read_trials(bag)
    finals = [r for r in records if not r.get('repeated')]
    assert [r['trial'] for r in finals] == list(range(len(finals))) and len(finals) >= 20
    stamps = Stamps()
    stream_bag(bag, stamps)
    lost = missing_ticks(stamps.states, min(stamps.states), max(stamps.states))
    print(f'{len(records)} attempts for {len(finals)} trials; joint_states ticks lost over '
          f'the whole bag: {lost}')
    for record in finals:
        assert record['verdict'] in ('settled', 'unstable'), record
        assert record['missing_samples'] == 0 and not record['disturbed'], record
        # The trial window: from the rest before the excitation to the end.
        first = record['onset_ns'] - (INTRINSIC + 8 + 5) * PERIOD_NS
        assert missing_ticks(stamps.states, first, record['end_ns']) == 0, record
        assert missing_ticks(stamps.commands, first, record['end_ns'] - INTRINSIC * PERIOD_NS
                             ) == 0, record
        alpha, beta = record['K'] * PERIOD ** 2 / INERTIA, record['B'] * PERIOD / INERTIA
        d = INTRINSIC + record['added_delay_ticks']
        if record['verdict'] == 'settled':
            assert is_stable(alpha, beta, d), record
            assert record['Cstar'] == float(settling_costs(alpha, beta, d, discrete=True)), record
        else:   # unstable, or too slow for the trial window (hold included)
            assert not is_stable(alpha, beta, d) or (
                'not settled' in record['reason'] and float(
                    settling_costs(alpha, beta, d, discrete=True)) > 15000), record
