"""The actions the :class:`~haptic_settle.experiment.runner.Runner` returns for the node.

The runner never talks to ROS: it returns these, and the experiment node
(``haptic_settle.nodes.experiment``) or an in-process loop executes them in order.

- :class:`SetParameters`: set parameters of a loop node (:data:`WALL`, :data:`DELAY`,
  :data:`DRIVER`) and report the answer back (``Runner.on_parameters``).
- :class:`Excite`: publish an excitation torque.
- :class:`Finished`: a trial is over; its :class:`TrialResult` is the ``/trials``
  record (docs/CONTRACT.md, The trials topic).
- :class:`Report`: a schedule's report (a ``/trials`` event).
"""

from dataclasses import asdict, dataclass, field

from haptic_settle.records.verdict import Verdict

#: The loop nodes the runner sets parameters of (their default names).
WALL = 'virtual_wall'
DELAY = 'delay_injection'
DRIVER = 'joint_driver'
#: The timing fields of a ``/trials`` record
#: (:meth:`haptic_settle.records.timing.TrialTiming.as_dict`); all null for a trial
#: not audited (no response recorded, or the intrinsic delay unknown).
TIMING_FIELDS = ('disturbed', 'late_ticks', 'early_ticks', 'skipped_commands',
                 'unmatched_ticks', 'braked_ticks', 'unknown_ticks', 'applied_delay_ticks',
                 'applied_delay_histogram', 'timing_source', 'timing_tolerance',
                 'audited_ticks')


@dataclass(frozen=True, eq=False)
class SetParameters:
    """Action: set ROS parameters of ``node`` (WALL, DELAY or DRIVER); confirm to the runner.

    Compared and hashed by identity: each action is one request, answered once.
    """

    node: str
    """:data:`WALL`, :data:`DELAY` or :data:`DRIVER`."""
    values: dict
    """Parameter name -> value."""


@dataclass(frozen=True)
class Excite:
    """Action: publish this excitation torque (Nm) on ``excitation``."""

    torque: float


@dataclass(frozen=True)
class TrialResult:
    """A finished trial: the ``/trials`` record (docs/CONTRACT.md, The trials topic).

    The fields are the record's keys: the trial's gains (Nm/rad, Nms/rad) and delays
    (ticks), the step ``tau0`` (Nm) and the ``setpoint`` (rad), the sampling ``period``
    (s), the stamps (ns) of the recorded response and of its onset, the verdict and
    ``Cstar`` (samples, settled trials), the settling ``threshold`` and the schedule's
    ``mode``.
    """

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
    verdict: Verdict
    Cstar: int | None
    threshold: float
    mode: str
    reason: str = ''
    """Why the verdict (empty for settled)."""
    samples: int = 0
    """Samples of the recorded response."""
    missing_samples: int = 0
    """Joint states of the trial window (from the rest before the excitation to the end)
    that never arrived (0 when the recording is complete)."""
    missing_commands: int = 0
    """Wall commands of the trial window that never arrived."""
    attempt: int = 0
    """0-based attempt of this trial (a disturbed, incomplete or degenerate attempt is
    run again, up to ``disturbed_retries`` times)."""
    repeated: bool = False
    """This attempt is run again: it is no outcome of the trial (the last attempt is)."""
    timing: dict = field(default_factory=dict)
    """The timing audit's fields (:data:`TIMING_FIELDS`; empty: not audited)."""

    def record(self) -> dict:
        """Return the JSON-ready ``/trials`` record, the timing fields flattened in."""
        record = asdict(self)
        timing = record.pop('timing')
        return {**record, **{name: timing.get(name) for name in TIMING_FIELDS}}


@dataclass(frozen=True)
class Finished:
    """Action: a trial is over (write its record)."""

    result: TrialResult


@dataclass(frozen=True)
class Report:
    """Action: record and log a report of the schedule (a ``/trials`` event)."""

    event: dict
