"""Test support: bags written as the lockstep mock loop and the experiment would, without ROS.

For the tests and benchmarks of the analysis (its own staircase and verdicts, with their
own defaults, not the experiment's :mod:`haptic_settle.experiment.runner`): the joint is
:class:`haptic_settle.loop.mock_joint.MockJoint` (exact ZOH physics, ``theory.plant.zoh``)
or the plant ``MockPlant.model`` (:func:`haptic_settle.loop.flexible_joint.make_joint`),
the controller is
:class:`haptic_settle.loop.wall.WallLaw`; per docs/CONTRACT.md, Stamps, state ``j`` is
stamped ``j T``, the wall answers it with a command stamped ``j``, and the command
stamped ``s`` is applied over ``[s + d, s + d + 1)`` with ``d = intrinsic + added``.

Each trial (Sect. VI.A): the joint rests at the wall equilibrium ``setpoint = -tau0 / K``
(final position 0) for ``rest_ticks`` ticks, the excitation ``tau0`` enters the command
stamped ``s_e``, the onset at the plant is ``n0 = s_e + d``, and the response is recorded
until it has stayed in the band for ``hold_ticks`` (``settled``), leaves a wide envelope
(``unstable``), trips a safety limit (``safety_stop``) or reaches ``max_ticks``
(``unstable``).  One ``trials`` event per finished trial (docs/CONTRACT.md, The trials topic).

``style='record'`` imitates ``ros2 bag record``: sqlite3 storage is typical, topics are
registered in another order, log times are receive times (a little after the stamps)
and the trial events are logged when they are received.

:class:`Layout` makes the robot's side: multi-joint states (the simulated joint among
others held at 0, as ``joint_state_broadcaster`` lists them), topics in a namespace, a
second ``/joint_states`` broadcaster at a tenth of the rate, and whether the config
record names the joint and the topics (as the experiment's does).
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, field
import json
import math
from pathlib import Path

from haptic_settle.loop.flexible_joint import make_joint
from haptic_settle.loop.mock_joint import Realism, SafetyLimits
from haptic_settle.loop.wall import WallLaw
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory.plants import Plant, plant_parameters, RigidPlant
from haptic_settle.theory.settling import discrete_settling_cost
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

__all__ = ['Layout', 'MockPlant', 'Protocol', 'write_bag']


@dataclass(frozen=True)
class MockPlant:
    """The simulated joint: inertia (kg m^2), damping (Nms/rad), period (s), delay (ticks)."""

    inertia: float = 0.19
    damping: float = 0.0
    period: float = 1e-3
    intrinsic_delay_ticks: int = 2
    position_limit: float = math.inf
    position_noise: float = 0.0
    """Standard deviation of the measured position's noise, rad (mock realism)."""
    held_ticks: tuple[tuple[int, int], ...] = ()
    """``(trial, n)`` pairs: in that trial the driver applies at tick ``n0 + n`` the command
    it applied the tick before (a late command, as in real time; the nominal one is skipped)."""
    model: Plant | None = None
    """Another plant (e.g. a :class:`~haptic_settle.theory.plants.FlexiblePlant`) run by
    :func:`~haptic_settle.loop.flexible_joint.make_joint`; None: the rigid ``inertia``,
    ``damping``."""
    effort_reported: bool = True
    """False: the states carry NaN efforts, as the lockstep driver's do with
    ``intrinsic_delay_ticks`` 0 (docs/CONTRACT.md, Stamps)."""
    declared: bool = True
    """The bag holds the driver's declaration of the plant (a ``driver`` event)."""


@dataclass(frozen=True)
class Protocol:
    """Which trials to run.

    ``mode='protocol'`` (Sect. VI.A): for each added delay and each ``B`` in
    ``dampings``, raise ``K`` by ``k_step`` until unstable, then refine from the last
    stable ``K`` in steps of ``refine * k_step``.  ``mode='grid'``: every pair of
    ``stiffnesses`` x ``dampings``.
    """

    dampings: tuple[float, ...] = (10.0, 20.0)
    added_delays_ticks: tuple[int, ...] = (0,)
    mode: str = 'protocol'
    k_step: float = 200.0
    refine: float = 0.2
    stiffnesses: tuple[float, ...] = ()
    k_max: float = 20000.0
    tau0: float = 15.0
    threshold: float = 0.02
    rest_ticks: int = 20
    hold_ticks: int = 100
    max_ticks: int = 1500
    envelope: float = 3.0
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Layout:
    """The robot's joints and topics (see the module docstring)."""

    joints: tuple[str, ...] = ('joint',)
    active: str = 'joint'
    """The simulated joint (the others are at rest at 0)."""
    namespace: str = ''
    """Prefix of the loop's topics, e.g. ``'/lwr'``."""
    broadcaster: bool = False
    """Also a ``/joint_states`` of every 10th state, all joints at 0."""
    recorded: bool = True
    """The config record has ``joint_name`` and ``topics``."""

    def topic(self, name: str) -> str:
        """Return the bag topic of relative ``name``."""
        return f'{self.namespace}/{name}'

    def config(self) -> dict:
        """Return the config record's ``joint_name`` and ``topics`` (``recorded``)."""
        if not self.recorded:
            return {}
        return {'joint_name': self.active if len(self.joints) > 1 else '',
                'topics': {name: self.topic(name)
                           for name in ('joint_states', 'joint_command', 'trials')}}


class _Recorder:
    """Serialize and write the loop's messages to a rosbag2 bag."""

    def __init__(self, writer: Writer, style: str, layout: Layout = Layout()) -> None:
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        types = self.typestore.types
        self._joint_state = types['sensor_msgs/msg/JointState']
        self._header = types['std_msgs/msg/Header']
        self._time = types['builtin_interfaces/msg/Time']
        self._string = types['std_msgs/msg/String']
        self._float = types['std_msgs/msg/Float64']
        self.writer = writer
        self.style = style
        self.layout = layout
        self._ticks = 0
        names = [(layout.topic('joint_states'), 'sensor_msgs/msg/JointState'),
                 (layout.topic('joint_command'), 'sensor_msgs/msg/JointState'),
                 (layout.topic('excitation'), 'std_msgs/msg/Float64'),
                 (layout.topic('trials'), 'std_msgs/msg/String')]
        if layout.broadcaster:
            names.append(('/joint_states', 'sensor_msgs/msg/JointState'))
        if style == 'record':
            names = names[::-1]
        self.connections = {topic: writer.add_connection(topic, msgtype, typestore=self.typestore)
                            for topic, msgtype in names}
        self.messages = 0

    def _write(self, topic: str, log_ns: int, msg, msgtype: str) -> None:
        self.writer.write(self.connections[topic], log_ns,
                          self.typestore.serialize_cdr(msg, msgtype))
        self.messages += 1

    def joint(self, topic: str, stamp_ns: int, effort: float, position: float | None = None,
              velocity: float = 0.0) -> None:
        header = self._header(stamp=self._time(sec=stamp_ns // 1_000_000_000,
                                               nanosec=stamp_ns % 1_000_000_000), frame_id='')
        layout = self.layout
        if position is None:                          # a wall command: the active joint only
            msg = self._joint_state(header=header, name=[layout.active], position=np.array([]),
                                    velocity=np.array([]), effort=np.array([effort]))
        else:
            rest = np.zeros(len(layout.joints))
            at = list(layout.joints).index(layout.active)
            values = [rest.copy() for _ in range(3)]
            for array, value in zip(values, (position, velocity, effort), strict=True):
                array[at] = value
            msg = self._joint_state(header=header, name=list(layout.joints), position=values[0],
                                    velocity=values[1], effort=values[2])
            self._ticks += 1
            if layout.broadcaster and self._ticks % 10 == 0:
                other = self._joint_state(header=header, name=list(layout.joints),
                                          position=rest, velocity=rest, effort=rest)
                self._write('/joint_states', stamp_ns, other, 'sensor_msgs/msg/JointState')
        latency = 300_000 if self.style == 'record' and position is None else 0
        self._write(layout.topic(topic.lstrip('/')), stamp_ns + latency, msg,
                    'sensor_msgs/msg/JointState')

    def excitation(self, log_ns: int, torque: float) -> None:
        self._write(self.layout.topic('excitation'), log_ns, self._float(data=torque),
                    'std_msgs/msg/Float64')

    def event(self, log_ns: int, event: dict) -> None:
        latency = 2_000_000 if self.style == 'record' else 0
        self._write(self.layout.topic('trials'), log_ns + latency,
                    self._string(data=json.dumps(event)), 'std_msgs/msg/String')


class _Loop:
    """The lockstep loop of docs/CONTRACT.md (Clocks), one tick at a time."""

    def __init__(self, plant: MockPlant, protocol: Protocol, recorder: _Recorder) -> None:
        self.plant = plant
        self.protocol = protocol
        self.recorder = recorder
        self.tick = 0
        self.trial = 0

    def run_trial(self, stiffness: float, damping: float, added: int) -> dict:
        """Run one step response; write its samples and its event; return the event."""
        plant, protocol, rec = self.plant, self.protocol, self.recorder
        period_ns = round(plant.period * 1e9)
        delay = plant.intrinsic_delay_ticks + added
        setpoint = -protocol.tau0 / stiffness
        model = plant.model or RigidPlant(plant.inertia, plant.damping)
        joint = make_joint(model, plant.period, setpoint,
                           SafetyLimits(position_limit=plant.position_limit),
                           Realism(position_noise=plant.position_noise, seed=self.trial))
        wall = WallLaw(stiffness, damping, setpoint, plant.period)
        fifo = deque([0.0] * delay)
        held = {n for trial, n in plant.held_ticks if trial == self.trial}
        previous = 0.0
        excitation_tick = self.tick + protocol.rest_ticks
        onset_tick = excitation_tick + delay
        band = protocol.threshold * abs(setpoint)
        inside = 0
        response = []
        verdict = Verdict.UNSTABLE
        while True:
            j = self.tick
            if j == excitation_tick:
                wall.update(excitation=protocol.tau0)
                rec.excitation(j * period_ns, protocol.tau0)
            position, velocity = joint.measured_position(), joint.velocity
            command = wall.torque(position)
            fifo.append(command)
            nominal = fifo.popleft()
            previous = previous if j - onset_tick in held else nominal
            applied = joint.check_torque(previous)
            rec.joint('/joint_states', j * period_ns,
                      applied if plant.effort_reported else math.nan, position, velocity)
            rec.joint('/joint_command', j * period_ns, command)
            if j >= onset_tick:
                response.append(position)
                inside = inside + 1 if abs(position) <= band else 0
                if inside >= protocol.hold_ticks:
                    verdict = Verdict.SETTLED
                    break
                if joint.braked:
                    verdict = Verdict.SAFETY_STOP
                    break
                if (abs(position) > protocol.envelope * abs(setpoint)
                        or len(response) >= protocol.max_ticks):
                    break
            joint.step(applied)
            self.tick += 1
        self.tick += 1
        end_ns = j * period_ns
        rec.excitation(end_ns, 0.0)
        cost = discrete_settling_cost(np.asarray(response), response[0], 0.0,
                                      threshold=protocol.threshold)
        event = {
            'trial': self.trial, 'K': stiffness, 'B': damping, 'added_delay_ticks': added,
            'intrinsic_delay_ticks': plant.intrinsic_delay_ticks, 'tau0': protocol.tau0,
            'setpoint': setpoint, 'period': plant.period, 'start_ns': onset_tick * period_ns,
            'end_ns': end_ns, 'onset_ns': onset_tick * period_ns, 'verdict': verdict,
            'Cstar': int(cost) if verdict == Verdict.SETTLED and math.isfinite(cost) else None,
            'threshold': protocol.threshold, 'mode': protocol.mode,
        }
        rec.event(end_ns, event)
        self.trial += 1
        return event

    def run(self) -> int:
        """Run the whole protocol; return the number of trials."""
        protocol = self.protocol
        for added in protocol.added_delays_ticks:
            for damping in protocol.dampings:
                if protocol.mode == 'grid':
                    for stiffness in protocol.stiffnesses:
                        self.run_trial(stiffness, damping, added)
                    continue
                stable = 0.0
                stiffness = protocol.k_step
                while stiffness <= protocol.k_max:
                    if self.run_trial(stiffness, damping, added)['verdict'] != Verdict.SETTLED:
                        break
                    stable = stiffness
                    stiffness += protocol.k_step
                step = protocol.refine * protocol.k_step
                stiffness = stable + step
                while stiffness < stable + protocol.k_step and stiffness <= protocol.k_max:
                    if self.run_trial(stiffness, damping, added)['verdict'] != Verdict.SETTLED:
                        break
                    stiffness += step
        return self.trial


def write_bag(path: str | Path, plant: MockPlant = MockPlant(), protocol: Protocol = Protocol(),
              storage: str = 'mcap', style: str = 'experiment', layout: Layout = Layout()) -> int:
    """Simulate ``protocol`` on ``plant`` and write the bag to ``path``; return the trial count.

    ``storage``: ``'mcap'`` or ``'sqlite3'``; ``style``: ``'experiment'`` (log time =
    header stamp, docs/CONTRACT.md, Bag layout) or ``'record'`` (see the module docstring);
    ``layout``: the joints and topics (:class:`Layout`).
    """
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    with Writer(Path(path), version=9, storage_plugin=plugin) as writer:
        recorder = _Recorder(writer, style, layout)
        config = {'event': 'config', **asdict(plant), **asdict(protocol),
                  'trial_ticks': protocol.max_ticks, **layout.config()}
        recorder.event(0, config)
        model = plant.model or RigidPlant(plant.inertia, plant.damping)
        if plant.declared:
            recorder.event(0, {'event': 'driver', 'session': None,
                               'plant': plant_parameters(model)})
        return _Loop(plant, protocol, recorder).run()
