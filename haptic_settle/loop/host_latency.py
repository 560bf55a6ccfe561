"""Wake-up latency of the host at the loop's rate: what bounds any loop's clean trials.

A loop that must answer every state within one period ``T`` cannot be on time across a
moment the host does not run it (a hypervisor taking the virtual CPU, a non-real-time
kernel, an SMI), whatever its code: if the driver wakes later than ``T`` after a tick was
due, its next tick comes before the answer to the last, and the joint holds an old
command (``docs/CONTRACT.md``, Stamps; :mod:`haptic_settle.loop.timing_audit` finds such a
tick).  A loop whose own round trip takes ``r`` of the period is late already when a
wake-up is later than ``T - r``.

This module measures what ``cyclictest`` (rt-tests) measures: one thread, on the loop's
core and at the loop's ``SCHED_FIFO`` priority, sleeps to each tick of a ``1/T`` schedule
and records how late it woke (:func:`measure_wakeups`).  :func:`stall_free_share` turns
that into the share of trial windows (``window_ticks`` consecutive ticks from the
excitation on, as the audit checks them) that no wake-up later than a budget touches:
while the host behaves as it did during the measurement, no loop with that budget can
have more trials clean at the first attempt (the host's stalls come and go: it estimates
the host's moment, and a run at a quieter moment can do better).

Pure Python and numpy (no rclpy); ``haptic-settle host-check`` prints it
(:mod:`haptic_settle.cli.host`), ``bench/realtime.py`` measures it around its runs.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
import threading
import time

from haptic_settle.loop.realtime import RT_HINT, WakeupLatency
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['HostLatency', 'measure_wakeups', 'stall_free_share']

NS_PER_S = 1_000_000_000


def stall_free_share(lateness_s: ArrayLike, window_ticks: int, budget_s: float) -> float:
    """Return the share of windows of ``window_ticks`` wake-ups none later than ``budget_s``.

    Every window of consecutive wake-ups counts (sliding by one tick), so a stall counts
    as often as the trials it would have spoiled.

    Parameters
    ----------
    lateness_s : array_like
        Lateness of each wake-up of a ``1/T`` schedule, s.
    window_ticks : int
        Length of a trial window, ticks (``audited_ticks`` of a trial).
    budget_s : float
        Lateness a loop survives, s (one period: any loop; less for a loop with a round
        trip of its own).

    Returns
    -------
    float
        The share, 0..1.

    :raises ValueError: if the window is not positive or longer than the measurement.
    """
    late = np.asarray(lateness_s, dtype=float) > budget_s
    if window_ticks < 1 or window_ticks > late.size:
        raise ValueError(f'a window of {window_ticks} ticks needs 1..{late.size} wake-ups '
                         '(measure longer)')
    spoiled = np.concatenate(([0], np.cumsum(late)))
    hits = spoiled[window_ticks:] - spoiled[:-window_ticks]
    return float(np.count_nonzero(hits == 0) / hits.size)


@dataclass(frozen=True)
class HostLatency:
    """Wake-ups of one measurement: lateness per tick of a ``1/period_s`` schedule.

    ``settings`` says on which core and under which scheduling the thread ran (or why
    the OS refused the asked ones).
    """

    lateness_s: NDArray[np.float64]
    period_s: float
    settings: str

    def stalls(self, budget_s: float) -> int:
        """Return the number of stalls: runs of consecutive wake-ups later than ``budget_s``."""
        late = np.concatenate(([False], self.lateness_s > budget_s))
        return int(np.count_nonzero(late[1:] & ~late[:-1]))

    def percentile_s(self, percent: float) -> float:
        """Return a percentile of the lateness, s."""
        return float(np.percentile(self.lateness_s, percent))

    def summary(self, window_ticks: int, loop_latency_s: float) -> list[str]:
        """Return the report: percentiles, stalls, and the bound on clean trial windows.

        Parameters
        ----------
        window_ticks : int
            Trial window, ticks.
        loop_latency_s : float
            The loop's own round trip (state out, its command in), s: the second bound is
            for a loop with a budget of ``period_s - loop_latency_s``.
        """
        period = self.period_s
        seconds = self.lateness_s.size * period
        lines = [f'{self.lateness_s.size} wake-ups at {1 / period:g} Hz ({seconds:.0f} s), '
                 f'{self.settings}',
                 'late by p50 / p99 / p99.9 / max: ' + ' / '.join(
                     f'{1e3 * self.percentile_s(p):.3f}' for p in (50, 99, 99.9))
                 + f' / {1e3 * self.lateness_s.max():.3f} ms']
        for label, budget in (('any loop', period),
                              (f'a loop with a {1e3 * loop_latency_s:g} ms round trip',
                               period - loop_latency_s)):
            share = stall_free_share(self.lateness_s, window_ticks, budget)
            lines.append(f'{label}: {self.stalls(budget) / seconds:.2f} stalls per second over '
                         f'{1e3 * budget:g} ms; {100 * share:.1f} % of {window_ticks}-tick '
                         'trial windows free of them (the most trials it could have clean at '
                         'the first attempt while this was measured)')
        return lines


def _settle_thread(core: int | None, priority: int) -> str:
    """Put the calling thread on ``core`` under ``SCHED_FIFO priority``; say what it got."""
    said = []
    if core is not None:
        try:
            os.sched_setaffinity(0, [core])
            said.append(f'core {core}')
        except (OSError, ValueError) as error:
            said.append(f'core {core} refused ({error}), on cores '
                        f'{sorted(os.sched_getaffinity(0))}')
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            said.append(f'SCHED_FIFO {priority}')
        except (OSError, AttributeError, OverflowError) as error:
            said.append(f'SCHED_FIFO {priority} refused ({error}: {RT_HINT}), SCHED_OTHER')
    else:
        said.append('SCHED_OTHER')
    return ', '.join(said)


def measure_wakeups(duration_s: float, period_s: float = 1e-3, core: int | None = None,
                    priority: int = 0, cpu_dma_latency_us: int = -1, progress=None,
                    progress_every_s: float = 5.0) -> HostLatency:
    """Measure how late a thread wakes to each tick of a ``1/period_s`` schedule.

    The thread is a new one (the caller's affinity and scheduling stay as they are); it
    sleeps to each tick of a fixed schedule (a late wake-up does not shift the next
    ticks, as the driver's timer does not) and records ``now - due``.

    Parameters
    ----------
    duration_s : float
        How long to measure, s.
    period_s : float
        The loop's period T, s.
    core : int, optional
        Run on this core (the loop's pinned core); default: wherever the OS puts it.
    priority : int
        ``SCHED_FIFO`` priority (the loop's ``realtime_priority``); 0: ``SCHED_OTHER``.
    cpu_dma_latency_us : int
        Hold this wake-up latency limit of the CPUs' idle states while measuring (the
        loop's ``cpu_dma_latency``, :class:`~haptic_settle.loop.realtime.WakeupLatency`);
        below 0: none.
    progress : callable, optional
        ``progress(done_s, duration_s)``, called from the calling thread every
        ``progress_every_s`` while the measurement runs.

    Returns
    -------
    HostLatency
        The lateness per tick and the settings the thread ran with.

    :raises ValueError: if the duration or the period is not positive.
    """
    if not (duration_s > 0 and period_s > 0):
        raise ValueError(f'duration and period must be positive, got {duration_s}, {period_s}')
    count = max(1, round(duration_s / period_s))
    period_ns = round(period_s * NS_PER_S)
    lateness_ns = np.zeros(count, dtype=np.int64)
    settings = []
    done = [0]
    failed = []

    def wake_up():
        try:
            settings.append(_settle_thread(core, priority))
            clock = time.monotonic_ns
            due = clock() + period_ns
            for tick in range(count):
                ahead = due - clock()
                if ahead > 0:
                    time.sleep(ahead / NS_PER_S)
                lateness_ns[tick] = clock() - due
                due += period_ns
                done[0] = tick + 1
        except Exception as error:  # handed to the caller below
            failed.append(error)

    wakeup = WakeupLatency()
    try:
        held = wakeup.hold(cpu_dma_latency_us)[1]
        thread = threading.Thread(target=wake_up, name='host_latency', daemon=True)
        thread.start()
        while thread.is_alive():
            thread.join(progress_every_s)
            if progress is not None and thread.is_alive():
                progress(done[0] * period_s, count * period_s)
    finally:
        wakeup.release()
    if failed:
        raise failed[0]
    return HostLatency(lateness_ns / NS_PER_S, period_s, f'{settings[0]}, {held}')
