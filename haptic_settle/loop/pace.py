"""A lockstep loop held within a lead of its recorders (free of rclpy).

A lockstep loop runs as fast as its three nodes answer each other (docs/CONTRACT.md,
Clocks), whatever its recorders do.  A recorder starved of CPU (a busy machine) then falls
behind without bound: the experiment decides on states and commands that are seconds of
loop time old, its two topics arrive skewed against each other by as much, and a recorder
behind by more than a writer's history loses samples.  Lockstep time is simulated time,
so nothing forces the loop to run ahead: every *pacer* (the experiment) reports on the
``pace`` topic the stamp of the newest state it has taken, and the driver publishes state
``j`` only while every pacer has taken state ``j - lead_ticks`` or later.

A pacer that leaves the graph, or that has not reported for ``silence_ns``, is forgotten:
the loop never waits for a recorder that is gone.  A realtime loop is never held (a robot's
joint does not wait); there the recorders must keep up, and the trial check flags what they
miss.

Examples
--------
>>> pace = Pace(lead_ticks=100, silence_ns=10**9)
>>> pace.holds(500)
False
>>> pace.report('/experiment', 380, now_ns=0)
>>> pace.holds(481), pace.holds(480)
(True, False)
>>> pace.silent(now_ns=2 * 10**9), pace.holds(481)
(['/experiment'], False)
"""


class Pace:
    """The pacers of a lockstep loop and how far it may run ahead of the slowest.

    Parameters
    ----------
    lead_ticks : int
        State ``j`` waits until every pacer has taken state ``j - lead_ticks`` (ticks, > 0).
    silence_ns : int
        A pacer that has not reported for this long is forgotten (ns of wall time).
    """

    def __init__(self, lead_ticks: int, silence_ns: int):
        if lead_ticks < 1 or silence_ns <= 0:
            raise ValueError(f'lead_ticks must be >= 1 and silence_ns > 0, got {lead_ticks} '
                             f'and {silence_ns}')
        self.lead_ticks = lead_ticks
        self.silence_ns = silence_ns
        self._taken: dict[str, tuple[int, int]] = {}
        """Pacer name -> (newest tick taken, wall time of its report in ns)."""
        self.held = False
        """Whether the loop waits for a pacer (as :meth:`hold` found last)."""

    @property
    def pacers(self) -> list[str]:
        """The pacers the loop waits for, by name."""
        return list(self._taken)

    def report(self, name: str, tick: int, now_ns: int) -> None:
        """Take a pacer's report: it has taken every state up to ``tick``."""
        previous = self._taken.get(name)
        self._taken[name] = (tick if previous is None else max(tick, previous[0]), now_ns)

    def forget(self, name: str) -> None:
        """Wait no more for ``name`` (it left the graph)."""
        self._taken.pop(name, None)

    def silent(self, now_ns: int) -> list[str]:
        """Forget the pacers silent for longer than ``silence_ns``; return their names."""
        gone = [name for name, (_, at) in self._taken.items()
                if now_ns - at > self.silence_ns]
        for name in gone:
            del self._taken[name]
        return gone

    def leave(self, present, now_ns: int, tick: int) -> list[str]:
        """Forget the pacers not in ``present`` (they left the graph) and the silent ones.

        Returns a line for each pacer forgotten, with the loop's ``tick``.
        """
        slowest = self.slowest()
        gone = [(name, 'left') for name in self.pacers if name not in present]
        for name, _ in gone:
            self.forget(name)
        gone += [(name, f'silent for {self.silence_ns / 1e9:g} s')
                 for name in self.silent(now_ns)]
        return [f'pace: {name} {why} (the slowest pacer had taken tick {slowest[1]}, the '
                f'loop is at {tick}): the loop waits for it no more' for name, why in gone]

    def holds(self, tick: int) -> bool:
        """Whether the state of ``tick`` must wait for a pacer."""
        return any(tick - taken > self.lead_ticks for taken, _ in self._taken.values())

    def hold(self, tick: int) -> bool:
        """Whether the state of ``tick`` must wait for a pacer (kept in :attr:`held`)."""
        self.held = self.holds(tick)
        return self.held

    def slowest(self) -> tuple[str, int] | None:
        """Return ``(name, tick)`` of the pacer furthest behind (None: no pacer)."""
        if not self._taken:
            return None
        name = min(self._taken, key=lambda n: self._taken[n][0])
        return name, self._taken[name][0]


class PaceReport:
    """What a pacer (the experiment) reports on ``pace``: how far its recording has got.

    The newest state taken, or the newest wall command if that is older (the two topics
    may lag each other); only states while no stamped command has come.  While
    :attr:`held` (the pacer computes), the last report is due again at every call,
    whatever is taken meanwhile: a lockstep loop waits within its lead of it, and the
    pacer, repeating itself, is not silent.

    Parameters
    ----------
    every : int
        A report is due after this many states taken (and whenever the node asks).

    Examples
    --------
    >>> report = PaceReport(every=2)
    >>> report.state(10), report.state(11), report.due()
    (False, True, 11)
    >>> report.command(10); report.due(), report.due()
    (10, None)
    >>> report.held = True
    >>> report.state(12), report.command(12), report.due(), report.due()
    (False, None, 10, 10)
    >>> report.held = False
    >>> report.due()
    12
    """

    def __init__(self, every: int):
        self.every = every
        self.state_ns = self.command_ns = -1
        """Newest state and command stamps taken (ns; -1: none yet)."""
        self._states = 0
        self._reported = -1
        self.held = False
        """Whether the loop is to wait for the pacer (its reports stay where they were)."""

    def state(self, stamp_ns: int) -> bool:
        """Take a state stamped ``stamp_ns``; return whether a report is due."""
        self.state_ns = stamp_ns
        self._states += 1
        return self._states >= self.every

    def command(self, stamp_ns: int) -> None:
        """Take a wall command stamped ``stamp_ns``."""
        self.command_ns = stamp_ns

    def due(self) -> int | None:
        """Return the stamp to report (ns), or None if there is nothing new to report."""
        self._states = 0
        if self.held:
            return None if self._reported < 0 else self._reported
        paced = self.state_ns if self.command_ns < 0 else min(self.state_ns, self.command_ns)
        if paced < 0 or paced == self._reported:
            return None
        self._reported = paced
        return paced
