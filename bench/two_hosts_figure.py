"""Figure: a link outage during a step, seen on the robot PC and in the workstation's bag.

One run of the two-host fault test ``test_a_short_link_outage_repeats_what_it_spoiled``
(test/test_two_hosts.py: the lockstep mock in the robot layout on the robot PC, the
experiment recording on the workstation, the grid of three trials): when the robot has the
second trial's step, the link goes down for ``--cut`` s.  Plotted over time (s from the
cut), from the robot's watcher (test/robot_monitor.py, a line every 5 ms) and from the
bag:

- the joint position the robot ran, and the states the workstation's recorder has in its
  bag (each placed at the time the robot ran it);
- the excitation the robot got from the workstation, and when the wall zeroed it as stale;
- the robot's tick (the lockstep loop waits for its recorder, then runs on without it);
- the link-down interval shaded; each attempt's response window, green if judged, red if
  run again, and when its record reached the robot.

Printed: the attempts, the ticks the robot ran during the cut, when the wall zeroed the
stale step, and the states and commands missing in the bag.  The run must end as the
test's does (exit 0): else the script exits 1 and says why.

Usage::

    python bench/two_hosts_figure.py [--cut 3] [--out docs/two_computers.png] [--keep DIR]
    python bench/two_hosts_figure.py --replot DIR     # plot a kept run again
"""

import argparse
import json
from pathlib import Path
import shutil
import sys
import tempfile
import time
from types import SimpleNamespace

from haptic_settle.bag.writer import read_trials
from matplotlib.figure import Figure
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from ros_harness import HarnessError  # noqa: E402
from test_two_hosts import (  # noqa: E402
    Cut,
    experiment_code,
    lockstep_loop,
    LOG_TIME,
    read_streams,
    Run,
    wait_for_cut,
    ZEROED,
)
from two_hosts import TwoHosts  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / 'docs'
MONITOR_EVERY_S = 0.005
#: Seconds of the run shown before the first step and after the last record.
MARGIN_S = 0.3
WATCHER, CUT = 'watcher.jsonl', 'cut.json'


def run_outage(out, seconds):
    """Run the grid across the link, cut for ``seconds`` during the second step.

    Keep the watcher's lines and the cut's times in ``out`` (:func:`load_run`); raise
    ``RuntimeError`` if the run did not end cleanly.
    """
    hosts = TwoHosts(out)
    try:
        bag = out / 'bag'
        print('two_hosts_figure: hosts up, starting the loop and the experiment', flush=True)
        run = Run(hosts, out, lockstep_loop(), bag, analysis=False,
                  monitor_every=MONITOR_EVERY_S)
        wait_for_cut(run, 'step')
        print(f'two_hosts_figure: the second step reached the robot: link down {seconds:g} s',
              flush=True)
        cut = Cut(hosts, seconds)
        print('two_hosts_figure: link up again, waiting for the experiment to end', flush=True)
        code = experiment_code(hosts, run)
        time.sleep(0.5)                                 # the watcher's last lines
        lines = run.monitor.lines()
        tail = run.experiment.tail()
    finally:
        problems = hosts.close()
    if code != 0 or problems:
        raise RuntimeError(f'the run did not end cleanly (exit {code}; {problems}): {tail}')
    (out / WATCHER).write_text(''.join(json.dumps(line) + '\n' for line in lines))
    (out / CUT).write_text(json.dumps({'down': cut.down, 'up': cut.up,
                                       'down_wall': cut.down_wall}))


def load_run(out):
    """Return ``(watcher lines, cut, bag)`` of a run kept in ``out`` (:func:`run_outage`)."""
    lines = [json.loads(line) for line in (out / WATCHER).read_text().splitlines()]
    return lines, SimpleNamespace(**json.loads((out / CUT).read_text())), out / 'bag'


def stamp_clock(lines):
    """Return ``f(stamps_ns) -> monotonic s``: when the watcher first saw each state."""
    joint = [(j['stamp'], j['t']) for j in lines if j['kind'] == 'joint']
    stamps, first = np.unique(np.array([s for s, _ in joint]), return_index=True)
    times = np.array([t for _, t in joint])[first]
    return lambda ns: np.interp(ns, stamps, times)


def zeroed_times(out, cut):
    """Return the times (s from the cut) the wall zeroed a stale excitation (its log)."""
    log = next(out.glob('*_robot_controller.stderr')).read_text(errors='replace')
    return [float(at) - cut.down_wall for at, line in LOG_TIME.findall(log) if ZEROED in line]


def figure_outage(lines, cut, bag, zeroed=()):
    """Return the figure (module docstring) of one outage run; ``zeroed``: s from the cut."""
    at = stamp_clock(lines)
    records = [r for r in lines if r['kind'] == 'trial']
    excitation = [(r['t'] - cut.down, r['value']) for r in lines if r['kind'] == 'excitation']
    begin = min(t for t, value in excitation if value) - MARGIN_S
    end = max(r['t'] for r in records) - cut.down + MARGIN_S
    length = cut.up - cut.down
    joint = [j for j in lines
             if j['kind'] == 'joint' and begin <= j['t'] - cut.down <= end]
    t = np.array([j['t'] for j in joint]) - cut.down
    states = np.array(sorted(read_streams(bag).positions.items()))
    states = states[(states[:, 0] >= joint[0]['stamp']) & (states[:, 0] <= joint[-1]['stamp'])]
    attempts = read_trials(bag)[1]

    fig = Figure(figsize=(9.0, 7.4), layout='constrained')
    position, step, ticks = fig.subplots(3, 1, sharex=True,
                                         gridspec_kw={'height_ratios': [3.2, 1.3, 1.5]})
    position.plot(t, 1e3 * np.array([j['position'] for j in joint]), color='tab:blue',
                  lw=3, alpha=0.4, label='robot PC: joint position (its watcher)')
    position.plot(at(states[:, 0]) - cut.down, 1e3 * states[:, 1], '.', color='tab:orange',
                  ms=1.2, label='workstation: joint_states in the bag\n(placed at the time '
                  'the robot ran them)')
    times, values = zip(*[(begin, 0.0), *excitation, (end, excitation[-1][1])], strict=True)
    step.step(times, values, where='post', color='tab:purple',
              label='excitation the robot got from the workstation')
    for when in zeroed:
        step.axvline(when, color='k', lw=1.2)
        step.annotate('wall: stale step zeroed', (when, 7.5), xytext=(4, 0),
                      textcoords='offset points', fontsize=8, va='center')
    ticks.plot(t, 1e-3 * np.array([j['stamp'] for j in joint]) / 1e6, color='tab:blue')
    ticks.text(0.05, 0.92, 'the lockstep loop waits for its recorder 2 s,\nthen runs on '
               'without it', transform=ticks.get_xaxis_transform(), va='top', fontsize=8)

    for ax in (position, step, ticks):
        ax.axvspan(0.0, length, color='0.8', zorder=0)
        ax.grid(alpha=0.3)
    position.text(0.5 * length, 0.03, f'link down {length:.1f} s',
                  transform=position.get_xaxis_transform(), ha='center', fontsize=9,
                  fontweight='bold')
    for record in attempts:
        if record['start_ns'] is not None:
            left, right = at([record['start_ns'], record['end_ns']]) - cut.down
            position.axvspan(left, right, color='tab:red' if record['repeated'] else
                             'tab:green', alpha=0.15, zorder=0)
    top = position.get_xaxis_transform()
    for record in records:
        color = 'tab:red' if record['repeated'] else 'tab:green'
        for ax in (position, step, ticks):
            ax.axvline(record['t'] - cut.down, color=color, ls=':', lw=1.2)
        position.text(record['t'] - cut.down, 0.97,
                      f"trial {record['trial']}: {record['verdict']}"
                      f"{', run again' if record['repeated'] else ''}",
                      transform=top, rotation=90, ha='right', va='top', fontsize=8,
                      color=color)

    position.set_ylabel('joint position (mrad)')
    step.set_ylabel('excitation (Nm)')
    step.set_ylim(-2.0, 19.0)
    ticks.set_ylabel("robot's tick\n(thousands)")
    ticks.set_xlabel('time from the link going down (s)')
    ticks.set_xlim(begin, end)
    position.legend(loc='lower right', fontsize=8)
    step.legend(loc='upper right', fontsize=8)
    position.set_title(f'The link down {length:.0f} s during a step (lockstep mock, robot '
                       'layout, two hosts)\nshaded: attempt windows (green judged, red run '
                       'again); dotted: each trial record reaching the robot', fontsize=10)
    return fig


def summary(lines, cut, bag, zeroed):
    """Return printable lines: the attempts, what the robot did and the bag lost in the cut."""
    joint = [j['stamp'] for j in lines if j['kind'] == 'joint' and cut.down <= j['t'] <= cut.up]
    streams = read_streams(bag)
    found = [f"attempt: trial {r['trial']} attempt {r['attempt']}: {r['verdict']}"
             f"{' (run again)' if r['repeated'] else ''}" for r in read_trials(bag)[1]]
    found.append(f'the robot ran {(joint[-1] - joint[0]) // 1_000_000} ticks during the '
                 f'{cut.up - cut.down:.2f} s cut' if joint else 'no watcher line in the cut')
    found.append('the wall zeroed the stale step '
                 f'{", ".join(f"{z:.2f}" for z in zeroed) or "never"} s after the cut')
    for name, stamps in (('states', streams.positions), ('commands', streams.commands)):
        gaps = np.diff(np.array(sorted(stamps))) // 1_000_000 - 1
        found.append(f'{name} in the bag: {len(stamps)}, missing {int(gaps[gaps > 0].sum())} '
                     f'in {int((gaps > 0).sum())} gaps')
    return found


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--cut', type=float, default=3.0, help='link down, s')
    parser.add_argument('--out', type=Path, default=DOCS / 'two_computers.png')
    parser.add_argument('--keep', type=Path, default=None,
                        help='keep the run (bag, logs, watcher lines) here (default: removed)')
    parser.add_argument('--replot', type=Path, default=None,
                        help='plot the run kept in this directory (--keep) instead of running')
    args = parser.parse_args(argv)
    work = args.replot or args.keep or Path(tempfile.mkdtemp(prefix='two_hosts_figure_'))
    work.mkdir(parents=True, exist_ok=True)
    try:
        if args.replot is None:
            run_outage(work, args.cut)
        lines, cut, bag = load_run(work)
        zeroed = zeroed_times(work, cut)
        for line in summary(lines, cut, bag, zeroed):
            print(line)
        figure_outage(lines, cut, bag, zeroed).savefig(args.out, dpi=110)
    except (RuntimeError, HarnessError, OSError) as error:
        print(f'two_hosts_figure: {error}', file=sys.stderr)
        return 1
    finally:
        if args.keep is None and args.replot is None:
            shutil.rmtree(work, ignore_errors=True)
    print(f'two_hosts_figure: wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
