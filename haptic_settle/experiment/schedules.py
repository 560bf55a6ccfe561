"""What to test next: the schedules of ``(K, B, added delay)`` trials.

- :class:`Schedule`: the base; hands out :class:`TrialSpec` one by one, learns each
  trial's :class:`Outcome`, replays the records of a bag to resume after its last trial.
- :class:`StaircaseSchedule`: the paper's protocol (Sect. VI.A): for each added delay,
  for each damping ``B``, raise ``K`` in coarse steps (paper: 200 Nm/rad) until a
  response is not stable, then refine from the last stable ``K`` with steps of 20 % of
  the coarse step.
- :class:`GridSchedule`: an explicit ``K x B`` grid (cost maps at a fixed resolution).

The theory-guided schedule is :class:`haptic_settle.experiment.adaptive.AdaptiveSchedule`.
"""

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
import math

from haptic_settle.analysis.identify import RecordedResponse
from haptic_settle.records.choices import Mode
from haptic_settle.records.measurement import TrialMeasurement
from haptic_settle.records.verdict import Verdict

#: Yielded by a schedule's generator instead of a trial: wait for measurements.
WAIT = None


@dataclass(frozen=True)
class TrialSpec:
    """One trial to run: 0-based index, gains and the added delay."""

    trial: int
    """0-based index of the trial in the run."""
    K: float
    """Virtual stiffness, Nm/rad."""
    B: float
    """Virtual damping, Nms/rad."""
    added_delay_ticks: int
    """Delay added by the delay node, ticks."""


@dataclass(frozen=True)
class Outcome:
    """What a schedule learns of a finished trial: its verdict and measured ``C*``."""

    verdict: Verdict
    cost: int | None = None
    """The discrete settling cost ``C*`` (samples) of a settled trial, else None."""

    @property
    def stable(self) -> bool:
        """Whether the trial counts as stable, as :attr:`Verdict.stable` says."""
        return self.verdict.stable

    @property
    def ends_column(self) -> bool:
        """Whether the larger ``K`` of its stiffness column are left untried.

        They are when the trial is not stable and was judged: an unjudged one says nothing
        of the boundary.
        """
        return not self.verdict.stable and not self.verdict.unjudged


class Schedule:
    """Base of the schedules: hands out trials one by one and learns their outcomes.

    Subclasses implement :meth:`_trials`, a generator that yields ``(K, B, delay)``
    and receives, through ``send``, that trial's :class:`Outcome`.  It may yield
    :data:`WAIT` instead: the runner then parks the joint and calls :meth:`resume` on a
    later sample, once :attr:`ready` (for schedules that learn from the measured
    responses, ``measures = True``: the runner hands every trial's
    :class:`~haptic_settle.records.measurement.TrialMeasurement` to :meth:`observe`), so
    that long computations run with the joint at rest.
    """

    mode = ''
    measures = False
    """The schedule wants the measurement of every trial (:meth:`observe`)."""

    def __init__(self):
        self._generator = self._trials()
        self._pending = None
        self._waiting = False
        self._count = 0
        self._events: list[dict] = []
        self._advance(None)

    def _trials(self):
        """Yield ``(K, B, added delay)`` or :data:`WAIT`; receive each trial's outcome."""
        raise NotImplementedError

    def _ready(self) -> bool:
        """Whether a generator waiting at :data:`WAIT` may go on (default: at once)."""
        return True

    def _advance(self, outcome: Outcome | None) -> None:
        """Send ``outcome`` to the generator; keep the trial it yields next."""
        try:
            spec = self._generator.send(outcome) if outcome else next(self._generator)
        except StopIteration:
            self._pending = None
            self._waiting = False
            return
        self._waiting = spec is WAIT
        if spec is WAIT:
            self._pending = None
            return
        stiffness, damping, delay = spec
        self._pending = TrialSpec(self._count, round(stiffness, 9), round(damping, 9), int(delay))

    def next_trial(self) -> TrialSpec | None:
        """Return the trial to run next (the same until :meth:`record`), or None.

        None means done, or :attr:`waiting`.
        """
        return self._pending

    @property
    def waiting(self) -> bool:
        """No trial yet, but not done: call :meth:`resume` once :attr:`ready`."""
        return self._waiting

    @property
    def ready(self) -> bool:
        """Whether :meth:`resume` may go on (the awaited measurements are in)."""
        return not self._waiting or self._ready()

    def resume(self) -> None:
        """Go on after :data:`WAIT` (when :attr:`ready`; the next trial may be computed)."""
        while self._waiting and self._ready():
            self._waiting = False
            self._advance(None)

    def observe(self, measurement: TrialMeasurement,
                response: RecordedResponse | None = None) -> None:
        """Take the measurement of a finished trial and its response (if :attr:`measures`)."""

    def declare(self, plant: dict) -> None:
        """Take the plant parameters the driver declares (docs/CONTRACT.md, driver_status)."""

    def stop_waiting(self) -> None:
        """Go on without the awaited measurements (they will not come)."""

    def pop_events(self) -> list[dict]:
        """Return (and forget) the schedule's reports (JSON-ready, with an ``event`` key)."""
        events, self._events = self._events, []
        return events

    def record(self, verdict: Verdict | str, cost: int | None = None) -> None:
        """Report the verdict (and ``C*``) of the trial :meth:`next_trial` returned; move on.

        Parameters
        ----------
        verdict : Verdict or str
            How the trial ended (a plain string as read from a bag is accepted).
        cost : int or None
            Its discrete settling cost ``C*``, samples (settled trials).

        Raises
        ------
        ValueError
            ``verdict`` is no :class:`Verdict`, or the schedule is finished.
        """
        verdict = Verdict.parse(verdict)
        if self._pending is None:
            raise ValueError('the schedule is finished; there is no trial to record')
        self._count += 1
        self._advance(Outcome(verdict, cost))

    @property
    def done(self) -> int:
        """Number of trials recorded so far."""
        return self._count

    def estimated_total(self) -> int:
        """Return the expected number of trials (exact for a grid, estimated for a staircase)."""
        raise NotImplementedError

    def replay(self, trials: Iterable[Mapping],
               measurements: Iterable[TrialMeasurement] = ()) -> int:
        """Feed the records of finished trials (from a bag) to resume after the last one.

        Parameters
        ----------
        trials : iterable of mapping
            The ``/trials`` records of the finished trials, in order.
        measurements : iterable of (TrialMeasurement, RecordedResponse or None)
            For a schedule that :attr:`measures`: observed after the record of their
            trial, as they were in the run.

        Returns
        -------
        int
            The number of trials replayed.

        Raises
        ------
        ValueError
            A record does not match what this schedule would have run (the bag was
            recorded with other parameters).
        """
        by_trial = {m.trial: (m, r) for m, r in measurements}
        for record in trials:
            self.resume()
            _check_replayed(self.next_trial(), record)
            self.record(record['verdict'], record.get('Cstar'))
            if record['trial'] in by_trial:
                self.observe(*by_trial[record['trial']])
        self.pop_events()  # reported in the run that recorded them
        return self._count


def _check_replayed(spec: TrialSpec | None, record: Mapping) -> None:
    """Raise ValueError unless ``record`` (from a bag) is the trial ``spec``."""
    wanted = (record['trial'], record['K'], record['B'], record['added_delay_ticks'])
    if spec is not None and (
            spec.trial == wanted[0] and math.isclose(spec.K, wanted[1], abs_tol=1e-6)
            and math.isclose(spec.B, wanted[2], abs_tol=1e-6)
            and spec.added_delay_ticks == wanted[3]):
        return
    have = 'nothing' if spec is None else (
        f'trial {spec.trial} K={spec.K:g} B={spec.B:g} d+={spec.added_delay_ticks}')
    raise ValueError(
        f'cannot resume: the bag has trial {wanted[0]} K={wanted[1]:g} '
        f'B={wanted[2]:g} d+={wanted[3]} where this schedule runs {have} '
        '(were the parameters changed?)')


def check_list(name: str, values: Sequence, low: float) -> list:
    """Return ``values`` as a list, checked: not empty, finite numbers ``>= low``.

    Raises
    ------
    ValueError
        Naming the parameter ``name`` and the first unusable value.
    """
    values = list(values)
    if not values:
        raise ValueError(f'{name} must not be empty')
    for value in values:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value >= low):
            raise ValueError(f'{name} must hold finite numbers >= {low:g}, got {value!r}')
    return values


class StaircaseSchedule(Schedule):
    """The paper's protocol (Sect. VI.A): coarse ``K`` steps until unstable, then 20 % steps.

    For each added delay (outer loop) and each damping ``B``: ``K = s, 2s, 3s, ...``
    (``s = coarse_step``) until a trial is not stable, then from the last stable
    ``K_s`` (0 if none): ``K_s + f s, K_s + 2 f s, ...`` (``f = refine_fraction``) while
    below the first unstable ``K`` and stable.  ``K`` never exceeds ``stiffness_max``.

    Parameters
    ----------
    added_delays_ticks : sequence of int
        Added delays, ticks (paper: 0..6).
    dampings : sequence of float
        ``B`` values, Nms/rad (paper: 0, 1, ..., 40).
    coarse_step : float
        Coarse stiffness step, Nm/rad (paper: 200).
    refine_fraction : float
        Refinement step as a fraction of the coarse step (paper: 0.2).
    stiffness_max : float
        Largest stiffness to test, Nm/rad.
    """

    mode = Mode.PROTOCOL

    def __init__(self, added_delays_ticks: Sequence[int], dampings: Sequence[float],
                 coarse_step: float, refine_fraction: float = 0.2,
                 stiffness_max: float = math.inf):
        self.delays = [int(d) for d in check_list('added_delays_ticks', added_delays_ticks, 0)]
        self.dampings = check_list('damping_list', dampings, 0.0)
        if not (math.isfinite(coarse_step) and coarse_step > 0.0):
            raise ValueError(f'K_coarse_step must be > 0 Nm/rad, got {coarse_step}')
        if not 0.0 < refine_fraction < 1.0:
            raise ValueError(f'refine_fraction must be in (0, 1), got {refine_fraction}')
        if not stiffness_max >= coarse_step:
            raise ValueError(f'K_max ({stiffness_max}) must be >= K_coarse_step ({coarse_step})')
        self.step = float(coarse_step)
        self.fine = self.step * refine_fraction
        self.refine_steps = math.ceil(1.0 / refine_fraction - 1e-9) - 1
        self.stiffness_max = stiffness_max
        self._columns_done = 0
        self._column_trials = 0
        self._finished_column_trials = 0
        super().__init__()

    def _trials(self):
        for delay in self.delays:
            for damping in self.dampings:
                yield from self._column(damping, delay)
                self._columns_done += 1
                self._finished_column_trials += self._column_trials
                self._column_trials = 0

    def _column(self, damping, delay):
        """Yield the trials of one ``(B, delay)`` column: coarse steps, then refinement."""
        last_stable = 0.0
        n = 1
        while n * self.step <= self.stiffness_max:
            self._column_trials += 1
            outcome = yield n * self.step, damping, delay
            if outcome.ends_column:
                break
            if outcome.stable:
                last_stable = n * self.step
            n += 1
        else:
            return
        for m in range(1, self.refine_steps + 1):
            stiffness = last_stable + m * self.fine
            if stiffness > self.stiffness_max:
                return
            self._column_trials += 1
            outcome = yield stiffness, damping, delay
            if outcome.ends_column:
                return

    def estimated_total(self) -> int:
        """Trials so far plus the mean trials per finished column for the columns left."""
        columns = len(self.delays) * len(self.dampings)
        if self._pending is None:
            return self._count
        if self._columns_done:
            mean = self._finished_column_trials / self._columns_done
        else:
            mean = self._column_trials + self.refine_steps
        current = max(mean - (self._column_trials - 1), 1.0)  # the pending trial is counted
        return self._count + round(current + mean * (columns - self._columns_done - 1))


class GridSchedule(Schedule):
    """An explicit ``K x B`` grid for each added delay (cost maps at a fixed resolution).

    ``K`` ascends within each column of constant ``B``; after the first trial of a
    column that is not stable, the larger ``K`` of that column are skipped (for a given
    ``B`` the stable ``K`` form an interval starting near 0, Fig. 3).

    Parameters
    ----------
    added_delays_ticks : sequence of int
        Added delays, ticks.
    stiffnesses : sequence of float
        ``K`` values, Nm/rad (> 0: the setpoint is ``-tau0/K``).
    dampings : sequence of float
        ``B`` values, Nms/rad.
    """

    mode = Mode.GRID

    def __init__(self, added_delays_ticks: Sequence[int], stiffnesses: Sequence[float],
                 dampings: Sequence[float]):
        self.delays = [int(d) for d in check_list('added_delays_ticks', added_delays_ticks, 0)]
        self.stiffnesses = sorted(check_list('grid_K_list', stiffnesses, 0.0))
        if self.stiffnesses[0] <= 0.0:
            raise ValueError('grid_K_list must hold stiffnesses > 0 (setpoint -tau0/K)')
        self.dampings = check_list('grid_B_list', dampings, 0.0)
        self._skipped = 0
        super().__init__()

    def _trials(self):
        for delay in self.delays:
            for damping in self.dampings:
                for i, stiffness in enumerate(self.stiffnesses):
                    outcome = yield stiffness, damping, delay
                    if outcome.ends_column:
                        self._skipped += len(self.stiffnesses) - i - 1
                        break

    def estimated_total(self) -> int:
        """Return the number of grid points less the skipped ones."""
        return len(self.delays) * len(self.stiffnesses) * len(self.dampings) - self._skipped
