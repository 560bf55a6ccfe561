"""Controller: delay injection and the virtual wall in one process on one executor.

The shape a robot uses: the robot's driver is its own process (``joint_driver`` here,
the fieldbus driver there), and the control law runs in one controller process (as
ros2_control's ``controller_manager`` does), so a state goes from the delay line to the
wall without crossing a process boundary: the wall takes each delayed state within the
delay node's callback, before the delay node publishes it (:func:`connect_wall`), so the
command answering a state is one callback away from it.  ``haptic-settle bringup --layout robot``
starts ``joint_driver`` and ``controller``.  With a guarded wall (``guard``,
:mod:`haptic_settle.loop.guard`) the two nodes share what they know of the guard, the
gains and the delay on one executor (:meth:`VirtualWall.share_guard`): the robot's
layout, and the one config/lwr_joint5_guarded.yaml is for (docs/threat_model.md).

The process runs three nodes: ``delay_injection``
(:mod:`haptic_settle.nodes.delay_injection`), ``virtual_wall``
(:mod:`haptic_settle.nodes.virtual_wall`), with their names, topics and parameters
unchanged (the experiment talks to them as in any layout), and ``controller``, which owns
the process's real-time hygiene (:mod:`haptic_settle.nodes.hygiene`): read-only
parameters ``cpu_affinity``, ``realtime_priority``, ``cpu_dma_latency`` and
``gc_idle_interval``; it subscribes ``excitation`` to collect garbage only while no
trial's step is running.
"""

from haptic_settle.nodes.common import declare_parameters, EVENT_QOS
from haptic_settle.nodes.delay_injection import DelayInjection
from haptic_settle.nodes.hygiene import Hygiene, HYGIENE_PARAMETERS
from haptic_settle.nodes.runtime import run_nodes
from haptic_settle.nodes.virtual_wall import VirtualWall
from rclpy.node import Node
from std_msgs.msg import Float64


class Controller(Node):
    """The controller process's own node: its real-time hygiene (module docstring)."""

    def __init__(self, node_name='controller', **kwargs):
        """Declare the parameters, apply affinity and priority, start the idle collector."""
        super().__init__(node_name, **kwargs)
        # All read-only: the process settings apply at start.
        self.hygiene = Hygiene(self, declare_parameters(self, HYGIENE_PARAMETERS))
        self.create_subscription(Float64, 'excitation', self.hygiene.on_excitation,
                                 EVENT_QOS)

    def destroy_node(self):
        """Log what the idle collector did, give up the wake-up limit, destroy the node."""
        self.get_logger().info(self.hygiene.report())
        self.hygiene.close()
        return super().destroy_node()


def connect_wall(nodes) -> None:
    """Hand the delay node's states straight to the wall of the same process; share the guard.

    ``nodes``: the process's nodes; the wall takes the states within the delay node's
    callback (:meth:`VirtualWall.take_states_from`), so a state goes from the driver to
    its command in one callback of the executor (unless a remapping points the wall at
    another topic than the delay node's).  The two check each other's changes against the
    wall's guard in place (:meth:`VirtualWall.share_guard`): on one executor no change of
    the gains can slip past a change of the delay.

    Raises
    ------
    ValueError
        One line: the wall's gains are outside its guard at the delay node's delay.
    """
    delay, = (node for node in nodes if isinstance(node, DelayInjection))
    wall, = (node for node in nodes if isinstance(node, VirtualWall))
    wall.take_states_from(delay)
    wall.share_guard(delay)


def main(args=None):
    """Run the controller process (console script ``controller``)."""
    return run_nodes([Controller, DelayInjection, VirtualWall], args, prog='controller',
                     connect=connect_wall)


if __name__ == '__main__':
    raise SystemExit(main())
