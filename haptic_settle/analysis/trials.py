"""Cut the ``joint_states`` / ``joint_command`` streams into trials using the ``trials`` events.

docs/CONTRACT.md, Stamps: ``joint_states`` at tick ``j`` is stamped ``t0 + j T``, so the tick of
any stamp is ``round((stamp - t0) / T)``; ``joint_command`` carries the stamp of the
state it answers.  Each finished trial is announced by one ``trials`` JSON event with
its response window ``[start_ns, end_ns]`` (``onset_ns`` = stamp of the step onset
``n0``); a first ``{"event": "config", ...}`` event records the parameters, and other
``{"event": ...}`` records (the adaptive schedule's reports) are kept in ``notes``.

The cutter works on a stream: it buffers the recent samples (raw stamps, so that the
period may become known later), keeps a trial pending until both streams have passed
its end, then hands out a :class:`TrialData` with per-tick arrays and forgets the
samples no later trial can need.  Memory is bounded by the longest stretch between
two trial events (and by ``max_buffer``), never by the length of the bag.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_left
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['PRE_TICKS', 'TrialCutter', 'TrialData', 'parse_event']

#: Ticks kept before each onset ``n0``: they hold the excitation command at ``n0 - d``
#: (so delays up to ``PRE_TICKS - 4`` ticks are measurable) and the rest before it.
PRE_TICKS = 64
#: Samples buffered at most while no trial event arrives (about 5 min at 1 kHz).
MAX_BUFFER = 300_000


def parse_event(data: str) -> dict | None:
    """Return a ``trials`` message's JSON object, or ``None`` if it is not one.

    Parameters
    ----------
    data : str
        The message text.

    Returns
    -------
    dict or None
        The decoded event.
    """
    try:
        event = json.loads(data)
    except ValueError:
        return None
    return event if isinstance(event, dict) else None


@dataclass(frozen=True)
class TrialData:
    """The samples of one trial, one array element per tick from ``first_tick`` on.

    ``position`` (rad), ``velocity`` (rad/s), ``effort`` (Nm, torque applied over
    ``[j, j + 1)``) come from ``joint_states``; ``command`` (Nm) is the
    ``joint_command`` stamped with tick ``j``.  Missing samples are NaN.  Index
    ``onset`` is the step onset ``n0``; the response window ends at the last index.
    """

    event: dict
    period: float
    first_tick: int
    onset: int
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    command: NDArray[np.float64]

    @property
    def response(self) -> NDArray[np.float64]:
        """Positions at ticks ``n0, n0 + 1, ...`` to the end of the window (rad)."""
        return self.position[self.onset:]

    @property
    def missing(self) -> int:
        """Ticks of the response window without a ``joint_states`` sample."""
        return int(np.count_nonzero(np.isnan(self.response)))


class TrialCutter:
    """Streaming segmentation; implements :class:`haptic_settle.bag.reader.MessageSink`.

    Feed it with :meth:`state`, :meth:`command` and :meth:`event`; finished trials go
    to ``on_trial`` as soon as their samples are complete, or, without it, are
    collected with :meth:`pop_ready`; at the end of the stream call :meth:`finish`.
    """

    def __init__(self, period: float | None = None, pre_ticks: int = PRE_TICKS,
                 max_buffer: int = MAX_BUFFER,
                 on_trial: Callable[[TrialData], None] | None = None) -> None:
        self.period = period
        self.on_trial = on_trial
        self.config: dict = {}
        self.pre_ticks = pre_ticks
        self.max_buffer = max_buffer
        self.dropped_samples = 0
        self.bad_events = 0
        self.without_response: list[dict] = []
        self.notes: list[dict] = []
        self._t0: int | None = None
        self._stamps: list[int] = []
        self._position: list[float] = []
        self._velocity: list[float] = []
        self._effort: list[float] = []
        self._command_stamps: list[int] = []
        self._command: list[float] = []
        self._pending: list[dict] = []
        self._due = math.inf  # smallest end_ns among the pending trials
        self._ready: list[TrialData] = []
        self._last_command = -math.inf
        self._last_end: int | None = None

    # --- MessageSink ---------------------------------------------------------------
    def state(self, stamp_ns: int, position: float, velocity: float, effort: float) -> None:
        """Buffer one ``joint_states`` sample.

        Parameters
        ----------
        stamp_ns : int
            Stamp of the sample (ns).
        position, velocity, effort : float
            Joint position (rad), velocity (rad/s) and applied torque (Nm).
        """
        if self._t0 is None:
            self._t0 = stamp_ns
        self._stamps.append(stamp_ns)
        self._position.append(position)
        self._velocity.append(velocity)
        self._effort.append(effort)
        if stamp_ns >= self._due and (self._last_command >= self._due or not self._command_stamps):
            self._release(min(stamp_ns, self._last_command))
        elif len(self._stamps) > self.max_buffer:
            self._overflow()

    def command(self, stamp_ns: int, effort: float) -> None:
        """Buffer one ``joint_command``.

        Parameters
        ----------
        stamp_ns : int
            Stamp of the command (ns).
        effort : float
            Commanded torque (Nm).
        """
        self._command_stamps.append(stamp_ns)
        self._command.append(effort)
        if stamp_ns > self._last_command:
            self._last_command = stamp_ns

    def event(self, data: str) -> None:
        """Take one ``trials`` message (JSON): the config record, or a finished trial.

        Parameters
        ----------
        data : str
            The message text.
        """
        event = parse_event(data)
        if event is None:
            self.bad_events += 1
            return
        self.record(event)

    def record(self, event: dict) -> None:
        """Take one decoded ``trials`` event (what :meth:`event` parses).

        Parameters
        ----------
        event : dict
            The decoded event.
        """
        if event.get('event') == 'config':
            self.config = event
            if self.period is None and _positive(event.get('period')):
                self.period = float(event['period'])
            return
        if 'event' in event:
            self.notes.append(event)  # a report of the schedule (e.g. adaptive), no trial
            return
        if 'trial' in event and event.get('start_ns') is None and event.get('end_ns') is None:
            self.without_response.append(event)  # refused, or no onset: nothing recorded
            return
        try:
            end_ns = int(event['end_ns'])
            int(event['start_ns'])
        except (KeyError, TypeError, ValueError):
            self.bad_events += 1
            return
        if self.period is None and _positive(event.get('period')):
            self.period = float(event['period'])
        self._pending.append(event)
        self._due = min(self._due, end_ns)
        if self._stamps and self._stamps[-1] >= end_ns and (
                not self._command_stamps or self._last_command >= end_ns):
            self._release(self._stamps[-1])

    # --- output --------------------------------------------------------------------
    def pop_ready(self) -> list[TrialData]:
        """Return (and forget) the trials whose samples are complete.

        Returns
        -------
        list of TrialData
            The complete trials since the last call.
        """
        ready, self._ready = self._ready, []
        return ready

    def finish(self) -> list[TrialData]:
        """End of stream: cut every pending trial with the samples there are.

        Returns
        -------
        list of TrialData
            The trials not yet popped.
        """
        self._release(math.inf)
        return self.pop_ready()

    @property
    def buffered(self) -> int:
        """Samples held in the buffer now (``joint_states`` plus ``joint_command``)."""
        return len(self._stamps) + len(self._command_stamps)

    @property
    def pending(self) -> int:
        """Trial events still waiting for their samples."""
        return len(self._pending)

    # --- internals -----------------------------------------------------------------
    def _release(self, horizon: float) -> None:
        """Cut the pending trials that end at or before ``horizon`` (ns)."""
        period = self.period or self._estimated_period()
        keep = []
        for event in self._pending:
            if int(event['end_ns']) <= horizon and period:
                data = self._cut(event, period)
                self._last_end = int(event['end_ns'])
                if self.on_trial is None:
                    self._ready.append(data)
                else:
                    self.on_trial(data)
            else:
                keep.append(event)
        self._pending = keep
        self._due = min((int(e['end_ns']) for e in keep), default=math.inf)
        if period and self._last_end is not None:
            oldest = min([int(e.get('onset_ns', e['start_ns'])) for e in keep]
                         + [self._last_end])
            self._forget_before(oldest - round(self.pre_ticks * period * 1e9))

    def _estimated_period(self) -> float | None:
        """Median stamp step of the buffered states (s), when no event gave the period."""
        if len(self._stamps) < 3:
            return None
        step = float(np.median(np.diff(np.asarray(self._stamps[:1000], dtype=np.int64)))) * 1e-9
        return step if step > 0 else None

    def _cut(self, event: dict, period: float) -> TrialData:
        """Return the trial's samples on its tick grid (NaN where a tick has no sample)."""
        t0 = self._t0 or 0
        period_ns = period * 1e9
        onset_tick = round((int(event.get('onset_ns', event['start_ns'])) - t0) / period_ns)
        end_tick = round((int(event['end_ns']) - t0) / period_ns)
        first_tick = onset_tick - self.pre_ticks
        length = max(end_tick - first_tick + 1, self.pre_ticks + 1)
        low = t0 + round((first_tick - 0.5) * period_ns)
        high = t0 + round((first_tick + length - 0.5) * period_ns)
        arrays = []
        for stamps, values in ((self._stamps, (self._position, self._velocity, self._effort)),
                               (self._command_stamps, (self._command,))):
            i, j = bisect_left(stamps, low), bisect_left(stamps, high)
            ticks = np.rint((np.asarray(stamps[i:j], dtype=np.int64) - t0) / period_ns)
            index = ticks.astype(np.int64) - first_tick
            inside = (index >= 0) & (index < length)
            for series in values:
                column = np.full(length, np.nan)
                column[index[inside]] = np.asarray(series[i:j], dtype=np.float64)[inside]
                arrays.append(column)
        position, velocity, effort, command = arrays
        return TrialData(event=event, period=period, first_tick=first_tick,
                         onset=self.pre_ticks, position=position, velocity=velocity,
                         effort=effort, command=command)

    def _forget_before(self, stamp_ns: int) -> None:
        """Drop the buffered samples stamped before ``stamp_ns`` (ns)."""
        for stamps, series in ((self._stamps, (self._position, self._velocity, self._effort)),
                               (self._command_stamps, (self._command,))):
            i = bisect_left(stamps, stamp_ns)
            if i:
                del stamps[:i]
                for values in series:
                    del values[:i]

    def _overflow(self) -> None:
        """No trial event for ``max_buffer`` samples: drop the older half of the buffer."""
        half = len(self._stamps) // 2
        self.dropped_samples += half
        self._forget_before(self._stamps[half])


def _positive(value) -> bool:
    """Whether ``value`` is a finite number > 0."""
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0
