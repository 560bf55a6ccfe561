"""The one way a haptic_settle process starts, spins and stops its nodes.

Every node's ``main()`` and the demo go through :class:`Runtime` (usually via
:func:`run`)::

    def main(args=None):
        return run_nodes([VirtualWall], args, prog='virtual_wall')

    def main(args=None):                      # a node with an end: 0 done, 130 stopped
        def experiment(runtime):
            node = runtime.add(Experiment, on_exit=Experiment.close)
            return runtime.spin(node.finished, stay=not node.config['exit_when_done'])
        return run(experiment, args, prog='experiment')

Shutdown: SIGINT (Ctrl-C) and SIGTERM only set a flag (rclpy's own handlers are off:
they raise inside a callback, which in rclpy 7.1.6 ends in ``RuntimeError: Unable to
convert call argument '0' to Python object``).  A timer checks the flag every
``STOP_CHECK_S`` and completes the future the executor spins on, so no callback is
cut in half; then the ``on_exit`` hooks run, the executor and the nodes are destroyed
and the context is shut down, without a traceback.  That destruction is the middleware's,
which can hang there (docs/benchmarks.md, Test suite: a node that does not stop); should it
not be done within ``TEARDOWN_TIMEOUT_S`` the process prints every thread's Python stack
(``Timeout (0:00:05)!``, :mod:`faulthandler`) and exits with code 1.  What the ``on_exit``
hooks keep (a bag, the loop values restored) is done by then.  SIGUSR1 prints the same
stacks at any time and the process goes on.

Spin strategy: ``spin_until_future_complete`` runs callback after callback inside the
executor (one call per ``STOP_CHECK_S`` instead of one ``spin_once`` per callback:
~1.15x the one-process lockstep ticks/s in an interleaved A/B on a loaded machine).  A
busy EventsExecutor (rclpy 7.1.6) does not return at its timeout, and ``spin()``
returns neither on ``rclpy.try_shutdown()`` from a callback nor on SIGINT, hence the
future.

Exit codes: 0 (a node without an end stopped by a signal, or a node with an end done),
130 (a node with an end stopped before it was done), 2 (a refused start-up parameter,
a bad option, a missing or malformed ``--params-file`` (checked before ``rclpy.init``),
bad ROS arguments or a bad bag: one line on stderr).

Parameters files: once a node is constructed, each ``--params-file`` that sets none of
its parameters (no section matching its fully qualified name,
:mod:`haptic_settle.nodes.params_file`) is named in one warning line with the file's
sections: the node runs on its defaults.
"""

import argparse
from contextlib import contextmanager
import faulthandler
import os
import signal
import sys
import threading

from haptic_settle.nodes.common import executor_names, make_executor
from haptic_settle.nodes.help import ParametersHelp
from haptic_settle.nodes.params_file import params_files, read_sections, unmatched_warning
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.utilities import remove_ros_args

STOP_CHECK_S = 0.1
"""How often a spinning process checks for SIGINT/SIGTERM (s)."""
INTERRUPTED = 130
"""Exit code of a node with an end that was stopped before it was done."""
USAGE_ERROR = 2
"""Exit code of a refused start-up parameter or option."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
STACKS_SIGNAL = signal.SIGUSR1
"""Prints every thread's Python stack on stderr; the process goes on."""
TEARDOWN_TIMEOUT_S = 5
"""The most the middleware gets to destroy the nodes and the context at exit (s)."""
TEARDOWN_TIMEOUT_LINE = 'Timeout (0:{:02d}:{:02d})!'.format(*divmod(TEARDOWN_TIMEOUT_S, 60))
"""The first line on stderr of a process ended by its teardown's timeout (faulthandler's)."""


@contextmanager
def rcl_environment(environment):
    """Set environment variables for the duration of ``rclpy.init`` only.

    rcl reads the discovery range (``ROS_AUTOMATIC_DISCOVERY_RANGE``) and the log
    directory (``ROS_LOG_DIR``) from the environment when a context is initialized,
    with no argument for them; the previous environment is restored afterwards.

    Parameters
    ----------
    environment : dict of str to str or None
        The variables to set (nothing is changed for None or an empty dict).
    """
    saved = {name: os.environ.get(name) for name in environment or {}}
    os.environ.update(environment or {})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def read_params_files(args) -> dict:
    """Read every ``--params-file`` of the command line ``args``: ``{path: sections}``.

    Raises
    ------
    ValueError
        For a missing, unreadable or malformed file: one line naming it (rcl's own
        error, in ``rclpy.init`` or ``remove_ros_args``, is a traceback).
    """
    return {path: read_sections(path) for path in params_files(args)}


class Runtime:
    """A context manager owning rclpy's context, one executor and the nodes on it.

    Parameters
    ----------
    args : list of str, optional
        Command line given to ``rclpy.init`` (``--ros-args`` are taken from it).
    domain_id : int, optional
        ``ROS_DOMAIN_ID`` of the context (default: the environment's).
    executor : {'events', 'single'}, optional
        The executor (default: the best there is, :func:`~.common.make_executor`).
    environment : dict of str to str, optional
        Variables rcl reads only from the environment, set while the context is
        initialized (:func:`rcl_environment`).
    """

    def __init__(self, args=None, *, domain_id=None, executor=None, environment=None):
        self.args = args
        self.domain_id = domain_id
        self.executor_kind = executor
        self.environment = environment
        self.executor = None
        self.nodes = []
        self.stop_signals = []
        self._on_exit = []
        self._previous_handlers = {}
        self.params_files = read_params_files(sys.argv if args is None else args)

    def __enter__(self):
        """Install the stop-signal handlers, initialize rclpy and make the executor."""
        if threading.current_thread() is threading.main_thread():
            self._previous_handlers = {
                number: signal.signal(number, lambda sig, frame: self.stop_signals.append(sig))
                for number in STOP_SIGNALS}
            faulthandler.register(STACKS_SIGNAL, all_threads=True)
        try:
            with rcl_environment(self.environment):
                rclpy.init(args=self.args, domain_id=self.domain_id,
                           signal_handler_options=SignalHandlerOptions.NO)
            self.executor = make_executor(self.executor_kind)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, exc_type, exc, traceback):
        """Run the exit hooks, destroy executor and nodes, shut rclpy down."""
        for hook, node in reversed(self._on_exit):
            hook(node)
        faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT_S, exit=True)
        try:
            if self.executor is not None:
                self.executor.shutdown()
            for node in self.nodes:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()
        for number, handler in self._previous_handlers.items():
            signal.signal(number, handler)
        if self._previous_handlers:
            faulthandler.unregister(STACKS_SIGNAL)
        return False

    def _check_parameters(self, node):
        """Warn (one line per file) if a ``--params-file`` set none of ``node``'s parameters."""
        declared = set(node.list_parameters([], 0).names) - {'use_sim_time'}
        fqn = node.get_fully_qualified_name()
        for path, found in self.params_files.items():
            warning = unmatched_warning(path, found, fqn, declared)
            if warning:
                node.get_logger().warning(warning)

    @property
    def stopped(self) -> bool:
        """Whether SIGINT or SIGTERM arrived."""
        return bool(self.stop_signals)

    def add(self, factory, *, on_exit=None):
        """Construct a node and spin it on the executor.

        Parameters
        ----------
        factory : callable
            Returns the node (a node class, or a function building one).
        on_exit : callable, optional
            ``on_exit(node)`` runs at shutdown, before the node is destroyed (e.g. to
            close a bag), also after an interruption.

        Returns
        -------
        rclpy.node.Node
            The node.
        """
        node = factory()
        self.nodes.append(node)
        self._check_parameters(node)
        if on_exit is not None:
            self._on_exit.append((on_exit, node))
        self.executor.add_node(node)
        return node

    def spin(self, until=None, *, stay=False, tick=None) -> int:
        """Spin the nodes until a stop signal, or until ``until`` is done.

        Parameters
        ----------
        until : rclpy.task.Future, optional
            The end of the work (None: spin until a stop signal).
        stay : bool
            Keep spinning after ``until`` is done, until a stop signal.
        tick : callable, optional
            Called every ``STOP_CHECK_S`` while spinning (e.g. a progress line).

        Returns
        -------
        int
            The exit code: 0, or ``INTERRUPTED`` if ``until`` was not done.
        """
        if not self.nodes:
            raise ValueError('spin() needs a node (add one first)')
        wake = Future()

        def wake_up(_=None):
            if not wake.done():
                wake.set_result(None)

        def check():
            if tick is not None:
                tick()
            if self.stop_signals:
                wake_up()

        if until is not None and not stay:
            until.add_done_callback(wake_up)
        timer = self.nodes[0].create_timer(STOP_CHECK_S, check)
        try:
            while not wake.done() and not self.stop_signals and rclpy.ok():
                self.executor.spin_until_future_complete(wake, timeout_sec=STOP_CHECK_S)
        except ExternalShutdownException:
            pass
        finally:
            self.nodes[0].destroy_timer(timer)
        return 0 if until is None or until.done() else INTERRUPTED


def run(body, args=None, *, prog, executor=None, errors=(ValueError, ParameterException),
        nodes=()):
    """Run ``body(runtime)`` in a :class:`Runtime`; return its exit code.

    The command line may hold ``--executor events|single`` before ``--ros-args``;
    ``-h``/``--help`` prints the usage and the parameters of ``nodes`` and exits 0
    before anything starts (:class:`~haptic_settle.nodes.help.ParametersHelp`).

    Parameters
    ----------
    body : callable
        ``body(runtime) -> int``: adds the nodes, spins, returns the exit code.
    args : list of str, optional
        Command line (default ``sys.argv``).
    prog : str
        Program name of the error messages.
    executor : {'events', 'single'}, optional
        Default executor (the command line's ``--executor`` overrides it).
    errors : tuple of type
        Exceptions reported as one line ``prog: error: ...`` with exit code 2 (the
        default: refused parameters; ``BagError`` is a ``ValueError``).
    nodes : sequence of type
        The node classes ``body`` runs, whose parameters ``--help`` lists.

    Returns
    -------
    int
        The exit code (see the module docstring).
    """
    args = sys.argv if args is None else list(args)
    parser = argparse.ArgumentParser(prog=prog, description=_description(prog, nodes),
                                     add_help=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('-h', '--help', action=ParametersHelp, nodes=nodes)
    parser.add_argument('--executor', choices=executor_names(), default=executor,
                        help='executor (default: events where available)')
    try:
        read_params_files(args)  # before rcl parses them
        options = parser.parse_args(remove_ros_args(args)[1:])
        with Runtime(args, executor=options.executor) as runtime:
            return body(runtime)
    except errors as error:
        print(f'{prog}: error: {error}', file=sys.stderr)
        return USAGE_ERROR
    except rclpy_implementation.RCLInvalidROSArgsError as error:
        print(f'{prog}: error: {str(error).splitlines()[0]}', file=sys.stderr)
        return USAGE_ERROR
    except KeyboardInterrupt:  # Ctrl-C before the handlers were installed
        return INTERRUPTED


def run_nodes(node_classes, args=None, *, prog, connect=None):
    """Run nodes without an end in one process until SIGINT or SIGTERM (exit code 0).

    Parameters
    ----------
    node_classes : sequence of callable
        The nodes, constructed in this order (``bringup --layout single`` passes three).
    args : list of str, optional
        Command line (default ``sys.argv``).
    prog : str
        Program name of the error messages.
    connect : callable, optional
        ``connect(nodes)`` after every node is constructed, before spinning (nodes of one
        process that hand each other data in place of a topic).

    Returns
    -------
    int
        0, or 2 for a refused parameter or a bad option.
    """
    def spin_all(runtime):
        for node_class in node_classes:
            if runtime.stopped:
                return 0
            runtime.add(node_class)
        if connect is not None:
            connect(runtime.nodes)
        return runtime.spin()
    return run(spin_all, args, prog=prog, nodes=node_classes)


def _description(prog, nodes) -> str:
    """Return the help's description: the first line of each node module's docstring."""
    lines = [(sys.modules[node.__module__].__doc__ or '').strip().splitlines()[:1]
             for node in nodes]
    summary = '\n'.join(line[0] for line in lines if line) or f'haptic_settle {prog}'
    return (f'{summary}\n\nusage of the node: {prog} [options] [--ros-args '
            f'[-p NAME:=VALUE ...] [--params-file FILE] [-r FROM:=TO ...]]')
