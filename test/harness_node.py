"""A tiny rclpy node with misbehaviours on demand, for the tests of the ROS test harness.

Default: a talker publishing ``std_msgs/String`` on ``chatter`` at 20 Hz, with a
``greeting`` parameter (the published text; an empty greeting is refused), that exits
cleanly on SIGINT.  Options make it crash, exit early, ignore signals, print a
traceback on shutdown, print its stacks on SIGUSR1 (as a haptic_settle node does), or run
as a ``ros2 run``-style wrapper around a child copy.
"""

import argparse
import faulthandler
import os
import signal
import subprocess
import sys

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String


class Talker(Node):
    """Publish the ``greeting`` parameter on ``chatter`` and misbehave when told to."""

    def __init__(self, crash_after, exit_after):
        """Create the publisher, the parameter and the timers of the requested faults."""
        super().__init__('harness_node')
        self.declare_parameter(
            'greeting', 'hello', ParameterDescriptor(description='text published on chatter'))
        self.add_on_set_parameters_callback(self._check)
        self._publisher = self.create_publisher(String, 'chatter', 10)
        self._count = 0
        self.create_timer(0.05, self._publish)
        if crash_after is not None:
            self.create_timer(crash_after, self._crash)
        if exit_after is not None:
            self.create_timer(exit_after, self._exit)

    def _check(self, parameters):
        for parameter in parameters:
            if parameter.name == 'greeting' and not parameter.value:
                return SetParametersResult(successful=False, reason='greeting must not be empty')
        return SetParametersResult(successful=True)

    def _publish(self):
        self._count += 1
        greeting = self.get_parameter('greeting').value
        self._publisher.publish(String(data=f'{greeting} {self._count}'))

    def _crash(self):
        raise RuntimeError('harness_node crashed on purpose')

    def _exit(self):
        print('harness_node exits on its own', flush=True)
        os._exit(0)


def run_wrapper(argv):
    """Run a child copy of this node like ``ros2 run`` does; SIGTERM is not passed on."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    child = subprocess.Popen([sys.executable, __file__, *argv])
    print(f'child pid {child.pid}', flush=True)
    try:
        return child.wait()
    except KeyboardInterrupt:
        return child.wait()


def main(argv=None):
    """Parse the misbehaviour options, then spin until SIGINT."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--crash-after', type=float, help='raise an exception after SECONDS')
    parser.add_argument('--exit-after', type=float, help='exit with code 0 after SECONDS')
    parser.add_argument('--ignore', action='append', default=[], choices=['SIGINT', 'SIGTERM'])
    parser.add_argument('--traceback-on-shutdown', action='store_true')
    parser.add_argument('--exit-code', type=int, default=0, help='exit code after SIGINT')
    parser.add_argument('--wrap', action='store_true', help='run a child copy, ros2 run style')
    parser.add_argument('--stacks', action='store_true',
                        help="print the threads' stacks on SIGUSR1, as a haptic_settle node")
    args, ros_args = parser.parse_known_args(argv)
    if args.wrap:
        child_argv = [a for a in (argv if argv is not None else sys.argv[1:]) if a != '--wrap']
        return run_wrapper(child_argv)
    # SIGINT raises KeyboardInterrupt, as in a terminal, also where a background shell
    # started the tests with SIGINT ignored, and SIGTERM ends the node, also as the child
    # of the wrapper (which ignores it).  rclpy's own handlers are off: on SIGINT they shut
    # the context down beside the spin, whose next wait set then fails (an RCLError
    # traceback, 1 run in 10 started that way).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    for name in args.ignore:
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    if args.stacks:
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        node = Talker(args.crash_after, args.exit_after)
        print(f'harness_node pid {os.getpid()} up', flush=True)
        rclpy.spin(node)
    except KeyboardInterrupt:
        if args.traceback_on_shutdown:
            raise
    finally:
        rclpy.try_shutdown()
    return args.exit_code


if __name__ == '__main__':
    sys.exit(main())
