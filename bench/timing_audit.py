"""Benchmark: the per-tick timing audit of one trial against the rest of its measurement.

Bag: a grid on the LWR mock (I = 0.19 kg m^2, T = 1 ms, intrinsic delay 2 ticks,
K 2000..6000 x B 20..40, added delays 0 and 3) written by test/synthetic_bags.py,
every third trial with a held command at n0 + 8.  Each trial is cut once
(TrialCutter); then per trial, best of ``--repeat`` runs:

- baseline: ``measure_trial`` without its audit (C*, delays, momentum balance);
- audit from the effort (``audit_ticks`` as the analysis calls it);
- audit from the momentum balance (the same arrays, effort NaN: I and b fitted).

Prints the time per trial and the ratios to the baseline, and the detections (trials
flagged / trials with a held command that changes the applied torque).  Usage:
``python bench/timing_audit.py [--repeat N]``.
"""

import argparse
from dataclasses import replace
from pathlib import Path
import sys
import tempfile
import time

from haptic_settle.analysis import measure
from haptic_settle.analysis.trials import TrialCutter
from haptic_settle.bag.reader import stream_bag
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from synthetic_bags import MockPlant, Protocol, write_bag  # noqa: E402


def best_time(function, repeat: int) -> float:
    """Smallest wall time of ``repeat`` calls, s."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5)
    args = parser.parse_args()
    protocol = Protocol(mode='grid', stiffnesses=tuple(np.arange(2000.0, 6001.0, 1000.0)),
                        dampings=(20.0, 30.0, 40.0), added_delays_ticks=(0, 3))
    count = len(protocol.stiffnesses) * len(protocol.dampings) * 2
    held = tuple((trial, 8) for trial in range(0, count, 3))
    with tempfile.TemporaryDirectory() as directory:
        bag = Path(directory) / 'bag'
        write_bag(bag, MockPlant(held_ticks=held), protocol)
        cutter = TrialCutter()
        stream_bag(bag, cutter)
        trials = cutter.finish()
    audit = measure.trial_timing
    measure.trial_timing = lambda *a: None
    baseline = sum(best_time(lambda d=d: measure.measure_trial(d), args.repeat) for d in trials)
    measure.trial_timing = audit
    timings, effort_time, momentum_time = [], 0.0, 0.0
    for data in trials:
        excitation = measure.excitation_index(data.command, data.event['tau0'], data.onset)
        effort_time += best_time(lambda d=data, e=excitation: audit(d, e, None), args.repeat)
        timings.append(audit(data, excitation, None))
        blind = replace(data, effort=np.full(data.effort.size, np.nan))
        momentum_time += best_time(lambda d=blind, e=excitation: audit(d, e, None), args.repeat)
        timings.append(audit(blind, excitation, None))
    ticks = sum(t.lags.size for t in timings[::2])
    print(f'{len(trials)} trials, {ticks} audited ticks, {len(held)} with a held command')
    for name, value in (('baseline measure_trial (no audit)', baseline),
                        ('audit from the effort', effort_time),
                        ('audit from the momentum balance', momentum_time)):
        print(f'{name:36s} {1e3 * value / len(trials):8.3f} ms/trial  '
              f'{value / baseline:6.2f} x baseline')
    for source, found in (('effort', timings[::2]), ('momentum', timings[1::2])):
        flagged = sorted(int(d.event['trial']) for d, t in zip(trials, found, strict=True)
                         if t.disturbed)
        print(f'{source}: flagged trials {flagged}; late ticks {sum(t.late_ticks for t in found)}'
              f', skipped {sum(t.skipped_commands for t in found)}')
    print(f'injected: trials {[trial for trial, _ in held]}')


if __name__ == '__main__':
    main()
