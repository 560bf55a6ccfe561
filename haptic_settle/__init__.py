"""Optimal settling time of a delayed haptic virtual wall (Hulin).

Sub-packages, from the bottom up (imports point down only; nothing but ``nodes`` and
``cli`` imports rclpy):

- :mod:`haptic_settle.records`: the vocabulary every layer above shares (verdicts, the
  named choices, a trial's timing and measurement, the plant estimate, a delay's
  comparison); it imports nothing of the package.
- :mod:`haptic_settle.theory`: the paper's theory in numpy/scipy.
- :mod:`haptic_settle.loop` and :mod:`haptic_settle.bag` (neither imports the other): the
  loop parts (wall, delay line, mock joint physics); MCAP recording and reading.
- :mod:`haptic_settle.plots`: every figure.
- :mod:`haptic_settle.analysis`: bags to trials, plant, cost maps, report.
- :mod:`haptic_settle.experiment`: schedules and the trial runner.
- :mod:`haptic_settle.nodes`: thin rclpy nodes and their runtime.
- :mod:`haptic_settle.cli`: the ``haptic-settle`` command line.

A module imports only from its own sub-package and the ones listed before it
(``test/test_layers.py`` checks).
"""

import os

# One BLAS thread unless the user says otherwise (before numpy is imported): the package's
# matrices are small (tens of states at most), and OpenBLAS's worker threads, which spin
# while they wait, only cost.  On a loaded 2-core machine a 6 x 6 expm took 697 us with them
# against 29 us without, the identification of a bag 25.7 s of CPU against 5.5 s
# (docs/benchmarks.md, BLAS threads).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

__version__ = '0.1.0'
