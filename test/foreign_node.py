"""A foreign participant: another process on the domain that sets the loop's parameters.

Started with its own node name and namespace (``--ros-args -r __node:=meddler -r
__ns:=/intruder``), it sets, in order, each ``--set NODE NAME=VALUE`` (a YAML value) through
``NODE/set_parameters``, one request every ``--every`` s, and prints one line per answer::

    set /virtual_wall stiffness=50000.0: refused: guard stable: ...
    set /virtual_wall stiffness=1600.0: accepted

``--when-excited``: first wait until an excitation other than 0 is published on
``/excitation`` (a trial's step is under way).  Exits 0 once every request is answered, 1 if
one was not within 10 s or no excitation came within 120 s.
"""

import argparse
import sys
import time

from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
import yaml

ANSWER_TIMEOUT_S = 10.0
RESEND_S = 2.0
EXCITATION_TIMEOUT_S = 120.0


def spin_until(node, done, timeout):
    """Spin ``node`` until ``done()``; return whether it became true within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


def set_one(node, clients, target, name, value):
    """Set ``target``'s parameter ``name``; return the SetParametersResult (None: no answer)."""
    client = clients.setdefault(target, node.create_client(SetParameters,
                                                           f'{target}/set_parameters'))
    if not spin_until(node, client.service_is_ready, ANSWER_TIMEOUT_S):
        return None
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    futures = [client.call_async(request)]
    sent = [time.monotonic()]

    def answered():
        if any(f.done() for f in futures):
            return True
        if time.monotonic() - sent[0] > RESEND_S:   # a response lost to discovery
            futures.append(client.call_async(request))
            sent[0] = time.monotonic()
        return False

    if not spin_until(node, answered, ANSWER_TIMEOUT_S):
        return None
    return next(f for f in futures if f.done()).result().results[0]


def main(argv=None):
    """Parse the changes, wait if asked, set them one by one, print each answer."""
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser()
    parser.add_argument('--set', nargs=2, action='append', default=[],
                        metavar=('NODE', 'NAME=VALUE'))
    parser.add_argument('--every', type=float, default=0.2)
    parser.add_argument('--when-excited', action='store_true')
    args = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = Node('foreign')
    try:
        if args.when_excited:
            excited = []
            node.create_subscription(Float64, '/excitation',
                                     lambda m: m.data and excited.append(m.data), 10)
            if not spin_until(node, lambda: excited, EXCITATION_TIMEOUT_S):
                print(f'no excitation within {EXCITATION_TIMEOUT_S} s', flush=True)
                return 1
        clients, code = {}, 0
        for target, assignment in args.set:
            name, _, text = assignment.partition('=')
            result = set_one(node, clients, target, name, yaml.safe_load(text))
            answer = ('no answer' if result is None else 'accepted' if result.successful
                      else f'refused: {result.reason}')
            code = code or int(result is None)
            print(f'set {target} {assignment}: {answer}', flush=True)
            spin_until(node, lambda: False, args.every)
        return code
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
