"""Start the haptic loop (joint_driver, delay_injection, virtual_wall) without ``launch``.

Command line::

    haptic-settle bringup --config config/mock.yaml [--layout processes|single|robot]
                          [--executor events|single] [--set NODE.PARAM=VALUE ...]
                          [--ros-args ...]

``processes`` starts each node as its own process; ``single`` runs all three on one
executor in this process (as composition would); ``robot`` is the shape of a robot:
``joint_driver`` in its own process and ``controller`` (delay injection and the wall on
one executor, :mod:`haptic_settle.nodes.controller`) in another.  Ctrl-C (or SIGTERM)
ends every node cleanly; a node that dies ends the bring-up with its exit code.

Python API (used by the experiment demo and tests)::

    from haptic_settle.cli.bringup import Loop, loop_commands, loop_parameters, write_params_file

    parameters = loop_parameters('config/mock.yaml',
                                 {'delay_injection': {'delay_ticks': 3}})
    # {'joint_driver': {...}, 'virtual_wall': {...}, 'delay_injection': {...}}
    with Loop(parameters, layout='processes', env={'ROS_DOMAIN_ID': '42'},
              log_dir='/tmp/loop') as loop:
        ...                      # talk to the nodes over ROS; loop.poll() -> {} while alive
    # leaving the block stops every process (SIGINT, then SIGTERM, then SIGKILL)

- :func:`loop_parameters` (config path, or None for the packaged ``mock.yaml``; nested
  overrides ``{node: {param: value}}``; the namespace, default ``/``) returns the
  parameters of the three loop nodes, matched as rcl matches them
  (:mod:`haptic_settle.nodes.params_file`); other sections of the file (``experiment``,
  ``analysis``) are ignored.  ``bringup --ros-args -r __ns:=/left`` reads the config for
  ``/left``.
- :func:`write_params_file` writes them as a ``ros__parameters`` YAML file, keyed
  ``/**/<node>`` (any namespace).
- :func:`loop_commands` returns ``[(node_name, argv), ...]``: the command lines of the
  loop processes for a parameters file, e.g. for ``ros_harness.RosGraph.start(argv[0],
  *argv[1:], node=node_name)``; ``single`` gives one process (node ``joint_driver``),
  ``robot`` two (``joint_driver``, ``controller``).
- :class:`Loop` starts those processes (each in its own process group, output to
  ``log_dir/<node>.log`` or inherited), ``stop()`` ends them and returns their exit
  codes, ``poll()`` returns the exit codes of those that already ended.
"""

import argparse
import ctypes
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from haptic_settle.nodes.params_file import parameters_for, read_sections
from haptic_settle.theory.plants import config_dirs
import yaml

LOOP_NODES = ('joint_driver', 'delay_injection', 'virtual_wall')
OPTIONAL_NODES = ('controller',)
"""Sections taken when the config or the overrides have them (the robot layout's process)."""
NODE_MODULES = {name: f'haptic_settle.nodes.{name}' for name in LOOP_NODES + OPTIONAL_NODES}
LAYOUTS = ('processes', 'single', 'robot')
PR_SET_PDEATHSIG = 1  # <sys/prctl.h>


def resolve_config(config) -> Path:
    """Return the path of a config file: as given, or by name in the package's config dir.

    ``None`` means ``mock.yaml``.  :raises FileNotFoundError: if there is no such file.
    """
    if config and Path(config).is_file():
        return Path(config)
    name = Path(config or 'mock.yaml').name
    if not name.endswith('.yaml'):
        name += '.yaml'
    for candidate in (folder / name for folder in config_dirs()):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'config file {config!r} not found')


def loop_parameters(config=None, overrides=None, namespace='/') -> dict:
    """Return ``{node: {param: value}}`` of the loop nodes from ``config`` plus ``overrides``.

    The file's sections are matched against each node's fully qualified name
    ``namespace/node`` by rcl's rules (:func:`~haptic_settle.nodes.params_file.node_key_matches`:
    ``/**/virtual_wall``, ``/**``, ``left/virtual_wall``, a bare ``virtual_wall`` only in
    the root namespace), so the parameters are those each node would get from
    ``--params-file config`` in that namespace.

    :raises ValueError: if the file is not a parameters file or an override names an
        unknown node.
    """
    found = read_sections(resolve_config(config))
    prefix = namespace.rstrip('/')
    parameters = {node: parameters_for(found, f'{prefix}/{node}') for node in LOOP_NODES}
    for node in OPTIONAL_NODES:
        values = parameters_for(found, f'{prefix}/{node}')
        if values:
            parameters[node] = values
    for node, values in (overrides or {}).items():
        if node not in LOOP_NODES + OPTIONAL_NODES:
            raise ValueError(f'unknown loop node {node!r} (one of '
                             f'{", ".join(LOOP_NODES + OPTIONAL_NODES)})')
        parameters.setdefault(node, {}).update(values)
    return parameters


def ros_namespace(ros_args) -> str:
    """Return the namespace a ``-r __ns:=/left`` among ``ros_args`` gives (default ``/``)."""
    namespace = '/'
    for arg in ros_args:
        if arg.startswith('__ns:='):
            namespace = arg[len('__ns:='):]
    return namespace if namespace.startswith('/') else '/' + namespace


def write_params_file(parameters: dict, path) -> Path:
    """Write ``{node: {param: value}}`` as a ROS 2 parameters file; return its path.

    The sections are ``/**/<node>``: they apply to the node in any namespace.
    """
    path = Path(path)
    document = {f'/**/{node}': {'ros__parameters': values}
                for node, values in parameters.items()}
    path.write_text(yaml.dump(document, Dumper=_NoAliasDumper, sort_keys=False))
    return path


class _NoAliasDumper(yaml.SafeDumper):
    """Writes a value used twice (e.g. one joint list) twice: rcl refuses YAML aliases."""

    def ignore_aliases(self, data):
        return True


def loop_commands(params_file, layout='processes', executor=None, ros_args=()) -> list:
    """Return ``[(node_name, argv)]`` of the processes of ``layout`` for ``params_file``.

    ``ros_args``: further ROS arguments for every node (e.g. ``['-r', '__ns:=/left']``).
    """
    if layout not in LAYOUTS:
        raise ValueError(f'layout must be one of {LAYOUTS}, got {layout!r}')
    options = ['--executor', executor] if executor else []
    ros_args = ['--ros-args', '--params-file', str(params_file), *ros_args]
    if layout == 'single':
        return [('joint_driver', [sys.executable, '-m', __name__, *options, *ros_args])]
    names = ('joint_driver', 'controller') if layout == 'robot' else LOOP_NODES
    return [(name, [sys.executable, '-m', NODE_MODULES[name], *options, *ros_args])
            for name in names]


def die_with_parent():
    """Have the kernel end this (child) process if the bring-up itself dies (Linux)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: Ctrl-C still ends every child through stop()


class Loop:
    """The loop node processes (see the module docstring); a context manager.

    :param parameters: ``{node: {param: value}}`` (see :func:`loop_parameters`).
    :param layout: one of :data:`LAYOUTS`.
    :param executor: ``'events'``, ``'single'`` or None (default executor).
    :param env: extra environment (e.g. ``ROS_DOMAIN_ID``) on top of ``os.environ``.
    :param log_dir: where ``<node>.log`` files go (also the parameters file); None: a
        temporary directory for the parameters file, output inherited.
    :param ros_args: further ROS arguments for every node (remappings, namespace).
    """

    def __init__(self, parameters, layout='processes', executor=None, env=None, log_dir=None,
                 ros_args=()):
        """Prepare the command lines (nothing starts before :meth:`start`)."""
        self._tmp = None
        if log_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix='haptic_loop_')
            directory = Path(self._tmp.name)
        else:
            directory = Path(log_dir)
            directory.mkdir(parents=True, exist_ok=True)
        self.log_dir = None if log_dir is None else directory
        self.params_file = write_params_file(parameters, directory / 'loop_params.yaml')
        self.commands = loop_commands(self.params_file, layout, executor, ros_args)
        self.env = {**os.environ, **(env or {})}
        self.processes = {}

    def start(self):
        """Start every process; return self."""
        for name, argv in self.commands:
            output = None
            if self.log_dir is not None:
                output = open(self.log_dir / f'{name}.log', 'wb')  # noqa: SIM115
            try:
                self.processes[name] = subprocess.Popen(
                    argv, env=self.env, stdin=subprocess.DEVNULL, stdout=output,
                    stderr=subprocess.STDOUT if output else None, start_new_session=True,
                    preexec_fn=die_with_parent)
            finally:
                if output is not None:
                    output.close()
        return self

    def poll(self) -> dict:
        """Return ``{node: exit_code}`` of the processes that have ended."""
        return {name: p.returncode for name, p in self.processes.items()
                if p.poll() is not None}

    def stop(self, sigint_timeout=10.0, sigterm_timeout=5.0) -> dict:
        """End every process (SIGINT, then SIGTERM, then SIGKILL); return their exit codes."""
        for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                             (signal.SIGKILL, 5.0)):
            running = [p for p in self.processes.values() if p.poll() is None]
            if not running:
                break
            for process in running:
                try:
                    os.killpg(process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout
            while any(p.poll() is None for p in running) and time.monotonic() < deadline:
                time.sleep(0.05)
        codes = {name: p.wait() for name, p in self.processes.items()}
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return codes

    def __enter__(self):
        """Start the loop."""
        return self.start()

    def __exit__(self, *exc_info):
        """Stop the loop."""
        self.stop()


def run_single(args=None) -> int:
    """Run the three loop nodes in this process on one executor; return the exit code.

    ``args``: a node command line (``[prog, '--executor', E, '--ros-args', ...]``).
    """
    from haptic_settle.nodes.controller import connect_wall
    from haptic_settle.nodes.delay_injection import DelayInjection
    from haptic_settle.nodes.joint_driver import JointDriver
    from haptic_settle.nodes.runtime import run_nodes
    from haptic_settle.nodes.virtual_wall import VirtualWall

    return run_nodes([JointDriver, DelayInjection, VirtualWall], args, prog='bringup',
                     connect=connect_wall)


def parse_overrides(settings) -> dict:
    """Turn ``['virtual_wall.stiffness=500.0', ...]`` into ``{node: {param: value}}``."""
    overrides = {}
    for setting in settings or ():
        target, sep, text = setting.partition('=')
        node, dot, param = target.partition('.')
        if not (sep and dot and node and param):
            raise ValueError(f'--set expects NODE.PARAM=VALUE, got {setting!r}')
        overrides.setdefault(node, {})[param] = yaml.safe_load(text)
    return overrides


def _bringup(args) -> int:
    ros_args = [a for a in args.ros_args if a not in ('--ros-args', '--')]
    parameters = loop_parameters(args.config, parse_overrides(args.set), ros_namespace(ros_args))
    with tempfile.TemporaryDirectory(prefix='haptic_bringup_') as directory:
        params_file = write_params_file(parameters, Path(directory) / 'loop_params.yaml')
        if args.layout == 'single':
            _, argv = loop_commands(params_file, 'single', args.executor, ros_args)[0]
            return run_single(['bringup', *argv[3:]])
        loop = Loop(parameters, args.layout, args.executor, log_dir=None, ros_args=ros_args)
        # SIGTERM ends the bring-up like Ctrl-C does; SIGINT does even where it was ignored
        # when this started (a background job of a script), as for the nodes (rclpy's).
        previous = {sig: signal.signal(sig, signal.default_int_handler)
                    for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            loop.start()
            print(f'bringup: {", ".join(loop.processes)} running; Ctrl-C to stop',
                  file=sys.stderr)
            while not (ended := loop.poll()):
                time.sleep(0.2)
            name, code = next(iter(ended.items()))
            print(f'bringup: {name} ended with exit code {code}; stopping the others',
                  file=sys.stderr)
            loop.stop()
            return code or 1
        except KeyboardInterrupt:
            codes = loop.stop()
            failed = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT)}
            if failed:
                print(f'bringup: unclean stop: {failed}', file=sys.stderr)
            return 1 if failed else 0
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def register(subparsers) -> None:
    """Add the ``bringup`` sub-command."""
    from haptic_settle.nodes.common import executor_names
    from haptic_settle.nodes.help import ParametersHelp

    parser = subparsers.add_parser('bringup', help='start the haptic loop nodes',
                                   description=__doc__.split('\n\n')[0], add_help=False)
    parser.add_argument('-h', '--help', action=ParametersHelp,
                        nodes=[f'{module}:{"".join(map(str.title, name.split("_")))}'
                               for name, module in NODE_MODULES.items()])
    parser.add_argument('--config', default=None,
                        help='parameters YAML (default: the packaged config/mock.yaml)')
    parser.add_argument('--layout', choices=LAYOUTS, default='processes',
                        help='one process per node, all in one process, or driver | controller')
    parser.add_argument('--executor', choices=executor_names(), default=None,
                        help='rclpy executor (default: events where available)')
    parser.add_argument('--set', action='append', metavar='NODE.PARAM=VALUE',
                        help='override a parameter (repeatable)')
    parser.add_argument('--ros-args', dest='ros_args', nargs=argparse.REMAINDER, default=[],
                        metavar='ARG', help='ROS arguments for every node, last on the '
                        'command line (e.g. --ros-args -r __ns:=/left)')
    parser.set_defaults(func=_bringup)


def main(args=None) -> int:
    """``python -m haptic_settle.cli.bringup [--executor E] --ros-args ...``: the single layout."""
    return run_single(args)


if __name__ == '__main__':
    sys.exit(main())
