"""When the experiment starts, gives up starting, or has lost the loop (free of rclpy).

The run starts once the loop is ready (the node says what it still misses); it gives up
after ``service_timeout`` (exit 1, docs/CONTRACT.md, Parameters) and says what it waits
for every :data:`~haptic_settle.experiment.session.WAIT_NOTICE_S` meanwhile.  Once started,
a loop silent for ``loop_timeout`` (no joint state) is lost: the run stops early.
"""

from collections.abc import Callable
import math
import time

from haptic_settle.experiment.session import WAIT_NOTICE_S

__all__ = ['Startup']


class Startup:
    """The start of the run and the loop's silence against their timeouts.

    Parameters
    ----------
    service_timeout : float
        The run must start within this (s since the node was made).
    loop_timeout : float
        A loop with no joint state for longer than this is lost (s).
    info : callable
        Log a line (the node's logger).
    clock : callable
        Monotonic time, s.
    """

    def __init__(self, service_timeout: float, loop_timeout: float,
                 info: Callable[[str], None], clock: Callable[[], float] = time.monotonic):
        self.service_timeout, self.loop_timeout = service_timeout, loop_timeout
        self._info, self._clock = info, clock
        self._created = self._state_seen = clock()
        self._said_missing = -math.inf

    def missing(self, what: str) -> str | None:
        """Take what the run still waits for; return why it gives up starting, or None."""
        now = self._clock()
        if now - self._created > self.service_timeout:
            return (f'the run did not start within service_timeout '
                    f'{self.service_timeout:g} s: no {what}')
        if now - self._said_missing >= WAIT_NOTICE_S:
            self._said_missing = now
            self._info(f'waiting for {what} before the first trial')
        return None

    def state(self) -> None:
        """Note a joint state taken, or the start: the silence of the loop counts from here."""
        self._state_seen = self._clock()

    def lost(self) -> float | None:
        """Return how long the loop has been silent (s) if longer than loop_timeout, else None."""
        silent = self._clock() - self._state_seen
        return silent if silent > self.loop_timeout else None
