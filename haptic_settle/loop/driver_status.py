"""What the mock joint driver reports of its brake and its ticks (free of rclpy).

The driver node (:mod:`haptic_settle.nodes.joint_driver`) publishes what a
:class:`DriverReports` makes: the ``driver_status`` records (``start``, ``brake``,
``reset``; docs/CONTRACT.md, driver_status) and the ``tick_stats`` reports, and logs the
lines that go with them: the brake once when it comes, with how to release it, and the
tick statistics with the brake while it is on (a braked loop still ticks).
"""

from collections.abc import Callable
import json

from haptic_settle.loop.driver_clock import DriverClock, summary

__all__ = ['DriverReports']


class DriverReports:
    """The driver's ``driver_status`` and ``tick_stats`` reports and their log lines.

    Parameters
    ----------
    clock : DriverClock
        The driver's clock (its joint, tick and statistics).
    intrinsic_delay_ticks : int
        The robot's own loop delay, ticks (in the statistics).
    name : str
        The driver node's fully qualified name (in how to release the brake).
    status, stats : callable
        Publish a ``driver_status`` record, a ``tick_stats`` report (JSON text).
    info, error : callable
        Log a line (the node's logger).
    """

    def __init__(self, clock: DriverClock, intrinsic_delay_ticks: int, name: str,
                 status: Callable[[str], None], stats: Callable[[str], None],
                 info: Callable[[str], None], error: Callable[[str], None]):
        self.clock, self.intrinsic_delay_ticks, self.name = clock, intrinsic_delay_ticks, name
        self._status, self._stats, self._info, self._error = status, stats, info, error
        self._reported_braked = False

    def release_hint(self) -> str:
        """Say how to release the brake (with the node's name), once the cause is gone."""
        return (f'the joint stays braked until reset: ros2 service call {self.name}/reset_brake '
                f'std_srvs/srv/Trigger (or ros2 param set {self.name} brake_reset true)')

    def status(self, event: str, **extra) -> None:
        """Publish the ``driver_status`` record of ``event`` (with the fields ``extra``)."""
        self._status(json.dumps(self.clock.status(event, **extra)))

    def check_braked(self) -> None:
        """Report the brake once it has come (log and ``brake`` status)."""
        joint = self.clock.joint
        if joint.braked and not self._reported_braked:
            self._reported_braked = True
            self._error(f'BRAKE at tick {self.clock.tick}: {joint.why}; {self.release_hint()}')
            self.status('brake')

    def reset_brake(self, now_ns: int) -> str:
        """Release the brake at ``now_ns`` (monotonic); return what happened (one line)."""
        why = self.clock.reset(now_ns)
        if why is None:
            return 'not braked'
        self._reported_braked = False
        message = (f'brake released (was: {why}); joint at rest at '
                   f'{self.clock.joint.initial_position} rad')
        self._info(message)
        self.status('reset', previous_why=why)
        return message

    def stats(self) -> None:
        """Publish the tick statistics and log their line (with the brake, while it is on)."""
        joint = self.clock.joint
        report = {'clock': self.clock.clock, 'braked': joint.braked,
                  'intrinsic_delay_ticks': self.intrinsic_delay_ticks,
                  **self.clock.stats.report()}
        self._stats(json.dumps(report))
        line = summary(report)
        if joint.braked:   # a braked loop still ticks: say so where rates are read
            line += f'; BRAKED since: {joint.why}; {self.release_hint()}'
        self._info(line)
