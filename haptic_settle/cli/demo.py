"""``haptic-settle demo``: the whole job on the built-in mock, start to finish.

::

    haptic-settle demo [--out DIR] [--full | --adaptive] [--dampings B,B,..]
                       [--delays D,D,..] [--K-step K] [--domain-id N]
                       [--clock lockstep|realtime] [--layout single|processes|robot]

1. starts the mock loop (``config/mock.yaml``: the LWR joint 5 of Sect. VI, I = 0.19 kg
   m^2, T = 1 ms, intrinsic delay 2 ms) with the driver's ``--clock`` (default lockstep)
   in the bring-up ``--layout`` (default single: one process;
   :mod:`haptic_settle.cli.bringup`);
2. runs the experiment node in this process, one run after the other on the same loop,
   each recording to ``DIR/NAME/bag``, with a progress bar (a line every few seconds when
   the output is not a terminal);
3. stops the loop (a lockstep loop no experiment paces runs as fast as it can), analyzes
   each bag (:func:`haptic_settle.analysis.analyze_bag`) into ``DIR/NAME/analysis`` and
   prints a one-screen summary: each delay against the theory, and where the figures and
   reports are.

Default, the main job (:data:`MAIN_JOB`, about two minutes): ``protocol``, the Sect. VI.A
protocol (K steps of 400 Nm/rad refined by 20 %) for dampings 0..40 Nms/rad in steps of 5
at d = 2 (Figs. 8 and 9), then ``adaptive``, the theory-guided search
(:mod:`haptic_settle.experiment.adaptive`) at d = 2..8 (Fig. 10: the experimental
optima on the theory's line).  ``--full``: the paper's whole protocol, dampings 0..40 at
added delays 0..6; ``--adaptive``: the adaptive search alone;
``--dampings``, ``--delays`` and ``--K-step`` choose others.  ``make demo``
runs it.  The loop talks on ROS_DOMAIN_ID ``--domain-id`` (default: the environment's,
else 77), localhost only.

Real time (``--realtime-priority P``): the loop processes run under ``SCHED_FIFO`` at
``P`` (:mod:`haptic_settle.nodes.hygiene`; refused without privileges, one warning line).
In the ``robot`` layout the driver and the controller then also run on the last core and
the experiment (which records every state and command) on the others
(:func:`robot_cores`), so the recording never takes the loop's core (``bench/loop.py
--recorders`` measures what it costs the loop).  Without a real-time priority nothing is
pinned: on a shared machine a pinned loop under ``SCHED_OTHER`` waits for its one core
(measured: more late ticks, and lockstep command timeouts under load; bench/realtime.py).
``--cpu-dma-latency 0`` makes the loop processes keep idle CPUs polling instead of halting
(:class:`haptic_settle.loop.realtime.WakeupLatency`): on a virtual machine it cut the late
ticks about tenfold (bench/loop.py, README "Real time").
"""

import math
import os
from pathlib import Path
import shutil
import sys
import time
from typing import NamedTuple

from haptic_settle.cli.bringup import LAYOUTS, Loop, loop_parameters
from haptic_settle.records.choices import Clock, Mode

FULL = {'added_delays_ticks': list(range(7)), 'damping_list': [float(b) for b in range(41)]}
"""``--full``: the paper's protocol (Sect. VI.A), dampings 0..40 at added delays 0..6."""
ADAPTIVE = {'mode': Mode.ADAPTIVE.value, 'added_delays_ticks': list(range(7))}
"""``--adaptive``: the theory-guided search at added delays 0..6 (d = 2..8 on the mock)."""
CUSTOM = {'added_delays_ticks': [0, 2], 'damping_list': [15.0, 25.0, 35.0]}
"""What ``--dampings``, ``--delays`` and ``--K-step`` change (the others stay these)."""
MAIN_JOB = (('protocol', {'added_delays_ticks': [0], 'K_coarse_step': 400.0,
                          'damping_list': [float(b) for b in range(0, 41, 5)]}),
            ('adaptive', ADAPTIVE))
"""The main job: the protocol at d = 2 (Figs. 8 and 9; dampings 0..40 in steps of 5, K in
steps of 400 refined by 80), then the adaptive search at d = 2..8 (the experimental optima
on the theory's line, Fig. 10)."""
#: Parking gains of the mock (config/mock.yaml's experiment section): critically damped
#: (B = 2 sqrt(K I)), stable up to d = 10.  The default fastest-decay gains are deadbeat:
#: parking 0.1 rad or more away (setpoint -tau0/K at small K) saturates the wall's 100 Nm
#: and trips the mock's 10 rad/s velocity limit, again after every brake reset.
MOCK_PARKING = {'park_stiffness': 300.0, 'park_damping': 15.0}
DEFAULT_DOMAIN = 77
LOG_PROGRESS_S = 5.0
"""Progress goes to a log (not a terminal) as one line this often, s."""


def robot_cores(count: int | None = None) -> tuple[list, list]:
    """Return ``(loop_cores, experiment_cores)``: the last core, and the others (all on one)."""
    cores = sorted(os.sched_getaffinity(0)) if count is None else list(range(count))
    return cores[-1:], cores[:-1] or cores


def _is_terminal(stream) -> bool:
    """Whether ``stream`` is a terminal (a progress bar may redraw itself there)."""
    isatty = getattr(stream, 'isatty', None)
    return bool(isatty and isatty())


def progress_bar(done: int, total: int, elapsed_s: float, width: int = 30,
                 waiting: str = '') -> str:
    """Return a one-line text progress bar: trials done of the (estimated) total, times.

    ``waiting``: what the run has been waiting for since the last trial (if long), appended.
    """
    total = max(total, done, 1)
    filled = round(width * done / total)
    left = elapsed_s / done * (total - done) if done else math.nan
    left_text = '?' if math.isnan(left) else f'{left:.0f} s'
    return (f'[{"#" * filled}{"." * (width - filled)}] trial {done} of ~{total}, '
            f'{elapsed_s:.0f} s elapsed, ~{left_text} left' + (f'; {waiting}' if waiting else ''))


def progress_writer(stream, clock=time.monotonic):
    """Return ``show(done, total)``, which reports progress on ``stream``.

    On a terminal it redraws a progress bar in place; elsewhere (a log file, a pipe) it
    writes one whole line every :data:`LOG_PROGRESS_S` seconds, no carriage returns.
    """
    started, shown = clock(), [-math.inf]

    def show(done: int, total: int, waiting: str = '') -> None:
        elapsed = clock() - started
        if _is_terminal(stream):
            stream.write('\r' + progress_bar(done, total, elapsed, waiting=waiting) + '\033[K')
        elif elapsed - shown[0] >= LOG_PROGRESS_S:
            shown[0] = elapsed
            stream.write(progress_bar(done, total, elapsed, waiting=waiting) + '\n')
        stream.flush()
    return show


def run_experiment(overrides: dict, bag: Path, domain_id: int | None = None,
                   progress=None, environment=None, cores=()) -> dict:
    """Run the experiment node in this process until its schedule is done.

    Parameters
    ----------
    overrides : dict
        Experiment parameters (on top of the node's defaults); ``bag`` is set to ``bag``.
    bag : Path
        The bag directory to record.
    domain_id : int, optional
        ``ROS_DOMAIN_ID`` of the experiment (default: the environment's).
    progress : callable, optional
        ``progress(done, total, waiting)``, called a few times a second (``waiting``: what
        the run has waited for since the last trial, if long: ``Session.waiting``).
    environment : dict, optional
        ``ROS_AUTOMATIC_DISCOVERY_RANGE`` / ``ROS_LOG_DIR`` for rcl
        (:func:`haptic_settle.nodes.runtime.rcl_environment`).
    cores : sequence of int
        Pin this process (the experiment and its recording) to these cores (empty: off).

    Returns
    -------
    dict
        The verdict counts, ``exit_code`` (``Session.exit_code``), ``stopped`` (why the run
        stopped early) and ``unjudged`` (the trials that had no clean attempt).

    Raises
    ------
    KeyboardInterrupt
        On SIGINT or SIGTERM (the bag is closed with every finished trial).
    """
    from haptic_settle.loop.realtime import set_cpu_affinity
    from haptic_settle.nodes.experiment import Experiment
    from haptic_settle.nodes.runtime import Runtime
    from rclpy.logging import LoggingSeverity, set_logger_level
    from rclpy.parameter import Parameter

    parameters = {**overrides, 'bag': str(bag)}

    def experiment():
        return Experiment(parameter_overrides=[Parameter(name, value=value)
                                               for name, value in parameters.items()])

    def show():
        schedule = node.runner.schedule
        progress(schedule.done, schedule.estimated_total(), node.session.waiting())

    with Runtime(['haptic-settle-demo'], domain_id=domain_id,
                 environment=environment) as runtime:
        node = runtime.add(experiment, on_exit=lambda node: node.close())
        set_logger_level(node.get_logger().name, LoggingSeverity.WARN)
        ok, message = set_cpu_affinity(cores)  # after init: the DDS threads exist
        if cores and not ok:
            node.get_logger().warning(message)
        if runtime.spin(node.finished, tick=show if progress else None):
            raise KeyboardInterrupt
        counts = dict(node.runner.counts)
        counts['exit_code'], counts['stopped'] = node.session.exit_code, node.runner.stopped
        counts['unjudged'] = list(node.runner.unjudged)
        return counts


def experiment_runs(full: bool = False, adaptive: bool = False, **overrides) -> dict:
    """Return the demo's experiment runs, ``{name: experiment parameters}``, in order.

    Nothing chosen: the main job (:data:`MAIN_JOB`); ``full``: the paper's protocol;
    ``adaptive``: the adaptive search (``overrides`` on top); ``overrides`` alone: the
    protocol of :data:`CUSTOM` with them.
    """
    if full and adaptive:
        raise ValueError('choose --full or --adaptive, not both')
    if full:
        return {'protocol': {**FULL, **overrides}}
    if adaptive:
        return {'adaptive': {**ADAPTIVE, **overrides}}
    if overrides:
        return {'protocol': {**CUSTOM, **overrides}}
    return dict(MAIN_JOB)


def demo(out: Path, runs: dict | None = None, domain_id: int | None = None,
         stream=sys.stderr, config: str = 'mock.yaml', clock: str = Clock.LOCKSTEP,
         layout: str = 'single', pin: bool = True, realtime_priority: int = 0,
         cpu_dma_latency: int = -1) -> dict:
    """Run the loop, each experiment of ``runs`` and its analysis; return their results.

    Parameters
    ----------
    out : Path
        Output directory: ``out/NAME/bag`` and ``out/NAME/analysis`` for each run, the
        loop's logs in ``out/loop_log``.
    runs : dict, optional
        ``{name: experiment parameters}`` run one after the other on the same loop
        (default the main job, :func:`experiment_runs`).
    domain_id : int, optional
        ``ROS_DOMAIN_ID`` (default: the environment's, else 77).
    stream : file
        Where the progress and the summary go.
    config : str
        The loop's parameters file (default the built-in ``mock.yaml``; e.g.
        ``config/lwr_joint5_flexible.yaml`` for the flexible joint).
    clock, layout : str
        The driver's clock; the bring-up's layout (:data:`LAYOUTS`).
    pin : bool
        In the robot layout with a ``realtime_priority``, the loop and the experiment on
        separate cores (:func:`robot_cores`).
    realtime_priority : int
        ``SCHED_FIFO`` priority of the loop processes (0: off).
    cpu_dma_latency : int
        The loop processes' limit on the CPUs' idle wake-up latency, us (0: idle CPUs
        poll; -1: off; :class:`haptic_settle.loop.realtime.WakeupLatency`).

    Returns
    -------
    dict
        ``{name: results}`` (each ``results.json``, with the run's ``exit_code``).
    """
    runs = experiment_runs() if runs is None else runs
    out = Path(out)
    if domain_id is None:
        domain_id = int(os.environ.get('ROS_DOMAIN_ID', DEFAULT_DOMAIN))
    environment = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                   'ROS_LOG_DIR': str(out / 'ros_log')}
    if clock not in Clock.values() or layout not in LAYOUTS:
        raise ValueError(f'clock must be one of {Clock.values()} and layout one of {LAYOUTS}')
    loop, experiment_cores = _loop_overrides(clock, layout, pin, realtime_priority,
                                             cpu_dma_latency)
    for name in runs:
        if (out / name).exists():
            print(f'demo: replacing the previous {out / name}', file=stream)
            shutil.rmtree(out / name)
    out.mkdir(parents=True, exist_ok=True)
    print(f'demo: mock LWR joint 5 ({clock}, layout {layout}); '
          + '; '.join(f'{name}: {_what(parameters)}' for name, parameters in runs.items()),
          file=stream)
    started = time.monotonic()
    all_results = {}
    nodes = loop_parameters(config, loop)
    # The joint the wall renders on, for the experiment too (several joints in the states).
    joint = {'joint_name': nodes['virtual_wall']['joint_name']} \
        if nodes['virtual_wall'].get('joint_name') else {}
    recorded = {}
    with Loop(nodes, layout=layout,
              env={**environment, 'ROS_DOMAIN_ID': str(domain_id)},
              log_dir=out / 'loop_log') as running:
        for number, (name, parameters) in enumerate(runs.items(), 1):
            print(f'demo: run {number} of {len(runs)}, {name}, recording to {out / name / "bag"}',
                  file=stream)
            recorded[name] = _one_run(name, {**MOCK_PARKING, **joint, **parameters},
                                      out / name, domain_id, stream, environment,
                                      experiment_cores, running)
    # The loop stopped first: unpaced, a lockstep loop runs as fast as it can
    # (docs/CONTRACT.md, Clocks) and would take a core from the analysis.
    for name, run in recorded.items():
        all_results[name] = _analysis(name, out / name, run, stream,
                                      identify_plant=config != 'mock.yaml')
    _summary(all_results, out, time.monotonic() - started, stream)
    return all_results


def _what(parameters: dict) -> str:
    """Say in a few words what an experiment run does."""
    delays = parameters['added_delays_ticks']
    if parameters.get('mode') == Mode.ADAPTIVE:
        return f'adaptive search at added delays {delays}'
    if parameters.get('mode') == Mode.GRID:
        return (f"grid, K {_join(parameters['grid_K_list'])} Nm/rad x B "
                f"{_join(parameters['grid_B_list'])} Nms/rad at added delays {delays}")
    dampings = parameters['damping_list']
    return (f'protocol, dampings {dampings[0]:g}..{dampings[-1]:g} Nms/rad '
            f'({len(dampings)}) at added delays {delays}')


class Recorded(NamedTuple):
    """One experiment run of the demo, before its analysis."""

    exit_code: int
    """The experiment's exit code (0: it ran cleanly)."""
    why: str
    """Why it did not run cleanly (the experiment's reason)."""
    trials: int
    """Trials recorded (0: nothing to analyze unless the run was clean)."""


def _one_run(name: str, parameters: dict, out: Path, domain_id: int, stream, environment,
             cores, running: Loop) -> Recorded:
    """Run one experiment into ``out/bag``; say how it went."""
    started = time.monotonic()
    counts = run_experiment(parameters, out / 'bag', domain_id, progress_writer(stream),
                            environment, cores)
    ended = running.poll()
    exit_code, stopped = counts.pop('exit_code'), counts.pop('stopped')
    unjudged = counts.pop('unjudged')
    if _is_terminal(stream):
        stream.write('\n')
    if ended:
        raise OSError(f'the loop ended early (exit codes {ended}); see '
                      f'{out.parent / "loop_log"}')
    trials = sum(counts.values())
    print(f'demo: {name}: {trials} trials ('
          + ', '.join(f'{n} {v}' for v, n in counts.items() if n)
          + f') in {time.monotonic() - started:.0f} s'
          + ('' if trials or not exit_code else '; nothing to analyze'), file=stream)
    why = stopped or (f'trials {unjudged} had no clean attempt (left out)' if unjudged
                      else 'some trials ended in a safety stop')
    return Recorded(exit_code, why, trials)


def _analysis(name: str, out: Path, run: Recorded, stream, identify_plant: bool) -> dict:
    """Analyze the bag of ``run`` in ``out/bag`` into ``out/analysis``; return its results.

    ``identify_plant``: fit the plant models too (another ``config`` than the rigid mock's).
    """
    from haptic_settle.analysis import analyze_bag

    # A run stopped before its first trial ended leaves a bag without trials: its exit code
    # and reason are the outcome, not an analysis error.
    results = {}
    if run.trials or not run.exit_code:
        print(f'demo: {name}: analyzing', file=stream)
        results = analyze_bag(out / 'bag', out / 'analysis', identify_plant=identify_plant)
    if run.exit_code:
        print(f'demo: {name}: the experiment did not run cleanly (exit code '
              f'{run.exit_code}): {run.why}', file=stream)
    results['exit_code'] = run.exit_code
    return results


def exit_code(all_results: dict) -> int:
    """Return the demo's exit code: the first run's that is not 0 (0: all ran cleanly)."""
    return next((r['exit_code'] for r in all_results.values() if r['exit_code']), 0)


def _loop_overrides(clock: str, layout: str, pin: bool, realtime_priority: int,
                    cpu_dma_latency: int = -1) -> tuple[dict, list[int]]:
    """Return the loop's parameter overrides and the experiment's cores (see :func:`demo`)."""
    hygiene = {'realtime_priority': realtime_priority, 'cpu_dma_latency': cpu_dma_latency}
    experiment_cores = []
    if layout == 'robot' and pin and realtime_priority > 0:
        hygiene['cpu_affinity'], experiment_cores = robot_cores()
    loop = {'joint_driver': {'clock': clock, **hygiene}}
    if layout == 'robot':
        loop['controller'] = hygiene
    return loop, experiment_cores


def _summary(all_results: dict, out: Path, elapsed_s: float, stream) -> None:
    """Print the one-screen summary: each delay of each run against its models, the files.

    Each delay's line gives the selected model first (the identified one when the
    identification ran, else the estimated rigid one: docs/models.md), then the estimated
    rigid model beside it where that is not the selected one; each named
    ``<source> <model>``.
    """
    from haptic_settle.analysis.models import model_label

    lines = [f'demo: done in {elapsed_s:.0f} s; experiment against theory (C* in samples; '
             'the selected model first):']
    for name, results in all_results.items():
        for delay in results.get('delays', []):
            models = '; '.join(_model_cell(model_label(m), m)
                               for m in delay.get('models', [])) or 'no model'
            lines.append(
                f'  {name}, d = {delay["total_delay_ticks"]}: {delay["trials"]} trials, '
                f'{delay["stable_trials"]} stable; {models}; measured best C* = '
                f'{_number(delay["Cstar_opt"])} at K = {_number(delay["K_opt"])}, B = '
                f'{_number(delay["B_opt"])}')
        found = results.get('identification')
        if found:
            lines.append(_identified_line(name, found))
        reports = results.get('adaptive', [])
        if reports:
            lines.append(f'  {name} (Fig. 10): d, measured C*_opt / predicted C*_opt (the '
                         "search's model, trials): "
                         + '; '.join(_adaptive_cell(report, model_label) for report in reports))
    for name, results in all_results.items():
        analysis = out / name / 'analysis'
        figures = ', '.join(Path(path).name for _, path in
                            sorted(results.get('figures', {}).items()))
        lines.append(f'  {name}: {analysis / "report.md"}, results.json, {figures}'
                     if 'delays' in results else
                     f'  {name}: not analyzed (no trial recorded; exit code '
                     f'{results["exit_code"]})')
    print('\n'.join(lines), file=stream)


def _model_cell(label: str, model: dict) -> str:
    """Say how one model compares with a delay's trials (``delays[].models[]``)."""
    return (f'{label} model: {model["verdicts_matching"]} of {model["judged_trials"]} '
            f'verdicts, {model["matching_trials"]} of {model["stable_trials"]} C*, best '
            f'{_number(model["grid_Cstar_opt"])} over these gains, '
            f'{_number(model["Cstar_opt"])} over all')


def _identified_line(name: str, found: dict) -> str:
    """Say how well the identified plant predicts the run, and its theory per delay."""
    predicted = found['predictions']
    theory = '; '.join(
        f'd = {t["total_delay_ticks"]}: {t["error"]}' if 'error' in t else
        f'd = {t["total_delay_ticks"]}: C*_opt {_number(t["Cstar_opt"])} at K = '
        f'{_number(round(t["K_opt"]))}, B = {_number(round(t["B_opt"], 1))} (K_max '
        f'{_number(round(t["K_max"]))}, B_max {_number(round(t["B_max"], 1))})'
        for t in predicted['theory'])
    return (f'  {name}, identified {found["chosen"]} model (selected: lowest BIC): predicts '
            f'{predicted["verdicts_matching"]} of {len(predicted["trials"])} verdicts and the C* '
            f'of {predicted["Cstar_exact"]} of {predicted["settled_trials"]} settled trials; '
            f'{theory}')


def _adaptive_cell(report: dict, model_label) -> str:
    """Format one adaptive report as ``d: measured / predicted (model, trials)``."""
    predicted, measured = report.get('predicted') or {}, report.get('measured') or {}
    model = model_label(predicted) if predicted else 'no model'
    return (f'{predicted.get("total_delay_ticks")}: {_number(measured.get("Cstar"))} / '
            f'{_number(predicted.get("Cstar"))} ({model}, {report["trials"]})')


def _join(values) -> str:
    return ', '.join(f'{value:g}' for value in values)


def _number(value) -> str:
    """Format a figure of the summary: ``-`` for none, else without trailing zeros."""
    return '-' if value is None else f'{value:g}'


def _numbers(text: str, kind=float) -> list:
    try:
        return [kind(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise ValueError(f'expected comma-separated numbers, got {text!r}') from None


def _run(args) -> int:
    overrides = {}
    if args.dampings:
        overrides['damping_list'] = _numbers(args.dampings)
    if args.delays:
        overrides['added_delays_ticks'] = _numbers(args.delays, int)
    if args.K_step:
        overrides['K_coarse_step'] = float(args.K_step)
    runs = experiment_runs(args.full, args.adaptive, **overrides)
    return exit_code(demo(Path(args.out), runs, args.domain_id, config=args.config,
                          clock=args.clock, layout=args.layout, pin=not args.no_pin,
                          realtime_priority=args.realtime_priority,
                          cpu_dma_latency=args.cpu_dma_latency))


def register(subparsers) -> None:
    """Add the ``demo`` sub-command."""
    parser = subparsers.add_parser('demo', help='run the experiment on the mock and analyze it',
                                   description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default='demo_out', help='output directory (default demo_out)')
    parser.add_argument('--full', action='store_true',
                        help="the paper's whole protocol (dampings 0..40, added delays 0..6)")
    parser.add_argument('--adaptive', action='store_true',
                        help='the theory-guided adaptive search at added delays 0..6')
    parser.add_argument('--dampings', help='dampings B, Nms/rad, e.g. 15,25,35')
    parser.add_argument('--delays', help='added delays, ticks, e.g. 0,2')
    parser.add_argument('--K-step', type=float, help='coarse stiffness step, Nm/rad (200)')
    parser.add_argument('--config', default='mock.yaml',
                        help='loop parameters file (default the built-in mock.yaml)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help=f'ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else {DEFAULT_DOMAIN})')
    parser.add_argument('--clock', choices=Clock.values(), default=Clock.LOCKSTEP.value,
                        help="the mock driver's clock (default lockstep: reproducible)")
    parser.add_argument('--layout', choices=LAYOUTS, default='single',
                        help='bring-up layout of the loop (default single: one process)')
    parser.add_argument('--realtime-priority', type=int, default=0, metavar='P',
                        help='SCHED_FIFO priority 1..99 of the loop processes (default 0: off)')
    parser.add_argument('--cpu-dma-latency', type=int, default=-1, metavar='US',
                        help="the loop processes' limit on the CPUs' idle wake-up latency, us "
                             '(0: idle CPUs poll, needs root; default -1: off)')
    parser.add_argument('--no-pin', action='store_true',
                        help='robot layout with a priority: keep the loop and the experiment '
                        'on every core')
    parser.set_defaults(func=_run)
