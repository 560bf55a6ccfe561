"""The host's wake-up latency and its bound on clean trial windows (``host-check``)."""

import os
from pathlib import Path
import subprocess
import sys

from haptic_settle.loop.host_latency import HostLatency, measure_wakeups, stall_free_share
import numpy as np
import pytest

pytestmark = pytest.mark.foreground  # it measures this host's wake-ups

SCRIPT = Path(sys.executable).with_name('haptic-settle')
PERIOD = 1e-3


def test_share_counts_every_window_a_stall_touches():
    lateness = np.zeros(100)
    lateness[50] = 2e-3  # one stall over one period
    # Windows of 10 ticks start at 0..90 (91 of them); those starting at 41..50 hold tick 50.
    assert stall_free_share(lateness, 10, PERIOD) == pytest.approx(81 / 91)
    assert stall_free_share(lateness, 1, PERIOD) == pytest.approx(99 / 100)
    assert stall_free_share(lateness, 100, PERIOD) == 0.0
    assert stall_free_share(lateness, 100, 3e-3) == 1.0  # the budget survives it


def test_share_of_a_random_host_is_the_independent_probability():
    rng = np.random.default_rng(7)
    p = 0.002
    lateness = np.where(rng.random(400_000) < p, 1.5e-3, 50e-6)
    assert stall_free_share(lateness, 200, PERIOD) == pytest.approx((1 - p) ** 200, abs=0.02)


def test_share_refuses_windows_the_measurement_cannot_hold():
    with pytest.raises(ValueError, match='measure longer'):
        stall_free_share(np.zeros(10), 11, PERIOD)
    with pytest.raises(ValueError):
        stall_free_share(np.zeros(10), 0, PERIOD)


def test_stalls_are_runs_of_late_wakeups():
    lateness = np.array([0, 2, 1.5, 0, 0, 3, 0, 1.2]) * 1e-3
    host = HostLatency(lateness, PERIOD, 'test')
    assert host.stalls(PERIOD) == 3
    assert host.stalls(2.5e-3) == 1
    assert host.stalls(0.0) == 3
    lines = host.summary(2, 0.5e-3)
    assert lines[0].startswith('8 wake-ups at 1000 Hz')
    assert '/ 3.000 ms' in lines[1]  # the maximum
    # any loop: windows of 2 free of lateness > 1 ms: (3,4) only, of 7
    assert lines[2].startswith('any loop: ') and f'{100 / 7:.1f} % of 2-tick' in lines[2]
    assert lines[3].startswith('a loop with a 0.5 ms round trip: ')


def test_measurement_runs_on_the_core_asked_and_never_wakes_early():
    before = os.sched_getaffinity(0)
    core = sorted(before)[-1]
    host = measure_wakeups(0.3, PERIOD, core=core, priority=0)
    # One per tick, each measured (none left at its initial 0) and none early.
    assert host.lateness_s.size == 300 and host.lateness_s.min() > 0.0
    assert host.settings.startswith(f'core {core}, SCHED_OTHER, cpu_dma_latency: off')
    assert os.sched_getaffinity(0) == before  # the caller's thread stays where it was


def test_an_error_in_the_measuring_thread_reaches_the_caller(monkeypatch):
    import haptic_settle.loop.host_latency as host_latency

    def broken(core, priority):
        raise RuntimeError('the thread failed')
    monkeypatch.setattr(host_latency, '_settle_thread', broken)
    with pytest.raises(RuntimeError, match='the thread failed'):
        measure_wakeups(0.01, PERIOD)


def test_measurement_says_when_the_os_refuses():
    highest = os.sched_get_priority_max(os.SCHED_FIFO)
    host = measure_wakeups(0.02, PERIOD, priority=highest + 1)
    assert f'SCHED_FIFO {highest + 1} refused' in host.settings
    with pytest.raises(ValueError, match='positive'):
        measure_wakeups(0.0)


def test_progress_is_reported_while_it_measures():
    seen = []
    measure_wakeups(0.25, PERIOD, progress=lambda done, total: seen.append((done, total)),
                    progress_every_s=0.05)
    assert seen and all(total == pytest.approx(0.25) for _, total in seen)
    assert [done for done, _ in seen] == sorted(done for done, _ in seen)


def run(*args):
    return subprocess.run([str(SCRIPT), 'host-check', *args], capture_output=True, text=True,
                          timeout=60, check=False)


@pytest.mark.slow
def test_host_check_reports_and_requires():
    result = run('--duration', '0.5', '--window-ticks', '100', '--priority', '0',
                 '--cpu-dma-latency', '-1')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == f'host-check: measuring 0.5 s on core {max(os.sched_getaffinity(0))}...'
    assert lines[1].startswith('host-check: 500 wake-ups at 1000 Hz')
    assert 'of 100-tick trial windows free of them' in lines[-1]
    # A budget of 1 us: no sleeping thread wakes that punctually, every window is spoiled.
    result = run('--duration', '0.3', '--window-ticks', '10', '--priority', '0',
                 '--cpu-dma-latency', '-1', '--loop-latency-ms', '0.999', '--require', '0.5')
    assert result.returncode == 1
    assert 'below the required 50 % of clean trial windows' in result.stderr


@pytest.mark.slow
@pytest.mark.parametrize('args, error', [
    (('--duration', '0'), '--duration must be positive, got 0'),
    (('--duration', '1', '--window-ticks', '5000'), 'longer than the measurement'),
    (('--loop-latency-ms', '1'), 'leaves no budget'),
    (('--require', '2'), '--require must be a share 0..1, got 2'),
    (('--window-ticks', '0.5'), '--window-ticks must be a whole number of ticks'),
    (('--window-ticks', '0'), '--window-ticks must be at least 1, got 0'),
])
def test_host_check_refuses_bad_options_in_one_line(args, error):
    result = run(*args)
    assert result.returncode == 2
    assert result.stderr.count('\n') == 1 and error in result.stderr, result.stderr
    assert result.stdout == ''
