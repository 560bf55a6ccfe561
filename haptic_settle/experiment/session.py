"""One experiment run between the loop's messages, the runner and the bag (free of rclpy).

The experiment node parses each message it receives and hands it to a
:class:`Session`, which

- records it to the bag unchanged (log time = header stamp), except messages up to the
  end of a resumed bag, which it already holds;
- feeds the joint states, wall commands and brake reports to the
  :class:`~haptic_settle.experiment.runner.Runner` once the run has started
  (:meth:`Session.start`), and returns the runner's actions;
- writes each finished trial and each schedule report to the bag's ``/trials`` topic,
  checkpointed (:meth:`Session.write`), and logs it with the progress;
- closes the bag once the schedule is done and no parameter change is pending, or at
  once when the run stops early (:meth:`Session.lose`, :attr:`Runner.stopped`), and says
  why; :attr:`Session.exit_code` is the node's exit code.

The node executes the actions that need ROS (parameter services, the ``excitation``
and ``trials`` topics).
"""

from collections.abc import Callable
import json
import math
import time

from haptic_settle.experiment.actions import Excite, Finished, Report
from haptic_settle.experiment.progress import adaptive_line, progress_line, trial_line
from haptic_settle.experiment.resume import OpenedBag
from haptic_settle.experiment.runner import Runner
from haptic_settle.records.verdict import Verdict

WAIT_NOTICE_S = 10.0
"""With no trial finished for this long (s), the progress says what the run waits for."""
DONE = 0
"""Exit code: every trial of the schedule ran and was judged."""
STOPPED_EARLY = 3
"""Exit code: the run stopped before the schedule was done (trials in a row disturbed or
incomplete at every attempt, or the loop lost)."""
SAFETY_STOPS = 4
"""Exit code: the schedule is done, but trials ended ``safety_stop`` (their stiffness
columns ended there, not at the stability boundary)."""
UNJUDGED = 5
"""Exit code: the schedule is done, but trials had no clean attempt (``disturbed`` or
``incomplete``: never judged, left out of the results; the last line lists them)."""


class Session:
    """Record the loop's messages and drive the runner (see the module docstring).

    Parameters
    ----------
    runner : Runner
        The trial runner (already replayed, for a resumed bag).
    opened : OpenedBag
        The bag to record to (:func:`~haptic_settle.experiment.resume.open_bag`).
    info, warning : callable
        Log a line (the node's logger).
    clock : callable
        Monotonic time, s (the elapsed and remaining time of the progress lines).
    """

    def __init__(self, runner: Runner, opened: OpenedBag, info: Callable[[str], None],
                 warning: Callable[[str], None], clock: Callable[[], float] = time.monotonic):
        self.runner = runner
        self.bag = opened.bag
        self.after_ns = opened.after_ns
        self.started: bool | None = None
        """None: not yet; False: waiting for the loop clock to pass the bag's end; True."""
        self.last_stamp = 0
        """Stamp (ns) of the latest joint state."""
        self.driver_braked = False
        self.commands = 0
        """Stamped wall commands received; none: the onset is read from the states' effort."""
        self.closed = False
        self.safety_stops: list[str] = []
        """'trial N: reason' of each trial that ended ``safety_stop``."""
        self._info, self._warning, self._clock = info, warning, clock
        self._started_at = 0.0
        self._said_waiting = False
        self._progressed_at = clock()
        """When the last trial finished (or the session began), s."""
        self._told_waiting_at = -math.inf
        self._unstamped: list[Callable[[int], None]] | None = []
        """Writes waiting for the first recorded state's stamp, their log time (None: done)."""
        if opened.config is not None:
            self._unstamped.append(lambda log_ns: self.bag.write_json('/trials', log_ns,
                                                                      opened.config))

    @property
    def past_bag(self) -> bool:
        """Whether a joint state after the end of the bag has arrived (all, for a new bag)."""
        return self.last_stamp > self.after_ns

    def ready(self, command_publishers: int = 0) -> bool:
        """Tell whether the run may start (the loop clock is past the end of the bag).

        When ``command_publishers`` (of ``joint_command``) exist, their commands must be
        recorded too: a command publisher seen before its first command reaches the
        recorder (a deep history delays a late reader by seconds) would otherwise run the
        trials as on an unstamped loop (the onset read from the states' effort) and leave
        the bag without the commands of those trials.
        """
        if not self.past_bag:
            return False
        if command_publishers and not self.commands:
            if not self._said_waiting:
                self._said_waiting = True
                self._info(f'joint_command has {command_publishers} publisher(s) and no '
                           'command has arrived yet: waiting for it before the first trial')
            return False
        return True

    def start(self) -> list:
        """Start the run; return the first actions (no excitation, then the first trial's)."""
        self.started, self._started_at = True, self._clock()
        schedule = self.runner.schedule
        self._info(f'loop found: {schedule.mode} schedule, about '
                   f'{schedule.estimated_total()} trials')
        self.runner.braked = self.driver_braked
        return [Excite(0.0), *self.runner.start()]

    # -- messages -----------------------------------------------------------------------

    def state(self, raw: bytes, fields: tuple[int, float, float, float]) -> list:
        """Take a joint state: ``raw`` CDR and (stamp ns, position, velocity, effort)."""
        stamp_ns = self.last_stamp = fields[0]
        if stamp_ns <= self.after_ns:
            if self.started is None:
                self.started = False
                self._warning(
                    f'the loop clock ({stamp_ns / 1e9:.3f} s) is behind the end of the bag '
                    f'({self.after_ns / 1e9:.3f} s): waiting until it passes it')
            return []
        if self._unstamped is not None:
            self._write_unstamped(stamp_ns)
        self.bag.write('/joint_states', stamp_ns, raw)
        if not self.started:
            return []
        actions = self.runner.on_state(*fields)
        if not self.commands:  # unstamped commands (ros2_control): the applied torque
            actions += self.runner.on_applied(stamp_ns, fields[3])
        return actions

    def command(self, raw: bytes, stamp_ns: int, effort: float) -> list:
        """Take a wall command: ``raw`` CDR, its stamp (ns) and torque (Nm)."""
        if stamp_ns <= self.after_ns:
            return []
        self.commands += 1
        self.bag.write('/joint_command', stamp_ns, raw)
        return self.runner.on_command(stamp_ns, effort) if self.started else []

    def delayed_state(self, raw: bytes, stamp_ns: int) -> None:
        """Record a delayed joint state (``record_delayed_states``)."""
        if stamp_ns > self.after_ns:
            self.bag.write('/delayed_joint_states', stamp_ns, raw)

    def driver_status(self, raw: bytes, text: str) -> list:
        """Take a driver status: ``raw`` CDR and its JSON ``text``; a brake goes to the runner."""
        if self._unstamped is None:
            self.bag.write('/driver_status', self.last_stamp, raw)
        else:
            self._unstamped.append(lambda log_ns: self.bag.write('/driver_status', log_ns, raw))
        try:
            status = json.loads(text)
        except ValueError:
            return []
        if status.get('event') == 'start' and isinstance(status.get('plant'), dict):
            self._record_driver(status)
            self.runner.declare(status['plant'])
        self.driver_braked = bool(status.get('braked'))
        if self.driver_braked and status.get('event') == 'brake' and self.started:
            return self.runner.on_brake(str(status.get('why')))
        return []

    def excitation(self, raw: bytes) -> None:
        """Record a published excitation, ``raw`` CDR std_msgs/Float64."""
        self.bag.write('/excitation', max(self.last_stamp, 0), raw)

    # -- records ------------------------------------------------------------------------

    def write(self, action: Finished | Report) -> str:
        """Write a finished trial or a report to ``/trials`` (checkpointed), log it.

        Returns
        -------
        str
            The record as JSON, for the ``trials`` topic.
        """
        self._progressed_at = self._clock()
        if isinstance(action, Finished):
            record = action.result.record()
            line = trial_line(record, self.progress())
            if record['verdict'] == Verdict.SAFETY_STOP and not record['repeated']:
                self.safety_stops.append(f"trial {record['trial']}: {record['reason']}")
        else:
            record = action.event
            line = adaptive_line(record)
        self.bag.write_json('/trials', max(self.last_stamp, record.get('end_ns') or 0), record)
        self.bag.checkpoint()
        self._info(line)
        return json.dumps(record)

    def waiting(self) -> str:
        """Return what the run waits for since the last trial ended, after ``WAIT_NOTICE_S``.

        '' while trials come faster; else e.g. ``waiting 12 s for trial 4, attempt 1: rest
        at the setpoint (12000 of 20000 samples)`` (the runner's :attr:`Runner.waiting_for`).
        """
        waited = self._clock() - self._progressed_at
        if self.closed or waited < WAIT_NOTICE_S:
            return ''
        what = self.runner.waiting_for if self.started else 'the loop to start the run'
        return f'waiting {waited:.0f} s for {what}'

    def tell_waiting(self) -> None:
        """Log :meth:`waiting` every ``WAIT_NOTICE_S`` while it is not empty."""
        line = self.waiting()
        if line and self._clock() - self._told_waiting_at >= WAIT_NOTICE_S:
            self._told_waiting_at = self._clock()
            self._info(f'{line}; {self.progress()}')

    def progress(self, final: bool = False) -> str:
        """Return the progress line (``final``: the total is the trials done)."""
        schedule = self.runner.schedule
        total = schedule.done if final else schedule.estimated_total()
        return progress_line(schedule.done, total, self._clock() - self._started_at,
                             self.runner.counts)

    def finish(self, pending: bool, bag: str) -> bool:
        """Close the bag once the schedule is done and nothing is ``pending``; say if closed.

        A run that stopped early closes at once, ``pending`` or not, and says why.
        """
        stopped = self.runner.stopped
        if self.closed or (pending and not stopped) or not self.runner.finished:
            return False
        self.close()
        if stopped:
            self._warning(f'experiment stopped early: {stopped}; {self.progress(final=True)}; '
                          f'bag {bag}')
        elif self.runner.unjudged:
            numbers = ', '.join(map(str, self.runner.unjudged))
            self._warning(f'experiment done, but {len(self.runner.unjudged)} trials had no '
                          f'clean attempt (trials {numbers}: never judged, left out of the '
                          f'results): {self.progress(final=True)}; bag {bag}')
        elif self.safety_stops:
            self._warning(f'experiment done, but {len(self.safety_stops)} trials ended '
                          f'safety_stop ({"; ".join(self.safety_stops)}): '
                          f'{self.progress(final=True)}; bag {bag}')
        else:
            self._info(f'experiment done: {self.progress(final=True)}; bag {bag}')
        return True

    def lose(self, seconds: float, bag: str) -> None:
        """Stop the run, the loop being lost (no joint state for ``seconds``); close the bag."""
        self.runner.stop(f'lost the loop: no joint_states for {seconds:g} s')
        self.finish(True, bag)

    @property
    def exit_code(self) -> int:
        """:data:`DONE`, :data:`STOPPED_EARLY`, :data:`UNJUDGED` or :data:`SAFETY_STOPS`."""
        if self.runner.stopped:
            return STOPPED_EARLY
        if self.runner.unjudged:
            return UNJUDGED
        return SAFETY_STOPS if self.safety_stops else DONE

    def _record_driver(self, status: dict) -> None:
        """Write a ``driver`` event: the plant a (re)started driver declares it runs.

        The offline identification takes the torque loop's settings from it (they cannot
        be identified from the link position alone: :mod:`haptic_settle.analysis.identify`).
        """
        record = {'event': 'driver', 'session': status.get('session'), 'plant': status['plant']}
        if self._unstamped is None:
            self.bag.write_json('/trials', self.last_stamp, record)
        else:
            self._unstamped.append(lambda log_ns: self.bag.write_json('/trials', log_ns, record))

    def _write_unstamped(self, log_ns: int) -> None:
        """Write the config record and early driver statuses at ``log_ns`` (then at once).

        Logged at the first recorded state's stamp, the bag's start time (``metadata.yaml``,
        the MCAP statistics) is its first state's, not 0 of a clock that started earlier.
        """
        for write in self._unstamped:
            write(log_ns)
        self._unstamped = None
        self.bag.checkpoint()

    def close(self) -> None:
        """Close the bag (also after an interruption; once)."""
        if not self.closed:
            self.closed = True
            if self._unstamped is not None:    # no state recorded: nothing to time them by
                self._write_unstamped(0)
            self.bag.close()
