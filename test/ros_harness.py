"""Multi-process ROS 2 test harness: real node processes over real DDS, one domain per test.

A :class:`RosGraph` owns

- a ``ROS_DOMAIN_ID`` unique among all processes on the machine (an ``flock`` on
  ``/tmp/haptic_settle_domains/<id>.lock``, ids 100..230), localhost discovery only, and a
  temporary ``ROS_LOG_DIR``;
- the node processes a test starts (:meth:`RosGraph.start`), each in its own process
  group with stdout/stderr captured to files, killed by the kernel should the test
  process itself die;
- a probe node in the test process on its own rclpy Context in the same domain, which
  waits for readiness by discovery (:meth:`RosGraph.wait_for_node`,
  :meth:`RosGraph.wait_for_spinning`, :meth:`RosGraph.wait_for_publishers`) and talks to
  the nodes (subscriptions, publishers, parameter services), spun by an EventsExecutor
  through :meth:`RosGraph.spin_until`.

The process handling is :class:`Processes` (also under ``two_hosts.TwoHosts``, the same
processes on two hosts made of network namespaces).  :meth:`RosGraph.close` always ends
every process group (SIGINT, then SIGTERM, then SIGKILL: ``ros2 run``-style wrappers do not
pass SIGTERM on; a node still running after SIGINT is first asked for its threads' stacks,
:func:`print_stacks`) and returns the problems found: a node that died before it was told to
stop, did not stop cleanly on SIGINT (exit code 0, or 130 for interrupted work, see
:data:`CLEAN_EXIT_CODES`), or printed a Python traceback.  The ``ros_graph`` fixture
(conftest.py) fails the test on any of them.  A node that exits by its teardown's timeout
after SIGINT (exit code 1 with its stacks: the middleware did not finish destroying it,
docs/CONTRACT.md, Signals and exit codes) is a :class:`TeardownTimeout` warning, not a
problem.
"""

import ctypes
import fcntl
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time
import warnings

from haptic_settle.nodes.runtime import STACKS_SIGNAL, TEARDOWN_TIMEOUT_LINE
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.signals import SignalHandlerOptions

NODE_EXECUTABLES = ('joint_driver', 'virtual_wall', 'delay_injection', 'controller', 'experiment',
                    'analysis')
DOMAIN_IDS = range(100, 231)
DOMAIN_LOCK_DIR = Path('/tmp/haptic_settle_domains')
TRACEBACK = 'Traceback (most recent call last)'
# Exit codes of a clean stop on SIGINT: done, or interrupted (128 + SIGINT, as a shell reports
# Ctrl-C; the experiment node uses it for an experiment cut short with its bag intact).
CLEAN_EXIT_CODES = (0, 128 + signal.SIGINT)
PR_SET_PDEATHSIG = 1  # <sys/prctl.h>
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
"""The node name of an endpoint whose participant's node names are not known yet (rmw)."""
CALL_RESEND_S = 2.0
"""An unanswered idempotent service request is sent again after this (s)."""


class HarnessError(AssertionError):
    """A node process or the graph did not behave as the test expects."""


class TeardownTimeout(UserWarning):
    """A node stopped on SIGINT whose middleware did not finish destroying its nodes.

    The node ran its exit hooks and then exited by its teardown's timeout
    (``haptic_settle.nodes.runtime``, docs/CONTRACT.md, Signals and exit codes), with its
    threads' stacks: what the node does, not a problem of the test.
    """


class DomainLease:
    """An exclusive ROS_DOMAIN_ID for as long as the lease (or a child holding it) lives."""

    def __init__(self, ids=DOMAIN_IDS, lock_dir=DOMAIN_LOCK_DIR):
        """Lock the first free id of ``ids``, scanning from a random start."""
        lock_dir.mkdir(mode=0o777, parents=True, exist_ok=True)
        ids = list(ids)
        start = random.randrange(len(ids))
        for domain_id in ids[start:] + ids[:start]:
            fd = os.open(lock_dir / f'{domain_id}.lock', os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            self.domain_id = domain_id
            self.fd = fd
            return
        raise HarnessError(f'no free ROS_DOMAIN_ID in {ids[0]}..{ids[-1]} ({lock_dir})')

    def release(self):
        """Unlock the id (child processes that inherited the lock keep it until they end)."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def executable_path(name):
    """Return ``name`` itself if it is a path, else the console script next to sys.executable."""
    if os.sep in str(name):
        return str(name)
    return str(Path(sys.executable).parent / name)


def format_parameter(value):
    """Format a parameter value for ``--ros-args -p name:=value`` (YAML, type preserved)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_parameter(v) for v in value) + ']'
    if isinstance(value, str):
        return value if value else "''"
    return repr(value)


def _die_with_parent():
    """Ask the kernel to SIGKILL this (child) process when the test process dies.

    Runs in the child before exec; a test process killed hard must not leave a node
    running on the shared machine.
    """
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def live_group_members(pgid):
    """Return the pids of the non-zombie processes in process group ``pgid`` (Linux /proc)."""
    members = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(')') + 2:].split()
        if fields[0] != 'Z' and int(fields[2]) == pgid:
            members.append(int(entry.name))
    return members


def catches(pid, sig) -> bool:
    """Return whether the process ``pid`` has a handler for ``sig`` (``SigCgt``, proc(5))."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    caught = next(line for line in status.splitlines() if line.startswith('SigCgt:'))
    return bool(int(caught.split()[1], 16) >> (sig - 1) & 1)


def print_stacks(processes, wait=1.0):
    """Have every process of ``processes`` that can print its threads' stacks print them.

    A haptic_settle node prints them on stderr on ``STACKS_SIGNAL`` (SIGUSR1,
    ``haptic_settle.nodes.runtime``); another process, to which the signal would be fatal,
    is left alone.
    """
    asked = [p for p in processes if catches(p.pid, STACKS_SIGNAL)]
    for process in asked:
        os.kill(process.pid, STACKS_SIGNAL)
    if asked:
        time.sleep(wait)


def _known(endpoints, count):
    """Return ``endpoints`` if there are ``count`` or more and every one's node is known."""
    known = len(endpoints) >= count and all(e.node_name != UNKNOWN_NODE for e in endpoints)
    return endpoints if known else None


class NodeProcess:
    """One started process (the leader of its own process group) and its captured output."""

    def __init__(self, label, argv, popen, stdout_path, stderr_path, expect_exit):
        """Wrap a started :class:`subprocess.Popen`; see :meth:`RosGraph.start`."""
        self.label = label
        self.argv = argv
        self.popen = popen
        self.stdout_path = stdout_path
        self.stderr_path = stderr_path
        self.expect_exit = expect_exit
        self.stop_signal = None
        self.strays_signal = None
        self.teardown_warned = False

    @property
    def pid(self):
        """Process id of the leader, also the process group id."""
        return self.popen.pid

    @property
    def returncode(self):
        """Exit code of the leader, None while it runs (negative: killed by that signal)."""
        return self.popen.poll()

    def running(self):
        """Return True while the leader or any other process of its group is alive."""
        return self.popen.poll() is None or bool(live_group_members(self.pid))

    def stdout(self):
        """Return everything the process wrote to stdout so far."""
        return self.stdout_path.read_text(errors='replace')

    def stderr(self):
        """Return everything the process wrote to stderr so far (rclpy's console log)."""
        return self.stderr_path.read_text(errors='replace')

    def output(self):
        """Return stdout followed by stderr."""
        return self.stdout() + self.stderr()

    def wait(self, timeout):
        """Wait for a process started with ``expect_exit=True`` to end; return its exit code."""
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise HarnessError(
                f'{self.label} still runs after {timeout} s\n{self.tail()}') from None

    def tail(self, lines=30):
        """Return the last lines of stdout and stderr, for failure messages."""
        parts = []
        for name, text in (('stdout', self.stdout()), ('stderr', self.stderr())):
            kept = text.splitlines()[-lines:]
            parts.append(f'--- {self.label} {name} (last {len(kept)} lines) ---')
            parts.extend(kept)
        return '\n'.join(parts)

    def died(self):
        """Return True if the process ended by itself although it was not expected to."""
        return not self.expect_exit and self.stop_signal is None and self.popen.poll() is not None

    def teardown_timed_out(self):
        """Return True if the process, stopped on SIGINT, exited by its teardown's timeout."""
        return (self.stop_signal == signal.SIGINT and self.popen.poll() == 1
                and TEARDOWN_TIMEOUT_LINE in self.stderr().splitlines())

    def problems(self):
        """Describe what went wrong with this process (empty if nothing did)."""
        found = []
        code = self.popen.poll()
        clean = CLEAN_EXIT_CODES if self.stop_signal == signal.SIGINT else (0,)
        if self.teardown_timed_out():
            clean = (*clean, 1)
        if self.died():
            found.append(f'{self.label} died unexpectedly (exit code {code})')
        elif self.stop_signal not in (None, signal.SIGINT):
            found.append(f'{self.label} did not stop on SIGINT; ended by {self.stop_signal.name}')
        elif code is not None and code not in clean:
            found.append(f'{self.label} exited with code {code}')
        if self.strays_signal is not None:
            found.append(f'processes of the group of {self.label} outlived it; ended by '
                         f'{self.strays_signal.name}')
        if TRACEBACK in self.output():
            found.append(f'{self.label} printed a Python traceback')
        return found


def node_argv(executable, args=(), params=None, params_file=None, remap=None, ros_args=()):
    """Return the command line of a node process.

    ``executable *args --ros-args [-p k:=v] [--params-file f] [-r from:=to] *ros_args``,
    ``executable`` resolved by :func:`executable_path`.
    """
    argv = [executable_path(executable), *map(str, args), '--ros-args']
    for name, value in (params or {}).items():
        argv += ['-p', f'{name}:={format_parameter(value)}']
    if params_file is not None:
        argv += ['--params-file', str(params_file)]
    for source, target in (remap or {}).items():
        argv += ['-r', f'{source}:={target}']
    return argv + list(ros_args)


class Processes:
    """The processes of one test: each the leader of its own process group, output captured.

    :meth:`close` ends every group (SIGINT, then SIGTERM, then SIGKILL) and returns the
    problems found (:meth:`NodeProcess.problems`).  :class:`RosGraph` adds a domain and a
    probe node; ``two_hosts.TwoHosts`` starts the processes inside network namespaces.

    :param tmp_dir: directory for the captured output.
    :param env: the environment of every process (extra variables per process on top).
    :param sigint_timeout: seconds a process group gets to end after SIGINT.
    :param sigterm_timeout: seconds after SIGTERM before SIGKILL.
    :param pass_fds: file descriptors every process inherits (a domain lease).
    """

    def __init__(self, tmp_dir, env, sigint_timeout=10.0, sigterm_timeout=5.0, pass_fds=()):
        self.tmp_dir = Path(tmp_dir)
        self.env = env
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        self.processes = []
        self._pass_fds = tuple(pass_fds)

    def spawn(self, name, argv, env=None, cwd=None, expect_exit=False):
        """Start ``argv`` as a :class:`NodeProcess` labelled ``<n>_<name>``; return it."""
        label = f'{len(self.processes)}_{name}'
        stdout_path = self.tmp_dir / f'{label}.stdout'
        stderr_path = self.tmp_dir / f'{label}.stderr'
        with open(stdout_path, 'wb') as stdout, open(stderr_path, 'wb') as stderr:
            popen = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=stdout, stderr=stderr,
                env={**self.env, **(env or {})}, cwd=cwd or self.tmp_dir,
                start_new_session=True, pass_fds=self._pass_fds, preexec_fn=_die_with_parent)
        process = NodeProcess(label, argv, popen, stdout_path, stderr_path, expect_exit)
        self.processes.append(process)
        return process

    def stop(self, process, sigint_timeout=None):
        """End the process group of ``process`` (SIGINT, SIGTERM, SIGKILL); return exit code.

        A node that exited by its teardown's timeout (:class:`TeardownTimeout`, warned) is
        taken as stopped: 0.
        """
        self._stop_all([process], sigint_timeout)
        if self._warn_teardown(process):
            return 0
        return process.returncode

    @staticmethod
    def _warn_teardown(process):
        """Warn once if ``process`` exited by its teardown's timeout; return whether it did."""
        if not process.teardown_timed_out():
            return False
        if not process.teardown_warned:
            process.teardown_warned = True
            warnings.warn(TeardownTimeout(f'{process.label}: its teardown timed out (exit code '
                                          f'1)\n{process.tail(120)}'), stacklevel=3)
        return True

    def _stop_all(self, processes, sigint_timeout=None):
        steps = ((signal.SIGINT, sigint_timeout or self.sigint_timeout),
                 (signal.SIGTERM, self.sigterm_timeout), (signal.SIGKILL, 10.0))
        for sig, timeout in steps:
            running = [p for p in processes if p.running()]
            if not running:
                return
            for process in running:
                if process.popen.poll() is None:
                    process.stop_signal = sig
                elif sig != signal.SIGINT:
                    process.strays_signal = sig
                try:
                    os.killpg(process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout
            while any(p.running() for p in running) and time.monotonic() < deadline:
                time.sleep(0.05)
            if sig == signal.SIGINT:
                print_stacks([p for p in running if p.running()])

    def check_processes(self):
        """Raise :class:`HarnessError` if a started process died unexpectedly."""
        for process in self.processes:
            if process.died():
                raise HarnessError(f'{process.label} died unexpectedly '
                                   f'(exit code {process.returncode})\n{process.tail()}')

    def wait_until(self, predicate, timeout=10.0, what=None, poll=0.02):
        """Poll ``predicate()`` until it is truthy; return its value.

        Fails fast with :class:`HarnessError` if a started process dies, and on timeout.
        """
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            self.check_processes()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                tails = '\n'.join(p.tail(10) for p in self.processes)
                raise HarnessError(f'timed out after {timeout} s waiting for '
                                   f'{what or getattr(predicate, "__name__", predicate)}'
                                   f'\n{tails}')
            self._pause(min(poll, remaining))

    def _pause(self, seconds):
        """Wait between two polls of :meth:`wait_until` (a ROS graph spins meanwhile)."""
        time.sleep(seconds)

    def problems(self):
        """Stop every process group; return what went wrong with each (empty: nothing)."""
        self._stop_all(self.processes)
        problems = []
        for process in self.processes:
            self._warn_teardown(process)
            found = process.problems()
            if found:
                stuck = process.stop_signal not in (None, signal.SIGINT)  # its stacks: long
                problems.append('; '.join(found) + '\n' + process.tail(120 if stuck else 30))
        return problems


class RosGraph(Processes):
    """The node processes of one test, their domain, and a probe node to watch them.

    Use it through the ``ros_graph`` fixture, or directly, always ending with
    :meth:`close` (which stops everything and returns the problems it found).
    """

    def __init__(self, tmp_dir, sigint_timeout=10.0, sigterm_timeout=5.0):
        """Lease a domain id, make the environment, and create the probe node.

        :param tmp_dir: directory for logs, captured output and parameter files.
        :param sigint_timeout: seconds a process group gets to end after SIGINT.
        :param sigterm_timeout: seconds after SIGTERM before SIGKILL.
        """
        tmp_dir = Path(tmp_dir)
        self.log_dir = tmp_dir / 'ros_log'
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._lease = DomainLease()
        self.domain_id = self._lease.domain_id
        env = dict(os.environ)
        env.pop('ROS_LOCALHOST_ONLY', None)
        env.update(
            ROS_DOMAIN_ID=str(self.domain_id),
            ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
            ROS_LOG_DIR=str(self.log_dir),
            PYTHONUNBUFFERED='1',
            RCUTILS_COLORIZED_OUTPUT='0',
        )
        super().__init__(tmp_dir, env, sigint_timeout, sigterm_timeout,
                         pass_fds=(self._lease.fd,))
        self.context = Context()
        try:
            # rcl reads the discovery range and the log directory from the environment.
            saved = dict(os.environ)
            os.environ.clear()
            os.environ.update(self.env)
            try:
                rclpy.init(context=self.context, domain_id=self.domain_id,
                           signal_handler_options=SignalHandlerOptions.NO)
            finally:
                os.environ.clear()
                os.environ.update(saved)
        except BaseException:
            self._lease.release()
            raise
        self.probe = rclpy.create_node('harness_probe', context=self.context,
                                       start_parameter_services=False, enable_rosout=False)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.probe)
        self._closed = False

    # -- processes --------------------------------------------------------------------------

    def start(self, executable, *args, node=..., namespace='/', params=None, params_file=None,
              remap=None, ros_args=(), env=None, cwd=None, expect_exit=False, spinning=True,
              timeout=30.0):
        """Start a node process, by default waiting until its node is discovered and spins.

        The command is ``executable *args --ros-args [-p k:=v] [--params-file f]
        [-r from:=to] *ros_args``.

        :param executable: console script name (resolved next to sys.executable, e.g.
            ``'joint_driver'``) or a path.
        :param node: node name to wait for; default the executable's base name; None to
            not wait.
        :param namespace: namespace of that node.
        :param params: dict of parameter values (``-p``).
        :param params_file: path of a ``ros__parameters`` YAML file.
        :param remap: dict of remappings ``{from: to}``.
        :param ros_args: further arguments after ``--ros-args``.
        :param env: extra environment variables for this process.
        :param cwd: working directory (default: the graph's tmp directory).
        :param expect_exit: the process may end by itself (otherwise that is a failure).
        :param spinning: after discovery, also wait until the node answers on its parameter
            service, i.e. it is fully constructed and spinning (see :meth:`wait_for_spinning`).
        :param timeout: seconds to wait for each of discovery and the answer.
        :returns: the :class:`NodeProcess`.
        """
        argv = node_argv(executable, args, params, params_file, remap, ros_args)
        if node is ...:
            node = Path(str(executable)).name
        process = self.spawn(node or Path(str(executable)).name, argv, env, cwd, expect_exit)
        if node is not None:
            self.wait_for_node(node, namespace, timeout)
            if spinning:
                self.wait_for_spinning(node, namespace, timeout)
        return process

    # -- waiting ----------------------------------------------------------------------------

    def spin_until(self, predicate, timeout=10.0, what=None):
        """Spin the probe until ``predicate()`` is truthy; return its value.

        Fails fast with :class:`HarnessError` if a started node dies, and on timeout.
        """
        return self.wait_until(predicate, timeout, what, poll=0.05)

    def _pause(self, seconds):
        self.executor.spin_once(timeout_sec=seconds)

    def spin_for(self, seconds):
        """Spin the probe for ``seconds`` (to check that something does NOT happen)."""
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(0.05, remaining))
        self.check_processes()

    def wait_for_node(self, name, namespace='/', timeout=30.0):
        """Wait until node ``namespace/name`` is discovered."""
        self.spin_until(lambda: (name, namespace) in self.probe.get_node_names_and_namespaces(),
                        timeout, f'node {namespace.rstrip("/")}/{name}')

    def wait_for_spinning(self, name, namespace='/', timeout=30.0):
        """Wait until node ``namespace/name`` answers a ``list_parameters`` request.

        A node is discovered as soon as its constructor creates it; it answers only once
        the constructor has finished and an executor spins it.
        """
        node = f'{namespace.rstrip("/")}/{name}'
        self.call(ListParameters, f'{node}/list_parameters', ListParameters.Request(), timeout)

    def wait_for_publishers(self, topic, count=1, timeout=30.0):
        """Wait until ``topic`` has ``count`` publishers of known nodes; return their infos.

        An endpoint can be discovered before its node's name (``_NODE_NAME_UNKNOWN_``, the
        participant's ``ros_discovery_info`` not read yet): it is waited for too.
        """
        return self.spin_until(
            lambda: _known(self.probe.get_publishers_info_by_topic(topic), count), timeout,
            f'{count} publisher(s) on {topic}')

    def wait_for_subscribers(self, topic, count=1, timeout=30.0):
        """Wait until ``topic`` has ``count`` subscribers of known nodes; return their infos."""
        return self.spin_until(
            lambda: _known(self.probe.get_subscriptions_info_by_topic(topic), count), timeout,
            f'{count} subscriber(s) on {topic}')

    # -- talking ----------------------------------------------------------------------------

    def subscribe(self, topic, msg_type, qos=10):
        """Subscribe the probe to ``topic``; return the list the messages are appended to."""
        messages = []
        self.probe.create_subscription(msg_type, topic, messages.append, qos)
        return messages

    def publisher(self, topic, msg_type, qos=10):
        """Create a probe publisher on ``topic``."""
        return self.probe.create_publisher(msg_type, topic, qos)

    def call(self, srv_type, service, request, timeout=10.0, idempotent=True):
        """Call ``service`` once it is available; return the response.

        An ``idempotent`` request (the parameter services; a brake reset, whose repeat
        answers 'not braked') is sent again every
        ``CALL_RESEND_S`` until one is answered: Fast DDS drops the response to a client
        whose response reader the server has not matched yet ("failed to send response
        (timeout)"), which a loaded machine makes likely for a client just created.
        """
        client = self.probe.create_client(srv_type, service)
        try:
            self.spin_until(client.service_is_ready, timeout, f'service {service}')
            futures = [client.call_async(request)]
            sent = [time.monotonic()]

            def answered():
                done = next((f for f in futures if f.done()), None)
                if done is None and idempotent and time.monotonic() - sent[0] > CALL_RESEND_S:
                    futures.append(client.call_async(request))
                    sent[0] = time.monotonic()
                return done

            return self.spin_until(answered, timeout, f'response of {service}').result()
        finally:
            self.probe.destroy_client(client)

    def set_parameters(self, node, params, timeout=10.0):
        """Set parameters of ``node`` (``{name: value}``); return the SetParametersResult list.

        Each result says ``successful`` and, when refused, the ``reason``.
        """
        request = SetParameters.Request(
            parameters=[Parameter(n, value=v).to_parameter_msg() for n, v in params.items()])
        return self.call(SetParameters, f'{node}/set_parameters', request, timeout).results

    def get_parameters(self, node, names, timeout=10.0):
        """Return ``{name: value}`` of declared parameters of ``node`` (None if not set)."""
        names = list(names)
        response = self.call(GetParameters, f'{node}/get_parameters',
                             GetParameters.Request(names=names), timeout)
        if len(response.values) != len(names):
            raise HarnessError(f'{node} has not declared all of {names}')
        values = map(parameter_value_to_python, response.values)
        return dict(zip(names, values, strict=True))

    # -- teardown ---------------------------------------------------------------------------

    def close(self):
        """Stop every process group, destroy the probe, release the domain; return problems.

        Safe to call more than once: later calls return an empty list.
        """
        if self._closed:
            return []
        self._closed = True
        try:
            problems = self.problems()
        finally:
            self.executor.shutdown()
            self.probe.destroy_node()
            rclpy.try_shutdown(context=self.context)
            self._lease.release()
        return problems
