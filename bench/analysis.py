"""Benchmark: the offline analysis against rosbags' bare read-and-deserialize of the same bag.

Bag: the full d = 2 protocol of Sect. VI.A on the LWR mock (I = 0.19 kg m^2, intrinsic
delay 2 ticks, T = 1 ms; B = 0, 1, ..., 40 Nms/rad, K raised in steps of 200 Nm/rad
until unstable, then refined in steps of 40), either given as BAG or written once by
haptic_settle.analysis.synthetic into the cache directory.  A second bag with the
first quarter of the damping list tells whether memory grows with the bag's length.

Runs, all in this process, one after the other:

- bare: AnyReader over the topics the analysis reads, every message deserialized;
- analysis: ``analyze_bag`` without outputs (stream, segment, measure, estimate,
  compare with the theory);
- analysis + outputs: the same with figures, report.md and results.json;
- peak memory (tracemalloc) of bare and analysis, on the quarter and on the full bag.

Goal: analysis at >= 80 % of the bare rate, and a peak memory that does not grow
with the bag.  Usage: ``python bench/analysis.py [BAG] [--cache DIR]``.
"""

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from haptic_settle.analysis import analyze_bag
from haptic_settle.analysis.synthetic import MockPlant, Protocol, write_bag

TOPICS = ('/joint_states', '/joint_command', '/trials')
LWR = MockPlant(inertia=0.19, damping=0.0, period=1e-3, intrinsic_delay_ticks=2)


def protocol_bag(cache: Path, dampings: range, name: str) -> Path:
    """Return the cached bag of the protocol over ``dampings``; write it if missing."""
    path = cache / name
    if not (path / 'metadata.yaml').exists():
        print(f'writing {path} (B = {dampings.start}..{dampings.stop - 1}) ...', flush=True)
        start = time.perf_counter()
        trials = write_bag(path, LWR, Protocol(dampings=tuple(map(float, dampings))))
        print(f'  {trials} trials in {time.perf_counter() - start:.0f} s', flush=True)
    return path


def bare(path: Path) -> int:
    """Read and deserialize every message of the analysis' topics; return the count."""
    count = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        connections = [c for c in reader.connections if c.topic in TOPICS]
        for connection, _, rawdata in reader.messages(connections=connections):
            reader.deserialize(rawdata, connection.msgtype)
            count += 1
    return count


def timed(function, *args, **kwargs):
    start = time.perf_counter()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - start


def peak_mib(function, *args, **kwargs) -> float:
    tracemalloc.start()
    try:
        function(*args, **kwargs)
        return tracemalloc.get_traced_memory()[1] / 2 ** 20
    finally:
        tracemalloc.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('bag', nargs='?', help='bag of the full d = 2 protocol')
    parser.add_argument('--cache', help='where synthetic bags are kept between runs',
                        default=str(Path(tempfile.gettempdir()) / 'haptic_settle_bench'))
    args = parser.parse_args()
    cache = Path(args.cache)
    full = Path(args.bag) if args.bag else protocol_bag(cache, range(0, 41), 'd2_protocol')
    quarter = protocol_bag(cache, range(0, 11), 'd2_protocol_quarter')
    size = sum(f.stat().st_size for f in full.iterdir()) / 2 ** 20

    messages, t_bare = timed(bare, full)
    results, t_analysis = timed(analyze_bag, full)
    with tempfile.TemporaryDirectory() as out:
        _, t_outputs = timed(analyze_bag, full, out)
    assert results['messages'] == messages, (results['messages'], messages)
    memory = {(name, label): peak_mib(function, path)
              for label, path in (('quarter', quarter), ('full', full))
              for name, function in (('bare', bare), ('analysis', analyze_bag))}
    quarter_messages = bare(quarter)

    d2 = results['delays'][0]
    print(f'\nbag {full}: {size:.0f} MiB, {messages} messages on {", ".join(TOPICS)}, '
          f'{results["trials_analyzed"]} trials (d = {d2["total_delay_ticks"]}: '
          f'{d2["stable_trials"]} stable, C*_opt = {d2["Cstar_opt"]}, '
          f'theory on these pairs {d2["theory_grid_Cstar_opt"]})')
    print(f'quarter bag {quarter}: {quarter_messages} messages\n')
    print(f'{"run":<22} {"seconds":>8} {"messages/s":>11} {"vs bare":>8}')
    for label, seconds in (('bare read+deserialize', t_bare), ('analysis', t_analysis),
                           ('analysis + outputs', t_outputs)):
        print(f'{label:<22} {seconds:8.2f} {messages / seconds:11.0f} {t_bare / seconds:8.0%}')
    print(f'\n{"peak memory (MiB)":<22} {"quarter":>8} {"full":>8} {"growth":>8}')
    for name in ('bare', 'analysis'):
        small, large = memory[(name, 'quarter')], memory[(name, 'full')]
        print(f'{name:<22} {small:8.1f} {large:8.1f} {large / small:8.2f}x')
    print(f'(bag length ratio full / quarter: {messages / quarter_messages:.1f}x; '
          'goal: analysis >= 80 % of the bare rate, memory growth ~1x)')


if __name__ == '__main__':
    main()
