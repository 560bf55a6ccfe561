"""Real-time hygiene without ROS: affinity, SCHED_FIFO, wake-up latency, idle-only GC."""

import gc
import os
from pathlib import Path
import struct
import threading

from haptic_settle.loop.realtime import (
    CPU_DMA_LATENCY,
    IdleCollector,
    set_cpu_affinity,
    set_executor_threads_priority,
    set_realtime_priority,
    thread_ids,
    WakeupLatency,
)
import pytest

pytestmark = pytest.mark.foreground  # it sets the scheduler, from SCHED_OTHER, and wakes on time


@pytest.fixture
def gc_state():
    """Restore the collector of the test process whatever the test did."""
    enabled = gc.isenabled()
    yield
    gc.unfreeze()
    if enabled:
        gc.enable()


def test_affinity_off_leaves_the_cores_alone():
    before = os.sched_getaffinity(0)
    assert set_cpu_affinity([]) == (True, 'cpu_affinity: off (all cores)')
    assert os.sched_getaffinity(0) == before


def test_affinity_to_the_cores_already_allowed_is_applied():
    cores = sorted(os.sched_getaffinity(0))
    ok, message = set_cpu_affinity(cores)
    assert ok and message.startswith(f'cpu_affinity: pinned to cores {cores}')
    assert sorted(os.sched_getaffinity(0)) == cores


def test_affinity_to_a_missing_core_is_refused_in_one_line_and_changes_nothing():
    before = os.sched_getaffinity(0)
    ok, message = set_cpu_affinity([4096])
    assert not ok
    assert '\n' not in message and 'refused by the OS' in message and '[4096]' in message
    assert os.sched_getaffinity(0) == before


def test_priority_off_and_out_of_range():
    assert set_realtime_priority(0) == (True, 'realtime_priority: off (SCHED_OTHER)')
    ok, message = set_realtime_priority(1000)
    assert not ok and 'refused' in message and '\n' not in message
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


class FakeClock:

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_collector_freezes_at_start_and_collects_only_while_idle(gc_state):
    clock = FakeClock()
    collector = IdleCollector(1.0, clock)
    assert collector.poll() is None and collector.started      # the first poll: start-up done
    assert not gc.isenabled() and gc.get_freeze_count() > 0
    collector.excitation(15.0)                                 # a trial's step is running
    clock.now = 5.0
    assert collector.poll() is None and collector.collections == 0
    collector.excitation(0.0)                                  # parked again
    assert collector.poll() is not None and collector.collections == 1
    clock.now = 5.5                                            # not due yet
    assert collector.poll() is None and collector.collections == 1
    clock.now = 6.6
    assert collector.poll() is not None and collector.collections == 2
    assert not gc.isenabled()                                  # a collection does not re-enable
    collector.stop()
    assert gc.isenabled() and gc.get_freeze_count() == 0


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO granted only with privileges')
def test_priority_is_the_calling_threads_and_not_the_threads_it_starts():
    """Only the caller runs SCHED_FIFO; a thread it starts later begins under SCHED_OTHER."""
    seen = {}

    def loop_thread():          # stands for the executor thread (the test's stays untouched)
        seen['result'] = set_realtime_priority(1)
        seen['caller'] = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
        child = threading.Thread(
            target=lambda: seen.__setitem__('child', os.sched_getscheduler(0)))
        child.start()
        child.join()

    thread = threading.Thread(target=loop_thread)
    thread.start()
    thread.join()
    assert seen['result'][0], seen['result']
    assert seen['caller'] == os.SCHED_FIFO
    assert seen['child'] == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO granted only with privileges')
def test_executor_threads_are_the_unnamed_ones_started_since():
    started = thread_ids()
    stop = threading.Event()
    timer, middleware = (threading.Thread(target=stop.wait, args=(30.0,), daemon=True)
                         for _ in range(2))
    try:
        timer.start()
        middleware.start()
        Path(f'/proc/self/task/{middleware.native_id}/comm').write_text('dds.ev.9')
        assert set_executor_threads_priority(0, started) == (
            True, 'realtime_priority: off (SCHED_OTHER)')
        assert os.sched_getscheduler(timer.native_id) == os.SCHED_OTHER
        ok, message = set_executor_threads_priority(1, started)
        assert ok, message
        assert message.startswith('realtime_priority: SCHED_FIFO 1 for the threads the '
                                  f'executor started (python {timer.native_id}: ')
        policy = os.sched_getscheduler(timer.native_id) & ~os.SCHED_RESET_ON_FORK
        assert policy == os.SCHED_FIFO
        assert os.sched_getscheduler(middleware.native_id) == os.SCHED_OTHER
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
    finally:
        if timer.native_id is not None:
            os.sched_setscheduler(timer.native_id, os.SCHED_OTHER, os.sched_param(0))
        stop.set()
    assert set_executor_threads_priority(1, thread_ids())[1] == (
        'realtime_priority: the executor started no thread (its timers run in the executor '
        'thread)')


def _open_fds(path):
    return [fd for fd in os.listdir('/proc/self/fd')
            if os.path.realpath(f'/proc/self/fd/{fd}') == os.path.realpath(path)]


def test_wakeup_latency_is_held_while_the_device_stays_open(tmp_path):
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'')
    wakeup = WakeupLatency(str(device))
    assert wakeup.hold(-1) == (True, 'cpu_dma_latency: off (idle states as the kernel chooses)')
    assert not wakeup.held and device.read_bytes() == b''
    ok, message = wakeup.hold(0)
    assert ok and message.endswith('while this process runs (idle CPUs poll)')
    assert device.read_bytes() == struct.pack('=i', 0) and len(_open_fds(device)) == 1
    assert wakeup.hold(20)[0]  # a new limit replaces the old: one request held
    assert device.read_bytes()[-4:] == struct.pack('=i', 20) and len(_open_fds(device)) == 1
    wakeup.release()
    assert not wakeup.held and _open_fds(device) == []


def test_refused_wakeup_latency_is_one_line_and_keeps_what_was_held(tmp_path):
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'')
    wakeup = WakeupLatency(str(device))
    assert wakeup.hold(0)[0]
    wakeup.path = str(tmp_path / 'missing' / 'cpu_dma_latency')
    ok, message = wakeup.hold(0)
    assert not ok and 'refused by the OS' in message and '\n' not in message
    assert wakeup.held and len(_open_fds(device)) == 1
    wakeup.release()


@pytest.mark.skipif(not os.access(CPU_DMA_LATENCY, os.W_OK), reason='needs root')
def test_wakeup_latency_reaches_the_kernel():
    wakeup = WakeupLatency()
    assert wakeup.hold(0)[0]
    try:
        with open(CPU_DMA_LATENCY, 'rb') as device:  # reads the CPUs' limit in force
            assert struct.unpack('=i', device.read(4))[0] == 0
    finally:
        wakeup.release()
