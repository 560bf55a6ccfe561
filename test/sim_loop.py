"""The lockstep loop in-process, for the experiment's pure logic (no ROS).

Built from the loop's own pure parts (MockJoint with its exact ZOH physics, DelayLine,
the wall law, the driver's intrinsic FIFO) and following docs/CONTRACT.md, so verdicts and C*
can be checked against the theory engine quickly.
"""

from collections import deque
import json

from haptic_settle.bag.writer import JOINT_STATE, TYPESTORE
from haptic_settle.experiment.actions import (
    DELAY,
    DRIVER,
    Excite,
    Finished,
    Report,
    SetParameters,
    WALL,
)
from haptic_settle.loop.delay_line import DelayLine
from haptic_settle.loop.flexible_joint import make_joint
from haptic_settle.loop.mock_joint import SafetyLimits
from haptic_settle.loop.wall import WallLaw, WallLimits
from haptic_settle.theory.plants import plant_parameters, RigidPlant
import numpy as np

INERTIA = 0.19
PERIOD = 1e-3


def joint_state_cdr(stamp_ns, position, velocity=0.0, effort=0.0):
    """Return a CDR sensor_msgs/JointState of one joint (what the node's topics carry)."""
    types = TYPESTORE.types
    seconds, nanoseconds = divmod(stamp_ns, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=seconds, nanosec=nanoseconds),
        frame_id='')
    message = types[JOINT_STATE](header=header, name=['joint'],
                                 position=np.array([position]),
                                 velocity=np.array([velocity]), effort=np.array([effort]))
    return bytes(TYPESTORE.serialize_cdr(message, JOINT_STATE))


class SimLoop:
    """The lockstep loop in-process: driver FIFO + MockJoint, delay line, wall (docs/CONTRACT.md).

    With a ``session`` (:class:`haptic_settle.experiment.session.Session`) the messages
    go through it, as CDR, to the bag and the runner (as in the experiment node), and
    the run starts once the clock is past the session's bag; ``start_tick``: the clock's
    first tick.

    Faults to inject: ``drop_states`` (ticks whose joint state never reaches the runner: a
    recording gap), ``hold_commands`` (ticks at which the driver holds the torque of the
    tick before instead of applying the command due: a late tick), ``ignore_setpoints``
    (this many setpoint changes the wall ignores: the joint parks away from the setpoint,
    so the response's step is degenerate), ``brakes`` (tick -> why: the driver brakes
    then, e.g. on a command timeout), ``setpoint_lag`` (the wall applies a setpoint this
    many ticks after confirming it: a runner behind the loop), ``command_lag`` and
    ``state_lag`` (the runner sees each command, or each state, this many ticks late: one
    of the two topics lags the other in a loaded recorder), ``stamped_commands`` False
    (no commands: the runner takes the torque the states report, as on ros2_control),
    ``excitation_drops`` (step number, from 1 -> ticks: the wall zeroes that step's
    excitation so many ticks after it took it, as its ``excitation_timeout`` does with an
    excitation the experiment's re-sends did not reach).
    ``plant`` (a :mod:`haptic_settle.theory.plants` plant): the joint instead of the rigid
    ``inertia``, ``damping``; ``joint``: a joint of :mod:`haptic_settle.loop` to run instead
    (e.g. a :class:`~haptic_settle.loop.mujoco_joint.MujocoJoint`; ``plant`` then declares
    its theory plant).  The wall answers the measured position, as the driver publishes it.
    ``foreign`` (tick -> ``(node, values)``): another participant sets these parameters of
    the wall or the delay node then; the runner hears of it ``foreign_lag`` ticks later
    (``Runner.on_foreign``, as from the parameter events).
    """

    def __init__(self, runner, damping=0.0, intrinsic=2, stiffness_limit=1e5,
                 position_limit=1.0, command_lag=0, inertia=INERTIA, session=None,
                 start_tick=0, drop_states=(), hold_commands=(), ignore_setpoints=0,
                 brakes=None, setpoint_lag=0, stamped_commands=True, plant=None,
                 state_lag=0, foreign=None, foreign_lag=0, excitation_drops=None, joint=None):
        self.runner = runner
        self.foreign, self.foreign_lag = dict(foreign or {}), foreign_lag
        self.noticed = deque()               # (tick, why) the runner hears of
        self.setpoint_lag, self.stamped_commands = setpoint_lag, stamped_commands
        self.setpoints = deque()             # (tick, setpoint) the wall applies late
        self.drop_states, self.hold_commands = set(drop_states), set(hold_commands)
        self.ignore_setpoints = ignore_setpoints
        self.brakes = dict(brakes or {})
        self.excitation_drops = dict(excitation_drops or {})
        self.steps = 0                       # steps the wall took; the tick of the last
        self.stepped_at = None
        self.applied = 0.0
        self.session = session
        self.command_lag = command_lag    # the runner sees each command this many ticks late
        self.lagging = deque()
        self.state_lag = state_lag        # ... and each state
        self.lagging_states = deque()
        limits = SafetyLimits(position_limit=position_limit, velocity_limit=10.0,
                              torque_limit=200.0)
        self.plant = plant or RigidPlant(inertia, damping)
        self.joint = joint or make_joint(self.plant, PERIOD, limits=limits)
        self.wall = WallLaw(0.0, 0.0, period=PERIOD,
                            limits=WallLimits(stiffness_limit=stiffness_limit,
                                              damping_limit=100.0, torque_limit=100.0))
        self.line = DelayLine(0, 20)
        self.fifo = deque([0.0] * intrinsic)
        self.tick = start_tick
        self.results = []
        self.reports = []
        self.excitations = []
        self.reported = False

    def execute(self, actions):
        for action in actions:
            if isinstance(action, SetParameters):
                ok, reason = True, ''
                try:
                    if action.node == WALL:
                        values = dict(action.values)
                        if self.ignore_setpoints and 'setpoint' in values:
                            self.ignore_setpoints -= 1
                            del values['setpoint']
                        if self.setpoint_lag and 'setpoint' in values:
                            self.setpoints.append((self.tick + self.setpoint_lag,
                                                   values.pop('setpoint')))
                        self.wall.update(**values)
                    elif action.node == DELAY:
                        self.line.resize(action.values['delay_ticks'])
                    elif action.node == DRIVER and action.values.get('brake_reset'):
                        self.joint.reset()
                        self.fifo = deque([0.0] * len(self.fifo))
                        self.reported = False
                except ValueError as error:
                    ok, reason = False, str(error)
                self.execute(self.runner.on_parameters(action, ok, reason))
            elif isinstance(action, Excite):
                self.excitations.append(action.torque)
                if action.torque and not self.wall.excitation:
                    self.steps += 1
                    self.stepped_at = self.tick
                self.wall.update(excitation=action.torque)
            elif isinstance(action, Finished):
                self.results.append(action.result)
            elif isinstance(action, Report):
                self.reports.append(action.event)
            if self.session is not None and isinstance(action, (Finished, Report)):
                self.session.write(action)

    def run(self, max_ticks=2_000_000, trials=None):
        """Run until the runner is finished (or ``trials`` finished); return the results."""
        start = {'event': 'start', 'braked': False, 'plant': plant_parameters(self.plant)}
        if self.session is None:
            self.runner.declare(start['plant'])      # as the driver's start status
            self.execute(self.runner.start())
        else:
            self.session.driver_status(b'', json.dumps(start))
        while not self.runner.finished and (trials is None or len(self.results) < trials):
            assert self.tick < max_ticks, 'the runner never finished'
            if self.session is not None and self.session.started is not True and \
                    self.session.ready(command_publishers=1):
                self.execute(self.session.start())
            if self.tick in self.brakes:
                self.joint.brake(self.brakes[self.tick])
            due = self.fifo.popleft()
            torque = self.joint.check_torque(self.applied if self.tick in self.hold_commands
                                             else due)
            self.applied = torque
            stamp = self.tick * 1_000_000
            if self.joint.braked and not self.reported:
                self.reported = True
                self.execute(self.runner.on_brake(self.joint.why))
            measured = self.joint.measured_position()
            if self.tick not in self.drop_states:
                self.lagging_states.append((stamp, measured, self.joint.velocity, torque))
            while len(self.lagging_states) > self.state_lag:
                self.state(self.lagging_states.popleft())
            self.meddle()
            delayed_stamp, delayed_position = self.line.push((stamp, measured))
            drop = self.excitation_drops.get(self.steps)
            if drop is not None and self.tick == self.stepped_at + drop:
                self.wall.update(excitation=0.0)
            while self.setpoints and self.setpoints[0][0] <= self.tick:
                self.wall.update(setpoint=self.setpoints.popleft()[1])
            command = self.wall.torque(delayed_position)
            self.lagging.append((delayed_stamp, command))
            while len(self.lagging) > self.command_lag:
                self.command(*self.lagging.popleft())
            self.fifo.append(command)
            self.joint.step(torque)
            self.tick += 1
        return self.results

    def meddle(self):
        """Apply another participant's change due now; tell the runner of those noticed."""
        if self.tick in self.foreign:
            node, values = self.foreign[self.tick]
            if node == WALL:
                self.wall.update(**values)
            else:
                self.line.resize(values['delay_ticks'])
            self.noticed.append((self.tick + self.foreign_lag,
                                 f'{node}: {values}, not by the experiment'))
        while self.noticed and self.noticed[0][0] <= self.tick:
            self.execute(self.runner.on_foreign(self.noticed.popleft()[1]))

    def state(self, fields):
        """Hand a joint state to the runner: stamp ns, position, velocity, effort."""
        if self.session is None:
            self.execute(self.runner.on_state(*fields))
            if not self.stamped_commands:
                self.execute(self.runner.on_applied(fields[0], fields[3]))
        else:
            self.execute(self.session.state(joint_state_cdr(*fields), fields))

    def command(self, stamp_ns, effort):
        """Hand a wall command to the runner: stamp ns, torque Nm."""
        if not self.stamped_commands:
            return                           # the runner reads the torque from the states
        if self.session is None:
            self.execute(self.runner.on_command(stamp_ns, effort))
        else:
            raw = joint_state_cdr(stamp_ns, 0.0, effort=effort)
            self.execute(self.session.command(raw, stamp_ns, effort))


def record(path, config, **loop):
    """Run the experiment of ``config`` (experiment parameters) on the loop into a bag.

    As the experiment node does: the session records every state, command and trial
    event to the bag ``path`` (MCAP, docs/CONTRACT.md, Bag layout); ``loop``: the keyword
    arguments of :class:`SimLoop` (``damping``, ``plant``, ...).  Returns the results.
    """
    from haptic_settle.experiment.parameters import defaults, make_runner
    from haptic_settle.experiment.resume import open_bag
    from haptic_settle.experiment.session import Session

    config = {**defaults(), **config}
    runner = make_runner(config)
    opened = open_bag(path, False, runner, '/experiment', config)
    session = Session(runner, opened, lambda line: None, lambda line: None)
    results = SimLoop(runner, session=session, **loop).run()
    session.finish(False, str(path))
    session.close()
    return results
