"""What the virtual wall answers to each delayed state (free of rclpy; the node publishes).

The wall node (:mod:`haptic_settle.nodes.virtual_wall`) hands every delayed state to a
:class:`WallResponder`, which

- picks the wall's joint from the state's names (:class:`~haptic_settle.loop.wall.JointPicker`)
  and says once per name list why a state is not answered;
- holds the answers back while the guard finds the loop in force outside its region
  (:class:`~haptic_settle.loop.guard.GuardedLoop`), and answers the last state held back
  once the loop is inside again (a lockstep driver waits for that answer: its re-sends do
  not pass the delay node);
- restarts the damper term at a new driver run
  (:class:`~haptic_settle.loop.delay_line.StateStream`), applies the test stalls
  (:class:`~haptic_settle.loop.stall.StallPlan`) and computes the torque of eq. (1)
  (:class:`~haptic_settle.loop.wall.WallLaw`), saying when a stale excitation was zeroed.

docs/CONTRACT.md, Parameters, gives the guard's rules.
"""

from collections.abc import Callable
import math
import time

from haptic_settle.loop.delay_line import RESTART, StateStream
from haptic_settle.loop.guard import GuardedLoop
from haptic_settle.loop.stall import StallPlan
from haptic_settle.loop.wall import JointPicker, LIVE, WallLaw

__all__ = ['WallResponder']


class WallResponder:
    """The wall's answers to the delayed states and to changes of its gains.

    Parameters
    ----------
    wall : WallLaw
        The spring-damper law.
    picker : JointPicker
        Finds the wall's joint in the states.
    loop : GuardedLoop
        What the wall knows of the guarded loop (shared with the delay node in one process).
    stream : StateStream
        The stamps of the driver run.
    stall : StallPlan
        The stalls of a test or set-up check.
    publish : callable
        ``publish(stamp_ns, torque)``: send the command answering the state stamped
        ``stamp_ns`` (ns) with ``torque`` (Nm).
    info, warning, error : callable
        Log a line (the node's logger).
    """

    def __init__(self, wall: WallLaw, picker: JointPicker, loop: GuardedLoop,
                 stream: StateStream, stall: StallPlan, publish: Callable[[int, float], None],
                 info: Callable[[str], None], warning: Callable[[str], None],
                 error: Callable[[str], None]):
        self.wall, self.picker, self.loop, self.stream, self.stall = (
            wall, picker, loop, stream, stall)
        self._publish, self._info, self._warning, self._error = publish, info, warning, error
        self.blocked = None
        """Why no command is published (the guard: the loop in force is outside it)."""
        self.unanswered = None
        """(stamp ns, position) of the last state not answered while blocked."""
        self._refused_names = None

    def recheck(self) -> None:
        """Answer the states or not, as the guard finds the loop in force; say when it changes."""
        why = self.loop.violation()
        if why == self.blocked:
            return
        if why is None:
            self._info(f'guard {self.loop.guard.mode}: delay_ticks {self.loop.delay_ticks} of '
                       f'{self.loop.delay_source} in force, K={self.wall.stiffness} Nm/rad, '
                       f'B={self.wall.damping} Nms/rad inside: commands published')
        elif self.loop.delay_ticks is None:
            self._info(f'{why}: no command until it is')
        else:
            self._error(f'{why}: no command until the loop is inside again')
        self.blocked = why
        if why is None and self.unanswered is not None:
            self.answer(*self.unanswered)
            self.unanswered = None

    def delay_known(self, delay_ticks: int | None, source: str) -> None:
        """Take the delay node's ``delay_ticks`` (None: not known), read from ``source``."""
        if delay_ticks is not None and delay_ticks != self.loop.delay_ticks:
            self._info(f'guard {self.loop.guard.mode}: delay_ticks {delay_ticks} of {source}: '
                       f'd = {self.loop.guard.intrinsic_delay_ticks + delay_ticks} ticks')
        self.loop.delay_ticks = delay_ticks
        self.recheck()

    def gains_refused(self, changes: dict) -> str | None:
        """Return why the guard refuses the change ``{name: value}`` of the gains, or None."""
        if not changes:
            return None
        return self.loop.gains_refused(changes.get('stiffness', self.wall.stiffness),
                                       changes.get('damping', self.wall.damping))

    def set_live(self, changes: dict) -> None:
        """Apply the live parameters among ``{name: value}`` (checked: the node's callbacks)."""
        changes = {name: value for name, value in changes.items() if name in LIVE}
        if not changes:
            return
        self.wall.update(**changes)
        self.loop.stiffness, self.loop.damping = self.wall.stiffness, self.wall.damping
        self._info(f'K={self.wall.stiffness} Nm/rad, B={self.wall.damping} Nms/rad, '
                   f'setpoint {self.wall.setpoint} rad')
        if self.blocked:
            self.recheck()               # gains inside again (a change was checked)

    def excite(self, torque: float) -> None:
        """Take an excitation torque (Nm); a refused one is ignored with a warning."""
        try:
            self.wall.update(excitation=torque)
        except ValueError as error:
            self._warning(f'excitation ignored: {error}')
            return
        for line in self.stall.excitation(torque):   # the step's stalls, once it is over
            self._warning(line)

    def picks(self, names) -> bool:
        """Whether the wall's joint is in ``names`` (else log why, once per name list)."""
        if self.picker.pick(names):
            return True
        self._refuse(self.picker.why)
        return False

    def _refuse(self, why: str) -> None:
        """Log why no command is published, once per name list of the states."""
        if self._refused_names is not self.picker.names:
            self._refused_names = self.picker.names
            self._error(why)

    def answer(self, stamp: int, position: float) -> None:
        """Answer the state stamped ``stamp`` (ns) at ``position`` (rad), if it may be.

        A state without a finite position of the wall's joint is not answered (a driver
        waiting for the command brakes on its timeout) and leaves the wall as it was.
        """
        if self.blocked:
            self.unanswered = (stamp, position)  # answered once the guard allows
            return  # the guard: the loop in force is outside it (logged when it began)
        if not math.isfinite(position):
            picker = self.picker
            self._refuse(f'joint_states has no finite position for joint '
                         f'{picker.names[picker.index]!r} ({position}): no command published')
            return
        if self.stream.take(stamp) == RESTART:
            self.wall.restart()  # a new driver run: no damper term across it
        stall = self.stall.before_command(stamp)
        if stall:
            time.sleep(stall)
        torque = self.wall.torque(position)
        if self.wall.dropped:
            self._warning(
                f'excitation {self.wall.dropped:g} Nm not re-sent within excitation_timeout '
                f'{self.wall.excitation_timeout:g} s: zeroed (from the state stamped {stamp} ns)')
            self.wall.dropped = 0.0
        self._publish(stamp, torque)
