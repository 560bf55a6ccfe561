"""Opening the experiment's bag: a new one, or an old one to continue (free of rclpy).

:func:`open_bag` starts a new bag (its ``config`` record to write), or, to resume, replays
the finished trials of an existing bag into the runner (and, for a schedule that learns
from measurements, the offline analysis' measurement of each), so the run goes on after
the last finished trial without repeating one.
"""

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
import time

from haptic_settle.analysis.identify import recorded_response, RecordedResponse
from haptic_settle.analysis.measure import measure_trial
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
from haptic_settle.bag.writer import BagWriter, read_trials
from haptic_settle.experiment.runner import Runner
from haptic_settle.records.measurement import TrialMeasurement


@dataclass
class OpenedBag:
    """The bag the experiment records to, and where a resumed run goes on."""

    bag: BagWriter
    replayed: int | None
    """Trials replayed from the bag (None: a new bag)."""
    after_ns: int
    """Stamp (ns) of the end of the last finished trial; messages up to it are not
    recorded again (-1: a new bag, or no trial recorded)."""
    config: dict | None = None
    """The ``config`` record to write (None: the resumed bag has one); the session logs it
    at the stamp of the first recorded state (docs/CONTRACT.md, Bag layout)."""


def open_bag(path: Path, resume: bool, runner: Runner, node: str,
             config: Mapping, topics: Mapping[str, str] | None = None) -> OpenedBag:
    """Open the bag at ``path``: continue it (``resume`` and it exists), else a new one.

    Parameters
    ----------
    path : Path
        The bag directory.
    resume : bool
        Continue an existing bag after its last finished trial.
    runner : Runner
        Not started yet; a resumed bag's trials are replayed into it.
    node : str
        The node's fully qualified name (for the ``config`` record of a new bag).
    config : mapping
        The node's parameter values (the ``config`` record of a new bag).
    topics : mapping, optional
        The graph names (remapped, namespaced) of the topics the node reads and writes,
        by their relative names (the record's ``topics``; the analysis picks the
        recorded topics of a bag by them).

    Raises
    ------
    BagError
        The bag cannot be read or written.
    ValueError
        The bag's trials are not what this schedule would run (other parameters).
    """
    if resume and path.exists():
        bag = BagWriter.resume(path)
        recorded, trials = read_trials(path)
        joint = (recorded or {}).get('joint_name') or None
        evidence, declared = (measurements(path, joint) if runner.schedule.measures
                              else ([], {}))
        replayed = runner.resume(trials, evidence, declared)
        after_ns = max((t['end_ns'] or 0) for t in trials) if trials else -1
        # A bag killed before its first state has no config record yet: this run writes it.
        return OpenedBag(bag, replayed, after_ns,
                         None if recorded else _config_record(node, config, topics))
    return OpenedBag(BagWriter(path), None, -1, _config_record(node, config, topics))


def _config_record(node: str, config: Mapping, topics: Mapping[str, str] | None) -> dict:
    """Return the bag's ``config`` event: node, start, topics and parameters."""
    return {'event': 'config', 'node': node, 'started': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
            'topics': dict(topics or {}), **config}


def measurements(path: Path, joint: str | None = None
                 ) -> tuple[list[tuple[TrialMeasurement, RecordedResponse | None]], dict]:
    """Return what a schedule learnt from the bag: its trials and the driver's plant.

    The trials measured by the offline analysis, each with its response for the
    identification (None: not usable), and the plant the latest ``driver`` event declares.
    ``joint``: the joint the bag's run rendered on (its config's ``joint_name``).
    """
    found = []

    def measured(data):
        measurement = measure_trial(data)
        found.append((measurement, recorded_response(data, measurement)))

    cutter = TrialCutter(on_trial=measured)
    stream_bag(path, cutter, joint=joint)
    cutter.finish()
    return found, cutter.declared_plant()
