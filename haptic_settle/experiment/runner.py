"""The trial state machine: :class:`Runner` turns the loop's messages into actions.

Every trial: park the joint with well-damped gains at the wall equilibrium
``setpoint = -tau0/K`` (the final position of the step response is then 0, as in the
paper), wait until it is at rest, switch to the trial's gains, let the trial window's
ticks before the step pass (:attr:`Phase.ARMED`), apply the torque step ``tau0``, record
until the response has stayed in the threshold band for the hold
window (``settled``), is judged unstable (its deviation exceeds ``divergence`` times
the step, or no settling within the trial window), came to rest off its final value
(``stuck``: static friction holds it, :meth:`Runner._record`), or the driver braked
(``safety_stop``); a gain the wall refuses gives ``refused`` (:class:`Verdict`).  Then
the excitation is removed and the joint parked again; once the wall's commands up to
the trial's end have arrived the trial is checked (:meth:`Runner._check`): every joint
state and wall command of the trial window present, the response's step not degenerate,
every wall command of the response carrying the step, every tick on time by the per-tick
timing audit
(:func:`haptic_settle.loop.timing_audit.audit_trial`, the analysis' own).  A trial that
fails the check, whose onset never showed, or that a command timeout braked, is run
again, up to ``disturbed_retries`` times; after that it is ``incomplete``,
``disturbed``, ``refused`` (degenerate) or ``safety_stop``.  A trial never judged
(incomplete, disturbed: :attr:`Verdict.unjudged`) is left out of the schedule's evidence
and the run goes on (:attr:`Runner.unjudged` counts them); :data:`UNJUDGED_IN_A_ROW` of
them in a row stop the run (:attr:`Runner.stopped`): the loop cannot run a trial as
specified.  Faulty attempts in a row make the next one rest longer first
(:data:`RETRY_PAUSE_TICKS`), so a loop disturbed for a while is waited out.  A change of
the loop's trial parameters that the experiment did not make (another participant on the
domain, :mod:`haptic_settle.experiment.watch`) ends the attempt under way at once, or
flags it if its response is already judged: it is recorded ``disturbed`` and run again
like a disturbed one, a loop fault (:data:`FOREIGN_CHANGE`) for the rules above.  The
driver's brake is reset if it tripped.  The phases of a trial and their transitions are one table,
:data:`TRANSITIONS`.  Time is counted in samples of the recorded joint states, never in
wall time, so the runner has no sleeps and a lockstep run is reproducible.

Conventions (docs/CONTRACT.md, Stamps): stamps are integer nanoseconds, one sample per
``period``; the step onset at the plant is ``n0 = s_e + d`` with ``s_e`` the stamp of the
first wall command that carries the excitation and ``d = intrinsic_delay_ticks + added
delay``; the response is the positions at ``n0, n0 + 1, ...``; its discrete settling
cost ``C*`` is :func:`haptic_settle.theory.settling.discrete_settling_cost` with
``initial`` the position at ``n0`` and ``final = setpoint + tau0/K = 0``.
"""

from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field
import enum
import math

from haptic_settle.analysis.identify import recorded_response
from haptic_settle.analysis.measure import measure_trial
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.experiment.actions import (
    DELAY,
    DRIVER,
    Excite,
    Finished,
    Report,
    SetParameters,
    TrialResult,
    WALL,
)
from haptic_settle.experiment.schedules import Schedule, TrialSpec
from haptic_settle.loop.timing_audit import audit_trial, EXTRA_LAG_TICKS
from haptic_settle.records.parameters import ParameterSpec
from haptic_settle.records.verdict import UNJUDGED, Verdict
from haptic_settle.theory.settling import discrete_settling_cost

#: Brakes while parking for one trial after which it ends as ``safety_stop``.
MAX_PARKING_BRAKES = 3
#: Trials in a row without a clean attempt (unjudged) that stop the run.
UNJUDGED_IN_A_ROW = 3
#: After ``n`` faulty attempts in a row (any trials) the next one rests, parked, at least
#: ``min(n * RETRY_PAUSE_TICKS, MAX_RETRY_PAUSE_TICKS)`` samples before its step: a loop
#: disturbed for a while (a busy machine) is waited out, over 20 s at 1 kHz before
#: :data:`UNJUDGED_IN_A_ROW` trials of 4 attempts stop the run.
RETRY_PAUSE_TICKS = 500
MAX_RETRY_PAUSE_TICKS = 2000
#: A schedule waiting for measurements gets them within this many samples, or the
#: trials not yet cut are cut with the samples there are.
MEASUREMENT_TIMEOUT_TICKS = 2000
#: The check of a finished trial waits this many samples at most for the wall's commands
#: up to the trial's end (the missing ones then count as missing); as many as the
#: recording queues hold (the commands may lag the states that much).
CHECK_TIMEOUT_TICKS = 100000
#: While parked, a stamped wall command further than this share of ``tau0`` from the wall's
#: law at the parking gains and the trial's setpoint (``-K_p (theta_s - theta_set) - B_p
#: (theta_s - theta_{s-1}) / T``, the law of Sect. II for the state ``s`` it answers)
#: shows the wall not yet on the trial's parking parameters: no rest before it counts.
LAW_TOLERANCE_SHARE = 1e-6
#: The states of a parking kept for that comparison (the commands may lag them this much).
LAW_HISTORY = 100000
#: The step waits this many times the trial window's ticks before the excitation after the
#: trial's gains are confirmed (:attr:`Phase.ARMED`; more than once: the states counted may
#: lag the loop).
ARMED_WINDOWS = 2
#: A joint this close to the setpoint (``|theta - theta_set|`` and ``|theta'| T``, a share of
#: ``tau0/K``) when the trial's gains are in force is where the step wants it
#: (:attr:`Phase.ARMED`): its response differs from the one from rest at the setpoint by
#: about that share, a twentieth of the 2 % band (a frictionless joint parks within 1e-5).
SET_SHARE = 1e-3
#: A response whose step ``|theta_{n0} - final|`` is below this share of ``tau0/K`` is
#: degenerate (the joint was not at the setpoint, or the onset is not the step's).
DEGENERATE_STEP_SHARE = 0.5
#: The fault of an attempt during which another participant changed the loop's trial
#: parameters (:meth:`Runner.on_foreign`).
FOREIGN_CHANGE = 'foreign change'

_INF = math.inf
_P = ParameterSpec
#: The experiment node's parameters of :class:`TrialSettings` (one table with the others,
#: :data:`haptic_settle.experiment.parameters.PARAMETERS`; ``intrinsic_delay_ticks`` -1:
#: unknown, None here).
TRIAL_PARAMETERS = (
    _P('tau0', 15.0, 'torque step, Nm (paper: 15)', 1e-9, _INF),
    _P('threshold', 0.02, 'settling band (2 %)', 1e-6, 0.5),
    _P('hold_ticks', 50, 'samples in the band before settled (at least)', 1, 10**7),
    _P('hold_fraction', 0.25, 'settled only after staying in the band this fraction of its '
       'settling time', 0.0, 10.0),
    _P('trial_ticks', 3000, 'trial window: not settled after it = unstable', 2, 10**8),
    _P('divergence', 1.5, 'unstable once |x - final| exceeds this times the step', 1.0, 1e6),
    _P('rest_ticks', 5, 'samples at rest before the step', 1, 10**6),
    _P('rest_tolerance', 1e-6, 'at rest: spread and |v| T below this fraction of the step '
       'tau0/K', 1e-12, 1.0),
    _P('rest_timeout_ticks', 20000, 'no rest within this: safety_stop', 1, 10**8),
    _P('onset_timeout_ticks', 100000, 'excitation not seen within this: run again, then '
       'safety_stop (at least the recording queue depth)', 1, 10**8),
    _P('disturbed_retries', 3, 'repeats of a disturbed, incomplete or degenerate trial before '
       'its verdict says so', 0, 1000),
    _P('period', 0.001, 'sampling period T, s', 1e-6, 1.0),
    _P('intrinsic_delay_ticks', 2, "the loop's own delay, ticks (-1: unknown)", -1, 10**6),
)
_DEFAULT = {spec.name: spec.default for spec in TRIAL_PARAMETERS}


def _window(history: deque, first_ns: int, last_ns: int) -> list:
    """Return the entries of ``history`` stamped ``first_ns..last_ns`` (ns), in arrival order.

    Read from the newest entry back to the first one stamped before the window (each
    topic arrives in order): a trial's check costs its window, not the whole history
    (over 200,000 entries, tens of ms per trial).
    """
    window = []
    for entry in reversed(history):
        if entry[0] < first_ns:
            break
        if entry[0] <= last_ns:
            window.append(entry)
    window.reverse()
    return window


@dataclass(frozen=True)
class TrialSettings:
    """How every trial is run (the experiment node's parameters of the same names)."""

    tau0: float = _DEFAULT['tau0']
    """Torque step, Nm (paper: 15)."""
    threshold: float = _DEFAULT['threshold']
    """Settling band, fraction of the step ``|final - initial|`` (paper: 2 %)."""
    hold_ticks: int = _DEFAULT['hold_ticks']
    """Samples the response must stay in the band to count as settled (at least)."""
    hold_fraction: float = _DEFAULT['hold_fraction']
    """... and at least this fraction of its settling time so far: a slow, lightly damped
    response can leave the band again half an oscillation after it entered it."""
    trial_ticks: int = _DEFAULT['trial_ticks']
    """Trial window: a response not settled after this many samples is unstable."""
    divergence: float = _DEFAULT['divergence']
    """A deviation ``|x - final|`` above this times the step is unstable (> 1: a stable
    response of the paper's model never exceeds its initial deviation)."""
    rest_ticks: int = _DEFAULT['rest_ticks']
    """Consecutive samples at rest before the step (at least the loop delay + 2)."""
    rest_tolerance: float = _DEFAULT['rest_tolerance']
    """At rest: the position spread and ``|velocity| T`` over the rest samples are below
    this fraction of the step ``tau0/K``."""
    rest_timeout_ticks: int = _DEFAULT['rest_timeout_ticks']
    """No rest within this many samples: ``safety_stop``."""
    onset_timeout_ticks: int = _DEFAULT['onset_timeout_ticks']
    """The excitation not seen in the wall's commands within this many samples: the
    trial is run again, then ``safety_stop``.  Samples are counted as they are received:
    a recorder lagging behind a lockstep loop sees the onset that many samples late, so
    this is at least the depth of the recording queues (docs/CONTRACT.md, Topics)."""
    period: float = _DEFAULT['period']
    """Sampling period T, s."""
    intrinsic_delay_ticks: int | None = None
    """The loop's own delay, ticks (None: unknown, the onset is then ``s_e + added``)."""
    disturbed_retries: int = _DEFAULT['disturbed_retries']
    """Repeats of a trial that was disturbed, incomplete, degenerate, braked by a command
    timeout or whose excitation never showed, before its verdict says so."""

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
        if self.disturbed_retries < 0:
            raise ValueError(f'disturbed_retries must be >= 0, got {self.disturbed_retries}')
        for name in ('hold_ticks', 'trial_ticks', 'rest_ticks', 'rest_timeout_ticks',
                     'onset_timeout_ticks'):
            if getattr(self, name) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)}')
        if self.hold_ticks >= self.trial_ticks:
            raise ValueError(f'hold_ticks ({self.hold_ticks}) must be < trial_ticks '
                             f'({self.trial_ticks})')


class Phase(enum.Enum):
    """Where the trial being run is (:attr:`Runner.trial`); see :data:`TRANSITIONS`."""

    PREPARE = 'prepare'
    """The parking gains at the trial's setpoint (and its delay, a brake reset) were
    sent; their answers are awaited."""
    REST = 'rest'
    """Parked: waiting until the joint is at rest at the setpoint."""
    ARM = 'arm'
    """The trial's gains were sent; their answer is awaited."""
    ARMED = 'armed'
    """The trial's gains are in force; the step waits :data:`ARMED_WINDOWS` times the
    window before the excitation (``delay + EXTRA_LAG_TICKS + 2`` samples), so the trial
    window begins after the gain change: a parameter service holds the wall for a tick or
    more (measured in realtime: about 1 ms in the controller process), and a state it never
    answers is a command missing from the window.  And the joint must be within
    :data:`SET_SHARE` of the step of the setpoint (its position, and its velocity times
    ``T``), or at rest under the trial's gains (as parked:
    :meth:`Runner._at_rest`): a joint with static friction parks up to ``coulomb_friction
    / K_park`` off the setpoint, and the trial's gains move it before the step; it stops
    within ``coulomb_friction / K``.  A joint that leaves the
    setpoint by ``divergence`` times the step (or its parked offset, if larger), or does not
    come to rest within ``trial_ticks``, is unstable under the trial's gains before the
    step: ``unstable``, without a response."""
    STEP = 'step'
    """The torque step is applied; the response is recorded."""
    CHECK = 'check'
    """The response is judged and the excitation off; the trial's record is checked once
    the wall's commands up to its end have arrived."""

    @property
    def excited(self) -> bool:
        """Whether the step is applied.

        A brake then ends the trial as ``safety_stop`` (before it, the trial starts
        over), and the trial's end removes the excitation.
        """
        return self is Phase.STEP


class Event(enum.Enum):
    """What moves a trial on to its next phase (:data:`TRANSITIONS`)."""

    CONFIRMED = 'the loop accepted every parameter sent'
    AT_REST = 'the joint is at rest at the setpoint'
    QUIET = ("the trial's gains have been in force for the trial window before the step, "
             'and the joint is at rest under them')


#: The phase transitions of a trial: ``(phase, event) -> next phase``.  A trial starts
#: in ``PREPARE``; a verdict (:meth:`Runner._finish`) ends it in any phase, and a brake
#: before ``STEP`` starts it over in ``PREPARE`` (:attr:`Phase.excited`).
TRANSITIONS = {
    (Phase.PREPARE, Event.CONFIRMED): Phase.REST,
    (Phase.REST, Event.AT_REST): Phase.ARM,
    (Phase.ARM, Event.CONFIRMED): Phase.ARMED,
    (Phase.ARMED, Event.QUIET): Phase.STEP,
}
#: The excitation topic is best effort at the wall: while waiting for the onset (or for
#: rest after a trial) the excitation in force is published again every this many samples.
_RESEND_TICKS = 100


@dataclass
class _Trial:
    """The state of the trial being run."""

    spec: TrialSpec
    setpoint: float
    phase: Phase = Phase.PREPARE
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
    in_band: int = 0
    still: tuple = (0, 0.0, 0.0)
    """(samples, lowest, highest position) of the response's latest run of samples within
    the rest tolerance of each other (:meth:`Runner._record`, ``stuck``)."""
    last_ns: int | None = None
    attempt: int = 0
    judged: tuple = ()
    """(verdict, reason, cost) of the response, while its record is checked."""
    parked: dict = field(default_factory=dict)
    """Stamp (ns) -> position of the states while parked, for :meth:`Runner._check_law`."""
    unchecked: dict = field(default_factory=dict)
    """Stamp (ns) -> effort of the parking's commands that arrived before the state they
    answer (the two topics reach the experiment in any order): checked when it arrives."""
    law_ok_ns: int = -1
    """Stamp of the latest command of the parking that follows the wall's law (-1: none)."""
    law_broken_ns: int = -1
    """Stamp of the latest command of the parking that does not (-1: none)."""
    law_since_ns: int = -1
    """Stamp of the earliest command on the law after ``law_broken_ns`` (-1: none yet)."""
    law_blocked: bool = False
    """Whether the joint's latest rest was refused for commands off the wall's law."""
    pause: int = 0
    """Samples to rest at least before the step (after faulty attempts in a row)."""
    foreign: str = ''
    """Why the attempt is not the trial's: a change of the loop it did not make ('': none)."""
    offset: float | None = None
    """``|theta - setpoint|`` when the trial's gains came in force (:attr:`Phase.ARMED`)."""


class Runner:
    """The trial state machine; feed it the loop's messages, execute the actions it returns.

    The node calls :meth:`start` once, then for each message :meth:`on_state` (every
    joint state), :meth:`on_command` (every wall command), :meth:`on_brake` (the driver
    reports a brake) and :meth:`on_parameters` (the answer to each :class:`SetParameters`
    action, in any order).  Each returns a list of actions (:class:`SetParameters`,
    :class:`Excite`, :class:`Finished`, :class:`Report`) to execute in order.
    :attr:`finished` tells when the schedule is exhausted and the last trial recovered,
    or the run stopped early (:attr:`stopped` says why).

    For a schedule that :attr:`~Schedule.measures`, the runner cuts every trial out of
    the messages it is fed (:class:`~haptic_settle.analysis.trials.TrialCutter`, the
    offline analysis' segmentation) and hands its measurement
    (:func:`~haptic_settle.analysis.measure.measure_trial`) to the schedule; while the
    schedule waits for them the joint stays parked at 0.

    Parameters
    ----------
    schedule : Schedule
        What to test.
    settings : TrialSettings
        How to test it.
    park_gains : callable
        ``park_gains(total_delay_ticks) -> (K, B)``: well-damped, surely stable gains
        that bring the joint to rest before each step
        (:func:`haptic_settle.experiment.parking.park_gains`).
    delay_ticks : int or None
        The added delay currently set on the delay node (None: unknown).
    compute : callable, optional
        ``compute(function) -> concurrent.futures.Future``: runs the schedule's
        computations after :data:`~haptic_settle.experiment.schedules.WAIT`
        (:meth:`Schedule.resume`) away from the caller, which goes on feeding messages
        meanwhile (:func:`haptic_settle.experiment.worker.in_worker_thread`); the joint
        stays parked and the schedule hears of nothing (measurements, the declared plant)
        until it is done.  None (default): at once, in the caller.
    """

    def __init__(self, schedule: Schedule, settings: TrialSettings,
                 park_gains: Callable[[int], tuple[float, float]], delay_ticks: int | None = None,
                 compute: Callable[[Callable[[], object]], Future] | None = None):
        settings.check()
        self.schedule = schedule
        self.settings = settings
        self.park_gains = park_gains
        self.delay_ticks = delay_ticks
        self.trial: _Trial | None = None
        self.braked = False
        self.finished = False
        self.counts = dict.fromkeys(Verdict, 0)
        """Finished trials per verdict (their last attempts)."""
        self.repeats = 0
        """Attempts run again (disturbed, incomplete, degenerate, ...)."""
        self.unjudged: list[int] = []
        """Trials that had no clean attempt (their numbers): never judged, the run went on."""
        self._unjudged_row = 0
        self._faulty_row = 0
        """Faulty attempts in a row, over trials (:data:`RETRY_PAUSE_TICKS`)."""
        self._failed_attempts: Counter = Counter()
        """Verdict -> attempts of the current trial that ended with it and were run again."""
        self.stopped = ''
        """Why the run stopped before the schedule was done ('' while it was not)."""
        self._parking_brakes = 0
        self._period_ns = round(settings.period * 1e9)
        self._latest = (0, math.nan)
        self._history = (settings.trial_ticks + settings.onset_timeout_ticks
                         + CHECK_TIMEOUT_TICKS + 4 * EXTRA_LAG_TICKS)
        self._stamped_commands = False
        """Whether the loop's commands are the wall's, stamped (else: applied torques)."""
        self._states: deque = deque(maxlen=self._history)
        self._commands: deque = deque(maxlen=self._history)
        self._last_command_ns = -1
        self._waited = 0
        self._compute = compute
        self._computing: Future | None = None
        self._deferred: list = []
        """Calls to the schedule that arrived while it computed, in order."""
        self._cutter = (TrialCutter(settings.period, on_trial=self._measured)
                        if schedule.measures else None)

    @property
    def computing(self) -> bool:
        """Whether the schedule computes (``compute``) and the joint waits parked for it."""
        return self._computing is not None and not self._computing.done()

    @property
    def waiting_for(self) -> str:
        """What the run waits for now, in a few words (for the progress lines)."""
        trial, settings = self.trial, self.settings
        if trial is None:
            if self.finished:
                return 'nothing (done)'
            return ("the schedule's computation" if self._computing is not None else
                    f'the measurements of the trials ({self._waited} of '
                    f'{MEASUREMENT_TIMEOUT_TICKS} samples)')
        attempt = f'trial {trial.spec.trial}, attempt {trial.attempt + 1}: '
        phase = trial.phase
        if trial.pending:
            what = 'the parking gains' if phase is Phase.PREPARE else "the trial's gains"
            return f'{attempt}the loop to confirm {what}'
        if phase is Phase.REST:
            law = (", the wall's commands on the parking law" if trial.law_blocked else '')
            return (f'{attempt}rest at the setpoint{law} ({trial.waited} of '
                    f'{settings.rest_timeout_ticks} samples)')
        if phase is Phase.ARMED:
            return f"{attempt}the trial window's samples before the step"
        if phase is Phase.STEP and trial.onset_ns is None:
            return (f"{attempt}the step's onset in the wall's commands ({trial.waited} of "
                    f'{settings.onset_timeout_ticks} samples)')
        if phase is Phase.STEP:
            return f'{attempt}the response ({len(trial.samples)} samples)'
        return (f"{attempt}the wall's commands up to the trial's end ({trial.waited} of "
                f'{CHECK_TIMEOUT_TICKS} samples)')

    def _to_schedule(self, call: Callable[[], None]) -> None:
        """Call the schedule now, or once its computation is done."""
        if self._computing is None:
            call()
        else:
            self._deferred.append(call)

    def _measured(self, data) -> None:
        """Hand the measurement of a trial the cutter cut out to the schedule."""
        measurement = measure_trial(data)
        response = recorded_response(data, measurement)
        self._to_schedule(lambda: self.schedule.observe(measurement, response))

    def declare(self, plant: Mapping) -> None:
        """Hand the plant the driver declares (docs/CONTRACT.md, driver_status) to the schedule."""
        plant = dict(plant)
        self._to_schedule(lambda: self.schedule.declare(plant))

    def total_delay(self, added: int) -> int:
        """Return the loop delay ``d`` in ticks for an added delay (intrinsic unknown: 0)."""
        return (self.settings.intrinsic_delay_ticks or 0) + added

    def start(self) -> list:
        """Return the actions that start the first trial."""
        return self._begin_next()

    def stop(self, why: str) -> None:
        """End the run before the schedule is done (e.g. the loop is lost): :attr:`stopped`."""
        self.stopped = self.stopped or why
        self.trial = None
        self.finished = True

    def _begin_next(self, attempt: int = 0) -> list:
        """Park for the schedule's next trial (or at 0 when it is done, waiting or stopped).

        ``attempt``: of the same trial again (the schedule's next trial until recorded).
        """
        spec = None if self.stopped else self.schedule.next_trial()
        if spec is None:
            # Done, or waiting for measurements: park the joint (at 0), release the brake.
            self.trial = None
            self.finished = bool(self.stopped) or not self.schedule.waiting
            self._waited = 0
            stiffness, damping = self.park_gains(self.total_delay(self.delay_ticks or 0))
            actions = [SetParameters(WALL, {'stiffness': float(stiffness),
                                            'damping': float(damping), 'setpoint': 0.0})]
            if self.braked:
                actions.append(SetParameters(DRIVER, {'brake_reset': True}))
                self.braked = False
            return actions
        setpoint = -self.settings.tau0 / spec.K
        self.trial = _Trial(spec, setpoint, attempt=attempt,
                            pause=min(self._faulty_row * RETRY_PAUSE_TICKS,
                                      MAX_RETRY_PAUSE_TICKS,
                                      self.settings.rest_timeout_ticks // 2))
        needed = (self.total_delay(spec.added_delay_ticks) + EXTRA_LAG_TICKS
                  + self.settings.rest_ticks + self._history)
        if needed > self._states.maxlen:   # the trial window must fit in the history
            self._states = deque(self._states, maxlen=needed)
            self._commands = deque(self._commands, maxlen=needed)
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
            return self._finish(Verdict.REFUSED, trial.refusal)
        return self._advance(trial, Event.CONFIRMED)

    def _advance(self, trial: _Trial, event: Event) -> list:
        """Move ``trial`` on by :data:`TRANSITIONS`; return the new phase's first actions."""
        phase = TRANSITIONS.get((trial.phase, event))
        if phase is None:
            return []
        trial.phase = phase
        trial.waited = 0
        if phase is Phase.ARM:
            trial.pending = [SetParameters(WALL, {'stiffness': trial.spec.K,
                                                  'damping': trial.spec.B})]
            return list(trial.pending)
        if phase is Phase.STEP:
            # The first command that can carry the step answers the delayed state the wall
            # gets with the state in hand (docs/CONTRACT.md, Stamps: a command carries the stamp
            # of the state it answers); older ones, however late they arrive (the commands
            # topic may lag the states topic under load), cannot be the onset.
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
        if trial is None or trial.phase is Phase.CHECK:
            return []
        if trial.phase.excited:
            # A command timeout is the loop's fault (e.g. while it starts up), not the
            # plant's: the trial is run again.
            return self._finish(Verdict.SAFETY_STOP, f'driver braked: {why}',
                                fault='command timeout' if 'command_timeout' in why else '')
        self._parking_brakes += 1
        if self._parking_brakes >= MAX_PARKING_BRAKES:
            # The move to this trial's setpoint itself trips a limit, and a brake reset
            # would only repeat it: give the trial up instead of looping forever.
            return self._finish(Verdict.SAFETY_STOP, f'driver braked {self._parking_brakes} times '
                                f'while parking at {trial.setpoint:g} rad: {why}')
        return self._begin_next()

    def on_foreign(self, why: str) -> list:
        """Take a change of the loop's trial parameters the experiment did not make.

        ``why``: one line naming it (:meth:`~haptic_settle.experiment.watch.ParameterWatch.event`).
        The attempt under way is not the trial's: it ends at once (its record ``disturbed``,
        run again), or, if its response is already judged and being checked, is so
        recorded when the check ends (the change may have come during the response:
        parameter events and joint states are separate topics).  The delay in force is
        no longer known: the next attempt sets it again, with the parking gains.
        """
        self.delay_ticks = None
        trial = self.trial
        if trial is None:
            return []
        trial.foreign = trial.foreign or why
        if trial.phase is Phase.CHECK:
            return []
        return self._finish(Verdict.DISTURBED, why, fault=FOREIGN_CHANGE)

    def on_command(self, stamp_ns: int, effort: float, stamped: bool = True) -> list:
        """Take one wall command; the first carrying the excitation fixes the onset.

        ``stamped``: a command of the wall (not the torque a state says was applied,
        :meth:`on_applied`); while parked it is checked against the wall's law.
        """
        if self._cutter is not None:
            self._cutter.command(stamp_ns, effort)
        self._commands.append((stamp_ns, effort))
        self._last_command_ns = max(self._last_command_ns, stamp_ns)
        trial = self.trial
        if stamped:
            self._stamped_commands = True
            if trial is not None and trial.phase is Phase.REST:
                self._check_law(trial, stamp_ns, effort)
        if trial is not None and trial.phase is Phase.CHECK:
            return self._try_check(trial)
        if trial is None or trial.phase is not Phase.STEP or trial.onset_ns is not None:
            return []
        if stamp_ns >= trial.excited_ns and abs(effort) >= 0.5 * self.settings.tau0:
            d = self.total_delay(trial.spec.added_delay_ticks)
            trial.onset_ns = stamp_ns + d * self._period_ns
            trial.last_ns = trial.onset_ns - self._period_ns
            actions = []
            unanswered, trial.unanswered = trial.unanswered, []
            for state_ns, position in unanswered:
                if self.trial is not trial or trial.phase is not Phase.STEP:
                    break                     # the buffered samples already ended it
                actions += self._record(state_ns, position)
            return actions
        return []

    def on_applied(self, stamp_ns: int, effort: float) -> list:
        """Take the torque a state says was applied, for loops whose commands carry no stamp.

        A ``Float64MultiArray`` command (ros2_control) has no stamp; the state stamped
        ``j`` reports in ``effort`` the torque applied over ``[j, j + 1)``, which is the
        command stamped ``j - d`` (docs/CONTRACT.md, Stamps): taken as that command, the
        first one carrying the excitation puts the onset at ``n0 = j``.
        """
        trial = self.trial
        if trial is None or not math.isfinite(effort):
            return []
        delay = self.total_delay(trial.spec.added_delay_ticks)
        return self.on_command(stamp_ns - delay * self._period_ns, effort, stamped=False)

    def _check_law(self, trial: _Trial, stamp_ns: int, effort: float) -> None:
        """Compare a command of the parking with the wall's law (see :data:`LAW_TOLERANCE_SHARE`).

        A runner behind the loop may see the joint at rest where the wall held it before it
        took the trial's parking parameters (at the last trial's setpoint): those states
        answer commands of the old law, and a step from there is not the theory's.  The
        states and the commands are two topics, each in order, but either may lag the
        other: a command whose state has not arrived yet is checked when it does.
        """
        position = trial.parked.get(stamp_ns)
        previous = trial.parked.get(stamp_ns - self._period_ns)
        if position is None and stamp_ns > self._latest[0]:
            # Ahead of the states (their topic lags this one): checked when its state comes.
            trial.unchecked[stamp_ns] = effort
            if len(trial.unchecked) > LAW_HISTORY:
                del trial.unchecked[next(iter(trial.unchecked))]
            return
        if position is None or previous is None:
            return  # answers a state from before the parking (or its first)
        stiffness, damping = self._park
        law = (-stiffness * (position - trial.setpoint)
               - damping * (position - previous) / self.settings.period)
        if abs(effort - law) > LAW_TOLERANCE_SHARE * self.settings.tau0:
            trial.law_broken_ns = max(trial.law_broken_ns, stamp_ns)
            if trial.law_since_ns <= trial.law_broken_ns:
                trial.law_since_ns = -1
        else:
            trial.law_ok_ns = max(trial.law_ok_ns, stamp_ns)
            if stamp_ns > trial.law_broken_ns and not 0 <= trial.law_since_ns <= stamp_ns:
                trial.law_since_ns = stamp_ns

    def on_state(self, stamp_ns: int, position: float, velocity: float,
                 effort: float = math.nan) -> list:
        """Take one joint state (stamp in ns, position rad, velocity rad/s, applied Nm)."""
        self._latest = (stamp_ns, position)
        if self._cutter is not None:
            self._cutter.state(stamp_ns, position, velocity, effort)
        self._states.append((stamp_ns, position, velocity, effort))
        trial = self.trial
        if trial is None and not self.finished:
            return self._wait()
        if trial is None:
            return []
        if trial.phase is Phase.CHECK:
            trial.waited += 1
            return self._try_check(trial)
        if trial.pending:
            return []
        if trial.phase is Phase.REST:
            return self._rest(trial, stamp_ns, position, velocity)
        if trial.phase is Phase.STEP:
            return self._step(trial, stamp_ns, position)
        if trial.phase is Phase.ARMED:
            return self._armed(trial, stamp_ns, position, velocity)
        return []

    def _armed(self, trial: _Trial, stamp_ns: int, position: float, velocity: float) -> list:
        """Take a state under the trial's gains before the step (:attr:`Phase.ARMED`)."""
        settings = self.settings
        trial.waited += 1
        offset = abs(position - trial.setpoint)
        if trial.offset is None:
            trial.offset = offset
        limit = settings.divergence * max(settings.tau0 / trial.spec.K, trial.offset)
        if offset > limit:
            return self._finish(Verdict.UNSTABLE, f"diverged under the trial's gains before "
                                f'the step: {offset:.3g} rad off the setpoint, parked '
                                f'{trial.offset:.3g} rad off it')
        settled = (self._at_rest(trial, stamp_ns, position, velocity)
                   or max(offset, abs(velocity) * settings.period)
                   <= SET_SHARE * settings.tau0 / trial.spec.K)
        delay = self.total_delay(trial.spec.added_delay_ticks)
        window = ARMED_WINDOWS * (delay + EXTRA_LAG_TICKS + 2)
        if trial.waited >= window and settled:
            return self._advance(trial, Event.QUIET)
        if trial.waited > window + settings.trial_ticks:
            # As a response that does not settle within the trial window: friction bounds
            # the oscillation of gains the linear theory calls unstable (a limit cycle).
            return self._finish(Verdict.UNSTABLE, 'the joint did not come to rest under the '
                                "trial's gains within " f'{settings.trial_ticks} samples')
        return []

    def _step(self, trial: _Trial, stamp_ns: int, position: float) -> list:
        """Record a state during the step, or keep it until the onset is known."""
        if trial.onset_ns is not None:
            return self._record(stamp_ns, position)
        trial.unanswered.append((stamp_ns, position))
        trial.waited += 1
        if trial.waited > self.settings.onset_timeout_ticks:
            return self._finish(Verdict.SAFETY_STOP, 'the excitation never reached the wall',
                                fault='no onset')
        if trial.waited % _RESEND_TICKS == 0:
            return [Excite(self.settings.tau0)]
        return []

    def _wait(self) -> list:
        """Parked between trials while the schedule waits (for measurements, to compute)."""
        if self._computing is not None:
            if not self._computing.done():
                return []
            computing, self._computing = self._computing, None
            computing.result()                # the computation's error, raised here
            deferred, self._deferred = self._deferred, []
            for call in deferred:
                call()
            return self._reports() + self._begin_next()
        schedule = self.schedule
        self._waited += 1
        if not schedule.ready and self._waited > MEASUREMENT_TIMEOUT_TICKS:
            if self._cutter is not None:      # cut what is pending with the samples there are
                self._cutter.finish()
            if not schedule.ready:
                schedule.stop_waiting()
        if not schedule.ready:
            return []
        if self._compute is not None:
            self._computing = self._compute(schedule.resume)
            return []
        schedule.resume()
        return self._reports() + self._begin_next()

    def _reports(self) -> list:
        """Return the schedule's new reports as actions."""
        return [Report(event) for event in self.schedule.pop_events()]

    def _rest(self, trial: _Trial, stamp_ns: int, position: float, velocity: float) -> list:
        """Take a state while parked; at rest at the setpoint, arm the trial's gains.

        The rest samples must be consecutive ticks, and as many as the loop delay plus the
        lags the timing audit searches (the trial window starts with them).
        """
        settings = self.settings
        trial.waited += 1
        if trial.waited > settings.rest_timeout_ticks:
            if self._stamped_commands and not trial.law_ok_ns > trial.law_broken_ns:
                # The wall is not on the parking law: the loop's fault, not the plant's.
                where = 'at rest' if trial.law_blocked else 'not at rest at the setpoint'
                return self._finish(Verdict.SAFETY_STOP, f"{where}, but the wall's commands do "
                                    'not follow its law at the parking gains and the setpoint '
                                    '(a parameter change not applied?)', fault='parking law')
            return self._finish(Verdict.SAFETY_STOP, 'the joint did not come to rest')
        trial.parked[stamp_ns] = position
        if len(trial.parked) > LAW_HISTORY:
            del trial.parked[next(iter(trial.parked))]
        effort = trial.unchecked.pop(stamp_ns, None)
        if effort is not None:
            self._check_law(trial, stamp_ns, effort)
        resend = [Excite(0.0)] if trial.waited % _RESEND_TICKS == 0 else []
        if not self._at_rest(trial, stamp_ns, position, velocity) or trial.waited < trial.pause:
            return resend
        if abs(position - trial.setpoint) > 0.5 * settings.tau0 / self._park[0]:
            # At rest, but away from the setpoint by about tau0/K_park: the excitation is
            # still on (the message removing it was lost); send it again, wait.
            trial.rest.clear()
            return [Excite(0.0)]
        first_ns = stamp_ns - (len(trial.rest) - 1) * self._period_ns
        delay = self.total_delay(trial.spec.added_delay_ticks)
        # The wall takes new parameters once, between two states it answers: a command on
        # the law after the last one off it shows every later state answered under the law.
        # The rest counts once every torque its samples felt was one of those (the command
        # stamped s is applied over [s + d, s + d + 1)): a command seen on the law, not
        # merely none seen off it (the commands of a parking's first states may all have
        # arrived before it began, unchecked, while its states lag the loop).
        trial.law_blocked = self._stamped_commands and not (
            trial.law_since_ns >= 0
            and first_ns >= trial.law_since_ns + (delay + 1) * self._period_ns)
        if trial.law_blocked:
            return resend  # the rest's commands are not (yet) the parking law's: wait
        return self._advance(trial, Event.AT_REST)

    def _at_rest(self, trial: _Trial, stamp_ns: int, position: float, velocity: float) -> bool:
        """Take a state into the trial's rest window; return whether the joint is at rest.

        At rest: the last ``max(rest_ticks, delay + 2 + EXTRA_LAG_TICKS)`` states are
        consecutive ticks, their positions within ``rest_tolerance`` of the step
        ``tau0/K`` of each other and ``|velocity| T`` within it.
        """
        settings = self.settings
        delay = self.total_delay(trial.spec.added_delay_ticks)
        needed = max(settings.rest_ticks, delay + 2 + EXTRA_LAG_TICKS)
        tolerance = settings.rest_tolerance * settings.tau0 / trial.spec.K
        rest = trial.rest
        consecutive = trial.last_ns is None or stamp_ns - trial.last_ns == self._period_ns
        trial.last_ns = stamp_ns
        if not consecutive or abs(velocity) * settings.period > tolerance:
            rest.clear()
            return False
        rest.append(position)
        while len(rest) > needed:
            rest.popleft()
        return len(rest) == needed and max(rest) - min(rest) <= tolerance

    def _record(self, stamp_ns: int, position: float) -> list:
        """Record a sample of the response; judge it (settled, unstable) when it can be."""
        trial = self.trial
        if stamp_ns < trial.onset_ns or stamp_ns <= trial.last_ns:
            return []
        trial.last_ns = stamp_ns
        settings = self.settings
        samples = trial.samples
        samples.append(position)
        step = abs(samples[0])
        expected = settings.tau0 / trial.spec.K
        if len(samples) == 1 and not step >= DEGENERATE_STEP_SHARE * expected:
            return self._finish(Verdict.REFUSED, f'degenerate response: its step {step:.3g} rad '
                                f'is not near tau0/K = {expected:.3g} rad', fault='degenerate')
        deviation = abs(position)
        if deviation > settings.divergence * step:
            return self._finish(Verdict.UNSTABLE, f'deviation {deviation:.3g} rad exceeds '
                                f'{settings.divergence:g} x the step {step:.3g} rad')
        trial.in_band = trial.in_band + 1 if deviation <= settings.threshold * step else 0
        entered = len(samples) - trial.in_band
        # Stuck: still for the hold window away from the final value, where the loop's own
        # dynamics never rest (its only equilibrium is the final value): friction holds it.
        tolerance = settings.rest_tolerance * expected
        count, low, high = trial.still
        low, high = min(low, position), max(high, position)
        trial.still = (count + 1, low, high) if count and high - low <= tolerance else (
            1, position, position)
        resting = trial.still[0] if deviation > tolerance else 0
        if resting >= settings.hold_ticks:
            where = 'inside' if trial.in_band else 'outside'
            return self._finish(Verdict.STUCK, f'came to rest {deviation / step:.3g} of the step '
                                f'off its final value ({where} the band) for '
                                f'{settings.hold_ticks} samples: held by friction')
        settled = trial.in_band >= max(settings.hold_ticks, settings.hold_fraction * entered)
        if len(samples) >= settings.trial_ticks:
            return (self._finish(Verdict.SETTLED) if settled else self._finish(
                Verdict.UNSTABLE, f'not settled within {settings.trial_ticks} samples'))
        # A response coming to rest off its final value is judged once it has rested for
        # the hold window (stuck) or moves on (settled): the loop's delayed damper sees
        # no motion after delay + 2 still samples.
        delay = self.total_delay(trial.spec.added_delay_ticks)
        if settled and resting < max(settings.rest_ticks, delay + 2):
            return self._finish(Verdict.SETTLED)
        return []

    def _finish(self, verdict: Verdict, reason: str = '', fault: str = '') -> list:
        """End the trial's response with ``verdict``: the excitation off, then the check.

        ``fault``: the attempt says nothing of the plant (the loop's fault, a degenerate
        step); it is run again while retries are left.  A recorded response is parked at
        the trial's setpoint and checked once the commands up to its end have arrived.
        """
        trial = self.trial
        actions = [Excite(0.0)] if trial.phase.excited else []
        cost = None
        if verdict.stable:        # stuck outside the band: no C*
            cost = discrete_settling_cost(trial.samples, trial.samples[0], 0.0,
                                          threshold=self.settings.threshold)
            cost = int(cost) if math.isfinite(cost) else None
        trial.judged = (verdict, reason, cost, fault)
        if trial.onset_ns is None or not trial.samples:
            return actions + self._conclude(trial, {})
        trial.phase, trial.waited = Phase.CHECK, 0
        stiffness, damping = self._park
        actions.append(SetParameters(WALL, {'stiffness': float(stiffness),
                                            'damping': float(damping),
                                            'setpoint': trial.setpoint}))
        return actions + self._try_check(trial)

    def _try_check(self, trial: _Trial) -> list:
        """Check the trial once the commands up to its end are in (or after a timeout)."""
        if self._last_command_ns < trial.last_ns and trial.waited <= CHECK_TIMEOUT_TICKS:
            return []
        return self._conclude(trial, self._check(trial))

    def _check(self, trial: _Trial) -> dict:
        """Return the trial window's missing samples, its timing and what is wrong with it.

        The window runs from ``delay + EXTRA_LAG_TICKS`` ticks before the excitation
        command ``s_e`` (the rest samples) to the end of the response.  The timing audit
        needs the nominal delay: without a known intrinsic delay it is not run.
        """
        period = self._period_ns
        delay = self.total_delay(trial.spec.added_delay_ticks)
        excitation_ns = trial.onset_ns - delay * period
        first_ns = excitation_ns - (delay + EXTRA_LAG_TICKS) * period
        size = (trial.last_ns - first_ns) // period + 1
        states = _window(self._states, first_ns, trial.last_ns)
        commands = _window(self._commands, first_ns, trial.last_ns)
        checked = {
            'missing_samples': size - len({round((s[0] - first_ns) / period) for s in states}),
            'missing_commands': size - len({round((c[0] - first_ns) / period)
                                            for c in commands})}
        missing = checked['missing_samples'] + checked['missing_commands']
        if missing:
            checked['problem'] = (Verdict.INCOMPLETE, (
                f"{checked['missing_samples']} joint states and {checked['missing_commands']} "
                f'wall commands of the {size} ticks of the trial window are missing'))
            return checked
        unexcited = self._unexcited(trial, states, commands, excitation_ns, delay)
        if unexcited and unexcited[0] == excitation_ns:
            # |law| >= tau0 / 2 alone: the joint far from the setpoint, the onset not the step's.
            position = next(s[1] for s in states if s[0] == excitation_ns)
            away = abs(position - trial.setpoint) * trial.spec.K / self.settings.tau0
            checked['problem'] = (Verdict.DISTURBED, (
                "the command taken for the step's onset is the wall's law alone: the joint was "
                f"{away:.2g} tau0/K from the setpoint (the wall's commands not applied?)"))
            return checked
        if unexcited:
            checked['problem'] = (Verdict.DISTURBED, (
                f'{len(unexcited)} wall commands of the response lack the step, from the one '
                f'{(unexcited[0] - excitation_ns) // period} ticks after the excitation on: '
                'the wall dropped the excitation (not re-sent within its excitation_timeout)'))
            return checked
        if self.settings.intrinsic_delay_ticks is None:
            return checked
        state_columns = list(zip(*states, strict=True))
        command_columns = list(zip(*commands, strict=True))
        timing = audit_trial(*state_columns, *command_columns, excitation_ns=excitation_ns,
                             delay_ticks=delay, period=self.settings.period)
        checked['timing'] = timing.as_dict()
        if timing.disturbed:
            checked['problem'] = (Verdict.DISTURBED, (
                f'{timing.late_ticks} late, {timing.early_ticks} early and '
                f'{timing.unmatched_ticks} unmatched ticks (applied delay '
                f'{timing.applied_delay_ticks}, nominal {delay})'))
        return checked

    def _unexcited(self, trial: _Trial, states: list, commands: list, excitation_ns: int,
                   delay: int) -> list[int]:
        """Return the stamps of the response's wall commands that do not carry the step.

        The commands answering the states from the excitation command ``s_e`` to the end of
        the response are the wall's law at the trial's gains and setpoint plus ``tau0``
        (or saturated).  One within :data:`LAW_TOLERANCE_SHARE` of ``tau0`` of the law
        alone shows the wall without the excitation: it dropped it, not re-sent within
        its ``excitation_timeout`` (the experiment's messages lost on the way, or late).
        Only stamped commands (the wall's own) are checked.
        """
        if not self._stamped_commands:
            return []
        period, settings = self._period_ns, self.settings
        positions = {stamp: position for stamp, position, _, _ in states}
        last_ns = trial.last_ns - delay * period
        stiffness, damping = trial.spec.K, trial.spec.B
        unexcited = []
        for stamp_ns, effort in commands:
            position = positions.get(stamp_ns)
            previous = positions.get(stamp_ns - period)
            if not excitation_ns <= stamp_ns <= last_ns or position is None or previous is None:
                continue
            law = (-stiffness * (position - trial.setpoint)
                   - damping * (position - previous) / settings.period)
            if abs(effort - law) <= LAW_TOLERANCE_SHARE * settings.tau0:
                unexcited.append(stamp_ns)
        return sorted(unexcited)

    def _conclude(self, trial: _Trial, checked: dict) -> list:
        """Record the attempt; run the trial again, give its outcome, or stop the run.

        A faulty attempt (the check's problem, or the loop's ``fault``) is run again while
        retries are left.  After the last one the trial is never judged from a fault: if
        every attempt failed for the same reason, or one of them for a loop fault (it cannot
        be run as specified), the run stops (:attr:`stopped`) and the attempt is recorded
        as one to run again (a resume starts with it); a mix of disturbed and incomplete
        attempts leaves it unjudged and the run goes on.
        """
        verdict, reason, cost, fault = trial.judged
        problem = checked.get('problem') or ((verdict, reason) if fault else None)
        kind = str(problem[0]) if 'problem' in checked else fault
        if trial.foreign:
            problem, kind = (Verdict.DISTURBED, trial.foreign), FOREIGN_CHANGE
        self._faulty_row = 0 if problem is None else self._faulty_row + 1
        if problem is not None:
            verdict, why = problem
            cost = None
            self._failed_attempts[kind] += 1
            if trial.attempt < self.settings.disturbed_retries:
                self.repeats += 1
                result = self._result(trial, verdict, f'{why}; run again', cost, checked,
                                      repeated=True)
                return ([Finished(result)] + self._reports()
                        + self._begin_next(attempt=trial.attempt + 1))
            counts = ', '.join(f'{n} {kind}' for kind, n in self._failed_attempts.most_common())
            reason = f'{why} (no clean attempt in {trial.attempt + 1}: {counts})'
            if len(self._failed_attempts) == 1 or not self._failed_attempts.keys() <= UNJUDGED:
                self.stopped = f'trial {trial.spec.trial}: {verdict}: {reason}'
                result = self._result(trial, verdict, f'{reason}; the run stops', cost, checked,
                                      repeated=True)
                self._failed_attempts.clear()
                return [Finished(result)] + self._reports() + self._begin_next()
        self._record_unjudged(trial.spec.trial, verdict, reason)
        result = self._result(trial, verdict, reason, cost, checked)
        self._failed_attempts.clear()
        self.counts[verdict] += 1
        self.schedule.record(verdict, cost)
        if self._cutter is not None:
            self._cutter.record(result.record())
        self._parking_brakes = 0
        return [Finished(result)] + self._reports() + self._begin_next()

    def _record_unjudged(self, number: int, verdict: Verdict, reason: str) -> None:
        """Count a trial that ends unjudged; stop the run at the last of a row of them."""
        if not verdict.unjudged:
            self._unjudged_row = 0
            return
        self.unjudged.append(number)
        self._unjudged_row += 1
        if self._unjudged_row >= UNJUDGED_IN_A_ROW:
            self.stopped = (f'trial {number}: {verdict}: {reason}; {self._unjudged_row} '
                            'trials in a row without a clean attempt')

    def _result(self, trial: _Trial, verdict: Verdict, reason: str, cost: int | None,
                checked: dict, repeated: bool = False) -> TrialResult:
        """Return the ``/trials`` record of an attempt."""
        settings, spec = self.settings, trial.spec
        recorded = trial.onset_ns is not None and bool(trial.samples)
        return TrialResult(
            trial=spec.trial, K=spec.K, B=spec.B, added_delay_ticks=spec.added_delay_ticks,
            intrinsic_delay_ticks=settings.intrinsic_delay_ticks, tau0=settings.tau0,
            setpoint=trial.setpoint, period=settings.period,
            start_ns=trial.onset_ns if recorded else None,
            end_ns=trial.last_ns if recorded else None,
            onset_ns=trial.onset_ns, verdict=verdict, Cstar=cost,
            threshold=settings.threshold, mode=self.schedule.mode, reason=reason,
            samples=len(trial.samples), missing_samples=checked.get('missing_samples', 0),
            missing_commands=checked.get('missing_commands', 0), attempt=trial.attempt,
            repeated=repeated, timing=checked.get('timing', {}))

    def resume(self, trials: Iterable[Mapping], measurements: Iterable[tuple] = (),
               declared: Mapping | None = None) -> int:
        """Replay the finished trials of a bag (before :meth:`start`); return their number.

        ``measurements``: the bag's trials measured by the analysis, with their responses
        (for a schedule that :attr:`~Schedule.measures`); ``declared``: the plant the bag's
        driver declared (its latest ``driver`` event).
        """
        trials = [record for record in trials if not record.get('repeated')]
        if declared:
            self.declare(declared)
        replayed = self.schedule.replay(trials, measurements)
        for record in trials:
            self.counts[record['verdict']] += 1
            self._record_unjudged(record['trial'], Verdict.parse(record['verdict']),
                                  record.get('reason', ''))
        return replayed
