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
