"""The lockstep loop in-process, for the experiment's pure logic (no ROS).

Built from the loop's own pure parts (MockJoint with its exact ZOH physics, DelayLine,
the wall law, the driver's intrinsic FIFO) and following docs/CONTRACT.md, so verdicts and C*
can be checked against the theory engine quickly.
"""

from collections import deque

from haptic_settle.experiment.protocol import (
    DELAY,
    DRIVER,
    WALL,
    Excite,
    Finished,
    Report,
    SetParameters,
)
from haptic_settle.loop.delay_line import DelayLine
from haptic_settle.loop.mock_joint import MockJoint, SafetyLimits
from haptic_settle.loop.wall import VirtualWall, WallLimits

INERTIA = 0.19
PERIOD = 1e-3


class SimLoop:
    """Lockstep loop in-process: driver FIFO + MockJoint, delay line, wall (docs/CONTRACT.md)."""

    def __init__(self, runner, damping=0.0, intrinsic=2, stiffness_limit=1e5,
                 position_limit=1.0, command_lag=0, inertia=INERTIA):
        self.runner = runner
        self.command_lag = command_lag    # the runner sees each command this many ticks late
        self.lagging = deque()
        self.joint = MockJoint(inertia, damping, 0.0, PERIOD,
                               limits=SafetyLimits(position_limit=position_limit,
                                                   velocity_limit=10.0, torque_limit=200.0))
        self.wall = VirtualWall(0.0, 0.0, period=PERIOD,
                                limits=WallLimits(stiffness_limit=stiffness_limit,
                                                  damping_limit=100.0, torque_limit=100.0))
        self.line = DelayLine(0, 20)
        self.fifo = deque([0.0] * intrinsic)
        self.tick = 0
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
                        self.wall.update(**action.values)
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
                self.wall.update(excitation=action.torque)
            elif isinstance(action, Finished):
                self.results.append(action.result)
            elif isinstance(action, Report):
                self.reports.append(action.event)

    def run(self, max_ticks=2_000_000):
        self.execute(self.runner.start())
        while not self.runner.finished:
            assert self.tick < max_ticks, 'the runner never finished'
            torque = self.joint.check_torque(self.fifo.popleft())
            stamp = self.tick * 1_000_000
            if self.joint.braked and not self.reported:
                self.reported = True
                self.execute(self.runner.on_brake(self.joint.why))
            self.execute(self.runner.on_state(stamp, self.joint.measured_position(),
                                              self.joint.velocity, torque))
            delayed_stamp, delayed_position = self.line.push((stamp, self.joint.position))
            command = self.wall.torque(delayed_position)
            self.lagging.append((delayed_stamp, command))
            while len(self.lagging) > self.command_lag:
                self.execute(self.runner.on_command(*self.lagging.popleft()))
            self.fifo.append(command)
            self.joint.step(torque)
            self.tick += 1
        return self.results
