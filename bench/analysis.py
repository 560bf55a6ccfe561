"""Benchmark: the offline analysis against rosbags' bare read-and-deserialize of the same bag.

Bag: the full d = 2 protocol of Sect. VI.A on the LWR mock (I = 0.19 kg m^2, intrinsic
delay 2 ticks, T = 1 ms; B = 0, 1, ..., 40 Nms/rad, K raised in steps of 200 Nm/rad
until unstable, then refined in steps of 40), either given as BAG or written once by
test/synthetic_bags.py into the cache directory.  A second bag with the
first quarter of the damping list tells whether memory grows with the bag's length.

Each run is a fresh Python process (same interpreter, same imports), measured for wall
time and peak resident memory (``resource.getrusage``):

- bare: AnyReader over the topics the analysis reads, every message deserialized;
- analysis: ``analyze_bag`` without outputs (stream, segment, measure, estimate,
  compare with the theory), and its streaming part alone (everything but the theory);
- analysis + outputs: the same with figures, report.md and results.json.

The set is measured ``--repeat`` times (a loaded machine is noisy); each ratio is taken
within one set, and the table gives the medians.  Goals: the analysis with the theory
at >= 150 % of the bare rate, with figures and the report at >= 100 %, and the peak
memory of the full bag within 10 % of the quarter bag's.  Usage:
``python bench/analysis.py [BAG] [--cache DIR] [--repeat N]``.
"""

import argparse
import json
import os
from pathlib import Path
import resource
from statistics import median
import subprocess
import sys
import tempfile
import time

from haptic_settle.analysis import analyze_bag
from haptic_settle.analysis.measure import measure_trial
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
from haptic_settle.theory import stored
from rosbags.highlevel import AnyReader

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from synthetic_bags import MockPlant, Protocol, write_bag  # noqa: E402

os.environ[stored.ENVIRONMENT] = stored.OFF  # time the computation, not a stored result
TOPICS = ('/joint_states', '/joint_command', '/trials')


def protocol_bag(cache: Path, dampings: range, name: str) -> Path:
    """Return the cached bag of the protocol over ``dampings``; write it if missing."""
    path = cache / name
    if not (path / 'metadata.yaml').exists():
        print(f'writing {path} (B = {dampings.start}..{dampings.stop - 1}) ...', flush=True)
        start = time.perf_counter()
        plant = MockPlant(inertia=0.19, damping=0.0, period=1e-3, intrinsic_delay_ticks=2)
        trials = write_bag(path, plant, Protocol(dampings=tuple(map(float, dampings))))
        print(f'  {trials} trials in {time.perf_counter() - start:.0f} s', flush=True)
    return path


def bare(path: Path) -> dict:
    """Read and deserialize every message of the analysis' topics."""
    count = 0
    with AnyReader([path]) as reader:  # the bag carries its message definitions
        connections = [c for c in reader.connections if c.topic in TOPICS]
        for connection, _, rawdata in reader.messages(connections=connections):
            reader.deserialize(rawdata, connection.msgtype)
            count += 1
    return {'messages': count}


def streaming(path: Path) -> dict:
    """Run the analysis' streaming part: read, segment and measure every trial."""
    measurements = []
    cutter = TrialCutter(on_trial=lambda data: measurements.append(measure_trial(data)))
    report = stream_bag(path, cutter)
    cutter.finish()
    return {'messages': report.messages, 'trials': len(measurements)}


def analysis(path: Path, outputs: bool = False) -> dict:
    """Run the whole ``analyze_bag``, with or without figures and report."""
    with tempfile.TemporaryDirectory() as out:
        results = analyze_bag(path, out if outputs else None)
    d2 = results['delays'][0]
    return {'messages': results['messages'], 'trials': results['trials_analyzed'],
            'd': d2['total_delay_ticks'], 'stable': d2['stable_trials'],
            'Cstar_opt': d2['Cstar_opt'], 'grid': d2['theory_grid_Cstar_opt'],
            'theory': d2['theory_Cstar_opt']}


RUNS = {'bare': bare, 'streaming': streaming, 'analysis': analysis,
        'outputs': lambda path: analysis(path, outputs=True)}


def child(kind: str, path: Path) -> None:
    """Run one measurement in this process and print it as JSON (imports done before)."""
    import haptic_settle.analysis.pipeline  # noqa: F401  (its imports are not measured)

    start = time.perf_counter()
    result = RUNS[kind](path)
    result['seconds'] = time.perf_counter() - start
    result['peak_mib'] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(result))


def measure(kind: str, path: Path) -> dict:
    done = subprocess.run([sys.executable, __file__, '--run', kind, str(path)],
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.splitlines()[-1])


KINDS = ('bare', 'streaming', 'analysis', 'outputs')
LABELS = {'bare': 'bare read + deserialize', 'streaming': 'analysis, streaming part',
          'analysis': 'analysis (with theory)', 'outputs': 'analysis + figures/report'}
#: Least share of the bare rate per run (None: no goal).
GOALS = {'bare': None, 'streaming': None, 'analysis': 1.5, 'outputs': 1.0}
#: Largest growth of the peak memory from the quarter bag to the full bag.
MEMORY_GOAL = 0.10


def measure_set(full: Path, quarter: Path, number: int, repeat: int) -> dict:
    """Measure every run once on the full bag, bare and analysis on the quarter bag."""
    rows = {}
    for kind in KINDS:
        print(f'set {number} of {repeat}: {kind} on the full bag ...', flush=True)
        rows[kind] = measure(kind, full)
    print(f'set {number} of {repeat}: bare and analysis on the quarter bag ...', flush=True)
    small = {kind: measure(kind, quarter) for kind in ('bare', 'analysis')}
    messages = rows['bare']['messages']
    assert all(row['messages'] == messages for row in rows.values()), rows
    share = {kind: rows['bare']['seconds'] / row['seconds'] for kind, row in rows.items()}
    growth = {kind: rows[kind]['peak_mib'] / small[kind]['peak_mib'] - 1.0 for kind in small}
    print('  ' + ', '.join(f'{kind} {share[kind]:.0%}' for kind in KINDS[1:])
          + f' of bare ({rows["bare"]["seconds"]:.2f} s); memory quarter -> full '
          + ', '.join(f'{kind} {growth[kind]:+.1%}' for kind in growth), flush=True)
    return {'rows': rows, 'small': small, 'share': share, 'growth': growth}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('bag', nargs='?', help='bag of the full d = 2 protocol')
    parser.add_argument('--cache', help='where synthetic bags are kept between runs',
                        default=str(Path(tempfile.gettempdir()) / 'haptic_settle_bench'))
    parser.add_argument('--repeat', type=int, default=3,
                        help='sets of runs; the table gives their medians (default 3)')
    parser.add_argument('--run', nargs=2, metavar=('KIND', 'BAG'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.run:
        child(args.run[0], Path(args.run[1]))
        return
    cache = Path(args.cache)
    full = Path(args.bag) if args.bag else protocol_bag(cache, range(0, 41), 'd2_protocol')
    quarter = protocol_bag(cache, range(0, 11), 'd2_protocol_quarter')
    size = sum(f.stat().st_size for f in full.iterdir()) / 2 ** 20
    sets = [measure_set(full, quarter, number + 1, args.repeat) for number in range(args.repeat)]
    rows, small = sets[0]['rows'], sets[0]['small']
    messages = rows['bare']['messages']
    info = rows['analysis']
    print(f'\nbag {full}: {size:.0f} MiB, {messages} messages on {", ".join(TOPICS)}, '
          f'{info["trials"]} trials (d = {info["d"]}: {info["stable"]} stable, C*_opt = '
          f'{info["Cstar_opt"]}, theory on these pairs {info["grid"]}, best {info["theory"]})')

    print(f'\nmedians of {args.repeat} sets (fresh processes)')
    print(f'{"run":<30} {"seconds":>8} {"messages/s":>11} {"vs bare":>8} {"peak MiB":>9} '
          f'{"goal":>12}')
    for kind in KINDS:
        seconds = median(s['rows'][kind]['seconds'] for s in sets)
        share = median(s['share'][kind] for s in sets)
        peak = median(s['rows'][kind]['peak_mib'] for s in sets)
        goal = GOALS[kind]
        verdict = '' if goal is None else f'>= {goal:.0%}' + (' ok' if share >= goal else ' NO')
        print(f'{LABELS[kind]:<30} {seconds:8.2f} {messages / seconds:11.0f} {share:8.0%} '
              f'{peak:9.1f} {verdict:>12}')
    ratio = messages / small['bare']['messages']
    print(f'\npeak memory, quarter bag ({small["bare"]["messages"]} messages) -> full bag '
          f'({ratio:.1f}x longer), medians:')
    for kind in ('bare', 'analysis'):
        growth = median(s['growth'][kind] for s in sets)
        verdict = 'ok' if growth <= MEMORY_GOAL else 'NO'
        print(f'  {LABELS[kind]:<28} {median(s["small"][kind]["peak_mib"] for s in sets):7.1f}'
              f' -> {median(s["rows"][kind]["peak_mib"] for s in sets):7.1f} MiB '
              f'({growth:+.1%}; goal <= {MEMORY_GOAL:.0%} {verdict})')


if __name__ == '__main__':
    main()
