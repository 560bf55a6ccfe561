"""``haptic-settle host-check``: whether this host can run the 1 kHz loop on time.

Measures the wake-up latency of a thread on the loop's core at the loop's priority, as
``cyclictest`` does (:mod:`haptic_settle.loop.host_latency`), and prints the share of trial
windows no stall touches: while the host behaves as measured, no loop can have more trials
clean at the first attempt.  Run it on the robot PC before the experiment, with the core
and the priority the loop will have.  Exit 0; with ``--require SHARE``, exit 1 if the bound
for a loop with the given round trip is below it.
"""

import sys

from haptic_settle.loop.host_latency import measure_wakeups, stall_free_share

from .demo import robot_cores

__all__ = ['register']

DEFAULT_WINDOW_TICKS = 200
"""A trial window of the demo's adaptive search at d = 5 (its trials audit 100 to 300 ticks)."""
DEFAULT_LOOP_LATENCY_MS = 0.5
"""Round trip of the Python loop on a 2-core machine (``bench/loop.py``: p50 0.36 ms, plus
the driver's own tick)."""


def _positive(text: str, name: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f'{name} must be a number, got {text!r}') from None
    if not value > 0:
        raise ValueError(f'{name} must be positive, got {text}')
    return value


def _check(args) -> int:
    duration = _positive(args.duration, '--duration')
    period = _positive(args.period_ms, '--period-ms') / 1e3
    latency = _positive(args.loop_latency_ms, '--loop-latency-ms') / 1e3
    if latency >= period:
        raise ValueError(f'--loop-latency-ms {args.loop_latency_ms} leaves no budget in a '
                         f'period of {args.period_ms} ms')
    try:
        window = int(args.window_ticks)
    except ValueError:
        raise ValueError(f'--window-ticks must be a whole number of ticks, got '
                         f'{args.window_ticks!r}') from None
    if window < 1:
        raise ValueError(f'--window-ticks must be at least 1, got {window}')
    if window > duration / period:
        raise ValueError(f'--window-ticks {window} is longer than the measurement '
                         f'({duration / period:.0f} ticks): measure longer')
    if args.require is not None and not 0 <= args.require <= 1:
        raise ValueError(f'--require must be a share 0..1, got {args.require:g}')
    core = robot_cores()[0][0] if args.core is None else args.core
    print(f'host-check: measuring {duration:g} s on core {core}...', flush=True)

    def progress(done_s: float, total_s: float) -> None:
        print(f'host-check: {done_s:.0f} of {total_s:.0f} s', flush=True)

    host = measure_wakeups(duration, period, core, args.priority, args.cpu_dma_latency,
                           progress)
    for line in host.summary(window, latency):
        print(f'host-check: {line}')
    bound = stall_free_share(host.lateness_s, window, period - latency)
    if args.require is not None and bound < args.require:
        print(f'host-check: below the required {100 * args.require:g} % of clean trial windows: '
              'this host cannot run the loop on time often enough (a real-time kernel, '
              'isolated cores or bare metal would)', file=sys.stderr)
        return 1
    return 0


def register(subparsers) -> None:
    """Add the ``host-check`` sub-command."""
    parser = subparsers.add_parser('host-check', help='can this host run the 1 kHz loop on time?',
                                   description=__doc__.split('\n\n')[1])
    parser.add_argument('--duration', default='30', metavar='S',
                        help='how long to measure, s (default 30)')
    parser.add_argument('--period-ms', default='1', metavar='T',
                        help="the loop's period, ms (default 1)")
    parser.add_argument('--core', type=int, default=None,
                        help="the loop's core (default: the last, where demo --layout robot "
                             'pins it)')
    parser.add_argument('--priority', type=int, default=40, metavar='P',
                        help='SCHED_FIFO priority, 0 = SCHED_OTHER (default 40: the realtime '
                             'settings the README gives for the demo)')
    parser.add_argument('--cpu-dma-latency', type=int, default=0, metavar='US',
                        help="hold this limit on the CPUs' idle wake-up latency while "
                             'measuring, us (default 0: idle CPUs poll, as cyclictest does and '
                             'as the README gives for the demo; -1: none)')
    parser.add_argument('--window-ticks', default=str(DEFAULT_WINDOW_TICKS), metavar='N',
                        help=f'trial window, ticks (default {DEFAULT_WINDOW_TICKS})')
    parser.add_argument('--loop-latency-ms', default=str(DEFAULT_LOOP_LATENCY_MS), metavar='R',
                        help="the loop's own round trip, ms (default "
                             f'{DEFAULT_LOOP_LATENCY_MS:g}; bench/loop.py measures it)')
    parser.add_argument('--require', type=float, default=None, metavar='SHARE',
                        help='exit 1 if the clean-window share for that loop is below SHARE '
                             '(e.g. 0.98)')
    parser.set_defaults(func=_check)
