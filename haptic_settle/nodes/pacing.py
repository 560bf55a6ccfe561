"""The ``pace`` topic: a recorder reports how far it has got, a lockstep driver waits for it.

Both ends of :mod:`haptic_settle.loop.pace` over ROS (docs/CONTRACT.md, Topics, Clocks):
:class:`PaceSender` on the experiment's ``pace`` publisher, :class:`PaceListener` behind a
lockstep driver's ``pace`` subscription (``pace_lead_ticks`` > 0).  The nodes create the
publisher and the subscription (``PACE_QOS``, nodes.common), so their topics stay theirs.
"""

from collections.abc import Callable
import time

from haptic_settle.loop.pace import Pace, PaceReport
from haptic_settle.nodes.common import NS_PER_S, PACE_EVERY, PACE_SILENCE_S, set_stamp, stamp_ns
from rclpy.node import Node
from rclpy.publisher import Publisher
from std_msgs.msg import Header


class PaceSender:
    """A pacer's reports (:class:`~haptic_settle.loop.pace.PaceReport`) on ``publisher``.

    ``name``: the pacer's node, fully qualified (the reports' ``frame_id``); ``held()``:
    whether the loop is to wait where the reports are (``PaceReport.held``), asked at
    every report.
    """

    def __init__(self, publisher: Publisher, name: str, held: Callable[[], bool]):
        self.publisher = publisher
        self._message = Header(frame_id=name)
        self._report = PaceReport(PACE_EVERY)
        self._held = held

    def state(self, stamp_ns: int) -> None:
        """Take a recorded state; report after ``PACE_EVERY`` (nodes.common) of them."""
        if self._report.state(stamp_ns):
            self.send()

    def command(self, stamp_ns: int) -> None:
        """Take a recorded wall command."""
        self._report.command(stamp_ns)

    def send(self) -> None:
        """Report how far the recording has got, if that is news (or held there)."""
        self._report.held = self._held()
        paced = self._report.due()
        if paced is not None:
            set_stamp(self._message.stamp, paced)
            self.publisher.publish(self._message)


class PaceListener:
    """A lockstep driver's pacers (:class:`~haptic_settle.loop.pace.Pace`), told by ``pace``.

    The node subscribes ``pace`` with :meth:`on_pace`; ``stamp_tick(stamp_ns)`` gives the
    tick of a reported stamp, ``release()`` publishes the state a hold kept back.
    """

    def __init__(self, node: Node, lead_ticks: int, stamp_tick, release):
        self._node, self._stamp_tick, self._release = node, stamp_tick, release
        self._pace = Pace(lead_ticks, round(PACE_SILENCE_S * NS_PER_S))
        self._topic = node.resolve_topic_name('pace')  # as the node's subscription resolves it

    def hold(self, tick: int) -> bool:
        """Return whether state ``tick`` waits for a pacer (it is released when it may go)."""
        return self._pace.hold(tick)

    def check(self, tick: int) -> None:
        """If held: wait no more for pacers that left the graph or fell silent; say so."""
        if not self._pace.held:
            return
        present = {f'{info.node_namespace.rstrip("/")}/{info.node_name}' for info in
                   self._node.get_publishers_info_by_topic(self._topic)}
        for line in self._pace.leave(present, time.monotonic_ns(), tick):
            self._node.get_logger().info(line)
        if self._pace.held:
            self._release()

    def on_pace(self, message: Header) -> None:
        """Take a pacer's report; release a held state it lets go."""
        self._pace.report(message.frame_id, self._stamp_tick(stamp_ns(message.stamp)),
                          time.monotonic_ns())
        if self._pace.held:
            self._release()
