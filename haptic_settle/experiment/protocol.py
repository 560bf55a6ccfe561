"""The step-excitation experiment of Sect. VI.A as pure logic (no rclpy).

Three parts, each driven by the experiment node (``haptic_settle.nodes.experiment``)
and tested with plain pytest:

- the schedules: which ``(K, B, added delay)`` to test next.  :class:`StaircaseSchedule`
  is the paper's protocol (Sect. VI.A): for each added delay, for each damping ``B``,
  raise ``K`` in coarse steps (paper: 200 Nm/rad) until a response is not stable, then
  refine from the last stable ``K`` with steps of 20 % of the coarse step.
  :class:`GridSchedule` tests an explicit ``K x B`` grid (cost maps at a fixed
  resolution); :class:`haptic_settle.experiment.adaptive.AdaptiveSchedule` lets the theory choose
  from measured responses.  All replay the verdicts of a bag to resume after its last
  trial.
- :class:`Runner`: the trial state machine.  Every trial: park the joint with
  well-damped gains at the wall equilibrium ``setpoint = -tau0/K`` (the final position
  of the step response is then 0, as in the paper), wait until it is at rest, switch to
  the trial's gains, apply the torque step ``tau0``, record until the response has
  stayed in the threshold band for the hold window (``settled``) or is judged unstable
  (its deviation exceeds ``divergence`` times the step, or no settling within the
  trial window), or the driver braked (``safety_stop``); a gain the wall refuses gives
  ``refused``.  Then the excitation is removed, the joint parked again for the next
  trial, and the driver's brake reset if it tripped.  Time is counted in samples of the
  recorded joint states, never in wall time, so the runner has no sleeps and a lockstep
  run is reproducible.
- :func:`progress_line`: trial N of M, elapsed, estimated time left, verdict counts.

Conventions (docs/CONTRACT.md, Stamps): stamps are integer ns, one sample per ``period``; the
step onset at the plant is ``n0 = s_e + d`` with ``s_e`` the stamp of the first wall
command that carries the excitation and ``d = intrinsic_delay_ticks + added delay``;
the response is the positions at ``n0, n0 + 1, ...``; its discrete settling cost ``C*``
is :func:`haptic_settle.theory.settling.discrete_settling_cost` with ``initial`` the
position at ``n0`` and ``final = setpoint + tau0/K = 0``.
"""

import math
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np

from haptic_settle.analysis.measure import TrialMeasurement, measure_trial
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.theory.normalization import denormalize, normalize
from haptic_settle.theory.settling import discrete_settling_cost
from haptic_settle.theory.stability import closed_loop_poles, stability_region

#: The trial verdicts (docs/CONTRACT.md, The trials topic); only ``settled`` counts as stable.
VERDICTS = ('settled', 'unstable', 'safety_stop', 'refused')
#: Brakes while parking for one trial after which it ends as ``safety_stop``.
MAX_PARKING_BRAKES = 3
#: A schedule waiting for measurements gets them within this many samples, or the
#: trials not yet cut are cut with the samples there are.
MEASUREMENT_TIMEOUT_TICKS = 2000
#: Yielded by a schedule's generator instead of a trial: wait for measurements.
WAIT = None

WALL = 'virtual_wall'
DELAY = 'delay_injection'
DRIVER = 'joint_driver'


@dataclass(frozen=True)
class TrialSpec:
    """One trial to run: 0-based index, gains and the added delay."""

    trial: int
    K: float
    """Virtual stiffness, Nm/rad."""
    B: float
    """Virtual damping, Nms/rad."""
    added_delay_ticks: int


@dataclass(frozen=True)
class Outcome:
    """What a schedule learns of a finished trial: its verdict and measured ``C*``."""

    verdict: str
    cost: int | None = None
    """The discrete settling cost ``C*`` (samples) of a settled trial, else None."""

    @property
    def stable(self) -> bool:
        """Settled (the only verdict that counts as stable)."""
        return self.verdict == 'settled'


class Schedule:
    """Base of the schedules: hands out trials one by one and learns their outcomes.

    Subclasses implement :meth:`_trials`, a generator that yields ``(K, B, delay)``
    and receives, through ``send``, that trial's :class:`Outcome`.  It may yield
    :data:`WAIT` instead: the runner then parks the joint and calls :meth:`resume` on a
    later sample, once :attr:`ready` (for schedules that learn from the measured
    responses, ``measures = True``: the runner hands every trial's
    :class:`~haptic_settle.analysis.measure.TrialMeasurement` to :meth:`observe`), so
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
        raise NotImplementedError

    def _ready(self) -> bool:
        """Whether a generator waiting at :data:`WAIT` may go on (default: at once)."""
        return True

    def _advance(self, outcome: Outcome | None) -> None:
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

    def observe(self, measurement: TrialMeasurement) -> None:
        """Take the measurement of a finished trial (only if :attr:`measures`)."""

    def stop_waiting(self) -> None:
        """Go on without the awaited measurements (they will not come)."""

    def pop_events(self) -> list[dict]:
        """Return (and forget) the schedule's reports (JSON-ready, with an ``event`` key)."""
        events, self._events = self._events, []
        return events

    def record(self, verdict: str, cost: int | None = None) -> None:
        """Report the verdict (and ``C*``) of the trial :meth:`next_trial` returned; move on."""
        if verdict not in VERDICTS:
            raise ValueError(f'unknown verdict {verdict!r} (expected one of {VERDICTS})')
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

        ``measurements`` (for a schedule that :attr:`measures`) are observed after the
        record of their trial, as they were in the run.  Returns the number of trials
        replayed.

        Raises:
            ValueError: A record does not match what this schedule would have run (the
                bag was recorded with other parameters).

        """
        by_trial = {m.trial: m for m in measurements}
        for record in trials:
            self.resume()
            spec = self.next_trial()
            wanted = (record['trial'], record['K'], record['B'], record['added_delay_ticks'])
            if spec is None or not (
                    spec.trial == wanted[0] and math.isclose(spec.K, wanted[1], abs_tol=1e-6)
                    and math.isclose(spec.B, wanted[2], abs_tol=1e-6)
                    and spec.added_delay_ticks == wanted[3]):
                have = 'nothing' if spec is None else (
                    f'trial {spec.trial} K={spec.K:g} B={spec.B:g} d+={spec.added_delay_ticks}')
                raise ValueError(
                    f'cannot resume: the bag has trial {wanted[0]} K={wanted[1]:g} '
                    f'B={wanted[2]:g} d+={wanted[3]} where this schedule runs {have} '
                    '(were the parameters changed?)')
            self.record(record['verdict'], record.get('Cstar'))
            if record['trial'] in by_trial:
                self.observe(by_trial[record['trial']])
        self.pop_events()  # reported in the run that recorded them
        return self._count


def _check_list(name: str, values: Sequence, low: float) -> list:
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

    Args:
        added_delays_ticks: Added delays, ticks (paper: 0..6).
        dampings: ``B`` values, Nms/rad (paper: 0, 1, ..., 40).
        coarse_step: Coarse stiffness step, Nm/rad (paper: 200).
        refine_fraction: Refinement step as a fraction of the coarse step (paper: 0.2).
        stiffness_max: Largest stiffness to test, Nm/rad.

    """

    mode = 'protocol'

    def __init__(self, added_delays_ticks: Sequence[int], dampings: Sequence[float],
                 coarse_step: float, refine_fraction: float = 0.2,
                 stiffness_max: float = math.inf):
        self.delays = [int(d) for d in _check_list('added_delays_ticks', added_delays_ticks, 0)]
        self.dampings = _check_list('damping_list', dampings, 0.0)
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
        last_stable = 0.0
        n = 1
        while n * self.step <= self.stiffness_max:
            self._column_trials += 1
            outcome = yield n * self.step, damping, delay
            if not outcome.stable:
                break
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
            if not outcome.stable:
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
    """

    mode = 'grid'

    def __init__(self, added_delays_ticks: Sequence[int], stiffnesses: Sequence[float],
                 dampings: Sequence[float]):
        self.delays = [int(d) for d in _check_list('added_delays_ticks', added_delays_ticks, 0)]
        self.stiffnesses = sorted(_check_list('grid_K_list', stiffnesses, 0.0))
        if self.stiffnesses[0] <= 0.0:
            raise ValueError('grid_K_list must hold stiffnesses > 0 (setpoint -tau0/K)')
        self.dampings = _check_list('grid_B_list', dampings, 0.0)
        self._skipped = 0
        super().__init__()

    def _trials(self):
        for delay in self.delays:
            for damping in self.dampings:
                for i, stiffness in enumerate(self.stiffnesses):
                    outcome = yield stiffness, damping, delay
                    if not outcome.stable:
                        self._skipped += len(self.stiffnesses) - i - 1
                        break

    def estimated_total(self) -> int:
        """Return the number of grid points less the skipped ones."""
        return len(self.delays) * len(self.stiffnesses) * len(self.dampings) - self._skipped


@dataclass(frozen=True)
class TrialSettings:
    """How every trial is run (the experiment node's parameters of the same names)."""

    tau0: float = 15.0
    """Torque step, Nm (paper: 15)."""
    threshold: float = 0.02
    """Settling band, fraction of the step ``|final - initial|`` (paper: 2 %)."""
    hold_ticks: int = 50
    """Samples the response must stay in the band to count as settled (at least)."""
    hold_fraction: float = 0.25
    """... and at least this fraction of its settling time so far: a slow, lightly damped
    response can leave the band again half an oscillation after it entered it."""
    trial_ticks: int = 3000
    """Trial window: a response not settled after this many samples is unstable."""
    divergence: float = 1.5
    """A deviation ``|x - final|`` above this times the step is unstable (> 1: a stable
    response of the paper's model never exceeds its initial deviation)."""
    rest_ticks: int = 5
    """Consecutive samples at rest before the step (at least the loop delay + 2)."""
    rest_tolerance: float = 1e-6
    """At rest: the position spread and ``|velocity| T`` over the rest samples are below
    this fraction of the step ``tau0/K``."""
    rest_timeout_ticks: int = 20000
    """No rest within this many samples: ``safety_stop``."""
    onset_timeout_ticks: int = 2000
    """The excitation not seen in the wall's commands within this many samples:
    ``safety_stop``."""
    period: float = 1e-3
    """Sampling period T, s."""
    intrinsic_delay_ticks: int | None = None
    """The loop's own delay, ticks (None: unknown, the onset is then ``s_e + added``)."""

    def check(self) -> None:
        """Raise ValueError naming the first unusable setting."""
        positive = {'tau0': self.tau0, 'period': self.period, 'divergence': self.divergence,
                    'rest_tolerance': self.rest_tolerance}
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value}')
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f'threshold must be in (0, 1), got {self.threshold}')
        if not (math.isfinite(self.hold_fraction) and self.hold_fraction >= 0.0):
            raise ValueError(f'hold_fraction must be finite and >= 0, got {self.hold_fraction}')
        for name in ('hold_ticks', 'trial_ticks', 'rest_ticks', 'rest_timeout_ticks',
                     'onset_timeout_ticks'):
            if getattr(self, name) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)}')
        if self.hold_ticks >= self.trial_ticks:
            raise ValueError(f'hold_ticks ({self.hold_ticks}) must be < trial_ticks '
                             f'({self.trial_ticks})')


@dataclass(frozen=True, eq=False)
class SetParameters:
    """Action: set ROS parameters of ``node`` (WALL, DELAY or DRIVER); confirm to the runner.

    Compared and hashed by identity: each action is one request, answered once.
    """

    node: str
    values: dict


@dataclass(frozen=True)
class Excite:
    """Action: publish this excitation torque (Nm) on ``excitation``."""

    torque: float


@dataclass(frozen=True)
class TrialResult:
    """A finished trial and its ``/trials`` record (docs/CONTRACT.md, The trials topic)."""

    trial: int
    K: float
    B: float
    added_delay_ticks: int
    intrinsic_delay_ticks: int | None
    tau0: float
    setpoint: float
    period: float
    start_ns: int | None
    end_ns: int | None
    onset_ns: int | None
    verdict: str
    Cstar: int | None
    threshold: float
    mode: str
    reason: str = ''
    """Why the verdict (empty for settled)."""
    samples: int = 0
    """Samples of the recorded response."""
    missing_samples: int = 0
    """Samples of the response that never arrived (0 when the recording is complete)."""

    def record(self) -> dict:
        """Return the JSON-ready ``/trials`` record."""
        return asdict(self)


@dataclass(frozen=True)
class Finished:
    """Action: a trial is over (write its record)."""

    result: TrialResult


@dataclass(frozen=True)
class Report:
    """Action: record and log a report of the schedule (a ``/trials`` event)."""

    event: dict


_PREPARE, _REST, _ARM, _STEP = 'prepare', 'rest', 'arm', 'step'
#: The excitation topic is best effort at the wall: while waiting for the onset (or for
#: rest after a trial) the excitation in force is published again every this many samples.
_RESEND_TICKS = 100


@dataclass
class _Trial:
    """The state of the trial being run."""

    spec: TrialSpec
    setpoint: float
    phase: str = _PREPARE
    pending: list = field(default_factory=list)
    refusal: str = ''
    rest: deque = field(default_factory=deque)
    waited: int = 0
    onset_ns: int | None = None
    excited_ns: int = 0
    unanswered: list = field(default_factory=list)
    """(stamp ns, position) of every state from ``excited_ns`` on while the onset is
    unknown: the command fixing it may arrive any number of states later."""
    samples: list = field(default_factory=list)
    missing: int = 0
    in_band: int = 0
    last_ns: int | None = None


class Runner:
    """The trial state machine; feed it the loop's messages, execute the actions it returns.

    The node calls :meth:`start` once, then for each message :meth:`on_state` (every
    joint state), :meth:`on_command` (every wall command), :meth:`on_brake` (the driver
    reports a brake) and :meth:`on_parameters` (the answer to each :class:`SetParameters`
    action, in any order).  Each returns a list of actions (:class:`SetParameters`,
    :class:`Excite`, :class:`Finished`, :class:`Report`) to execute in order.
    :attr:`finished` tells when the schedule is exhausted and the last trial recovered.

    For a schedule that :attr:`~Schedule.measures`, the runner cuts every trial out of
    the messages it is fed (:class:`~haptic_settle.analysis.trials.TrialCutter`, the
    offline analysis' segmentation) and hands its measurement
    (:func:`~haptic_settle.analysis.measure.measure_trial`) to the schedule; while the
    schedule waits for them the joint stays parked at 0.

    Args:
        schedule: What to test.
        settings: How to test it.
        park_gains: ``park_gains(total_delay_ticks) -> (K, B)``: well-damped, surely
            stable gains that bring the joint to rest before each step.
        delay_ticks: The added delay currently set on the delay node (None: unknown).

    """

    def __init__(self, schedule: Schedule, settings: TrialSettings,
                 park_gains: Callable[[int], tuple[float, float]], delay_ticks: int | None = None):
        settings.check()
        self.schedule = schedule
        self.settings = settings
        self.park_gains = park_gains
        self.delay_ticks = delay_ticks
        self.trial: _Trial | None = None
        self.braked = False
        self.finished = False
        self.counts = dict.fromkeys(VERDICTS, 0)
        self._parking_brakes = 0
        self._period_ns = round(settings.period * 1e9)
        self._latest = (0, math.nan)
        self._waited = 0
        self._cutter = (TrialCutter(settings.period, on_trial=self._measured)
                        if schedule.measures else None)

    def _measured(self, data) -> None:
        self.schedule.observe(measure_trial(data))

    def total_delay(self, added: int) -> int:
        """Return the loop delay ``d`` in ticks for an added delay (intrinsic unknown: 0)."""
        return (self.settings.intrinsic_delay_ticks or 0) + added

    def start(self) -> list:
        """Return the actions that start the first trial."""
        return self._begin_next()

    def _begin_next(self) -> list:
        spec = self.schedule.next_trial()
        if spec is None:
            # Done, or waiting for measurements: park the joint (at 0), release the brake.
            self.trial = None
            self.finished = not self.schedule.waiting
            self._waited = 0
            stiffness, damping = self.park_gains(self.total_delay(self.delay_ticks or 0))
            actions = [SetParameters(WALL, {'stiffness': float(stiffness),
                                            'damping': float(damping), 'setpoint': 0.0})]
            if self.braked:
                actions.append(SetParameters(DRIVER, {'brake_reset': True}))
                self.braked = False
            return actions
        setpoint = -self.settings.tau0 / spec.K
        self.trial = _Trial(spec, setpoint)
        actions = []
        if spec.added_delay_ticks != self.delay_ticks:
            actions.append(SetParameters(DELAY, {'delay_ticks': spec.added_delay_ticks}))
            self.delay_ticks = spec.added_delay_ticks
        stiffness, damping = self.park_gains(self.total_delay(spec.added_delay_ticks))
        self._park = (stiffness, damping)
        actions.append(SetParameters(WALL, {'stiffness': float(stiffness),
                                            'damping': float(damping),
                                            'setpoint': setpoint}))
        if self.braked:
            actions.append(SetParameters(DRIVER, {'brake_reset': True}))
            self.braked = False
        self.trial.pending = list(actions)
        return actions

    def on_parameters(self, action: SetParameters, ok: bool, reason: str = '') -> list:
        """Take the answer to a :class:`SetParameters` action (refused: ``ok`` False)."""
        trial = self.trial
        if trial is None or not any(action is pending for pending in trial.pending):
            return []
        if not ok and not trial.refusal and action.node != DRIVER:
            trial.refusal = f'{action.node} refused {action.values}: {reason}'
        trial.pending = [pending for pending in trial.pending if pending is not action]
        if trial.pending:
            return []
        if trial.refusal:
            return self._finish('refused', trial.refusal)
        if trial.phase == _PREPARE:
            trial.phase = _REST
            trial.waited = 0
            return []
        if trial.phase == _ARM:
            trial.phase = _STEP
            trial.waited = 0
            # The first command that can carry the step answers the delayed state the wall
            # gets with the state in hand (docs/CONTRACT.md, Stamps: a command has the stamp of the
            # state it answers); older ones, however late they arrive (the commands topic
            # may lag the states topic under load), cannot be the onset.
            latest_ns, position = self._latest
            trial.excited_ns = latest_ns - trial.spec.added_delay_ticks * self._period_ns
            trial.unanswered = [(latest_ns, position)]
            return [Excite(self.settings.tau0)]
        return []

    def on_brake(self, why: str) -> list:
        """Take a brake report of the driver (safety limit or command timeout).

        A step response under way ends as ``safety_stop``; before the step, the trial
        starts over (park, brake reset, rest).
        """
        self.braked = True
        trial = self.trial
        if trial is None:
            return []
        if trial.phase == _STEP:
            return self._finish('safety_stop', f'driver braked: {why}')
        self._parking_brakes += 1
        if self._parking_brakes >= MAX_PARKING_BRAKES:
            # The move to this trial's setpoint itself trips a limit, and a brake reset
            # would only repeat it: give the trial up instead of looping forever.
            return self._finish('safety_stop', f'driver braked {self._parking_brakes} times '
                                f'while parking at {trial.setpoint:g} rad: {why}')
        return self._begin_next()

    def on_command(self, stamp_ns: int, effort: float) -> list:
        """Take one wall command; the first carrying the excitation fixes the onset."""
        if self._cutter is not None:
            self._cutter.command(stamp_ns, effort)
        trial = self.trial
        if trial is None or trial.phase != _STEP or trial.onset_ns is not None:
            return []
        if stamp_ns >= trial.excited_ns and abs(effort) >= 0.5 * self.settings.tau0:
            d = self.total_delay(trial.spec.added_delay_ticks)
            trial.onset_ns = stamp_ns + d * self._period_ns
            trial.last_ns = trial.onset_ns - self._period_ns
            actions = []
            unanswered, trial.unanswered = trial.unanswered, []
            for state_ns, position in unanswered:
                if self.trial is not trial:
                    break                     # the buffered samples already ended it
                actions += self._record(state_ns, position)
            return actions
        return []

    def on_state(self, stamp_ns: int, position: float, velocity: float,
                 effort: float = math.nan) -> list:
        """Take one joint state (stamp in ns, position rad, velocity rad/s, applied Nm)."""
        self._latest = (stamp_ns, position)
        if self._cutter is not None:
            self._cutter.state(stamp_ns, position, velocity, effort)
        trial = self.trial
        if trial is None and not self.finished:
            return self._wait()
        if trial is None or trial.pending:
            return []
        if trial.phase == _REST:
            return self._rest(trial, position, velocity)
        if trial.phase == _STEP:
            if trial.onset_ns is not None:
                return self._record(stamp_ns, position)
            trial.unanswered.append((stamp_ns, position))
            trial.waited += 1
            if trial.waited > self.settings.onset_timeout_ticks:
                return self._finish('safety_stop', 'the excitation never reached the wall')
            if trial.waited % _RESEND_TICKS == 0:
                return [Excite(self.settings.tau0)]
        return []

    def _wait(self) -> list:
        """Parked between trials while the schedule waits (for measurements, to compute)."""
        schedule = self.schedule
        self._waited += 1
        if not schedule.ready and self._waited > MEASUREMENT_TIMEOUT_TICKS:
            if self._cutter is not None:      # cut what is pending with the samples there are
                self._cutter.finish()
            if not schedule.ready:
                schedule.stop_waiting()
        if not schedule.ready:
            return []
        schedule.resume()
        return self._reports() + self._begin_next()

    def _reports(self) -> list:
        return [Report(event) for event in self.schedule.pop_events()]

    def _rest(self, trial: _Trial, position: float, velocity: float) -> list:
        settings = self.settings
        trial.waited += 1
        if trial.waited > settings.rest_timeout_ticks:
            return self._finish('safety_stop', 'the joint did not come to rest')
        resend = [Excite(0.0)] if trial.waited % _RESEND_TICKS == 0 else []
        needed = max(settings.rest_ticks, self.total_delay(trial.spec.added_delay_ticks) + 2)
        tolerance = settings.rest_tolerance * settings.tau0 / trial.spec.K
        rest = trial.rest
        if abs(velocity) * settings.period > tolerance:
            rest.clear()
            return resend
        rest.append(position)
        while len(rest) > needed:
            rest.popleft()
        if len(rest) < needed or max(rest) - min(rest) > tolerance:
            return resend
        if abs(position - trial.setpoint) > 0.5 * settings.tau0 / self._park[0]:
            # At rest, but away from the setpoint by about tau0/K_park: the excitation is
            # still on (the message removing it was lost); send it again, wait.
            rest.clear()
            return [Excite(0.0)]
        trial.phase = _ARM
        trial.pending = [SetParameters(WALL, {'stiffness': trial.spec.K, 'damping': trial.spec.B})]
        return list(trial.pending)

    def _record(self, stamp_ns: int, position: float) -> list:
        trial = self.trial
        if stamp_ns < trial.onset_ns or stamp_ns <= trial.last_ns:
            return []
        trial.missing += round((stamp_ns - trial.last_ns) / self._period_ns) - 1
        trial.last_ns = stamp_ns
        settings = self.settings
        samples = trial.samples
        samples.append(position)
        step = abs(samples[0])
        deviation = abs(position)
        if deviation > settings.divergence * step:
            return self._finish('unstable', f'deviation {deviation:.3g} rad exceeds '
                                f'{settings.divergence:g} x the step {step:.3g} rad')
        trial.in_band = trial.in_band + 1 if deviation <= settings.threshold * step else 0
        entered = len(samples) - trial.in_band
        if trial.in_band >= max(settings.hold_ticks, settings.hold_fraction * entered):
            return self._finish('settled')
        if len(samples) >= settings.trial_ticks:
            return self._finish('unstable', f'not settled within {settings.trial_ticks} samples')
        return []

    def _finish(self, verdict: str, reason: str = '') -> list:
        trial = self.trial
        settings = self.settings
        spec = trial.spec
        cost = None
        if verdict == 'settled':
            cost = int(discrete_settling_cost(trial.samples, trial.samples[0], 0.0,
                                              threshold=settings.threshold))
        recorded = trial.onset_ns is not None and bool(trial.samples)
        result = TrialResult(
            trial=spec.trial, K=spec.K, B=spec.B, added_delay_ticks=spec.added_delay_ticks,
            intrinsic_delay_ticks=settings.intrinsic_delay_ticks, tau0=settings.tau0,
            setpoint=trial.setpoint, period=settings.period,
            start_ns=trial.onset_ns if recorded else None,
            end_ns=trial.last_ns if recorded else None,
            onset_ns=trial.onset_ns, verdict=verdict, Cstar=cost,
            threshold=settings.threshold, mode=self.schedule.mode, reason=reason,
            samples=len(trial.samples), missing_samples=trial.missing)
        self.counts[verdict] += 1
        self.schedule.record(verdict, cost)
        if self._cutter is not None:
            self._cutter.record(result.record())
        self._parking_brakes = 0
        actions = [Finished(result)]
        if trial.phase == _STEP:
            actions.append(Excite(0.0))
        return actions + self._reports() + self._begin_next()

    def resume(self, trials: Iterable[Mapping],
               measurements: Iterable[TrialMeasurement] = ()) -> int:
        """Replay the finished trials of a bag (before :meth:`start`); return their number.

        ``measurements``: the bag's trials measured by the analysis (for a schedule that
        :attr:`~Schedule.measures`).
        """
        trials = list(trials)
        replayed = self.schedule.replay(trials, measurements)
        for record in trials:
            self.counts[record['verdict']] += 1
        return replayed


@lru_cache(maxsize=64)
def _fastest_decay(delay: int, gamma: float, delta: float, points: int = 60
                   ) -> tuple[float, float]:
    """Return the normalized gains (alpha, beta) whose slowest closed-loop pole is fastest."""
    box = stability_region(delay, gamma=gamma, delta=delta).bounding_box
    alpha, beta = np.meshgrid(np.linspace(box[0], box[1], points + 1)[1:],
                              np.linspace(box[2], box[3], points + 1)[1:])
    radius = np.abs(closed_loop_poles(alpha.ravel(), beta.ravel(), delay, gamma=gamma,
                                      delta=delta)).max(axis=-1)
    best = int(np.argmin(radius))
    return float(alpha.ravel()[best]), float(beta.ravel()[best])


def park_gains(inertia: float, period: float, delay_ticks: int, damping: float = 0.0,
               stiffness: float = 0.0) -> tuple[float, float]:
    """Return parking gains ``(K, B)`` (Nm/rad, Nms/rad) that bring the joint to rest fastest.

    The gains of the model's stable region (Fig. 3; normalized by Table I) with the
    smallest spectral radius of the closed loop (:mod:`haptic_settle.theory.stability`):
    a displacement decays to 1e-6 of itself in about 75 samples at ``d = 2``.

    Args:
        inertia: Model inertia ``I``, kg m^2.
        period: Sampling period ``T``, s.
        delay_ticks: Total loop delay ``d``, ticks.
        damping: Physical damping ``b``, Nms/rad.
        stiffness: Physical stiffness ``k``, Nm/rad.

    """
    plant = normalize(period=period, mass=inertia, physical_stiffness=stiffness,
                      physical_damping=damping)
    alpha, beta = _fastest_decay(int(delay_ticks), plant.gamma, plant.delta)
    gains = denormalize(alpha, beta, period=period, mass=inertia)
    return gains.stiffness, gains.damping


def progress_line(done: int, total: int, elapsed_s: float, counts: Mapping[str, int]) -> str:
    """Return 'trial N of M, elapsed, time left, verdict counts' for the log."""
    total = max(total, done)
    left = elapsed_s / done * (total - done) if done else math.nan
    counted = ', '.join(f'{counts[v]} {v}' for v in VERDICTS if counts.get(v))
    left_text = '?' if math.isnan(left) else _clock(left)
    return (f'trial {done} of ~{total}, elapsed {_clock(elapsed_s)}, '
            f'about {left_text} left ({counted or "none yet"})')


def _clock(seconds: float) -> str:
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f'{minutes}:{seconds:02d}'
