"""An exact delay line counted in ticks (samples), not in wall time.

The delay node of the loop (paper Fig. 1b / Fig. 2: the delay block ``z^-d``) holds each
state back by ``delay_ticks`` samples: after it has received the state of tick ``j`` it
emits the state of tick ``j - delay_ticks``, one output per input, so a lockstep loop
never stalls.  The items themselves are passed through untouched (stamps unchanged).

Pre-fill: before ``delay_ticks`` items have arrived there is nothing old enough to emit;
the line then repeats the oldest item it has (at start: the first item), as if the
joint had rested there forever.  Resizing at run time follows the same rule:

- smaller ``delay_ticks``: the items that are now too old are skipped, the next output
  is exactly ``delay_ticks`` behind the input;
- larger ``delay_ticks``: the last output is repeated (held) until the input is
  ``delay_ticks`` ahead of it; afterwards every output is exactly ``delay_ticks`` behind.

Every input is emitted at most once after the pre-fill, and never out of order.

:class:`StateStream` tells, from the stamps and the driver's start events, a new state
from a lockstep re-send and from the first state of a restarted driver (docs/CONTRACT.md,
Stamps): the delay node drops re-sends and restarts its line on a new driver run, the
wall forgets the damper's previous sample there.
"""

from collections import deque


def check_delay_ticks(delay_ticks, max_delay_ticks):
    """Return a reason why ``delay_ticks`` is unusable, or ``None`` if it is fine."""
    for name, value in (('delay_ticks', delay_ticks), ('max_delay_ticks', max_delay_ticks)):
        if isinstance(value, bool) or not isinstance(value, int):
            return f'{name} must be an integer, got {value!r}'
        if value < 0:
            return f'{name} must be >= 0, got {value}'
    if delay_ticks > max_delay_ticks:
        return f'delay_ticks {delay_ticks} exceeds max_delay_ticks {max_delay_ticks}'
    return None


class DelayLine:
    """Delay a stream of items by an integer number of items.

    :param delay_ticks: initial delay in ticks (items), ``0 <= delay_ticks <= max_delay_ticks``.
    :param max_delay_ticks: the largest delay :meth:`resize` accepts.
    :raises ValueError: on a negative, non-integer or too large delay.
    """

    def __init__(self, delay_ticks: int, max_delay_ticks: int):
        reason = check_delay_ticks(delay_ticks, max_delay_ticks)
        if reason:
            raise ValueError(reason)
        self.max_delay_ticks = max_delay_ticks
        self._delay_ticks = delay_ticks
        self._pending = deque(maxlen=max_delay_ticks + 1)
        self._held = None
        self._started = False

    @property
    def delay_ticks(self) -> int:
        """The delay in force, in ticks."""
        return self._delay_ticks

    def resize(self, delay_ticks: int) -> None:
        """Change the delay; takes effect with the next :meth:`push`.

        :raises ValueError: on a negative, non-integer or too large delay (the old one stays).
        """
        reason = check_delay_ticks(delay_ticks, self.max_delay_ticks)
        if reason:
            raise ValueError(reason)
        self._delay_ticks = delay_ticks

    def restart(self) -> None:
        """Forget every item: the next :meth:`push` pre-fills the line as at the start."""
        self._pending.clear()
        self._held = None
        self._started = False

    def push(self, item):
        """Add the newest item; return the item to emit now (``delay_ticks`` items older)."""
        pending = self._pending
        pending.append(item)
        if not self._started:
            self._held = item
            self._started = True
        while len(pending) > self._delay_ticks:
            self._held = pending.popleft()
        return self._held


NEW, RESEND, RESTART = 'new', 'resend', 'restart'
"""What :meth:`StateStream.take` makes of a state."""
STREAM_GAP_TICKS = 100
"""The wall takes stamps that jump ahead by more than this many ticks as a new run (a
restarted realtime driver; within a run a delay decrease skips at most
``max_delay_ticks`` states, and a wall that lost 100 states has no damper estimate)."""


class StateStream:
    """The stamps of one driver run: new states, re-sends, and where a new run starts.

    Within a run the stamps increase by one period per tick, and a lockstep driver
    re-sends the state it waits an answer for (the same stamp).  A state older than the
    last one (a restarted lockstep driver counts from 0 again) or, with ``gap_ns``, newer
    by more than that, starts a new run; so does a ``driver_status`` start event of
    another driver session (:meth:`new_session`; a restarted realtime driver's stamps
    jump forward), unless the stamps already showed that restart.

    Parameters
    ----------
    gap_ns : int, optional
        A forward jump of the stamps larger than this (ns) is a new run too (None: never).
    """

    def __init__(self, gap_ns: int | None = None):
        self.gap_ns = gap_ns
        self.last_stamp = None
        self.session = None
        self._restart_unannounced = False

    def take(self, stamp_ns: int) -> str:
        """Classify the state stamped ``stamp_ns``: NEW, RESEND or RESTART."""
        last = self.last_stamp
        if last is not None and stamp_ns == last:
            return RESEND
        self.last_stamp = stamp_ns
        if last is None:
            return NEW
        if stamp_ns < last or (self.gap_ns is not None and stamp_ns - last > self.gap_ns):
            self._restart_unannounced = True
            return RESTART
        return NEW

    def new_session(self, session) -> bool:
        """Take a driver start event of ``session``; return whether a new run starts here.

        The first session seen is the running driver's; another one restarts the run,
        unless the stamps went back already (:meth:`take` returned :data:`RESTART`).
        The next state is then taken as new, whatever its stamp.
        """
        known, self.session = self.session, session
        if known is None or known == session:
            return False
        if self._restart_unannounced:
            self._restart_unannounced = False
            return False
        self.last_stamp = None
        return True
