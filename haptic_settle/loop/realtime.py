"""Real-time hygiene of a loop process: CPU affinity, SCHED_FIFO priority, idle-only GC.

Pure Python (no rclpy): the nodes declare the parameters and call these
(:mod:`haptic_settle.nodes.hygiene`).

- :func:`set_cpu_affinity` pins every thread of the process to a set of cores (Linux
  ``sched_setaffinity`` acts on one thread: the DDS threads rclpy started before the node
  are pinned one by one through ``/proc/self/task``).
- :func:`set_realtime_priority` puts the calling thread (the node's executor) and Fast
  DDS's receive threads (``dds.shm.<port>``, ``dds.udp.<port>``: they hand the loop its
  messages) under ``SCHED_FIFO`` at a priority, and no other thread: the middleware's
  events, watchdog and asynchronous writer threads stay under ``SCHED_OTHER``, and so do
  threads started later (``SCHED_RESET_ON_FORK``).  At the loop's priority on its pinned
  core, Fast DDS's writer thread, busy with a reader that had stopped taking samples (a
  recorder computing in its executor), took the core for good: the loop stopped ticking
  (needs root, ``CAP_SYS_NICE`` or an ``rtprio`` limit, ``ulimit -r``).
- :func:`set_executor_threads_priority` puts the threads rclpy's executor started once it
  spun (the EventsExecutor's timer thread) at the same priority: a timer's expiry wakes
  that thread, which hands the callback to the executor thread under a lock, so under
  ``SCHED_OTHER`` any other task on the core held the tick back (on this 2-core VM the
  kernel's DAMON thread ``kdamond``, up to 4 ms: README "Real time").
- :class:`WakeupLatency`: a limit on how long the CPUs' idle states may take to wake
  (``/dev/cpu_dma_latency``, held while the process runs): at 0 an idle CPU polls instead
  of halting, so a timer or a message wakes the loop at once rather than after the CPU
  (on a virtual machine: the hypervisor) has brought it back (needs root).
- :class:`IdleCollector`: the garbage collector frozen after start-up (``gc.freeze``: the
  start-up heap is never scanned again), automatic collection off, and a collection only
  while no excitation is in force, at most every ``interval_s`` (a trial's step response
  runs without a collector pause; reference counting still frees acyclic garbage at once).

Each setter returns ``(ok, message)``: whether the process now runs as asked (also when
the setting is off), and one line saying what was done or why the OS refused it; a
refusal changes nothing and the process runs on as before.
"""

import gc
import os
from pathlib import Path
import struct
import time

RT_HINT = 'needs root, CAP_SYS_NICE or an rtprio limit (ulimit -r, /etc/security/limits.conf)'


def thread_ids() -> list[int]:
    """Thread ids of this process (Linux), else ``[0]`` (the calling thread)."""
    try:
        return sorted(int(task.name) for task in Path('/proc/self/task').iterdir())
    except OSError:
        return [0]


RECEIVERS = ('dds.shm.', 'dds.udp.', 'dds.tcp.')
"""Name prefixes of Fast DDS's receive threads (``dds.shm.<port>``; the watchdog
``dds.shm.wdog`` has no port number and is left out)."""


def _thread_names() -> dict[int, str]:
    """``{tid: name}`` of this process's threads; one that ended meanwhile is left out."""
    names = {}
    for tid in thread_ids():
        try:
            names[tid] = Path(f'/proc/self/task/{tid}/comm').read_text().strip()
        except OSError:
            continue
    return names


def _receive_threads() -> list[int]:
    """Thread ids of this process's DDS receive threads (a :data:`RECEIVERS` name + port)."""
    return [tid for tid, name in _thread_names().items()
            if name.startswith(RECEIVERS) and name.rsplit('.', 1)[-1].isdigit()]


def _each_thread(apply, tids=None) -> None:
    """Apply ``apply(tid)`` to every thread (or ``tids``); one that ended is skipped."""
    for tid in thread_ids() if tids is None else tids:
        try:
            apply(tid)
        except ProcessLookupError:
            pass


def set_cpu_affinity(cores) -> tuple[bool, str]:
    """Pin every thread of this process to ``cores``.

    Parameters
    ----------
    cores : sequence of int
        CPU numbers; empty: leave the affinity alone.

    Returns
    -------
    tuple of (bool, str)
        Whether the process runs as asked, and one line saying so or why the OS refused.
    """
    cores = sorted({int(core) for core in cores})
    if not cores:
        return True, 'cpu_affinity: off (all cores)'
    before = sorted(os.sched_getaffinity(0))
    try:
        _each_thread(lambda tid: os.sched_setaffinity(tid, cores))
    except (OSError, ValueError) as error:
        _each_thread(lambda tid: os.sched_setaffinity(tid, before))
        return False, (f'cpu_affinity {cores} refused by the OS ({error}); running on cores '
                       f'{before}')
    return True, f'cpu_affinity: pinned to cores {cores} (of {before})'


def set_realtime_priority(priority: int) -> tuple[bool, str]:
    """Run the calling thread and the DDS receive threads under ``SCHED_FIFO``.

    See the module docstring; threads started afterwards begin under ``SCHED_OTHER``
    (``SCHED_RESET_ON_FORK``).

    Parameters
    ----------
    priority : int
        1..99 (``sched_get_priority_max``); 0: leave the scheduling alone.

    Returns
    -------
    tuple of (bool, str)
        Whether the process runs as asked, and one line saying so or why the OS refused.
    """
    if priority <= 0:
        return True, 'realtime_priority: off (SCHED_OTHER)'
    if not hasattr(os, 'SCHED_FIFO'):
        return False, f'realtime_priority {priority} refused: no SCHED_FIFO on this OS'
    highest = os.sched_get_priority_max(os.SCHED_FIFO)
    if priority > highest:
        return False, f'realtime_priority {priority} refused: the highest is {highest}'
    receivers = _receive_threads()
    refusal = _fifo([0, *receivers], priority)
    if refusal:
        return False, (f'realtime_priority {priority} refused by the OS ({refusal}): '
                       f'{RT_HINT}; running under SCHED_OTHER')
    return True, (f'realtime_priority: SCHED_FIFO {priority} (the executor thread and '
                  f'{len(receivers)} DDS receive threads)')


def _fifo(tids, priority: int) -> str | None:
    """Put ``tids`` under ``SCHED_FIFO`` at ``priority`` (children: ``SCHED_OTHER``).

    Return None, or the OS's reason for a refusal, after putting them all back under
    ``SCHED_OTHER``.
    """
    policy = os.SCHED_FIFO | getattr(os, 'SCHED_RESET_ON_FORK', 0)
    try:
        _each_thread(lambda tid: os.sched_setscheduler(tid, policy, os.sched_param(priority)),
                     tids)
    except OSError as error:
        _each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0)),
                     tids)
        return error.strerror
    return None


def set_executor_threads_priority(priority: int, started_before) -> tuple[bool, str]:
    """Run the threads the executor started under ``SCHED_FIFO`` at ``priority``.

    They are the threads of this process not in ``started_before`` (the ids
    :func:`thread_ids` gave at start-up, before the executor spun) that carry the main
    thread's name, as a thread started by native code without naming itself does: rclpy's
    EventsExecutor starts its timer thread when it first spins.  Named threads (the
    middleware's ``dds.*``) are left as :func:`set_realtime_priority` leaves them; so is a
    thread started after this call (``SCHED_RESET_ON_FORK``).  Call it from a callback of
    the spinning executor.

    Parameters
    ----------
    priority : int
        1..99 (the executor thread's); 0: leave the scheduling alone.
    started_before : collection of int
        Thread ids of the process at start-up.

    Returns
    -------
    tuple of (bool, str)
        Whether the threads run as asked, and one line saying so (with the threads'
        names) or why the OS refused.
    """
    if priority <= 0:
        return True, 'realtime_priority: off (SCHED_OTHER)'
    names = _thread_names()
    main = names.get(os.getpid())
    known = set(started_before)
    started = sorted(tid for tid, name in names.items() if tid not in known and name == main)
    if not started:
        return True, ('realtime_priority: the executor started no thread (its timers run '
                      'in the executor thread)')
    refusal = _fifo(started, priority)
    if refusal:
        return False, (f"realtime_priority {priority} refused by the OS for the executor's "
                       f'threads ({refusal}): {RT_HINT}; they run under SCHED_OTHER')
    listed = ', '.join(f'{names[tid]} {tid}' for tid in started)
    return True, (f'realtime_priority: SCHED_FIFO {priority} for the threads the executor '
                  f'started ({listed}: its timers)')


CPU_DMA_LATENCY = '/dev/cpu_dma_latency'
"""Linux's PM QoS device for the CPUs' wake-up latency (kernel docs: power/pm_qos_interface)."""


class WakeupLatency:
    """Hold a limit on the CPUs' wake-up latency for as long as this object holds it.

    While ``/dev/cpu_dma_latency`` stays open with a latency ``L`` (us) written to it, the
    kernel's cpuidle governor uses no idle state that takes longer than ``L`` to leave, on
    every CPU; ``L = 0`` keeps an idle CPU polling.  A loop that sleeps between ticks
    wakes from idle every tick: on a 2-core VM (cpuidle driver ``haltpoll``) a C loop's
    1 kHz wake-up was 68 to 80 us late at the median with halting allowed and 22 us with 0
    (``haptic-settle host-check``'s Python probe: 68 to 88 and 21 to 33 us; README
    "Real time").  ``cyclictest`` holds 0 by
    default.  It costs power: idle CPUs stay busy.  The limit ends with :meth:`release`
    (or the process).

    Parameters
    ----------
    path : str
        The PM QoS device (tests give another file).
    """

    def __init__(self, path: str = CPU_DMA_LATENCY):
        self.path = path
        self._fd = None

    @property
    def held(self) -> bool:
        """Whether a limit is held."""
        return self._fd is not None

    def hold(self, latency_us: int) -> tuple[bool, str]:
        """Hold ``latency_us`` (us; below 0: none, a limit held is given up); ``(ok, message)``.

        A refusal (no such device, no permission) changes nothing: a limit held before
        stays held.
        """
        if latency_us < 0:
            self.release()
            return True, 'cpu_dma_latency: off (idle states as the kernel chooses)'
        try:
            fd = os.open(self.path, os.O_WRONLY)
        except OSError as error:
            return False, (f'cpu_dma_latency {latency_us} us refused by the OS '
                           f'({error.strerror}: {self.path} needs root); idle CPUs may halt')
        try:
            os.write(fd, struct.pack('=i', latency_us))  # the kernel reads a native s32
        except OSError as error:
            os.close(fd)
            return False, (f'cpu_dma_latency {latency_us} us refused by the OS '
                           f'({error.strerror}); idle CPUs may halt')
        self.release()
        self._fd = fd
        return True, (f'cpu_dma_latency: {latency_us} us on every CPU while this process runs'
                      + (' (idle CPUs poll)' if latency_us == 0 else ''))

    def release(self) -> None:
        """Give the limit up (closing the device ends the request)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class IdleCollector:
    """Garbage collection only while the loop is idle (no excitation in force).

    Parameters
    ----------
    interval_s : float
        Collect at most this often while idle (s).
    clock : callable, optional
        Monotonic time in s (default ``time.monotonic``).

    Attributes
    ----------
    collections : int
        Collections run since :meth:`start`.
    longest_s : float
        The longest of them (s).
    """

    def __init__(self, interval_s: float, clock=time.monotonic):
        self.interval_s = interval_s
        self.clock = clock
        self.started = False
        self.active = False
        self.collections = 0
        self.longest_s = 0.0
        self._last = -float('inf')

    def start(self) -> None:
        """Collect once, freeze the surviving start-up heap, stop automatic collection."""
        gc.collect()
        gc.freeze()
        gc.disable()
        self.started = True
        self._last = self.clock()

    def excitation(self, torque: float) -> None:
        """Take the excitation in force (Nm): non-zero means a trial's step is running."""
        self.active = torque != 0.0

    def poll(self) -> float | None:
        """Start on the first call; later collect if idle and due; return its duration (s)."""
        if not self.started:
            self.start()
            return None
        now = self.clock()
        if self.active or now - self._last < self.interval_s:
            return None
        gc.collect()
        self._last = self.clock()
        took = self._last - now
        self.collections += 1
        self.longest_s = max(self.longest_s, took)
        return took

    def stop(self) -> None:
        """Give the process its automatic collector back (e.g. at shutdown)."""
        if self.started:
            gc.unfreeze()
            gc.enable()
            self.started = False
